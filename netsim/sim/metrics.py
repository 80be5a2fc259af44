"""Per-step mission metrics, all against the TRUE region and TRUE robot positions.

Definitions (normalised units; distances reported divided by r):

* coverage by disks: area(Q ∩ union_i disk(p_i, r/2)) / area(Q).  Computed exactly: for equal
  radii the union splits along the Voronoi diagram, so it is the sum over robots of
  area(Q ∩ disk(p_i, r/2) ∩ Voronoi half-planes of the robots within r of p_i), each exact.
* coverage by cells: area(Q ∩ union_i W_i) / area(Q), where W_i is the cell robot i computed
  in Alg. 1 from ITS OWN region estimate.  Cells of robots that know each other are disjoint
  (each contains the other's bisector), which is always the case when the radio is symmetric,
  so the union is the sum of area(W_i ∩ Q), clipped to 1.  This one shows lag: a robot whose
  estimate trails the true region covers part of the wrong area.
* CVT residual: max_i ||p_i - C_i|| / r, with C_i the centroid of robot i's cell over the true
  region (same cell as the disk coverage).  Zero at a CVT.
* n_min: smallest distance between two robots; a collision is a pair closer than the safety
  distance (default 0.005 r, Sec. IV-A).
* connected: the r-disk graph of the live robots is connected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

from agent.core.cell import Cell, HalfPlane, clipped_moments, polygon_halfplanes, voronoi_cell
from agent.core.region import as_points, polygon_area


@dataclass(frozen=True, slots=True)
class TrueCoverage:
    ratio: float  #: coverage by disks
    residual: float  #: CVT residual / r


@dataclass(frozen=True, slots=True)
class PairStats:
    n_min: float  #: smallest pair distance (inf for a single robot)
    connected: bool
    collisions: int  #: pairs closer than the safety distance
    neighbours: list[np.ndarray]  #: per robot (row order), indices of the robots within r


def pair_stats(positions: np.ndarray, r: float, safety: float) -> PairStats:
    """Distances between the live robots (rows of ``positions``)."""
    m = len(positions)
    if m == 0:
        return PairStats(float("inf"), False, 0, [])
    diff = positions[:, None, :] - positions[None, :, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    np.fill_diagonal(dist, np.inf)
    adjacency = dist <= r
    n_components, _ = connected_components(csr_matrix(adjacency), directed=False)
    iu = np.triu_indices(m, 1)
    collisions = int(np.count_nonzero(dist[iu] < safety))
    neighbours = [np.flatnonzero(row) for row in adjacency]
    return PairStats(float(dist.min()), n_components == 1, collisions, neighbours)


def hop_counts(positions: np.ndarray, r: float) -> np.ndarray:
    """Hops between every pair of robots (rows of ``positions``) over the r-disk graph, the
    simulated radio; -1 where no path exists."""
    diff = positions[:, None, :] - positions[None, :, :]
    adjacency = np.hypot(diff[..., 0], diff[..., 1]) <= r
    hops = shortest_path(csr_matrix(adjacency), directed=False, unweighted=True)
    return np.where(np.isinf(hops), -1, hops).astype(int)


def true_coverage(
    positions: np.ndarray, neighbours: list[np.ndarray], region: np.ndarray, r: float
) -> TrueCoverage:
    """Coverage by disks of radius r/2 and the CVT residual, against the true region."""
    pts = as_points(positions)
    region_pts = as_points(region)
    halfplanes = polygon_halfplanes(region_pts)
    covered = 0.0
    residual = 0.0
    for i, p in enumerate(pts):
        cell = voronoi_cell(p, [pts[j] for j in neighbours[i]], halfplanes, 0.5 * r)
        covered += cell.area
        if cell.centroid is None:
            residual = float("inf")
        else:
            residual = max(
                residual, float(np.hypot(cell.centroid[0] - p[0], cell.centroid[1] - p[1]))
            )
    return TrueCoverage(min(1.0, covered / polygon_area(region)), residual / r)


def cell_coverage(
    cells: list[Cell], region_halfplanes: list[HalfPlane], region_area: float
) -> float:
    """Coverage by the robots' own cells W_i over the true region."""
    covered = sum(clipped_moments(c, region_halfplanes)[0] for c in cells)
    return min(1.0, covered / region_area)
