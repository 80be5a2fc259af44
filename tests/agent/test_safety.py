"""agent.core.safety: the geofence and step clamps (exact answers and properties), the hold rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent.core.region import Pose, Trajectory
from agent.core.safety import Fence, Hold, hold_reason, limit_step, mission_fence, safe_target

BOX = Fence(0.0, 0.0, 4.0, 2.0)


def test_fence_clamp_exact() -> None:
    assert BOX.clamp((5.0, 1.0)) == (4.0, 1.0)
    assert BOX.clamp((-1.0, -3.0)) == (0.0, 0.0)
    assert BOX.clamp((2.0, 9.0)) == (2.0, 2.0)
    inside = (1.5, 0.5)
    assert BOX.clamp(inside) is inside  # untouched, the very object


def test_step_limit_exact() -> None:
    assert limit_step((0.0, 0.0), (3.0, 4.0), 1.0) == pytest.approx((0.6, 0.8), abs=1e-15)
    assert limit_step((1.0, 1.0), (1.0, -9.0), 2.5) == (1.0, -1.5)
    near = (0.5, 0.5)
    assert limit_step((0.0, 0.0), near, 1.0) is near


def test_safe_target_fence_first_then_step() -> None:
    # (10, 1) is fenced to (4, 1), then the step from (3, 1) limits it to (3.5, 1)
    safe = safe_target((10.0, 1.0), (3.0, 1.0), BOX, 0.5)
    assert (safe.point, safe.fenced, safe.stepped) == ((3.5, 1.0), True, True)
    safe = safe_target((10.0, 1.0), (3.0, 1.0), BOX, 5.0)
    assert (safe.point, safe.fenced, safe.stepped) == ((4.0, 1.0), True, False)
    target = (1.0, 1.0)
    safe = safe_target(target, (1.2, 1.1), BOX, 0.5)
    assert safe.point is target and not safe.fenced and not safe.stepped


def test_mission_fence_is_the_swept_box_plus_margin() -> None:
    square = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    traj = Trajectory((Pose((0.0, 0.0), 0.0, square), Pose((3.0, 1.0), 0.0, square)))
    assert mission_fence(traj, 0.25) == Fence(-0.75, -0.75, 3.75, 1.75)
    turning = Trajectory((Pose((0.0, 0.0), 0.0, square), Pose((0.0, 0.0), math.pi / 2, square)))
    fence = mission_fence(turning, 0.0)  # the square at 45 degrees reaches sqrt(2)/2
    assert fence.x_max == pytest.approx(math.sqrt(0.5))
    with pytest.raises(ValueError, match="margin"):
        mission_fence(traj, -1.0)


coords = st.floats(-1e4, 1e4, allow_nan=False)
points = st.tuples(coords, coords)


@st.composite
def fences(draw: st.DrawFn) -> Fence:
    x0, x1 = sorted((draw(coords), draw(coords)))
    y0, y1 = sorted((draw(coords), draw(coords)))
    return Fence(x0, y0, x1, y1)


@given(target=points, position=points, fence=fences(), max_step=st.floats(1e-6, 1e4))
def test_clamped_setpoint_never_steps_too_far_and_stays_inside(
    target: tuple[float, float], position: tuple[float, float], fence: Fence, max_step: float
) -> None:
    safe = safe_target(target, position, fence, max_step)
    p = safe.point
    assert math.hypot(p[0] - position[0], p[1] - position[1]) <= max_step
    if fence.contains(position):
        assert fence.contains(p)
    else:  # led back toward the fence, never away from it
        assert _outside(fence, p) <= _outside(fence, position) + 1e-9
    if fence.contains(target) and math.hypot(target[0] - position[0],
                                             target[1] - position[1]) <= max_step:  # fmt: skip
        assert p is target


def _outside(fence: Fence, p: tuple[float, float]) -> float:
    q = fence.clamp(p)
    return math.hypot(p[0] - q[0], p[1] - q[1])


def test_hold_reason() -> None:
    assert hold_reason(10.0, 9.0, 9.0, 3.0, 5.0) is None
    assert hold_reason(10.0, 6.9, 9.0, 3.0, 5.0) is Hold.VEHICLE
    assert hold_reason(10.0, 9.0, 4.9, 3.0, 5.0) is Hold.ZENOH
    assert hold_reason(10.0, 1.0, 1.0, 3.0, 5.0) is Hold.VEHICLE  # the vehicle first
    assert hold_reason(10.0, None, 9.0, 3.0, 5.0) is Hold.VEHICLE
    assert hold_reason(10.0, 7.0, 5.0, 3.0, 5.0) is None  # exactly at the timeouts: not yet
    assert Hold.ZENOH.value == "zenoh-silent" and Hold.VEHICLE.value == "vehicle-silent"
