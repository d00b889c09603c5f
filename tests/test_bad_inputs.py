"""Issue 14's classes of bad input, a few cases each, through the real CLI: every case is one
line on stderr, exit code 2, no traceback, nothing on stdout, refused within 2 s, and no file
in the working folder is created, changed or removed (hashed before and after).

`benchmarks/bad_inputs.py` runs the full sweep (every class, many more cases)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import pytest

from tests.extras_blocker import BLOCKER, NO_EXTRAS

EXE = [sys.executable, "-m", "f110nav.cli"]
#: The acceptance bound on a refusal [s] (Python start-up and imports included).
REFUSAL_S = 2.0


def run(args: Sequence[str], cwd: Path, *, blocked: str = "") -> tuple[subprocess.CompletedProcess[str], float]:
    env = {**os.environ, "COLUMNS": "200"}
    command = [sys.executable, "-c", BLOCKER, blocked, *args] if blocked else [*EXE, *args]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, timeout=60, cwd=cwd, env=env, check=False)
    return done, time.perf_counter() - start


def snapshot(folder: Path) -> dict[str, str]:
    """Every file and folder under `folder` with its content's hash."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "folder"
        for p in sorted(folder.rglob("*"))
    }


def assert_refused(args: Sequence[str], cwd: Path, *names: str, blocked: str = "", startup: float = 0.0) -> str:
    """The acceptance of one case; returns the line. startup [s]: what the command must load
    before it can refuse (an extra's import), on top of REFUSAL_S."""
    before = snapshot(cwd)
    done, seconds = run(args, cwd, blocked=blocked)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, (args, done.returncode, done.stderr)
    assert len(lines) == 1, (args, done.stderr)
    assert "Traceback" not in done.stderr and done.stdout == "", (args, done.stdout)
    assert lines[0].startswith("error: "), lines
    for name in names:
        assert name in lines[0], (name, lines[0])
    assert seconds < REFUSAL_S + startup, (args, seconds, startup)
    assert snapshot(cwd) == before, args
    return lines[0]


@pytest.fixture()
def work(tmp_path: Path) -> Path:
    """A working folder with outputs already there (must stay untouched), a folder and a file
    to put things under, a good sweep spec and a manoeuvre CSV."""
    (tmp_path / "drive.png").write_bytes(b"old plot")
    (tmp_path / "maneuver.csv").write_text("t,cmd_velocity\n0,0\n0.05,0.5\n")
    (tmp_path / "car.toml").write_text("old profile\n")
    (tmp_path / "results.csv").write_text("old results\n")
    (tmp_path / "adir").mkdir()
    (tmp_path / "adir.png").mkdir()
    (tmp_path / "afile").write_text("a file\n")
    (tmp_path / "spec.toml").write_text('[sweep]\nmode = "grid"\n[axes]\ndistance = [0.5, 1.0]\n')
    return tmp_path


@pytest.fixture(scope="module")
def excitation_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real excitation log (`excite --simulate`), 7.978 m on real-car."""
    folder = tmp_path_factory.mktemp("log")
    done = subprocess.run([*EXE, "excite", "--simulate", "ex.mcap"], cwd=folder, capture_output=True, check=True)
    assert done.returncode == 0
    return folder / "ex.mcap"


# -- tracebacks ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args",
    [["drive", "2", "--seed", "-1"], ["excite", "--seed", "-1"], ["ros", "sim", "--seed", "-1"]],
)
def test_negative_seeds(work: Path, args: list[str]) -> None:
    assert_refused(args, work, "--seed", "[0, 4294967295]")


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["drive", "2", "--plot", "adir"], ["--plot", "folder"]),
        (["drive", "2", "--plot", ""], ["--plot", "folder"]),
        (["drive", "2", "--plot", "afile/x.png"], ["--plot", "is a file, not a folder"]),
        (["drive", "2", "--record", "nowhere/x.mcap"], ["--record", "does not exist"]),
        (["drive", "2", "--learned", "adir"], ["--learned", "folder"]),
        (["excite", "--out", "adir"], ["--out", "folder"]),
        (["excite", "--out", "afile/m.csv"], ["--out", "is a file"]),
        (["sweep", "spec.toml", "--out", "adir"], ["--out", "folder"]),
        (["sweep", "spec.toml", "--out", "afile/r.csv"], ["--out", "is a file"]),
        (["ros", "nav", "--record", "adir"], ["--record", "folder"]),
        (["ros", "nav", "--learned", "afile/l.toml"], ["--learned", "is a file"]),
        (["logs", "recover", "afile", "adir"], ["BROKEN", ".mcap"]),
    ],
)
def test_output_paths(work: Path, args: list[str], names: list[str]) -> None:
    assert_refused(args, work, *names)


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["identify", "{log}", "--out", "adir"], ["--out", "folder"]),
        (["identify", "{log}", "--plot", "fit.txt"], ["--plot", ".png, .svg or .pdf"]),
        (["identify", "{log}", "--out", "car.txt"], ["--out", ".toml"]),
        (["replay", "{log}", "--plot", "r.txt"], ["--plot", ".png, .svg or .pdf"]),
        (["replay", "{log}", "--plot", "adir"], ["--plot", "folder"]),
        (["identify", "{log}", "--true-distance", "0.2"], ["--true-distance", "[5.451, 16.35] m", "8.177 m"]),
        (["identify", "{log}", "--true-distance", "1000"], ["--true-distance", "got 1000"]),
        (["identify", "{log}", "--true-distance", "1e308"], ["--true-distance"]),
        (["identify", "{log}", "--true-distance", "nan"], ["--true-distance"]),
        (["replay", "missing.mcap"], ["LOG", "does not exist"]),
        (["identify", "afile"], ["LOG", ".mcap, .bag or .csv"]),
    ],
)
def test_log_tools(work: Path, excitation_log: Path, args: list[str], names: list[str]) -> None:
    line = assert_refused([a.format(log=excitation_log) for a in args], work, *names)
    assert "car profile written" not in line


def test_an_unreachable_dask_scheduler(work: Path) -> None:
    """Port 1 on loopback: nothing listens, the connection is refused at once (not after dask's
    30 s connect timeout). The refusal may take what importing dask.distributed takes on this
    machine on top of the usual bound (measured here: 2.16 s in all once on a loaded machine)."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import dask.distributed"], check=True, timeout=60)
    startup = time.perf_counter() - start
    assert_refused(
        ["sweep", "spec.toml", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:1"],
        work,
        "--scheduler",
        startup=startup,
    )


# -- missing extras, in an environment without them ------------------------------------------------
@pytest.mark.parametrize(
    ("args", "extra"),
    [
        (["drive", "2", "--record", "x.mcap"], "logs"),
        (["replay", "run.mcap"], "logs"),
        (["identify", "run.mcap"], "logs"),
        (["excite", "--simulate", "ex.mcap"], "logs"),
        (["ros", "nav"], "ros"),
        (["ros", "sim"], "ros"),
        (["ros", "goal", "1"], "ros"),
        (["ros", "status"], "ros"),
        (["ros", "param", "max_speed", "2"], "ros"),
        (["drive", "2", "--controller", "ruckig"], "ruckig"),
        (["drive", "2", "--plot", "p.png"], "plot"),
        (["sweep", "spec.toml", "--executor", "dask"], "dask"),
        (["sweep", "ruckig.toml"], "ruckig"),
        (["logs", "recover", "run.mcap", "fixed.mcap"], "logs"),
    ],
)
def test_a_missing_extra_is_named(work: Path, args: list[str], extra: str) -> None:
    (work / "run.mcap").write_bytes(b"\x89MCAP0\r\n")
    (work / "ruckig.toml").write_text('[axes]\ncontroller = ["f110nav", "ruckig"]\n')
    line = assert_refused(args, work, f"pip install 'f110nav[{extra}]'", f"`{extra}` extra", blocked=NO_EXTRAS)
    assert "ModuleNotFoundError" not in line


def test_without_extras_a_drive_still_runs_and_skips_the_default_plot(tmp_path: Path) -> None:
    done, _ = run(["drive", "1", "--json"], tmp_path, blocked=NO_EXTRAS)
    assert done.returncode == 0, done.stderr
    assert '"final_error_m"' in done.stdout
    assert not (tmp_path / "drive.png").exists()
    done, _ = run(["drive", "1"], tmp_path, blocked=NO_EXTRAS)
    assert "plot skipped: --plot needs the `plot` extra" in done.stdout
    assert "pip install 'f110nav[plot]'" in done.stdout


# -- sweeps: combinations, sizes -------------------------------------------------------------------
@pytest.mark.parametrize(
    ("spec", "names"),
    [
        (
            "[axes]\nlatency_sensor = [0.1, 1.0]\nlatency_error = [0.0, 2.0]\n",
            ["axes.latency_sensor x (1 + axes.latency_error)", "1 s x (1 + 2) = 3 s", "at most 2 s"],
        ),
        (
            '[sweep]\nmode = "random"\nsamples = 10\n[axes]\nlatency_actuation = {min = 0.5, max = 1.5}\n'
            "latency_error = {min = 0.0, max = 0.5}\n",
            ["axes.latency_actuation x (1 + axes.latency_error)"],
        ),
        ("[axes]\ndistance = [1.0]\nmax_speed = [1.0, 20.0]\n", ["axes.max_speed", "(0, 8] m/s"]),
        ("[axes]\ncontrol_rate = [5.0, 20.0]\n", ["axes.control_rate", "(10, 200] Hz"]),
        ('[axes]\npreset = ["ut-automata-exact"]\ncontrol_rate = [1500.0]\n', ["axes.control_rate", "[1, 1000] Hz"]),
        ("[axes]\ndistance = [10000.0]\nmax_speed = [0.001]\n", ["would simulate up to", "--max-sim-time"]),
        (
            "[sweep]\nrepeats = 100\n[axes]\n"
            f"distance = [{', '.join(str(0.01 * (i + 1)) for i in range(1000))}]\n"
            f"max_speed = [{', '.join(str(0.5 + 0.001 * i) for i in range(1000))}]\n",
            ["at most 10,000,000 scenarios", "1000 x 1000 x 100 = 100,000,000"],
        ),
        ("foo = 1\n", ["[sweep], [axes], [plot]"]),
    ],
)
def test_sweep_specs_are_checked_as_a_whole(work: Path, spec: str, names: list[str]) -> None:
    (work / "bad.toml").write_text(spec)
    assert_refused(["sweep", "bad.toml"], work, "bad.toml", *names)


# -- hangs: work bounds ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["drive", "2", "--max-accel", "1e-9"], ["would simulate up to", "3600 s", "--max-sim-time"]),
        (["drive", "10000", "--max-speed", "0.001"], ["would simulate up to 2e+07 s", "--max-sim-time"]),
        (["drive", "10000", "--max-speed", "0.1", "--record", "x.mcap"], ["would simulate up to 2e+05 s"]),
        (
            ["drive", "1500", "--car", "ut-automata-exact", "--rate", "600", "--record", "x.mcap"],
            ["would record up to 1.19 GB", "bound of 1 GB", "--max-output-gb"],
        ),
        (["drive", "2", "--max-sim-time", "0"], ["--max-sim-time"]),
    ],
)
def test_work_bounds(work: Path, args: list[str], names: list[str]) -> None:
    assert_refused(args, work, *names)


# -- files written before a later check ------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["excite", "--simulate", "foo.txt"], ["--simulate", ".mcap"]),
        (["drive", "2", "--record", "new.mcap", "--plot", "out.txt"], ["--plot"]),
        (["sweep", "spec.toml", "--plot", "adir.png"], ["--plot", "folder"]),
        (["drive", "2", "--plot", "p.png", "--no-plot"], ["--no-plot"]),
    ],
)
def test_nothing_is_written_before_a_later_check_fails(work: Path, args: list[str], names: list[str]) -> None:
    assert_refused(args, work, *names)


def test_identify_writes_no_profile_before_refusing_its_plot(work: Path, excitation_log: Path) -> None:
    assert_refused(["identify", str(excitation_log), "--plot", "fit.txt"], work, "--plot")


# -- accepted silently before ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["drive", "2", "--rate", "0.5"], ["--rate", "(10, 200] Hz", "command timeout is 0.1 s"]),
        (["drive", "2", "--rate", "1"], ["--rate"]),
        (["drive", "2", "--drop-rate", "1.0"], ["--drop-rate", "[0, 1)"]),
        (["drive", "2", "--burst-rate", "1"], ["--burst-rate", "[0, 1)"]),
        (["drive", "2", "--raw", "--controller", "seed-1.1"], ["--raw", "f110nav only"]),
        (["drive", "2", "--max-speed", "1e308"], ["--max-speed", "(0, 8] m/s"]),
        (["drive", "2", "--max-speed", "100"], ["--max-speed", "car.max_speed 8 m/s"]),
        (["drive", "2", "--max-accel", "1e308"], ["--max-accel", "100"]),
        (["drive", "2", "--learned", "l.toml", "--no-adapt"], ["--learned", "--adapt"]),
        (["drive", "2", "--max-sped", "2"], ["--max-sped", "did you mean --max-speed?"]),
        (["sweep", "spec.toml", "--wrkers", "2"], ["did you mean --workers?"]),
        (["ros", "sim", "--wheelbase", "-1"], ["--wheelbase", "(0, 10] m"]),
        (["ros", "sim", "--wheelbase", "0"], ["--wheelbase"]),
        (["ros", "sim", "--wheelbase", "nan"], ["--wheelbase"]),
        (["ros", "sim", "--bogus"], ["no such option --bogus"]),
        (["ros", "sim", "bogus"], ["unexpected argument 'bogus'", "--ros-args"]),
        (["ros", "nav", "--rate", "5"], ["--rate", "command timeout"]),
        (["excite", "--rate", "5"], ["--rate", "above 10 Hz"]),
    ],
)
def test_silently_accepted_before(work: Path, args: list[str], names: list[str]) -> None:
    assert_refused(args, work, *names)


@pytest.mark.parametrize(
    ("profile", "names"),
    [
        ('[speed_loop]\nmodel = "first_order"\ntau_up = 0.1\n', ["speed_loop.tau_down", "must be given"]),
        ('[speed_loop]\nmodel = "rate_limited"\n', ["speed_loop.accel"]),
        ("name = 5\n", ["name must be a string"]),
        ("car = 5\n", ["[car] must be a table"]),
        ("[faults]\ndrop_rate = 1.0\n", ["--car mine.toml: faults.drop_rate", "[0, 1)"]),
    ],
)
def test_car_profiles(work: Path, profile: str, names: list[str]) -> None:
    (work / "mine.toml").write_text(profile)
    assert_refused(["drive", "2", "--car", "mine.toml"], work, "mine.toml", *names)


# -- the highest control rate ---------------------------------------------------------------------
def test_rates_beyond_the_highest_are_refused(work: Path) -> None:
    args = ["drive", "2", "--car", "ut-automata-exact", "--rate", "1500"]
    assert_refused(args, work, "--rate", "(10, 1000] Hz", "the highest control rate")
