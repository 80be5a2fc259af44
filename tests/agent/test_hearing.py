"""Tests of age-aware neighbours (agent.core.hearing): ages, the age-aware cell (exact), the
memory that reordering cannot rewind, the staleness and spread alarms of eq. (1), and that
with zero ages everything else is what the paper's step computes, bit for bit."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.core.cell import cell_of, polygon_halfplanes
from agent.core.consensus import UNKNOWN_AGE, ConsensusState, FloodTable
from agent.core.controller import (
    Method,
    Mission,
    initial_message,
    initial_state,
    neighbour_feedforwards,
    step,
)
from agent.core.deploy import deploy_step
from agent.core.hearing import (
    SILENCE_PROBABILITY,
    UNTOLD_SILENCE,
    aged_flood,
    deploy_gain,
    extrapolated,
    extrapolated_progress,
    feedforward_mismatch,
    followed,
    hear,
    max_age_for,
    neighbourhood,
    news_since,
    pose_spread,
    predicted,
    presumed_motion,
    previous,
    rearrangement,
    spread_term,
    stale_term,
    staleness,
    with_alarms,
)
from agent.core.messages import RobotMessage, message_age
from agent.core.params import Params
from agent.core.region import Pose, RigidMotion, Trajectory

N = 4
BIG = [(-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)]


def message(sender: int, step: int, position=(0.0, 0.0), d: float = 0.0, **kw) -> RobotMessage:
    values = np.zeros((N, 3))
    values[sender] = (1.0, d, 0.0)
    ages = np.full(N, UNKNOWN_AGE, dtype=np.int32)
    ages[sender] = 0
    return RobotMessage(
        sender=sender,
        step=step,
        position=position,
        degree=1,
        progress=kw.get("progress", 0.0),
        overspeed=ConsensusState(),
        velocity=ConsensusState(kw.get("v", 0.0), 0.0),
        flood=FloodTable(ages, values),
    )


def test_age_is_steps_since_the_announced_position() -> None:
    # a message of step m announces the position for step m+1: fresh at step m+1
    assert message_age(5, message(1, 4)) == 0
    assert message_age(7, message(1, 4)) == 2
    assert message_age(3, message(1, 4)) == 0  # from a robot ahead: no negative age


def test_age_aware_cell_is_shrunk_by_a_share_of_the_travel_exactly() -> None:
    """Robot 0 at the origin, r = 1; robot 1 announced (0.6, 0) two steps ago and moved 0.1
    in its last step, no feedforward: rho = 2 * 0.1 = 0.2; with stale_shrink 0.25 the bisector
    x <= 0.3 becomes x <= 0.25 and the cell is disk(0, 0.5) cut there."""
    m = message(1, 2, (0.6, 0.0), d=0.1)
    heard, ages, fresh = hear((), [m], 0, 5, 4)
    assert ages == [2] and fresh == [True]
    neighbours, rho, _ = neighbourhood(
        heard, ages, fresh, [None] * len(heard), None, (0.0, 0.0), 1.0
    )
    assert neighbours == [(1, (0.6, 0.0))] and rho == [0.2]
    hps = polygon_halfplanes(BIG)
    shrink = Params(n=N, r=1.0).stale_shrink * 0.2
    got = deploy_step(0, (0.0, 0.0), neighbours, BIG, hps, None, 1.0, 0.0, [shrink])
    want = cell_of((0.0, 0.0), 0.5, [*hps, (1.0, 0.0, 0.3 - 0.05)])
    assert shrink == 0.05 and got.cell == want
    assert got.n_i == 0.6  # l.2 on the presumed position


def test_neighbour_is_presumed_moved_by_the_feedforward() -> None:
    motion = RigidMotion(shift=(0.125, 0.0))
    m = message(1, 2, (0.5, 0.0), d=0.15)
    assert predicted(m, 2, motion) == ((0.75, 0.0), 0.0)
    assert math.isclose(rearrangement(m, motion), 0.025)
    assert rearrangement(m, None) == 0.15
    assert predicted(m, 0, motion) == ((0.5, 0.0), 0.0)


def test_with_an_earlier_message_the_neighbour_is_between_the_feedforward_and_its_velocity() -> (
    None
):
    """Robot 1 announced (0.1, 0) at step 4 and (0.5, 0.25) at step 6 (0.2, 0.125 a step);
    three steps later the feedforward (0.125, 0) a step puts it at (0.875, 0.25), its own
    velocity at (1.1, 0.625): it is presumed at the midpoint, within half their distance,
    and rho is that half (more than 3 * s_1 = 0)."""
    motion = RigidMotion(shift=(0.125, 0.0))
    earlier, newest = message(1, 4, (0.1, 0.0)), message(1, 6, (0.5, 0.25))
    heard, ages, fresh = hear([earlier], [newest], 0, 10, 4)
    assert heard == [newest] and ages == [3]
    before = previous([earlier], [newest], heard)
    assert before == [earlier]
    assert np.allclose(extrapolated(newest, 3, earlier), (1.1, 0.625), rtol=0, atol=1e-15)
    assert followed(newest, 3, motion) == (0.875, 0.25)
    (x, y), spread = predicted(newest, 3, motion, earlier)
    assert np.allclose((x, y, spread), (0.9875, 0.4375, 0.5 * math.hypot(0.225, 0.375)))
    neighbours, rho, _ = neighbourhood(heard, ages, fresh, before, motion, (0.0, 0.0), 2.0)
    assert neighbours == [(1, (x, y))] and rho == [spread]
    assert predicted(newest, 0, motion, earlier) == ((0.5, 0.25), 0.0)  # fresh: as announced
    # a reordered older one is neither the newest nor its predecessor; nothing earlier: None
    older = message(1, 2, (9.0, 9.0))
    assert previous([earlier, newest], [older], [newest]) == [earlier]
    assert previous([], [newest], [newest]) == [None]


def test_a_neighbours_feedforward_is_its_own_region_estimates_last_step() -> None:
    """On a leg that translates by (2, 0) (and rotates 0.3), a neighbour that announced
    progress 0.5 at v 0.1 moved its region from 0.4 to 0.5 (fresh), and from 0.6 to 0.7 two
    steps later; one that has arrived does not move."""
    traj = _mission(1).trajectory  # legs: (0.5, 0.5) -> (3, 0.5), turning 0.3
    m = message(1, 4, (1.0, 0.5), progress=0.5, v=0.1)
    assert presumed_motion(traj, m, 0) == traj.motion(0.4, 0.5)
    got = presumed_motion(traj, m, 2)
    before = traj.advance(0.5, 0.1)
    assert got is not None and got == traj.motion(before, traj.advance(before, 0.1))
    assert math.isclose(got.angle, 0.03)
    assert presumed_motion(traj, replace(m, progress=traj.final), 0) is None
    assert presumed_motion(traj, replace(m, velocity=ConsensusState()), 0) is None


def test_each_method_knows_its_neighbours_feedforwards_from_their_messages() -> None:
    mission = _mission(3)
    m = message(1, 4, (1.0, 0.5), progress=0.5, v=0.1)
    ff14 = replace(m, region_stamp=4, region_progress=0.5, region_progress_prev=0.4)
    traj = mission.trajectory
    assert neighbour_feedforwards(mission, [m], [1]) == {1: presumed_motion(traj, m, 1)}
    # [14]: the motion between the two true poses it knows, whatever its own progress
    got = neighbour_feedforwards(replace(mission, method=Method.FF14), [ff14], [1])
    assert got == {1: traj.motion(0.4, 0.5)}
    assert neighbour_feedforwards(replace(mission, method=Method.LLOYD), [m], [1]) == {1: None}
    # silent for the partition horizon or longer: it holds ("Partitions")
    assert neighbour_feedforwards(mission, [m, replace(m, sender=2)], [3, 2], 3) == {
        1: None,
        2: presumed_motion(traj, m, 2),
    }


def test_the_feedforward_mismatch_is_how_far_apart_the_two_motions_take_the_midpoint() -> None:
    up, right = RigidMotion(shift=(0.0, 0.2)), RigidMotion(shift=(0.1, 0.0))
    assert feedforward_mismatch(up, up, (0.0, 0.0), (1.0, 0.0)) == 0.0
    assert feedforward_mismatch(up, None, (0.0, 0.0), (1.0, 0.0)) == 0.2
    both = feedforward_mismatch(up, right, (0.0, 0.0), (1.0, 0.0))
    assert math.isclose(both, math.hypot(0.1, 0.2))
    quarter = RigidMotion(angle=math.pi / 2)  # about the origin: the midpoint (1, 0) to (0, 1)
    assert math.isclose(feedforward_mismatch(quarter, None, (0.0, 0.0), (2.0, 0.0)), math.sqrt(2))
    # symmetric: both robots of a pair compute the same delta, so each takes half
    assert feedforward_mismatch(right, quarter, (0.0, 0.0), (2.0, 0.0)) == feedforward_mismatch(
        quarter, right, (2.0, 0.0), (0.0, 0.0)
    )


@settings(max_examples=80, deadline=None, database=None)
@given(
    st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4)),
    st.floats(0.0, 2 * math.pi),
    st.floats(0.05, 0.9),
    st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
    st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
)
def test_two_robots_that_shrink_by_half_the_mismatch_stay_apart_under_their_own_motions(
    p, heading, gap, shift_i, shift_j
) -> None:
    """Two robots whose feedforwards translate differently (region estimates on either side
    of a waypoint): each moves its cell's centroid by its own motion.  With half-planes shrunk
    by the margin plus half the mismatch they end at least twice the margin apart, as Alg. 1's
    cells under one motion do; the paper's cells (no mismatch term) do not guarantee it."""
    r, margin = 1.0, 0.01
    q = (p[0] + gap * math.cos(heading), p[1] + gap * math.sin(heading))
    a_i, a_j = RigidMotion(shift=shift_i), RigidMotion(shift=shift_j)
    delta = feedforward_mismatch(a_i, a_j, p, q)
    hps = polygon_halfplanes(BIG)
    t_i = deploy_step(0, p, [(1, q)], BIG, hps, a_i, r, margin, [0.5 * delta]).target
    t_j = deploy_step(1, q, [(0, p)], BIG, hps, a_j, r, margin, [0.5 * delta]).target
    assert math.hypot(t_i[0] - t_j[0], t_i[1] - t_j[1]) >= 2 * margin - 1e-9


def test_the_deploy_gain_is_one_over_one_plus_half_the_mean_age_within_r() -> None:
    near = [(1, (0.5, 0.0)), (2, (0.0, 0.9)), (3, (3.0, 0.0))]  # robot 3 beyond r = 1
    assert deploy_gain((0.0, 0.0), near, [1, 3, 40], 1.0) == 1.0 / (1.0 + 0.5 * 2.0)
    assert deploy_gain((0.0, 0.0), near, [0, 0, 5], 1.0) == 1.0  # all fresh: the paper's
    assert deploy_gain((0.0, 0.0), [], [], 1.0) == 1.0


def test_a_gain_takes_that_share_of_the_way_to_the_centroid_exactly() -> None:
    """Robot 0 at (0.25, 0) with nobody near, r = 1, in the big square: its cell is the
    disk of radius 0.5 around it, whose centroid is itself up to rounding; a neighbour at
    (1, 0) cuts it at x <= 0.625, and half the way to that centroid is taken."""
    hps = polygon_halfplanes(BIG)
    full = deploy_step(0, (0.25, 0.0), [(1, (1.0, 0.0))], BIG, hps, None, 1.0)
    half = deploy_step(0, (0.25, 0.0), [(1, (1.0, 0.0))], BIG, hps, None, 1.0, 0.0, None, 0.5)
    assert full.cell == half.cell and full.target != half.target
    assert half.target == (0.25 + 0.5 * (full.target[0] - 0.25), 0.0 + 0.5 * full.target[1])


def test_zero_travel_changes_no_bit_of_the_cell() -> None:
    hps = polygon_halfplanes(BIG)
    heard = [(1, (0.6, 0.1)), (2, (-0.3, 0.4)), (3, (0.2, -0.7))]
    plain = deploy_step(0, (0.0, 0.0), heard, BIG, hps, None, 1.0, 0.01)
    aware = deploy_step(0, (0.0, 0.0), heard, BIG, hps, None, 1.0, 0.01, [0.0, 0.0, 0.0])
    assert plain == aware


def test_a_reordered_older_message_never_replaces_a_newer_one() -> None:
    newer = message(1, 8, (0.5, 0.0))
    older = message(1, 6, (0.1, 0.0))
    heard, ages, fresh = hear([newer], [older], 0, 9, 4)
    assert heard == [newer] and ages == [0] and fresh == [True]
    heard, _, _ = hear([older], [newer], 0, 9, 4)
    assert heard == [newer]


@settings(max_examples=60, database=None, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 3), st.integers(0, 20)), max_size=12), st.randoms())
def test_memory_holds_the_newest_message_whatever_the_order_of_arrival(sent, rnd) -> None:
    """Messages delivered in any order over several steps: the memory ends with the newest of
    each sender (those within max_age)."""
    msgs = [message(j, m, (0.1 * j, 0.01 * m)) for j, m in set(sent)]
    rnd.shuffle(msgs)
    memory: list[RobotMessage] = []
    for chunk in range(0, len(msgs), 3):
        memory, _, _ = hear(memory, msgs[chunk : chunk + 3], 0, 21, 100)
    want = {}
    for m in msgs:
        if m.sender not in want or m.step > want[m.sender].step:
            want[m.sender] = m
    assert memory == [want[s] for s in sorted(want)]


def test_messages_older_than_the_bound_are_dropped() -> None:
    heard, ages, _ = hear([message(1, 2), message(2, 5)], [], 0, 8, 3)
    assert [m.sender for m in heard] == [2] and ages == [2]


def test_remembered_neighbour_is_kept_only_while_it_cannot_have_left_the_range() -> None:
    m_near = message(1, 2, (0.5, 0.0), d=0.125)  # age 2: rho 0.25, 0.5 + 0.25 <= 1: kept
    m_edge = message(2, 2, (0.0, 0.8), d=0.125)  # 0.8 + 0.25 > 1: may have left: forgotten
    heard, ages, fresh = hear([m_near, m_edge], [], 0, 5, 4)
    neighbours, rho, _ = neighbourhood(
        heard, ages, fresh, [None] * len(heard), None, (0.0, 0.0), 1.0
    )
    assert neighbours == [(1, (0.5, 0.0))] and rho == [0.25]
    # heard this step, the same message counts (the relay gated it by range)
    heard, ages, fresh = hear([], [m_edge], 0, 5, 4)
    assert neighbourhood(heard, ages, fresh, [None] * len(heard), None, (0.0, 0.0), 1.0)[0] == [
        (2, (0.0, 0.8))
    ]


def test_a_silent_neighbour_not_known_alive_may_have_left_by_its_whole_last_travel():
    """With the region moving (0.1, 0) a step, robots that travelled 0.125 rearranged only
    0.025, but a dead one's ghost would follow the region for ever.  Robot 2 announced
    (0, 0.8).  Silent 2 steps (``UNTOLD_SILENCE``) it is known alive: presumed (0.2, 0.8),
    0.825 + 2 * 0.025 <= 1, kept.  Silent 3 steps: presumed (0.3, 0.8), 0.854; with news of
    it since, 0.854 + 3 * 0.025 <= 1, kept; without, it may be a ghost: 0.854 + 3 * 0.125 > 1,
    forgotten.  Robot 1, presumed (0.8, 0) at age 3, likewise (0.875 <= 1 < 1.175)."""
    motion = RigidMotion(shift=(0.1, 0.0))
    assert UNTOLD_SILENCE == 2
    edge2 = message(2, 2, (0.0, 0.8), d=0.125)
    heard, ages, fresh = hear([edge2], [], 0, 5, 4)
    neighbours, rho, kept = neighbourhood(heard, ages, fresh, [None], motion, (0, 0), 1.0)
    assert ages == [2] and [j for j, _ in neighbours] == [2] and kept == [2]
    assert math.isclose(rho[0], 0.05)
    near, edge3 = message(1, 1, (0.5, 0.0), d=0.125), message(2, 1, (0.0, 0.8), d=0.125)
    heard, ages, fresh = hear([near, edge3], [], 0, 5, 4)
    assert ages == [3, 3]
    for news, want in (([True, True], [1, 2]), ([True, False], [1]), ([False, False], [])):
        neighbours, rho, _ = neighbourhood(
            heard, ages, fresh, [None, None], motion, (0, 0), 1.0, news=news
        )
        assert [j for j, _ in neighbours] == want
        assert all(math.isclose(x, 0.075) for x in rho)


def test_news_of_a_neighbour_is_its_flood_entry_younger_than_its_message() -> None:
    """Robot 1's entry is 1 step old, its message 3: news.  Robot 2's entry is as old as its
    message (a dead robot's always is): none.  Robot 3 unknown, robot 7 not in the table."""
    table = FloodTable(np.array([0, 1, 4, UNKNOWN_AGE], dtype=np.int32), np.zeros((N, 3)))
    messages = [message(1, 0), message(2, 0), message(3, 0), replace(message(1, 0), sender=7)]
    assert news_since(table, messages, [3, 4, 5, 3]) == [True, False, False, False]


def test_the_step_keeps_a_silent_neighbour_that_its_flood_table_has_news_of() -> None:
    """Robot 0 at step 7, its region moving about 0.24 a step (its progress 0 -> 0.1), remembers
    robot 1's message of step 3 (age 3; d 0.25, moving with the region): with robot 1's flood
    entry 1 step old, it is kept (the robot's nearest neighbour, n_i 0.35); with none, it may
    be a ghost gone 0.75 any way, and robot 0 deploys alone (n_i inf) toward its cell's far
    side."""
    mission = _mission(5)
    me = replace(initial_state(0, mission), step=7, progress=0.1, progress_prev=0.0)
    silent = message(1, 3, (0.0, 0.5), d=0.25)
    outs = []
    for entry in (1, UNKNOWN_AGE):
        ages = me.flood.ages.copy()
        ages[1] = entry
        told = replace(me, flood=FloodTable(ages, me.flood.values))
        outs.append(step(told, (0.4, 0.5), [], mission, None, False, [silent]))
    kept, alone = outs
    assert math.isclose(kept.report.deploy.n_i, 0.3521775186438099, rel_tol=1e-9)
    assert alone.report.deploy.n_i == math.inf
    assert kept.target[0] < 0.7 < 1.0 < alone.target[0]


def test_an_old_flood_table_counts_its_age_in_hops() -> None:
    m = message(2, 0)
    aged = aged_flood(m.flood, 3)
    assert aged.ages.tolist() == [UNKNOWN_AGE, UNKNOWN_AGE, 3, UNKNOWN_AGE]
    assert aged_flood(m.flood, 0) is m.flood


def test_neighbour_progress_is_advanced_at_its_velocity() -> None:
    square = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
    traj = Trajectory((Pose((0.0, 0.0), 0.0, square), Pose((10.0, 0.0), 0.0, square)))
    m = message(1, 3, progress=0.2, v=0.05)
    assert extrapolated_progress(traj, m, 0) == 0.2
    assert extrapolated_progress(traj, m, 2) == traj.advance(traj.advance(0.2, 0.05), 0.05)


# ----------------------------------------------------------------------------------------
# the staleness alarm (eq. 1, third term)

P = Params(n=10, r=1.0, stale_warning=0.1, stale_alarm=0.3)


def test_stale_term_exact() -> None:
    assert stale_term(0.0, P) == 0.0
    assert stale_term(0.1, P) == 0.0
    assert math.isclose(stale_term(0.2, P), 0.5)
    assert stale_term(0.3, P) == 1.0
    assert stale_term(5.0, P) == 1.0


@settings(max_examples=200, database=None, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 2.0), st.floats(0.0, 2.0), st.floats(0.0, 2.0))
def test_the_alarms_only_add_and_saturate(o, x1, x2, psi) -> None:
    lo, hi = sorted((x1, x2))
    assert with_alarms(o, 0.0, 0.0, P) == o  # no staleness, no spread: the paper's o
    assert o <= with_alarms(o, lo, psi, P) <= with_alarms(o, hi, psi, P) <= 1.0  # monotone
    assert o <= with_alarms(o, psi, lo, P) <= with_alarms(o, psi, hi, P) <= 1.0
    if hi >= P.stale_alarm * P.r:
        assert with_alarms(o, hi, 0.0, P) == 1.0
    if hi >= P.spread_alarm * P.r:
        assert with_alarms(o, 0.0, hi, P) == 1.0


def test_spread_term_exact() -> None:
    # the defaults: warning 0.05 r, alarm 0.5 r
    assert spread_term(0.0, P) == 0.0
    assert spread_term(0.05, P) == 0.0
    assert math.isclose(spread_term(0.275, P), 0.5)
    assert spread_term(0.5, P) == 1.0


def test_pose_spread_is_the_farthest_vertex_between_the_region_estimates() -> None:
    square = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
    # a translation 2.0 long: 0.15 of the leg is 0.3 for every vertex
    shift = Trajectory((Pose((0.0, 0.0), 0.0, square), Pose((2.0, 0.0), 0.0, square)))
    assert math.isclose(pose_spread(shift, 0.25, [0.2, 0.4]), 0.3)
    assert pose_spread(shift, 0.25, []) == 0.0
    assert pose_spread(shift, 0.25, [0.25]) == 0.0
    # a quarter turn in place: half of it turns each corner of the unit square about its
    # centre (sqrt(0.5) away) by 45 degrees, a chord of 2 sqrt(0.5) sin(22.5 deg)
    centred = square - 0.5
    turn = Trajectory((Pose((0.0, 0.0), 0.0, centred), Pose((0.0, 0.0), math.pi / 2, centred)))
    chord = 2.0 * math.sqrt(0.5) * math.sin(math.pi / 8)
    assert math.isclose(pose_spread(turn, 0.0, [0.5]), chord)


def test_staleness_is_the_mean_uncertainty_of_the_neighbours_within_r() -> None:
    neighbours = [(1, (0.5, 0.0)), (2, (0.0, 0.8)), (3, (3.0, 0.0))]
    assert math.isclose(staleness((0.0, 0.0), neighbours, [0.1, 0.3, 9.0], 1.0), 0.2)
    assert staleness((0.0, 0.0), [], [], 1.0) == 0.0


# ----------------------------------------------------------------------------------------
# the controller: with fresh messages, age-awareness changes no bit (the spread alarm aside)


def _mission(max_age: int, **params: float) -> Mission:
    square = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
    traj = Trajectory((Pose((0.5, 0.5), 0.0, square), Pose((3.0, 0.5), 0.3, square)))
    return Mission(traj, Params(n=N, r=0.8, max_age=max_age, **params), Method.PROPOSED)


def test_fresh_messages_give_the_papers_step_bit_for_bit() -> None:
    """Every robot hears every other one each step (no impairment, all within r): the ages
    are 0, the memory adds nobody, and every output equals max_age = 0's, the spread alarm
    and the feedforward mismatch aside (off here: both act on the pose consensus' own
    disagreement, which a perfect radio leaves too; at their defaults this mission's outputs
    differ)."""
    positions = [(0.3, 0.3), (0.7, 0.3), (0.7, 0.7), (0.3, 0.7)]
    runs = []
    for max_age in (0, 3):
        mission = _mission(max_age, spread_warning=10.0, spread_alarm=11.0, mismatch_shrink=0.0)
        states = [initial_state(i, mission) for i in range(N)]
        pos = list(positions)
        outbox = [initial_message(s, p) for s, p in zip(states, pos, strict=True)]
        memory: list[tuple] = [()] * N
        trace = []
        for _ in range(12):
            outs = [
                step(states[i], pos[i], outbox, mission, None, False, memory[i]) for i in range(N)
            ]
            states = [o.state for o in outs]
            memory = [o.memory for o in outs]
            pos = [o.target for o in outs]
            outbox = [o.message for o in outs]
            trace.append((pos, [o.state.progress for o in outs], [o.message for o in outs]))
        runs.append(trace)
    assert runs[0] == runs[1]


def test_a_neighbour_whose_region_estimate_is_far_ahead_raises_the_alarm() -> None:
    """eq. (1)'s fourth term in the step: on the leg 2.5 long, r 0.8 (warning 0.04, alarm
    0.4), a neighbour 0.3 legs ahead (0.75 apart) saturates o; one 0.01 ahead (0.025) leaves
    the paper's o."""
    mission = _mission(3)
    paper_mission = replace(mission, params=mission.params.with_(max_age=0))
    me = initial_state(0, mission)
    overspeeds, papers = [], []
    for ahead in (0.01, 0.3):
        other = replace(initial_state(1, mission), progress=ahead, progress_prev=ahead)
        heard = [initial_message(other, (0.6, 0.5))]
        out = step(me, (0.4, 0.5), heard, mission, None, False, ())
        overspeeds.append(out.report.overspeed_local)
        papers.append(step(me, (0.4, 0.5), heard, paper_mission).report.overspeed_local)
    assert overspeeds == [papers[0], 1.0]
    assert papers[1] < 1.0


def test_only_neighbours_heard_at_age_0_count_in_the_spread() -> None:
    """A neighbour heard a step late (age 1) with its estimate 0.3 legs ahead: its pose is a
    prediction (the staleness term answers for it), and the spread leaves o as it is with
    the neighbour level."""
    mission = _mission(3)
    me = replace(initial_state(0, mission), step=1)  # its step -1 message is 1 step old
    overspeeds = []
    for ahead in (0.0, 0.3):
        other = replace(initial_state(1, mission), progress=ahead, progress_prev=ahead)
        out = step(me, (0.4, 0.5), [initial_message(other, (0.6, 0.5))], mission, None, False)
        overspeeds.append(out.report.overspeed_local)
    assert overspeeds[0] == overspeeds[1] < 1.0


def test_a_silent_neighbour_past_max_age_is_held_where_it_was_presumed_at_max_age() -> None:
    """silent_hold (module "Partitions"): robot 1 announced (0.25, 0) at step 2 and moved
    0.0625 with the region (shift 0.0625 a step: no rearrangement); at step 9 its message is
    6 steps old, max_age 3: kept, at its position presumed at age 3, (0.4375, 0), with age 3
    and rho 0.  Without silent_hold it is forgotten."""
    motion = RigidMotion(shift=(0.0625, 0.0))
    m = message(1, 2, (0.25, 0.0), d=0.0625)
    heard, ages, fresh = hear([m], [], 0, 9, 3 + 10)
    assert ages == [6] and fresh == [False]
    neighbours, rho, kept = neighbourhood(heard, ages, fresh, [None], motion, (0.0, 0.0), 1.0, 3)
    assert neighbours == [(1, (0.4375, 0.0))] and kept == [3] and rho == [0.0]
    assert hear([m], [], 0, 9, 3)[0] == []  # silent_hold 0: forgotten at max_age


def test_a_robot_that_heard_none_of_its_neighbours_past_max_age_holds() -> None:
    """silent_hold: robot 0 remembers only robot 1, silent for 7 steps (max_age 3): it holds
    where it is (its target is its position), pauses its region (eq. 4's v_lim = 0), and
    keeps robot 1 in its memory.  The same with a fresh neighbour, or with silent_hold 0
    (robot 1 forgotten: robot 0 deploys alone), moves it."""
    here = (0.4, 0.5)
    old = initial_message(replace(initial_state(1, _mission(3)), step=3), (0.6, 0.5))
    targets = []
    for silent_hold, inbox in ((5, []), (0, []), (5, [old])):
        mission = _mission(3, silent_hold=silent_hold)
        me = replace(initial_state(0, mission), step=10)
        memory = [old] if not inbox else []
        fresh = [replace(old, step=9)] if inbox else []
        out = step(me, here, fresh, mission, None, False, memory)
        targets.append(out.target)
        if silent_hold and not inbox:
            assert out.target == here and out.report.v_lim == 0.0
            assert out.report.deploy.d_i == 0.0 and [m.sender for m in out.memory] == [1]
    assert targets[1] != here and targets[2] != here


def test_silent_hold_needs_max_age() -> None:
    with pytest.raises(ValueError, match="silent_hold needs max_age"):
        Params(n=N, r=0.8, silent_hold=3)


def test_the_memory_is_the_latency_plus_the_longest_silence_the_loss_explains() -> None:
    # exact: 0.2^3 = 0.008 > 1/256 >= 0.2^4 = 0.0016; 0.5^8 = 1/256; 0.7^15 > 1/256 >= 0.7^16
    assert [max_age_for(0, p) for p in (0.0, 0.1, 0.2, 0.3, 0.5, 0.7)] == [1, 3, 4, 5, 8, 16]
    assert max_age_for(2, 0.2) == 6  # the realtime test's radio: 150 + 10 ms at T = 0.1 s
    for bad in ((-1, 0.2), (0, 1.0), (0, -0.1)):
        with pytest.raises(ValueError):
            max_age_for(*bad)


@given(st.integers(0, 5), st.floats(0.0, 0.95))
def test_the_memory_margin_is_the_fewest_losses_in_a_row_no_likelier_than_the_bound(
    latency: int, loss: float
) -> None:
    margin = max_age_for(latency, loss) - latency
    assert margin >= 1 and loss**margin <= SILENCE_PROBABILITY
    assert margin == 1 or loss ** (margin - 1) > SILENCE_PROBABILITY
