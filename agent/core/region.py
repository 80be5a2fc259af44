"""The dynamic region: waypoint poses, interpolation between them, pose distance, motion estimate.

All lengths are in normalised paper units (the largest region area is about 1).

How a pose is interpolated (Def. 5, eq. 2).  A waypoint is a *pose* of the region: a centre
``c``, an orientation ``theta`` and a convex body-frame shape ``S`` (V vertices, CCW, the same V
for every waypoint, vertex i of one waypoint corresponding to vertex i of the next).  The
region's position along the trajectory is one number, the *progress* ``sigma = w + s``: leg
``w`` (from waypoint w to w+1) and fraction ``s`` in [0, 1) of it.  Its vertices are

    X_i(sigma) = R((1-s) theta_w + s theta_{w+1}) ((1-s) S_w,i + s S_{w+1},i)
                 + (1-s) c_w + s c_{w+1}

so a leg can translate, rotate (by any angle, also beyond 180 degrees), scale and change shape
at once; a leg that only translates, or only scales, is affine, as the paper's theory wants.
``Q_k = Q_{k-1} + v_k (Q_{w+1} - Q_w)`` (eq. 2) is then ``sigma_k = sigma_{k-1} + v_k``.

Leg length (the denominator of eq. 4).  Def. 6 defines ||Q' - Q|| as the largest displacement of
a point; over a convex polygon under an affine map it is attained at a vertex.  For a leg that
rotates, the straight vertex displacement underestimates how far a point travels per step (a
full turn would have length 0), so the leg length is the largest *speed* of a vertex along the
interpolation, ``max_{i,s} |dX_i/ds|``: equal to Def. 6 for every leg without rotation, and the
bound that makes ``v_lim`` keep every point's per-step displacement at most ``eta r`` otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.core.rows import select
from agent.core.speed import limit_velocity

#: relative rounding below which ``Trajectory.retreat`` takes a step's start for a waypoint
_ROUNDING = 1e-12

#: samples of s per leg when taking the maximum vertex speed of a rotating leg
_LEG_SPEED_SAMPLES = 257


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def polygon_area(vertices: np.ndarray) -> float:
    """Signed area of a polygon (positive when CCW), shoelace formula."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


#: |sin| of the turn at a vertex below which two consecutive edges count as collinear
COLLINEAR_TOL = 1e-9


def shape_problem(points: np.ndarray) -> str | None:
    """Why ``points`` (V x 2) is not a simple, counter-clockwise, convex polygon, or None.

    Consecutive collinear vertices are allowed (a rectangle's sides carry several); an edge
    that folds back on the previous one is not.  Linear in V: a polygon whose turns all go
    left and add up to one full turn is convex, hence simple; a sum that is not one full turn
    either way (a bow tie: 0, a pentagram: 2) is a self-intersection.
    """
    pts = np.asarray(points, dtype=float)
    v = len(pts)
    if v < 3:
        return f"has only {v} vertices (needs at least 3)"
    edges = np.roll(pts, -1, axis=0) - pts  # edge i: vertex i -> i+1
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    scale = float(np.max(np.abs(pts - pts.mean(axis=0)))) or 1.0
    short = np.flatnonzero(lengths <= 1e-12 * scale)
    if short.size:
        i = int(short[0])
        return f"has vertex {(i + 1) % v} on top of vertex {i}"
    prev = np.roll(edges, 1, axis=0)  # edge into vertex i
    cross = prev[:, 0] * edges[:, 1] - prev[:, 1] * edges[:, 0]
    dot = np.sum(prev * edges, axis=1)
    turns = round(float(np.sum(np.arctan2(cross, dot))) / (2.0 * math.pi))
    if turns not in (1, -1):
        return "is self-intersecting"
    if turns < 0:
        return "is clockwise (list the vertices counter-clockwise)"
    sine = cross / (np.roll(lengths, 1) * lengths)
    right = sine < -COLLINEAR_TOL
    bad = np.flatnonzero(right | ((sine <= COLLINEAR_TOL) & (dot < 0.0)))
    if bad.size:  # the first vertex that turns clockwise or folds back
        i = int(bad[0])
        how = "turns clockwise" if right[i] else "folds back"
        return f"is not convex ({how} at vertex {i})"
    if polygon_area(pts) <= 0.0:
        return "has no area"
    return None


def first_bad_shape(shapes: np.ndarray) -> int | None:
    """Index of the first of ``shapes`` (S x V x 2) that :func:`shape_problem` rejects, or None;
    the same tests on all of them at once (the scenario loader's samples along a leg)."""
    pts = np.asarray(shapes, dtype=float)
    edges = np.roll(pts, -1, axis=1) - pts  # edge i: vertex i -> i+1
    lengths = np.hypot(edges[..., 0], edges[..., 1])
    scale = np.max(np.abs(pts - pts.mean(axis=1, keepdims=True)), axis=(1, 2))
    scale = np.where(scale > 0.0, scale, 1.0)
    bad = np.any(lengths <= 1e-12 * scale[:, None], axis=1)
    prev = np.roll(edges, 1, axis=1)  # edge into vertex i
    cross = prev[..., 0] * edges[..., 1] - prev[..., 1] * edges[..., 0]
    dot = np.sum(prev * edges, axis=2)
    turns = np.round(np.sum(np.arctan2(cross, dot), axis=1) / (2.0 * math.pi))
    with np.errstate(divide="ignore", invalid="ignore"):  # zero edges: already bad
        sine = cross / (np.roll(lengths, 1, axis=1) * lengths)
    bad |= turns != 1
    bad |= np.any((sine < -COLLINEAR_TOL) | ((sine <= COLLINEAR_TOL) & (dot < 0.0)), axis=1)
    x, y = pts[..., 0], pts[..., 1]
    area = 0.5 * (
        np.sum(x * np.roll(y, -1, axis=1), axis=1) - np.sum(np.roll(x, -1, axis=1) * y, axis=1)
    )
    bad |= area <= 0.0
    found = np.flatnonzero(bad)
    return int(found[0]) if found.size else None


def pose_distance(vertices_a: np.ndarray, vertices_b: np.ndarray) -> float:
    """Def. 6: largest displacement of a point from pose a to pose b (vertex correspondence).

    Exact for affine motions of a convex polygon, where the maximum sits at a vertex.
    """
    return float(np.max(np.hypot(*(vertices_b - vertices_a).T)))


@dataclass(frozen=True)
class Pose:
    """One waypoint: centre, orientation [rad] and body-frame shape (V x 2, CCW, convex)."""

    center: tuple[float, float]
    angle: float
    shape: np.ndarray = field(repr=False)

    def vertices(self) -> np.ndarray:
        """World-frame vertices (V x 2)."""
        return self.shape @ _rotation(self.angle).T + np.asarray(self.center)


@dataclass(frozen=True, slots=True)
class RegionGeometry:
    """The region at one progress value, in the forms the per-step code needs."""

    vertices: np.ndarray  #: (V, 2), CCW
    points: list[tuple[float, float]]  #: the same, as float pairs
    halfplanes: list[tuple[float, float, float]]  #: edges as half-planes (agent.core.cell)


#: how many progress values a trajectory remembers the geometry of (two per robot suffice:
#: each robot asks for its current estimate and, next step, for the same one again)
_GEOMETRY_CACHE_SIZE = 4096


@dataclass(frozen=True)
class Trajectory:
    """Waypoints Q_0 .. Q_f and the progress arithmetic of Def. 5 / eq. 2 on them."""

    waypoints: tuple[Pose, ...]
    leg_lengths: tuple[float, ...] = field(init=False, repr=False)
    _geometry: dict[float, RegionGeometry] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )
    _motion: dict[tuple[float, float], RigidMotion] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )

    def __post_init__(self) -> None:
        if len(self.waypoints) < 1:
            raise ValueError("a trajectory needs at least one waypoint")
        nv = {len(p.shape) for p in self.waypoints}
        if len(nv) != 1:
            raise ValueError(f"waypoints must have the same number of vertices, got {sorted(nv)}")
        lengths = tuple(self._leg_length(w) for w in range(len(self.waypoints) - 1))
        object.__setattr__(self, "leg_lengths", lengths)

    @property
    def final(self) -> float:
        """Progress of the last waypoint (f)."""
        return float(len(self.waypoints) - 1)

    def leg(self, sigma: float) -> int:
        """Index w of the leg that progress sigma lies on (the last leg at the end)."""
        return min(math.floor(sigma), max(len(self.waypoints) - 2, 0))

    def vertices_at(self, sigma: float) -> np.ndarray:
        """World vertices of the region at progress sigma (clamped to [0, f])."""
        sigma = min(max(sigma, 0.0), self.final)
        if len(self.waypoints) == 1:
            return self.waypoints[0].vertices()
        w = self.leg(sigma)
        s = sigma - w
        a, b = self.waypoints[w], self.waypoints[w + 1]
        angle = (1.0 - s) * a.angle + s * b.angle
        shape = (1.0 - s) * a.shape + s * b.shape
        cx = (1.0 - s) * a.center[0] + s * b.center[0]
        cy = (1.0 - s) * a.center[1] + s * b.center[1]
        c, sn = math.cos(angle), math.sin(angle)
        out = np.empty_like(shape)
        out[:, 0] = c * shape[:, 0] - sn * shape[:, 1] + cx
        out[:, 1] = sn * shape[:, 0] + c * shape[:, 1] + cy
        return out

    def geometry(self, sigma: float) -> RegionGeometry:
        """The region at progress sigma as vertices, float pairs and half-planes (memoised:
        a pure function of sigma, asked for by every robot every step)."""
        cached = self._geometry.get(sigma)
        if cached is None:
            from agent.core.cell import polygon_halfplanes  # the kernel imports nothing of ours

            vertices = self.vertices_at(sigma)
            points = as_points(vertices)
            cached = RegionGeometry(vertices, points, polygon_halfplanes(points))
            if len(self._geometry) >= _GEOMETRY_CACHE_SIZE:
                self._geometry.clear()
            self._geometry[sigma] = cached
        return cached

    def motion(self, before: float, after: float) -> RigidMotion:
        """``estimate_motion`` from the region at progress ``before`` to the one at ``after``
        (the feedforward A^, Alg. 1 l.4), memoised as ``geometry`` is: every neighbour of a
        robot asks for the one that robot applies (agent.core.hearing.presumed_motion)."""
        key = (before, after)
        cached = self._motion.get(key)
        if cached is None:
            cached = estimate_motion(self.geometry(before).points, self.geometry(after).points)
            if len(self._motion) >= _GEOMETRY_CACHE_SIZE:
                self._motion.clear()
            self._motion[key] = cached
        return cached

    def _leg_length(self, w: int) -> float:
        a, b = self.waypoints[w], self.waypoints[w + 1]
        dtheta = b.angle - a.angle
        dc = np.subtract(b.center, a.center)
        dshape = b.shape - a.shape
        if dtheta == 0.0:
            return pose_distance(a.vertices(), b.vertices())  # Def. 6, exact
        # |dX/ds| = |dtheta J S(s) + dS + R(-theta(s)) dc|, R orthogonal; every sample at once
        # (the same float operations as one sample at a time: the same bits, 10 times faster)
        s = np.linspace(0.0, 1.0, _LEG_SPEED_SAMPLES)
        shape = (1.0 - s)[:, None, None] * a.shape + s[:, None, None] * b.shape
        theta = ((1.0 - s) * a.angle + s * b.angle).tolist()
        cos = np.array([math.cos(-t) for t in theta])  # math, as _rotation: the same bits
        sin = np.array([math.sin(-t) for t in theta])
        rot = np.empty((len(s), 2, 2))
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = cos, -sin, sin, cos
        rot_dc = rot @ dc
        spin = np.stack((-shape[..., 1], shape[..., 0]), axis=-1)
        vel = dtheta * spin + dshape + rot_dc[:, None, :]
        return float(np.max(np.hypot(vel[..., 0], vel[..., 1])))

    def leg_length(self, sigma: float) -> float:
        """||Q_{w+1} - Q_w|| of the leg sigma lies on (module docstring); 0 past the end."""
        if sigma >= self.final or not self.leg_lengths:
            return 0.0
        return self.leg_lengths[self.leg(sigma)]

    def limit_velocity(self, sigma: float, eta: float, r: float) -> float:
        """eq. (4) at progress sigma: ``agent.core.speed.limit_velocity`` of its leg."""
        return limit_velocity(self.leg_length(sigma), eta, r)

    def advance(self, sigma: Any, v: Any) -> Any:
        """eq. (2): Q_{k+1} = Q_k + v (Q_{w+1} - Q_w), as progress.

        v is a fraction of the current leg.  What passes the end of a leg carries into the
        next one as the same distance (fraction times leg length), so crossing a waypoint
        neither jumps nor stalls the region.  Progress stops at the last waypoint.

        For one robot (floats) or every robot at once (arrays, ``agent.core.rows``): within a
        leg it is sigma + v for all rows together; a step that crosses a waypoint runs
        ``_carry`` (a loop over the legs) for its row alone.
        """
        final = self.final
        nxt = sigma + v
        still = (v <= 0.0) | (sigma >= final)
        out = select(still, sigma, nxt)
        out = select(final < out, final, out)  # min(., final), Python's argument order
        w = np.minimum(np.floor(sigma), max(len(self.waypoints) - 2, 0))  # self.leg(sigma)
        crossing = (v > 0.0) & (sigma < final) & (nxt > w + 1) & (w + 1 < final)
        if not isinstance(crossing, np.ndarray):
            return self._carry(sigma, v) if crossing else out
        for i in np.flatnonzero(crossing):
            out[i] = self._carry(float(sigma[i]), float(v[i]))
        return out

    def _carry(self, sigma: float, v: float) -> float:
        """eq. (2) for a step that crosses into the next leg (``advance``)."""
        w = self.leg(sigma)
        nxt = sigma + v
        while nxt > w + 1 and w + 1 < self.final:
            leftover = (nxt - (w + 1)) * self.leg_lengths[w]
            w += 1
            nxt = w + (leftover / self.leg_lengths[w] if self.leg_lengths[w] > 0 else 1.0)
        return min(nxt, self.final)

    def retreat(self, sigma: float, v: float) -> float:
        """The progress that eq. (2) advances by ``v`` to ``sigma``: ``advance``'s inverse,
        carrying back across waypoints as ``_carry`` carries forward (the same distance,
        fraction times leg length).  The last waypoint is absorbing, so it has no inverse
        there: an arrived region stays where it is (``sigma``), and so does one with
        ``v <= 0``.  Where two progress values advance to ``sigma`` (a step from a longer leg
        into a shorter one), the later; clamped at 0."""
        if v <= 0.0 or sigma >= self.final:
            return sigma
        w = self.leg(sigma)
        x = sigma  # sigma in units of leg w (v is a fraction of the leg the step began on)
        lengths = self.leg_lengths
        # the step began on an earlier leg (or, past a shorter leg, on one before that); a
        # start within rounding of waypoint w is w itself, and one within rounding of w + 1
        # is leg w's end (sigma0 + v rounds, and its difference with v may fall a hair off)
        while w > 0 and not w * (1 - _ROUNDING) <= x - v <= (w + 1) * (1 + _ROUNDING):
            if lengths[w - 1] <= 0.0:  # a leg of no length is crossed whole (``_carry``)
                return float(w - 1)
            x = w + (x - w) * lengths[w] / lengths[w - 1]  # the same point in leg w - 1's
            w -= 1
        start = x - v
        if start >= w + 1:  # leg w's end (waypoint w + 1 itself was tried as leg w + 1's)
            start = math.nextafter(w + 1, -math.inf)
        return min(max(start, float(w)), sigma)

    def max_area(self) -> float:
        """A of the paper: the largest area among the waypoints."""
        return max(polygon_area(p.vertices()) for p in self.waypoints)


@dataclass(frozen=True, slots=True)
class RigidMotion:
    """A rotation by ``angle`` about ``pivot`` followed by a translation ``shift``."""

    angle: float = 0.0
    pivot: tuple[float, float] = (0.0, 0.0)
    shift: tuple[float, float] = (0.0, 0.0)

    def apply(self, p: tuple[float, float]) -> tuple[float, float]:
        """The moved point A(p)."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        dx, dy = p[0] - self.pivot[0], p[1] - self.pivot[1]
        return (
            c * dx - s * dy + self.pivot[0] + self.shift[0],
            s * dx + c * dy + self.pivot[1] + self.shift[1],
        )

    def apply_all(self, points: np.ndarray) -> np.ndarray:
        """The moved points (N x 2)."""
        moved = (points - np.asarray(self.pivot)) @ _rotation(self.angle).T
        return moved + np.asarray(self.pivot) + np.asarray(self.shift)


IDENTITY = RigidMotion()


def estimate_motion(
    before: Sequence[tuple[float, float]], after: Sequence[tuple[float, float]]
) -> RigidMotion:
    """Translation + rotation that best maps vertices ``before`` onto ``after``.

    Least squares over corresponding vertices (2-D Procrustes, no scaling): the pivot and the
    shift come from the vertex means, the angle from atan2(sum a x b, sum a . b) of the centred
    vertices.  Size and shape changes are ignored, as in the paper's Sec. V: they are left to
    the feedback of the CVT step as unmodelled disturbances.
    """
    # plain floats: for a 16-gon this is several times faster than numpy.  Sums are explicit
    # left-to-right loops, not sum(): Python 3.12's sum() of floats is compensated, and the
    # result must not depend on the interpreter (netsim/sim/batch.py mirrors this order).
    m = len(before)
    ax = ay = bx = by = 0.0
    for (x0, y0), (x1, y1) in zip(before, after, strict=True):
        ax += x0
        ay += y0
        bx += x1
        by += y1
    ax, ay, bx, by = ax / m, ay / m, bx / m, by / m
    cross = 0.0
    dot = 0.0
    for (x0, y0), (x1, y1) in zip(before, after, strict=True):
        u, v, s, t = x0 - ax, y0 - ay, x1 - bx, y1 - by
        cross += u * t - v * s
        dot += u * s + v * t
    angle = math.atan2(cross, dot) if (cross or dot) else 0.0
    return RigidMotion(angle, (ax, ay), (bx - ax, by - ay))


def extrapolate(vertices: np.ndarray, motion: RigidMotion, steps: int) -> np.ndarray:
    """Def. 3: Q^_k = (A^_{k-h})^h (Q_{k-h}), the region moved ``steps`` times by ``motion``."""
    out = vertices
    for _ in range(steps):
        out = motion.apply_all(out)
    return out


def as_points(vertices: np.ndarray | Sequence[Sequence[float]]) -> list[tuple[float, float]]:
    """Vertices as a list of float pairs (what the geometry kernel takes)."""
    return [(float(x), float(y)) for x, y in np.asarray(vertices).tolist()]
