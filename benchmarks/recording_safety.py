"""Recording safety: real recording processes interrupted at random moments, then read back.

50 recordings are interrupted by SIGINT at a random moment after their file has its header
(half `f110nav drive 3000 --record`, half `f110nav excite --rate 400 --simulate`), 10 more by
SIGTERM, and (with --ros N) N `f110nav ros nav --record` nodes by SIGINT. Each file must have
its summary and every message must decode with mcap + mcap-ros2-support and with rosbags.
20 more (half each) are SIGKILLed: `f110nav logs recover` must restore every message whose
record reached the disk, counted independently here by walking the record heads.

    python benchmarks/recording_safety.py [--ros N] [--seed S]

One process at a time (the machine may be shared); DDS, for --ros, stays on loopback in a
random domain.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from f110nav.logs.recorder import typestore

F110NAV = [sys.executable, "-m", "f110nav.cli"]
DRIVE = ["drive", "3000", "--max-sim-time", "7000", "--no-plot", "--json", "--record"]  # long: to be interrupted
EXCITE = ["excite", "--rate", "400", "--out", "m.csv", "--simulate"]  # 400 Hz commands: a longer run
ROS_NAV = ["ros", "nav", "--rate", "40", "--record"]
MESSAGE_OPCODE = 0x05


@dataclass
class Row:
    """One line of the table: how the runs of one kind ended and what could be read."""

    name: str
    runs: int = 0
    interrupted: int = 0  # stopped by the signal: exit code 128 + signal (SIGKILL: killed)
    finished_first: int = 0  # the recording was complete and closed before the signal took effect
    readable: int = 0  # summary present; every message decodes with mcap and rosbags
    messages: list[int] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)


def read_back(path: Path) -> int:
    """Messages in a closed file, after checking both readers decode all the summary counts."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise ValueError("no summary")
        decoded = sum(1 for _ in reader.iter_decoded_messages())
    store = typestore()
    with Reader(path) as bag:
        rosbags = Counter(c.topic for c, _, raw in bag.messages() if store.deserialize_cdr(raw, c.msgtype))
    counted = summary.statistics.message_count
    if not decoded == sum(rosbags.values()) == counted:
        raise ValueError(f"mcap {decoded}, rosbags {sum(rosbags.values())}, summary {counted}")
    return counted


def whole_messages_on_disk(path: Path) -> int:
    """Message records whose full length reached the file (record heads: opcode u8, length u64)."""
    data = path.read_bytes()
    pos, whole = 8, 0
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > len(data):
            break
        whole += opcode == MESSAGE_OPCODE
        pos += 9 + length
    return whole


def start(args: list[str], path: Path, folder: Path, env: dict[str, str]) -> subprocess.Popen[bytes]:
    process = subprocess.Popen(
        [*F110NAV, *args, str(path)], cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 2000):
        time.sleep(0.005)
    return process


def interrupt(row: Row, args: list[str], sig: int, delay: float, folder: Path, env: dict[str, str]) -> None:
    path = _unused(folder, "interrupted")
    row.runs += 1
    process = start(args, path, folder, env)
    time.sleep(delay)
    if process.poll() is None:
        process.send_signal(sig)
    out, err = process.communicate(timeout=60)
    stopped = b"recording closed" in err or args is ROS_NAV  # the node exits 0 once stopped
    completed = b"log recorded to" in out or b'"completed"' in out  # excite's last line, drive's JSON
    if stopped and process.returncode == (0 if args is ROS_NAV else 128 + sig):
        row.interrupted += 1
    elif completed and process.returncode in (0, -sig):
        row.finished_first += 1  # done and closed; the signal came at exit (Python then dies of it)
    else:
        row.failures.append(f"{path.name}: exit {process.returncode} {err.decode()[-200:]}")
        return
    try:
        row.messages.append(read_back(path))
        row.readable += 1
    except Exception as error:
        row.failures.append(f"{path.name}: {type(error).__name__}: {error}")


def kill(row: Row, args: list[str], delay: float, folder: Path, env: dict[str, str]) -> None:
    path, fixed = _unused(folder, "killed"), _unused(folder, "fixed")
    row.runs += 1
    process = start(args, path, folder, env)
    time.sleep(delay)
    if process.poll() is not None:
        row.finished_first += 1
        return
    process.send_signal(signal.SIGKILL)
    process.communicate(timeout=10)
    row.interrupted += 1
    on_disk = whole_messages_on_disk(path)
    done = subprocess.run([*F110NAV, "logs", "recover", str(path), str(fixed)], capture_output=True, check=False)
    try:
        if done.returncode != 0:
            raise ValueError(done.stderr.decode()[-200:])
        recovered = read_back(fixed)
        if recovered != on_disk:
            raise ValueError(f"recovered {recovered} of {on_disk} whole messages")
        row.messages.append(recovered)
        row.readable += 1
    except Exception as error:
        row.failures.append(f"{path.name}: {error}")


def _unused(folder: Path, stem: str) -> Path:
    n = 0
    while (folder / f"{stem}-{n}.mcap").exists():
        n += 1
    return folder / f"{stem}-{n}.mcap"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ros", type=int, default=0, help="also interrupt N `ros nav --record` nodes")
    parser.add_argument("--seed", type=int, default=13)
    options = parser.parse_args()
    rng = random.Random(options.seed)
    env = {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(rng.randrange(1, 200)),
    }
    rows = [
        Row("drive --record, SIGINT"),
        Row("excite --simulate, SIGINT"),
        Row("drive --record, SIGTERM"),
        Row("ros nav --record, SIGINT"),
        Row("drive --record, SIGKILL"),
        Row("excite --simulate, SIGKILL"),
    ]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="f110nav-recording-safety-") as name:
        folder = Path(name)
        for _ in range(25):
            interrupt(rows[0], DRIVE, signal.SIGINT, rng.uniform(0.0, 1.5), folder, env)
            interrupt(rows[1], EXCITE, signal.SIGINT, rng.uniform(0.0, 0.25), folder, env)
        for _ in range(10):
            interrupt(rows[2], DRIVE, signal.SIGTERM, rng.uniform(0.0, 1.5), folder, env)
        for _ in range(options.ros):
            interrupt(rows[3], ROS_NAV, signal.SIGINT, rng.uniform(0.2, 2.0), folder, env)
        for _ in range(10):
            kill(rows[4], DRIVE, rng.uniform(0.0, 1.5), folder, env)
            kill(rows[5], EXCITE, rng.uniform(0.0, 0.25), folder, env)
    print(f"# Recording safety: {sum(r.runs for r in rows)} recordings in {time.perf_counter() - started:.0f} s\n")
    print("| recording, signal | runs | interrupted | finished first | readable | messages (min-max) |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        if not row.runs:
            continue
        span = f"{min(row.messages)}-{max(row.messages)}" if row.messages else "-"
        print(f"| {row.name} | {row.runs} | {row.interrupted} | {row.finished_first} | {row.readable} | {span} |")
    print(
        "\nreadable: closed files have their summary and every message decodes with mcap + mcap-ros2-support "
        "and with rosbags; SIGKILLed files after `f110nav logs recover`, which must restore every whole "
        "message record on disk (counted from the record heads)."
    )
    failures = [failure for row in rows for failure in row.failures]
    for failure in failures:
        print(f"FAILED {failure}")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
