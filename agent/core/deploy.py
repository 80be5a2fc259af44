"""Alg. 1: one robot's dynamic distributed CVT step with feedforward."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TypeVar

from agent.core.cell import (
    Cell,
    HalfPlane,
    bisector_halfplane,
    cell_of,
    clip_polygon,
    closest_boundary_point,
    contains,
)
from agent.core.region import RigidMotion

Point = tuple[float, float]
T = TypeVar("T")

#: the safety distance of Sec. IV-A (0.005 r), as a fraction of r
SAFETY_FRACTION = 0.005

#: the golden angle [rad]: spreads the split directions of coincident pairs
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


@dataclass(frozen=True, slots=True)
class DeployResult:
    """What Alg. 1 returns for one robot, plus the cell it computed (for telemetry/metrics)."""

    target: Point  #: p_{i,k+1}, l.15
    n_i: float  #: distance to the nearest neighbour, l.2 (inf without neighbours)
    d_i: float  #: distance the robot travels this step (from where it really is), l.16
    e_i: float  #: effort to stay in the region, l.9 (0 when inside)
    cell: Cell  #: W_{i,k}, l.11
    anchor: Point  #: p_{i,k} after re-entry, l.8: the centre of the cell's disk


def within_r(
    position: Point, neighbours: Iterable[tuple[int, Point]], values: Iterable[T], r: float
) -> list[T]:
    """Alg. 1 l.1: the ``values`` (one per neighbour, in order) of the neighbours (id,
    position) within r of ``position``."""
    px, py = position
    r2 = r * r
    return [
        x
        for (_, q), x in zip(neighbours, values, strict=True)
        if (q[0] - px) ** 2 + (q[1] - py) ** 2 <= r2
    ]


def split_halfplane(robot: int, other: int, p: Point, margin: float) -> HalfPlane:
    """A Voronoi half-plane for two robots at exactly the same point ``p``.

    Their bisector does not exist, so they would compute the same cell, move to the same
    centroid and stay merged for ever.  Both split the plane through ``p`` along a direction
    both can derive from their two ids; the lower id takes one side, the higher the other.
    """
    lo, hi = min(robot, other), max(robot, other)
    phi = _GOLDEN_ANGLE * (lo * 7919 + hi)
    nx, ny = math.cos(phi), math.sin(phi)
    if robot == hi:
        nx, ny = -nx, -ny
    return (nx, ny, nx * p[0] + ny * p[1] - margin)


def toward_within_voronoi(
    position: Point, anchor: Point, voronoi: list[HalfPlane], r: float
) -> Point:
    """Where a robot with an empty cell goes: the point of its own Voronoi cell (shrunk by
    the safety distance) nearest its re-entry point ``anchor``, pulled back to at most r/2
    from where it is.

    An empty cell happens to a robot outside the region with neighbours between it and the
    region, or farther out than r/2.  Going straight to the re-entry point would send every
    such robot behind one vertex to that vertex; staying put would leave it outside for ever.
    Voronoi cells of distinct positions are disjoint, and the cell is convex and holds the
    robot, so the pulled-back point is still in it: robots doing this never meet.
    """
    px, py = position
    # the nearest point lies within 2 e of the robot (the robot itself is in its cell, e
    # away from the anchor), so a box larger than that changes nothing: the result does not
    # depend on the box's orientation
    e = math.hypot(anchor[0] - px, anchor[1] - py)
    half = 2.0 * e + r
    box: list[Point] = [
        (px - half, py - half),
        (px + half, py - half),
        (px + half, py + half),
        (px - half, py + half),
    ]
    shrink = SAFETY_FRACTION * r
    for nx, ny, c in voronoi:
        box = clip_polygon(box, (nx, ny, c - shrink))
        if len(box) < 3:
            return position
    qx, qy = anchor if contains(box, anchor) else closest_boundary_point(box, anchor)[0]
    reach = math.hypot(qx - px, qy - py)
    if reach > 0.5 * r:
        scale = 0.5 * r / reach
        qx, qy = px + (qx - px) * scale, py + (qy - py) * scale
    return (qx, qy)


def deploy_step(
    robot: int,
    position: Point,
    heard: Iterable[tuple[int, Point]],
    region: list[Point],
    region_halfplanes: list[HalfPlane],
    motion: RigidMotion | None,
    r: float,
    margin: float = 0.0,
    travel: Sequence[float] | None = None,
    gain: float = 1.0,
) -> DeployResult:
    """Alg. 1 for robot ``robot`` on the region estimate ``region`` (CCW convex vertices and
    their half-planes).

    ``heard`` holds (id, announced position) of the robots heard this step; only those
    within r count (l.1).  ``motion`` is the feedforward estimate A^_{k+1} (l.6); None is
    plain Lloyd.  ``margin`` shrinks the Voronoi half-planes (normalised length), as the
    shrunk cells of [19], for collision avoidance.

    Re-entry (l.7-10): a robot outside its region estimate is moved (virtually) to the
    closest boundary point, and its cell's disk is centred there (radius r/2 - e_i, see
    below).  Its Voronoi half-planes
    are still those of the robots' real positions: the closest boundary point is the same
    for every robot outside near a vertex, and a partition built on such coincident points
    sends them all to one centroid, a collision that never undoes itself.  The real
    positions are distinct, so their partition keeps the cells disjoint.

    ``travel`` (age-aware neighbours, :mod:`agent.core.hearing`): per heard robot, in the
    order of ``heard``, how far it may be from the position given for it (rho_j): its
    half-plane is shrunk by rho_j more (ref. [19]'s shrunk cells, grown by the uncertainty).
    None, or all zeros, is the paper's.  ``gain`` (age-aware neighbours): the share of the
    way to the centroid taken this step (l.15 takes all of it, gain 1: the paper's).
    """
    px, py = position
    heard = list(heard)
    entries: list[tuple[int, Point, float]] = (
        [(j, q, 0.0) for j, q in heard]
        if travel is None
        else [(j, q, rho) for (j, q), rho in zip(heard, travel, strict=True)]
    )
    neighbours = within_r(position, heard, entries, r)
    n_i = math.sqrt(
        min(((q[0] - px) ** 2 + (q[1] - py) ** 2 for _, q, _ in neighbours), default=math.inf)
    )  # l.2
    anchor = position
    e_i = 0.0
    if not contains(region, position):  # l.7-9
        anchor, e_i = closest_boundary_point(region, position)
    # The cell's disk is centred on the re-entry point, with radius r/2 - e_i (r/2 inside the
    # region, as in the paper).  Robots this one cannot hear are more than r from it, so
    # ||anchor_i - anchor_j|| > r - e_i - e_j: their disks cannot meet, and neither can the
    # cells, which a full r/2 disk around the re-entry point would allow.
    disk_radius = max(0.5 * r - e_i, 0.0)
    halfplanes = list(region_halfplanes)
    for j, q, rho in neighbours:
        shrink = margin + rho if rho else margin
        h = bisector_halfplane(position, q, shrink)
        halfplanes.append(h if h is not None else split_halfplane(robot, j, position, shrink))
    cell = cell_of(anchor, disk_radius, halfplanes)  # l.11-14
    if cell.centroid is not None:
        feedback = cell.centroid
        if gain != 1.0:
            feedback = (px + gain * (feedback[0] - px), py + gain * (feedback[1] - py))
    else:
        feedback = toward_within_voronoi(position, anchor, halfplanes[len(region_halfplanes) :], r)
    target = motion.apply(feedback) if motion is not None else feedback  # l.15
    d_i = math.hypot(target[0] - px, target[1] - py)  # l.16
    return DeployResult(target, n_i, d_i, e_i, cell, anchor)
