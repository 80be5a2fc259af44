"""Per-robot cell geometry of the distributed CVT (paper Alg. 1, lines 11-14).

Each robot ``i`` computes its cell (Alg. 1 l.11, Sec. III-C)

    W_i = Q_hat_i  ∩  disk(p_i, r/2)  ∩  V_i,

where ``Q_hat_i`` is its (convex) estimate of the region, ``disk(p_i, r/2)`` the sensing
disk and ``V_i`` the Voronoi cell of ``p_i`` w.r.t. the neighbours within distance ``r``,
optionally shrunk by a margin for collision avoidance (paper ref. [19]).  Then it needs
the mass ``M_W`` (l.13) and centroid ``C_W`` (l.14) of that cell.

Every set involved is an intersection of half-planes with one disk, so a cell is
represented by

* a convex polygon: the square bounding the disk, clipped by the half-planes that
  actually cut the disk (Sutherland–Hodgman); the square contains the disk, so
  (polygon ∩ disk) is exactly the cell, and
* the disk itself,

and its area and first moments are computed *exactly* (no polygonal approximation of the
circle) with Green's theorem: the signed region swept from the disk centre along each
polygon edge is split into straight triangles (parts of the edge inside the disk) and
circular sectors (parts outside the disk).

Everything is pure Python on ``math`` floats: the polygons have a handful of vertices,
for which NumPy's per-call overhead is larger than the work.  Units are the project's
normalised (adimensional) ones; nothing here depends on them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = [
    "Cell",
    "HalfPlane",
    "Point",
    "bisector_halfplane",
    "cell_of",
    "clip_polygon",
    "clipped_moments",
    "closest_boundary_point",
    "contains",
    "disk_polygon_moments",
    "polygon_halfplanes",
    "voronoi_cell",
]

HalfPlane = tuple[float, float, float]
"""``(nx, ny, c)``: the closed set ``{q : nx*qx + ny*qy <= c}``, with ``(nx, ny)`` unit length."""

Point = tuple[float, float]

# A cell whose area is below this fraction of its disk's area is a numerical sliver
# (e.g. two half-planes meeting exactly on a line): it is reported empty.
_EMPTY_REL_AREA = 1e-13

# Two consecutive polygon edges whose half-planes differ by less than this (normal and
# offset) are collinear: polygon_halfplanes() emits only one half-plane for them.
_COLLINEAR_TOL = 1e-12


def polygon_halfplanes(vertices: Sequence[Point]) -> list[HalfPlane]:
    """Return the edge half-planes of a convex polygon given counter-clockwise.

    The polygon is the intersection of the returned half-planes (inside is ``<=``, the
    normals point outwards).  Zero-length edges (repeated vertices) are skipped, and
    consecutive collinear edges (e.g. a square given with several vertices per side)
    yield a single half-plane, so the list may be shorter than ``vertices``.  A
    polygon with fewer than 3 distinct vertices yields whatever edges it has (no
    area; callers should not pass one).
    """
    out: list[HalfPlane] = []
    n = len(vertices)
    for k in range(n):
        ax, ay = vertices[k]
        bx, by = vertices[(k + 1) % n]
        dx = bx - ax
        dy = by - ay
        length = math.hypot(dx, dy)
        if length == 0.0:
            continue
        # Left of a CCW edge is inside; the outward normal is the edge rotated by -90°.
        nx = dy / length
        ny = -dx / length
        c = nx * ax + ny * ay
        if out:
            px, py, pc = out[-1]
            if (
                abs(px - nx) <= _COLLINEAR_TOL
                and abs(py - ny) <= _COLLINEAR_TOL
                and abs(pc - c) <= _COLLINEAR_TOL * max(1.0, abs(c))
            ):
                continue
        out.append((nx, ny, c))
    # The last edge may be collinear with the first one.
    if len(out) > 1:
        fx, fy, fc = out[0]
        lx, ly, lc = out[-1]
        if (
            abs(fx - lx) <= _COLLINEAR_TOL
            and abs(fy - ly) <= _COLLINEAR_TOL
            and abs(fc - lc) <= _COLLINEAR_TOL * max(1.0, abs(fc))
        ):
            out.pop()
    return out


def bisector_halfplane(p_i: Point, p_j: Point, margin: float = 0.0) -> HalfPlane | None:
    """Return the Voronoi half-plane of ``p_i`` against ``p_j``, or ``None``.

    The half-plane is the set of points at least as close to ``p_i`` as to ``p_j``
    (Sec. III-C, ``V_i``), with its boundary moved towards ``p_i`` by ``margin``: the
    shrunk Voronoi cell used for collision avoidance (paper ref. [19]); ``margin = 0``
    is the plain bisector.  A margin larger than half the distance excludes ``p_i``
    itself.  Returns ``None`` when ``p_i == p_j`` exactly: there is no bisector, and
    the caller should ignore that neighbour (see :func:`voronoi_cell`).
    """
    dx = p_j[0] - p_i[0]
    dy = p_j[1] - p_i[1]
    d = math.hypot(dx, dy)
    if d == 0.0:
        return None
    nx = dx / d
    ny = dy / d
    # Boundary through the midpoint, normal pointing to p_j.
    c = nx * 0.5 * (p_i[0] + p_j[0]) + ny * 0.5 * (p_i[1] + p_j[1]) - margin
    return (nx, ny, c)


def clip_polygon(vertices: list[Point], h: HalfPlane) -> list[Point]:
    """Return the convex polygon ``vertices ∩ h`` (Sutherland–Hodgman, one half-plane).

    ``vertices`` is a convex polygon (either orientation; orientation is preserved).
    Vertices lying exactly on the boundary line are kept once (no duplicates are
    introduced).  The result may have fewer than 3 vertices (empty or degenerate
    intersection); the input list is not modified.
    """
    nx, ny, c = h
    n = len(vertices)
    if n == 0:
        return []
    out: list[Point] = []
    px, py = vertices[-1]
    dp = nx * px + ny * py - c
    for q in vertices:
        qx, qy = q
        dq = nx * qx + ny * qy - c
        if (dp < 0.0 < dq) or (dq < 0.0 < dp):
            # Convex combination with positive weights: symmetric in (p, q), and exact
            # whenever the line is axis-aligned at a representable offset.
            w = 1.0 / (dp - dq)
            out.append(((dp * qx - dq * px) * w, (dp * qy - dq * py) * w))
        if dq <= 0.0:
            out.append(q)
        px, py, dp = qx, qy, dq
    return out


def contains(vertices: Sequence[Point], p: Point, tol: float = 1e-12) -> bool:
    """Return whether ``p`` is in the convex CCW polygon ``vertices`` (boundary included).

    ``tol`` is a distance: points up to ``tol`` outside an edge line still count as
    inside.  Zero-length edges and collinear consecutive vertices are fine.  An empty
    vertex list contains nothing.
    """
    n = len(vertices)
    if n == 0:
        return False
    x, y = p
    ax, ay = vertices[-1]
    for bx, by in vertices:
        dx = bx - ax
        dy = by - ay
        # cross(b - a, p - a) >= -tol * |b - a|  <=>  p is left of (or within tol of) a->b
        cr = dx * (y - ay) - dy * (x - ax)
        if cr < 0.0 and cr * cr > tol * tol * (dx * dx + dy * dy):
            return False
        ax, ay = bx, by
    if n < 3:
        # Degenerate polygon (point or segment): the tests above only checked lines.
        _, dist = closest_boundary_point(vertices, p)
        return dist <= tol
    return True


def closest_boundary_point(vertices: Sequence[Point], p: Point) -> tuple[Point, float]:
    """Return the point of the polygon boundary closest to ``p`` and its distance.

    Used for the re-entry of a robot found outside its region estimate (Alg. 1,
    l.8-9): the distance is the "effort to stay in the region" ``e_i``.  Works for any
    polygon given as a closed vertex loop; raises ``ValueError`` on an empty one.
    """
    n = len(vertices)
    if n == 0:
        raise ValueError("closest_boundary_point: empty polygon")
    x, y = p
    best = vertices[0]
    best_d2 = math.inf
    ax, ay = vertices[-1]
    for bx, by in vertices:
        dx = bx - ax
        dy = by - ay
        ll = dx * dx + dy * dy
        if ll > 0.0:
            t = ((x - ax) * dx + (y - ay) * dy) / ll
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            qx = ax + t * dx
            qy = ay + t * dy
        else:
            qx, qy = ax, ay
        d2 = (qx - x) ** 2 + (qy - y) ** 2
        if d2 < best_d2:
            best_d2 = d2
            best = (qx, qy)
        ax, ay = bx, by
    return best, math.sqrt(best_d2)


def _moments_rel(
    vertices: Sequence[Point], cx: float, cy: float, radius: float
) -> tuple[float, float, float]:
    """Return exact (area, mx, my) of (convex CCW polygon) ∩ disk, moments about the centre.

    Green's theorem: the integral over the region equals the sum, over the polygon
    edges a->b, of the signed integral over the "fan" {t*q : q on a->b, t in [0, 1]}
    clipped to the disk (all relative to the centre).  Each fan splits into a triangle
    (0, u, v) for the part of the edge inside the disk, with area cross(u, v)/2 and
    first moment area*(u + v)/3, and a circular sector of radius R from the direction
    of u to that of v for each part outside the disk, with area R²·Δθ/2 and first
    moment R³/3·(sin θv − sin θu, cos θu − cos θv).
    """
    r2 = radius * radius
    r3 = r2 * radius / 3.0
    area2 = 0.0  # twice the area
    m3x = 0.0  # three times the first moment from triangles (x)
    m3y = 0.0
    sect_a = 0.0  # sum of sector angles
    sect_x = 0.0  # sum of sector (sin θv − sin θu) * |.|  (scaled by R³/3 at the end)
    sect_y = 0.0
    atan2 = math.atan2
    sqrt = math.sqrt
    n = len(vertices)
    if n < 3:
        return 0.0, 0.0, 0.0
    px, py = vertices[-1]
    ax = px - cx
    ay = py - cy
    aa = ax * ax + ay * ay
    for vx, vy in vertices:
        bx = vx - cx
        by = vy - cy
        bb = bx * bx + by * by
        if aa <= r2 and bb <= r2:
            # Whole edge inside the disk (convexity of the disk): one triangle.
            cr = ax * by - ay * bx
            area2 += cr
            m3x += cr * (ax + bx)
            m3y += cr * (ay + by)
        else:
            dx = bx - ax
            dy = by - ay
            dd = dx * dx + dy * dy
            if dd == 0.0:
                ax, ay, aa = bx, by, bb
                continue
            ad = ax * dx + ay * dy
            disc = ad * ad - dd * (aa - r2)
            s1 = 1.0
            s2 = 0.0
            if disc > 0.0:
                sq = sqrt(disc)
                s1 = (-ad - sq) / dd
                s2 = (-ad + sq) / dd
                if s1 < 0.0:
                    s1 = 0.0
                if s2 > 1.0:
                    s2 = 1.0
            if s1 >= s2:
                # Edge entirely outside (or tangent): one sector from a to b.
                ra = sqrt(aa)
                rb = sqrt(bb)
                sect_a += atan2(ax * by - ay * bx, ax * bx + ay * by)
                sect_x += by / rb - ay / ra
                sect_y += ax / ra - bx / rb
            else:
                ux = ax + s1 * dx
                uy = ay + s1 * dy
                wx = ax + s2 * dx
                wy = ay + s2 * dy
                # Straight part [s1, s2].
                cr = ux * wy - uy * wx
                area2 += cr
                m3x += cr * (ux + wx)
                m3y += cr * (uy + wy)
                if s1 > 0.0:
                    # Sector from a to the entry point u (u is on the circle).
                    ra = sqrt(aa)
                    sect_a += atan2(ax * uy - ay * ux, ax * ux + ay * uy)
                    sect_x += uy / radius - ay / ra
                    sect_y += ax / ra - ux / radius
                if s2 < 1.0:
                    # Sector from the exit point w (on the circle) to b.
                    rb = sqrt(bb)
                    sect_a += atan2(wx * by - wy * bx, wx * bx + wy * by)
                    sect_x += by / rb - wy / radius
                    sect_y += wx / radius - bx / rb
        ax, ay, aa = bx, by, bb
    area = 0.5 * area2 + 0.5 * r2 * sect_a
    mx = m3x / 6.0 + r3 * sect_x
    my = m3y / 6.0 + r3 * sect_y
    return area, mx, my


def disk_polygon_moments(
    vertices: Sequence[Point], center: Point, radius: float
) -> tuple[float, float, float]:
    """Return the EXACT ``(area, mx, my)`` of (convex CCW polygon) ∩ disk(center, radius).

    ``mx, my`` are first moments about the origin, so the centroid is
    ``(mx / area, my / area)`` (Alg. 1 l.13-14).  Both polygon-inside-disk and
    disk-inside-polygon work; an empty intersection or a polygon with fewer than
    3 vertices gives ``(0.0, 0.0, 0.0)``.  Tiny negative areas from round-off on a
    degenerate intersection are reported as zero.
    """
    cx, cy = center
    if radius <= 0.0:
        return 0.0, 0.0, 0.0
    area, mx, my = _moments_rel(vertices, cx, cy, radius)
    if area <= 0.0:
        return 0.0, 0.0, 0.0
    return area, mx + cx * area, my + cy * area


@dataclass(frozen=True, slots=True)
class Cell:
    """A robot's cell: ``polygon(vertices) ∩ disk(center, radius)``.

    Attributes:
        center: disk centre, i.e. the robot position used (p_i).
        radius: disk radius (r/2 in Alg. 1).
        vertices: the straight-edged part, CCW: the square bounding the disk clipped by
            every half-plane that cuts the disk.  Empty when the cell is empty.
        area: exact area of ``vertices ∩ disk`` (Alg. 1 l.13, ``M_W``).
        centroid: exact centroid (Alg. 1 l.14, ``C_W``); ``None`` when ``area == 0``.
    """

    center: Point
    radius: float
    vertices: tuple[Point, ...]
    area: float
    centroid: Point | None


def _cut_square(
    cx: float, cy: float, radius: float, halfplanes: Iterable[HalfPlane]
) -> list[Point] | None:
    """Return the disk's bounding square clipped by the half-planes that cut the disk.

    Half-planes containing the whole disk are skipped; ``None`` is returned as soon
    as one half-plane misses the disk (empty cell), or when clipping leaves fewer
    than 3 vertices.
    """
    poly: list[Point] = [
        (cx - radius, cy - radius),
        (cx + radius, cy - radius),
        (cx + radius, cy + radius),
        (cx - radius, cy + radius),
    ]
    for h in halfplanes:
        nx, ny, c = h
        s = c - nx * cx - ny * cy  # signed distance of the centre inside h
        if s >= radius:
            continue  # the disk lies inside h: no cut
        if s <= -radius:
            return None  # the disk lies outside h (touching at most): empty
        poly = clip_polygon(poly, h)
        if len(poly) < 3:
            return None
    return poly


def _make_cell(cx: float, cy: float, radius: float, poly: list[Point] | None) -> Cell:
    """Return the Cell of ``poly ∩ disk``, with the empty/sliver conventions applied."""
    if poly is None:
        return Cell((cx, cy), radius, (), 0.0, None)
    area, mx, my = _moments_rel(poly, cx, cy, radius)
    if area <= _EMPTY_REL_AREA * math.pi * radius * radius:
        return Cell((cx, cy), radius, (), 0.0, None)
    return Cell((cx, cy), radius, tuple(poly), area, (cx + mx / area, cy + my / area))


def cell_of(center: Point, radius: float, halfplanes: Iterable[HalfPlane]) -> Cell:
    """Return the cell ``disk(center, radius) ∩ all half-planes``, with exact moments.

    Half-planes that do not cut the disk are skipped (they change nothing).  Empty
    cell (a half-plane misses the disk, the intersection is a point or a segment, or
    its area is below 1e-13 of the disk area, i.e. a numerical sliver, or
    ``radius <= 0``): ``vertices == ()``, ``area == 0.0``, ``centroid is None``.
    """
    cx, cy = center
    cx = float(cx)
    cy = float(cy)
    radius = float(radius)
    if radius <= 0.0:
        return Cell((cx, cy), radius, (), 0.0, None)
    return _make_cell(cx, cy, radius, _cut_square(cx, cy, radius, halfplanes))


def voronoi_cell(
    p_i: Point,
    neighbours: Iterable[Point],
    region: Sequence[HalfPlane],
    radius: float,
    margin: float = 0.0,
) -> Cell:
    """Return robot ``i``'s cell (Alg. 1 l.11) with its mass and centroid (l.13-14).

    ``W_i = region ∩ disk(p_i, radius) ∩ {bisector half-plane of p_i vs p_j, shrunk by
    margin}`` for every neighbour ``p_j`` (paper Sec. III-C; margin as in ref. [19]).
    ``region`` is the region estimate as half-planes (see :func:`polygon_halfplanes`);
    ``radius`` is the cell radius r/2.  Neighbours need not be pre-filtered by
    distance: any neighbour whose (shrunk) bisector does not reach the disk is
    skipped, which is the case for all beyond ``2 * (radius + margin)``.  A neighbour
    exactly at ``p_i`` has no bisector and is ignored (the two robots then get the
    same cell; the collision itself is for the caller to handle).
    Empty-cell conventions are those of :func:`cell_of`.
    """
    cx = float(p_i[0])
    cy = float(p_i[1])
    radius = float(radius)
    if radius <= 0.0:
        return Cell((cx, cy), radius, (), 0.0, None)
    poly = _cut_square(cx, cy, radius, region)
    if poly is not None:
        hypot = math.hypot
        reach = 2.0 * (radius + margin)  # bisector (minus margin) reaches the disk iff d < reach
        for qx, qy in neighbours:
            dx = qx - cx
            dy = qy - cy
            d = hypot(dx, dy)
            if d >= reach or d == 0.0:
                continue
            # Distance from p_i to the shrunk bisector: d/2 - margin; inside means <= .
            nx = dx / d
            ny = dy / d
            s = 0.5 * d - margin
            if s <= -radius:
                poly = None
                break
            poly = clip_polygon(poly, (nx, ny, nx * cx + ny * cy + s))
            if len(poly) < 3:
                poly = None
                break
    return _make_cell(cx, cy, radius, poly)


def clipped_moments(cell: Cell, extra: Iterable[HalfPlane]) -> tuple[float, float, float]:
    """Return the exact ``(area, mx, my)`` of ``cell ∩ extra half-planes``.

    Moments are about the origin (centroid = ``(mx, my) / area``).  Used e.g. by the
    metrics to measure a cell against the TRUE region rather than the robot's
    estimate.  An empty result is ``(0.0, 0.0, 0.0)`` (no sliver threshold here).
    """
    if not cell.vertices:
        return 0.0, 0.0, 0.0
    cx, cy = cell.center
    radius = cell.radius
    poly: list[Point] = list(cell.vertices)
    for h in extra:
        nx, ny, c = h
        s = c - nx * cx - ny * cy
        if s >= radius:
            continue
        if s <= -radius:
            return 0.0, 0.0, 0.0
        poly = clip_polygon(poly, h)
        if len(poly) < 3:
            return 0.0, 0.0, 0.0
    return disk_polygon_moments(poly, cell.center, radius)
