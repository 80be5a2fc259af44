"""agent.core.plausibility: the bounds of a robot's broadcasts between two messages, and the
screen; genuine runs of the shipped scenarios never trip it (every broadcast of every robot of
the simulator's reference path, the same ``controller.step`` the agents run)."""

from __future__ import annotations

from dataclasses import replace

import pytest

import netsim.sim.simulator as sim
from agent.core import controller
from agent.core.consensus import ConsensusState, FloodTable
from agent.core.messages import RobotMessage
from agent.core.params import Params
from agent.core.plausibility import Reach, Screen, reach
from agent.net.counters import Counters
from agent.net.inbox import Heard, screened
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.simulator import SimConfig, run


def message(sender: int, step: int, position=(0.0, 0.0), progress: float = 0.0) -> RobotMessage:
    return RobotMessage(sender, step, position, 0, progress, ConsensusState(), ConsensusState(),
                        FloodTable.empty(4))  # fmt: skip


def test_reach_is_the_targets_disk_plus_the_regions_step_and_eq4s_speed() -> None:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    p = Params(n=4, r=0.5, eta=0.4)
    legs = sc.trajectory.leg_lengths
    assert reach(p, sc.trajectory, True) == Reach(0.9 * 0.5, 0.4 * 0.5 / min(legs))
    assert reach(p, sc.trajectory, False) == Reach(0.9 * 0.5, None)
    assert reach(p.with_(r=5.0), sc.trajectory, True).progress == 1.0  # eq. (4): min(1, ...)


def test_bounds_grow_with_the_steps_between_the_two_messages() -> None:
    bound = Reach(position=1.0, progress=0.125)
    last = message(3, 10, (0.0, 0.0), 2.0)
    assert bound.allows(last, message(3, 11, (2.0, 0.0), 2.25))  # (1 + 1) periods: exactly
    assert not bound.allows(last, message(3, 11, (2.0 + 1e-9, 0.0), 2.0))
    assert not bound.allows(last, message(3, 11, (0.0, 0.0), 2.25 + 1e-9))
    assert not bound.allows(last, message(3, 11, (0.0, 0.0), 1.75 - 1e-9))  # back as well
    assert bound.allows(last, message(3, 14, (5.0, 0.0), 2.625))  # steps skipped in between
    assert bound.allows(last, message(3, 9, (-2.0, 0.0), 1.75))  # a late one, older
    assert not bound.allows(last, message(3, 10, (1.0 + 1e-9, 0.0), 2.0))  # the same step
    assert Reach(1.0, None).allows(last, message(3, 11, (0.0, 0.0), 7.0))  # baselines


def test_screen_keeps_the_newest_plausible_message_as_the_reference() -> None:
    screen = Screen(Reach(position=1.0, progress=0.1))
    assert screen.admits(message(3, 5, (0.0, 0.0), 1.0))  # the first: nothing to compare
    assert not screen.admits(message(3, 6, (0.0, 0.0), 2.0))  # progress + 1
    assert not screen.admits(message(3, 6, (10.0, 0.0), 1.05))  # teleported
    assert screen.last[3].step == 5  # neither moved the reference
    assert screen.admits(message(3, 6, (0.5, 0.0), 1.05))  # the genuine one
    assert not screen.admits(message(3, 6, (0.5, 0.0), 2.05))  # forged after it
    assert screen.admits(message(3, 5, (0.0, 0.0), 1.0))  # older, plausible: not the reference
    assert screen.last[3] == message(3, 6, (0.5, 0.0), 1.05)
    assert screen.admits(message(4, 6, (10.0, 0.0), 9.0))  # another sender: its own reference


def test_screened_drops_foreign_and_implausible_messages_with_their_times_and_plans() -> None:
    screen = Screen(Reach(position=1.0, progress=0.1))
    counters = Counters()
    first = Heard(5, (message(1, 5), message(2, 5)), (11, 12), ())
    assert screened(first, 4, screen, counters) is first
    forged = message(1, 6, (0.0, 0.0), 1.0)
    heard = Heard(6, (message(2, 6), forged, message(9, 6)), (21, 22, 23), ())
    assert screened(heard, 4, screen, counters) == Heard(6, (message(2, 6),), (21,), ())
    assert (counters.rx_implausible, counters.rx_foreign) == (1, 1)


@pytest.mark.parametrize(
    ("scenario", "n", "method"),
    [("corridor", 4, controller.Method.PROPOSED), ("corridor", 10, controller.Method.PROPOSED),
     ("two_rooms", 12, controller.Method.PROPOSED), ("corridor", 10, controller.Method.FF14),
     ("corridor", 10, controller.Method.LLOYD)],
)  # fmt: skip
def test_a_genuine_run_never_trips_the_screen(scenario: str, n: int, method) -> None:
    sc = load_scenario(SCENARIO_DIR / f"{scenario}.toml")
    params = sc.mission_params(n=n)
    screens = [Screen(reach(params, sc.trajectory, method is controller.Method.PROPOSED))
               for _ in range(n)]  # fmt: skip
    refused: list[tuple[int, RobotMessage]] = []
    real = controller.step

    def spy(state, position, inbox, mission, broadcast=None, hold=False, memory=()):
        # what robot i hears, as its agent would screen it
        refused.extend((state.robot, m) for m in inbox if not screens[state.robot].admits(m))
        return real(state, position, inbox, mission, broadcast, hold, memory)

    config = SimConfig(sc.trajectory, params, method=method, seed=sc.seed, fault=None,
                       max_steps=400, cvt_tolerance=sc.cvt_tolerance)  # fmt: skip
    sim.step = spy
    try:
        result = run(replace(config, vectorised=False))
    finally:
        sim.step = real
    assert result.steps > 10 and sum(len(s.last) for s in screens) > n
    assert refused == []


def test_a_revision_with_a_shorter_leg_widens_the_screen_and_nothing_narrows_it() -> None:
    """A waypoint added close to the last one: the region may advance faster on that leg
    (eq. 4), so a neighbour that adopted it is not dropped; the screen keeps the wider bounds
    (neighbours adopt at different steps)."""
    from agent.core.controller import Method, Mission
    from agent.core.region import Pose, Trajectory

    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    params = Params(n=4, r=0.5, eta=0.4)
    first = Mission(sc.trajectory, params, Method.PROPOSED)
    last = sc.trajectory.waypoints[-1]
    near = Pose((last.center[0] + 0.05, last.center[1]), last.angle, last.shape)
    revised = replace(first, trajectory=Trajectory((*sc.trajectory.waypoints, near)))
    screen = Screen.for_mission(first)
    old = screen.reach.progress
    assert old is not None
    new = reach(params, revised.trajectory, True).progress
    assert new is not None and new > old
    faster = message(1, 11, progress=3 * old)  # beyond 2 periods of the old reach only
    assert screen.admits(message(1, 10)) and not screen.admits(faster)
    screen.widen(revised)
    assert screen.reach == Reach(0.9 * 0.5, new) and screen.admits(faster)
    screen.widen(first)  # the first trajectory again: the bounds stay
    assert screen.reach.progress == new
