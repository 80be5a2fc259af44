"""Zenoh key expressions of one swarm, in one place (the table of docs/runtime.md).

``<s>`` is the swarm id (:data:`agent.mission_codec.SWARM_ID`), ``<i>`` a robot id.  Control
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
    ``"at_unix_s"``: the wall-clock time (s since the epoch) of step 0 (realtime missions)."""

    name: str
    reason: str = ""
    at_unix_s: float | None = None


COMMANDS = frozenset({"stop", "start"})


def encode_command(command: Command) -> bytes:
    data: dict[str, object] = {"cmd": command.name, "reason": command.reason}
    if command.at_unix_s is not None:
        data["at_unix_s"] = command.at_unix_s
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
    if set(data) - {"cmd", "reason", "at_unix_s"} or not isinstance(data.get("cmd"), str):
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
    return Command(name, reason, None if at is None else float(at))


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
