"""What `f110nav view` and `f110nav drive --view` run: a server, a source, and waiting for Ctrl-C.

Kept out of cli.py so the command line stays a thin wrapper; everything here needs the `view`
extra except `require`, which says how to get it.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from f110nav.core.limits import MotionLimits
from f110nav.view.sources import DriveFeed, Fanout

#: The port tried first (a stable address for a browser tab kept open); any free one if taken.
DEFAULT_PORT = 8110
EXTRA_HINT = "pip install 'f110nav[view]'"


class MissingExtraError(RuntimeError):
    """The `view` extra (aiohttp) is not installed; the message says how to install it."""


def require() -> None:
    try:
        import aiohttp  # noqa: F401
    except ImportError:
        raise MissingExtraError(f"needs aiohttp: {EXTRA_HINT}") from None


def exposure_warning(host: str) -> str | None:
    """The warning to print when the page is served beyond this machine (None on loopback)."""
    import ipaddress

    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: it may resolve to anything
        loopback = False
    if loopback:
        return None
    return (
        f"--host {host}: the view is reachable from other machines on your network, without any "
        "authentication (it only shows, it cannot drive the car); use 127.0.0.1 unless you mean it"
    )


def yield_cpu(nice: int, idle: bool, warn: Callable[[str], None], cpu: int | None = None) -> None:
    """Lower this process's CPU priority by `nice` (0 keeps it) and, with `idle`, put it in
    Linux's SCHED_IDLE class (it then runs only on CPU time no normal process wants: a node
    woken by a message preempts it at once, where a niced view still delays it), and pin it to
    `cpu` (None: any), before the server's and DDS's threads start (threads inherit all three);
    `warn` if `idle` cannot be had."""
    if cpu is not None:
        from f110nav.cpu import pin_process

        pin_process(cpu)
    if nice:
        os.nice(nice)
    if not idle:
        return
    if not hasattr(os, "sched_setscheduler"):
        warn("--idle needs Linux's SCHED_IDLE; the view runs at its niceness only")
        return
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except OSError as error:
        warn(f"--idle: SCHED_IDLE refused ({error.strerror}); the view runs at its niceness only")


def start_server(hello: dict[str, Any], *, host: str, port: int | None) -> Any:
    """A running ViewServer (on `port`, or DEFAULT_PORT else a free one); OSError if it cannot listen."""
    from f110nav.view.server import Hub, ViewServer

    hub = Hub(hello)
    if port is not None:
        server = ViewServer(hub, host=host, port=port)
        server.start()
        return server
    try:
        server = ViewServer(hub, host=host, port=DEFAULT_PORT)
        server.start()
    except OSError:
        server = ViewServer(hub, host=host, port=0)
        server.start()
    return server


class StopSignals:
    """SIGINT and SIGTERM set `stopped` while in this block (installed before the address is
    printed, so a signal that follows it always ends the view cleanly, exit code 0)."""

    def __init__(self) -> None:
        self.stopped = threading.Event()
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, lambda *_: self.stopped.set())
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def wait(self) -> None:
        while not self.stopped.wait(0.2):
            pass


class DriveView:
    """`drive --view`: a server, and the observer that feeds it while the drive runs in real time."""

    def __init__(
        self, *, limits: MotionLimits, title: str, host: str, port: int | None, say: Callable[[str], None]
    ) -> None:
        self.server = start_server({"mode": "live", "source": title}, host=host, port=port)
        self.feed = DriveFeed(self.server.hub, limits=limits)
        self._say = say

    def wait_for_page(self, timeout: float) -> None:
        """Give a person the time to open the page, so the drive is seen from its start."""
        self._say(f"view: {self.server.url} (the drive starts when the page connects, or in {timeout:g} s)")
        self.server.hub.connected.wait(timeout)

    def observer(self, other: Any = None) -> Any:
        return Fanout(other, self.feed)

    def finish(self, result: Any) -> None:
        error = result.final_error_m
        if not math.isfinite(error):
            text = "drive ended"
        else:
            verdict = "done" if result.completed else "not done"
            text = (
                f"stopped {abs(error) * 1000:.3f} mm {'short of' if error > 0 else 'past'} the goal, at rest after "
                f"{result.time_s:.2f} s (T* {result.optimal_time_s:.2f} s), {verdict}"
            )
        self.feed.end(text)

    def hold(self) -> None:
        """Keep the page up (the drive stays on screen) until Ctrl-C."""
        with StopSignals() as signals:
            self._say(f"view: the drive stays on {self.server.url} until Ctrl-C")
            try:
                signals.wait()
            finally:
                time.sleep(0.05)
                self.server.stop()


def serve_log(
    path: Path,
    *,
    host: str,
    port: int | None,
    say: Callable[[str], None],
    nice: int = 0,
    idle: bool = False,
    cpu: int | None = None,
    warn: Callable[[str], None] = print,
) -> None:
    """`view run.mcap`: the whole recording, with a time slider, until Ctrl-C."""
    from f110nav.view.sources import read_log

    items, describe = read_log(path)
    yield_cpu(nice, idle, warn, cpu)
    with StopSignals() as signals:
        server = start_server({"mode": "replay", **describe}, host=host, port=port)
        server.hub.publish(items)
        say(f"view: {server.url} ({len(items)} items from {path}; Ctrl-C to stop)")
        try:
            signals.wait()
        finally:
            server.stop()


def serve_ros(
    *,
    host: str,
    port: int | None,
    nav_node: str,
    wheelbase: float,
    args: list[str],
    say: Callable[[str], None],
    nice: int = 0,
    idle: bool = False,
    cpu: int | None = None,
    warn: Callable[[str], None] = print,
) -> None:
    """`view`: a live ROS 2 graph, until Ctrl-C."""
    from f110nav.view.ros_source import run_ros_view

    yield_cpu(nice, idle, warn, cpu)

    with StopSignals() as signals:
        server = start_server({"mode": "live", "source": f"ROS 2 ({nav_node})"}, host=host, port=port)
        say(
            f"view: {server.url} (listening to /odom, /nav/status, /sim/true_pose and the drive topics; Ctrl-C to stop)"
        )
        try:
            run_ros_view(server.hub, nav_node=nav_node, wheelbase=wheelbase, args=args, stop=signals.stopped)
        finally:
            server.stop()
