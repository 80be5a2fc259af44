"""The bounds of a mission, in one place (docs/bounds.md gives each one's value and reason).

The scenario loader (:mod:`netsim.scenario.loader`), the mission codec
(:mod:`agent.codec.mission`, which every agent runs) and the operator's command line
(:mod:`groundstation.cli`, :mod:`groundstation.operator.commands`) all check against these
constants with these functions, so that what one of them accepts the others accept too.

Every check raises :class:`OutOfBounds` naming the field (in the caller's spelling, given as
``field``) and the reason; each edge turns it into its own one-line error.  Counts are checked
before anything is built from them (:func:`check_count`), so that a file asking for 10^6
vertices is refused in microseconds, and every check here is linear in the mission's size.

The *extent* of a mission is ``L = sqrt(A)``, A the largest waypoint area (the A of the paper's
``r = 3 sqrt(A / (n pi))``, Sec. V): the length scale everything else is measured against.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agent.core.region import Pose, Trajectory, polygon_area
from agent.core.safety import DEFAULT_MAX_STEP_R

#: robots in one mission (the paper's largest swarm is 300; the simulator's pairwise arrays
#: take 16 n^2 bytes, 16 MB here)
MAX_ROBOTS = 1_000
#: waypoints in one mission
MAX_WAYPOINTS = 10_000
#: vertices of one waypoint's shape (every waypoint has the same count)
MAX_VERTICES = 4_096
#: waypoints x vertices: the worst-case JSON of so many points stays below MAX_MISSION_BYTES
MAX_POINTS = 32_768
#: steps of one run (the baselines precompute a schedule of this many progress values)
MAX_STEPS = 1_000_000
#: a mission payload (agent.codec.mission), and a scenario file, in bytes
MAX_MISSION_BYTES = 4 * 1024 * 1024
#: revisions of the waypoint list (a uint32 on the wire)
MAX_REVISION = 2**32 - 1
#: every coordinate (waypoint centres, shape vertices) within this many L of the origin; r
#: within [L / EXTENT_MULTIPLE, EXTENT_MULTIPLE L]
EXTENT_MULTIPLE = 1_000.0
#: L itself, in normalised units (the paper's A is about 1, so L is about 1)
MIN_EXTENT, MAX_EXTENT = 1e-6, 1e6
#: any one coordinate or shape size, in normalised units, before L is known (the largest the
#: two bounds above allow; it keeps every product of two coordinates finite)
MAX_COORDINATE = EXTENT_MULTIPLE * MAX_EXTENT
#: a leg's length (Def. 6, agent.core.region) within this many L: twice the farthest two
#: poses can be apart; only a leg that turns by many full turns comes near it
MAX_LEG_MULTIPLE = 10.0 * EXTENT_MULTIPLE
#: any one waypoint angle [deg], before the legs are known (2,778 full turns)
MAX_ANGLE_DEG = 1e6
#: the farthest point of a mission in metres (MAVLink LOCAL_NED carries float32 metres: at
#: 10^6 m their resolution is 6 cm)
MAX_LOCAL_M = 1e6


class OutOfBounds(ValueError):
    """A value past one of the bounds.  ``str()`` is ``FIELD: reason``."""

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)


def _g(x: float) -> str:
    return f"{x:.6g}"


def _first_beyond(values: np.ndarray, limit: float) -> int | None:
    """Index of the first value not <= limit (NaN included), or None."""
    far = np.flatnonzero(~(values <= limit))
    return int(far[0]) if far.size else None


def check_coordinate(x: float, field: str) -> float:
    """A finite coordinate or length within MAX_COORDINATE (before L is known)."""
    if not (math.isfinite(x) and abs(x) <= MAX_COORDINATE):
        raise OutOfBounds(field, f"must be within +-{_g(MAX_COORDINATE)}, got {x!r}")
    return x


def check_angle_deg(angle: float, field: str) -> float:
    if not (math.isfinite(angle) and abs(angle) <= MAX_ANGLE_DEG):
        raise OutOfBounds(field, f"must be within +-{_g(MAX_ANGLE_DEG)} degrees, got {angle!r}")
    return angle


def check_count(value: int, low: int, high: int, field: str, what: str) -> int:
    """``value`` when ``low <= value <= high`` (a count: robots, vertices, steps...)."""
    if not low <= value <= high:
        raise OutOfBounds(field, f"must be {low}..{high} {what}, got {value}")
    return value


def check_robots(n: int, field: str) -> int:
    return check_count(n, 1, MAX_ROBOTS, field, "robots")


def check_vertices(v: int, field: str) -> int:
    return check_count(v, 3, MAX_VERTICES, field, "vertices")


def check_waypoints(count: int, field: str) -> int:
    return check_count(count, 1, MAX_WAYPOINTS, field, "waypoints")


def check_steps(steps: int, field: str) -> int:
    return check_count(steps, 1, MAX_STEPS, field, "steps")


def check_points(waypoints: int, vertices: int, field: str) -> None:
    """Waypoints times vertices within MAX_POINTS (checked once the first shape is known)."""
    if waypoints * vertices > MAX_POINTS:
        raise OutOfBounds(
            field,
            f"{waypoints} waypoints of {vertices} vertices are {waypoints * vertices} points, "
            f"more than {MAX_POINTS}",
        )


def check_poses(poses: Sequence[Pose], field: str) -> float:
    """Counts, areas, L within its range, every coordinate within EXTENT_MULTIPLE L of the
    origin; returns L.  ``field`` names the waypoint list (``FIELD[i].center`` is built from
    it).  Before the Trajectory is built: its leg lengths multiply these numbers."""
    check_waypoints(len(poses), field)
    nv = len(poses[0].shape)
    check_vertices(nv, f"{field}[0].shape")
    check_points(len(poses), nv, field)
    areas = np.array([polygon_area(p.shape) for p in poses])
    bad = np.flatnonzero(~(np.isfinite(areas) & (areas > 0.0)))
    if bad.size:
        w = int(bad[0])
        raise OutOfBounds(f"{field}[{w}].shape", f"area {_g(areas[w])} is not a positive number")
    widest = int(np.argmax(areas))
    size = math.sqrt(float(areas[widest]))
    if not MIN_EXTENT <= size <= MAX_EXTENT:
        raise OutOfBounds(
            f"{field}[{widest}].shape",
            f"the largest region's size sqrt(A) = {_g(size)} is outside "
            f"[{_g(MIN_EXTENT)}, {_g(MAX_EXTENT)}] (normalised units: A is about 1)",
        )
    reach = EXTENT_MULTIPLE * size
    centers = np.abs(np.array([p.center for p in poses], dtype=float))
    shapes = np.abs(np.stack([p.shape for p in poses]))
    for name, values in (("center", centers.max(axis=1)), ("shape", shapes.max(axis=(1, 2)))):
        far = _first_beyond(values, reach)
        if far is not None:
            raise OutOfBounds(
                f"{field}[{far}].{name}",
                f"coordinate {_g(values[far])} is beyond {EXTENT_MULTIPLE:g} sqrt(A) = "
                f"{_g(reach)} (A = {_g(size**2)}, the largest waypoint area)",
            )
    return size


def check_legs(trajectory: Trajectory, size: float, field: str) -> None:
    """Every leg length (Def. 6) finite and within MAX_LEG_MULTIPLE L: eq. (4)'s
    v_lim = eta r / length then keeps the region moving."""
    legs = np.array(trajectory.leg_lengths, dtype=float)
    w = _first_beyond(legs, MAX_LEG_MULTIPLE * size)
    if w is not None:
        raise OutOfBounds(
            f"{field}[{w}]->{field}[{w + 1}]",
            f"the leg is {_g(legs[w])} long, beyond {MAX_LEG_MULTIPLE:g} sqrt(A) = "
            f"{_g(MAX_LEG_MULTIPLE * size)}",
        )


def check_trajectory(trajectory: Trajectory, field: str) -> float:
    """:func:`check_poses` and :func:`check_legs` of a built trajectory; returns L."""
    size = check_poses(trajectory.waypoints, field)
    check_legs(trajectory, size, field)
    return size


def check_radius(r: float, size: float, field: str) -> float:
    """r (and the max step, DEFAULT_MAX_STEP_R r) finite and within EXTENT_MULTIPLE of L."""
    low, high = size / EXTENT_MULTIPLE, size * EXTENT_MULTIPLE
    if not (math.isfinite(r) and low <= r <= high and math.isfinite(DEFAULT_MAX_STEP_R * r)):
        raise OutOfBounds(
            field,
            f"r = {_g(r)} is outside [{_g(low)}, {_g(high)}] (sqrt(A) / {EXTENT_MULTIPLE:g} .. "
            f"{EXTENT_MULTIPLE:g} sqrt(A), A = {_g(size**2)})",
        )
    return r


def check_metres(trajectory: Trajectory, r: float, scale_m: float, field: str) -> None:
    """The farthest point of the mission (and a max step beyond it) within MAX_LOCAL_M metres."""
    far = (
        max(float(np.max(np.abs(p.vertices()))) for p in trajectory.waypoints)
        + DEFAULT_MAX_STEP_R * r
    )
    metres = far * scale_m
    if not (math.isfinite(metres) and metres <= MAX_LOCAL_M):
        raise OutOfBounds(
            field,
            f"the mission reaches {_g(metres)} m from the origin at {_g(scale_m)} m per unit, "
            f"beyond {_g(MAX_LOCAL_M)} m (MAVLink carries float32 metres)",
        )
