"""The nav node's latency with and without the live view watching, and the view's own latency.

Runs `benchmarks/ros_latency.py` twice in one fresh ROS domain (loopback only): first alone,
then with `f110nav view` subscribed to the same graph and its page open in headless Chromium
(Debian's, as the browser tests use it), so DDS delivers /odom, the commands and /nav/status to
one more process and the page redraws while the node is measured. During the second run the
page measures its own odometry-to-screen latency from the probe's odometry stamps (wall clock).

    python benchmarks/view_latency.py [ros_latency.py arguments, e.g. --no-pin]
"""

from __future__ import annotations

import math
import os
import random
import re
import subprocess
import sys
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never leave loopback
os.environ["ROS_DOMAIN_ID"] = str(random.randint(120, 230))

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from tests.view.browser import CHROMIUM_FLAGS, LOCAL, chromium  # noqa: E402


def run_benchmark() -> str:
    out = subprocess.run(
        [sys.executable, str(HERE / "ros_latency.py"), *sys.argv[1:]], env=os.environ.copy(), capture_output=True,
        text=True, check=True,
    )  # fmt: skip
    return out.stdout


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


def main() -> None:
    from playwright.sync_api import sync_playwright

    print(f"load average before: {wait_for_quiet():.2f}", flush=True)
    alone = run_benchmark()
    print(f"load average between: {os.getloadavg()[0]:.2f}", flush=True)
    print("## without the view\n" + alone, flush=True)
    view = subprocess.Popen(
        [sys.executable, "-m", "f110nav.cli", "view", "--port", "0"],
        env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert view.stdout is not None
        found = re.search(r"(http://127\.0\.0\.1:\d+/)", view.stdout.readline())
        assert found, "the view printed no address"
        url = found.group(1)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium(), args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.route("**/*", lambda route: route.continue_() if LOCAL.match(route.request.url) else route.abort())
            page.goto(url)
            time.sleep(2.0)
            watched = run_benchmark()
            latency = page.evaluate("window.f110view.latency")
            frames = page.evaluate("window.f110view.frames")
            browser.close()
    finally:
        view.terminate()
        view.wait(timeout=20)
    print("## with the view connected (f110nav view + its page in headless Chromium)\n" + watched)
    print(
        f"view page: {len(latency)} odometry messages drawn in {frames} frames, odometry stamp to screen "
        f"p50 {percentile(latency, 0.5):.1f} ms, p95 {percentile(latency, 0.95):.1f} ms, "
        f"max {max(latency, default=math.nan):.1f} ms"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
