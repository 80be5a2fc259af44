"""Zenoh key expressions of one swarm, in one place (the table of docs/runtime.md).

``<s>`` is the swarm id (:data:`agent.codec.mission.SWARM_ID`), ``<i>`` a robot id.  Control
payloads that are not hot-path (commands) are small JSON objects, decoded strictly here.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

MAX_CONTROL_BYTES = 64 * 1024


def mission(s: str) -> str:
    return f"swarm/{s}/mission"


def tx(s: str, i: int) -> str:
    return f"swarm/{s}/agent/{i}/tx"


def tx_all(s: str) -> str:
    return f"swarm/{s}/agent/*/tx"


def rx(s: str, i: int) -> str:
    return f"swarm/{s}/agent/{i}/rx"


def rx_all(s: str) -> str:
    return f"swarm/{s}/agent/*/rx"


def telemetry(s: str, i: int) -> str:
    return f"swarm/{s}/agent/{i}/telemetry"


def status(s: str, i: int) -> str:
    return f"swarm/{s}/agent/{i}/status"


def status_all(s: str) -> str:
    return f"swarm/{s}/agent/*/status"


def telemetry_all(s: str) -> str:
    return f"swarm/{s}/agent/*/telemetry"


def truth(s: str) -> str:
    return f"swarm/{s}/truth"


def clock(s: str) -> str:
    return f"swarm/{s}/clock"


def relay_done(s: str) -> str:
    return f"swarm/{s}/relay/done"


def relay_stats(s: str) -> str:
    return f"swarm/{s}/relay/stats"


def ground_ack(s: str) -> str:
    return f"swarm/{s}/ground/ack"


def agent_mission(s: str, i: int) -> str:
    """A mission revision for robot i alone (teleoperated waypoints, agent.core.plan)."""
    return f"swarm/{s}/agent/{i}/mission"


def agent_ack(s: str, i: int) -> str:
    return f"swarm/{s}/agent/{i}/ack"


def agent_ack_all(s: str) -> str:
    return f"swarm/{s}/agent/*/ack"


def operator(s: str) -> str:
    """The mission server's queryable: the operator CLI's requests
    (groundstation.operator.commands)."""
    return f"swarm/{s}/gs/op"


def cmd(s: str, name: str) -> str:
    return f"swarm/{s}/cmd/{name}"


def cmd_all(s: str) -> str:
    return f"swarm/{s}/cmd/**"


def alive(s: str, role: str, i: int) -> str:
    return f"swarm/{s}/alive/{role}/{i}"


def alive_all(s: str, role: str = "*") -> str:
    return f"swarm/{s}/alive/{role}/*"


_AGENT_KEY = re.compile(r"swarm/[^/]+/agent/(\d{1,9})/[a-z]+")
_ALIVE_KEY = re.compile(r"swarm/[^/]+/alive/([a-z]+)/(\d{1,9})")


def agent_of(key: str) -> int | None:
    """The robot id in ``swarm/<s>/agent/<i>/...``, or None."""
    m = _AGENT_KEY.fullmatch(key)
    return int(m.group(1)) if m else None


def alive_of(key: str) -> tuple[str, int] | None:
    """(role, id) of a liveliness key ``swarm/<s>/alive/<role>/<i>``, or None."""
    m = _ALIVE_KEY.fullmatch(key)
    return (m.group(1), int(m.group(2))) if m else None


class ControlError(ValueError):
    """A control payload (command, relay report) that is not valid."""


@dataclass(frozen=True, slots=True)
class Command:
    """``swarm/<s>/cmd/<name>``: ``{"cmd": name, "reason": text}``, and for ``start``
    ``"at_unix_s"``: the wall-clock time (s since the epoch) of step 0 (realtime missions).
    ``"id"``: the operator's command number, which the agents acknowledge (``.../ack``)."""

    name: str
    reason: str = ""
    at_unix_s: float | None = None
    id: int | None = None


#: stop: the run is over (the processes exit); the rest are the operator's
#: (groundstation.operator.commands)
COMMANDS = frozenset({"stop", "start", "pause", "resume", "abort"})


def encode_command(command: Command) -> bytes:
    data: dict[str, object] = {"cmd": command.name, "reason": command.reason}
    if command.at_unix_s is not None:
        data["at_unix_s"] = command.at_unix_s
    if command.id is not None:
        data["id"] = command.id
    return json.dumps(data).encode()


def decode_json_object(payload: bytes, what: str) -> dict:
    """A JSON object from a control payload, or ControlError."""
    if len(payload) > MAX_CONTROL_BYTES:
        raise ControlError(f"{what}: {len(payload)} bytes exceeds {MAX_CONTROL_BYTES}")
    try:
        data = json.loads(bytes(payload).decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ControlError(f"{what}: not JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ControlError(f"{what}: must be a JSON object")
    return data


def decode_command(key: str, payload: bytes) -> Command:
    """The command of a ``cmd/<name>`` sample (the key and the payload must agree)."""
    data = decode_json_object(payload, "command")
    if set(data) - {"cmd", "reason", "at_unix_s", "id"} or not isinstance(data.get("cmd"), str):
        raise ControlError("command: expected {'cmd': name, 'reason': text}")
    reason = data.get("reason", "")
    if not isinstance(reason, str):
        raise ControlError("command: reason must be a string")
    name = data["cmd"]
    if name not in COMMANDS or not key.endswith(f"/cmd/{name}"):
        raise ControlError(f"command: unknown command {name!r} on {key}")
    at = data.get("at_unix_s")
    if at is not None and (
        isinstance(at, bool) or not isinstance(at, int | float) or not math.isfinite(at)
    ):
        raise ControlError("command: at_unix_s must be a finite number")
    if at is not None and name != "start":
        raise ControlError("command: only start takes at_unix_s")
    cid = data.get("id")
    if cid is not None and not _count(cid):
        raise ControlError("command: id must be a non-negative integer")
    return Command(name, reason, None if at is None else float(at), cid)


def _count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 2**63


@dataclass(frozen=True, slots=True)
class AgentAck:
    """``swarm/<s>/agent/<i>/ack``: robot i took command ``cmd_id`` (``cmd``) in, or adopted
    (``ok``) or refused a waypoint revision; ``revision`` is the one it now holds."""

    robot: int
    revision: int
    cmd_id: int | None = None
    cmd: str | None = None
    ok: bool = True
    reason: str = ""


def encode_agent_ack(ack: AgentAck) -> bytes:
    return json.dumps(
        {"robot": ack.robot, "revision": ack.revision, "cmd_id": ack.cmd_id, "cmd": ack.cmd,
         "ok": ack.ok, "reason": ack.reason}
    ).encode()  # fmt: skip


def decode_agent_ack(key: str, payload: bytes) -> AgentAck:
    """An agent's acknowledgement (the key and the payload must name the same robot)."""
    d = decode_json_object(payload, "agent ack")
    if set(d) != {"robot", "revision", "cmd_id", "cmd", "ok", "reason"}:
        raise ControlError("agent ack: expected robot, revision, cmd_id, cmd, ok, reason")
    robot, revision, cid, name = d["robot"], d["revision"], d["cmd_id"], d["cmd"]
    if not _count(robot) or agent_of(key) != robot:
        raise ControlError(f"agent ack: robot {robot!r} does not match {key}")
    if not _count(revision) or (cid is not None and not _count(cid)):
        raise ControlError("agent ack: revision and cmd_id must be non-negative integers")
    if name is not None and name not in COMMANDS:
        raise ControlError(f"agent ack: unknown command {name!r}")
    if not isinstance(d["ok"], bool) or not isinstance(d["reason"], str):
        raise ControlError("agent ack: ok must be true or false, reason a string")
    return AgentAck(robot, revision, cid, name, d["ok"], d["reason"])


@dataclass(frozen=True, slots=True)
class Ack:
    """``swarm/<s>/ground/ack``: the ground station has taken step ``step`` in, and removed
    ``removed`` (paced lockstep: the relay forwards step k only after this)."""

    step: int
    removed: tuple[int, ...] = ()


def encode_ack(ack: Ack) -> bytes:
    return json.dumps({"step": ack.step, "removed": list(ack.removed)}).encode()


def decode_ack(payload: bytes) -> Ack:
    data = decode_json_object(payload, "ack")
    step, removed = data.get("step"), data.get("removed")
    if set(data) != {"step", "removed"} or isinstance(step, bool) or not isinstance(step, int):
        raise ControlError("ack: expected {'step': k, 'removed': [ids]}")
    if not isinstance(removed, list) or not all(
        isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in removed
    ):
        raise ControlError("ack: removed must be a list of robot ids")
    return Ack(step, tuple(removed))
