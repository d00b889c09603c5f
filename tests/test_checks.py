"""f110nav.checks and what the CLI shows: help texts with their units and extra names, the work
estimates against real recordings, the rate bound against real drives, the progress bar."""

from __future__ import annotations

import json
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import pytest

from f110nav import checks
from f110nav.core.limits import MotionLimits
from f110nav.errors import ConfigError
from f110nav.sim import load_car, navigation_for, run_drive

EXE = [sys.executable, "-m", "f110nav.cli"]


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "1000"}  # wide: no help line is wrapped
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=120, cwd=cwd, env=env, check=False)


def flat(text: str) -> str:
    """Help as words: rich's box drawing gone, whitespace squeezed."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


@pytest.mark.parametrize(
    ("command", "shown"),
    [
        (
            ["drive"],
            [
                "[m/s]",
                "[m/s^2]",
                "[1/m]",
                "[Hz]",
                "[s]",
                "[m]",
                "[ruckig] extra",
                "[logs] extra",
                "[plot] extra",
                "[0, 2^32 - 1]",
                "[0, 1)",
                "[GB]",
            ],
        ),
        (["excite"], ["[Hz]", "[logs] extra", "[0, 2^32 - 1]"]),
        (["identify"], ["[m]", "[logs] extra", "[plot] extra"]),
        (["replay"], ["[m]", "[m/s]", "[m/s^2]", "[Hz]", "[1/m]", "[logs] extra", "[plot] extra"]),
        (["sweep"], ["[sweep], [axes], [plot] tables", "[dask] extra", "[plot] extra", "[1, 256]", "[s]"]),
        (["logs", "recover"], [".mcap"]),
        (["ros", "nav"], ["[m/s]", "[m/s^2]", "[Hz]", "[1/m]", "[m]", "[logs] extra"]),
        (["ros", "sim"], ["[m]", "(0, 10]", "[0, 2^32 - 1]"]),
    ],
)
def test_help_shows_units_and_extras_as_written(command: list[str], shown: list[str]) -> None:
    done = cli(*command, "--help")
    assert done.returncode == 0, done.stderr
    text = flat(done.stdout)
    for item in shown:
        assert item in text, (item, text)


def test_errors_show_brackets_as_written(tmp_path: Path) -> None:
    (tmp_path / "bad.toml").write_text("[x]\n")
    done = cli("sweep", "bad.toml", cwd=tmp_path)
    assert "x must be one of the tables [sweep], [axes], [plot], got 'x'" in done.stderr
    (tmp_path / "car.toml").write_text("odometry = 1\n")
    done = cli("drive", "1", "--car", "car.toml", cwd=tmp_path)
    assert "car.toml: [odometry] must be a table, got 1" in done.stderr


# -- work estimates --------------------------------------------------------------------------------
def test_the_recording_estimate_holds_real_recordings(tmp_path: Path) -> None:
    from collections import Counter

    from mcap.reader import make_reader

    for rate in ("20", "200"):
        record = tmp_path / f"r{rate}.mcap"
        done = cli("drive", "3", "--rate", rate, "--car", "ut-automata-exact", "--no-plot", "--json",
                   "--record", str(record))  # fmt: skip
        assert done.returncode == 0, done.stderr
        with record.open("rb") as handle:
            topics = Counter(channel.topic for _, channel, _ in make_reader(handle).iter_messages())
        size = record.stat().st_size
        modelled = 16_384 + topics["/odom"] * checks.ODOM_BYTES + topics["/nav/status"] * checks.TICK_BYTES
        assert 0.9 * size <= modelled <= 1.25 * size, (rate, size, modelled, topics)
        car = load_car("ut-automata-exact")
        work = checks.drive_work(3.0, MotionLimits(1.0, 4.0, 4.0), car, float(rate))
        assert work.record_bytes >= size  # the bound is the run's longest: never below what it writes
        seconds = topics["/nav/status"] / float(rate)
        assert seconds <= work.sim_time_s


def test_the_simulated_time_bound_is_the_run_drive_time_limit() -> None:
    car = load_car("ut-automata")
    limits = MotionLimits(0.5, 1.0, 1.0)
    work = checks.drive_work(100.0, limits, car, 20.0)
    assert work.optimal_time_s == pytest.approx(200.5)
    assert work.sim_time_s == pytest.approx(12 * 0.05 + 2 * 200.5 + 5.0)  # 12 warm-up periods: 0.555 s rounded up
    with pytest.raises(checks.Refused, match=r"would simulate up to 406\.6 s"):
        checks.check_work("drive", work, max_sim_time=400.0, max_output_gb=1.0, recording=False)
    checks.check_work("drive", work, max_sim_time=410.0, max_output_gb=1.0, recording=True)


# -- the rate the law respects ---------------------------------------------------------------------
@pytest.mark.parametrize("decel", [4.0, 1.0])
def test_above_the_old_rate_bound_the_law_keeps_the_deceleration_limit(decel: float) -> None:
    """Real drives on the exact car, at and well above the rate where a stop at once used to
    brake beyond the limit (1.05 x: 2 of 12 drives did, 1.3 x: 9 of 12): none does now."""
    car = load_car("ut-automata-exact")
    limits = MotionLimits(1.0, 4.0, decel)
    bound = checks.law_max_rate(decel)
    assert checks.rate_range(car, decel, "f110nav")[1] == 1000.0
    for rate in (bound, 1.05 * bound, 1.3 * bound):
        peaks = [
            run_drive(
                navigation_for(car, limits, rate), car, distance=d, limits=limits, control_rate=rate
            ).max_decel_mps2
            for d in (0.1, 0.2, 0.3, 0.4, 0.5)
        ]
        assert max(peaks) <= decel * 1.01, (rate, peaks)


def test_rates_on_the_ut_plant_stop_at_its_tick_rate() -> None:
    car = load_car("ut-automata")
    assert checks.rate_range(car, 4.0, "f110nav") == (10.0, 200.0, "ut-automata takes one command per 5 ms tick")
    assert checks.rate_range(car, 4.0, "f110nav", simulated=False)[1] == 1000.0
    assert checks.rate_range(car, 100.0, "seed-1.1", simulated=False)[1] == 1000.0


# -- progress --------------------------------------------------------------------------------------
def test_a_long_drive_shows_progress_and_json_does_not(tmp_path: Path) -> None:
    done = cli("drive", "600", "--no-plot", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "drive 600 m (simulated s)" in done.stderr and "100%" in done.stderr
    done = cli("drive", "600", "--no-plot", "--json", cwd=tmp_path)
    assert done.returncode == 0 and done.stderr == ""
    assert json.loads(done.stdout)["completed"] is True
    done = cli("drive", "2", "--no-plot", cwd=tmp_path)  # well under 2 s: no bar
    assert "simulated s" not in done.stderr


# -- errors cross process boundaries whole ---------------------------------------------------------
def test_every_error_type_pickles() -> None:
    from f110nav.logs.identify import IdentificationError
    from f110nav.logs.io import LogError
    from f110nav.logs.recover import RecoveryError
    from f110nav.ros.interfaces import InterfaceBuildError

    error = pickle.loads(pickle.dumps(ConfigError("axes.distance[1]", "a finite number", "x")))
    assert (error.field, error.allowed, error.value, str(error)) == (
        "axes.distance[1]", "a finite number", "x", "axes.distance[1] must be a finite number, got 'x'"
    )  # fmt: skip
    for kind in (checks.Refused, LogError, IdentificationError, RecoveryError, InterfaceBuildError):
        assert str(pickle.loads(pickle.dumps(kind("one line")))) == "one line"


def test_output_checks() -> None:
    with pytest.raises(checks.Refused, match=r"must end in \.png, \.svg or \.pdf"):
        checks.output_file("--plot", Path("x.txt"), checks.PLOT_SUFFIXES)
    with pytest.raises(checks.Refused, match="that is a folder"):
        checks.output_file("--plot", Path(), checks.PLOT_SUFFIXES)
    with pytest.raises(checks.Refused, match="--b and --a must be different files"):
        checks.distinct_outputs({"--a": Path("x.csv"), "--b": Path("./x.csv")})
    with pytest.raises(checks.Refused, match="HOST:PORT"):
        checks.scheduler_reachable("tcp://nohost")
