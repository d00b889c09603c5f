"""End to end: the real `f110nav` executable, as a user runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXE = [sys.executable, "-m", "f110nav.cli"]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=120, cwd=cwd, env=env, check=False)


def test_drive_json_reports_the_numbers(tmp_path: Path) -> None:
    out = run("drive", "2", "--max-speed", "1", "--json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert abs(data["final_error_m"]) <= 1e-3
    assert data["optimal_time_s"] == pytest.approx(2.25)
    assert data["time_s"] - data["optimal_time_s"] <= 3 * 0.05
    assert data["max_speed_mps"] == pytest.approx(1.0)
    assert data["max_accel_mps2"] <= 4.0 * 1.01
    assert data["max_decel_mps2"] <= 4.0 * 1.01
    assert data["violations"] == []
    assert data["completed"] is True
    png = tmp_path / "drive.png"  # the default plot
    assert data["plot"] == "drive.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_drive_table_backwards_on_an_arc_with_latency(tmp_path: Path) -> None:
    out = run(
        "drive",
        "-1",
        "--curvature",
        "0.5",
        "--sensor-latency",
        "0.085",
        "--actuation-latency",
        "0.085",
        "--rate",
        "40",
        "--plot",
        str(tmp_path / "p.svg"),
    )
    assert out.returncode == 0, out.stderr
    assert "final error (true)" in out.stdout
    assert "limit violations" in out.stdout
    assert (tmp_path / "p.svg").read_text().lstrip().startswith("<?xml")


def test_seed_baseline_runs_through_the_same_cli(tmp_path: Path) -> None:
    out = run("drive", "2", "--controller", "seed-1.1", "--json", "--no-plot", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert abs(data["final_error_m"]) > 1e-3  # the baseline is not exact
    assert not (tmp_path / "drive.png").exists()


def test_car_profile_file(tmp_path: Path) -> None:
    profile = tmp_path / "car.toml"
    profile.write_text(
        'name = "mine"\n[speed_loop]\nmodel = "first_order"\ntau_up = 0.1\ntau_down = 0.05\nsaturation = 8.0\n'
    )
    out = run("drive", "1", "--car", str(profile), "--json", "--no-plot")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["car"] == "mine"
    assert abs(data["final_error_m"]) <= 1e-3


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["drive", "2", "--max-speed", "-1"], "--max-speed"),
        (["drive", "2", "--max-accel", "0"], "--max-accel"),
        (["drive", "2", "--max-decel", "nan"], "--max-decel"),
        (["drive", "2", "--rate", "0"], "--rate"),
        (["drive", "nan"], "DISTANCE"),
        (["drive", "2", "--curvature", "5"], "--curvature"),
        (["drive", "2", "--sensor-latency", "-0.1"], "--sensor-latency"),
        (["drive", "2", "--assume-actuation-latency", "inf"], "--assume-actuation-latency"),
        (["drive", "2", "--car", "no-such-car"], "--car"),
        (["drive", "2", "--controller", "pid"], "--controller"),
        (["drive", "two"], "distance"),
    ],
)
def test_bad_values_give_one_line_and_exit_code_2(args: list[str], names: str) -> None:
    out = run(*args, "--no-plot")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert names in lines[0]
    assert "Traceback" not in out.stderr and out.stdout == ""


def test_malformed_and_invalid_toml(tmp_path: Path) -> None:
    broken = tmp_path / "broken.toml"
    broken.write_text("[speed_loop\nmodel = 1\n")
    out = run("drive", "1", "--car", str(broken), "--no-plot")
    assert out.returncode == 2 and "valid TOML" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    invalid = tmp_path / "invalid.toml"
    invalid.write_text("[latency]\nsensor = -0.2\n")
    out = run("drive", "1", "--car", str(invalid), "--no-plot")
    assert out.returncode == 2
    assert "latency.sensor" in out.stderr and "[0, 2]" in out.stderr


def test_ros_nav_refuses_a_cpu_it_may_not_use() -> None:
    out = run("ros", "nav", "--cpu", "9999")  # refused before any DDS starts
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        f"error: --cpu must be one of the CPUs this process may use "
        f"({', '.join(map(str, sorted(os.sched_getaffinity(0))))}), got 9999"
    ]
