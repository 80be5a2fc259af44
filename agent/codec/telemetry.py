"""Agent i's reports to the ground station: telemetry (every step) and status (1 Hz and at
exit), compact JSON objects.  Encoder, decoder and the JSON Schema the recorder stores are
here together; the keys are :data:`agent.net.topics.TELEMETRY` and ``STATUS``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from agent.codec.control import (
    INTEGER,
    NUMBER,
    POINT,
    STRING,
    ControlError,
    decode_json_object,
    encode_json_object,
    schema_object,
)
from agent.core.cell import Cell

VERSION = 1
Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Telemetry:
    """The part of an agent's telemetry the metrics need (plus its counters)."""

    robot: int
    step: int
    progress: float
    v: float
    o: float
    e_i: float
    d_i: float
    cell: Cell
    counters: dict[str, int]
    rx_latency_ms: tuple[float, ...]
    step_s: float
    raw: dict[str, Any] = field(repr=False, compare=False)
    received_s: float = 0.0  #: monotonic time the monitor got it


def cell_doc(cell: Cell) -> dict[str, Any]:
    """The robot's cell as telemetry carries it (and as :func:`decode_telemetry` reads it)."""
    return {
        "center": list(cell.center),
        "radius": cell.radius,
        "vertices": [list(v) for v in cell.vertices],
        "area": cell.area,
        "centroid": None if cell.centroid is None else list(cell.centroid),
    }


def encode_telemetry(
    *,
    robot: int,
    step: int,
    position: Point,
    position_ned_m: Sequence[float],
    time_boot_ms: int,
    target: Point,
    setpoint: Point | None,
    hold: str | None,
    progress: float,
    progress_next: float,
    v: float,
    o: float,
    o_local: float,
    v_lim: float,
    n_i: float | None,
    d_i: float,
    e_i: float,
    cell: Cell,
    neighbours: int,
    flood_known: int,
    step_s: float,
    rx_latency_ms: Sequence[float],
    counters: dict[str, int],
    link: dict[str, int],
    autopilot: dict[str, object],
) -> bytes:
    """Robot ``robot``'s telemetry for ``step``: position (normalised) and the vehicle's NED
    one (m), target and setpoint (the target after agent/core/safety.py), hold, progress
    before and after the step, v and o (eq. (9)-(10)), n_i/d_i/e_i (eq. (5)-(7)), the cell."""
    return encode_json_object(
        {
            "version": VERSION,
            "robot": robot,
            "step": step,
            "position": list(position),
            "position_ned_m": list(position_ned_m),
            "time_boot_ms": time_boot_ms,
            "target": list(target),
            "setpoint": None if setpoint is None else list(setpoint),
            "hold": hold,
            "progress": progress,
            "progress_next": progress_next,
            "v": v,
            "o": o,
            "o_local": o_local,
            "v_lim": v_lim,
            "n_i": None if n_i is None or not math.isfinite(n_i) else n_i,  # n_i = inf: null
            "d_i": d_i,
            "e_i": e_i,
            "cell": cell_doc(cell),
            "neighbours": neighbours,
            "flood_known": flood_known,
            "step_s": step_s,
            "rx_latency_ms": list(rx_latency_ms),
            "counters": counters,
            "link": link,
            "autopilot": autopilot,
        }
    )


def _num(d: dict[str, Any], key: str) -> float:
    value = d[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ControlError(f"telemetry: {key} must be a finite number")
    return float(value)


def _pt(value: Any) -> Point:
    if not (isinstance(value, list) and len(value) == 2):
        raise ControlError("telemetry: a point must be [x, y]")
    x, y = value
    if not all(isinstance(c, int | float) and not isinstance(c, bool) for c in (x, y)):
        raise ControlError("telemetry: point coordinates must be numbers")
    return (float(x), float(y))


def decode_telemetry(payload: bytes, robot_in_key: int | None) -> Telemetry:
    """An agent's telemetry sample; ``robot_in_key`` is the id its key names
    (:func:`agent.net.topics.agent_of`), which the payload must repeat (raises ControlError)."""
    d = decode_json_object(payload, "telemetry")
    try:
        if d.get("version") != VERSION:
            raise ControlError("telemetry: unsupported version")
        robot = d["robot"]
        step = d["step"]
        if not (isinstance(robot, int) and isinstance(step, int)) or robot != robot_in_key:
            raise ControlError("telemetry: robot must match the key")
        c = d["cell"]
        cell = Cell(
            _pt(c["center"]),
            float(c["radius"]),
            tuple(_pt(v) for v in c["vertices"]),
            float(c["area"]),
            None if c["centroid"] is None else _pt(c["centroid"]),
        )
        counters = d["counters"]
        if not isinstance(counters, dict):
            raise ControlError("telemetry: counters must be an object")
        latencies = tuple(float(x) for x in d.get("rx_latency_ms", []))
        return Telemetry(
            robot=robot,
            step=step,
            progress=_num(d, "progress"),
            v=_num(d, "v"),
            o=_num(d, "o"),
            e_i=_num(d, "e_i"),
            d_i=_num(d, "d_i"),
            cell=cell,
            counters=counters,
            rx_latency_ms=latencies,
            step_s=_num(d, "step_s"),
            raw=d,
        )
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ControlError):
            raise
        raise ControlError(f"telemetry: {exc!r}") from exc


def encode_status(
    *,
    robot: int,
    phase: str,
    hold: str | None,
    step: int | None,
    revision: int | None,
    cmd_id: int | None,
    counters: dict[str, int],
    link: dict[str, int],
    autopilot: dict[str, object],
    lost: str | None = None,
) -> bytes:
    """Robot ``robot``'s status: its phase, hold, step, the mission revision and the last
    command it took, its counters, the MAVLink link's and the autopilot's state; ``lost``:
    why the robot left the mission (phase ``lost``), else None."""
    return encode_json_object(
        {
            "version": VERSION,
            "robot": robot,
            "phase": phase,
            "hold": hold,
            "step": step,
            "revision": revision,
            "cmd_id": cmd_id,
            "counters": counters,
            "link": link,
            "autopilot": autopilot,
            "lost": lost,
        }
    )


def decode_status(payload: bytes) -> dict[str, Any]:
    """A status sample as a JSON object (raises ControlError)."""
    return decode_json_object(payload, "status")


#: the JSON Schema of telemetry (what the recorder stores for ``/agent/<i>/telemetry``)
TELEMETRY_SCHEMA = schema_object(
    robot=INTEGER,
    step=INTEGER,
    position=POINT,
    target=POINT,
    progress=NUMBER,
    v=NUMBER,
    o=NUMBER,
    n_i=NUMBER,
    d_i=NUMBER,
    e_i=NUMBER,
    cell={"type": "object"},
    counters={"type": "object"},
)
STATUS_SCHEMA = schema_object(phase=STRING, step=INTEGER, lost=STRING)
