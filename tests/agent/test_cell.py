"""Tests of agent.core.cell: exact answers, degenerate cases, and properties against shapely."""

from __future__ import annotations

import math

import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import MultiPoint, Polygon
from shapely.geometry import Point as SPoint
from shapely.geometry.polygon import orient

from agent.core.cell import (
    Cell,
    bisector_halfplane,
    cell_of,
    clip_polygon,
    clipped_moments,
    closest_boundary_point,
    contains,
    disk_polygon_moments,
    polygon_halfplanes,
    voronoi_cell,
)

UNIT_SQUARE = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
SQUARE2 = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]  # 2x2, centred at 0

QUAD_SEGS = 256  # shapely's circle: 4 * 256 chords
# Relative area deficit of a regular N-gon inscribed in a circle: ~ (2π/N)² / 6.
BUFFER_REL_ERR = (2.0 * math.pi / (4 * QUAD_SEGS)) ** 2 / 6.0

PROPS = settings(
    max_examples=120,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)


def approx_pt(p, q, tol=1e-12):
    assert p is not None and q is not None
    assert math.hypot(p[0] - q[0], p[1] - q[1]) <= tol, (p, q)


def shoelace(vertices):
    """(area, cx, cy) of a simple CCW polygon."""
    a = mx = my = 0.0
    n = len(vertices)
    for k in range(n):
        x0, y0 = vertices[k]
        x1, y1 = vertices[(k + 1) % n]
        cr = x0 * y1 - x1 * y0
        a += cr
        mx += cr * (x0 + x1)
        my += cr * (y0 + y1)
    a *= 0.5
    return a, mx / (6 * a), my / (6 * a)


def disk(center, radius):
    return SPoint(center).buffer(radius, quad_segs=QUAD_SEGS)


def shape_of(cell: Cell):
    """The cell as a shapely geometry (its circle approximated by the buffer)."""
    if not cell.vertices:
        return Polygon()
    return Polygon(cell.vertices).intersection(disk(cell.center, cell.radius))


# ---------------------------------------------------------------------------
# Exact answers


def test_polygon_halfplanes_unit_square():
    hs = polygon_halfplanes(UNIT_SQUARE)
    expected = {(0.0, -1.0, 0.0), (1.0, 0.0, 1.0), (0.0, 1.0, 1.0), (-1.0, 0.0, 0.0)}
    assert len(hs) == 4
    for h in hs:
        assert any(all(abs(a - b) < 1e-15 for a, b in zip(h, e, strict=True)) for e in expected)


def test_polygon_halfplanes_collinear_and_repeated_vertices():
    # 4 vertices per side, plus a repeated vertex: still 4 half-planes.
    pts = []
    for k in range(4):
        pts.append((k / 4, 0.0))
    for k in range(4):
        pts.append((1.0, k / 4))
    pts.append((1.0, 1.0))  # repeated below
    for k in range(4):
        pts.append((1.0 - k / 4, 1.0))
    for k in range(4):
        pts.append((0.0, 1.0 - k / 4))
    hs = polygon_halfplanes(pts)
    assert len(hs) == 4
    assert sorted(round(c, 12) for _, _, c in hs) == [0.0, 0.0, 1.0, 1.0]


def test_unit_square_cell_big_radius_no_neighbours():
    cell = voronoi_cell((0.5, 0.5), [], polygon_halfplanes(UNIT_SQUARE), radius=10.0)
    assert cell.area == pytest.approx(1.0, abs=1e-12)
    approx_pt(cell.centroid, (0.5, 0.5))
    assert shoelace(cell.vertices)[0] == pytest.approx(1.0, abs=1e-12)


def test_unit_square_cell_off_centre_robot():
    # The robot position does not matter when the disk covers the region.
    cell = voronoi_cell((0.1, 0.8), [], polygon_halfplanes(UNIT_SQUARE), radius=5.0)
    assert cell.area == pytest.approx(1.0, abs=1e-12)
    approx_pt(cell.centroid, (0.5, 0.5))


def test_clip_square_by_vertical_line_exact_vertices():
    out = clip_polygon(UNIT_SQUARE, (1.0, 0.0, 0.3))
    assert out == [(0.0, 0.0), (0.3, 0.0), (0.3, 1.0), (0.0, 1.0)]
    out = clip_polygon(UNIT_SQUARE, (-1.0, 0.0, -0.3))  # x >= 0.3
    assert out == [(0.3, 0.0), (1.0, 0.0), (1.0, 1.0), (0.3, 1.0)]


def test_clip_keeps_on_line_vertices_once():
    # The diagonal y <= x passes through two vertices: a triangle, no duplicates.
    s = 1.0 / math.sqrt(2.0)
    out = clip_polygon(UNIT_SQUARE, (-s, s, 0.0))
    assert out == [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]


def test_clip_all_in_all_out():
    assert clip_polygon(UNIT_SQUARE, (1.0, 0.0, 2.0)) == UNIT_SQUARE
    assert clip_polygon(UNIT_SQUARE, (1.0, 0.0, -0.5)) == []
    assert clip_polygon([], (1.0, 0.0, 0.0)) == []
    # Touching at one edge only: degenerate (2 vertices, no area).
    assert len(clip_polygon(UNIT_SQUARE, (1.0, 0.0, 0.0))) == 2


def test_disk_in_square_radius_1_is_pi():
    a, mx, my = disk_polygon_moments(SQUARE2, (0.0, 0.0), 1.0)
    assert a == pytest.approx(math.pi, rel=1e-14)
    assert abs(mx) < 1e-14 and abs(my) < 1e-14


def test_disk_circumscribing_square_is_square():
    a, mx, my = disk_polygon_moments(SQUARE2, (0.0, 0.0), math.sqrt(2.0))
    assert a == pytest.approx(4.0, rel=1e-14)
    assert abs(mx) < 1e-14 and abs(my) < 1e-14
    # Larger still: polygon fully inside the disk.
    a, _, _ = disk_polygon_moments(SQUARE2, (0.3, -0.2), 5.0)
    assert a == pytest.approx(4.0, rel=1e-14)


def test_disk_radius_1_2_in_square_closed_form():
    # Disk of radius R, 1 < R < sqrt(2), centred in the 2x2 square: the disk minus
    # 4 disjoint circular segments cut by chords at distance 1 from the centre,
    # each of area R² acos(1/R) - sqrt(R² - 1).
    r = 1.2
    expected = math.pi * r * r - 4.0 * (r * r * math.acos(1.0 / r) - math.sqrt(r * r - 1.0))
    a, mx, my = disk_polygon_moments(SQUARE2, (0.0, 0.0), r)
    assert a == pytest.approx(expected, rel=1e-14)
    assert abs(mx) < 1e-14 and abs(my) < 1e-14


def test_translated_disk_moments_are_about_origin():
    sq = [(x + 10.0, y - 3.0) for x, y in SQUARE2]
    a, mx, my = disk_polygon_moments(sq, (10.0, -3.0), 1.2)
    assert mx / a == pytest.approx(10.0, rel=1e-13)
    assert my / a == pytest.approx(-3.0, rel=1e-13)


@pytest.mark.parametrize("r", [0.1, 0.5, 0.9])
def test_half_disk_outside_an_edge(r):
    # Disk centred on the right edge x=1 of the 2x2 square: half of it inside.
    a, mx, my = disk_polygon_moments(SQUARE2, (1.0, 0.0), r)
    assert a == pytest.approx(math.pi * r * r / 2.0, rel=1e-13)
    assert mx / a == pytest.approx(1.0 - 4.0 * r / (3.0 * math.pi), rel=1e-13)
    assert abs(my / a) < 1e-13
    # Same through cell_of, on the top edge.
    cell = cell_of((0.0, 1.0), r, polygon_halfplanes(SQUARE2))
    assert cell.area == pytest.approx(math.pi * r * r / 2.0, rel=1e-13)
    approx_pt(cell.centroid, (0.0, 1.0 - 4.0 * r / (3.0 * math.pi)), 1e-13)


def test_quarter_disk_in_corner():
    r = 0.5
    a, mx, my = disk_polygon_moments(UNIT_SQUARE, (0.0, 0.0), r)
    assert a == pytest.approx(math.pi * r * r / 4.0, rel=1e-13)
    off = 4.0 * r / (3.0 * math.pi)
    approx_pt((mx / a, my / a), (off, off), 1e-13)


def test_two_robots_voronoi_on_square_equal_halves():
    region = polygon_halfplanes(UNIT_SQUARE)
    p1, p2 = (0.25, 0.5), (0.75, 0.5)
    c1 = voronoi_cell(p1, [p2], region, radius=10.0)
    c2 = voronoi_cell(p2, [p1], region, radius=10.0)
    assert c1.area == pytest.approx(0.5, abs=1e-12)
    assert c2.area == pytest.approx(0.5, abs=1e-12)
    approx_pt(c1.centroid, (0.25, 0.5))
    approx_pt(c2.centroid, (0.75, 0.5))


def test_two_robots_off_axis_equal_halves():
    # Symmetric about the centre: bisector is the diagonal through (0.5, 0.5).
    region = polygon_halfplanes(UNIT_SQUARE)
    p1, p2 = (0.3, 0.2), (0.7, 0.8)
    c1 = voronoi_cell(p1, [p2], region, radius=3.0)
    c2 = voronoi_cell(p2, [p1], region, radius=3.0)
    assert c1.area == pytest.approx(0.5, abs=1e-12)
    assert c2.area == pytest.approx(0.5, abs=1e-12)
    approx_pt((c1.centroid[0] + c2.centroid[0], c1.centroid[1] + c2.centroid[1]), (1.0, 1.0))


def test_bisector_margin_shrinks_cells():
    region = polygon_halfplanes(UNIT_SQUARE)
    p1, p2 = (0.25, 0.5), (0.75, 0.5)
    c1 = voronoi_cell(p1, [p2], region, radius=10.0, margin=0.1)
    c2 = voronoi_cell(p2, [p1], region, radius=10.0, margin=0.1)
    assert c1.area == pytest.approx(0.4, abs=1e-12)
    assert c2.area == pytest.approx(0.4, abs=1e-12)
    approx_pt(c1.centroid, (0.2, 0.5))
    approx_pt(c2.centroid, (0.8, 0.5))
    h = bisector_halfplane(p1, p2, margin=0.1)
    assert h is not None
    assert h == pytest.approx((1.0, 0.0, 0.4), abs=1e-15)


def test_bisector_halfplane_basic_and_same_point():
    h = bisector_halfplane((0.0, 0.0), (2.0, 0.0))
    assert h == pytest.approx((1.0, 0.0, 1.0))
    h = bisector_halfplane((1.0, 1.0), (1.0, 3.0))
    assert h == pytest.approx((0.0, 1.0, 2.0))
    assert bisector_halfplane((0.3, 0.4), (0.3, 0.4)) is None


def test_clipped_moments_against_extra_halfplanes():
    cell = voronoi_cell((0.5, 0.5), [], polygon_halfplanes(UNIT_SQUARE), radius=10.0)
    a, mx, my = clipped_moments(cell, [(1.0, 0.0, 0.5)])
    assert a == pytest.approx(0.5, abs=1e-12)
    approx_pt((mx / a, my / a), (0.25, 0.5))
    # No extra half-planes: the cell's own moments.
    a, mx, my = clipped_moments(cell, [])
    assert a == pytest.approx(cell.area, rel=1e-14)
    approx_pt((mx / a, my / a), cell.centroid)
    # Disjoint extra half-plane.
    assert clipped_moments(cell, [(1.0, 0.0, -20.0)]) == (0.0, 0.0, 0.0)
    # Empty cell.
    empty = cell_of((0.0, 0.0), 1.0, [(1.0, 0.0, -5.0)])
    assert clipped_moments(empty, []) == (0.0, 0.0, 0.0)


def test_clipped_moments_true_region_vs_disk_cell():
    # Disk-only cell (estimate is everything) measured against the true region.
    cell = cell_of((1.0, 0.0), 0.5, [])
    a, mx, _ = clipped_moments(cell, polygon_halfplanes(SQUARE2))
    assert a == pytest.approx(math.pi * 0.25 / 2.0, rel=1e-13)
    assert mx / a == pytest.approx(1.0 - 2.0 / (3.0 * math.pi), rel=1e-13)


# ---------------------------------------------------------------------------
# Degenerate cases


def test_neighbour_at_same_position_is_skipped():
    region = polygon_halfplanes(UNIT_SQUARE)
    p = (0.4, 0.6)
    others = [(0.8, 0.6), (0.4, 0.1)]
    with_dup = voronoi_cell(p, [*others, p], region, radius=0.5)
    without = voronoi_cell(p, others, region, radius=0.5)
    assert with_dup == without
    assert with_dup.area > 0.0


def test_empty_intersection():
    region = polygon_halfplanes(UNIT_SQUARE)
    # Disk far away from the region.
    cell = voronoi_cell((5.0, 5.0), [], region, radius=0.5)
    assert cell.area == 0.0 and cell.centroid is None and cell.vertices == ()
    assert cell.center == (5.0, 5.0) and cell.radius == 0.5
    # Disk tangent to the region from outside: a single point, empty.
    cell = cell_of((1.5, 0.5), 0.5, region)
    assert cell.area == 0.0 and cell.centroid is None
    # Two half-planes whose intersection misses the disk although each cuts it.
    cell = cell_of((0.0, 0.0), 1.0, [(1.0, 0.0, -0.5), (-1.0, 0.0, -0.5)])
    assert cell.area == 0.0 and cell.centroid is None
    # Zero radius.
    cell = cell_of((0.5, 0.5), 0.0, region)
    assert cell.area == 0.0 and cell.centroid is None
    assert disk_polygon_moments(UNIT_SQUARE, (0.5, 0.5), 0.0) == (0.0, 0.0, 0.0)
    assert disk_polygon_moments(UNIT_SQUARE, (5.0, 5.0), 1.0) == (0.0, 0.0, 0.0)
    assert disk_polygon_moments([(0.0, 0.0), (1.0, 0.0)], (0.0, 0.0), 1.0) == (0.0, 0.0, 0.0)


def test_huge_margin_empties_cell():
    region = polygon_halfplanes(UNIT_SQUARE)
    cell = voronoi_cell((0.45, 0.5), [(0.55, 0.5)], region, radius=0.2, margin=0.5)
    assert cell.area == 0.0 and cell.centroid is None


def test_polygon_fully_inside_disk():
    tri = [(0.0, 0.0), (1.0, 0.0), (0.2, 0.7)]
    a_exp, cx_exp, cy_exp = shoelace(tri)
    cell = cell_of((0.4, 0.3), 3.0, polygon_halfplanes(tri))
    assert cell.area == pytest.approx(a_exp, rel=1e-13)
    approx_pt(cell.centroid, (cx_exp, cy_exp), 1e-13)
    assert shoelace(cell.vertices)[0] == pytest.approx(a_exp, rel=1e-12)


def test_disk_fully_inside_polygon_skips_all_halfplanes():
    cell = cell_of((0.5, 0.5), 0.2, polygon_halfplanes(UNIT_SQUARE))
    assert cell.area == pytest.approx(math.pi * 0.04, rel=1e-14)
    approx_pt(cell.centroid, (0.5, 0.5), 1e-14)
    # No half-plane cuts the disk: the straight part is the bounding square.
    assert cell.vertices == ((0.3, 0.3), (0.7, 0.3), (0.7, 0.7), (0.3, 0.7))


def test_far_neighbours_are_irrelevant():
    region = polygon_halfplanes(UNIT_SQUARE)
    p = (0.5, 0.5)
    base = voronoi_cell(p, [], region, radius=0.2)
    far = voronoi_cell(p, [(0.9, 0.5), (0.5, 0.05), (2.0, 2.0)], region, radius=0.2)
    assert far == base


def test_contains_with_collinear_vertices_and_tolerance():
    pts = [(0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 0.5), (1.0, 1.0), (1.0, 1.0), (0.0, 1.0)]
    assert contains(pts, (0.5, 0.5))
    assert contains(pts, (0.5, 0.0))  # on the boundary
    assert contains(pts, (1.0, 1.0))  # vertex
    assert not contains(pts, (1.0 + 1e-6, 0.5))
    assert contains(pts, (1.0 + 1e-6, 0.5), tol=1e-5)
    assert not contains(pts, (-0.1, -0.1))
    assert not contains([], (0.0, 0.0))


def test_closest_boundary_point():
    q, d = closest_boundary_point(UNIT_SQUARE, (1.5, 0.5))
    approx_pt(q, (1.0, 0.5))
    assert d == pytest.approx(0.5)
    q, d = closest_boundary_point(UNIT_SQUARE, (2.0, 2.0))
    approx_pt(q, (1.0, 1.0))
    assert d == pytest.approx(math.sqrt(2.0))
    q, d = closest_boundary_point(UNIT_SQUARE, (0.5, 0.1))  # inside
    approx_pt(q, (0.5, 0.0))
    assert d == pytest.approx(0.1)
    # Collinear and repeated vertices.
    pts = [(0.0, 0.0), (0.5, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    q, d = closest_boundary_point(pts, (0.7, -0.3))
    approx_pt(q, (0.7, 0.0))
    assert d == pytest.approx(0.3)
    with pytest.raises(ValueError):
        closest_boundary_point([], (0.0, 0.0))


# ---------------------------------------------------------------------------
# Properties (hypothesis), cross-checked with shapely

# On a 1e-3 grid: hull vertices are then well conditioned (edges >= 1e-3 long, no nearly
# collinear triples), so rotated/translated copies stay convex in floating point.
coord = st.integers(-1000, 1000).map(lambda k: k / 1000.0)
points = st.tuples(coord, coord)


@st.composite
def convex_polygons(draw):
    """A CCW convex polygon (list of vertices) from the hull of random points."""
    pts = draw(st.lists(points, min_size=3, max_size=12))
    hull = MultiPoint(pts).convex_hull
    assume(hull.geom_type == "Polygon" and hull.area > 0.05)
    hull = orient(hull.simplify(0.0), 1.0)
    assume(hull.area > 0.05)
    return list(hull.exterior.coords)[:-1], hull


@PROPS
@given(
    convex_polygons(),
    st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)),
    st.floats(0.05, 2.0),
)
def test_disk_polygon_moments_match_shapely(poly, center, radius):
    verts, shp = poly
    a, mx, my = disk_polygon_moments(verts, center, radius)
    ref = shp.intersection(disk(center, radius))
    tol_a = 2.0 * BUFFER_REL_ERR * math.pi * radius**2 + 1e-12
    assert a == pytest.approx(ref.area, abs=tol_a)
    if ref.area > 0.0:
        # First moments about the centre: the buffer only misses chord segments.
        rx = (ref.centroid.x - center[0]) * ref.area
        ry = (ref.centroid.y - center[1]) * ref.area
        tol_m = 2.0 * BUFFER_REL_ERR * math.pi * radius**3 + 1e-12
        assert mx - center[0] * a == pytest.approx(rx, abs=tol_m)
        assert my - center[1] * a == pytest.approx(ry, abs=tol_m)
    # Through cell_of: same exact numbers (up to round-off).
    cell = cell_of(center, radius, polygon_halfplanes(verts))
    assert cell.area == pytest.approx(a, abs=1e-12)
    if cell.centroid is not None:
        # In cell-relative terms the two paths differ only by round-off.
        assert cell.centroid[0] * cell.area == pytest.approx(mx, abs=1e-10)
        assert cell.centroid[1] * cell.area == pytest.approx(my, abs=1e-10)


@st.composite
def robot_sets(draw):
    verts, shp = draw(convex_polygons())
    cands = draw(st.lists(points, min_size=2, max_size=14))
    robots: list[tuple[float, float]] = []
    for p in cands:
        # Inside, and well separated (coincident robots are a separate, documented case).
        if contains(verts, p) and all(math.dist(p, q) >= 1e-3 for q in robots):
            robots.append(p)
    assume(len(robots) >= 2)
    radius = draw(st.one_of(st.floats(0.1, 1.5), st.just(5.0)))
    margin = draw(st.sampled_from([0.0, 0.0, 0.01]))
    return verts, shp, robots, radius, margin


def all_cells(verts, robots, radius, margin=0.0):
    region = polygon_halfplanes(verts)
    r = 2.0 * radius  # communication radius: neighbours within r (Alg. 1 l.1)
    cells = []
    for i, p in enumerate(robots):
        nb = [q for j, q in enumerate(robots) if j != i and math.dist(p, q) <= r]
        cells.append(voronoi_cell(p, nb, region, radius, margin))
    return cells


@PROPS
@given(robot_sets())
def test_cells_partition_without_overlap(case):
    verts, shp, robots, radius, margin = case
    cells = all_cells(verts, robots, radius, margin)
    shapes = [shape_of(c) for c in cells]
    region_hs = polygon_halfplanes(verts)
    # Our exact areas agree with shapely's approximations.
    for c, s in zip(cells, shapes, strict=True):
        assert c.area == pytest.approx(
            s.area, abs=2.0 * BUFFER_REL_ERR * math.pi * radius**2 + 1e-12
        )
    # Non-overlap: sum of areas == area of the union.
    # Snap-rounded overlay: GEOS' floating overlay of cells sharing (nearly) coincident
    # edges is not robust and can return a union area that is plainly wrong.
    union = shapely.union_all(shapes, grid_size=1e-9)
    assert sum(s.area for s in shapes) == pytest.approx(union.area, abs=1e-7)
    # Exact version: cell_i lies on p_i's side of every bisector (p_j vs p_i empty).
    for i, c in enumerate(cells):
        for j, q in enumerate(robots):
            if j != i:
                h = bisector_halfplane(q, robots[i])
                assert h is not None
                a, _, _ = clipped_moments(c, [h])
                assert a <= 1e-12
    for c, s in zip(cells, shapes, strict=True):
        # Inside region ∩ disk.  (A slightly grown region: GEOS overlays of polygons with
        # nearly coincident edges can be wrong, e.g. returning the whole cell.)
        assert s.difference(shp.buffer(1e-9)).area <= 1e-12
        # Vertices inside the disk are in the region (those outside need not be: the
        # half-planes that miss the disk are skipped).
        for v in c.vertices:
            if math.dist(v, c.center) <= c.radius:
                assert all(nx * v[0] + ny * v[1] <= k + 1e-12 for nx, ny, k in region_hs)
        assert c.area <= math.pi * c.radius**2 * (1.0 + 1e-12)
        a_true, _, _ = clipped_moments(c, polygon_halfplanes(verts))
        assert a_true == pytest.approx(c.area, abs=1e-12)
        # Centroid inside the cell.
        if c.area > 0.0:
            assert c.centroid is not None
            assert contains(c.vertices, c.centroid, tol=1e-9)
            assert math.dist(c.centroid, c.center) <= c.radius * (1.0 + 1e-9)
            assert contains(verts, c.centroid, tol=1e-9)
        else:
            assert c.centroid is None
    if margin == 0.0 and radius >= 2.0 * math.sqrt(2.0):
        # The disk covers the region (diameter <= 2√2) from anywhere in it: the cells
        # are a true Voronoi partition of the region.
        assert sum(c.area for c in cells) == pytest.approx(shp.area, abs=1e-10)


@PROPS
@given(
    robot_sets(),
    st.floats(-math.pi, math.pi),
    st.tuples(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0)),
)
def test_rigid_motion_invariance(case, angle, shift):
    verts, _, robots, radius, margin = case
    ca, sa = math.cos(angle), math.sin(angle)

    def move(p):
        return (ca * p[0] - sa * p[1] + shift[0], sa * p[0] + ca * p[1] + shift[1])

    base = all_cells(verts, robots, radius, margin)
    moved = all_cells([move(v) for v in verts], [move(p) for p in robots], radius, margin)
    scale = 1.0 + math.hypot(*shift)
    for b, m in zip(base, moved, strict=True):
        assert m.area == pytest.approx(b.area, abs=1e-9 * radius**2 * scale)
        if b.area > 1e-6 * radius**2 and m.centroid is not None:
            approx_pt(m.centroid, move(b.centroid), 1e-7 * scale)


@PROPS
@given(robot_sets(), st.randoms(use_true_random=False))
def test_neighbour_order_irrelevant(case, rnd):
    verts, _, robots, radius, margin = case
    region = polygon_halfplanes(verts)
    p, others = robots[0], robots[1:]
    shuffled = list(others)
    rnd.shuffle(shuffled)
    a = voronoi_cell(p, others, region, radius, margin)
    b = voronoi_cell(p, shuffled, region, radius, margin)
    assert b.area == pytest.approx(a.area, abs=1e-12)
    if a.centroid is not None and b.centroid is not None:
        approx_pt(a.centroid, b.centroid, 1e-9)
    else:
        assert a.area <= 1e-12 and b.area <= 1e-12
