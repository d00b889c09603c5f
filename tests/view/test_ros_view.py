"""`f110nav view` on a live ROS 2 graph over DDS (loopback only): `ros sim` + `ros nav` + `view`
as three processes, goals sent by an observer node here, the page in headless Chromium."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="ROS 2 not installed: scripts/test.sh installs it (CI always has it)")
pytest.importorskip("f110nav_msgs.msg", reason="interfaces not built: scripts/test.sh builds them")

from tests.ros.graph import ENV, Observer, start, stop
from tests.view.browser import Browser, browser, f110nav, keep_screenshot, numbers, p95, read_url, text

__all__ = ["browser"]  # the fixture


@pytest.fixture
def observer() -> Iterator[Observer]:
    obs = Observer()
    yield obs
    obs.close()


@pytest.mark.alone  # asserts the page latency bound (p95 <= 100 ms)
def test_view_follows_ros_sim_and_nav_live_with_a_history_of_goals(
    browser: Browser, observer: Observer, tmp_path: Path
) -> None:
    # ut-automata-exact: odometry at exactly 40 Hz.
    sim = start("sim", "--car", "ut-automata-exact")
    nav = start("nav", "--car", "ut-automata-exact", "--rate", "40", "--max-speed", "1.2")
    view = f110nav("view", "--port", "0", env=ENV)
    try:
        assert view.stdout is not None
        url, _ = read_url(view.stdout)
        page = browser.page(url)
        # The view has found the nav node (its status) and its limits (parameters) before any goal.
        page.wait_for_function("window.f110view.state.status !== null", timeout=30_000)
        page.wait_for_function("window.f110view.state.limits !== null", timeout=30_000)
        assert "1.20 m/s" in text(page, "limits")
        for distance in (1.0, -0.5):
            assert observer.send_goal(distance)
            assert observer.spin_until(lambda: bool(observer.status.done), timeout=30)
        observer.spin_until(lambda: False, timeout=0.5)  # the last poses
        # Both goals done, the newest last (under load the observer may send a goal twice, and the
        # node then really starts it twice: the view shows every goal the node was given).
        shown = "window.f110view.state.goals.map(g => [g.d, g.done])"
        try:
            page.wait_for_function(
                f"(() => {{ const g = {shown}; const last = g[g.length - 1];"
                " return last && last[0] === -0.5 && last[1] && g.some(x => x[0] === 1.0 && x[1]); })()",
                timeout=10_000,
            )
        except Exception:
            raise AssertionError(f"goals shown: {page.evaluate(shown)}; history: {text(page, 'history')}") from None
        page.wait_for_timeout(1500)  # at rest the true pose is shown once a second
        assert text(page, "phase") == "done"
        assert "goal reached" in text(page, "verdict")
        history = text(page, "history")
        assert "1.000 m\tdone" in history and "-0.500 m\tdone" in history
        # The newest point is where the simulator says the car is.
        assert observer.pose is not None
        assert numbers(text(page, "true-pose"))[:2] == pytest.approx(observer.pose[:2], abs=1e-4)
        travel = page.evaluate("window.f110view.state.goals.at(-1).tru.p.at(-1)")
        assert travel == pytest.approx(-0.5, abs=2e-3)
        # Each goal has its time-optimal profile (limits read from the nav node's parameters).
        assert page.evaluate("window.f110view.state.goals.every(g => g.profile !== null)")
        latency = page.evaluate("window.f110view.latency")
        received = page.evaluate("window.f110view.received")
        keep_screenshot(page, tmp_path / "ros-view.png")
        # The history: clicking the first goal shows it again (and stops following the newest).
        first = page.evaluate("window.f110view.state.goals.find(g => g.d === 1.0 && g.done).g")
        page.click(f"#history tbody tr[data-goal='{first}']")
        page.wait_for_function("document.getElementById('goal').textContent === '1.000 m'")
        assert "goal reached" in text(page, "verdict") and not page.is_checked("#follow")
        page.check("#follow")
        page.wait_for_function("document.getElementById('goal').textContent === '-0.500 m'")
    finally:
        stop(view)
        out = stop(nav)
        stop(sim)
    assert view.returncode == 0, out
    # Odometry stamped by `ros sim` (40 Hz) to the screen, through DDS, the view node and the page.
    # About 80 moving odometry messages reach the page when the machine is quiet; the view keeps
    # one odometry message per 10 ms, the newest of a burst (a view stalled by the load around it
    # gets them in bursts), so under load fewer: enough for a p95 is what this asserts.
    assert len(latency) >= 30
    print(f"odometry to screen: {len(latency)} messages, p95 {p95(latency):.1f} ms", end=" ")
    print(f"(from the view node: {p95(received):.1f} ms)")
    assert p95(latency) <= 100.0, sorted(latency)[-20:]


def test_view_pinned_to_a_cpu_keeps_its_dds_threads_there_and_stops_on_sigterm(observer: Observer) -> None:
    """`view --cpu N`: the server's and DDS's threads all on CPU N (off a pinned node's)."""
    cpu = min(os.sched_getaffinity(0))
    view = f110nav("view", "--port", "0", "--cpu", str(cpu), env=ENV)
    assert view.stdout is not None
    read_url(view.stdout)
    tasks = Path(f"/proc/{view.pid}/task")
    deadline = time.monotonic() + 20
    while len(list(tasks.iterdir())) <= 3 and time.monotonic() < deadline:  # DDS's threads start
        time.sleep(0.05)
    threads = list(tasks.iterdir())
    assert len(threads) > 3, threads
    assert {int(t.name): os.sched_getaffinity(int(t.name)) for t in threads} == {int(t.name): {cpu} for t in threads}
    view.send_signal(signal.SIGTERM)
    assert view.wait(timeout=20) == 0
