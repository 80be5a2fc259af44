"""What the ground station tells every robot before a mission, as JSON bytes, losslessly.

A :class:`MissionSpec` is the core's :class:`~agent.core.controller.Mission` (waypoints, parameters,
method, leader) plus what the runtime needs around it: the swarm id, the time mode, the step
period T [s], the metres of one normalised unit (``scale_m``) and, for the baselines, the
operator's constant region speed.  It travels on ``.../mission`` (and is served by a
queryable there for late joiners).

JSON carries floats exactly (Python writes ``repr``, the shortest string that reads back to
the same float64), so :func:`decode_mission` of :func:`encode_mission` gives the same
trajectory and parameters bit for bit.  Layout (``version`` 1)::

    {"format": "cvt-swarm-mission", "version": 1, "swarm": "s", "time_mode": "lockstep",
     "period_s": 1.0, "scale_m": 417.0, "method": "proposed", "leader": 0,
     "constant_eta": null, "params": {every Params field}, "revision": 0,
     "waypoints": [{"center": [x, y], "angle_rad": a, "shape": [[x, y], ...]}, ...]}

``revision`` counts the changes of the waypoint list while the mission runs
(:mod:`agent.core.plan`); absent means 0.

:func:`decode_mission` validates everything (unknown or missing keys, types, finite numbers,
simple convex counter-clockwise shapes with the same vertex count, the parameters' own checks,
and the bounds of :mod:`agent.core.limits`, which every :class:`MissionSpec` keeps) and raises
:class:`MissionError` naming the field.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, fields, replace
from enum import StrEnum
from typing import Any

import numpy as np

from agent.core import limits
from agent.core.controller import Method, Mission
from agent.core.limits import MAX_MISSION_BYTES, MAX_REVISION, OutOfBounds
from agent.core.params import Params
from agent.core.region import Pose, Trajectory, shape_problem

FORMAT = "cvt-swarm-mission"
VERSION = 1
#: a swarm id is one Zenoh key chunk: no '/', no wildcards
SWARM_ID = re.compile(r"[A-Za-z0-9_.-]{1,64}")

_PARAM_FIELDS = {f.name: f for f in fields(Params)}
_INT_PARAMS = frozenset(n for n, f in _PARAM_FIELDS.items() if f.type in (int, "int"))
_BOOL_PARAMS = frozenset(n for n, f in _PARAM_FIELDS.items() if f.type in (bool, "bool"))


class MissionError(ValueError):
    """A mission payload that cannot be used; the message names the field."""


class TimeMode(StrEnum):
    LOCKSTEP = "lockstep"  #: a clock ticks steps; deterministic
    REALTIME = "realtime"  #: every robot steps at wall-clock period T


@dataclass(frozen=True)
class MissionSpec:
    """A mission and the runtime settings every process of the swarm shares."""

    mission: Mission
    swarm: str
    time_mode: TimeMode
    period_s: float  #: step period T [s]
    scale_m: float  #: metres of one normalised unit
    constant_eta: float | None = None  #: baselines: the operator's region speed (eq. 4 eta)
    revision: int = 0  #: of the waypoint list (agent.core.plan): every edit makes a new one
    #: the mission server's Ed25519 public key (32 bytes), which seals every revision it
    #: publishes (agent.codec.plan_seal); b"": no revision can be sealed
    plan_key: bytes = b""
    plan_seal: bytes = b""  #: its seal of this revision (64 bytes), b"" unsealed

    def __post_init__(self) -> None:
        if not SWARM_ID.fullmatch(self.swarm):
            raise MissionError(f"swarm: {self.swarm!r} is not a valid swarm id")
        for name in ("period_s", "scale_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise MissionError(f"{name}: must be a positive number, got {value!r}")
        if not 0 <= self.mission.leader < self.mission.params.n:
            raise MissionError(f"leader: {self.mission.leader} outside 0..{self.n - 1}")
        if self.constant_eta is not None and not 0 < self.constant_eta <= 1:
            raise MissionError(f"constant_eta: must be in (0, 1], got {self.constant_eta!r}")
        if not 0 <= self.revision <= MAX_REVISION:
            raise MissionError(f"revision: must be in 0..{MAX_REVISION}, got {self.revision!r}")
        for field_name, length in (("plan_key", 32), ("plan_seal", 64)):
            got = len(getattr(self, field_name))
            if got not in (0, length):
                raise MissionError(f"{field_name}: must be {length} bytes, got {got}")
        try:  # the bounds every process of the swarm agrees on (agent.core.limits)
            limits.check_robots(self.n, "params.n")
            size = limits.check_trajectory(self.mission.trajectory, "waypoints")
            limits.check_radius(self.mission.params.r, size, "params.r")
            limits.check_metres(self.mission.trajectory, self.mission.params.r, self.scale_m,
                                "scale_m")  # fmt: skip
        except OutOfBounds as exc:
            raise MissionError(str(exc)) from None

    @property
    def n(self) -> int:
        return self.mission.params.n

    @property
    def period_ms(self) -> int:
        """T in whole milliseconds (what lockstep stamps time_boot_ms with)."""
        return max(1, round(self.period_s * 1000.0))


def with_plan(
    spec: MissionSpec, revision: int, trajectory: Trajectory, seal: bytes = b""
) -> MissionSpec:
    """The same mission with another revision of its waypoint list (and its seal)."""
    mission = replace(spec.mission, trajectory=trajectory)
    return replace(spec, mission=mission, revision=revision, plan_seal=seal)


def same_but_plan(a: MissionSpec, b: MissionSpec) -> bool:
    """Whether two missions differ at most in their waypoints, revision and its seal (and
    the key of the server that sealed it: a process that made the mission itself, as
    ``swarm up``'s monitor, compares it with the server's)."""
    da, db = mission_to_dict(a), mission_to_dict(b)
    for d in (da, db):
        for key in ("waypoints", "revision", "plan_key", "plan_seal"):
            d.pop(key, None)
    return da == db


# ----------------------------------------------------------------------------------------
# encoding


def mission_to_dict(spec: MissionSpec) -> dict[str, Any]:
    """The JSON-ready dictionary of ``spec``."""
    m = spec.mission
    return {
        "format": FORMAT,
        "version": VERSION,
        "swarm": spec.swarm,
        "time_mode": spec.time_mode.value,
        "period_s": spec.period_s,
        "scale_m": spec.scale_m,
        "method": m.method.value,
        "leader": m.leader,
        "constant_eta": spec.constant_eta,
        "params": {name: getattr(m.params, name) for name in _PARAM_FIELDS},
        "revision": spec.revision,
        "waypoints": waypoints_to_list(m.trajectory),
        **({"plan_key": spec.plan_key.hex()} if spec.plan_key else {}),
        **({"plan_seal": spec.plan_seal.hex()} if spec.plan_seal else {}),
    }


def waypoints_to_list(trajectory: Trajectory) -> list[dict[str, Any]]:
    """The JSON-ready waypoints of a trajectory (what :func:`trajectory_from_list` reads)."""
    return [
        {
            "center": [float(p.center[0]), float(p.center[1])],
            "angle_rad": float(p.angle),
            "shape": np.asarray(p.shape, dtype=float).tolist(),
        }
        for p in trajectory.waypoints
    ]


def waypoints_json(trajectory: Trajectory) -> bytes:
    """The waypoints as compact UTF-8 JSON: what a flooded plan carries and its seal signs."""
    text = json.dumps(waypoints_to_list(trajectory), allow_nan=False, separators=(",", ":"))
    return text.encode()


def encode_mission(spec: MissionSpec) -> bytes:
    """UTF-8 JSON of ``spec`` (floats exact)."""
    return json.dumps(mission_to_dict(spec), allow_nan=False, separators=(",", ":")).encode()


# ----------------------------------------------------------------------------------------
# decoding


def _fail(where: str, reason: str) -> MissionError:
    return MissionError(f"{where}: {reason}" if where else reason)


def _table(value: Any, where: str, keys: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(where, f"must be an object, got {type(value).__name__}")
    unknown = sorted(set(value) - set(keys))
    if unknown:
        raise _fail(f"{where}.{unknown[0]}" if where else unknown[0], "unknown key")
    for key in keys:
        if key not in value:
            raise _fail(f"{where}.{key}" if where else key, "missing")
    return value


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(where, f"must be a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise _fail(where, "must be finite")
    return float(value)


def _integer(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(where, f"must be an integer, got {type(value).__name__}")
    return value


def _coordinate(value: Any, where: str) -> float:
    try:
        return limits.check_coordinate(_number(value, where), where)
    except OutOfBounds as exc:
        raise MissionError(str(exc)) from None


def _point(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise _fail(where, "must be [x, y]")
    return (_coordinate(value[0], f"{where}[0]"), _coordinate(value[1], f"{where}[1]"))


def trajectory_from_list(value: Any) -> Trajectory:
    """Validate decoded JSON waypoints (raises MissionError naming the field)."""
    return _waypoints(value)


def _waypoints(value: Any) -> Trajectory:
    """Counts first, then each pose, then the bounds on all of them, then the legs: linear."""
    if not isinstance(value, list) or not value:
        raise _fail("waypoints", "must be a non-empty array")
    try:
        limits.check_waypoints(len(value), "waypoints")
        poses: list[Pose] = []
        for w, item in enumerate(value):
            where = f"waypoints[{w}]"
            t = _table(item, where, ("center", "angle_rad", "shape"))
            shape_raw = t["shape"]
            if not isinstance(shape_raw, list):
                raise _fail(f"{where}.shape", "must be an array of points")
            limits.check_vertices(len(shape_raw), f"{where}.shape")
            if not poses:
                limits.check_points(len(value), len(shape_raw), "waypoints")
            shape = np.array([_point(p, f"{where}.shape[{i}]") for i, p in enumerate(shape_raw)])
            if poses and len(shape) != len(poses[0].shape):
                raise _fail(f"{where}.shape", "must have as many vertices as waypoints[0]")
            problem = shape_problem(shape)
            if problem:
                raise _fail(f"{where}.shape", f"polygon {problem}")
            angle = _number(t["angle_rad"], f"{where}.angle_rad")
            limits.check_angle_deg(math.degrees(angle), f"{where}.angle_rad")
            poses.append(Pose(_point(t["center"], f"{where}.center"), angle, shape))
        size = limits.check_poses(poses, "waypoints")  # before the legs multiply them
        trajectory = Trajectory(tuple(poses))
        limits.check_legs(trajectory, size, "waypoints")
    except OutOfBounds as exc:
        raise MissionError(str(exc)) from None
    return trajectory


def _params(value: Any) -> Params:
    t = _table(value, "params", tuple(_PARAM_FIELDS))
    kwargs: dict[str, Any] = {}
    for name, raw in t.items():
        where = f"params.{name}"
        if name in _BOOL_PARAMS:
            if not isinstance(raw, bool):
                raise _fail(where, f"must be true or false, got {type(raw).__name__}")
            kwargs[name] = raw
        else:
            kwargs[name] = _integer(raw, where) if name in _INT_PARAMS else _number(raw, where)
    if kwargs["n"] < 1 or kwargs["flood_max_age"] < 1:
        raise _fail("params", "n and flood_max_age must be >= 1")
    try:
        return Params(**kwargs)
    except ValueError as exc:
        raise _fail("params", str(exc)) from exc


def mission_from_dict(data: Any) -> MissionSpec:
    """Validate a decoded JSON document and build the MissionSpec (raises MissionError)."""
    keys = (
        "format",
        "version",
        "swarm",
        "time_mode",
        "period_s",
        "scale_m",
        "method",
        "leader",
        "constant_eta",
        "params",
        "waypoints",
    )
    revision = 0
    if isinstance(data, dict) and "revision" in data:  # optional: absent is revision 0
        data = dict(data)
        revision = _integer(data.pop("revision"), "revision")
    sealing = {}
    for name in ("plan_key", "plan_seal"):  # optional: absent is none
        if isinstance(data, dict) and name in data:
            data = dict(data)
            sealing[name] = _hex(data.pop(name), name)
    if isinstance(data, dict) and data.get("format") != FORMAT:
        raise _fail("format", f"must be {FORMAT!r}")
    if isinstance(data, dict) and data.get("version") != VERSION:
        raise _fail("version", f"unsupported version {data.get('version')!r} (speaks {VERSION})")
    t = _table(data, "", keys)
    if not isinstance(t["swarm"], str):
        raise _fail("swarm", "must be a string")
    try:
        time_mode = TimeMode(t["time_mode"])
    except ValueError:
        raise _fail("time_mode", "must be lockstep or realtime") from None
    try:
        method = Method(t["method"])
    except ValueError:
        raise _fail("method", f"must be one of {', '.join(m.value for m in Method)}") from None
    constant_eta = None if t["constant_eta"] is None else _number(t["constant_eta"], "constant_eta")
    mission = Mission(
        trajectory=_waypoints(t["waypoints"]),
        params=_params(t["params"]),
        method=method,
        leader=_integer(t["leader"], "leader"),
    )
    return MissionSpec(
        mission=mission,
        swarm=t["swarm"],
        time_mode=time_mode,
        period_s=_number(t["period_s"], "period_s"),
        scale_m=_number(t["scale_m"], "scale_m"),
        constant_eta=constant_eta,
        revision=revision,
        **sealing,
    )


def _hex(value: Any, where: str) -> bytes:
    if not isinstance(value, str):
        raise _fail(where, "must be a hex string")
    try:
        return bytes.fromhex(value)
    except ValueError:
        raise _fail(where, "must be a hex string") from None


def decode_mission(payload: bytes) -> MissionSpec:
    """The MissionSpec of a mission payload (raises MissionError)."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MissionError(f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_MISSION_BYTES:
        raise MissionError(f"payload of {len(payload)} bytes exceeds {MAX_MISSION_BYTES}")
    try:
        data = json.loads(bytes(payload).decode("utf-8"), parse_constant=reject_constant)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, MemoryError) as exc:
        raise MissionError(f"not a JSON document: {exc}") from exc
    return mission_from_dict(data)


def reject_constant(name: str) -> float:
    """``json.loads(parse_constant=...)``: NaN and infinities are not valid mission numbers."""
    raise MissionError(f"non-finite number {name}")
