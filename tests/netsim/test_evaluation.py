"""netsim.sim.evaluation: the end, the success rule, the metric row and the fault, on tiny
hand-built cases with exact answers; the victims drawn by the simulator and by ``swarm up``."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agent.core.controller import Method
from groundstation.cli import build_parser
from groundstation.launch.up import _victims, build_config
from netsim.sim.evaluation import (
    METRIC_COLUMNS,
    StepView,
    append_row,
    at_final_cvt,
    central_leader,
    fault_due,
    fault_victims,
    metric_row,
    outcome,
    region_progress,
    step_failure,
)
from netsim.sim.metrics import PairStats
from netsim.sim.simulator import run

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
FINAL = 3.0  #: the trajectory's last progress (three legs)
TOL = 0.05


def _stats(connected: bool = True, collisions: int = 0, n_min: float = 0.2) -> PairStats:
    return PairStats(n_min, connected, collisions, [])


def _view(**kw: object) -> StepView:
    base: dict[str, object] = {
        "e": np.array([0.1, 0.3]),
        "d": np.array([0.2, 0.4]),
        "velocity": np.array([0.25, 0.75]),
        "overspeed": np.array([0.0, 0.5]),
        "coverage_disk": 0.9,
        "residual": 0.02,
        "coverage_cell": 0.85,
    }
    return StepView(**(base | kw))  # type: ignore[arg-type]


# -- the true region's progress and the end of a mission


def test_region_progress_is_the_schedule_for_baselines_and_the_mean_estimate_otherwise() -> None:
    schedule = [0.0, 0.25, 0.75]
    assert region_progress(1, np.array([9.0]), schedule) == 0.25
    assert region_progress(7, np.array([9.0]), schedule) == 0.75  # past the schedule: its end
    assert region_progress(1, np.array([0.25, 0.75]), None) == 0.5


@pytest.mark.parametrize(
    ("true_sigma", "progress", "residual", "schedule", "ended"),
    [
        (FINAL, [FINAL, FINAL], 0.01, None, True),
        (FINAL, [FINAL, FINAL], TOL, None, False),  # the residual must be below the tolerance
        (FINAL, [FINAL, 2.9], 0.01, None, False),  # proposed: one estimate has not arrived
        (2.9, [FINAL, FINAL], 0.01, None, False),  # the region is not at its final pose
        (FINAL, [0.0, 0.0], 0.01, [FINAL], True),  # baselines: the operator's pose counts
        (2.9, [FINAL, FINAL], 0.01, [2.9], False),
    ],
)
def test_the_mission_ends_at_a_cvt_over_the_final_region(
    true_sigma: float, progress: list[float], residual: float, schedule: list[float] | None,
    ended: bool,
) -> None:  # fmt: skip
    got = at_final_cvt(true_sigma, np.array(progress), residual, FINAL, schedule, TOL)
    assert got is ended


# -- one step


def test_a_step_fails_on_disconnection_first_then_on_a_collision() -> None:
    assert step_failure(7, _stats()) == ""
    assert step_failure(7, _stats(connected=False)) == "disconnected at step 7"
    assert step_failure(7, _stats(collisions=2)) == "collision at step 7"
    assert step_failure(7, _stats(connected=False, collisions=2)) == "disconnected at step 7"


def test_the_metric_row_of_a_hand_built_step() -> None:
    r = 0.5
    moved = SQUARE + np.array([0.75, 1.0])  # every vertex 1.25 away: region_d = 1.25 / r
    row = metric_row(4, 0.5, np.array([0.25, 0.75]), _stats(), _view(), SQUARE, moved, r, None)
    assert list(row) == list(METRIC_COLUMNS)
    assert row == {
        "step": 4,
        "alive": 2,
        "progress": 0.5,
        "progress_spread": 0.5,
        "coverage_disk": 0.9,
        "coverage_cell": 0.85,
        "n_min": 0.4,
        "e_max": 0.6,
        "d_max": 0.8,
        "region_d": 2.5,
        "connected": True,
        "collisions": 0,
        "residual": 0.02,
        "v": 0.5,  # proposed: the mean consensus velocity
        "o": 0.25,
    }
    first = metric_row(0, 0.5, np.array([0.5]), _stats(), _view(), SQUARE, None, r, None)
    assert first["region_d"] == 0.0  # no previous region


def test_the_baselines_speed_is_the_operators_leg() -> None:
    schedule = [0.0, 0.25, 0.75]
    p = np.array([0.25, 0.75])
    assert metric_row(1, 0.25, p, _stats(), _view(), SQUARE, None, 0.5, schedule)["v"] == 0.5
    assert metric_row(2, 0.75, p, _stats(), _view(), SQUARE, None, 0.5, schedule)["v"] == 0.0


def test_append_row_fills_every_column() -> None:
    table: dict[str, list[float]] = {c: [] for c in METRIC_COLUMNS}
    row = metric_row(0, 0.5, np.array([0.5]), _stats(), _view(), SQUARE, None, 0.5, None)
    append_row(table, row)
    append_row(table, row)
    assert table["step"] == [0, 0] and table["residual"] == [0.02, 0.02]
    assert all(len(v) == 2 for v in table.values())


# -- the success rule


def test_success_needs_the_cvt_no_failed_step_and_high_mean_coverage() -> None:
    ok = outcome(10, 11, [0.9, 0.8], "", 100, 0.8)
    assert (ok.success, ok.steps, ok.failure) == (True, 10, "")
    low = outcome(3, 4, [0.79, 0.79], "", 100, 0.8)
    assert (low.success, low.steps, low.failure) == (False, 3, "mean coverage 79.0% below 80%")
    failed = outcome(3, 4, [0.5], "disconnected at step 2", 100, 0.8)
    assert (failed.success, failed.failure) == (False, "disconnected at step 2")  # the first


def test_without_the_cvt_the_budget_was_spent() -> None:
    spent = outcome(None, 5, [1.0] * 5, "", 4, 0.8)
    assert (spent.success, spent.steps) == (False, 4)
    assert spent.failure == "no CVT over the final region within 4 steps"
    assert outcome(None, 0, [], "stalled", 4, 0.8).steps == 0  # no row at all
    assert outcome(None, 5, [1.0] * 5, "stalled", 4, 0.8).failure == "stalled"


# -- the fault and the leader


def test_the_fault_strikes_once_the_region_has_passed_its_progress() -> None:
    assert not fault_due(0.5, 0.49)
    assert fault_due(0.5, 0.5)


def test_the_victims_are_the_seeded_stream_s() -> None:
    # pinned: a change of the stream (seed, draw, order) changes these
    assert fault_victims(range(10), 0.3, 0, Method.PROPOSED, 0) == [4, 8, 9]
    assert fault_victims(range(10), 0.3, 1, Method.PROPOSED, 0) == [2, 3, 4]
    assert fault_victims(range(10), 0.3, 0, Method.LLOYD, 4) == [4, 8, 9]
    assert fault_victims(range(10), 0.3, 0, Method.FF14, 4) == [3, 8, 9]  # never the leader
    assert fault_victims(range(10), 0.3, 0, Method.PROPOSED, 0) == [4, 8, 9]  # reproducible


def test_at_least_one_robot_survives_and_never_ff14s_leader() -> None:
    assert fault_victims([2, 5, 9], 0.99, 4, Method.PROPOSED, 0) == [2, 9]
    assert fault_victims([4], 0.5, 4, Method.PROPOSED, 0) == []
    assert fault_victims([4, 7], 0.5, 4, Method.FF14, 4) == []
    for seed in range(20):
        gone = fault_victims(range(8), 0.5, seed, Method.FF14, 3)
        assert len(gone) == 4 and 3 not in gone and gone == sorted(set(gone))


def test_the_central_leader_is_nearest_the_vertex_mean() -> None:
    positions = np.array([[0.0, 0.0], [1.2, 0.9], [2.0, 2.0], [0.9, 1.2]])
    assert central_leader(positions, SQUARE) == 1  # a tie: the first
    assert central_leader(positions[[0, 2, 3]], SQUARE) == 2


def test_swarm_up_removes_the_robots_the_simulator_removes(tmp_path: Path) -> None:
    """``swarm up``'s own configuration (leader, seed, fault), simulated, removes at the fault
    exactly the robots ``swarm up`` would SIGKILL there."""
    argv = ["up", "corridor", "-n", "8", "--seed", "3", "--method", "ff14", "--max-steps", "100",
            "--log-dir", str(tmp_path)]  # fmt: skip
    config = build_config(build_parser().parse_args(argv))
    result = run(replace(config.sim, vectorised=True))
    assert result.removed_at is not None and len(result.removed) == 1
    leader = config.spec.mission.leader
    assert leader not in result.removed
    assert _victims(config, list(range(8)), leader) == result.removed
