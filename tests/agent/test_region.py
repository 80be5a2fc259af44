"""Tests of agent.core.region: waypoint interpolation (Def. 5, eq. 2), pose distance (Def. 6), leg
length and limit velocity (eq. 4), progress arithmetic, and the motion estimate / extrapolation
of the feedforward (Alg. 1 l.4-6, Def. 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from agent.core.region import (
    IDENTITY,
    Pose,
    RigidMotion,
    Trajectory,
    estimate_motion,
    extrapolate,
    polygon_area,
    pose_distance,
)

PROPS = settings(
    max_examples=60,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

#: a body-frame shape that is not symmetric, so orientation mistakes show: a CCW quadrilateral
KITE = np.array([[0.6, 0.0], [0.0, 0.3], [-0.4, 0.0], [0.0, -0.2]])
SQUARE = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]]) * 0.5


def rot(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def world(shape: np.ndarray, angle: float, center: tuple[float, float]) -> np.ndarray:
    """Independent reference: R(angle) shape + center."""
    return shape @ rot(angle).T + np.asarray(center)


def at(x: float, y: float) -> np.ndarray:
    return np.array([x, y])


def traj(*poses: tuple[tuple[float, float], float, np.ndarray]) -> Trajectory:
    return Trajectory(tuple(Pose(c, a, s) for c, a, s in poses))


def close(a: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> None:
    np.testing.assert_allclose(a, b, rtol=0.0, atol=tol)


# ----------------------------------------------------------------------------------------
# interpolation (Def. 5): exact at waypoints and mid-leg


def test_translation_exact_at_waypoints_and_mid_leg():
    t = traj(((0.0, 0.0), 0.0, KITE), ((2.0, 1.0), 0.0, KITE))
    close(t.vertices_at(0.0), KITE)
    close(t.vertices_at(1.0), KITE + at(2.0, 1.0))
    close(t.vertices_at(0.5), KITE + at(1.0, 0.5))
    close(t.vertices_at(0.25), KITE + at(0.5, 0.25))


def test_rotation_by_90_degrees_mid_leg_is_45_degrees():
    c = (0.3, -0.2)
    t = traj((c, 0.0, KITE), (c, math.pi / 2, KITE))
    close(t.vertices_at(0.0), world(KITE, 0.0, c))
    close(t.vertices_at(1.0), world(KITE, math.pi / 2, c))
    close(t.vertices_at(0.5), world(KITE, math.pi / 4, c))
    # the quarter turn itself: body x axis -> world y axis
    close(t.vertices_at(1.0)[0], np.array([0.3, -0.2 + 0.6]))


def test_rotation_by_270_degrees_goes_the_long_way():
    """A 270 degree leg turns through 135 degrees at mid-leg, not -45 (the short way)."""
    c = (1.0, 2.0)
    t = traj((c, 0.0, KITE), (c, 1.5 * math.pi, KITE))
    close(t.vertices_at(1.0), world(KITE, -math.pi / 2, c))  # same pose as -90 degrees
    close(t.vertices_at(0.5), world(KITE, 0.75 * math.pi, c))
    close(t.vertices_at(1.0 / 3.0), world(KITE, 0.5 * math.pi, c))
    assert not np.allclose(t.vertices_at(0.5), world(KITE, -math.pi / 4, c))


def test_scaling_mid_leg():
    t = traj(((0.0, 0.0), 0.0, KITE), ((0.0, 0.0), 0.0, 3.0 * KITE))
    close(t.vertices_at(0.5), 2.0 * KITE)
    close(t.vertices_at(1.0), 3.0 * KITE)
    assert polygon_area(t.vertices_at(0.5)) == pytest.approx(4.0 * polygon_area(KITE), rel=1e-12)


def test_shape_change_interpolates_vertices_linearly():
    diamond = np.array([[0.8, 0.0], [0.0, 0.8], [-0.8, 0.0], [0.0, -0.8]])
    t = traj(((0.0, 0.0), 0.0, SQUARE), ((1.0, 0.0), 0.0, diamond))
    close(t.vertices_at(0.5), 0.5 * (SQUARE + diamond) + at(0.5, 0.0))
    close(t.vertices_at(0.75), 0.25 * SQUARE + 0.75 * diamond + [0.75, 0.0])


def test_translation_rotation_and_shape_at_once():
    a = ((0.0, 0.0), 0.2, KITE)
    b = ((1.0, -1.0), 1.2, 2.0 * SQUARE)
    t = traj(a, b)
    s = 0.3
    shape = 0.7 * KITE + 0.3 * 2.0 * SQUARE
    close(t.vertices_at(s), world(shape, 0.7 * 0.2 + 0.3 * 1.2, (0.3, -0.3)))


def test_multi_leg_progress_and_clamping():
    t = traj(
        ((0.0, 0.0), 0.0, KITE),
        ((1.0, 0.0), 0.0, KITE),
        ((1.0, 2.0), 0.0, KITE),
    )
    assert t.final == 2.0
    close(t.vertices_at(1.5), KITE + at(1.0, 1.0))
    close(t.vertices_at(1.0), KITE + at(1.0, 0.0))
    close(t.vertices_at(-3.0), KITE)  # clamped to the first waypoint
    close(t.vertices_at(7.0), KITE + at(1.0, 2.0))  # ... and to the last
    assert [t.leg(s) for s in (0.0, 0.99, 1.0, 1.5, 2.0, 9.0)] == [0, 0, 1, 1, 1, 1]


def test_single_waypoint_is_static():
    t = traj(((0.5, 0.5), 0.3, KITE))
    assert t.final == 0.0
    assert t.leg_lengths == ()
    close(t.vertices_at(0.0), world(KITE, 0.3, (0.5, 0.5)))
    close(t.vertices_at(4.0), world(KITE, 0.3, (0.5, 0.5)))
    assert t.limit_velocity(0.0, 0.4, 0.2) == 0.0
    assert t.advance(0.0, 0.5) == 0.0


def test_mismatched_vertex_counts_rejected():
    with pytest.raises(ValueError, match="same number of vertices"):
        traj(((0.0, 0.0), 0.0, KITE), ((1.0, 0.0), 0.0, KITE[:3]))


# ----------------------------------------------------------------------------------------
# pose distance (Def. 6) and leg length


def test_pose_distance_pure_translation():
    assert pose_distance(KITE, KITE + at(3.0, 4.0)) == pytest.approx(5.0, abs=1e-12)


def test_pose_distance_pure_scaling_about_centre():
    # largest displacement of a point: the vertex farthest from the centre, (k - 1) |v|
    assert pose_distance(KITE, 2.5 * KITE) == pytest.approx(1.5 * 0.6, abs=1e-12)
    ellipse = np.column_stack(
        (
            0.65 * np.cos(np.linspace(0, 2 * np.pi, 16, endpoint=False)),
            0.49 * np.sin(np.linspace(0, 2 * np.pi, 16, endpoint=False)),
        )
    )
    assert pose_distance(ellipse, 0.5 * ellipse) == pytest.approx(0.5 * 0.65, abs=1e-12)


def test_pose_distance_is_max_over_interior_points_for_affine_maps():
    """Def. 6 takes the max over every point of Q; for an affine map a vertex attains it."""
    rng = np.random.default_rng(3)
    m = np.array([[1.3, 0.4], [-0.2, 0.7]])
    b = np.array([0.1, -0.3])
    after = KITE @ m.T + b
    # random convex combinations of the vertices (interior points) move no farther
    w = rng.dirichlet(np.ones(len(KITE)), size=2000)
    inner = w @ KITE
    moved = inner @ m.T + b
    assert np.max(np.hypot(*(moved - inner).T)) <= pose_distance(KITE, after) + 1e-12


def test_leg_length_equals_def6_for_non_rotating_legs():
    t = traj(
        ((0.0, 0.0), 0.0, KITE),
        ((3.0, 4.0), 0.0, KITE),  # translation: 5
        ((3.0, 4.0), 0.0, 2.0 * KITE),  # scaling: 0.6
        ((2.0, 4.0), 0.0, SQUARE),  # translation + shape change
    )
    assert t.leg_lengths[0] == pytest.approx(5.0, abs=1e-12)
    assert t.leg_lengths[1] == pytest.approx(0.6, abs=1e-12)
    expected = pose_distance(KITE * 2.0 + [3.0, 4.0], SQUARE + at(2.0, 4.0))
    assert t.leg_lengths[2] == pytest.approx(expected, abs=1e-12)
    assert t.leg_length(2.5) == t.leg_lengths[2]
    assert t.leg_length(3.0) == 0.0  # past the end


@pytest.mark.parametrize("dtheta", [math.pi / 2, -math.pi / 2, 1.5 * math.pi, 2.0 * math.pi])
def test_leg_length_pure_rotation_is_max_vertex_speed(dtheta):
    """Rotation about the centre: every vertex moves at |v| |dtheta| per unit of progress, so the
    leg length is R |dtheta| (R the largest vertex radius), not the chord (0 for a full turn)."""
    t = traj(((1.0, 1.0), 0.3, KITE), ((1.0, 1.0), 0.3 + dtheta, KITE))
    assert t.leg_lengths[0] == pytest.approx(0.6 * abs(dtheta), rel=1e-12)


@st.composite
def rotating_legs(draw):
    def pose():
        c = (draw(st.floats(-2, 2)), draw(st.floats(-2, 2)))
        scale = draw(st.floats(0.3, 2.0))
        return c, scale

    (c0, s0), (c1, s1) = pose(), pose()
    a0 = draw(st.floats(-3.0, 3.0))
    da = draw(st.floats(0.05, 4.0)) * draw(st.sampled_from([-1.0, 1.0]))
    return traj((c0, a0, s0 * KITE), (c1, a0 + da, s1 * SQUARE))


@PROPS
@given(rotating_legs(), st.floats(0.05, 1.0), st.floats(0.05, 0.5), st.floats(0.0, 0.999))
def test_limit_velocity_bounds_every_vertex_step_on_rotating_legs(t, eta, r, sigma):
    """The point of the leg length: a step of v_lim moves no vertex more than eta r, also on a
    leg that rotates (sampled maximum speed: allow a tiny discretisation slack)."""
    v = t.limit_velocity(sigma, eta, r)
    nxt = t.advance(sigma, v)
    step = np.max(np.hypot(*(t.vertices_at(nxt) - t.vertices_at(sigma)).T))
    assert step <= eta * r * (1.0 + 1e-3) + 1e-12
    # and the leg length is at least the chord of Def. 6
    a, b = t.waypoints
    assert t.leg_lengths[0] >= pose_distance(a.vertices(), b.vertices()) * (1.0 - 1e-4)


# ----------------------------------------------------------------------------------------
# limit velocity (eq. 4) and advance (eq. 2)


def line_traj(*xs: float) -> Trajectory:
    """Pure translations along x through the given centres: leg lengths are the differences."""
    return traj(*(((x, 0.0), 0.0, KITE) for x in xs))


def test_limit_velocity_eq4_exact():
    t = line_traj(0.0, 2.0, 2.05)
    assert t.limit_velocity(0.3, 0.4, 0.25) == pytest.approx(0.4 * 0.25 / 2.0, rel=1e-15)
    assert t.limit_velocity(0.3, 0.2, 0.25) == pytest.approx(0.2 * 0.25 / 2.0, rel=1e-15)
    # a leg shorter than eta r: v is a fraction of a leg, at most 1
    assert t.limit_velocity(1.5, 0.4, 0.25) == 1.0
    assert t.limit_velocity(2.0, 0.4, 0.25) == 0.0  # at the last waypoint


def test_advance_within_a_leg():
    t = line_traj(0.0, 1.0, 5.0)
    assert t.advance(0.25, 0.5) == 0.75
    assert t.advance(1.25, 0.5) == 1.75
    assert t.advance(0.25, 0.0) == 0.25
    assert t.advance(0.25, -0.1) == 0.25


def test_advance_across_a_waypoint_carries_leftover_as_distance():
    t = line_traj(0.0, 1.0, 5.0)  # legs of length 1 and 4
    # 0.75 + 0.5 passes waypoint 1 by 0.25 of leg 0 = 0.25 distance = 0.0625 of leg 1
    assert t.advance(0.75, 0.5) == pytest.approx(1.0625, abs=1e-15)
    # the region moved v * ||Q_1 - Q_0|| in total: no jump, no stall
    moved = pose_distance(t.vertices_at(0.75), t.vertices_at(t.advance(0.75, 0.5)))
    assert moved == pytest.approx(0.5 * 1.0, abs=1e-12)
    # the other way round: leg 1 short, leg 2 long
    t2 = line_traj(0.0, 4.0, 5.0)
    assert t2.advance(0.875, 0.25) == pytest.approx(1.5, abs=1e-15)  # 0.125 * 4 = 0.5 of leg 1


def test_advance_crosses_several_legs():
    t = line_traj(0.0, 1.0, 1.25, 5.25)  # legs 1, 0.25, 4
    nxt = t.advance(0.75, 0.75)  # distance 0.75: 0.25 + 0.25 + 0.25
    assert nxt == pytest.approx(2.0625, abs=1e-15)
    assert pose_distance(t.vertices_at(0.75), t.vertices_at(nxt)) == pytest.approx(0.75, abs=1e-12)


def test_advance_clamped_at_the_end():
    t = line_traj(0.0, 1.0, 5.0)
    assert t.advance(1.9, 0.5) == 2.0
    assert t.advance(0.9, 5.0) == 2.0
    assert t.advance(2.0, 0.3) == 2.0


def test_retreat_is_the_step_back_of_advance_exactly():
    t = line_traj(0.0, 1.0, 5.0)  # legs of length 1 and 4
    assert t.retreat(0.75, 0.5) == 0.25  # within a leg
    assert t.retreat(1.0625, 0.5) == pytest.approx(0.75, abs=1e-15)  # back across waypoint 1
    t3 = line_traj(0.0, 1.0, 1.25, 5.25)  # legs 1, 0.25, 4: back across two waypoints
    assert t3.retreat(2.0625, 0.75) == pytest.approx(0.75, abs=1e-15)
    assert t.retreat(2.0, 0.3) == 2.0  # the last waypoint is absorbing: no step back
    assert t.retreat(0.75, 0.0) == 0.75
    assert t.retreat(0.25, 0.5) == 0.0  # clamped at the start
    # a step from waypoint 2 itself, whose difference with v rounds a hair below it
    v = 0.24641804371074788
    after = t3.advance(2.0, v)
    assert after - v < 2.0 and t3.retreat(after, v) == 2.0
    # a step from a hair below waypoint 2 (on leg 1), whose start the difference rounds onto 2
    before = math.nextafter(2.0, 0.0)
    after = t3.advance(before, 0.25)
    assert after == 2.015625 and t3.retreat(after, 0.25) == before


@PROPS
@given(st.floats(0.0, 2.0), st.floats(1e-4, 0.8))
def test_advancing_a_retreat_gives_the_progress_back(sigma0, v):
    t = line_traj(0.0, 1.0, 1.25, 5.25)
    after = t.advance(sigma0, v)
    assume(after < t.final)
    assert t.advance(t.retreat(after, v), v) == pytest.approx(after, abs=1e-12)


@pytest.mark.parametrize(
    "xs", [(0.0, 1.0, 1.25, 5.25), (0.0, 1.0, 5.0), (0.0, 4.0, 4.1, 4.3, 9.0)]
)
def test_a_retreat_from_a_step_that_began_within_ulps_of_a_waypoint_is_exact(xs):
    """Where rounding bites: steps that begin up to 8 ulps either side of each waypoint, 64
    speeds, legs longer and shorter than the next.  Advancing the retreat gives the progress
    back to 1e-12 (hypothesis samples the rest; it found both rounding cases fixed here)."""
    t = line_traj(*xs)
    speeds = np.linspace(1e-3, 0.8, 64)
    for w in range(len(xs) - 1):
        starts = [float(w)]
        for _ in range(8):
            starts.append(math.nextafter(starts[-1] if starts[-1] >= w else w, math.inf))
        below = float(w)
        for _ in range(8):
            below = math.nextafter(below, -math.inf)
            if below >= 0.0:
                starts.append(below)
        for sigma0 in starts:
            for v in speeds:
                after = t.advance(sigma0, float(v))
                if after < t.final:
                    back = t.advance(t.retreat(after, float(v)), float(v))
                    assert back == pytest.approx(after, abs=1e-12), (sigma0, v)


def test_the_memoised_motion_is_the_estimate_between_the_two_regions():
    t = traj(((0.0, 0.0), 0.0, KITE), ((1.0, 2.0), 0.5, KITE))
    got = t.motion(0.25, 0.75)
    assert got == estimate_motion(t.geometry(0.25).points, t.geometry(0.75).points)
    assert t.motion(0.25, 0.75) is got
    assert math.isclose(got.angle, 0.25)


# ----------------------------------------------------------------------------------------
# motion estimate and extrapolation (Alg. 1 l.4-6, Def. 3)

coords = st.floats(-1.0, 1.0)


@st.composite
def vertex_sets(draw):
    pts = draw(st.lists(st.tuples(coords, coords), min_size=3, max_size=16))
    arr = np.array(pts)
    centred = arr - arr.mean(axis=0)
    # not all (nearly) on one point: the angle is then undefined
    assume(np.sum(centred**2) > 1e-2)
    return arr


@PROPS
@given(
    vertex_sets(),
    st.floats(-math.pi + 1e-3, math.pi - 1e-3),
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
)
def test_estimate_motion_recovers_exact_rigid_motion(before, angle, shift, pivot):
    truth = RigidMotion(angle, pivot, shift)
    after = truth.apply_all(before)
    est = estimate_motion(before, after)
    assert est.angle == pytest.approx(angle, abs=1e-9)
    close(est.apply_all(before), after, 1e-9)
    # pivot is the vertex mean, shift its displacement
    close(np.array(est.pivot), before.mean(axis=0), 1e-12)
    close(np.array(est.shift), after.mean(axis=0) - before.mean(axis=0), 1e-12)


@PROPS
@given(
    vertex_sets(),
    st.floats(0.2, 3.0),
    st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
)
def test_estimate_motion_ignores_pure_scaling(before, k, about):
    p0 = np.asarray(about)
    after = p0 + k * (before - p0)
    est = estimate_motion(before, after)
    assert est.angle == pytest.approx(0.0, abs=1e-12)
    close(np.array(est.shift), after.mean(axis=0) - before.mean(axis=0), 1e-12)
    # the estimate moves the shape rigidly: the vertex mean lands on the new mean
    close(est.apply_all(before).mean(axis=0), after.mean(axis=0), 1e-12)


def test_estimate_motion_of_no_motion_is_identity():
    est = estimate_motion(KITE, KITE.copy())
    assert est.angle == 0.0
    assert est.shift == (0.0, 0.0)
    close(est.apply_all(KITE), KITE)


def test_rigid_motion_apply_matches_apply_all():
    m = RigidMotion(0.7, (0.2, -0.1), (1.0, 0.5))
    pts = np.array([[0.0, 0.0], [1.0, 2.0], [-0.5, 0.3]])
    close(np.array([m.apply(tuple(p)) for p in pts]), m.apply_all(pts), 1e-15)
    # a quarter turn about (1, 0) then a shift: exact values
    q = RigidMotion(math.pi / 2, (1.0, 0.0), (0.0, 3.0))
    assert q.apply((2.0, 0.0)) == pytest.approx((1.0, 4.0), abs=1e-15)
    assert IDENTITY.apply((0.3, 0.4)) == (0.3, 0.4)


@pytest.mark.parametrize("h", [0, 1, 2, 5])
def test_extrapolate_is_h_fold_application(h):
    m = RigidMotion(0.3, (0.5, -0.5), (0.1, 0.2))
    expected = KITE
    for _ in range(h):
        expected = m.apply_all(expected)
    close(extrapolate(KITE, m, h), expected, 0.0)


@pytest.mark.parametrize("h", [1, 3, 7])
def test_extrapolate_rotation_and_translation_closed_form(h):
    # rotations about one pivot compose into one rotation by h * angle ...
    rotation = RigidMotion(0.4, (0.3, 0.2), (0.0, 0.0))
    close(extrapolate(KITE, rotation, h), RigidMotion(0.4 * h, (0.3, 0.2)).apply_all(KITE), 1e-12)
    # ... translations into one translation by h * shift
    shift = RigidMotion(0.0, (9.0, 9.0), (0.25, -0.5))
    close(extrapolate(KITE, shift, h), KITE + h * np.array([0.25, -0.5]), 1e-12)
