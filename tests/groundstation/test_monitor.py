"""The Monitor's end of a mission is ``netsim.sim.simulator.run``'s: success also needs the mean
coverage
by cells (Sec. I: "the coverage of the region is high")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from harness import fake_telemetry, small_mission

from agent.codec.mission import MissionSpec, TimeMode
from agent.codec.truth import encode_truth
from agent.core.controller import Method, Mission
from agent.core.params import Params
from agent.core.region import Trajectory
from agent.core.units import to_ned_m
from agent.net import topics
from groundstation.record.monitor import Monitor, Row
from groundstation.record.run_record import FileRecord, NoRecord
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.simulator import SimConfig


def test_low_mean_coverage_fails_as_in_the_simulator() -> None:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    params = sc.mission_params(n=3)
    spec = MissionSpec(Mission(sc.trajectory, params, Method.PROPOSED, 0), "m", TimeMode.LOCKSTEP,
                       1.0, 100.0)  # fmt: skip
    for coverage, failure in ((0.79, "mean coverage 79.0% below 80%"), (0.8, "")):
        monitor = Monitor(spec, SimConfig(sc.trajectory, params))
        monitor.result.metrics["coverage_cell"] += [coverage, coverage]
        monitor.cvt_reached_at = 1  # the swarm reached the CVT over the final region
        result = monitor.finish([], None)
        assert (result.failure, result.success) == (failure, not failure)


def test_a_robot_back_is_expected_from_the_step_it_rejoined_at() -> None:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    params = sc.mission_params(n=3)
    spec = MissionSpec(Mission(sc.trajectory, params, Method.PROPOSED, 0), "m", TimeMode.LOCKSTEP,
                       1.0, 100.0)  # fmt: skip
    monitor = Monitor(spec, SimConfig(sc.trajectory, params))
    monitor.mark_dead([1])
    assert monitor.expected(5) == {0, 2}
    monitor.revive(1, 8)
    assert [monitor.expected(k) for k in (7, 8, 9)] == [{0, 2}, {0, 1, 2}, {0, 1, 2}]
    assert 1 in monitor.alive and 1 not in monitor.dead


def _corridor(n: int) -> tuple[Trajectory, Params]:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    return sc.trajectory, sc.mission_params(n=n)


def _report(monitor: Monitor, k: int, robots: list[int], now_s: float) -> None:
    """Step ``k``'s truth of every robot and the telemetry of ``robots``, at ``now_s``."""
    positions = [(-0.2, 0.0), (0.2, 0.05), (0.0, 0.2)]
    r = monitor.spec.mission.params.r
    monitor.on_truth(encode_truth(k, [(i, *to_ned_m(p, 100.0)) for i, p in enumerate(positions)]))
    for i in robots:
        key = topics.telemetry(monitor.spec.swarm, i)
        monitor.on_telemetry(key, fake_telemetry(i, k, positions[i], r), now_s)


def test_a_row_waits_out_a_router_restart_longer_than_its_deadline() -> None:
    """Robot 2's report of step 1 is lost with the router, whose restart takes longer than the
    row deadline: no row of robots 0 and 1 alone (it would judge the swarm without 2); once
    the swarm steps on, 2 with it, step 1 is skipped as lost in flight."""
    monitor = Monitor(small_mission("m", 3), SimConfig(*_corridor(3)), row_deadline_s=11.0)
    _report(monitor, 0, [0, 1, 2], 0.0)
    assert [row.live for row in monitor.poll(0.0)] == [(0, 1, 2)]
    _report(monitor, 1, [0, 1], 1.0)
    assert monitor.poll(20.0) == []  # 19 s of outage: nothing of a later step yet
    _report(monitor, 2, [0, 1, 2], 21.0)
    assert [row.live for row in monitor.poll(21.0)] == [(0, 1, 2)]
    assert monitor.skipped_rows == [1] and monitor.left_out == {}


def test_rows_go_on_without_a_robot_the_swarm_stepped_on_without() -> None:
    """Robot 2 stops reporting and nobody marks it dead: once a later step came the deadline
    ago, the rows go on without it, and it is counted as left out of each."""
    monitor = Monitor(small_mission("m", 3), SimConfig(*_corridor(3)), row_deadline_s=11.0)
    _report(monitor, 0, [0, 1, 2], 0.0)
    _report(monitor, 1, [0, 1], 1.0)
    _report(monitor, 2, [0, 1], 2.0)
    assert [row.live for row in monitor.poll(0.0)] == [(0, 1, 2)]
    assert monitor.poll(12.5) == []  # step 2 came 10.5 s ago: within the deadline
    assert [row.live for row in monitor.poll(13.5)] == [(0, 1)]  # row 1; row 2 waits for 3
    assert monitor.left_out == {2: 1} and monitor.skipped_rows == []


def _three_steps(monitor: Monitor) -> list[Row]:
    rows = []
    for k in range(3):
        _report(monitor, k, [0, 1, 2], float(k))
        rows += monitor.poll(float(k))
    return rows


def test_a_record_on_file_gives_the_result_the_same_rows_at_the_finish(tmp_path: Path) -> None:
    """swarm up's FileRecord: nothing of the rows in memory while the run lasts, and at the
    finish the very numbers a MemoryRecord holds (ints ints, floats the same floats)."""
    path = tmp_path / "rows.pickle"
    on_file = Monitor(small_mission("m", 3), SimConfig(*_corridor(3)), record=FileRecord(path))
    in_memory = Monitor(small_mission("m", 3), SimConfig(*_corridor(3)))
    rows = _three_steps(on_file)
    assert [row.step for row in rows] == [row.step for row in _three_steps(in_memory)]
    assert on_file.result.metrics["step"] == [] and on_file.result.positions == []
    assert on_file.rows_computed == 3 and on_file.last_row_step == 2 and path.exists()
    got, want = on_file.finish([], None), in_memory.finish([], None)
    assert got.metrics == want.metrics and got.metrics["step"] == [0, 1, 2]
    assert [type(k) for k in got.metrics["step"]] == [int, int, int]
    assert np.array_equal(np.array(got.positions), np.array(want.positions), equal_nan=True)
    assert got.summary() == want.summary() and not path.exists()
    assert [row.metrics for row in rows] == [
        {c: want.metrics[c][k] for c in want.metrics} for k in range(3)
    ]  # each row carries its own, what the recorder writes


def test_no_record_keeps_no_row() -> None:
    """The recorder's NoRecord: rows computed and handed out, none kept."""
    monitor = Monitor(small_mission("m", 3), SimConfig(*_corridor(3)), record=NoRecord())
    rows = _three_steps(monitor)
    assert [row.step for row in rows] == [0, 1, 2] and monitor.rows_computed == 3
    assert monitor.result.metrics["step"] == [] and monitor.result.positions == []
    assert rows[1].positions.shape == (3, 2) and not np.isnan(rows[1].positions).any()
