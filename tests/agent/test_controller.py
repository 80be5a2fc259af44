"""Tests of Alg. 1 (agent.core.deploy.deploy_step) and Alg. 2 (agent.core.controller.step): cells
that never overlap (also with re-entry), coincident robots, rigid-motion invariance, inbox
order, static convergence (one robot, and Lloyd with n = 9), the proposed method on a static
region, pose consensus, the final pose, the operator's hold, and how [14] and Lloyd receive the
region pose.

Every behaviour runs on the three paths of tests/step_paths.py (``path``): the per-robot step,
the batch step of one row, and the batch step of all the robots (netsim.sim.batch), so the
batch mirror cannot drift from the behaviour unnoticed.  The few tests on one path say why.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point as SPoint
from shapely.geometry import Polygon
from step_paths import ALL_PATHS, StepPath

from agent.core.cell import Cell, polygon_halfplanes, voronoi_cell
from agent.core.controller import (
    Method,
    Mission,
    initial_message,
    initial_state,
    step,
)
from agent.core.deploy import deploy_step, split_halfplane
from agent.core.messages import latest_by_sender
from agent.core.params import Params, default_radius
from agent.core.region import Pose, RigidMotion, Trajectory, as_points, estimate_motion
from netsim.sim.metrics import pair_stats, true_coverage
from netsim.sim.simulator import constant_speed_schedule, lloyd_deploy, random_points_in

PROPS = settings(
    max_examples=60,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)

UNIT_SQUARE = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
QUAD_SEGS = 256
# relative area deficit of shapely's buffered circle (a regular 1024-gon)
BUFFER_REL_ERR = (2.0 * math.pi / (4 * QUAD_SEGS)) ** 2 / 6.0


def shape_of(cell: Cell):
    if not cell.vertices:
        return Polygon()
    return Polygon(cell.vertices).intersection(
        SPoint(cell.center).buffer(cell.radius, quad_segs=QUAD_SEGS)
    )


def deploy_all(region, robots, r, motion=None, margin=0.0):
    """Alg. 1 for every robot; each hears every other one (deploy_step keeps those within r)."""
    hs = polygon_halfplanes(region)
    return [
        deploy_step(
            i, p, [(j, q) for j, q in enumerate(robots) if j != i], region, hs, motion, r, margin
        )
        for i, p in enumerate(robots)
    ]


def deploy_on(path: StepPath, region, robots, r):
    """Alg. 1 for every robot as a controller step on ``path`` computes it: a static region
    (so no feedforward), no margin; each robot hears every other one."""
    traj = Trajectory((Pose((0.0, 0.0), 0.0, np.array(region, dtype=float)),))
    mission = Mission(traj, Params.for_swarm(len(robots), r=r))
    states = [initial_state(i, mission) for i in range(len(robots))]
    sent = [initial_message(s, p) for s, p in zip(states, robots, strict=True)]
    inboxes = [[m for m in sent if m.sender != i] for i in range(len(robots))]
    return [o.report.deploy for o in path.many(states, robots, inboxes, mission)]


def assert_no_overlap(results, region, r):
    shapes = [shape_of(d.cell) for d in results]
    union = shapely.union_all(shapes, grid_size=1e-9)
    assert sum(s.area for s in shapes) == pytest.approx(union.area, abs=1e-7)
    region_shape = Polygon(region).buffer(1e-9)
    for d, s in zip(results, shapes, strict=True):
        # inside the region estimate and inside the disk around the (re-entry) anchor
        assert s.difference(region_shape).area <= 1e-12
        assert math.dist(d.cell.center, d.anchor) == 0.0
        assert d.cell.radius == max(0.5 * r - d.e_i, 0.0)  # r/2 - e_i: see deploy_step
        assert d.cell.area == pytest.approx(
            s.area, abs=2.0 * BUFFER_REL_ERR * math.pi * (0.5 * r) ** 2 + 1e-12
        )


@st.composite
def regions(draw):
    """A convex region: a V-gon inscribed in an ellipse, rotated and placed (CCW)."""
    v = draw(st.integers(3, 16))
    a = draw(st.floats(0.3, 1.0))
    b = draw(st.floats(0.3, 1.0))
    phi = draw(st.floats(-math.pi, math.pi))
    cx, cy = draw(st.floats(-1, 1)), draw(st.floats(-1, 1))
    t = 2 * math.pi * np.arange(v) / v
    body = np.column_stack((a * np.cos(t), b * np.sin(t)))
    c, s = math.cos(phi), math.sin(phi)
    pts = body @ np.array([[c, -s], [s, c]]).T + [cx, cy]
    return [(float(x), float(y)) for x, y in pts]


@st.composite
def swarms(draw, outside: bool):
    """Distinct robots in (or, with ``outside``, also around) a region."""
    region = draw(regions())
    xs = [p[0] for p in region]
    ys = [p[1] for p in region]
    grow = 0.6 if outside else 0.0
    m = draw(st.integers(2, 12))
    robots: list[tuple[float, float]] = []
    for _ in range(m):
        p = (
            draw(st.floats(min(xs) - grow, max(xs) + grow)),
            draw(st.floats(min(ys) - grow, max(ys) + grow)),
        )
        if not outside and not Polygon(region).buffer(-1e-9).contains(SPoint(p)):
            continue
        if all(math.dist(p, q) >= 1e-3 for q in robots):
            robots.append(p)
    assume(len(robots) >= 2)
    return region, robots


@ALL_PATHS
@PROPS
@given(swarms(outside=False), st.floats(0.1, 2.0))
def test_cells_never_overlap_robots_inside(path, case, r):
    region, robots = case
    assert_no_overlap(deploy_on(path, region, robots, r), region, r)


@ALL_PATHS
@PROPS
@given(swarms(outside=True), st.floats(1.0, 1.5))
def test_cells_never_overlap_with_reentry_when_all_hear_each_other(path, case, scale):
    """Some robots are outside the region: their cells are centred at their re-entry points,
    their Voronoi half-planes are those of the real positions.  With r at least the swarm's
    diameter everyone hears everyone, and the cells stay disjoint."""
    region, robots = case
    pts = np.array(robots)
    diameter = float(np.max(np.hypot(*(pts[:, None] - pts[None, :]).transpose(2, 0, 1))))
    r = scale * diameter + 1e-9
    results = deploy_on(path, region, robots, r)
    assume(any(d.e_i > 0 for d in results))
    assert_no_overlap(results, region, r)
    poly = Polygon(region)
    for d, p in zip(results, robots, strict=True):
        # e_i (Alg. 1 l.9) is the distance to the region, 0 inside
        assert d.e_i == pytest.approx(poly.distance(SPoint(p)), abs=1e-9)
        if d.e_i > 0:
            assert poly.exterior.distance(SPoint(d.anchor)) <= 1e-12  # re-entry on the boundary


@ALL_PATHS
def test_cells_never_overlap_with_reentry_robot_out_of_earshot(path):
    """Robot 0 inside the unit square at (0.5, 0.1); robot 1 outside at (0.5, -0.35), 0.45
    from robot 0 with r = 0.4: they do not hear each other.  Robot 1 re-enters at (0.5, 0); a
    full r/2 half-disk there would lie almost entirely in robot 0's cell (an earlier bug)."""
    robots = [(0.5, 0.1), (0.5, -0.35)]
    r = 0.4
    results = deploy_on(path, UNIT_SQUARE, robots, r)
    assert results[1].anchor == (0.5, 0.0) and results[1].e_i == pytest.approx(0.35)
    assert_no_overlap(results, UNIT_SQUARE, r)


@ALL_PATHS
def test_coincident_robots_get_disjoint_cells(path):
    p = (0.4, 0.5)
    robots = [(0.85, 0.5), p, p]  # robots 1 and 2 at exactly the same point
    r = 0.6
    results = deploy_on(path, UNIT_SQUARE, robots, r)
    assert_no_overlap(results, UNIT_SQUARE, r)
    a, b = results[1].cell, results[2].cell
    assert a.area > 0.01 and b.area > 0.01
    # together they cover what one robot at p would: the split is a partition
    alone = deploy_on(path, UNIT_SQUARE, robots[:2], r)[1].cell
    assert a.area + b.area == pytest.approx(alone.area, abs=1e-12)
    # so they head for different centroids and separate
    assert math.dist(results[1].target, results[2].target) > 0.05
    assert results[1].n_i == 0.0 and results[2].n_i == 0.0


# a pure function of two ids and a point, which the batch step calls itself for coincident
# robots (netsim.sim.batch._bisectors): there is no batch twin to compare
def test_split_halfplane_is_complementary_and_shared():
    p = (0.3, -0.7)
    for i, j in [(0, 1), (3, 17), (12, 5)]:
        hi = split_halfplane(i, j, p, 0.0)
        hj = split_halfplane(j, i, p, 0.0)
        assert hi[0] == -hj[0] and hi[1] == -hj[1] and hi[2] == -hj[2]
        assert hi[0] * p[0] + hi[1] * p[1] == pytest.approx(hi[2], abs=1e-15)  # through p
        assert math.hypot(hi[0], hi[1]) == pytest.approx(1.0, abs=1e-15)
    # with a margin both sides step back from p
    hi = split_halfplane(2, 9, p, 0.01)
    hj = split_halfplane(9, 2, p, 0.01)
    assert hi[2] - (hi[0] * p[0] + hi[1] * p[1]) == pytest.approx(-0.01, abs=1e-15)
    assert hj[2] - (hj[0] * p[0] + hj[1] * p[1]) == pytest.approx(-0.01, abs=1e-15)


def _transform(angle: float, shift: tuple[float, float]):
    c, s = math.cos(angle), math.sin(angle)

    def move(p):
        return (c * p[0] - s * p[1] + shift[0], s * p[0] + c * p[1] + shift[1])

    return move


# Alg. 1 with an arbitrary feedforward motion, which no controller step takes (its motion is
# estimated from its own progress), so on deploy_step alone; the batch twin of the same
# arithmetic is compared with it bit for bit on captured and perturbed swarms, feedforward
# included, in tests/netsim/test_batch.py
@PROPS
@given(
    swarms(outside=True),
    st.floats(0.2, 1.5),
    st.floats(-math.pi, math.pi),
    st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
    st.booleans(),
)
def test_deploy_is_invariant_under_rotation_and_translation(case, r, angle, shift, with_ff):
    """Moving every input (robots, region, feedforward) by a rigid motion T moves every target
    by T and leaves n_i, d_i, e_i and the cell areas unchanged.  (Distinct robots only: the
    split direction of coincident robots is a world-frame convention.)"""
    region, robots = case
    pts = np.array(robots)
    d = np.hypot(*(pts[:, None] - pts[None, :]).transpose(2, 0, 1))
    assume(np.all(np.abs(d - r) > 1e-6))  # nobody exactly at the edge of hearing
    move = _transform(angle, shift)
    motion = RigidMotion(0.2, (0.1, -0.3), (0.05, 0.02)) if with_ff else None
    moved_motion = None
    if motion is not None:
        moved_motion = RigidMotion(
            motion.angle,
            move(motion.pivot),
            _transform(angle, (0.0, 0.0))(motion.shift),
        )
    base = deploy_all(region, robots, r, motion)
    # an empty cell takes the fallback of toward_within_voronoi (tested below)
    assume(all(b.cell.area > 1e-6 * b.cell.radius**2 for b in base))
    moved = deploy_all([move(v) for v in region], [move(p) for p in robots], r, moved_motion)
    tol = 1e-9 * (1.0 + math.hypot(*shift))
    for b, m in zip(base, moved, strict=True):
        mt = move(b.target)
        assert math.dist(m.target, mt) <= tol
        assert m.e_i == pytest.approx(b.e_i, abs=tol)
        assert m.d_i == pytest.approx(b.d_i, abs=tol)
        assert m.n_i == pytest.approx(b.n_i, abs=tol) or (math.isinf(m.n_i) and math.isinf(b.n_i))
        assert m.cell.area == pytest.approx(b.cell.area, abs=tol)


# Robot 1 is outside the unit square behind robot 0, both nearest to the corner (1, 1): robot 1's
# cell is empty (robot 0's bisector cuts it off the region) and it takes the fallback of
# deploy.toward_within_voronoi, the point nearest the re-entry point in an axis-aligned box of
# half-width r/2 around it, clipped by its Voronoi half-planes.
EMPTY_CELL_CASE = [(1.5, 1.2), (1.5, 1.45)]
EMPTY_CELL_R = 0.5


@ALL_PATHS
def test_empty_cell_fallback_heads_for_the_reentry_point_inside_its_voronoi_cell(path):
    res = deploy_on(path, UNIT_SQUARE, EMPTY_CELL_CASE, EMPTY_CELL_R)
    assert res[1].cell.area == 0.0 and res[1].anchor == (1.0, 1.0)
    t = res[1].target
    # on its own side of the bisector y = 1.325, shrunk by the safety distance 0.005 r
    assert t[1] >= 1.325 + 0.005 * EMPTY_CELL_R - 1e-12
    assert math.dist(t, (1.0, 1.0)) < math.dist(EMPTY_CELL_CASE[1], (1.0, 1.0))  # closer


@ALL_PATHS
def test_empty_cell_fallback_moves_at_most_half_r(path):
    res = deploy_on(path, UNIT_SQUARE, EMPTY_CELL_CASE, EMPTY_CELL_R)
    assert res[1].cell.area == 0.0
    assert res[1].d_i <= 0.5 * EMPTY_CELL_R + 1e-12  # was 0.2784 with an axis-aligned box


@ALL_PATHS
def test_empty_cell_fallback_is_rotation_invariant(path):
    move = _transform(math.pi / 6, (0.0, 0.0))
    base = deploy_on(path, UNIT_SQUARE, EMPTY_CELL_CASE, EMPTY_CELL_R)
    moved = deploy_on(
        path, [move(v) for v in UNIT_SQUARE], [move(p) for p in EMPTY_CELL_CASE], EMPTY_CELL_R
    )
    assert math.dist(moved[0].target, move(base[0].target)) < 1e-12  # the robot with a cell
    assert math.dist(moved[1].target, move(base[1].target)) < 1e-9  # axis-aligned box: 0.056


# ----------------------------------------------------------------------------------------
# Alg. 2 through controller.step


def square_shape(side: float) -> np.ndarray:
    h = side / 2
    return np.array([[h, -h], [h, h], [-h, h], [-h, -h]])


def grid(k: int, lo: float, hi: float) -> list[tuple[float, float]]:
    xs = np.linspace(lo, hi, k)
    return [(float(x), float(y)) for y in xs for x in xs]


def lockstep(path: StepPath, mission, positions, steps, broadcast=None, move=True):
    """A minimal in-test lockstep world, stepped on ``path``: radio range r on true positions,
    vehicles reach their targets (unless ``move`` is False).  Returns the per-step (states,
    outputs, positions, inboxes), the final states, outbox and positions."""
    n = len(positions)
    r = mission.params.r
    states = [initial_state(i, mission) for i in range(n)]
    pos = list(positions)
    outbox = [initial_message(states[i], pos[i]) for i in range(n)]
    history = []
    for k in range(steps):
        inboxes = [
            [outbox[j] for j in range(n) if j != i and math.dist(pos[i], pos[j]) <= r]
            for i in range(n)
        ]
        told = [broadcast(k, i) if broadcast is not None else None for i in range(n)]
        outs = path.many(states, pos, inboxes, mission, told)
        history.append((states, outs, list(pos), inboxes))
        states = [o.state for o in outs]
        outbox = [o.message for o in outs]
        if move:
            pos = [o.target for o in outs]
    return history, states, outbox, pos


def moving_square_mission(n: int, method: Method = Method.PROPOSED) -> Mission:
    traj = Trajectory(
        (
            Pose((0.5, 0.5), 0.0, square_shape(1.0)),
            Pose((2.5, 0.5), 0.0, square_shape(1.0)),
            Pose((2.5, 2.5), 0.5, square_shape(0.8)),
        )
    )
    return Mission(traj, Params.for_swarm(n), method)


@ALL_PATHS
@settings(max_examples=20, database=None, deadline=None)
@given(st.permutations(list(range(8))), st.integers(0, 5))
def test_inbox_order_changes_nothing_bitwise(path, perm, extra_steps):
    mission = moving_square_mission(9)
    history, states, outbox, pos = lockstep(path, mission, grid(3, 1 / 6, 5 / 6), 3 + extra_steps)
    i = 4  # the centre robot hears all eight others
    inbox = [outbox[j] for j in range(9) if j != i]
    assert len(inbox) == 8
    ref = step(states[i], pos[i], inbox, mission)  # the per-robot reference, for every path
    shuffled = [inbox[k] for k in perm]
    assert path.one(states[i], pos[i], shuffled, mission) == ref
    # older messages of the same senders (from the previous step) change nothing either
    stale = [o.message for o in history[-1][1] if o.message.sender != i]
    mixed = shuffled[:4] + stale + shuffled[4:]
    random.Random(extra_steps).shuffle(mixed)
    assert path.one(states[i], pos[i], mixed, mission) == ref
    assert [m.sender for m in latest_by_sender(mixed, i)] == [j for j in range(9) if j != i]


@ALL_PATHS
def test_single_robot_converges_to_the_centroid_of_a_static_square(path):
    traj = Trajectory((Pose((0.5, 0.5), 0.0, square_shape(1.0)),))
    mission = Mission(traj, Params.for_swarm(1))
    for start in [(0.1, 0.2), (0.97, 0.03), (-0.5, 0.5)]:  # the last one re-enters
        state = initial_state(0, mission)
        p = start
        first = None
        for _ in range(60):
            out = path.one(state, p, [], mission)
            first = first or out
            state, p = out.state, out.target
        assert math.dist(p, (0.5, 0.5)) < 1e-9
        assert out.report.deploy.d_i < 1e-9  # a fixed point: the robot sits at its centroid
        assert out.report.deploy.cell.centroid == pytest.approx(p, abs=1e-9)
        assert first.report.deploy.e_i == pytest.approx(max(0.0, -start[0]), abs=1e-15)
        assert state.progress == 0.0 and state.velocity.x == 0.0


@ALL_PATHS
def test_single_robot_small_radius_stops_where_its_disk_fits(path):
    """With r/2 < 1/2 every point whose disk lies inside the square is its own centroid:
    the robot walks in from a corner and stops once the disk fits (Lloyd's fixed point)."""
    traj = Trajectory((Pose((0.5, 0.5), 0.0, square_shape(1.0)),))
    mission = Mission(traj, Params.for_swarm(1, r=0.6))
    state = initial_state(0, mission)
    p = (0.05, 0.1)
    for _ in range(200):
        out = path.one(state, p, [], mission)
        state, p = out.state, out.target
    # the approach to the fixed point is slow (the cut-off cap shrinks like its depth^1.5)
    assert out.report.deploy.d_i < 1e-5
    assert min(p) >= 0.3 - 1e-3 and max(p) <= 0.7  # disk of radius 0.3 (almost) inside
    assert min(p) < 0.3 + 1e-3  # ... and not farther in than needed: it stopped
    assert out.report.deploy.cell.area == pytest.approx(math.pi * 0.09, rel=1e-4)


# Lloyd's iteration of the simulator's initial deployment (netsim.sim.simulator.lloyd_deploy),
# not Alg. 2: its batch twin is checked against it in tests/netsim/test_batch.py.
def test_lloyd_converges_to_a_cvt_on_a_static_square_n9():
    square = np.array(UNIT_SQUARE)
    r = default_radius(9)
    start = random_points_in(square, 9, np.random.default_rng(0))
    p, iterations = lloyd_deploy(square, start, r, 1e-6, 5000)
    assert iterations < 5000
    stats = pair_stats(p, r, 0.0)
    cov = true_coverage(p, stats.neighbours, square, r)
    assert cov.residual < 1e-5  # every robot at its centroid
    assert cov.ratio == pytest.approx(1.0, abs=1e-9)  # the cells cover the square
    hs = polygon_halfplanes(UNIT_SQUARE)
    pts = as_points(p)
    areas = [
        voronoi_cell(q, [pts[j] for j in stats.neighbours[i]], hs, 0.5 * r).area
        for i, q in enumerate(pts)
    ]
    assert sum(areas) == pytest.approx(1.0, abs=1e-9)
    assert max(areas) / min(areas) < 1.01  # near-equal cells
    # from this start it is the 3 x 3 grid: each grid point has its own robot next to it
    expected = np.array(grid(3, 1 / 6, 5 / 6))
    dist = np.hypot(*(expected[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
    assert np.all(dist.min(axis=1) < 5e-3)
    assert len(set(dist.argmin(axis=1).tolist())) == 9


@ALL_PATHS
def test_proposed_on_a_static_region_does_nothing(path):
    traj = Trajectory((Pose((0.5, 0.5), 0.0, square_shape(1.0)),))
    mission = Mission(traj, Params.for_swarm(9))
    history, _, _, pos = lockstep(path, mission, grid(3, 1 / 6, 5 / 6), 10)
    for _, outs, _, _ in history:
        for o in outs:
            assert o.report.v_lim == 0.0
            assert o.state.velocity.x == 0.0
            assert o.state.progress == 0.0
            assert o.message.progress == 0.0
    np.testing.assert_allclose(pos, grid(3, 1 / 6, 5 / 6), atol=1e-12)  # already a CVT


@ALL_PATHS
def test_proposed_first_steps_accelerate_by_lead_force_over_mass(path):
    """At a CVT with nothing alarming, o = 0, so eq. (6) gives v_k = k F_L / (delta n) on every
    robot (the consensus of equal values is that value), and the progress integrates it."""
    n = 9
    mission = moving_square_mission(n)
    history, states, _, _ = lockstep(path, mission, grid(3, 1 / 6, 5 / 6), 3)
    inc = 0.25 / n
    for k, (_, outs, _, _) in enumerate(history, start=1):
        for o in outs:
            assert o.report.overspeed_local == 0.0
            assert o.state.velocity.x == pytest.approx(k * inc, abs=1e-15)
    assert states[0].progress == pytest.approx(inc + 2 * inc + 3 * inc, abs=1e-15)
    assert len({s.progress for s in states}) == 1


def line_mission(method: Method, n: int):
    """Robots on a line along x, 0.8 r apart, in a long rectangle translating along y at a
    constant speed: robot h is h hops from the leader 0."""
    r = 0.25
    length = 0.8 * r * (n - 1) + 0.4
    shape = np.array(
        [[length / 2, -0.15], [length / 2, 0.15], [-length / 2, 0.15], [-length / 2, -0.15]]
    )
    cx = 0.8 * r * (n - 1) / 2
    traj = Trajectory((Pose((cx, 0.0), 0.0, shape), Pose((cx, 10.0), 0.0, shape)))
    mission = Mission(traj, Params.for_swarm(n, r=r), method, leader=0)
    positions = [(0.8 * r * i, 0.0) for i in range(n)]
    schedule = constant_speed_schedule(traj, 0.1, r, 40)
    return mission, positions, schedule


@ALL_PATHS
def test_ff14_region_pose_travels_one_hop_per_step(path):
    n = 6
    mission, positions, schedule = line_mission(Method.FF14, n)
    r = mission.params.r
    steps = 12
    # the vehicles stay put, so the hop structure is the path 0 - 1 - ... - 5
    history, *_ = lockstep(
        path,
        mission,
        positions,
        steps,
        broadcast=lambda k, i: schedule[k] if i == mission.leader else None,
        move=False,
    )
    traj = mission.trajectory
    for k, (_, outs, pos, inboxes) in enumerate(history):
        for h, o in enumerate(outs):
            if k >= h:
                assert o.state.region_stamp == k - h  # h_i = hop distance
                assert o.state.region_progress == schedule[k - h]
                assert o.message.region_stamp == k - h
            else:
                assert o.state.region_stamp == 0  # still the initial pose
                assert o.state.region_progress == 0.0
            if k >= h + 1:
                # a constant translation: the extrapolated estimate (Def. 3) is the true pose,
                # and the target is Alg. 1 on it with the exact feedforward
                true = traj.vertices_at(schedule[k])
                motion = estimate_motion(
                    traj.vertices_at(schedule[k - 1]), traj.vertices_at(schedule[k])
                )
                heard = [(m.sender, m.position) for m in inboxes[h]]
                ref = deploy_step(
                    h,
                    pos[h],
                    heard,
                    as_points(true),
                    polygon_halfplanes(as_points(true)),
                    motion,
                    r,
                )
                assert math.dist(o.target, ref.target) < 1e-12


@ALL_PATHS
def test_ff14_broadcast_to_a_non_leader_is_not_a_pose(path):
    n = 3
    mission, positions, schedule = line_mission(Method.FF14, n)
    history, *_ = lockstep(
        path, mission, positions, 4, broadcast=lambda k, i: schedule[k], move=False
    )
    for k, (_, outs, _, _) in enumerate(history):
        assert outs[0].state.region_stamp == k
        assert outs[2].state.region_stamp == max(k - 2, 0)


@ALL_PATHS
def test_lloyd_every_robot_gets_the_pose_and_no_feedforward(path):
    n = 4
    mission, positions, schedule = line_mission(Method.LLOYD, n)
    r = mission.params.r
    traj = mission.trajectory
    history, *_ = lockstep(
        path, mission, positions, 5, broadcast=lambda k, i: schedule[k], move=False
    )
    for k, (_, outs, pos, inboxes) in enumerate(history):
        true = as_points(traj.vertices_at(schedule[k]))
        for i, o in enumerate(outs):
            assert o.state.progress == schedule[k]
            heard = [(m.sender, m.position) for m in inboxes[i]]  # announced positions
            ref = deploy_step(i, pos[i], heard, true, polygon_halfplanes(true), None, r)
            assert o.target == ref.target


@ALL_PATHS
def test_pose_consensus_pulls_progress_toward_the_neighbours(path):
    """Alg. 2 with pose consensus: a robot that hears a neighbour further along the
    trajectory moves its own progress toward it before eq. (2); without it, it does not."""
    from dataclasses import replace

    from agent.core.controller import Method, Mission, initial_message, initial_state
    from agent.core.params import Params
    from agent.core.region import Pose, Trajectory

    square = np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])
    traj = Trajectory((Pose((0.0, 0.0), 0.0, square), Pose((4.0, 0.0), 0.0, square)))
    for on in (False, True):
        params = Params.for_swarm(2, 1.0, pose_consensus=on)
        mission = Mission(traj, params, Method.PROPOSED)
        me = initial_state(0, mission)
        other = replace(initial_state(1, mission), progress=0.1, progress_prev=0.1)
        heard = [initial_message(other, (0.2, 0.0))]
        out = path.one(me, (-0.2, 0.0), heard, mission)
        v = out.state.velocity.x
        if on:
            # Metropolis weight 1/2 (own degree 1, the neighbour announced degree 0)
            assert out.state.progress == pytest.approx(traj.advance(0.05, v), abs=1e-15)
        else:
            assert out.state.progress == pytest.approx(traj.advance(0.0, v), abs=1e-15)


@ALL_PATHS
def test_feedforward_extrapolates_the_region_motion_not_the_consensus_correction(path):
    """After a pose-consensus correction, the next step's feedforward must be the motion at
    speed v alone: progress_prev is the averaged pose, so next step estimates the motion
    from it to advance(averaged, v).  (With the raw pose, neighbours corrected by different
    amounts extrapolated different motions: a collision on a back-and-forth patrol.)"""
    from dataclasses import replace

    from agent.core.controller import Method, Mission, initial_message, initial_state
    from agent.core.params import Params
    from agent.core.region import Pose, Trajectory

    square = np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])
    traj = Trajectory((Pose((0.0, 0.0), 0.0, square), Pose((4.0, 0.0), 0.0, square)))
    mission = Mission(traj, Params.for_swarm(2, 1.0), Method.PROPOSED)
    me = initial_state(0, mission)
    other = replace(initial_state(1, mission), progress=0.1, progress_prev=0.1)
    out = path.one(me, (-0.2, 0.0), [initial_message(other, (0.2, 0.0))], mission)
    averaged = 0.05  # Metropolis weight 1/2 toward the neighbour's 0.1
    assert out.state.progress_prev == pytest.approx(averaged, abs=1e-15)
    assert out.state.progress == pytest.approx(traj.advance(averaged, out.state.velocity.x))


@ALL_PATHS
def test_final_pose_is_absorbing(path):
    """A robot whose progress reached the last waypoint keeps it and keeps its v (nothing
    moves any more); without this, pose consensus pulled it back below the end and eq. (4)'s
    v_lim = 0 dragged its neighbours' v to 0, so the swarm crept up to the end for dozens of
    steps after reaching the CVT (corridor n = 150, eta 0.6: 160 steps instead of 126)."""
    from dataclasses import replace

    from agent.core.consensus import ConsensusState
    from agent.core.controller import Method, Mission, initial_message, initial_state
    from agent.core.params import Params
    from agent.core.region import Pose, Trajectory

    square = np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])
    traj = Trajectory((Pose((0.0, 0.0), 0.0, square), Pose((1.0, 0.0), 0.0, square)))
    mission = Mission(traj, Params.for_swarm(2, 1.0), Method.PROPOSED)
    cruising = ConsensusState(0.08, 0.0)
    done = replace(initial_state(0, mission), progress=1.0, progress_prev=0.95, velocity=cruising)
    behind = replace(initial_state(1, mission), progress=0.9, progress_prev=0.82, velocity=cruising)
    out_done = path.one(done, (0.9, 0.0), [initial_message(behind, (1.1, 0.0))], mission)
    assert out_done.state.progress == 1.0
    assert out_done.state.velocity == cruising
    out_behind = path.one(behind, (1.1, 0.0), [initial_message(done, (0.9, 0.0))], mission)
    assert out_behind.state.velocity.x > 0.05  # not dragged toward the arrived robot's 0
    assert out_behind.state.progress == 1.0  # averaged to 0.95, plus v: arrives now


@ALL_PATHS
def test_hold_stops_the_region_and_keeps_the_deployment(path: StepPath) -> None:
    """The operator's pause (hold=True): v is 0 and the progress does not advance beyond the
    neighbours' average; the robot still computes the same CVT target on the same region."""
    mission = moving_square_mission(9)
    _history, states, outbox, pos = lockstep(path, mission, grid(3, 1 / 6, 5 / 6), 6)
    i = 4
    inbox = [outbox[j] for j in range(9) if j != i]
    moving = path.one(states[i], pos[i], inbox, mission)
    held = path.one(states[i], pos[i], inbox, mission, hold=True)
    assert moving.state.velocity.x > 0 and held.state.velocity.x == 0.0
    highest = max([states[i].progress, *(m.progress for m in inbox)])
    assert held.state.progress <= highest < moving.state.progress
    assert held.target == moving.target  # the step's deployment is the same
    assert path.one(states[i], pos[i], inbox, mission, hold=False) == moving
    assert held == step(states[i], pos[i], inbox, mission, hold=True)  # the reference
