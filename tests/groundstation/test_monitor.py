"""The Monitor's end of a mission is ``netsim.sim.simulator.run``'s: success also needs the mean
coverage
by cells (Sec. I: "the coverage of the region is high")."""

from __future__ import annotations

from agent.codec.mission import MissionSpec, TimeMode
from agent.core.controller import Method, Mission
from groundstation.record.monitor import Monitor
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
