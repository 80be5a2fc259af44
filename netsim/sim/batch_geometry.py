"""The geometry of ``agent.core.cell`` and ``agent.core.region``, vectorised across robots, bit for
bit.

Every function here computes, for many robots at once, exactly what its per-robot model
computes for one: the same IEEE operations on the same operands in the same order, so the
results are *equal*, not merely close.  That is what lets the vectorised simulator
(``netsim.sim.batch``) reproduce the per-robot one to the last bit.  Three rules make it work:

* Elementwise ``+ - * /`` and ``sqrt`` are correctly rounded in NumPy as in Python, so an
  expression written with the same association gives the same double.
* Sums that the per-robot code accumulates in a loop are accumulated here in the same order:
  ``np.cumsum`` (``add.accumulate`` is sequential) along the loop axis, never ``np.sum``
  (pairwise).  Zeros stand for the terms a branch did not add; adding +0.0 to an accumulator
  that started at +0.0 changes nothing.
* ``math.hypot``, ``math.atan2``, ``math.cos`` and ``math.sin`` are not NumPy's (CPython has its
  own hypot; NumPy may use SIMD atan2), and Python's ``x ** 2`` is libm's ``pow``, which is not
  always ``x * x``; so those are evaluated by Python itself (:func:`exact_map`): a few hundred
  calls a step, about 0.1 us each.

Polygons are padded: ``xy`` of shape (2, width, rows), slot-major so that per-row values
broadcast along contiguous rows, and a vertex count per row; slots past the count are
ignored.  A row with fewer than 3 vertices is empty (count 0).  Disk radii are per row
(Alg. 1 re-entry shrinks the disk of a robot outside its region).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.core.cell import _COLLINEAR_TOL, _EMPTY_REL_AREA, clip_polygon
from agent.core.region import Trajectory
from agent.core.rows import cumulative_sum

FloatArray = np.ndarray
IntArray = np.ndarray
BoolArray = np.ndarray


def exact_map(fn: Callable[..., float], *arrays: np.ndarray) -> FloatArray:
    """``fn`` (of ``math``) elementwise: the very doubles the per-robot code gets."""
    shape = np.shape(arrays[0])
    flat = [np.asarray(a, dtype=float).ravel().tolist() for a in arrays]
    out = np.fromiter(map(fn, *flat), dtype=float, count=len(flat[0]))
    return out.reshape(shape)


def _square(v: float) -> float:
    return v**2


def py_square(x: FloatArray) -> FloatArray:
    """Python's ``x ** 2`` elementwise (libm ``pow``: not always equal to ``x * x``)."""
    return exact_map(_square, x)


def exact_map_where(
    fn: Callable[..., float], mask: BoolArray, *arrays: np.ndarray, fill: float = 0.0
) -> FloatArray:
    """:func:`exact_map` on the entries where ``mask`` holds, ``fill`` elsewhere."""
    out = np.full(np.shape(mask), fill)
    if mask.any():
        out[mask] = exact_map(fn, *(a[mask] for a in arrays))
    return out


# ------------------------------------------------------------------------------------------
# padded convex polygons and their clipping (agent.core.cell.clip_polygon)


@dataclass(slots=True)
class Polygons:
    """One convex polygon per row: vertices ``xy[:, :count[i], i]``."""

    xy: FloatArray  #: (2, width, rows): x and y of each slot
    count: IntArray  #: (rows,)

    def vertices(self, row: int) -> tuple[tuple[float, float], ...]:
        """Row ``row`` as the tuple of float pairs ``agent.core.cell`` uses."""
        c = int(self.count[row])
        return tuple(zip(self.xy[0, :c, row].tolist(), self.xy[1, :c, row].tolist(), strict=True))

    def widened(self, width: int) -> Polygons:
        """The same polygons in ``width`` >= the current width slots."""
        extra = width - self.xy.shape[1]
        if extra <= 0:
            return self
        return Polygons(np.pad(self.xy, ((0, 0), (0, extra), (0, 0))), self.count)


def _with_previous(a: FloatArray, count: IntArray) -> FloatArray:
    """(k, w, rows) -> each slot's predecessor within its row (slot count-1 before slot 0)."""
    out = np.empty_like(a)
    out[:, 1:] = a[:, :-1]
    out[:, 0] = a[:, np.maximum(count - 1, 0), np.arange(a.shape[2])]
    return out


def per_row(radius: float | FloatArray, rows: int) -> FloatArray:
    """A radius for every row (a scalar is shared)."""
    return np.broadcast_to(np.asarray(radius, dtype=float), (rows,)).copy()


def squares(cx: FloatArray, cy: FloatArray, radius: FloatArray) -> Polygons:
    """The disk-bounding squares ``agent.core.cell._cut_square`` starts from (CCW, lower left
    first)."""
    x = np.stack([cx - radius, cx + radius, cx + radius, cx - radius])
    y = np.stack([cy - radius, cy - radius, cy + radius, cy + radius])
    return Polygons(np.stack((x, y)), np.full(len(cx), 4, dtype=np.int64))


def _clip_ring(ring: FloatArray, h: FloatArray) -> tuple[FloatArray, IntArray]:
    """``agent.core.cell.clip_polygon`` of every row of ``ring`` by its half-plane ``h[:, i]``.

    ``ring`` (2, 1 + width, rows) holds each polygon's vertices in slots 1.. and a copy of its
    last vertex in slot 0, so that slot t - 1 is the predecessor of slot t; unused slots are
    NaN, for which every comparison is false (neither inside nor crossing).

    Sutherland–Hodgman: each vertex q (with its predecessor p) emits the crossing point of the
    edge p->q when the edge crosses the line, then q itself when q is inside, in vertex order.
    The emissions are counted per vertex, and a cumulative count gives each its output slot.
    """
    rows = ring.shape[2]
    dist = h[0] * ring[0] + h[1] * ring[1] - h[2]
    side = np.sign(dist)
    dp, dq = dist[:-1], dist[1:]
    cross = side[:-1] * side[1:] < 0.0  # strictly on opposite sides (exact: signs are ±1, 0)
    keep = side[1:] <= 0.0
    end = np.add.accumulate(np.add(keep, cross, dtype=np.intp), axis=0)
    count = end[-1]
    width = int(count.max()) if rows else 0
    at = end * rows + np.arange(rows)  # flat slot of each vertex's last emission
    out = np.full((2, (width + 1) * rows), np.nan)
    put = at[keep]
    out[0, put] = ring[0, 1:][keep]
    out[1, put] = ring[1, 1:][keep]
    if cross.any():
        put = (at - keep * rows)[cross]
        point = (dp * ring[:, 1:] - dq * ring[:, :-1]) * (1.0 / (dp - dq))
        out[0, put] = point[0][cross]
        out[1, put] = point[1][cross]
    out = out.reshape(2, width + 1, rows)
    out[:, 0] = out[:, count, np.arange(rows)]
    return out, count


def _to_ring(poly: Polygons) -> FloatArray:
    width, rows = poly.xy.shape[1], poly.xy.shape[2]
    ring = np.full((2, width + 1, rows), np.nan)
    valid = np.arange(width)[:, None] < poly.count
    ring[:, 1:][:, valid] = poly.xy[:, valid]
    ring[:, 0] = ring[:, poly.count, np.arange(rows)]
    return ring


def clip_sequence(poly: Polygons, halfplanes: FloatArray, cuts: BoolArray) -> Polygons:
    """Clip row i by ``halfplanes[i, s]`` for every slot s with ``cuts[i, s]``, in slot order;
    a row left with fewer than 3 vertices is empty (count 0) and clipped no further.

    The rows are sorted by how many cuts they take, so that the rows still being cut at the
    c-th cut are a prefix; the cuts of each row are packed to the left (row-major order keeps
    its slot order).  The loop then clips, at step c, exactly the rows with a c-th cut, and
    sets aside for good the rows that have none.  Unused vertex slots of the result are NaN.
    """
    nrows = cuts.shape[0]
    per_row = cuts.sum(axis=1)
    if nrows == 0 or per_row.max() == 0:
        return poly
    order = np.argsort(-per_row, kind="stable")
    per_row = per_row[order]
    rows, slots = np.nonzero(cuts[order])
    column = np.arange(len(rows)) - (np.cumsum(per_row) - per_row)[rows]
    depth = int(per_row[0])
    packed = np.zeros((depth, nrows, 3))
    packed[column, rows] = halfplanes[order[rows], slots]
    packed = np.ascontiguousarray(packed.transpose(0, 2, 1))  # (depth, 3, rows)
    active = np.searchsorted(-per_row, -np.arange(depth), side="right")  # rows with a c-th cut
    cuts_left = np.cumsum(active[::-1])[::-1]  # cuts from the c-th on, over all rows
    ring = _to_ring(Polygons(poly.xy[:, :, order], poly.count[order]))
    count = poly.count[order]
    # the result, in sorted row order: each row is written once, when its last cut is done
    out = np.full((2, ring.shape[1] + depth, nrows), np.nan)
    out_count = np.zeros(nrows, dtype=count.dtype)
    with np.errstate(divide="ignore", invalid="ignore"):
        for col in range(depth):
            a = int(active[col])
            if a < ring.shape[2]:
                _set_aside(out, out_count, ring[:, :, a:], count[a:], a)
                ring, count = ring[:, :, :a], count[:a]
            if cuts_left[col] * _TAIL_CUT_US < (depth - col) * _LOOP_STEP_US:
                # few cuts left: the per-robot clip_polygon, one by one, is cheaper
                ring, count = _clip_tail(ring, count, packed[col:, :, :a], per_row[:a] - col)
                break
            used = int(count.max()) + 1
            if used == 1:  # these rows are all empty already
                continue
            ring, count = _clip_ring(ring[:, :used], packed[col, :, :a])
            dead = count < 3
            if dead.any():
                ring[:, :, dead] = np.nan
                count[dead] = 0
    _set_aside(out, out_count, ring, count, 0)
    width = max(int(out_count.max()), 1)
    inverse = np.argsort(order)
    return Polygons(out[:, :width, inverse], out_count[inverse])


def _set_aside(
    out: FloatArray, out_count: IntArray, ring: FloatArray, count: IntArray, start: int
) -> None:
    """Rows ``start..`` of the result are these finished rings."""
    stop = start + ring.shape[2]
    width = ring.shape[1] - 1
    if width > out.shape[1]:
        raise AssertionError("a polygon outgrew its slots")  # not for a convex polygon
    out[:, :width, start:stop] = ring[:, 1:]
    out_count[start:stop] = count


#: rough costs [us] of one ``clip_polygon`` call and of one step of the vectorised loop: when
#: the cuts left, one by one, cost less than the loop steps left, the per-robot function
#: itself finishes them
_TAIL_CUT_US = 1.5
_LOOP_STEP_US = 35.0


def _clip_tail(
    ring: FloatArray, count: IntArray, packed: FloatArray, cuts_left: IntArray
) -> tuple[FloatArray, IntArray]:
    """The remaining cuts of the first rows, by the per-robot ``clip_polygon`` itself."""
    polygons = []
    for i, left in enumerate(cuts_left.tolist()):
        c = int(count[i])
        xs, ys = ring[0, 1 : c + 1, i].tolist(), ring[1, 1 : c + 1, i].tolist()
        poly = list(zip(xs, ys, strict=True))
        for h in packed[:left, :, i].tolist():
            if len(poly) < 3:
                break
            poly = clip_polygon(poly, tuple(h))
        polygons.append(poly if len(poly) >= 3 else [])
    width = max(len(p) for p in polygons)
    if width + 1 > ring.shape[1]:
        ring = np.concatenate(
            (ring, np.full((2, width + 1 - ring.shape[1], ring.shape[2]), np.nan)), axis=1
        )
    count = count.copy()
    for i, poly in enumerate(polygons):
        ring[:, :, i] = np.nan
        if poly:
            xy = np.array(poly).T
            ring[:, 1 : len(poly) + 1, i] = xy
            ring[:, 0, i] = xy[:, -1]
        count[i] = len(poly)
    return ring, count


def halfplane_offsets(halfplanes: FloatArray, cx: FloatArray, cy: FloatArray) -> FloatArray:
    """``s = c - nx cx - ny cy`` per (row, slot): the signed distance of the centre inside h."""
    return halfplanes[..., 2] - halfplanes[..., 0] * cx[:, None] - halfplanes[..., 1] * cy[:, None]


# ------------------------------------------------------------------------------------------
# exact moments of polygon ∩ disk (agent.core.cell._moments_rel)


def disk_moments(
    poly: Polygons, cx: FloatArray, cy: FloatArray, radius: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact (area, mx, my) of row i's polygon ∩ disk(c_i, radius), moments about c_i.

    Green's theorem edge by edge, as ``_moments_rel``: the part of an edge inside the disk
    gives a triangle with the centre, each part outside a circular sector.  The branches are
    evaluated for all edges at once and their terms accumulated in the per-robot order.
    """
    r2 = radius * radius
    r3 = r2 * radius / 3.0
    b = poly.xy - np.stack((cx, cy))[:, None, :]  # each edge a -> b, relative to the centre
    a = _with_previous(b, poly.count)
    ax, ay, bx, by = a[0], a[1], b[0], b[1]
    valid = np.arange(b.shape[1])[:, None] < poly.count
    aa = ax * ax + ay * ay
    bb = bx * bx + by * by
    inside = (aa <= r2) & (bb <= r2)
    d = b - a
    dx, dy = d[0], d[1]
    dd = dx * dx + dy * dy
    ad = ax * dx + ay * dy
    disc = ad * ad - dd * (aa - r2)
    cut = disc > 0.0
    sq = np.sqrt(np.where(cut, disc, 0.0))
    s1 = np.where(cut, (-ad - sq) / dd, 1.0)
    s2 = np.where(cut, (-ad + sq) / dd, 0.0)
    s1 = np.where(s1 < 0.0, 0.0, s1)
    s2 = np.where(s2 > 1.0, 1.0, s2)
    other = valid & ~inside & (dd != 0.0)
    missed = other & (s1 >= s2)  # edge entirely outside: one sector a -> b
    crossing = other & (s1 < s2)  # straight part [s1, s2], sectors before and after it
    inside &= valid
    u = a + s1 * d
    w = a + s2 * d
    ux, uy, wx, wy = u[0], u[1], w[0], w[1]

    # triangles: a -> b for edges inside, u -> w for crossing edges
    tri = inside | crossing
    cr = np.where(inside, ax * by - ay * bx, np.where(crossing, ux * wy - uy * wx, 0.0))
    mid = np.where(inside, a + b, u + w)
    area2 = cumulative_sum(cr)
    m3x = cumulative_sum(np.where(tri, cr * mid[0], 0.0))
    m3y = cumulative_sum(np.where(tri, cr * mid[1], 0.0))

    # sectors: first (a -> b, or a -> u) and second (w -> b) of every edge, interleaved
    ra = np.sqrt(aa)
    rb = np.sqrt(bb)
    first_u = crossing & (s1 > 0.0)
    second = crossing & (s2 < 1.0)
    first = missed | first_u
    ex = np.where(missed, bx, ux)  # end of the first sector
    ey = np.where(missed, by, uy)
    ang1 = exact_map_where(math.atan2, first, ax * ey - ay * ex, ax * ex + ay * ey)
    ang2 = exact_map_where(math.atan2, second, wx * by - wy * bx, wx * bx + wy * by)
    x1 = np.where(missed, by / rb - ay / ra, uy / radius - ay / ra)
    y1 = np.where(missed, ax / ra - bx / rb, ax / ra - ux / radius)
    x2 = by / rb - wy / radius
    y2 = wx / radius - bx / rb
    sect_a = cumulative_sum(_interleave(ang1, ang2))
    sect_x = cumulative_sum(_interleave(np.where(first, x1, 0.0), np.where(second, x2, 0.0)))
    sect_y = cumulative_sum(_interleave(np.where(first, y1, 0.0), np.where(second, y2, 0.0)))
    area = 0.5 * area2 + 0.5 * r2 * sect_a
    mx = m3x / 6.0 + r3 * sect_x
    my = m3y / 6.0 + r3 * sect_y
    return area, mx, my


def _interleave(a: FloatArray, b: FloatArray) -> FloatArray:
    """(w, rows) and (w, rows) -> (2w, rows): a0 b0 a1 b1 ... (the per-edge term order)."""
    return np.stack([a, b], axis=1).reshape(2 * a.shape[0], a.shape[1])


# ------------------------------------------------------------------------------------------
# cells: several kinds computed in one clipping loop


@dataclass(slots=True)
class Cells:
    """``agent.core.cell.Cell`` of every row: polygon ∩ disk(center, radius), exact
    area/centroid."""

    cx: FloatArray  #: disk centres
    cy: FloatArray
    radius: FloatArray
    poly: Polygons  #: the straight-edged part; count 0 for an empty cell
    area: FloatArray  #: 0 for an empty cell (or a sliver, below 1e-13 of the disk)
    centroid_x: FloatArray  #: NaN for an empty cell
    centroid_y: FloatArray
    moments_area: FloatArray  #: ``disk_polygon_moments`` area (no sliver rule), >= 0

    @property
    def empty(self) -> BoolArray:
        return self.poly.count == 0

    def rows(self, start: int, stop: int) -> Cells:
        """Rows start..stop-1."""
        sl = slice(start, stop)
        poly = Polygons(self.poly.xy[:, :, sl], self.poly.count[sl])
        return Cells(
            self.cx[sl],
            self.cy[sl],
            self.radius[sl],
            poly,
            self.area[sl],
            self.centroid_x[sl],
            self.centroid_y[sl],
            self.moments_area[sl],
        )


@dataclass(slots=True)
class CellJob:
    """Cells to compute: row i is disk(c_i, radius_i) ∩ ``start`` polygon i clipped, in slot
    order, by the half-planes of the slots with ``cuts[i]``; rows not ``alive`` are empty."""

    cx: FloatArray
    cy: FloatArray
    radius: FloatArray
    start: Polygons
    halfplanes: FloatArray  #: (rows, S, 3)
    cuts: BoolArray  #: (rows, S)
    alive: BoolArray


def cell_job(
    cx: FloatArray,
    cy: FloatArray,
    radius: float | FloatArray,
    halfplanes: FloatArray,
    active: BoolArray,
) -> CellJob:
    """``agent.core.cell.cell_of(center_i, radius_i, active half-planes of row i)``: the disk's
    square, clipped by the half-planes that cut the disk; one that misses it (or a radius
    <= 0) empties the cell (``_cut_square``)."""
    radius = per_row(radius, len(cx))
    s = halfplane_offsets(halfplanes, cx, cy)
    rr = radius[:, None]
    misses = (active & (s <= -rr)).any(axis=1)
    cuts = active & (s < rr) & (s > -rr)
    alive = ~misses & (radius > 0.0)
    return CellJob(cx, cy, radius, squares(cx, cy, radius), halfplanes, cuts, alive)


def voronoi_job(
    positions: FloatArray,
    neighbours: IntArray,
    valid: BoolArray,
    region: FloatArray,
    radius: float,
    margin: float = 0.0,
) -> CellJob:
    """``agent.core.cell.voronoi_cell(p_i, [p_j for j in neighbours[i]], region, radius, margin)``.

    ``neighbours`` (rows, K) indexes rows of ``positions``, in the order the per-robot call
    gets them; ``valid`` masks the padding.  ``region`` is one half-plane list (H, 3).  The
    region's half-planes follow ``_cut_square``'s rules; a neighbour's bisector always clips
    when it reaches the disk (``d < 2 (radius + margin)``).
    """
    cx, cy = positions[:, 0].copy(), positions[:, 1].copy()
    rows = len(cx)
    reach = 2.0 * (radius + margin)  # bisector (minus margin) reaches the disk iff d < reach
    hp = np.broadcast_to(region, (rows, *region.shape))
    job = cell_job(cx, cy, radius, hp, np.ones(hp.shape[:2], dtype=bool))
    dx = positions[neighbours, 0] - cx[:, None]
    dy = positions[neighbours, 1] - cy[:, None]
    d = exact_map_where(math.hypot, valid, dx, dy, fill=math.inf)
    use = valid & (d < reach) & (d != 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nx = dx / d
        ny = dy / d
    s = 0.5 * d - margin
    misses = (use & (s <= -job.radius[:, None])).any(axis=1)
    bisectors = np.stack([nx, ny, nx * cx[:, None] + ny * cy[:, None] + s], axis=2)
    return CellJob(
        cx,
        cy,
        job.radius,
        job.start,
        np.concatenate((hp, bisectors), axis=1),
        np.concatenate((job.cuts, use), axis=1),
        job.alive & ~misses,
    )


def run_cell_jobs(*jobs: CellJob) -> list[Cells]:
    """The cells of every job, all clipped in one loop (as many iterations as the most cut
    cell of any job has cuts), then ``agent.core.cell._make_cell`` for every row."""
    slots = max(j.cuts.shape[1] for j in jobs)
    width = max(j.start.xy.shape[1] for j in jobs)

    def pad(a: np.ndarray, axis1: int) -> np.ndarray:
        extra = [(0, 0)] * a.ndim
        extra[1] = (0, axis1 - a.shape[1])
        return np.pad(a, extra)

    cx = np.concatenate([j.cx for j in jobs])
    cy = np.concatenate([j.cy for j in jobs])
    radius = np.concatenate([j.radius for j in jobs])
    start = Polygons(
        np.concatenate([j.start.widened(width).xy for j in jobs], axis=2),
        np.concatenate([j.start.count for j in jobs]),
    )
    halfplanes = np.concatenate([pad(j.halfplanes, slots) for j in jobs])
    alive = np.concatenate([j.alive for j in jobs])
    cuts = np.concatenate([pad(j.cuts, slots) for j in jobs]) & alive[:, None]
    poly = clip_sequence(start, halfplanes, cuts)
    alive &= poly.count >= 3
    cells = make_cells(poly, alive, cx, cy, radius)
    bounds = np.cumsum([0] + [len(j.cx) for j in jobs])
    return [cells.rows(int(a), int(b)) for a, b in itertools.pairwise(bounds.tolist())]


def make_cells(
    poly: Polygons, alive: BoolArray, cx: FloatArray, cy: FloatArray, radius: FloatArray
) -> Cells:
    """``agent.core.cell._make_cell`` for every row: moments, the sliver rule, the centroid."""
    poly = Polygons(poly.xy, np.where(alive, poly.count, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        area, mx, my = disk_moments(poly, cx, cy, radius)
        moments_area = np.where(alive & (area > 0.0), area, 0.0)
        alive = alive & ~(area <= _EMPTY_REL_AREA * math.pi * radius * radius)
        gx = np.where(alive, cx + mx / area, np.nan)
        gy = np.where(alive, cy + my / area, np.nan)
    poly = Polygons(poly.xy, np.where(alive, poly.count, 0))
    return Cells(cx, cy, radius, poly, np.where(alive, area, 0.0), gx, gy, moments_area)


def cells_of(
    cx: FloatArray,
    cy: FloatArray,
    radius: float | FloatArray,
    halfplanes: FloatArray,
    active: BoolArray,
) -> Cells:
    """``agent.core.cell.cell_of(center_i, radius_i, active half-planes of row i)`` for every
    row."""
    return run_cell_jobs(cell_job(cx, cy, radius, halfplanes, active))[0]


def voronoi_cells(
    positions: FloatArray,
    neighbours: IntArray,
    valid: BoolArray,
    region: FloatArray,
    radius: float,
    margin: float = 0.0,
) -> Cells:
    """``agent.core.cell.voronoi_cell`` for every row (see :func:`voronoi_job`)."""
    return run_cell_jobs(voronoi_job(positions, neighbours, valid, region, radius, margin))[0]


def clipped_job(job: CellJob, halfplanes: FloatArray) -> CellJob:
    """The cells of ``job`` further clipped by one shared half-plane list, with the rules of
    ``agent.core.cell.clipped_moments``: its ``moments_area`` is what that returns for a cell of
    ``job`` that is not empty (the caller masks the empty ones)."""
    rows = len(job.cx)
    hp = np.broadcast_to(halfplanes, (rows, *halfplanes.shape))
    extra = cell_job(job.cx, job.cy, job.radius, hp, np.ones(hp.shape[:2], dtype=bool))
    return CellJob(
        job.cx,
        job.cy,
        job.radius,
        job.start,
        np.concatenate((job.halfplanes, hp), axis=1),
        np.concatenate((job.cuts, extra.cuts), axis=1),
        job.alive & extra.alive,
    )


def clipped_areas(cells: Cells, halfplanes: FloatArray) -> FloatArray:
    """``agent.core.cell.clipped_moments(cell_i, halfplanes)[0]`` for every row (one shared
    list)."""
    rows = len(cells.cx)
    hp = np.broadcast_to(halfplanes, (rows, *halfplanes.shape))
    job = cell_job(cells.cx, cells.cy, cells.radius, hp, np.ones(hp.shape[:2], dtype=bool))
    job.start = cells.poly
    job.alive &= ~cells.empty
    return run_cell_jobs(job)[0].moments_area


# ------------------------------------------------------------------------------------------
# convex polygons as points and half-planes (agent.core.cell.contains / closest_boundary_point)


def contains_rows(vx: FloatArray, vy: FloatArray, x: FloatArray, y: FloatArray) -> BoolArray:
    """``agent.core.cell.contains(vertices_i, (x_i, y_i))`` for polygons of >= 3 vertices (V
    slots)."""
    tol = 1e-12
    ax, ay = np.roll(vx, 1, axis=1), np.roll(vy, 1, axis=1)
    dx, dy = vx - ax, vy - ay
    cr = dx * (y[:, None] - ay) - dy * (x[:, None] - ax)
    out = (cr < 0.0) & (cr * cr > tol * tol * (dx * dx + dy * dy))
    return ~out.any(axis=1)


def closest_boundary_rows(
    vx: FloatArray, vy: FloatArray, x: FloatArray, y: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``agent.core.cell.closest_boundary_point(vertices_i, (x_i, y_i))``: point x, y and
    distance."""
    ax, ay = np.roll(vx, 1, axis=1), np.roll(vy, 1, axis=1)
    dx, dy = vx - ax, vy - ay
    ll = dx * dx + dy * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x[:, None] - ax) * dx + (y[:, None] - ay) * dy) / ll
    t = np.where(t < 0.0, 0.0, np.where(t > 1.0, 1.0, t))
    qx = np.where(ll > 0.0, ax + t * dx, ax)
    qy = np.where(ll > 0.0, ay + t * dy, ay)
    d2 = py_square(qx - x[:, None]) + py_square(qy - y[:, None])
    best = np.argmin(d2, axis=1)[:, None]  # the first smallest, as the strict < of the loop
    pick = lambda a: np.take_along_axis(a, best, axis=1)[:, 0]  # noqa: E731
    return pick(qx), pick(qy), np.sqrt(pick(d2))


# ------------------------------------------------------------------------------------------
# the region at many progress values (agent.core.region.Trajectory.geometry, estimate_motion)


@dataclass(slots=True)
class RegionBatch:
    """The region at one progress value per row: ``Trajectory.geometry(sigma_i)``."""

    x: FloatArray  #: (rows, V) vertices, CCW
    y: FloatArray
    halfplanes: FloatArray  #: (rows, V, 3): the edges polygon_halfplanes() emits, in slot order
    active: BoolArray  #: (rows, V): which slots it emitted (collinear/zero edges are not)

    def take(self, index: IntArray) -> RegionBatch:
        return RegionBatch(self.x[index], self.y[index], self.halfplanes[index], self.active[index])


def vertices_at(traj: Trajectory, sigma: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``Trajectory.vertices_at(sigma_i)`` for every row: x, y of shape (rows, V)."""
    rows = len(sigma)
    if len(traj.waypoints) == 1:
        v = traj.waypoints[0].vertices()
        return np.tile(v[:, 0], (rows, 1)), np.tile(v[:, 1], (rows, 1))
    final = traj.final
    sigma = np.where(sigma < 0.0, 0.0, sigma)  # min(max(sigma, 0.0), final), Python's order
    sigma = np.where(final < sigma, final, sigma)
    w = np.minimum(np.floor(sigma).astype(np.int64), max(len(traj.waypoints) - 2, 0))
    s = (sigma - w)[:, None]
    angles = np.array([p.angle for p in traj.waypoints], dtype=float)
    shapes = np.stack([np.asarray(p.shape, dtype=float) for p in traj.waypoints])
    centres = np.array([p.center for p in traj.waypoints], dtype=float)
    angle = (1.0 - s[:, 0]) * angles[w] + s[:, 0] * angles[w + 1]
    sx = (1.0 - s) * shapes[w, :, 0] + s * shapes[w + 1, :, 0]
    sy = (1.0 - s) * shapes[w, :, 1] + s * shapes[w + 1, :, 1]
    cx = (1.0 - s) * centres[w, 0:1] + s * centres[w + 1, 0:1]
    cy = (1.0 - s) * centres[w, 1:2] + s * centres[w + 1, 1:2]
    c = exact_map(math.cos, angle)[:, None]
    sn = exact_map(math.sin, angle)[:, None]
    return c * sx - sn * sy + cx, sn * sx + c * sy + cy


def polygon_halfplanes_rows(x: FloatArray, y: FloatArray) -> tuple[FloatArray, BoolArray]:
    """``agent.core.cell.polygon_halfplanes`` of every row, as (rows, V, 3) slots and an emit mask.

    Slot k holds edge k -> k+1.  The per-robot function skips zero-length edges and an edge
    collinear with the last one it emitted, then drops the last one if collinear with the
    first; the mask says which slots survive, in the same order.  Rows with neither kind of
    edge emit every slot but perhaps the last; the others replay the per-robot loop.
    """
    rows, nv = x.shape
    bx, by = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    dx, dy = bx - x, by - y
    length = exact_map(math.hypot, dx, dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        nx = dy / length
        ny = -dx / length
    hp = np.stack([nx, ny, nx * x + ny * y], axis=2)
    emit = np.ones((rows, nv), dtype=bool)
    if nv > 1:
        emit[:, -1] = ~_collinear(hp[:, 0], hp[:, -1], hp[:, 0, 2])
    awkward = (length == 0.0).any(axis=1)
    if nv > 1:
        awkward |= _collinear(hp[:, :-1], hp[:, 1:], hp[:, 1:, 2]).any(axis=1)
    for i in np.flatnonzero(awkward):
        emit[i] = _emitted_slots(hp[i], length[i])
    return hp, emit


def _emitted_slots(hp: FloatArray, length: FloatArray) -> BoolArray:
    """The per-robot loop of ``polygon_halfplanes`` on one polygon's edges (slot order)."""
    emit = np.zeros(len(hp), dtype=bool)
    emitted: list[int] = []
    for k in range(len(hp)):
        if length[k] == 0.0:
            continue
        if emitted and _collinear(hp[emitted[-1]], hp[k], hp[k, 2]):
            continue
        emit[k] = True
        emitted.append(k)
    if len(emitted) > 1 and _collinear(hp[emitted[0]], hp[emitted[-1]], hp[emitted[0], 2]):
        emit[emitted[-1]] = False
    return emit


def _collinear(a: FloatArray, b: FloatArray, c: FloatArray) -> BoolArray:
    """The collinearity test of ``polygon_halfplanes``: tolerance ``max(1, |c|)`` on offsets."""
    scale = np.where(np.abs(c) > 1.0, np.abs(c), 1.0)
    return (
        (np.abs(a[..., 0] - b[..., 0]) <= _COLLINEAR_TOL)
        & (np.abs(a[..., 1] - b[..., 1]) <= _COLLINEAR_TOL)
        & (np.abs(a[..., 2] - b[..., 2]) <= _COLLINEAR_TOL * scale)
    )


def region_batch(traj: Trajectory, sigma: FloatArray) -> RegionBatch:
    """``Trajectory.geometry(sigma_i)`` for every row."""
    x, y = vertices_at(traj, np.asarray(sigma, dtype=float))
    hp, emit = polygon_halfplanes_rows(x, y)
    return RegionBatch(x, y, hp, emit)


class RegionMemo:
    """``region_batch`` rows remembered by progress value across steps, as
    ``Trajectory.geometry`` remembers them for the per-robot step (a robot asks for its
    current estimate, and next step for the same one as its previous estimate)."""

    def __init__(self, traj: Trajectory, capacity: int = 8192) -> None:
        self.traj = traj
        self.capacity = capacity  #: at most this many rows; then it starts afresh
        self.slot: dict[float, int] = {}
        nv = len(traj.waypoints[0].shape)
        self.store = RegionBatch(
            np.zeros((0, nv)), np.zeros((0, nv)), np.zeros((0, nv, 3)), np.zeros((0, nv), bool)
        )

    def rows(self, sigma: FloatArray) -> RegionBatch:
        """``Trajectory.geometry(sigma_i)`` for every row."""
        keys = np.asarray(sigma, dtype=float).tolist()
        get = self.slot.get
        missing = sorted({k for k in keys if get(k) is None})
        if missing and len(self.slot) + len(missing) > self.capacity:
            self.slot.clear()  # full: start afresh
            missing = sorted(set(keys))
        if len(missing) > self.capacity:
            return region_batch(self.traj, np.asarray(sigma, dtype=float))
        if missing:
            self._add(missing)
        return self.store.take(np.array([self.slot[k] for k in keys], dtype=np.intp))

    def _add(self, sigmas: list[float]) -> None:
        new = region_batch(self.traj, np.array(sigmas))
        start = len(self.slot)
        store = self.store
        if start + len(sigmas) > len(store.x):  # grow by doubling
            size = min(max(2 * len(store.x), start + len(sigmas), 64), self.capacity)
            grown = RegionBatch(
                np.zeros((size, *store.x.shape[1:])),
                np.zeros((size, *store.y.shape[1:])),
                np.zeros((size, *store.halfplanes.shape[1:])),
                np.zeros((size, *store.active.shape[1:]), dtype=bool),
            )
            for field in ("x", "y", "halfplanes", "active"):
                getattr(grown, field)[:start] = getattr(store, field)[:start]
            self.store = store = grown
        at = slice(start, start + len(sigmas))
        store.x[at], store.y[at] = new.x, new.y
        store.halfplanes[at], store.active[at] = new.halfplanes, new.active
        self.slot.update(zip(sigmas, range(start, start + len(sigmas)), strict=True))


@dataclass(slots=True)
class Motions:
    """``agent.core.region.RigidMotion`` per row; rows without ``present`` have no motion (None)."""

    present: BoolArray
    angle: FloatArray
    pivot_x: FloatArray
    pivot_y: FloatArray
    shift_x: FloatArray
    shift_y: FloatArray

    @classmethod
    def none(cls, rows: int) -> Motions:
        z = np.zeros(rows)
        return cls(np.zeros(rows, dtype=bool), z, z, z, z, z)

    def apply(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``RigidMotion.apply`` where present, the point itself elsewhere."""
        c = exact_map(math.cos, self.angle)
        s = exact_map(math.sin, self.angle)
        dx = x - self.pivot_x
        dy = y - self.pivot_y
        mx = c * dx - s * dy + self.pivot_x + self.shift_x
        my = s * dx + c * dy + self.pivot_y + self.shift_y
        return np.where(self.present, mx, x), np.where(self.present, my, y)


def estimate_motions(before: RegionBatch, after: RegionBatch, present: BoolArray) -> Motions:
    """``agent.core.region.estimate_motion(before_i, after_i)`` where ``present``.

    The vertex means are the builtin ``sum`` (sequential, Python 3.11) divided by V.
    """
    m = before.x.shape[1]
    ax = cumulative_sum(before.x, axis=1) / m
    ay = cumulative_sum(before.y, axis=1) / m
    bx = cumulative_sum(after.x, axis=1) / m
    by = cumulative_sum(after.y, axis=1) / m
    u, v = before.x - ax[:, None], before.y - ay[:, None]
    s, t = after.x - bx[:, None], after.y - by[:, None]
    cross = cumulative_sum(u * t - v * s, axis=1)
    dot = cumulative_sum(u * s + v * t, axis=1)
    nonzero = (cross != 0.0) | (dot != 0.0)
    angle = exact_map_where(math.atan2, present & nonzero, cross, dot)
    return Motions(present, angle, ax, ay, bx - ax, by - ay)
