"""The README runs as written: its Python and shell snippets, its sweep spec, its figure and its
Layout block, each checked against the real code (snippets run in a fresh folder, through this
environment's `f110nav`: the one `scripts/test.sh` installed with the README's extras).

What is not run here, and why (the only exceptions):
- `python3 -m venv .venv && .venv/bin/pip install -e ...`: this environment is that venv (the
  rest of the line, `f110nav drive 2 --max-speed 1`, runs);
- `./scripts/test.sh`: the suite this test is part of;
- `f110nav ros sim` and `f110nav ros nav --goal 2 --max-speed 1`, two terminals with DDS: the same
  two nodes drive 2 m in tests/ros/test_ros_graph.py (test_drives_two_metres_over_dds_and_stops_within_2_mm);
- `f110nav ros goal 2 --wait`, the third terminal of the tools' recipe: tests/ros/test_tools.py runs
  `ros sim`, `ros nav` and `ros goal ... --wait` so (test_goal_wait_drives_the_car_and_status_prints_each_change_once);
- `f110nav drive 5 --view`, `f110nav view` and `f110nav view run.mcap`: each serves its page until
  Ctrl-C; tests/view/test_browser.py runs the first and the last with headless Chromium watching
  (test_drive_view_shows_the_drive_live_and_keeps_it_on_screen, test_a_recorded_drive_replays_with_a_time_slider)
  and tests/view/test_ros_view.py the second against `ros sim` + `ros nav` over DDS.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BIN = Path(sys.executable).parent
SKIPPED = (
    "python3 -m venv", "/pip install", "./scripts/test.sh", "f110nav ros sim", "f110nav ros nav", "f110nav ros goal",
    "--view", "f110nav view",
)  # fmt: skip

#: Stand-ins for what a snippet leaves to its reader, keyed by a line of the snippet: the API
#: snippet's odometry callback values, and the gym the CSV example logs.
PRELUDES = {
    "nav.update_odometry(loc=(x, y)": "x, y, theta, vx, vy, omega, t, now = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0\n",
    "obs, t = env.reset(), 0.0": """
from types import SimpleNamespace as NS
class Env:  # a car that goes exactly the commanded speed, 20 Hz
    dt = 0.05
    def reset(self):
        self.x = 0.0
        return NS(x=0.0, y=0.0, theta=0.0, speed=0.0)
    def step(self, action):
        self.x += action.speed * self.dt
        return NS(x=self.x, y=0.0, theta=0.0, speed=action.speed)
env = Env()
actions = [NS(speed=v) for v in [0.0] * 10 + [0.5] * 40 + [0.0] * 20]
""",
}


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README, flags=re.DOTALL)


def env() -> dict[str, str]:
    return {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "COLUMNS": "200", "MPLBACKEND": "Agg"}


def sh(line: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    line = line.replace(".venv/bin/", f"{BIN}/")
    return subprocess.run(line, shell=True, cwd=cwd, env=env(), capture_output=True, text=True, timeout=600)


def commands(block: str) -> list[str]:
    """The block's command lines, comments cut (`  # ...`), `a && b` split."""
    out = []
    for raw in block.splitlines():
        line = re.split(r"\s+#\s", raw, maxsplit=1)[0].strip()
        if line and not line.startswith("#"):
            out += [part.strip() for part in line.split("&&")]
    return out


def test_the_readme_has_the_snippets_this_test_runs() -> None:
    assert len(blocks("python")) == 3
    assert len(blocks("bash")) == 5
    assert len(blocks("toml")) == 1


@pytest.mark.parametrize("index", range(len(blocks("python"))))
def test_python_snippets_run(index: int, tmp_path: Path) -> None:
    code = blocks("python")[index]
    prelude = "".join(text for key, text in PRELUDES.items() if key in code)
    done = subprocess.run(
        [sys.executable, "-c", prelude + code], cwd=tmp_path, env=env(), capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    if "gym.csv" in code:  # the log it writes is one f110nav reads, command and odometry apart
        from f110nav.logs.io import read_drive_log

        log = read_drive_log(tmp_path / "gym.csv")
        assert log.command_time.size == 70 and len(log.odometry) == 71
    if "run_drive" in code:  # the simulator snippet: real-car told its profile stops on the goal
        summary = eval(done.stdout.strip(), {"inf": float("inf"), "nan": float("nan")})
        assert abs(summary["final_error_m"]) < 2e-3, summary


@pytest.mark.parametrize("index", range(len(blocks("bash"))))
def test_shell_snippets_run(index: int, tmp_path: Path) -> None:
    lines = commands(blocks("bash")[index])
    ran = 0
    for line in lines:
        if any(skip in line for skip in SKIPPED):
            continue
        if line.startswith("export "):
            continue  # loopback DDS: tests/conftest.py sets it for every process already
        if "logs recover killed.mcap" in line:
            # A recording that was never closed: the run's file cut mid-record, as a SIGKILL leaves it.
            data = (tmp_path / "run.mcap").read_bytes()
            (tmp_path / "killed.mcap").write_bytes(data[: len(data) // 2])
        done = sh(line, tmp_path)
        assert done.returncode == 0, (line, done.stderr[-2000:])
        ran += 1
    # Only two blocks run wholly elsewhere (see the module's docstring): the suite, and the view.
    assert ran >= 1 or lines == ["./scripts/test.sh"] or lines[0].endswith("pip install -e '.[view]'"), lines
    if any("identify ex.mcap" in line for line in lines):
        assert "dead time" in (tmp_path / "car.toml").read_text() or (tmp_path / "car.toml").stat().st_size > 100
        assert (tmp_path / "fit.png").read_bytes()[:4] == b"\x89PNG"


def test_the_sweep_spec_runs_with_the_command_the_readme_gives(tmp_path: Path) -> None:
    (tmp_path / "spec.toml").write_text(blocks("toml")[0])
    done = sh("f110nav sweep spec.toml --out results.csv --plot heatmap.png", tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = (tmp_path / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 * 3 * 3 * 4  # controllers x distances x latency errors x repeats
    assert (tmp_path / "heatmap.png").read_bytes()[:4] == b"\x89PNG"


def test_every_drive_option_in_the_synopsis_exists(tmp_path: Path) -> None:
    synopsis = next(b for b in blocks("text") if b.startswith("f110nav drive DISTANCE"))
    help_text = sh("f110nav drive --help", tmp_path).stdout
    for option in set(re.findall(r"--[a-z][a-z-]+", synopsis)):
        assert option in help_text, option


def test_the_figure_is_in_the_repo_and_its_caption_is_what_its_command_gives(tmp_path: Path) -> None:
    assert "](docs/drive.png)" in README
    assert (ROOT / "docs" / "drive.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    caption = re.search(r"\*`(f110nav drive [^`]*)`:(.*?)\*\n", README, flags=re.DOTALL)
    assert caption is not None
    command = caption.group(1).replace("--plot docs/drive.png", "--no-plot --json")
    data = json.loads(sh(command, tmp_path).stdout)
    assert f"error {abs(data['final_error_m']) * 1e6:.1f} µm" in caption.group(2)
    assert f"{data['excess_time_s']:.3f} s after T*" in caption.group(2)
    assert f"this car's is {data['dead_time_s']:.2f} s" in caption.group(2)


def test_the_layout_block_matches_the_tree() -> None:
    section = README[README.index("## Layout") :]
    layout = next(b for b in blocks("text") if b.startswith("src/f110nav/"))
    assert layout in section
    package = ROOT / "src" / "f110nav"
    entries = re.findall(r"^  ([a-z_]+(?:\.py|/))", layout, flags=re.MULTILINE)
    entries += re.findall(r"(?<=\S) {2,}([a-z_]+\.py)\s", layout)  # two to a line
    assert len(entries) == len(set(entries)), entries  # nothing listed twice
    real = {e.name + ("/" if e.is_dir() else "") for e in package.iterdir() if not e.name.startswith("__")}
    assert set(entries) == real
    words = set(re.findall(r"\w+", layout))
    for folder in ("core", "sim", "sweep", "logs", "ros", "baselines"):
        for module in (package / folder).glob("*.py"):
            if module.stem != "__init__" and folder in ("core", "baselines"):
                assert module.stem in words, f"{folder}/{module.name}"
    tops = re.findall(r"^([a-z]+/)", layout, flags=re.MULTILINE)
    assert all((ROOT / top).exists() for top in tops), tops
    for bench in (ROOT / "benchmarks").glob("*.py"):
        assert bench.stem in words, bench.name
