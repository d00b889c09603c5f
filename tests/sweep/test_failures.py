"""A scenario that fails becomes a row with its error; the others finish, locally across
processes and on Dask, and `f110nav sweep` exits with code 3."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest

from f110nav.sweep import engine as sweep_engine
from f110nav.sweep import parse_spec, plan_chunks, run_dask, run_local
from f110nav.sweep.output import failed, summary
from f110nav.sweep.spec import Scenario

SPEC = {"axes": {"controller": ["f110nav", "seed-1.2"], "distance": [0.5, 1.0]}}


def with_a_bad_scenario() -> list[tuple[str, list[Scenario]]]:
    """The spec's four drives, the third given a control rate the car refuses (as a worker
    would meet a scenario no check foresaw)."""
    scenarios = list(parse_spec(SPEC).scenarios)
    scenarios[2] = replace(scenarios[2], control_rate=5.0)
    return plan_chunks(scenarios, "single", chunk=1)


@pytest.mark.parametrize("executor", ["local", "dask"])
def test_a_failing_scenario_is_a_row_with_its_error_and_the_others_run(executor: str) -> None:
    tasks = with_a_bad_scenario()
    run = run_local if executor == "local" else run_dask
    rows = run(tasks, workers=2)
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    bad = failed(rows)
    assert [r["index"] for r in bad] == [2]
    assert "ConfigError: control_rate must be above 10 Hz" in str(bad[0]["error"])
    for row in rows:
        if row["index"] != 2:
            assert row["error"] == "" and abs(float(row["final_error_m"])) < 0.05  # type: ignore[arg-type]
    table = {line[0]: line for line in summary(rows)}
    assert table["f110nav"][-1] == "0" and table["seed-1.2"][-1] == "1"  # the "failed" column (index 2: seed-1.2)


def test_the_cli_exits_with_3_when_some_scenarios_failed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """In-process (one worker), a drive that raises for one scenario: the CSV has every row."""
    from f110nav import cli

    real = sweep_engine._drive

    def drive(s: Scenario) -> object:
        if s.index == 1:
            raise RuntimeError("the car caught fire")
        return real(s)

    monkeypatch.setattr(sweep_engine, "_drive", drive)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "spec.toml").write_text('[axes]\ncontroller = ["seed-1.2"]\ndistance = [0.5, 1.0, 1.5]\n')
    monkeypatch.setattr(sys, "argv", ["f110nav", "sweep", "spec.toml", "--workers", "1"])
    with pytest.raises(SystemExit) as stop:
        cli.main()
    assert stop.value.code == cli.SWEEP_FAILED_EXIT == 3
    rows = (tmp_path / "results.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[2].endswith("RuntimeError: the car caught fire")
    err = capsys.readouterr().err
    assert "1 of 3 scenarios failed (first: scenario 1, RuntimeError: the car caught fire)" in " ".join(err.split())
