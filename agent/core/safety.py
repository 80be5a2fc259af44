"""Limits on what an agent tells its vehicle: a geofence, a step limit, and when to hold.

Pure functions over plain data; :class:`agent.runtime.loop.AgentRuntime` applies them to every
setpoint.  Lengths are normalised mission units here (the runtime converts metres with the
mission's ``scale_m``).

* **Geofence** (:func:`mission_fence`): the axis-aligned bounding box of the mission region
  over its whole trajectory (every vertex at 32 samples per leg, which also covers the
  rotating legs), grown by a margin on every side.  Every target is clamped into it.
* **Step limit** (:func:`limit_step`): a setpoint is never farther than ``max_step`` from the
  vehicle's current position; a target beyond is moved toward the position along the line
  between them.
* Both (:func:`safe_target`): the fence first, then the step.  The result is always within
  ``max_step`` of the position and, when the position is inside the fence, inside the fence
  (from outside, the vehicle is led back at most ``max_step`` a step).  A target that breaks
  neither limit comes back as the very same object, bit for bit: the lockstep equivalence
  with the simulator holds as long as the limits do not bind.
* **Hold** (:func:`hold_reason`): when the vehicle (no HEARTBEAT or position) or Zenoh
  (nothing from any other process: neighbours, clock, mission, commands) has been silent
  longer than its timeout, the agent holds: its setpoint is its current position.

Defaults (the runtime's, in units of the mission's r): margin 1 r, max step 2 r.  On the
shipped scenarios (``bench/safety_defaults.py``) the largest step is 0.65 r and no robot gets
farther than 0.10 r outside the box, so the defaults never bind there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from agent.core.region import Trajectory

Point = tuple[float, float]

__all__ = [
    "DEFAULT_MARGIN_R",
    "DEFAULT_MAX_STEP_R",
    "Fence",
    "Hold",
    "SafeTarget",
    "hold_reason",
    "limit_step",
    "mission_fence",
    "safe_target",
]

DEFAULT_MARGIN_R = 1.0  #: geofence margin, in units of r
DEFAULT_MAX_STEP_R = 2.0  #: largest setpoint distance from the position, in units of r
SAMPLES_PER_LEG = 32


@dataclass(frozen=True, slots=True)
class Fence:
    """An axis-aligned box, normalised (x east, y north)."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float

    def __post_init__(self) -> None:
        values = (self.x_min, self.y_min, self.x_max, self.y_max)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"fence bounds must be finite, got {values}")
        if not (self.x_min <= self.x_max and self.y_min <= self.y_max):
            raise ValueError(f"empty fence {values}")

    def contains(self, p: Point) -> bool:
        return self.x_min <= p[0] <= self.x_max and self.y_min <= p[1] <= self.y_max

    def clamp(self, p: Point) -> Point:
        """The nearest point of the box (``p`` itself when inside)."""
        if self.contains(p):
            return p
        return (min(max(p[0], self.x_min), self.x_max), min(max(p[1], self.y_min), self.y_max))


def mission_fence(trajectory: Trajectory, margin: float) -> Fence:
    """The bounding box of the region along ``trajectory``, grown by ``margin`` (>= 0)."""
    if not (margin >= 0 and math.isfinite(margin)):
        raise ValueError(f"geofence margin must be a number >= 0, got {margin}")
    count = max(1, round(trajectory.final * SAMPLES_PER_LEG)) + 1
    vertices = np.vstack(
        [trajectory.vertices_at(s) for s in np.linspace(0.0, trajectory.final, count)]
    )
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return Fence(
        float(lo[0]) - margin, float(lo[1]) - margin, float(hi[0]) + margin, float(hi[1]) + margin
    )


def limit_step(
    position: Point, target: Point, max_step: float, fence: Fence | None = None
) -> Point:
    """``target`` when it is within ``max_step`` of ``position``; otherwise the point at
    ``max_step`` toward it (kept inside ``fence`` when given and the position is inside)."""
    dx, dy = target[0] - position[0], target[1] - position[1]
    distance = math.hypot(dx, dy)
    if distance <= max_step:
        return target
    inside = fence is not None and fence.contains(position)
    scale = max_step / distance
    for attempt in range(128):  # rounding may leave the point an ulp too far (or outside)
        point = (position[0] + dx * scale, position[1] + dy * scale)
        if inside:
            assert fence is not None
            point = fence.clamp(point)
        if math.hypot(point[0] - position[0], point[1] - position[1]) <= max_step:
            return point
        scale *= max(0.5, 1.0 - 2.0 ** (attempt - 52))  # shrink by an ulp, then faster
    return position  # max_step below the position's own rounding: do not move


@dataclass(frozen=True, slots=True)
class SafeTarget:
    point: Point  #: what to send
    fenced: bool  #: the geofence moved it
    stepped: bool  #: the step limit moved it


def safe_target(target: Point, position: Point, fence: Fence, max_step: float) -> SafeTarget:
    """``target`` within the fence and within ``max_step`` of ``position`` (module docstring)."""
    if not (max_step > 0 and math.isfinite(max_step)):
        raise ValueError(f"max step must be a positive number, got {max_step}")
    fenced = fence.clamp(target)
    point = limit_step(position, fenced, max_step, fence)
    return SafeTarget(point, fenced is not target, point is not fenced)


class Hold(StrEnum):
    """Why the agent holds position (the telemetry's ``hold`` field)."""

    VEHICLE = "vehicle-silent"
    ZENOH = "zenoh-silent"


def hold_reason(
    now_s: float,
    vehicle_heard_s: float | None,
    zenoh_heard_s: float | None,
    vehicle_timeout_s: float,
    zenoh_timeout_s: float,
) -> Hold | None:
    """Why to hold at ``now_s`` given when the vehicle and Zenoh were last heard (None: never,
    which counts as silent since forever), or None to fly on.  The vehicle goes first: without
    it there is no position to act on."""
    if vehicle_heard_s is None or now_s - vehicle_heard_s > vehicle_timeout_s:
        return Hold.VEHICLE
    if zenoh_heard_s is None or now_s - zenoh_heard_s > zenoh_timeout_s:
        return Hold.ZENOH
    return None
