"""Sweeps: specs are validated key by key; the CLI writes real CSVs and heatmaps; Dask == local."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from f110nav.errors import ConfigError
from f110nav.sweep import load_spec, parse_spec, plan_chunks, run_dask, run_local

SPEC = """
[sweep]
mode = "grid"
repeats = 2
[axes]
controller = ["f110nav-raw", "f110nav", "seed-1.2", "ruckig"]
preset = ["ut-automata-exact"]
distance = [0.5, -1.0]
latency_sensor = [0.085]
latency_actuation = [0.085]
latency_error = [-0.2, 0.0, 0.2]
position_noise = [0.0, 0.002]
[plot]
x = "distance"
y = "latency_error"
"""


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "f110nav.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_sweep_cli_writes_one_row_per_drive_a_summary_and_a_heatmap(tmp_path: Path) -> None:
    (tmp_path / "spec.toml").write_text(SPEC)
    done = run_cli("sweep", "spec.toml", "--out", "out.csv", "--plot", "map.png", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rows = read_rows(tmp_path / "out.csv")
    assert len(rows) == 4 * 2 * 3 * 2 * 2
    assert [int(r["index"]) for r in rows] == list(range(len(rows)))
    by = {r["controller"]: r for r in rows if r["latency_error"] == "0.0" and r["position_noise"] == "0.0"}
    assert by["f110nav-raw"]["engine"] == "batch" and by["seed-1.2"]["engine"] == "single"
    # the true latency is known and there is no noise: f110nav stops within a micrometre, the seed does not
    assert abs(float(by["f110nav-raw"]["final_error_m"])) < 1e-6
    assert abs(float(by["f110nav"]["final_error_m"])) < 1e-6
    assert abs(float(by["seed-1.2"]["final_error_m"])) > 1e-3
    assert "f110nav-raw" in done.stdout and "ruckig" in done.stdout  # the summary table
    png = (tmp_path / "map.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[sweep]\nmode = 'spiral'\n", "sweep.mode"),
        ("[axes]\ndistance = [1.0, 'far']\n", "axes.distance[1]"),
        ("[axes]\nmax_speed = [0.0]\n", "axes.max_speed[0]"),
        ("[axes]\nwind = [1.0]\n", "axes.wind"),
        ("[axes]\ncontroller = ['pid']\n", "axes.controller[0]"),
        ("[axes]\ndistance = {min = 1, max = 2}\n", "axes.distance"),
        ("[sweep]\nmode = 'random'\nsamples = 0\n", "sweep.samples"),
        ("[sweep]\nmode = 'random'\n[axes]\nlatency_error = {min = 0.5, max = 0.1}\n", "axes.latency_error.max"),
        ("[plot]\nx = 'distance'\ny = 'colour'\n", "plot.y"),
        ("[sweep\n", "SPEC"),
    ],
)
def test_a_bad_spec_is_one_line_naming_the_key(tmp_path: Path, text: str, key: str) -> None:
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(ConfigError) as error:
        load_spec(tmp_path / "bad.toml")
    assert error.value.field == key
    done = run_cli("sweep", "bad.toml", "--out", "x.csv", cwd=tmp_path)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in done.stderr


def test_batch_engine_only_where_it_applies() -> None:
    spec = parse_spec({"sweep": {"engine": "batch"}, "axes": {"controller": ["seed-1.1"]}})
    with pytest.raises(ConfigError, match=r"sweep\.engine"):
        plan_chunks(spec.scenarios, spec.engine)


def test_random_sweeps_draw_ranges_and_choices_reproducibly() -> None:
    data = {
        "sweep": {"mode": "random", "samples": 50, "seed": 3},
        "axes": {"distance": {"min": 0.2, "max": 3.0}, "controller": ["f110nav-raw", "seed-1.1"]},
    }
    first, again = parse_spec(data), parse_spec(data)
    assert first.scenarios == again.scenarios
    distances = [s.distance for s in first.scenarios]
    assert all(0.2 <= d <= 3.0 for d in distances) and len(set(distances)) == 50
    assert {s.controller for s in first.scenarios} == {"f110nav-raw", "seed-1.1"}
    assert first.plot_axes is None  # one numeric axis varies


def test_dask_local_cluster_gives_the_local_rows(tmp_path: Path) -> None:
    spec = parse_spec(
        {
            "sweep": {"mode": "random", "samples": 24, "seed": 11, "chunk": 5},
            "axes": {
                "controller": ["f110nav-raw", "seed-1.2"],
                "preset": ["ut-automata-exact"],
                "distance": {"min": -1.0, "max": 1.0},
                "latency_sensor": {"min": 0.0, "max": 0.1},
                "position_noise": [0.0, 0.002],
            },
        }
    )
    tasks = plan_chunks(spec.scenarios, spec.engine, spec.chunk)
    assert {engine for engine, _ in tasks} == {"batch", "single"}
    local = run_local(tasks, workers=2)
    distributed = run_dask(tasks, workers=2)  # a real LocalCluster on 127.0.0.1
    assert len(local) == 24
    assert local == distributed
