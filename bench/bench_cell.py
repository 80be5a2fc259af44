"""Benchmark of agent.core.cell.voronoi_cell (cell + exact moments, Alg. 1 l.11-14).

Repeatable (fixed seed): a 16-vertex polygon inscribed in an ellipse, n = 50 robots at a
near-CVT (Lloyd iterations from random points), each with its neighbours within
r = 3*sqrt(A/(n*pi)) and cell radius r/2.  Prints the median and p90 time per robot of

* ``voronoi_cell`` (this project), and
* a naive shapely version (region ∩ buffered disk ∩ one half-plane polygon per
  neighbour, then area and centroid),

plus how well the two agree; and the same on uniform random positions (pre-CVT),
where more cells are bounded by circular arcs.  No assertions on time.

Run: ``PYTHONPATH=. .venv/bin/python bench/bench_cell.py``
"""

from __future__ import annotations

import math
import platform
import statistics
import time

import numpy as np
from shapely.geometry import Point as SPoint
from shapely.geometry import Polygon

from agent.core.cell import Point, bisector_halfplane, contains, polygon_halfplanes, voronoi_cell

SEED = 12345
N_ROBOTS = 50
N_VERTICES = 16
SEMI_AXES = (1.6, 1.0)
LLOYD_ITERS = 80
ROUNDS = 7  # timing rounds over all robots
REPS = 100  # calls per (robot, round) sample for voronoi_cell
REPS_NAIVE = 5  # calls per (robot, round) sample for the shapely version


def ellipse_polygon(n: int, a: float, b: float) -> list[Point]:
    """Return a CCW n-gon inscribed in the ellipse x²/a² + y²/b² = 1."""
    return [
        (a * math.cos(2 * math.pi * k / n), b * math.sin(2 * math.pi * k / n)) for k in range(n)
    ]


def polygon_area(vertices: list[Point]) -> float:
    """Return the shoelace area of a CCW polygon."""
    n = len(vertices)
    return 0.5 * sum(
        vertices[k][0] * vertices[(k + 1) % n][1] - vertices[(k + 1) % n][0] * vertices[k][1]
        for k in range(n)
    )


def near_cvt(vertices: list[Point], n: int, rng: np.random.Generator) -> list[Point]:
    """Return n robot positions at a near-CVT of the polygon (plain Lloyd iterations)."""
    xs = [v[0] for v in vertices]
    ys = [v[1] for v in vertices]
    pts = random_inside(vertices, n, rng)
    region = polygon_halfplanes(vertices)
    big = 10.0 * (max(xs) - min(xs) + max(ys) - min(ys))  # disk covers the region
    for _ in range(LLOYD_ITERS):
        new = []
        for i, p in enumerate(pts):
            cell = voronoi_cell(p, pts[:i] + pts[i + 1 :], region, big)
            new.append(cell.centroid if cell.centroid is not None else p)
        pts = new
    return pts


def halfplane_polygon(h: tuple[float, float, float], size: float) -> Polygon:
    """Return the half-plane {n·q <= c} as a large square-ish polygon (naive version)."""
    nx, ny, c = h
    ox, oy = nx * c, ny * c  # foot of the origin on the line
    tx, ty = -ny, nx
    return Polygon(
        [
            (ox + size * tx, oy + size * ty),
            (ox - size * tx, oy - size * ty),
            (ox - size * tx - size * nx, oy - size * ty - size * ny),
            (ox + size * tx - size * nx, oy + size * ty - size * ny),
        ]
    )


def naive_cell(
    p: Point, neighbours: list[Point], region: Polygon, radius: float, size: float
) -> tuple[float, Point | None]:
    """Return (area, centroid) of the cell the naive shapely way."""
    w = region.intersection(SPoint(p).buffer(radius))
    for q in neighbours:
        h = bisector_halfplane(p, q)
        if h is not None:
            w = w.intersection(halfplane_polygon(h, size))
    if w.is_empty or w.area == 0.0:
        return 0.0, None
    c = w.centroid
    return w.area, (c.x, c.y)


def time_per_call(fn, reps: int) -> float:
    """Return the mean wall time of fn() over reps calls, in µs."""
    t0 = time.perf_counter_ns()
    for _ in range(reps):
        fn()
    return (time.perf_counter_ns() - t0) / reps / 1000.0


def summary(samples: list[float]) -> str:
    """Return 'median / p90' of samples as text."""
    q = statistics.quantiles(samples, n=10)
    return f"median {statistics.median(samples):7.1f} µs   p90 {q[8]:7.1f} µs"


def random_inside(vertices: list[Point], n: int, rng: np.random.Generator) -> list[Point]:
    """Return n uniform random points inside the polygon (rejection sampling)."""
    xs = [v[0] for v in vertices]
    ys = [v[1] for v in vertices]
    pts: list[Point] = []
    while len(pts) < n:
        p = (float(rng.uniform(min(xs), max(xs))), float(rng.uniform(min(ys), max(ys))))
        if contains(vertices, p):
            pts.append(p)
    return pts


def run_case(
    label: str, robots: list[Point], vertices: list[Point], r: float
) -> tuple[float, float]:
    """Time both versions on one robot configuration, print its figures.

    Returns the medians (ours, naive) in µs.
    """
    radius = r / 2.0
    region_hs = polygon_halfplanes(vertices)
    region_poly = Polygon(vertices)
    size = 10.0 * (2 * SEMI_AXES[0] + 2 * SEMI_AXES[1])
    neighbours = [
        [q for j, q in enumerate(robots) if j != i and math.dist(p, q) <= r]
        for i, p in enumerate(robots)
    ]
    counts = [len(nb) for nb in neighbours]

    # Agreement with shapely; its disk is a 64-gon (default buffer), so cells bounded by
    # arcs differ by up to ~0.2% in area.
    cells = [
        voronoi_cell(p, nb, region_hs, radius) for p, nb in zip(robots, neighbours, strict=True)
    ]
    naive = [
        naive_cell(p, nb, region_poly, radius, size)
        for p, nb in zip(robots, neighbours, strict=True)
    ]
    rel_area = max(abs(c.area - a) / c.area for c, (a, _) in zip(cells, naive, strict=True))
    d_centroid = max(
        math.dist(c.centroid, g)
        for c, (_, g) in zip(cells, naive, strict=True)
        if c.centroid is not None and g is not None
    )
    # Cells whose boundary has a circular arc (exact area below the straight part's).
    arcs = sum(1 for c in cells if c.area < polygon_area(list(c.vertices)) * (1.0 - 1e-12))

    ours: list[float] = []
    theirs: list[float] = []
    for _ in range(ROUNDS):
        for p, nb in zip(robots, neighbours, strict=True):
            ours.append(
                time_per_call(lambda p=p, nb=nb: voronoi_cell(p, nb, region_hs, radius), REPS)
            )
        for p, nb in zip(robots, neighbours, strict=True):
            theirs.append(
                time_per_call(
                    lambda p=p, nb=nb: naive_cell(p, nb, region_poly, radius, size), REPS_NAIVE
                )
            )
    print(
        f"--- {label}\n"
        f"neighbours within r: min {min(counts)}, median {statistics.median(counts)}, "
        f"max {max(counts)}; cells with a circular arc: {arcs}/{len(robots)}\n"
        f"agreement with shapely (64-gon disk): max rel. area diff {rel_area:.2e}, "
        f"max centroid diff {d_centroid:.2e}\n"
        f"samples: {ROUNDS} rounds x {len(robots)} robots (each the mean of a batch)\n"
        f"voronoi_cell (agent.core.cell): {summary(ours)}\n"
        f"naive shapely            : {summary(theirs)}\n"
        f"speed-up (medians)       : {statistics.median(theirs) / statistics.median(ours):.0f}x"
    )
    return statistics.median(ours), statistics.median(theirs)


def main() -> None:
    """Build the cases, time both versions and print the figures."""
    rng = np.random.default_rng(SEED)
    vertices = ellipse_polygon(N_VERTICES, *SEMI_AXES)
    area = polygon_area(vertices)
    r = 3.0 * math.sqrt(area / (N_ROBOTS * math.pi))
    print(
        f"python {platform.python_version()} on {platform.machine()}; seed {SEED}\n"
        f"region: {N_VERTICES}-gon in ellipse {SEMI_AXES}, area {area:.4f}; "
        f"n = {N_ROBOTS}, r = 3*sqrt(A/(n*pi)) = {r:.4f}, cell radius r/2 = {r / 2:.4f}"
    )
    run_case("near-CVT (Lloyd from random)", near_cvt(vertices, N_ROBOTS, rng), vertices, r)
    run_case("uniform random (pre-CVT)", random_inside(vertices, N_ROBOTS, rng), vertices, r)


if __name__ == "__main__":
    main()
