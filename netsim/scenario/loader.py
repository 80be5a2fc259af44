"""Scenario files: a TOML description of one mission (swarm, waypoints, fault, parameters).

The format is documented key by key in ``docs/scenarios.md``.  Everything is in normalised
paper units (the largest region area is about 1).  :func:`load_scenario` reads a file,
:func:`parse_scenario` a string; both validate everything and raise :class:`ScenarioError`,
whose ``str()`` is one line ``FILE: FIELD: reason`` naming the offending key.

Shapes are built in the body frame, counter-clockwise, with vertex 0 at (or nearest) body angle
0, so that vertex i sits near angle 2 pi i / V for every built-in kind and a morph between two
kinds (a square into a circle, say) pairs vertices that face the same way.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from agent.core import limits
from agent.core.params import Params
from agent.core.region import Pose, Trajectory, first_bad_shape, shape_problem

#: values of s sampled per leg when checking that every interpolated shape is convex
LEG_SAMPLES = 64

DEFAULT_MAX_STEPS = 3000
DEFAULT_CVT_TOLERANCE = 0.05

#: keys of the [lab] table: the lab's link flags of ``swarm up`` (docs/lab.md), ``-`` as ``_``
LAB_KEYS = ("link_loss", "link_delay_ms", "link_jitter_ms", "link_rate", "robot_link")
#: Params fields a [params] table may override (n and r come from [swarm])
PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Params) if f.name not in ("n", "r"))
_BOOL_PARAMS = frozenset({"pose_consensus"})
_INT_PARAMS = frozenset(f.name for f in fields(Params) if f.type in (int, "int"))

_SHAPE_KEYS = {
    "ellipse": ("kind", "a", "b", "vertices"),
    "rectangle": ("kind", "width", "height", "vertices"),
    "polygon": ("kind", "points"),
}


class ScenarioError(ValueError):
    """An invalid scenario.  ``str()`` is the one line ``FILE: FIELD: reason``.

    ``field`` is the dotted path of the offending key (``waypoint[2].shape.a``, a leg is
    ``waypoint[1]->waypoint[2]``), or ``""`` for a problem with the file as a whole.
    """

    def __init__(self, path: str, field: str, reason: str) -> None:
        self.path = path
        self.field = field
        self.reason = reason
        line = f"{path}: {field}: {reason}" if field else f"{path}: {reason}"
        super().__init__(line)


@dataclass(frozen=True)
class Fault:
    """A massive failure: ``fraction`` of the live robots removed at once, when the true region's
    progress first passes ``at_progress``."""

    fraction: float
    at_progress: float


@dataclass(frozen=True)
class Scenario:
    """One validated mission."""

    name: str
    description: str
    trajectory: Trajectory
    n: int
    seed: int
    radius: float | None  #: None: the paper's 3 sqrt(A / (n pi))
    fault: Fault | None
    params: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    #: the [lab] table: the network lab's link flags of ``swarm up --hosts netns`` (``link_loss``
    #: is ``--link-loss``, ...; LAB_KEYS); types checked here, values where they are used
    lab: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))
    max_steps: int = DEFAULT_MAX_STEPS
    cvt_tolerance: float = DEFAULT_CVT_TOLERANCE
    source: str = "<string>"

    def __reduce__(self) -> tuple[object, tuple[dict[str, object]]]:
        # MappingProxyType does not pickle (process pools ship scenarios to workers)
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values["params"] = dict(self.params)
        values["lab"] = dict(self.lab)
        return (_scenario_from_fields, (values,))

    def area(self) -> float:
        """A of the paper: the largest waypoint area."""
        return self.trajectory.max_area()

    def mission_params(self, n: int | None = None, **overrides: float) -> Params:
        """Params for ``n`` robots (default: the scenario's), with the file's [params] and then
        ``overrides`` applied; r is ``swarm.radius`` if the file sets it, else the paper's
        ``3 sqrt(A / (n pi))`` for that n (an ``r`` override wins over both)."""
        merged: dict[str, float] = {**self.params, **overrides}
        if self.radius is not None:
            merged.setdefault("r", self.radius)
        return Params.for_swarm(self.n if n is None else n, self.area(), **merged)


def _scenario_from_fields(values: dict[str, object]) -> Scenario:
    params = MappingProxyType(dict(values.pop("params")))  # type: ignore[call-overload]
    lab = MappingProxyType(dict(values.pop("lab")))  # type: ignore[call-overload]
    return Scenario(params=params, lab=lab, **values)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------
# loading


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (a read failure is a ScenarioError too)."""
    source = str(path)
    try:
        size = Path(path).stat().st_size
        if size > limits.MAX_MISSION_BYTES:  # tomllib would take seconds, for no mission
            raise ScenarioError(
                source, "", f"is {size} bytes, more than {limits.MAX_MISSION_BYTES} (a mission)"
            )
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(source, "", f"cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, "", f"not valid UTF-8: {exc.reason}") from exc
    return parse_scenario(text, source)


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML ``text``; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"not valid TOML: {_one_line(str(exc))}") from exc
    except RecursionError:  # tomllib recurses once per nested array or inline table
        where, line = _deepest(text)
        raise ScenarioError(
            source, where, f"arrays or tables nested too deep (line {line})"
        ) from None
    except MemoryError:
        raise ScenarioError(source, "", "too large to parse") from None
    try:
        return _Parser(source).scenario(data)
    except limits.OutOfBounds as exc:
        raise ScenarioError(source, exc.field, exc.reason) from None
    except MemoryError:  # a bound should have stopped it first; still one line
        raise ScenarioError(source, "", "too large to load") from None


# ----------------------------------------------------------------------------------------
# helpers


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _key(name: str) -> str:
    """A key as it would be written in TOML (quoted if it is not a bare key)."""
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{_key(name)}" if prefix else _key(name)


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"the string {json.dumps(shown)}"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, int | float):
        return repr(value)
    return f"a {type(value).__name__}"  # dates and times


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _deepest(text: str) -> tuple[str, int]:
    """The dotted key (``waypoint[0].center``) and the line of the value that nests deepest,
    by one linear scan (for after tomllib ran out of stack: its RecursionError says neither).
    Strings and comments are skipped; enough of TOML for naming the place."""
    depth = best = 0
    line = best_line = 1
    header = key = where = ""
    tables: dict[str, int] = {}  # [[name]] seen so far, for the index
    i, quote = 0, ""
    while i < len(text):
        ch = text[i]
        if ch == "\n":
            line += 1
        if quote:
            if ch == "\\" and quote == '"':
                i += 1
            elif ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            end = text.find("\n", i)
            i = len(text) if end < 0 else end
            continue
        elif depth == 0 and ch == "[" and not text[text.rfind("\n", 0, i) + 1 : i].strip():
            end = text.find("\n", i)
            raw = text[i : len(text) if end < 0 else end].split("#")[0].strip()
            name = raw.strip("[]").strip()
            if raw.startswith("[["):
                tables[name] = tables.get(name, -1) + 1
                name = f"{name}[{tables[name]}]"
            header, key = name, ""
            i = len(text) if end < 0 else end
            continue
        elif depth == 0 and ch == "=":
            key = text[text.rfind("\n", 0, i) + 1 : i].strip()
        elif ch in "[{":
            depth += 1
            if depth > best:
                best, best_line = depth, line
                where = _join(header, key) if header and key else header or key
        elif ch in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return where, best_line


def _leg_samples(a: Pose, b: Pose, s: np.ndarray) -> np.ndarray:
    """World vertices (len(s) x V x 2) of the region at fractions ``s`` of the leg a -> b, as
    Trajectory.vertices_at interpolates them (Def. 5), all at once."""
    t = s[:, None]
    angle = (1.0 - t) * a.angle + t * b.angle
    shape = (1.0 - t)[:, :, None] * a.shape + t[:, :, None] * b.shape
    center = (1.0 - t) * np.asarray(a.center) + t * np.asarray(b.center)
    c, sn = np.cos(angle), np.sin(angle)
    out = np.empty_like(shape)
    out[..., 0] = c * shape[..., 0] - sn * shape[..., 1] + center[:, 0:1]
    out[..., 1] = sn * shape[..., 0] + c * shape[..., 1] + center[:, 1:2]
    return out


def ellipse_vertices(a: float, b: float, vertices: int) -> np.ndarray:
    """Polygon inscribed in the ellipse: vertex i = (a cos(2 pi i/V), b sin(2 pi i/V))."""
    t = 2.0 * math.pi * np.arange(vertices) / vertices
    return np.column_stack((a * np.cos(t), b * np.sin(t)))


def rectangle_vertices(width: float, height: float, vertices: int) -> np.ndarray:
    """Rectangle with each side split into V/4 equal intervals (corners included), vertex 0 at
    the midpoint of the right side (width/2, 0), counter-clockwise.  V is a multiple of 8."""
    q = vertices // 4  # intervals per side
    half = q // 2
    w2, h2 = width / 2.0, height / 2.0
    pts: list[tuple[float, float]] = []
    pts += [(w2, h2 * j / half) for j in range(half)]  # right side, upper half
    pts += [(width * (0.5 - j / q), h2) for j in range(q)]  # top, right to left
    pts += [(-w2, height * (0.5 - j / q)) for j in range(q)]  # left, top to bottom
    pts += [(width * (j / q - 0.5), -h2) for j in range(q)]  # bottom, left to right
    pts += [(w2, h2 * (j / half - 1.0)) for j in range(half)]  # right side, lower half
    return np.array(pts, dtype=float)


# ----------------------------------------------------------------------------------------
# the validating parser


class _Parser:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field_: str, reason: str) -> ScenarioError:
        return ScenarioError(self.source, field_, reason)

    # -- generic value checks

    def table(
        self,
        value: Any,
        where: str,
        known: tuple[str, ...],
        required: tuple[str, ...] = (),
    ) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a table, got {_describe(value)}")
        unknown = [k for k in value if k not in known]
        if unknown:
            more = f" (also unknown: {', '.join(map(_key, unknown[1:]))})" if unknown[1:] else ""
            raise self.fail(
                _join(where, unknown[0]), f"unknown key{more}; allowed: {', '.join(known)}"
            )
        for k in required:
            if k not in value:
                raise self.fail(_join(where, k), "missing required key")
        return value

    def number(self, value: Any, where: str, *, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"must be a number, got {_describe(value)}")
        if not math.isfinite(value):
            raise self.fail(where, f"must be a finite number, got {_describe(value)}")
        if positive and not value > 0:
            raise self.fail(where, f"must be a positive number, got {_describe(value)}")
        return float(value)

    def integer(self, value: Any, where: str, *, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be an integer, got {_describe(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(where, f"must be an integer >= {minimum}, got {value}")
        return value

    def string(self, value: Any, where: str, *, nonempty: bool = False) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f"must be a string, got {_describe(value)}")
        if nonempty and not value.strip():
            raise self.fail(where, "must not be empty")
        return value

    def point(self, value: Any, where: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            got = (
                f"{len(value)} item{'' if len(value) == 1 else 's'}"
                if isinstance(value, list)
                else _describe(value)
            )
            raise self.fail(where, f"must be an array of 2 numbers [x, y], got {got}")
        return (self.coordinate(value[0], f"{where}[0]"), self.coordinate(value[1], f"{where}[1]"))

    def coordinate(self, value: Any, where: str, *, positive: bool = False) -> float:
        """A number within limits.MAX_COORDINATE (checked as read: a shape's area multiplies
        two of them)."""
        return limits.check_coordinate(self.number(value, where, positive=positive), where)

    # -- sections

    def scenario(self, data: dict[str, Any]) -> Scenario:
        self.table(
            data,
            "",
            ("name", "description", "swarm", "fault", "params", "run", "lab", "waypoint"),
            ("name", "swarm", "waypoint"),
        )
        name = self.string(data["name"], "name", nonempty=True)
        description = self.string(data.get("description", ""), "description")

        swarm = self.table(data["swarm"], "swarm", ("n", "seed", "radius"), ("n", "seed"))
        n = limits.check_robots(self.integer(swarm["n"], "swarm.n", minimum=1), "swarm.n")
        seed = self.integer(swarm["seed"], "swarm.seed", minimum=0)
        radius = None
        if "radius" in swarm:
            radius = self.number(swarm["radius"], "swarm.radius", positive=True)

        trajectory, size = self.trajectory(data["waypoint"])
        if radius is not None:
            limits.check_radius(radius, size, "swarm.radius")

        fault = None
        if "fault" in data:
            fault = self.fault(data["fault"], trajectory.final)

        params = self.params(data.get("params", {}), n, trajectory, radius)

        run = self.table(data.get("run", {}), "run", ("max_steps", "cvt_tolerance"))
        max_steps = limits.check_steps(
            self.integer(run.get("max_steps", DEFAULT_MAX_STEPS), "run.max_steps", minimum=1),
            "run.max_steps",
        )
        cvt_tolerance = self.number(
            run.get("cvt_tolerance", DEFAULT_CVT_TOLERANCE), "run.cvt_tolerance", positive=True
        )
        return Scenario(
            name=name,
            description=description,
            trajectory=trajectory,
            n=n,
            seed=seed,
            radius=radius,
            fault=fault,
            params=MappingProxyType(params),
            lab=MappingProxyType(self.lab(data.get("lab", {}))),
            max_steps=max_steps,
            cvt_tolerance=cvt_tolerance,
            source=self.source,
        )

    def lab(self, value: Any) -> dict[str, object]:
        """The [lab] table (LAB_KEYS): numbers, a rate string, a list of robot-link strings."""
        table = self.table(value, "lab", LAB_KEYS)
        out: dict[str, object] = {}
        for key, item in table.items():
            where = f"lab.{key}"
            if key == "link_rate":
                out[key] = self.string(item, where, nonempty=True)
            elif key == "robot_link":
                if not isinstance(item, list):
                    raise self.fail(where, f"must be an array of strings, got {_describe(item)}")
                out[key] = [self.string(x, f"{where}[{i}]", nonempty=True)
                            for i, x in enumerate(item)]  # fmt: skip
            else:
                out[key] = self.number(item, where)
        return out

    def trajectory(self, value: Any) -> tuple[Trajectory, float]:
        """The waypoints and the mission's extent L = sqrt(A) (agent.core.limits)."""
        if isinstance(value, dict):
            raise self.fail("waypoint", "must be an array of tables ([[waypoint]]), got a table")
        if not isinstance(value, list):
            raise self.fail("waypoint", f"must be an array of tables, got {_describe(value)}")
        if not value:
            raise self.fail("waypoint", "needs at least one waypoint")
        limits.check_waypoints(len(value), "waypoint")
        poses: list[Pose] = []
        for w, item in enumerate(value):
            where = f"waypoint[{w}]"
            wp = self.table(item, where, ("center", "angle_deg", "shape"), ("center", "shape"))
            center = self.point(wp["center"], f"{where}.center")
            angle = limits.check_angle_deg(
                self.number(wp.get("angle_deg", 0.0), f"{where}.angle_deg"), f"{where}.angle_deg"
            )
            shape = self.shape(wp["shape"], f"{where}.shape")
            if not poses:  # the first shape fixes the vertex count of every waypoint
                limits.check_points(len(value), len(shape), "waypoint")
            if poses and len(shape) != len(poses[0].shape):
                raise self.fail(
                    f"{where}.shape",
                    f"has {len(shape)} vertices but waypoint[0] has {len(poses[0].shape)}; "
                    "every waypoint needs the same count so that vertices correspond",
                )
            poses.append(Pose(center, math.radians(angle), shape))
        size = limits.check_poses(poses, "waypoint")  # before the legs multiply them
        trajectory = Trajectory(tuple(poses))
        limits.check_legs(trajectory, size, "waypoint")
        self.legs(poses, trajectory.leg_lengths)
        return trajectory, size

    def legs(self, poses: list[Pose], lengths: tuple[float, ...]) -> None:
        """No zero-length leg, and every interpolated region simple and convex at LEG_SAMPLES
        interior values of s; the legs in chunks of about 4096 vertices a sample, each chunk's
        samples checked at once (first_bad_shape), in order."""
        s = (np.arange(LEG_SAMPLES) + 1.0) / (LEG_SAMPLES + 1)  # the ends are checked already
        per = max(1, 4096 // len(poses[0].shape))
        for first in range(0, len(poses) - 1, per):
            ws = range(first, min(first + per, len(poses) - 1))
            batch = np.concatenate([_leg_samples(poses[w], poses[w + 1], s) for w in ws])
            i = first_bad_shape(batch)
            bad = None if i is None else first + i // LEG_SAMPLES
            zero = next((w for w in ws if lengths[w] <= 1e-12), None)
            if zero is not None and (bad is None or zero <= bad):
                raise self.fail(
                    f"waypoint[{zero}]->waypoint[{zero + 1}]",
                    "the two waypoints are the same pose (a zero-length leg never ends)",
                )
            if i is not None and bad is not None:
                problem = shape_problem(batch[i]) or "is not a convex polygon"
                raise self.fail(
                    f"waypoint[{bad}]->waypoint[{bad + 1}]",
                    f"the interpolated region at s = {s[i % LEG_SAMPLES]:.3f} {problem}; "
                    "add a waypoint in between or change the vertex correspondence",
                )

    def shape(self, value: Any, where: str) -> np.ndarray:
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a table, got {_describe(value)}")
        if "kind" not in value:
            raise self.fail(f"{where}.kind", "missing required key")
        kind = self.string(value["kind"], f"{where}.kind")
        if kind not in _SHAPE_KEYS:
            raise self.fail(
                f"{where}.kind",
                f"unknown shape kind {json.dumps(kind)} (expected ellipse, rectangle or polygon)",
            )
        keys = _SHAPE_KEYS[kind]
        self.table(value, where, keys, keys)
        if kind == "ellipse":
            a = self.coordinate(value["a"], f"{where}.a", positive=True)
            b = self.coordinate(value["b"], f"{where}.b", positive=True)
            nv = self.integer(value["vertices"], f"{where}.vertices", minimum=3)
            limits.check_vertices(nv, f"{where}.vertices")
            pts = ellipse_vertices(a, b, nv)
        elif kind == "rectangle":
            width = self.coordinate(value["width"], f"{where}.width", positive=True)
            height = self.coordinate(value["height"], f"{where}.height", positive=True)
            nv = self.integer(value["vertices"], f"{where}.vertices")
            if nv < 8 or nv % 8:
                raise self.fail(f"{where}.vertices", f"must be a multiple of 8 (>= 8), got {nv}")
            limits.check_vertices(nv, f"{where}.vertices")
            pts = rectangle_vertices(width, height, nv)
        else:
            raw = value["points"]
            if not isinstance(raw, list):
                raise self.fail(f"{where}.points", f"must be an array, got {_describe(raw)}")
            if len(raw) < 3:
                raise self.fail(f"{where}.points", f"needs at least 3 points, got {len(raw)}")
            limits.check_vertices(len(raw), f"{where}.points")
            pts = np.array([self.point(p, f"{where}.points[{i}]") for i, p in enumerate(raw)])
        problem = shape_problem(pts)
        if problem is not None:
            target = f"{where}.points" if kind == "polygon" else where
            raise self.fail(target, f"polygon {problem}")
        return pts

    def fault(self, value: Any, final: float) -> Fault:
        t = self.table(value, "fault", ("fraction", "at_progress"), ("fraction", "at_progress"))
        fraction = self.number(t["fraction"], "fault.fraction")
        if not 0.0 < fraction < 1.0:
            raise self.fail("fault.fraction", f"must be in (0, 1), got {_describe(t['fraction'])}")
        at = self.number(t["at_progress"], "fault.at_progress")
        if not 0.0 <= at <= final:
            raise self.fail(
                "fault.at_progress",
                f"must be in [0, {_fmt(final)}] (0 .. number of waypoints - 1), "
                f"got {_describe(t['at_progress'])}",
            )
        return Fault(fraction, at)

    def params(
        self, value: Any, n: int, trajectory: Trajectory, radius: float | None
    ) -> dict[str, float]:
        if isinstance(value, dict):
            for k in ("n", "r"):
                if k in value:
                    instead = "swarm.n" if k == "n" else "swarm.radius"
                    raise self.fail(f"params.{k}", f"not allowed here; set {instead} instead")
        t = self.table(value, "params", PARAM_NAMES)
        out: dict[str, float] = {}
        for k, v in t.items():
            if k in _INT_PARAMS:
                out[k] = self.integer(v, f"params.{k}", minimum=0)
            elif k in _BOOL_PARAMS:
                if not isinstance(v, bool):
                    raise self.fail(f"params.{k}", f"must be true or false, got {_describe(v)}")
                out[k] = v
            else:
                out[k] = self.number(v, f"params.{k}")
        extra: dict[str, float] = {} if radius is None else {"r": radius}
        try:
            Params.for_swarm(n, trajectory.max_area(), **out, **extra)
        except ValueError as exc:
            msg = _one_line(str(exc))
            words = re.findall(r"\w+", msg)  # name the first of the file's keys it mentions
            named = next((w for w in words if w in out), None)
            raise self.fail(f"params.{named}" if named else "params", msg) from exc
        return out
