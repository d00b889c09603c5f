"""The view in a real browser (headless Chromium): `drive --view` live, and a log replayed.

What is asserted is what a person sees: the status text, the goal reached, the plot's last point
where the recorded true pose says the car is, and how late odometry reaches the screen.
"""

from __future__ import annotations

import json
import math
import os
import signal
from pathlib import Path
from typing import Any

import pytest

from tests.view.browser import Browser, browser, f110nav, keep_screenshot, numbers, p95, read_url, text

__all__ = ["browser"]  # the fixture

ENV = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def recorded_true_poses(path: Path) -> list[tuple[float, float, float, float]]:
    """(stamp [s, log time], x, y, theta) of every /sim/true_pose in an f110nav recording."""
    from rosbags.highlevel import AnyReader

    from f110nav.logs.recorder import typestore

    poses = []
    with AnyReader([path], default_typestore=typestore()) as reader:
        wanted = [c for c in reader.connections if c.topic == "/sim/true_pose"]
        for connection, _, raw in reader.messages(connections=wanted):
            msg: Any = reader.deserialize(raw, connection.msgtype)
            q = msg.pose.orientation
            yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            poses.append((stamp, msg.pose.position.x, msg.pose.position.y, yaw))
    return poses


def in_goal_frame(
    pose: tuple[float, float, float, float], start: tuple[float, float, float, float]
) -> tuple[float, float]:
    _, x, y, _ = pose
    _, x0, y0, theta0 = start
    c, s = math.cos(theta0), math.sin(theta0)
    return c * (x - x0) + s * (y - y0), -s * (x - x0) + c * (y - y0)


def last_plot_point(page: Any, plot: str, series: int) -> Any:
    return page.evaluate(
        f"""() => {{
        const d = window.f110view.plots.{plot}.data[{series}];
        if (window.f110view.plots.{plot}.mode === 2) return [d[0][d[0].length - 1], d[1][d[1].length - 1]];
        const xs = window.f110view.plots.{plot}.data[0];
        for (let i = d.length - 1; i >= 0; i--) if (d[i] !== null && d[i] !== undefined) return [xs[i], d[i]];
        return null;
    }}"""
    )


@pytest.mark.alone  # asserts the page latency bound (p95 <= 100 ms)
def test_drive_view_shows_the_drive_live_and_keeps_it_on_screen(browser: Browser, tmp_path: Path) -> None:
    record = tmp_path / "run.mcap"
    drive = f110nav(
        *("drive", "5", "--view", "--car", "ut-automata-exact", "--rate", "40", "--max-speed", "1.5"),
        *("--record", str(record), "--no-plot", "--json"),
        env=ENV,
    )
    try:
        assert drive.stderr is not None
        url, _ = read_url(drive.stderr)
        page = browser.page(url)
        # Live: the page connected before the drive started, so it sees it move.
        page.wait_for_function("window.f110view.state.goals.length === 1", timeout=20_000)
        page.wait_for_function("['accelerate', 'cruise'].includes(window.f110view.state.status.phase)")
        page.wait_for_function(
            "document.getElementById('verdict').textContent.includes('goal reached')", timeout=30_000
        )
        page.wait_for_function("window.f110view.state.ended !== null", timeout=20_000)
        page.wait_for_timeout(200)  # a frame or two
        assert text(page, "phase") == "done"
        assert text(page, "reason") == "at rest at the goal"
        assert text(page, "goal") == "5.000 m"
        assert "stopped" in text(page, "notes") and ", done" in text(page, "notes")
        assert "1.50 m/s" in text(page, "limits")
        latency = page.evaluate("window.f110view.latency")
        keep_screenshot(page, tmp_path / "drive-view.png")
    finally:
        drive.send_signal(signal.SIGINT)
        out, err = drive.communicate(timeout=20)
    assert drive.returncode == 0, err
    summary = json.loads(out)
    assert summary["completed"] and abs(summary["final_error_m"]) < 1e-3

    # The plot's last point is the recorded true pose, in the frame of the pose at the goal.
    poses = recorded_true_poses(record)
    start = next(p for p in poses if p[0] >= 100.0 - 1e-9)  # the goal's tick: simulator time 0 (+ the log epoch)
    x, y = last_plot_point(page, "path", 4)
    assert (x, y) == pytest.approx(in_goal_frame(poses[-1], start), abs=1e-9)
    _, travel = last_plot_point(page, "position", 5)
    assert travel == pytest.approx(5.0 - summary["final_error_m"], abs=1e-6)
    assert numbers(text(page, "true-pose"))[:2] == pytest.approx(poses[-1][1:3], abs=1e-4)
    # Odometry (40 Hz) to screen, from each message's stamp.
    assert len(latency) >= 120  # 3.7 s moving at 40 Hz; at rest thinned to one a second
    print(f"odometry to screen: {len(latency)} messages, p95 {p95(latency):.1f} ms")
    assert p95(latency) <= 100.0, sorted(latency)[-20:]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "drive.mcap"
    drive = f110nav("drive", "2", "--record", str(path), "--no-plot", "--json", env=ENV)
    _, err = drive.communicate(timeout=120)
    assert drive.returncode == 0, err
    return path


def test_a_recorded_drive_replays_with_a_time_slider(browser: Browser, recording: Path, tmp_path: Path) -> None:
    view = f110nav("view", str(recording), "--port", "0", env=ENV)
    try:
        assert view.stdout is not None
        url, _ = read_url(view.stdout)
        page = browser.page(url)
        page.wait_for_function("document.getElementById('phase').textContent === 'done'", timeout=20_000)
        poses = recorded_true_poses(recording)
        assert numbers(text(page, "true-pose"))[:2] == pytest.approx(poses[-1][1:3], abs=1e-4)
        assert text(page, "cursor") == "the whole log"

        def slide(to: int) -> tuple[str, float]:
            page.fill("#slider", str(to))
            page.dispatch_event("#slider", "input")
            page.wait_for_timeout(100)
            return text(page, "phase"), last_plot_point(page, "position", 5)[1]

        middle_phase, middle = slide(400)
        assert middle_phase in ("accelerate", "cruise", "brake")
        assert 0.1 < middle < 1.9
        assert " s of " in text(page, "cursor")
        assert text(page, "verdict") == ""
        _, later = slide(600)
        assert later > middle
        end_phase, end = slide(1000)
        assert end_phase == "done" and "goal reached" in text(page, "verdict")
        start = next(p for p in poses if p[0] >= 100.0 - 1e-9)
        assert end == pytest.approx(in_goal_frame(poses[-1], start)[0], abs=1e-9)
        keep_screenshot(page, tmp_path / "replay.png")
    finally:
        view.send_signal(signal.SIGINT)
        view.communicate(timeout=20)
    assert view.returncode == 0
