"""The nav node's latency with and without the live view watching, and the view's own latency.

Runs `benchmarks/ros_latency.py` in one fresh ROS domain (loopback only), alone and
with `f110nav view` subscribed to the same graph and its page open in headless Chromium
(Debian's, as the browser tests use it), so DDS delivers /odom, the commands and /nav/status to
one more process and the page redraws while the node is measured. While it watches, the
page measures its own odometry-to-screen latency from the probe's odometry stamps (wall clock).

    python benchmarks/view_latency.py [--rounds N] [--page browser|client|none]
        [--browser-nice N | --browser-idle] [--view-args "..."] [--cpu N] [ros_latency.py arguments, e.g. --no-pin]

`--cpu N` runs the view server as `f110nav view --cpu N` and its page (Chromium and its
children, or the client) on CPU N too (ros_latency.py's probe runs on the first CPU, the node
under test on the second).

`--page` says what watches the view server, to tell its costs apart: `browser` (the default) the
page in headless Chromium; `client` a websocket client in its own process that reads every
batch the page would get and draws nothing; `none` no page at all (the server still subscribes
to the graph and keeps the history).

The view server runs at its default priority (`f110nav view`: nice 10; other settings with e.g.
--view-args "--idle" for SCHED_IDLE); Chromium as a user starts it, niced by
`--browser-nice N` (started with `nice -n N`), or in SCHED_IDLE by `--browser-idle` (started
with `chrt --idle 0`), so the settings can be measured side by side.

Without and with the view alternate, N rounds (default 2), each after waiting for a quiet
machine (1-minute load average below 1, up to 30 minutes), so a change of load between them
shows as a change between rounds rather than as the view's effect.
"""

from __future__ import annotations

import math
import os
import random
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never leave loopback
os.environ["ROS_DOMAIN_ID"] = str(random.randint(120, 230))

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from tests.view.browser import CHROMIUM_FLAGS, LOCAL, chromium  # noqa: E402


def run_benchmark(args: list[str]) -> str:
    out = subprocess.run(
        [sys.executable, str(HERE / "ros_latency.py"), *args], env=os.environ.copy(), capture_output=True, text=True,
        check=True,
    )  # fmt: skip
    return "\n".join(line for line in out.stdout.splitlines() if line.startswith(("|", "CPU")))


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.floor(q * len(ordered)))] if ordered else math.nan


def wait_for_quiet(max_load: float = 1.0, patience: float = 1800.0) -> float:
    """Wait until the 1-minute load average is below `max_load` (other work on a 2-core machine
    moves the figures more than the view could); the load then."""
    deadline = time.monotonic() + patience
    while (load := os.getloadavg()[0]) >= max_load and time.monotonic() < deadline:
        time.sleep(10.0)
    return load


def cpu_seconds(pids: set[int]) -> float:
    """User + system CPU time [s] these processes have used so far (gone ones count 0)."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / ticks  # utime, stime
    return total


def chromium_pids() -> set[int]:
    """Every running Chromium process (browser, renderer, GPU and utility processes)."""
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                command = (entry / "cmdline").read_bytes().split(b"\0")[0]
            except OSError:
                continue
            if b"chrom" in command or b"headless_shell" in command:
                found.add(int(entry.name))
    return found


def read_socket(url: str) -> None:
    """The `client` page: read every batch the view sends, draw nothing, print how many on exit."""
    import asyncio
    import signal

    import aiohttp

    async def read() -> None:
        batches, size = 0, 0
        reader = asyncio.current_task()
        assert reader is not None
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, reader.cancel)
        async with aiohttp.ClientSession() as session, session.ws_connect(url + "ws", origin=url) as ws:
            try:
                async for msg in ws:  # until the server closes, or SIGTERM
                    batches, size = batches + 1, size + len(msg.data)
            except asyncio.CancelledError:
                pass
        print(f"websocket client: {batches} batches, {size / 1e6:.1f} MB read", flush=True)

    asyncio.run(read())


class View:
    """`f110nav view` on the graph, watched by `page`: its page open in headless Chromium (as the
    browser tests), a websocket client that draws nothing, or nothing."""

    def __init__(
        self, browser: str = "", view_args: tuple[str, ...] = (), page: str = "browser", cpu: int | None = None
    ) -> None:
        pinned = ("--cpu", str(cpu)) if cpu is not None else ()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "f110nav.cli", "view", "--port", "0", *pinned, *view_args],
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert self.process.stdout is not None
        found = re.search(r"(http://127\.0\.0\.1:\d+/)", self.process.stdout.readline())
        assert found, "the view printed no address"
        self.kind = page
        self._chromium: set[int] = set()
        self.client: subprocess.Popen[str] | None = None
        if page == "client":
            pin = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
            self.client = subprocess.Popen(
                [sys.executable, __file__, "--read-socket", found.group(1)], stdout=subprocess.PIPE, text=True,
                preexec_fn=pin,
            )  # fmt: skip
            time.sleep(2.0)
        if page != "browser":
            return
        from playwright.sync_api import sync_playwright

        self.playwright = sync_playwright().start()
        executable = chromium()
        if cpu is not None:  # Chromium and its children on the view's CPU too
            browser = f"taskset -c {cpu} {browser}".strip()
        if browser:  # `nice -n N chromium ...` or `chrt --idle 0 chromium ...` (its children inherit it)
            wrapper = Path(tempfile.mkdtemp()) / "chromium-wrapped"
            wrapper.write_text(f'#!/bin/sh\nexec {browser} "{executable}" "$@"\n')
            wrapper.chmod(0o755)
            executable = str(wrapper)
        self.browser = self.playwright.chromium.launch(executable_path=executable, args=CHROMIUM_FLAGS)
        self.page = self.browser.new_page(viewport={"width": 1400, "height": 1000})
        self.page.route("**/*", lambda route: route.continue_() if LOCAL.match(route.request.url) else route.abort())
        self.page.goto(found.group(1))
        self._chromium = chromium_pids()
        time.sleep(2.0)

    def cpu(self) -> tuple[float, float]:
        """CPU seconds used so far by the view server and by its page (all Chromium's processes)."""
        if self.kind == "browser":
            self._chromium |= chromium_pids()
        watchers = self._chromium | ({self.client.pid} if self.client else set())
        return cpu_seconds({self.process.pid}), cpu_seconds(watchers)

    def close(self) -> str:
        if self.kind != "browser":
            summary = "no page"
            if self.client is not None:
                self.client.terminate()
                summary = self.client.communicate(timeout=20)[0].strip()
            self.process.terminate()
            self.process.wait(timeout=20)
            return summary
        latency = self.page.evaluate("window.f110view.latency")
        frames = self.page.evaluate("window.f110view.frames")
        self.browser.close()
        self.playwright.stop()
        self.process.terminate()
        self.process.wait(timeout=20)
        return (
            f"view page: {len(latency)} odometry messages drawn in {frames} frames, odometry stamp to screen "
            f"p50 {percentile(latency, 0.5):.1f} ms, p95 {percentile(latency, 0.95):.1f} ms, "
            f"max {max(latency, default=math.nan):.1f} ms"
        )


def main() -> None:
    rounds = 2
    args = sys.argv[1:]
    browser, shown = "", ""
    view_args: tuple[str, ...] = ()
    page = "browser"
    if args[:1] == ["--read-socket"]:
        read_socket(args[1])
        return
    cpu: int | None = None
    while args[:1] in (["--rounds"], ["--browser-nice"], ["--browser-idle"], ["--view-args"], ["--page"], ["--cpu"]):
        if args[0] == "--browser-idle":
            browser, shown, args = "chrt --idle 0", ", Chromium in SCHED_IDLE", args[1:]
            continue
        if args[0] == "--rounds":
            rounds = int(args[1])
        elif args[0] == "--view-args":
            view_args = tuple(args[1].split())
        elif args[0] == "--cpu":
            cpu = int(args[1])
        elif args[0] == "--page":
            page = args[1]
            if page not in ("browser", "client", "none"):
                sys.exit(f"--page: {page!r} is not one of browser, client, none")
        else:
            browser, shown = f"nice -n {int(args[1])}", f", Chromium at nice {int(args[1])}"
        args = args[2:]
    for round_ in range(1, rounds + 1):
        print(f"## round {round_}: without the view (load average before: {wait_for_quiet():.2f})", flush=True)
        print(run_benchmark(args), flush=True)
        settings = f" (view {' '.join(view_args)})" if view_args else ""
        quiet = wait_for_quiet()
        watcher = {"browser": "its page in Chromium", "client": "a websocket client", "none": "no page"}[page]
        pinned = f", pinned to CPU {cpu}" if cpu is not None else ""
        heading = f"with the view connected, {watcher}{settings}{shown}{pinned}"
        print(f"\n## round {round_}: {heading} (load average before: {quiet:.2f})")
        view = View(browser, view_args, page, cpu)
        try:
            start, (server_0, browser_0) = time.monotonic(), view.cpu()
            table = run_benchmark(args)
            elapsed, (server_1, browser_1) = time.monotonic() - start, view.cpu()
        finally:
            summary = view.close()
        usage = (
            f"CPU while measured ({elapsed:.0f} s): view server {100 * (server_1 - server_0) / elapsed:.1f} % of one "
            f"CPU, its page {100 * (browser_1 - browser_0) / elapsed:.1f} %"
        )
        print(table + "\n" + summary + "\n" + usage + f"\nload average after: {os.getloadavg()[0]:.2f}\n", flush=True)


if __name__ == "__main__":
    main()
