"""agent.core.limits: the bounds the scenario loader, the mission codec and the CLI share, and
the linear polygon check (agent.core.region.shape_problem) against shapely's."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from harness import small_mission
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LinearRing, Polygon

from agent.codec.mission import (
    MissionError,
    MissionSpec,
    TimeMode,
    decode_mission,
    encode_mission,
    mission_from_dict,
    mission_to_dict,
    with_plan,
)
from agent.core import limits
from agent.core.controller import Method, Mission
from agent.core.params import Params
from agent.core.region import Pose, Trajectory, first_bad_shape, polygon_area, shape_problem
from netsim.scenario.loader import ScenarioError, ellipse_vertices, parse_scenario


def _reference_ok(pts: list[tuple[int, int]]) -> bool:
    """Simple (shapely), counter-clockwise, convex, no fold-back: exact on integers."""
    arr = np.array(pts, dtype=float)
    if len(set(pts)) < len(pts) or any(pts[i] == pts[(i + 1) % len(pts)] for i in range(len(pts))):
        return False
    if not (LinearRing(arr).is_simple and Polygon(arr).is_valid and polygon_area(arr) > 0):
        return False
    v = len(pts)
    for i in range(v):
        (ax, ay), (bx, by), (cx, cy) = pts[i - 1], pts[i], pts[(i + 1) % v]
        cross = (bx - ax) * (cy - by) - (by - ay) * (cx - bx)
        dot = (bx - ax) * (cx - bx) + (by - ay) * (cy - by)
        if cross < 0 or (cross == 0 and dot < 0):
            return False
    return True


polygons = st.lists(
    st.tuples(st.integers(-4, 4), st.integers(-4, 4)), min_size=3, max_size=8, unique=True
)


@settings(max_examples=600, deadline=None)
@given(polygons)
def test_linear_shape_check_agrees_with_shapely(pts: list[tuple[int, int]]) -> None:
    assert (shape_problem(np.array(pts, dtype=float)) is None) == _reference_ok(pts)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.permutations([(0, 0), (2, 0), (2, 1), (1, 2), (0, 1)]), min_size=1, max_size=6))
def test_batched_shape_check_finds_the_first_bad_one(batch: list[list[tuple[int, int]]]) -> None:
    shapes = np.array(batch, dtype=float)
    bad = [i for i, s in enumerate(shapes) if shape_problem(s) is not None]
    assert first_bad_shape(shapes) == (bad[0] if bad else None)


def test_shape_check_is_linear_at_the_vertex_limit() -> None:
    """A circle of MAX_VERTICES vertices and the same with one vertex pushed in: the answer
    comes from sums over the vertices (no pairwise segment test)."""
    circle = ellipse_vertices(1.0, 1.0, limits.MAX_VERTICES)
    assert shape_problem(circle) is None
    dented = circle.copy()
    dented[100] *= 0.5
    assert shape_problem(dented) == "is not convex (turns clockwise at vertex 100)"


def _mission_of(waypoints: int, vertices: int) -> MissionSpec:
    """A valid mission at the size bounds whose floats all print with 17 digits and an
    exponent (the longest JSON a float64 takes)."""
    rng = np.random.default_rng(1)
    size = 1.2345678901234567e-5
    base = ellipse_vertices(size, size, vertices)
    poses = []
    for w in range(waypoints):
        shape = base * (1.0 + 1e-9 * rng.random())
        center = (-size * (1.0 + rng.random()) * (w % 7), -size * (1.0 + rng.random()))
        poses.append(Pose(center, -1.2345678901234567e-5 * (w % 3), shape))
    trajectory = Trajectory(tuple(poses))
    params = Params.for_swarm(limits.MAX_ROBOTS, trajectory.max_area())
    return MissionSpec(
        Mission(trajectory, params, Method.PROPOSED, 0), "s", TimeMode.LOCKSTEP, 1.0, 1e3
    )


@pytest.mark.parametrize(
    ("waypoints", "vertices"),
    [(limits.MAX_POINTS // limits.MAX_VERTICES, limits.MAX_VERTICES), (limits.MAX_WAYPOINTS, 3)],
)
def test_the_largest_mission_fits_the_payload_bound(waypoints: int, vertices: int) -> None:
    assert waypoints * vertices <= limits.MAX_POINTS
    payload = encode_mission(_mission_of(waypoints, vertices))
    assert len(payload) <= limits.MAX_MISSION_BYTES
    assert len(decode_mission(payload).mission.trajectory.waypoints) == waypoints


def _scenario(vertices: int) -> str:
    shape = f'shape = {{ kind = "ellipse", a = 0.6, b = 0.4, vertices = {vertices} }}'
    return (
        f'name = "v"\n[swarm]\nn = 5\nseed = 1\n[[waypoint]]\ncenter = [0, 0]\n{shape}\n'
        f"[[waypoint]]\ncenter = [1, 0]\n{shape}\n"
    )


def test_loader_and_codec_share_the_vertex_limit() -> None:
    """What a scenario may hold, the agents' codec takes; one vertex more, neither does."""
    sc = parse_scenario(_scenario(limits.MAX_VERTICES))
    mission = Mission(sc.trajectory, sc.mission_params(), Method.PROPOSED, 0)
    spec = MissionSpec(mission, "s", TimeMode.LOCKSTEP, 1.0, 100.0)
    assert len(decode_mission(encode_mission(spec)).mission.trajectory.waypoints[0].shape) == 4096
    with pytest.raises(ScenarioError, match=r"waypoint\[0\]\.shape\.vertices: must be 3\.\.4096"):
        parse_scenario(_scenario(limits.MAX_VERTICES + 1))
    doc = mission_to_dict(spec)
    doc["waypoints"][0]["shape"] = ellipse_vertices(0.6, 0.4, limits.MAX_VERTICES + 1).tolist()
    with pytest.raises(MissionError, match=r"waypoints\[0\]\.shape: must be 3\.\.4096 vertices"):
        mission_from_dict(doc)


def _edited(edit: Any) -> dict[str, Any]:
    doc = mission_to_dict(small_mission("s", 5))
    edit(doc)
    return doc


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["params"].update(n=limits.MAX_ROBOTS + 1), r"params\.n: must be 1\.\.1000"),
        (lambda d: d["params"].update(r=1e308), r"params\.r: r = 1e\+308 is outside"),
        (lambda d: d.update(scale_m=1e300), r"scale_m: the mission reaches"),
        (
            lambda d: d["waypoints"][1].update(center=[1e308, 1e308]),
            r"waypoints\[1\]\.center\[0\]: must be within",
        ),
        (
            lambda d: d["waypoints"][1].update(center=[5000.0, 0.0]),
            r"waypoints\[1\]\.center: coordinate 5000 is beyond 1000 sqrt\(A\)",
        ),
        (
            lambda d: d["waypoints"][1].update(angle_rad=1e300),
            r"waypoints\[1\]\.angle_rad: must be within",
        ),
    ],
)
def test_codec_refuses_what_the_loader_refuses(edit: Any, match: str) -> None:
    with pytest.raises(MissionError, match=match):
        mission_from_dict(_edited(edit))


def test_codec_refuses_a_self_intersecting_shape_it_once_took() -> None:
    """A pentagram turns left at every vertex and has a positive shoelace area: the old
    convexity test took it; the turn sum (two full turns) does not."""
    star = [(math.cos(4 * math.pi * k / 5), math.sin(4 * math.pi * k / 5)) for k in range(5)]
    doc = mission_to_dict(small_mission("s", 5))
    for wp in doc["waypoints"]:
        wp["shape"] = [list(p) for p in star]
    with pytest.raises(MissionError, match=r"waypoints\[0\]\.shape: polygon is self-intersecting"):
        mission_from_dict(doc)


def test_deep_json_is_one_error() -> None:
    with pytest.raises(MissionError, match="not a JSON document"):
        decode_mission(("[" * 100_000 + "]" * 100_000).encode())


def test_a_plan_beyond_the_bounds_makes_no_mission() -> None:
    """with_plan keeps the bounds (the mission server refuses the edit; an agent drops a
    flooded plan so made): a waypoint far beyond the mission's extent."""
    spec = small_mission("s", 5)
    last = spec.mission.trajectory.waypoints[-1]
    far = replace(last, center=(1e6, 0.0))
    trajectory = Trajectory((*spec.mission.trajectory.waypoints, far))
    with pytest.raises(MissionError, match=r"waypoints\[6\]\.center: coordinate 1e\+06 is beyond"):
        with_plan(spec, 1, trajectory)


def test_shipped_scenarios_are_within_the_bounds() -> None:
    spec = small_mission("s", limits.MAX_ROBOTS)
    size = limits.check_trajectory(spec.mission.trajectory, "waypoints")
    assert 0.9 < size < 1.0  # the paper's A is about 1
    assert json.loads(encode_mission(spec))["params"]["n"] == limits.MAX_ROBOTS
