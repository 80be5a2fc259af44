"""Tests of netsim.scenario.loader: the shipped scenarios, shape construction, and every
validation."""

from __future__ import annotations

import math
import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from agent.core.params import Params, default_radius
from agent.core.region import polygon_area, shape_problem
from netsim.scenario.loader import (
    Fault,
    Scenario,
    ScenarioError,
    ellipse_vertices,
    load_scenario,
    parse_scenario,
    rectangle_vertices,
)
from netsim.scenario.shipped import SCENARIO_DIR

ROOT = Path(__file__).resolve().parents[2]
CORRIDOR = SCENARIO_DIR / "corridor.toml"
TWO_ROOMS = SCENARIO_DIR / "two_rooms.toml"


def ellipse_polygon_area(a: float, b: float, v: int) -> float:
    return v / 2.0 * math.sin(2.0 * math.pi / v) * a * b


# ----------------------------------------------------------------------------------------
# building scenario text


SWARM = "[swarm]\nn = 10\nseed = 0\n"
ELLIPSE = '{ kind = "ellipse", a = 0.6, b = 0.4, vertices = 8 }'
WP0 = f"[[waypoint]]\ncenter = [0.0, 0.0]\nshape = {ELLIPSE}\n"
WP1 = f"[[waypoint]]\ncenter = [1.0, 0.0]\nangle_deg = 30\nshape = {ELLIPSE}\n"


def doc(*parts: str, name: str = 'name = "t"\n', swarm: str = SWARM, wps: str = WP0 + WP1) -> str:
    """A valid two-waypoint scenario, with extra top-level keys and tables in ``parts``."""
    top = "".join(p for p in parts if not p.lstrip().startswith("["))
    tables = "".join(p for p in parts if p.lstrip().startswith("["))
    return name + top + swarm + tables + wps


def wp(center: str = "[0.0, 0.0]", shape: str = ELLIPSE, extra: str = "") -> str:
    return f"[[waypoint]]\ncenter = {center}\nshape = {shape}\n{extra}"


def sw(body: str) -> str:
    return "[swarm]\n" + body


def ell(a: object, b: object, v: object) -> str:
    return f'{{ kind = "ellipse", a = {a}, b = {b}, vertices = {v} }}'


def poly(points: list[tuple[float, float]]) -> str:
    return '{ kind = "polygon", points = [' + ", ".join(f"[{x}, {y}]" for x, y in points) + "] }"


PTS3 = '{ kind = "polygon", points = [[0,0],[1,0,0],[0,1]] }'
SQUARE = [(0, 0), (1, 0), (1, 1), (0, 1)]


# ----------------------------------------------------------------------------------------
# shipped scenarios


def test_corridor_loads() -> None:
    sc = load_scenario(CORRIDOR)
    assert sc.name == "corridor"
    assert sc.source == str(CORRIDOR)
    assert (sc.n, sc.seed, sc.radius) == (50, 1, None)
    assert sc.fault == Fault(fraction=0.1, at_progress=3.2)
    assert (sc.max_steps, sc.cvt_tolerance) == (3000, 0.05)
    assert dict(sc.params) == {}
    wps = sc.trajectory.waypoints
    assert len(wps) == 6 and sc.trajectory.final == 5.0
    assert all(p.shape.shape == (16, 2) for p in wps)
    expect = [
        ((0.0, 0.0), 0.0, 0.65, 0.49),
        ((1.4, 0.0), 0.0, 0.9, 0.16),
        ((2.6, 0.0), 0.0, 0.9, 0.16),
        ((2.9, 0.6), 90.0, 0.9, 0.16),
        ((2.9, 1.8), 90.0, 0.9, 0.16),
        ((2.9, 3.0), 90.0, 0.65, 0.49),
    ]
    for p, (center, angle, a, b) in zip(wps, expect, strict=True):
        assert p.center == center
        assert p.angle == pytest.approx(math.radians(angle), abs=1e-15)
        np.testing.assert_allclose(p.shape, ellipse_vertices(a, b, 16), atol=1e-15)
        assert polygon_area(p.vertices()) == pytest.approx(ellipse_polygon_area(a, b, 16), 1e-12)
    assert sc.area() == pytest.approx(ellipse_polygon_area(0.65, 0.49, 16), 1e-12)
    assert sc.area() == pytest.approx(0.975, abs=1e-3)  # "about 1"
    # the fault strikes just after the sharp turn (the leg W3 -> W4)
    assert sc.trajectory.leg(sc.fault.at_progress) == 3


def test_two_rooms_loads() -> None:
    sc = load_scenario(TWO_ROOMS)
    assert sc.name == "two_rooms"
    assert (sc.n, sc.seed, sc.radius, sc.fault) == (30, 2, None, None)
    assert dict(sc.params) == {"eta": 0.4}
    wps = sc.trajectory.waypoints
    assert len(wps) == 3 and all(len(p.shape) == 16 for p in wps)
    assert [p.center for p in wps] == [(0.0, 0.0), (1.2, 0.0), (2.4, 0.0)]
    assert [p.angle for p in wps] == pytest.approx([0.0, math.pi / 4, math.pi / 4])
    assert polygon_area(wps[0].vertices()) == pytest.approx(1.0, abs=1e-12)
    assert polygon_area(wps[1].vertices()) == pytest.approx(0.55**2, abs=1e-12)
    assert polygon_area(wps[2].vertices()) == pytest.approx(
        ellipse_polygon_area(0.56, 0.56, 16), abs=1e-12
    )
    assert sc.area() == pytest.approx(1.0, abs=1e-12)
    # W1 is a diamond: its corners (vertices 2, 6, 10, 14) lie on the axes through the centre
    d = 0.55 / math.sqrt(2.0)
    corners = wps[1].vertices()[[2, 6, 10, 14]]
    np.testing.assert_allclose(
        corners, [(1.2, d), (1.2 - d, 0), (1.2, -d), (1.2 + d, 0)], atol=1e-12
    )
    # the circle's vertex i faces the same body angle as the square's vertex i
    ang_sq = np.arctan2(wps[1].shape[:, 1], wps[1].shape[:, 0])
    ang_ci = np.arctan2(wps[2].shape[:, 1], wps[2].shape[:, 0])
    np.testing.assert_allclose(ang_sq[[0, 2, 4, 6, 8]], ang_ci[[0, 2, 4, 6, 8]], atol=1e-12)
    p = sc.mission_params()
    assert p.eta == 0.4 and p.n == 30


@pytest.mark.parametrize("path", [CORRIDOR, TWO_ROOMS], ids=["corridor", "two_rooms"])
def test_shipped_interpolation_convex(path: Path) -> None:
    traj = load_scenario(path).trajectory
    for sigma in np.linspace(0.0, traj.final, 40 * int(traj.final) + 1):
        verts = traj.vertices_at(float(sigma))
        assert shape_problem(verts) is None, sigma
        assert polygon_area(verts) > 0.2


def test_mission_params_default_radius() -> None:
    sc = load_scenario(CORRIDOR)
    a = sc.area()
    p = sc.mission_params()
    assert isinstance(p, Params) and p.n == 50
    assert p.r == pytest.approx(3.0 * math.sqrt(a / (50 * math.pi)), rel=1e-12)
    assert p.r == pytest.approx(0.24, abs=0.005)  # the paper's value for n = 50
    p150 = sc.mission_params(150)
    assert p150.n == 150 and p150.r == pytest.approx(default_radius(150, a), rel=1e-12)
    assert p150.r == pytest.approx(0.14, abs=0.005)
    assert sc.mission_params(eta=0.2).eta == 0.2
    assert sc.mission_params(lead_force=0.5).kp == pytest.approx(0.6)  # K_p = 1.2 F_L


def test_mission_params_with_radius_and_params() -> None:
    sc = parse_scenario(
        doc(
            "[params]\neta = 0.6\nflood_max_age = 12\n",
            swarm="[swarm]\nn = 7\nseed = 3\nradius = 0.3\n",
        )
    )
    assert sc.radius == 0.3
    p = sc.mission_params()
    assert (p.n, p.r, p.eta, p.flood_max_age) == (7, 0.3, 0.6, 12)
    assert sc.mission_params(20).r == 0.3  # a set radius does not follow n
    assert sc.mission_params(eta=0.2).eta == 0.2  # overrides beat the file's [params]
    assert sc.mission_params(r=0.5).r == 0.5
    with pytest.raises(TypeError):
        sc.params["eta"] = 1.0  # type: ignore[index]


def test_lab_table_keeps_the_lab_flags() -> None:
    """[lab]: the lab's link flags, types checked (their values are checked by swarm up)."""
    sc = parse_scenario(doc('[lab]\nlink_loss = 0.05\nlink_delay_ms = 20\nlink_rate = "1mbit"\n'
                            'robot_link = ["0-1:loss=0.3"]\n'))  # fmt: skip
    assert dict(sc.lab) == {"link_loss": 0.05, "link_delay_ms": 20.0, "link_rate": "1mbit",
                            "robot_link": ["0-1:loss=0.3"]}  # fmt: skip
    assert pickle.loads(pickle.dumps(sc)).lab == sc.lab
    assert dict(parse_scenario(doc()).lab) == {}


def test_defaults_and_source() -> None:
    sc = parse_scenario(doc(), source="mem.toml")
    assert isinstance(sc, Scenario)
    assert (sc.description, sc.fault, sc.radius, dict(sc.params)) == ("", None, None, {})
    assert (sc.max_steps, sc.cvt_tolerance, sc.source) == (3000, 0.05, "mem.toml")
    assert sc.trajectory.waypoints[0].angle == 0.0
    assert sc.trajectory.waypoints[1].angle == pytest.approx(math.radians(30))


def test_single_waypoint_and_big_rotation() -> None:
    sc = parse_scenario(doc(wps=WP0))
    assert sc.trajectory.final == 0.0
    sc = parse_scenario(doc(wps=WP0 + wp("[0.0, 0.0]", extra="angle_deg = 540\n")))
    assert sc.trajectory.waypoints[1].angle == pytest.approx(3 * math.pi)


# ----------------------------------------------------------------------------------------
# shapes


def test_rectangle_vertices_exact() -> None:
    w, h = 2.0, 1.0
    got = rectangle_vertices(w, h, 8)
    expect = [(1, 0), (1, 0.5), (0, 0.5), (-1, 0.5), (-1, 0), (-1, -0.5), (0, -0.5), (1, -0.5)]
    assert got.tolist() == [[float(x), float(y)] for x, y in expect]
    got16 = rectangle_vertices(w, h, 16)
    expect16 = [
        (1, 0), (1, 0.25), (1, 0.5), (0.5, 0.5), (0, 0.5), (-0.5, 0.5), (-1, 0.5), (-1, 0.25),
        (-1, 0), (-1, -0.25), (-1, -0.5), (-0.5, -0.5), (0, -0.5), (0.5, -0.5), (1, -0.5),
        (1, -0.25),
    ]  # fmt: skip
    assert got16.tolist() == [[float(x), float(y)] for x, y in expect16]
    assert polygon_area(got16) == w * h
    # through the loader, in the world frame
    sc = parse_scenario(
        doc(wps=wp("[1.0, 2.0]", '{ kind = "rectangle", width = 2.0, height = 1.0, vertices = 8 }'))
    )
    np.testing.assert_array_equal(
        sc.trajectory.waypoints[0].vertices(), np.array(expect, float) + np.array([1.0, 2.0])
    )


def test_square_vertex_i_near_angle() -> None:
    sq = rectangle_vertices(1.0, 1.0, 24)
    ang = np.mod(np.arctan2(sq[:, 1], sq[:, 0]), 2 * math.pi)
    target = 2 * math.pi * np.arange(24) / 24
    diff = np.angle(np.exp(1j * (ang - target)))
    assert np.max(np.abs(diff)) < math.pi / 24  # within half a step
    assert diff[0] == 0.0 and diff[3] == pytest.approx(0.0, abs=1e-15)  # mid-side, corner


def test_ellipse_vertices_and_area() -> None:
    a, b, v = 0.7, 0.3, 12
    pts = ellipse_vertices(a, b, v)
    t = 2 * math.pi * np.arange(v) / v
    np.testing.assert_allclose(pts, np.column_stack((a * np.cos(t), b * np.sin(t))), atol=0)
    assert polygon_area(pts) == pytest.approx(ellipse_polygon_area(a, b, v), rel=1e-13)
    sc = parse_scenario(doc(wps=wp(shape='{ kind = "ellipse", a = 0.7, b = 0.3, vertices = 12 }')))
    assert sc.area() == pytest.approx(ellipse_polygon_area(a, b, v), rel=1e-13)


def test_polygon_kind_collinear_allowed() -> None:
    pts = [(0, 0), (0.5, 0), (1, 0), (1, 1), (0, 1)]  # collinear vertex on the bottom side
    sc = parse_scenario(doc(wps=wp(shape=poly(pts))))
    np.testing.assert_array_equal(sc.trajectory.waypoints[0].shape, np.array(pts, float))
    assert sc.area() == 1.0


def test_shape_problem() -> None:
    assert shape_problem(np.array(SQUARE, float)) is None
    assert "clockwise" in shape_problem(np.array(SQUARE[::-1], float))
    assert "self-intersecting" in shape_problem(np.array([(0, 0), (1, 1), (1, 0), (0, 1)], float))
    pentagram = [(math.cos(a), math.sin(a)) for a in np.arange(5) * 4 * math.pi / 5]
    assert "self-intersecting" in shape_problem(np.array(pentagram))
    dart = [(0, 0), (2, 0), (1, 0.3), (1, 2)]
    assert "not convex" in shape_problem(np.array(dart, float))
    assert "on top of" in shape_problem(np.array([(0, 0), (1, 0), (1, 0), (0, 1)], float))


# ----------------------------------------------------------------------------------------
# validation

BAD_LEG = wp(shape=poly([(1, 0), (3, 1), (0, 3), (-3, -1)])) + wp(
    "[1.0, 0.0]", poly([(-2, 4), (-2, 3), (-1, -1), (2, 4)])
)

BAD = {
    # --- TOML / structure
    "toml-syntax": ('name = "t"\n[swarm\nn = 1\n', "", r"not valid TOML: .*line 2"),
    "unknown-top": (doc('colour = "red"\n'), "colour", "unknown key"),
    "unknown-top-quoted": (doc('"we ird" = 1\n'), '"we ird"', "unknown key"),
    "unknown-swarm": (
        doc(swarm=sw("n = 3\nseed = 0\nrobots = 3\n")),
        "swarm.robots",
        "unknown key; allowed: n, seed, radius",
    ),
    "unknown-waypoint": (doc(wps=wp(extra="speed = 1\n")), "waypoint[0].speed", "unknown key"),
    "unknown-shape": (
        doc(wps=wp(shape='{ kind = "ellipse", a = 1, b = 1, vertices = 8, c = 1 }')),
        "waypoint[0].shape.c",
        "unknown key",
    ),
    "polygon-with-vertices": (
        doc(wps=wp(shape='{ kind = "polygon", points = [[0,0],[1,0],[0,1]], vertices = 3 }')),
        "waypoint[0].shape.vertices",
        "unknown key",
    ),
    "unknown-fault": (
        doc("[fault]\nfraction = 0.1\nat_progress = 0.5\nwhen = 1\n"),
        "fault.when",
        "unknown key",
    ),
    "unknown-run": (doc("[run]\nsteps = 10\n"), "run.steps", "unknown key"),
    "unknown-param": (doc("[params]\nspeed = 1.0\n"), "params.speed", "unknown key"),
    "param-n": (doc("[params]\nn = 5\n"), "params.n", "set swarm.n"),
    "param-r": (doc("[params]\nr = 0.2\n"), "params.r", "set swarm.radius"),
    "missing-name": (doc(name=""), "name", "missing required key"),
    "missing-swarm": (doc(swarm=""), "swarm", "missing required key"),
    "missing-n": (doc(swarm=sw("seed = 1\n")), "swarm.n", "missing required key"),
    "missing-seed": (doc(swarm=sw("n = 1\n")), "swarm.seed", "missing required key"),
    "missing-waypoint": (doc(wps=""), "waypoint", "missing required key"),
    "waypoint-table": (
        doc(wps=f"[waypoint]\ncenter = [0, 0]\nshape = {ELLIPSE}\n"),
        "waypoint",
        r"array of tables \(\[\[waypoint\]\]\)",
    ),
    "missing-center": (
        doc(wps=f"[[waypoint]]\nshape = {ELLIPSE}\n"),
        "waypoint[0].center",
        "missing required key",
    ),
    "missing-shape": (
        doc(wps="[[waypoint]]\ncenter = [0, 0]\n"),
        "waypoint[0].shape",
        "missing required key",
    ),
    "missing-kind": (
        doc(wps=wp(shape="{ a = 1 }")),
        "waypoint[0].shape.kind",
        "missing required key",
    ),
    "missing-b": (
        doc(wps=wp(shape='{ kind = "ellipse", a = 1, vertices = 8 }')),
        "waypoint[0].shape.b",
        "missing required key",
    ),
    "missing-fault-key": (
        doc("[fault]\nfraction = 0.1\n"),
        "fault.at_progress",
        "missing required key",
    ),
    "bad-kind": (
        doc(wps=wp(shape='{ kind = "hexagon" }')),
        "waypoint[0].shape.kind",
        'unknown shape kind "hexagon"',
    ),
    # --- types
    "name-not-string": (doc(name="name = 3\n"), "name", "must be a string, got 3"),
    "name-empty": (doc(name='name = " "\n'), "name", "must not be empty"),
    "description-type": (doc("description = 1\n"), "description", "must be a string"),
    "n-float": (doc(swarm=sw("n = 5.0\nseed = 0\n")), "swarm.n", "must be an integer, got 5.0"),
    "n-bool": (doc(swarm=sw("n = true\nseed = 0\n")), "swarm.n", "must be an integer, got true"),
    "n-zero": (doc(swarm=sw("n = 0\nseed = 0\n")), "swarm.n", "must be an integer >= 1, got 0"),
    "seed-string": (
        doc(swarm=sw('n = 5\nseed = "x"\n')),
        "swarm.seed",
        'must be an integer, got the string "x"',
    ),
    "seed-negative": (doc(swarm=sw("n = 5\nseed = -1\n")), "swarm.seed", ">= 0"),
    "radius-zero": (
        doc(swarm=sw("n = 5\nseed = 0\nradius = 0\n")),
        "swarm.radius",
        "must be a positive number, got 0",
    ),
    "radius-bool": (
        doc(swarm=sw("n = 5\nseed = 0\nradius = false\n")),
        "swarm.radius",
        "must be a number, got false",
    ),
    "radius-inf": (
        doc(swarm=sw("n = 5\nseed = 0\nradius = inf\n")),
        "swarm.radius",
        "must be a finite number, got inf",
    ),
    "swarm-not-table": (doc(swarm="swarm = 3\n"), "swarm", "must be a table, got 3"),
    "center-short": (doc(wps=wp("[1.0]")), "waypoint[0].center", "got 1 item$"),
    "center-nan": (doc(wps=wp("[0.0, nan]")), "waypoint[0].center[1]", "finite number, got nan"),
    "center-string": (doc(wps=wp('"origin"')), "waypoint[0].center", "array of 2 numbers"),
    "angle-bool": (
        doc(wps=wp(extra="angle_deg = true\n")),
        "waypoint[0].angle_deg",
        "must be a number, got true",
    ),
    "angle-inf": (doc(wps=wp(extra="angle_deg = -inf\n")), "waypoint[0].angle_deg", "finite"),
    "shape-not-table": (doc(wps=wp(shape="3")), "waypoint[0].shape", "must be a table"),
    "a-negative": (
        doc(wps=WP0 + WP1 + wp(shape=ell(-1, 1, 8))),
        "waypoint[2].shape.a",
        "must be a positive number, got -1",
    ),
    "b-nan": (
        doc(wps=wp(shape='{ kind = "ellipse", a = 1, b = nan, vertices = 8 }')),
        "waypoint[0].shape.b",
        "finite number, got nan",
    ),
    "ellipse-vertices-2": (
        doc(wps=wp(shape='{ kind = "ellipse", a = 1, b = 1, vertices = 2 }')),
        "waypoint[0].shape.vertices",
        ">= 3, got 2",
    ),
    "ellipse-vertices-float": (
        doc(wps=wp(shape='{ kind = "ellipse", a = 1, b = 1, vertices = 8.0 }')),
        "waypoint[0].shape.vertices",
        "must be an integer",
    ),
    "rect-vertices-12": (
        doc(wps=wp(shape='{ kind = "rectangle", width = 1, height = 1, vertices = 12 }')),
        "waypoint[0].shape.vertices",
        "multiple of 8 .*got 12",
    ),
    "rect-vertices-0": (
        doc(wps=wp(shape='{ kind = "rectangle", width = 1, height = 1, vertices = 0 }')),
        "waypoint[0].shape.vertices",
        "multiple of 8",
    ),
    "rect-height-zero": (
        doc(wps=wp(shape='{ kind = "rectangle", width = 1, height = 0.0, vertices = 8 }')),
        "waypoint[0].shape.height",
        "positive number, got 0.0",
    ),
    "points-not-array": (
        doc(wps=wp(shape='{ kind = "polygon", points = 3 }')),
        "waypoint[0].shape.points",
        "must be an array",
    ),
    "points-two": (
        doc(wps=wp(shape=poly([(0, 0), (1, 0)]))),
        "waypoint[0].shape.points",
        "at least 3 points, got 2",
    ),
    "point-three-coords": (doc(wps=wp(shape=PTS3)), "waypoint[0].shape.points[1]", "got 3 items"),
    "point-inf": (
        doc(wps=wp(shape=poly([(0, 0), (1, 0), (0, "inf")]))),
        "waypoint[0].shape.points[2][1]",
        "finite",
    ),
    # --- geometry
    "polygon-clockwise": (
        doc(wps=wp(shape=poly(SQUARE[::-1]))),
        "waypoint[0].shape.points",
        "clockwise",
    ),
    "polygon-bowtie": (
        doc(wps=wp(shape=poly([(0, 0), (1, 1), (1, 0), (0, 1)]))),
        "waypoint[0].shape.points",
        "self-intersecting",
    ),
    "polygon-dart": (
        doc(wps=wp(shape=poly([(0, 0), (2, 0), (1, 0.3), (1, 2)]))),
        "waypoint[0].shape.points",
        r"not convex \(turns clockwise at vertex 2\)",
    ),
    "polygon-fold-back": (
        doc(wps=wp(shape=poly([(0, 0), (2, 0), (1, 0), (1, 1)]))),
        "waypoint[0].shape.points",
        "self-intersecting|folds back",
    ),
    "polygon-repeat": (
        doc(wps=wp(shape=poly([(0, 0), (1, 0), (1, 0), (0, 1)]))),
        "waypoint[0].shape.points",
        "vertex 2 on top of vertex 1",
    ),
    "vertex-count": (
        doc(wps=WP0 + WP1 + wp(shape='{ kind = "ellipse", a = 1, b = 1, vertices = 12 }')),
        "waypoint[2].shape",
        r"has 12 vertices but waypoint\[0\] has 8",
    ),
    "leg-not-convex": (
        doc(wps=BAD_LEG),
        "waypoint[0]->waypoint[1]",
        r"interpolated region at s = 0\.\d+ is not convex",
    ),
    "leg-zero-length": (doc(wps=WP0 + WP1 + WP1), "waypoint[1]->waypoint[2]", "same pose"),
    # --- fault
    "fault-fraction-1": (
        doc("[fault]\nfraction = 1.0\nat_progress = 0.5\n"),
        "fault.fraction",
        r"in \(0, 1\), got 1.0",
    ),
    "fault-fraction-0": (
        doc("[fault]\nfraction = 0\nat_progress = 0.5\n"),
        "fault.fraction",
        r"in \(0, 1\)",
    ),
    "fault-progress-high": (
        doc("[fault]\nfraction = 0.1\nat_progress = 1.5\n"),
        "fault.at_progress",
        r"in \[0, 1\].*got 1.5",
    ),
    "fault-progress-negative": (
        doc("[fault]\nfraction = 0.1\nat_progress = -0.1\n"),
        "fault.at_progress",
        r"in \[0, 1\]",
    ),
    "fault-progress-nan": (
        doc("[fault]\nfraction = 0.1\nat_progress = nan\n"),
        "fault.at_progress",
        "finite",
    ),
    # --- params and run
    "param-eta-high": (doc("[params]\neta = 2\n"), "params.eta", r"eta must be in \(0, 1\]"),
    "param-alarm-order": (
        doc("[params]\nn_alarm = 0.3\n"),
        "params.n_alarm",
        "n_alarm must be below n_warning",
    ),
    "param-order-other": (
        doc("[params]\nn_warning = 0.05\n"),
        "params.n_warning",
        "n_alarm must be below n_warning",
    ),
    "param-margin": (
        doc("[params]\ncell_margin = 0.7\n"),
        "params.cell_margin",
        r"cell_margin must be in \[0, 0.5\)",
    ),
    "param-bool": (doc("[params]\neta = true\n"), "params.eta", "must be a number, got true"),
    "param-nan": (doc("[params]\nkp = nan\n"), "params.kp", "finite number, got nan"),
    "param-flood-float": (
        doc("[params]\nflood_max_age = 2.5\n"),
        "params.flood_max_age",
        "must be an integer",
    ),
    "run-steps-zero": (doc("[run]\nmax_steps = 0\n"), "run.max_steps", ">= 1, got 0"),
    "lab-unknown": (doc("[lab]\nlink_speed = 1\n"), "lab.link_speed", "unknown key"),
    "lab-loss-text": (doc('[lab]\nlink_loss = "5%"\n'), "lab.link_loss", "must be a number"),
    "lab-rate-number": (doc("[lab]\nlink_rate = 1\n"), "lab.link_rate", "must be a string"),
    "lab-robot-link-string": (
        doc('[lab]\nrobot_link = "0:loss=0.1"\n'), "lab.robot_link", "must be an array"
    ),
    "lab-robot-link-item": (
        doc("[lab]\nrobot_link = [3]\n"), "lab.robot_link[0]", "must be a string"
    ),
    "run-tol-negative": (
        doc("[run]\ncvt_tolerance = -0.05\n"),
        "run.cvt_tolerance",
        "positive number, got -0.05",
    ),
}


@pytest.mark.parametrize(("text", "field", "reason"), list(BAD.values()), ids=list(BAD))
def test_bad_scenario(text: str, field: str, reason: str) -> None:
    with pytest.raises(ScenarioError, match=reason) as info:
        parse_scenario(text, source="scenarios/bad.toml")
    err = info.value
    assert isinstance(err, ValueError)
    assert err.field == field
    assert err.path == "scenarios/bad.toml"
    assert re.search(reason, err.reason)
    line = str(err)
    assert "\n" not in line
    assert line == (
        f"scenarios/bad.toml: {field}: {err.reason}"
        if field
        else f"scenarios/bad.toml: {err.reason}"
    )


def test_error_line_format() -> None:
    text = doc(wps=WP0 + WP1 + wp(shape=ell(-1, 1, 8)))
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "scenarios/bad.toml")
    assert str(info.value) == (
        "scenarios/bad.toml: waypoint[2].shape.a: must be a positive number, got -1"
    )


def test_load_bad_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "t"\nname = "u"\n')
    with pytest.raises(ScenarioError, match=r"not valid TOML: .*line 2") as info:
        load_scenario(bad)
    assert info.value.path == str(bad) and info.value.field == ""
    assert str(info.value).startswith(f"{bad}: not valid TOML: ")
    with pytest.raises(ScenarioError, match="cannot read") as info:
        load_scenario(tmp_path / "missing.toml")
    good = tmp_path / "good.toml"
    good.write_text(doc())
    assert load_scenario(good).source == str(good)


def test_boolean_params_are_booleans():
    text = (SCENARIO_DIR / "two_rooms.toml").read_text()
    ok = parse_scenario(text.replace("[params]", "[params]\npose_consensus = false"))
    assert ok.mission_params().pose_consensus is False
    with pytest.raises(ScenarioError, match="must be true or false") as err:
        parse_scenario(text.replace("[params]", "[params]\npose_consensus = 1"))
    assert err.value.field == "params.pose_consensus"
