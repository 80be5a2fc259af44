"""``swarm experiment radio``'s table: verdicts, costs against no impairment, the Markdown and
the figure, from outcomes made here; and its bad input."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

from agent.core.controller import Method
from groundstation.analysis.radio_sweep import (
    RadioOutcome,
    RadioTrial,
    RunLog,
    markdown_table,
    radio_figure,
    table_rows,
    trials_for,
)


def _outcome(loss: float, latency: int, steps: int, failure: str = "", seed: int = 1):
    trial = RadioTrial("corridor", Method.PROPOSED, 20, seed, loss, latency)
    return RadioOutcome(trial, not failure, failure, steps, 0.9, 0.1, 0, 0, True, 0.01)


def test_rows_give_verdicts_and_the_cost_against_no_impairment(tmp_path: Path) -> None:
    outcomes = [
        _outcome(0.0, 0, 40),
        _outcome(0.0, 1, 100),
        _outcome(0.5, 2, 3000, "no CVT over the final region within 3000 steps"),
        _outcome(0.3, 0, 60),
        _outcome(0.3, 0, 3000, "collision at step 9", seed=2),
    ]
    rows = {(r["loss"], r["latency"]): r for r in table_rows(outcomes)}
    assert rows[(0.0, 1)]["verdict"] == "ok" and rows[(0.0, 1)]["cost"] == 2.5
    assert rows[(0.5, 2)]["verdict"] == "stalled" and rows[(0.5, 2)]["cost"] is None
    assert rows[(0.3, 0)]["verdict"] == "collision" and rows[(0.3, 0)]["succeeded"] == 1
    assert rows[(0.3, 0)]["steps"] == 60 and rows[(0.3, 0)]["cost"] == 1.5
    table = markdown_table(list(rows.values()))
    assert "| 0% | ok 1/1 40 steps (x1.00), n_min 0.100, coll 0 | ok 1/1 100 steps (x2.50)" in table
    assert radio_figure(list(rows.values()), tmp_path / "radio.png").stat().st_size > 0


def test_trials_cover_the_grid_largest_first() -> None:
    trials = trials_for(
        ["corridor"], [Method.PROPOSED, Method.FF14], [20, 50], 2, [0.0, 0.5], [0, 2]
    )
    assert len(trials) == 2 * 2 * 2 * 2 * 2
    assert trials[0].n == 50 and trials[0].loss == 0.5 and trials[0].latency == 2


def test_unknown_scenario_is_one_line_and_exit_code_2() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "experiment", "radio", "--scenarios", "nope"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "nope" in proc.stderr


def test_run_log_keeps_every_run_as_it_ends_and_reads_them_back(tmp_path: Path) -> None:
    path = tmp_path / "radio-runs.csv"
    first, second = _outcome(0.0, 0, 40), _outcome(0.5, 2, 3000, "disconnected at step 7")
    alone = replace(_outcome(0.3, 1, 90), n_min=math.inf)  # a robot alone: no pair
    log = RunLog(path)
    log.add(first)
    log.add(alone)
    assert RunLog(path).done == {first.trial: first, alone.trial: alone}  # kept at once
    reopened = RunLog(path)
    reopened.add(second)
    assert RunLog(path).done == {o.trial: o for o in (first, alone, second)}


def test_a_runs_file_that_is_not_one_is_one_line_and_exit_code_2(tmp_path: Path) -> None:
    (tmp_path / "radio-runs.csv").write_text("scenario,method\ncorridor,nope\n")
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "experiment", "radio", "--table-only",
         "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "radio-runs.csv" in proc.stderr
    assert "not a radio sweep's runs" in proc.stderr  # not "no run of this grid yet"
