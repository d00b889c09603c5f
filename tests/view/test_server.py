"""The view's server on 127.0.0.1: the websocket, late pages, the Host check; and the CLI's edges."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from f110nav.cli import app
from f110nav.view.server import Hub, ViewServer, dumps

aiohttp = pytest.importorskip("aiohttp", reason="the view extra: scripts/test.sh installs it (CI always has it)")


@pytest.fixture
def server() -> Iterator[ViewServer]:
    running = ViewServer(Hub({"mode": "live", "source": "test"}), host="127.0.0.1", port=0)
    running.start()
    try:
        yield running
    finally:
        running.stop()


async def _read(url: str, count: int) -> list[dict[str, object]]:
    async with aiohttp.ClientSession() as session, session.ws_connect(url + "ws") as ws:
        return [json.loads((await ws.receive(timeout=5)).data) for _ in range(count)]


def test_a_page_gets_the_history_then_every_new_item_once(server: ViewServer) -> None:
    server.hub.publish([{"k": "cmd", "T": 0.0, "g": 0, "t": 0.0, "v": 1.0, "c": 0.0}])

    async def scenario() -> tuple[list[dict[str, object]], list[dict[str, object]]]:
        async with aiohttp.ClientSession() as session, session.ws_connect(server.url + "ws") as ws:
            first = [json.loads((await ws.receive(timeout=5)).data) for _ in range(2)]
            # Published from another thread, as a drive or a ROS callback does.
            threading.Thread(
                target=server.hub.publish, args=([{"k": "cmd", "T": 0.05, "g": 0, "t": 0.05, "v": 0.5, "c": 0.0}],)
            ).start()
            later = json.loads((await ws.receive(timeout=5)).data)
            return first, [later]

    (hello, history), (live,) = asyncio.run(scenario())
    assert hello == {"type": "hello", "mode": "live", "source": "test"}
    assert history == {"type": "items", "items": [{"k": "cmd", "T": 0.0, "g": 0, "t": 0.0, "v": 1.0, "c": 0.0}]}
    assert live["items"] == [{"k": "cmd", "T": 0.05, "g": 0, "t": 0.05, "v": 0.5, "c": 0.0}]
    # A page that connects afterwards sees both, in order (a drive that ended stays on screen).
    _, late = asyncio.run(_read(server.url, 2))
    items: Any = late["items"]
    assert [i["v"] for i in items] == [1.0, 0.5]


def test_the_page_and_its_plot_library_are_served_from_the_package(server: ViewServer) -> None:
    async def fetch(path: str, headers: dict[str, str] | None = None) -> tuple[int, str]:
        async with aiohttp.ClientSession() as session, session.get(server.url + path, headers=headers) as response:
            return response.status, await response.text()

    status, page = asyncio.run(fetch(""))
    assert status == 200 and "/static/vendor/uplot/uPlot.iife.min.js" in page and "http" not in page.split("<body>")[1]
    status, library = asyncio.run(fetch("static/vendor/uplot/uPlot.iife.min.js"))
    assert status == 200 and "uPlot" in library
    status, license_text = asyncio.run(fetch("static/vendor/uplot/LICENSE"))
    assert status == 200 and "MIT License" in license_text
    assert asyncio.run(fetch("static/../server.py"))[0] == 404
    # DNS rebinding: a page served under another name must not read the drive.
    assert asyncio.run(fetch("history.json", {"Host": "attacker.example:80"}))[0] == 403

    async def socket_from(origin: str) -> int:
        async with aiohttp.ClientSession() as session:
            try:
                async with session.ws_connect(server.url + "ws", headers={"Origin": origin}):
                    return 101
            except aiohttp.WSServerHandshakeError as error:
                return int(error.status)

    assert asyncio.run(socket_from("https://attacker.example")) == 403  # another web site's page
    assert asyncio.run(socket_from(server.url.rstrip("/"))) == 101  # our own page
    status, history = asyncio.run(fetch("history.json"))
    assert status == 200 and json.loads(history)["mode"] == "live"


def test_non_finite_numbers_go_out_as_null() -> None:
    assert json.loads(dumps({"items": [{"v": float("nan"), "w": [float("inf"), 1.0]}]})) == {
        "items": [{"v": None, "w": [None, 1.0]}]
    }


def test_view_refuses_bad_input_with_one_line(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["view", str(tmp_path / "missing.mcap")])
    assert result.exit_code == 2 and "no such file" in result.output
    result = runner.invoke(app, ["view", "--port", "70000"])
    assert result.exit_code == 2 and "--port must be" in result.output
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    result = runner.invoke(app, ["view", str(bad), "--port", "0"])
    assert result.exit_code == 2 and "cannot show" in result.output and "not a log CSV" in result.output


def test_a_host_beyond_loopback_is_warned_about(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import f110nav.view.app as view_app

    served: list[str] = []
    monkeypatch.setattr(view_app, "serve_log", lambda path, *, host, **_: served.append(host))
    log = tmp_path / "run.csv"
    log.write_text("t_cmd,cmd_velocity,t_odom,odom_x,odom_y,odom_theta,odom_speed\n0,0,0,0,0,0,0\n")
    result = CliRunner().invoke(app, ["view", str(log), "--host", "0.0.0.0"])  # not bound: serve_log is replaced
    assert result.exit_code == 0 and served == ["0.0.0.0"]
    assert "warning" in result.output and "reachable from other machines" in result.output
    assert view_app.exposure_warning("127.0.0.1") is None and view_app.exposure_warning("::1") is None
    assert view_app.exposure_warning("192.168.1.20") is not None


@pytest.mark.parametrize("args", [["view"], ["drive", "1", "--view", "--no-plot"]])
def test_without_the_extra_it_says_what_to_install(args: list[str]) -> None:
    code = (
        f"import sys; sys.modules['aiohttp'] = None; sys.argv = ['f110nav', *{args!r}]\n"
        "from f110nav.cli import main\nmain()"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'f110nav[view]'" in lines[0], out.stderr


def test_the_view_yields_the_cpu(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """`view` lowers its own priority (10 by default, --nice N), with --idle runs in SCHED_IDLE
    and with --cpu N on that CPU alone, before its server starts a thread, so a car's nodes on
    the same machine come first; a value out of range is refused by name, before anything is
    served."""
    import f110nav.view.app as view_app

    log = tmp_path / "run.csv"
    log.write_text("t_cmd,cmd_velocity,t_odom,odom_x,odom_y,odom_theta,odom_speed\n0,0,0,0,0,0,0\n")
    code = (
        "import os, sys\nimport f110nav.view.app as a\nbase = os.nice(0)\n"
        "def served(*args, **kwargs):\n"
        "    print('niceness', os.nice(0) - base, 'idle', os.sched_getscheduler(0) == os.SCHED_IDLE,\n"
        "          'cpus', sorted(os.sched_getaffinity(0)))\n"
        "    raise SystemExit(0)\n"
        "a.start_server = served\n"
        "sys.argv = ['f110nav', 'view', *sys.argv[1:]]\nfrom f110nav.cli import main\nmain()"
    )
    base = os.nice(0)
    allowed = sorted(os.sched_getaffinity(0))
    last = allowed[-1]
    cases: tuple[tuple[list[str], int, bool, list[int]], ...] = (
        ([], 10, False, allowed),
        (["--nice", "3", "--idle"], 3, True, allowed),
        (["--nice", "0", "--no-idle", "--cpu", str(last)], 0, False, [last]),
    )
    for args, expected, idle, cpus in cases:
        out = subprocess.run([sys.executable, "-c", code, str(log), *args], capture_output=True, text=True, timeout=60)
        shown = f"niceness {min(expected, 19 - base)} idle {idle} cpus {cpus}"
        assert out.returncode == 0 and shown in out.stdout, out.stdout + out.stderr
    assert os.sched_getscheduler(0) != os.SCHED_IDLE  # the test's own process is untouched
    served: list[str] = []
    monkeypatch.setattr(view_app, "start_server", lambda *args, **kwargs: served.append("served"))
    result = CliRunner().invoke(app, ["view", str(log), "--nice", "20"])
    assert result.exit_code == 2 and "--nice must be a whole number in [0, 19], got 20" in result.output
    assert served == [] and os.nice(0) == base
    result = CliRunner().invoke(app, ["view", str(log), "--cpu", "9999"])
    assert result.exit_code == 2 and result.output.strip().splitlines() == [
        f"error: --cpu must be one of the CPUs this process may use ({', '.join(map(str, allowed))}), got 9999"
    ]
    assert served == [] and sorted(os.sched_getaffinity(0)) == allowed
