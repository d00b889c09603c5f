"""Issue 14's sweep of bad inputs, over every command, option, output path, car-profile key,
sweep spec and log: each case must be refused with one line on stderr, exit code 2, no
traceback, nothing on stdout, within 2 s, and leave every file of its working folder as it was
(hashed before and after; nothing created).

    python benchmarks/bad_inputs.py            # every case; prints the table for RESULTS.md
    python benchmarks/bad_inputs.py --failures # ... and each case that failed, with its output

Missing extras are tried in an environment where their imports fail (as in a plain
`pip install -e .`): the same meta-path blocker tests/test_bad_inputs.py uses.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository: its tests' blocker
from tests.extras_blocker import BLOCKER, NO_EXTRAS

BOUND_S = 2.0


@dataclass(frozen=True)
class Case:
    kind: str
    args: tuple[str, ...]
    blocked: bool = False


def cases() -> list[Case]:
    out: list[Case] = []

    def add(kind: str, *args: str, blocked: bool = False) -> None:
        out.append(Case(kind, tuple(args), blocked))

    # numbers out of range, non-finite or not numbers, option by option
    drive_numbers = [
        "--max-speed", "--max-accel", "--max-decel", "--rate", "--sensor-latency", "--actuation-latency",
        "--assume-sensor-latency", "--assume-actuation-latency", "--position-noise", "--speed-noise",
        "--scale-error", "--drop-rate", "--burst-rate", "--jitter", "--duplicate-rate", "--reorder-rate",
        "--speed-quantum", "--max-sim-time", "--max-output-gb",
    ]  # fmt: skip
    for option in drive_numbers:
        for value in ("nan", "inf", "x", "1e308", "-1"):
            add("option values", "drive", "2", option, value)
    for value in ("nan", "inf", "x", "2"):
        add("option values", "drive", "2", "--curvature", value)
    for value in ("nan", "inf", "x", "1e308", "1e5"):
        add("option values", "drive", value)
    for value in ("-1", "4294967296", "x"):
        add("seeds", "drive", "2", "--seed", value)
        add("seeds", "excite", "--seed", value)
        add("seeds", "ros", "sim", "--seed", value)
    for value in ("nan", "0", "5", "2000", "x"):
        add("option values", "excite", "--rate", value)
    for option in ("--max-speed", "--max-accel", "--max-decel", "--rate", "--goal", "--curvature"):
        for value in ("nan", "1e308", "-1" if option not in ("--goal", "--curvature") else "inf"):
            add("option values", "replay", "ex.mcap", option, value)
    sweep_options = [
        ("--workers", "0"), ("--workers", "300"), ("--workers", "x"), ("--executor", "spark"),
        ("--scheduler", "127.0.0.1:1"), ("--max-sim-time", "0"), ("--max-sim-time", "nan"),
    ]  # fmt: skip
    for option, value in sweep_options:
        add("option values", "sweep", "spec.toml", option, value)
    for option, value in (("--max-speed", "nan"), ("--max-speed", "-1"), ("--max-speed", "100"), ("--rate", "5"),
                          ("--rate", "2000"), ("--rate", "nan"), ("--drive", "tank"), ("--cpu", "9999"),
                          ("--goal", "nan"), ("--max-decel", "0"), ("--car", "no-such-car")):  # fmt: skip
        add("option values", "ros", "nav", option, value)
    for value in ("-1", "0", "nan", "100"):
        add("option values", "ros", "sim", "--wheelbase", value)
    add("option values", "ros", "sim", "--car", "no-such-car")
    add("option values", "ros", "nav", "--goal", "2", "--curvature", "5")
    for value in ("0.2", "1000", "1e308", "nan", "-1", "0"):
        add("identify --true-distance", "identify", "ex.mcap", "--true-distance", value)
    # output paths: a folder, empty, under a file, in a missing folder, the wrong suffix
    outputs = [
        ("drive", "2", "--plot", ".png"), ("drive", "2", "--record", ".mcap"), ("drive", "2", "--learned", ".toml"),
        ("excite", "--out", ".csv"), ("excite", "--simulate", ".mcap"), ("identify", "ex.mcap", "--out", ".toml"),
        ("identify", "ex.mcap", "--plot", ".png"), ("replay", "ex.mcap", "--plot", ".png"),
        ("sweep", "spec.toml", "--out", ".csv"), ("sweep", "spec.toml", "--plot", ".png"),
        ("ros", "nav", "--record", ".mcap"), ("ros", "nav", "--learned", ".toml"),
    ]  # fmt: skip
    for *command, suffix in outputs:
        for path in ("adir", "", f"afile/x{suffix}", f"nowhere/x{suffix}", "x.txt"):
            add("output paths", *command, path)
    for path in ("adir", "", "afile/x.mcap", "nowhere/x.mcap", "x.txt"):
        add("output paths", "logs", "recover", "ex.mcap", path)
    add("output paths", "logs", "recover", "ex.mcap", "ex.mcap")
    add("output paths", "drive", "2", "--plot", "same.png", "--learned", "same.png")
    # inputs
    for log in ("missing.mcap", "adir", "afile", "garbage.mcap", "empty.csv", "ragged.csv"):
        add("logs read", "replay", log)
        add("logs read", "identify", log)
    for spec in ("missing.toml", "adir", "afile", "garbage.toml"):
        add("sweep specs", "sweep", spec)
    add("logs read", "logs", "recover", "missing.mcap", "fixed.mcap")
    add("logs read", "logs", "recover", "garbage.mcap", "fixed.mcap")
    add("logs read", "ros", "nav", "--maneuver", "missing.csv")
    add("logs read", "ros", "nav", "--maneuver", "afile")
    add("logs read", "ros", "nav", "--maneuver", "ragged.csv")
    # car profiles, key by key
    for name in PROFILES:
        add("car profiles", "drive", "2", "--car", f"{name}.toml")
    add("car profiles", "drive", "2", "--car", "missing.toml")
    add("car profiles", "drive", "2", "--car", "no-such-car")
    add("car profiles", "ros", "nav", "--car", "p_name.toml")
    add("car profiles", "ros", "sim", "--car", "p_loop_partial.toml")
    add("car profiles", "excite", "--car", "p_faults.toml")
    # sweep specs
    for name in SPECS:
        add("sweep specs", "sweep", f"{name}.toml")
    # work bounds
    add("work bounds", "drive", "2", "--max-accel", "1e-9")
    add("work bounds", "drive", "10000", "--max-speed", "0.001")
    add("work bounds", "drive", "10000", "--max-speed", "0.1", "--record", "x.mcap")
    add("work bounds", "drive", "1500", "--car", "ut-automata-exact", "--rate", "600", "--record", "x.mcap")
    add("work bounds", "drive", "3", "--max-speed", "0.001", "--max-sim-time", "60")
    add("work bounds", "drive", "2", "--max-decel", "1e-6")
    # combinations
    add("combinations", "drive", "2", "--raw", "--controller", "seed-1.1")
    add("combinations", "drive", "2", "--raw", "--controller", "ruckig")
    add("combinations", "drive", "2", "--learned", "l.toml", "--no-adapt")
    add("combinations", "drive", "2", "--learned", "l.toml", "--controller", "seed-1.2")
    add("combinations", "drive", "2", "--plot", "p.png", "--no-plot")
    add("combinations", "drive", "2", "--rate", "400")
    # The law keeps the deceleration limit at every rate (benchmarks/rate_bound.py), so 900 Hz on
    # the exact plant is a valid drive now; above 1000 Hz is not.
    add("combinations", "drive", "2", "--rate", "1200", "--car", "ut-automata-exact")
    add("combinations", "drive", "2", "--max-speed", "9")
    add("combinations", "drive", "2", "--drop-rate", "1")
    add("combinations", "drive", "2", "--curvature", "1.5")
    add("combinations", "sweep", "spec.toml", "--scheduler", "127.0.0.1:8786")
    add("combinations", "sweep", "spec.toml", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:1")
    add("combinations", "ros", "nav", "--record", "x.mcap", "--learned", "x.mcap")
    # mistyped and unknown options, stray arguments
    for args in (("drive", "2", "--max-sped", "2"), ("drive", "2", "--rat", "20"), ("excite", "--outt", "m.csv"),
                 ("identify", "ex.mcap", "--true-distanc", "8"), ("replay", "ex.mcap", "--gaol", "1"),
                 ("sweep", "spec.toml", "--wrkers", "2"), ("ros", "nav", "--max-sped", "1"), ("ros", "sim", "--bogus"),
                 ("ros", "sim", "bogus"), ("ros", "nav", "bogus"), ("logs", "recover", "--force", "a", "b"),
                 ("drvie", "2")):  # fmt: skip
        add("unknown options", *args)
    # extras missing
    extras: list[tuple[str, ...]] = [
        ("drive", "2", "--record", "x.mcap"), ("replay", "ex.mcap"), ("identify", "ex.mcap"),
        ("excite", "--simulate", "s.mcap"), ("ros", "nav"), ("ros", "sim"), ("drive", "2", "--controller", "ruckig"),
        ("drive", "2", "--plot", "p.png"), ("sweep", "spec.toml", "--executor", "dask"), ("sweep", "ruckig.toml"),
        ("logs", "recover", "ex.mcap", "fixed.mcap"), ("replay", "ex.mcap", "--plot", "p.png"),
        ("ros", "build-interfaces"),
    ]  # fmt: skip
    for blocked_args in extras:
        add("missing extras", *blocked_args, blocked=True)
    return out


PROFILES = {
    "p_name": "name = 5\n",
    "p_description": "description = 5\n",
    "p_loop_partial": '[speed_loop]\nmodel = "first_order"\ntau_up = 0.1\n',
    "p_loop_accel": '[speed_loop]\nmodel = "rate_limited"\n',
    "p_loop_model": '[speed_loop]\nmodel = "pid"\n',
    "p_loop_key": '[speed_loop]\nmodel = "rate_limited"\naccel = 9.0\ntau = 1\n',
    "p_car_table": "car = 5\n",
    "p_car_speed": "[car]\nmax_speed = -1\n",
    "p_car_key": "[car]\nmass = 3\n",
    "p_integration": '[car]\nintegration = "euler"\n',
    "p_odom_rate": "[car]\nodom_rate = 37\n",
    "p_latency": "[latency]\nsensor = 5\n",
    "p_stamp": '[odometry]\nstamp = "x"\n',
    "p_faults": "[faults]\ndrop_rate = 1.0\n",
    "p_section": "[wheels]\nn = 4\n",
    "p_toml": "[car\n",
    "p_string": '[car]\nmax_speed = "fast"\n',
}
SPECS = {
    "s_latency": "[axes]\nlatency_sensor = [0.1, 1.0]\nlatency_error = [0.0, 2.0]\n",
    "s_latency_random": '[sweep]\nmode = "random"\n[axes]\nlatency_actuation = {min = 0.5, max = 1.5}\n'
    "latency_error = {min = 0.0, max = 0.5}\n",
    "s_speed": "[axes]\nmax_speed = [1.0, 20.0]\n",
    "s_rate": "[axes]\ncontrol_rate = [5.0, 20.0]\n",
    "s_rate_law": '[axes]\npreset = ["ut-automata-exact"]\ncontrol_rate = [1200.0]\n',
    "s_time": "[axes]\ndistance = [10000.0]\nmax_speed = [0.001]\n",
    "s_huge": "[sweep]\nrepeats = 100\n[axes]\n"
    f"distance = [{', '.join(str(0.01 * (i + 1)) for i in range(1000))}]\n"
    f"max_speed = [{', '.join(str(0.5 + 0.001 * i) for i in range(1000))}]\n",
    "s_table": "foo = 1\n",
    "s_key": "[sweep]\nmodee = 1\n",
    "s_axis": "[axes]\nspeed = [1]\n",
    "s_value": '[axes]\ndistance = [1, "x"]\n',
    "s_empty": "[axes]\ndistance = []\n",
    "s_range_grid": "[axes]\ndistance = {min = 1, max = 2}\n",
    "s_range_order": '[sweep]\nmode = "random"\n[axes]\ndistance = {min = 2, max = 1}\n',
    "s_controller": '[axes]\ncontroller = ["pid"]\n',
    "s_preset": '[axes]\npreset = ["go-kart"]\n',
    "s_engine": '[sweep]\nengine = "batch"\n[axes]\ncontroller = ["seed-1.2"]\n',
    "s_plot": '[plot]\nx = "distance"\ny = "distance"\n',
    "s_samples": '[sweep]\nmode = "random"\nsamples = 0\n',
}


def prepare(folder: Path) -> None:
    """Everything a case may read or must not overwrite."""
    (folder / "drive.png").write_bytes(b"old plot")
    (folder / "maneuver.csv").write_text("t,cmd_velocity\n0,0\n0.05,0.5\n")
    (folder / "car.toml").write_text("old profile\n")
    (folder / "results.csv").write_text("old results\n")
    (folder / "adir").mkdir()
    (folder / "afile").write_text("a file\n")
    (folder / "garbage.mcap").write_bytes(b"not an mcap file at all\n" * 10)
    (folder / "garbage.toml").write_text("[[[\n")
    (folder / "empty.csv").write_text("")
    (folder / "ragged.csv").write_text("t_cmd,cmd_velocity\n0,1,2\n")
    (folder / "spec.toml").write_text("[axes]\ndistance = [0.5, 1.0]\n")
    (folder / "ruckig.toml").write_text('[axes]\ncontroller = ["f110nav", "ruckig"]\n')
    for name, text in {**PROFILES, **SPECS}.items():
        (folder / f"{name}.toml").write_text(text)
    subprocess.run([sys.executable, "-m", "f110nav.cli", "excite", "--simulate", "ex.mcap"], cwd=folder,
                   capture_output=True, check=True)  # fmt: skip


def snapshot(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "folder"
        for p in sorted(folder.rglob("*"))
    }


def judge(case: Case, template: Path, scratch: Path) -> tuple[list[str], float, str]:
    """What is wrong with how `case` was refused (empty: a clean refusal), its time, its output."""
    folder = scratch / "case"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(template, folder)
    before = snapshot(folder)
    env = {**os.environ, "COLUMNS": "200", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    command = [sys.executable, "-c", BLOCKER, NO_EXTRAS, *case.args] if case.blocked else [
        sys.executable, "-m", "f110nav.cli", *case.args]  # fmt: skip
    start = time.perf_counter()
    try:
        done = subprocess.run(command, cwd=folder, env=env, capture_output=True, text=True, timeout=30)
    except subprocess.TimeoutExpired:
        return ["hang (30 s)"], 30.0, ""
    seconds = time.perf_counter() - start
    problems = []
    lines = done.stderr.strip().splitlines()
    if done.returncode != 2:
        problems.append(f"exit {done.returncode}")
    if len(lines) != 1:
        problems.append(f"{len(lines)} lines")
    if "Traceback" in done.stderr:
        problems.append("traceback")
    if done.stdout:
        problems.append("stdout")
    if seconds >= BOUND_S:
        problems.append(f"{seconds:.2f} s")
    if snapshot(folder) != before:
        problems.append("files changed")
    return problems, seconds, done.stderr.strip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--failures", action="store_true", help="print every failed case with its output")
    options = parser.parse_args()
    all_cases = cases()
    with tempfile.TemporaryDirectory(prefix="f110nav-bad-inputs-") as root:
        template = Path(root) / "template"
        template.mkdir()
        prepare(template)
        results = [(case, *judge(case, template, Path(root))) for case in all_cases]
    by_kind: dict[str, Counter[str]] = defaultdict(Counter)
    slowest: dict[str, float] = defaultdict(float)
    for case, problems, seconds, _ in results:
        by_kind[case.kind]["cases"] += 1
        by_kind[case.kind]["clean"] += not problems
        slowest[case.kind] = max(slowest[case.kind], seconds)
    total = len(results)
    clean = sum(not p for _, p, _, _ in results)
    print(f"# Bad inputs: {total} cases, {clean} refused cleanly\n")
    print("| class | cases | clean refusals | slowest [s] |")
    print("|---|---|---|---|")
    for kind, count in by_kind.items():
        print(f"| {kind} | {count['cases']} | {count['clean']} | {slowest[kind]:.2f} |")
    for case, problems, seconds, stderr in results:
        if problems and options.failures:
            print(f"\nFAILED {' '.join(case.args)} ({', '.join(problems)}; {seconds:.2f} s)\n{stderr[-1500:]}")
    if clean != total:
        sys.exit(1)


if __name__ == "__main__":
    main()
