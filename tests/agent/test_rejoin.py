"""agent.core.rejoin: a robot that starts late takes its neighbours' word for the region, v
and o; the integral states start at 0; hearing nobody it keeps its own state.  Its
announcement is no exchange for its neighbours (agent.core.messages.exchanges)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from harness import robot_message
from hypothesis import given
from hypothesis import strategies as st

from agent.core.consensus import ConsensusState, FloodTable
from agent.core.controller import Method, Mission, RobotState, initial_message, initial_state, step
from agent.core.params import Params
from agent.core.region import Pose, Trajectory
from agent.core.rejoin import rejoined_state

N = 6


def _fresh(robot: int = 0) -> RobotState:
    return RobotState(robot, 0, 0.0, 0.0, ConsensusState(), ConsensusState(), FloodTable.empty(N))


def _heard(sender: int, progress: float, v: float, o: float, step: int = 11):
    base = robot_message(N, sender)
    return replace(base, step=step, progress=progress, velocity=ConsensusState(v, 9.0),
                   overspeed=ConsensusState(o, 9.0))  # fmt: skip


def test_the_neighbours_mean_estimates_and_zero_integrals() -> None:
    inbox = [_heard(2, 1.0, 0.125, 0.25), _heard(4, 2.0, 0.375, 0.75),
             _heard(0, 99.0, 9.0, 9.0)]  # fmt: skip  # its own echo: ignored
    got = rejoined_state(_fresh(), 12, inbox)
    assert (got.step, got.progress, got.progress_prev) == (12, 1.5, 1.5)
    assert got.velocity == ConsensusState(0.25, 0.0)
    assert got.overspeed == ConsensusState(0.5, 0.0)
    assert got.flood == FloodTable.empty(N)  # the flood comes in with the first step


def test_the_newest_message_of_each_sender_counts_once() -> None:
    old, new = _heard(3, 1.0, 0.0, 0.0, step=10), _heard(3, 3.0, 0.0, 0.0, step=11)
    assert rejoined_state(_fresh(), 12, [new, old, _heard(5, 1.0, 0.0, 0.0)]).progress == 2.0


def test_hearing_nobody_keeps_its_own_state_at_the_swarm_s_step() -> None:
    assert rejoined_state(_fresh(), 40, []) == replace(_fresh(), step=40)


def test_ff14_takes_the_most_recent_region_pose() -> None:
    a = replace(_heard(1, 1.0, 0.0, 0.0), region_stamp=8, region_progress=0.8,
                region_progress_prev=0.7)  # fmt: skip
    b = replace(_heard(2, 1.0, 0.0, 0.0), region_stamp=9, region_progress=0.9,
                region_progress_prev=0.8)  # fmt: skip
    got = rejoined_state(_fresh(), 12, [a, b])
    assert (got.region_stamp, got.region_progress, got.region_progress_prev) == (9, 0.9, 0.8)


@given(st.permutations(range(1, N)), st.lists(st.floats(-10, 10), min_size=N, max_size=N))
def test_the_order_of_the_inbox_changes_nothing(order: list[int], values: list[float]) -> None:
    inbox = [_heard(j, values[j], values[j - 1], values[(j + 1) % N]) for j in order]
    assert rejoined_state(_fresh(), 5, inbox) == rejoined_state(_fresh(), 5, sorted(
        inbox, key=lambda m: m.sender))  # fmt: skip
    got = rejoined_state(_fresh(), 5, inbox)
    assert min(values[1:]) <= got.progress <= max(values[1:])


def test_the_mean_stays_within_what_was_heard() -> None:
    """Five neighbours at 6.919721552962034: their correctly rounded sum over 5 is an ulp below
    (hypothesis found it); the estimate is theirs exactly."""
    inbox = [_heard(j, 6.919721552962034, 0.0, 0.0) for j in range(1, 6)]
    assert rejoined_state(_fresh(), 5, inbox).progress == 6.919721552962034


def test_another_late_joiner_s_announcement_is_not_a_neighbour_s_word() -> None:
    announced = _heard(3, 0.0, 0.0, 0.0, step=-1)  # controller.initial_message: step 0's state
    assert rejoined_state(_fresh(), 12, [announced, _heard(4, 2.0, 0.0, 0.0)]).progress == 2.0
    assert rejoined_state(_fresh(), 12, [announced]) == replace(_fresh(), step=12)


@pytest.mark.parametrize("max_age", [0, 3])
def test_an_announcement_after_step_0_is_no_exchange(max_age: int) -> None:
    """A robot restarted mid-mission announces itself (step -1) with the swarm's step-0 state
    before its first step.  Its neighbours take its position for their cells but not its
    progress, v and o into their consensus: in the soak (bench/soak.py, N = 8, realtime) the
    rejoining robot's progress 0 took two neighbours' region estimates from 9.69 to 7.28 and
    8.09 in one step, their targets jumped r/2 back, and their neighbours' plausibility screens
    dropped them (the per-robot path only: no robot starts late in the batch simulator)."""
    square = np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])
    traj = Trajectory((Pose((0.0, 0.0), 0.0, square), Pose((4.0, 0.0), 0.0, square)))
    mission = Mission(traj, Params.for_swarm(3, 1.0, max_age=max_age), Method.PROPOSED)
    on_the_way = dict(step=500, progress=0.6, progress_prev=0.59,
                      velocity=ConsensusState(0.01, 0.002))  # fmt: skip
    me = replace(initial_state(0, mission), **on_the_way)
    neighbour = initial_message(replace(initial_state(1, mission), **on_the_way), (2.6, 0.0))
    late = initial_message(initial_state(2, mission), (2.3, 0.3))
    assert (neighbour.step, late.step, late.progress) == (499, -1, 0.0)
    told = step(me, (2.2, 0.0), [neighbour, late], mission)
    as_if_in = replace(late, progress=0.6, velocity=ConsensusState(0.01, 0.002),
                       overspeed=ConsensusState(0.5, 0.1))  # fmt: skip
    other = step(me, (2.2, 0.0), [neighbour, as_if_in], mission)
    alone = step(me, (2.2, 0.0), [neighbour], mission)
    for s in (other.state, alone.state):
        assert (told.state.progress, told.state.velocity, told.state.overspeed) == (
            s.progress, s.velocity, s.overspeed)  # fmt: skip
    # the degree it announces counts its exchanges only, as its own Metropolis weights do
    # (counting the announcement too, its neighbour's weight for it would differ from its own)
    assert told.message.degree == alone.message.degree == 1
    if max_age == 0:  # its position is in the cell (age-aware: too old, 500 > 3, forgotten)
        assert told.report.deploy.cell == other.report.deploy.cell != alone.report.deploy.cell
    # at step 0 every robot's state is step 0's: the announcements are the exchange (Alg. 2),
    # and with age-aware neighbours, as long as they are young enough (max_age)
    for k in range(max_age + 1):
        me = replace(initial_state(0, mission), step=k)
        first = [step(me, (-0.2, 0.0), [replace(late, progress=x, position=(0.2, 0.0))],
                      mission) for x in (0.0, 0.1)]  # fmt: skip
        assert first[0].state.progress != first[1].state.progress
