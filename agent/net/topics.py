"""The topic registry of one swarm: every Zenoh key, who publishes and who subscribes to it,
its codec and the schema the recorder stores with it, written once (:data:`TOPICS`).

Keys are ``swarm/<s>/...``: ``<s>`` is the swarm id (:data:`agent.codec.mission.SWARM_ID`),
``<i>`` a robot id.  The table in docs/topics.md is generated from :data:`TOPICS`
(``python -m agent.net.topics``); the control payloads that are not hot-path (commands,
acknowledgements, relay reports) are small JSON objects, encoded and decoded strictly here.
"""

from __future__ import annotations

import json
import math
import re
import string
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from agent.codec import telemetry as telemetry_codec
from agent.codec import truth as truth_codec
from agent.codec import wire
from agent.codec.control import (
    INTEGER,
    INTEGERS,
    NUMBER,
    STRING,
    ControlError,
    decode_json_object,
    encode_json_object,
    schema_object,
)
from agent.codec.mission import decode_mission, encode_mission

PREFIX = "swarm/{s}/"
#: what each field of a key template matches (the recorder's channel patterns)
FIELDS = {"i": r"\d+", "name": r"[A-Za-z0-9_]+", "role": r"[a-z]+"}


def key(s: str, rel: str) -> str:
    """The key ``rel`` of swarm ``s`` (``rel`` relative to ``swarm/<s>/``)."""
    return PREFIX.format(s=s) + rel


def relative(s: str, full_key: str) -> str:
    """``full_key`` without ``swarm/<s>/`` (the recorder's MCAP topic is ``/`` + this)."""
    prefix = key(s, "")
    return full_key[len(prefix) :] if full_key.startswith(prefix) else full_key


def everything(s: str) -> str:
    """Every key of swarm ``s`` (the recorder's subscription)."""
    return key(s, "**")


def alive_any(s: str) -> str:
    """Every liveliness token of swarm ``s``."""
    return key(s, "alive/**")


# ----------------------------------------------------------------------------------------
# the registry's types


class Role(StrEnum):
    """Who may publish or subscribe (the Zenoh access-control rules, issue #12, come from
    these).  ``agent i`` publishes only keys with its own ``<i>``."""

    AGENT = "agent i"
    RELAY = "relay"
    VEHICLES = "vehicles"
    GROUND = "ground station"
    CLOCK = "clock"
    RECORDER = "recorder"


class Kind(StrEnum):
    PUT = "put"
    PUT_QUERY = "put, queryable"  #: also served to late joiners
    QUERY = "queryable"  #: the publisher queries, the subscriber replies
    LIVELINESS = "liveliness"  #: a token, no payload


@dataclass(frozen=True)
class Codec:
    """A payload format: ``decode(key, encode(value))`` gives ``value`` back."""

    what: str  #: the payload's format, for docs/topics.md
    encode: Callable[[Any], bytes]
    decode: Callable[[str, bytes], Any]  #: (key, payload) -> value; raises ValueError


@dataclass(frozen=True)
class Schema:
    """What the recorder writes to MCAP for a channel of this topic."""

    name: str
    encoding: str  #: the schema's encoding
    message_encoding: str  #: the channel's message encoding
    data: bytes

    @staticmethod
    def json(name: str, schema: dict[str, Any]) -> Schema:
        return Schema(name, "jsonschema", "json", encode_json_object(schema))

    @staticmethod
    def binary(name: str, encoding: str, text: str) -> Schema:
        """Raw bytes kept as they travelled; ``text`` says where the format is defined."""
        return Schema(name, encoding, encoding, f"{name}: {text}".encode())


WIRE_ENCODING = f"cvt-swarm-wire/{wire.VERSION}"
TRUTH_ENCODING = f"cvt-swarm-truth/{truth_codec.TRUTH_VERSION}"


@dataclass(frozen=True)
class Topic:
    """One key family: its key template, who publishes (or queries, or holds the token) and
    who subscribes (or answers), the payload's codec and the recorder's schema."""

    template: str  #: relative to ``swarm/<s>/``; fields ``{i}``, ``{name}``, ``{role}``
    publishers: tuple[Role, ...]
    subscribers: tuple[Role, ...]
    what: str
    codec: Codec | None  #: None: a liveliness token
    schema: Schema | None = None  #: None: the recorder stores it as ``cvt_swarm.Other``
    kind: Kind = Kind.PUT
    all_template: str | None = None  #: the wildcard when not every field is one chunk

    def _codec(self) -> Codec:
        if self.codec is None:
            raise TypeError(f"{self.template}: a liveliness token carries no payload")
        return self.codec

    def encode(self, value: Any) -> bytes:
        """The payload of ``value``."""
        return self._codec().encode(value)

    def decode(self, key: str, payload: bytes) -> Any:
        """The value of a sample on ``key`` (raises ValueError: ControlError, WireError)."""
        return self._codec().decode(key, payload)

    def fields(self) -> list[str]:
        return [f for _, f, _, _ in string.Formatter().parse(self.template) if f]

    def at(self, s: str, **fields: object) -> str:
        """The key of swarm ``s`` with these fields."""
        return key(s, self.template.format(**fields))

    def wildcard(self, s: str, **fields: object) -> str:
        """The key expression of every key of this topic (fields given are fixed)."""
        if self.all_template is not None and not fields:
            return key(s, self.all_template)
        return key(s, self.template.format(**{f: fields.get(f, "*") for f in self.fields()}))

    def pattern(self) -> re.Pattern[str]:
        """The keys relative to ``swarm/<s>/`` (:func:`relative`) of this topic."""
        parts = [
            re.escape(text) + (f"(?:{FIELDS[f]})" if f else "")
            for text, f, _, _ in string.Formatter().parse(self.template)
        ]
        return re.compile("".join(parts))

    def mcap_pattern(self) -> re.Pattern[str]:
        """The recorder's MCAP topics of this topic (``/`` + the relative key)."""
        return re.compile("/" + self.pattern().pattern)

    def doc_key(self) -> str:
        return "swarm/<s>/" + self.template.format(**{f: f"<{f}>" for f in self.fields()})


# ----------------------------------------------------------------------------------------
# control payloads


@dataclass(frozen=True, slots=True)
class Command:
    """``swarm/<s>/cmd/<name>``: ``{"cmd": name, "reason": text}``, and for ``start``
    ``"at_unix_s"``: the wall-clock time (s since the epoch) of step 0 (realtime missions).
    ``"id"``: the operator's command number, which the agents acknowledge (``.../ack``).
    ``"mission"``: the mission it is for (:func:`agent.codec.plan_seal.mission_tag`), so that a
    command recorded in another run, whose ids were just as new, is not obeyed in this one;
    ``stop`` (no id) carries it too, and a process that has a mission obeys only its own."""

    name: str
    reason: str = ""
    at_unix_s: float | None = None
    id: int | None = None
    mission: str = ""


#: stop: the run is over (the processes exit); the rest are the operator's
#: (groundstation.operator.commands)
COMMANDS = frozenset({"stop", "start", "pause", "resume", "abort"})


def encode_command(command: Command) -> bytes:
    data: dict[str, object] = {"cmd": command.name, "reason": command.reason}
    if command.at_unix_s is not None:
        data["at_unix_s"] = command.at_unix_s
    if command.id is not None:
        data["id"] = command.id
    if command.mission:
        data["mission"] = command.mission
    return json.dumps(data).encode()


def decode_command(key: str, payload: bytes) -> Command:
    """The command of a ``cmd/<name>`` sample (the key and the payload must agree)."""
    data = decode_json_object(payload, "command")
    if set(data) - {"cmd", "reason", "at_unix_s", "id", "mission"} or not isinstance(
        data.get("cmd"), str
    ):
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
    mission = data.get("mission", "")
    if not isinstance(mission, str):
        raise ControlError("command: mission must be a string")
    return Command(name, reason, None if at is None else float(at), cid, mission)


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


@dataclass(frozen=True, slots=True)
class Done:
    """``swarm/<s>/relay/done``: the relay has forwarded step ``step`` to ``included`` (the
    robots ``late`` and ``dead`` left out); the clock ticks ``step + 1`` on it."""

    step: int
    included: tuple[int, ...]
    late: tuple[int, ...] = ()
    dead: tuple[int, ...] = ()


def encode_done(
    step: int, included: Sequence[int], late: Sequence[int], dead: Sequence[int]
) -> bytes:
    return encode_json_object(
        {"step": step, "included": list(included), "late": list(late), "dead": list(dead)}
    )


def decode_done(payload: bytes) -> Done:
    """A relay/done report (raises ControlError)."""
    data = decode_json_object(payload, "relay done")
    if set(data) != {"step", "included", "late", "dead"}:
        raise ControlError("relay done: expected keys step, included, late, dead")
    step = data["step"]
    if isinstance(step, bool) or not isinstance(step, int) or step < -1:
        raise ControlError("relay done: step must be an integer >= -1")
    lists = []
    for name in ("included", "late", "dead"):
        value = data[name]
        if not isinstance(value, list) or not all(
            isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in value
        ):
            raise ControlError(f"relay done: {name} must be a list of robot ids")
        lists.append(tuple(value))
    return Done(step, *lists)


# ----------------------------------------------------------------------------------------
# the registry

AGENT, RELAY, VEHICLES, GROUND, CLOCK, RECORDER = Role  #: short names for the table


def _json_object(what: str) -> Codec:
    """A report with no decoder of its own: compact JSON, any object."""
    return Codec("JSON object", encode_json_object, lambda k, p: decode_json_object(p, what))


_WIRE_PY = "agent/codec/wire.py"
_MISSION = Codec(
    "JSON, agent/codec/mission.py (with `revision`)", encode_mission, lambda k, p: decode_mission(p)
)

MISSION = Topic(
    "mission",
    (GROUND,),
    (AGENT, RELAY, CLOCK, RECORDER),
    "the mission; the queryable's reply to a late joiner attaches the commands in force",
    _MISSION,
    Schema.json(
        "cvt_swarm.Mission", schema_object(version=INTEGER, swarm=STRING, time_mode=STRING)
    ),
    Kind.PUT_QUERY,
)
AGENT_MISSION = Topic(
    "agent/{i}/mission",
    (GROUND,),
    (AGENT, RECORDER),
    "a mission revision for robot i alone (teleoperated waypoints, agent/core/plan.py)",
    _MISSION,
)
AGENT_ACK = Topic(
    "agent/{i}/ack",
    (AGENT,),
    (GROUND, RECORDER),
    "robot i took a command in, or adopted or refused a waypoint revision (operator CLI)",
    Codec(
        "JSON `{robot, revision, cmd_id, cmd, ok, reason}`",
        lambda ack: encode_agent_ack(ack),
        lambda k, p: decode_agent_ack(k, p),
    ),
)
OPERATOR = Topic(
    "gs/op",
    (GROUND,),
    (GROUND,),
    "the operator CLI's requests to the mission server (groundstation/operator/commands.py)",
    Codec(
        "JSON `{op, ...}` -> `{ok: true, ...}` or `{ok: false, error}`",
        lambda request: json.dumps(request).encode(),
        lambda k, p: decode_json_object(p, "request"),
    ),
    kind=Kind.QUERY,
)
TX = Topic(
    "agent/{i}/tx",
    (AGENT,),
    (RELAY, AGENT, RECORDER),
    "robot i's broadcast (eq. (3)-(10) state) to the radio; agents hear it directly with"
    " `--direct` (attachment: publication time, ns)",
    Codec(f"{_WIRE_PY} message", wire.encode_message, lambda k, p: wire.decode_message(p)),
    Schema.binary("cvt_swarm.wire.Message", WIRE_ENCODING, f"{_WIRE_PY} KIND_MESSAGE"),
)
RX = Topic(
    "agent/{i}/rx",
    (RELAY,),
    (AGENT, RECORDER),
    "what robot i hears in one step: the relay's batch (attachment: publication times)",
    Codec(
        f"{_WIRE_PY} batch: step + messages",
        lambda batch: wire.encode_batch_messages(batch.step, batch.messages),
        lambda k, p: wire.decode_batch(p),
    ),
    Schema.binary("cvt_swarm.wire.Batch", WIRE_ENCODING, f"{_WIRE_PY} KIND_BATCH"),
)
TELEMETRY = Topic(
    "agent/{i}/telemetry",
    (AGENT,),
    (GROUND, RECORDER),
    "every step: step, position, target, setpoint (the target after agent/core/safety.py),"
    ' hold (`null`, `"vehicle-silent"`, `"zenoh-silent"`), progress, v, o, n_i/d_i/e_i,'
    " cell (vertices, centre, radius, area, centroid), neighbour count, counters, `autopilot`",
    Codec(
        "JSON, agent/codec/telemetry.py",
        lambda fields: telemetry_codec.encode_telemetry(**fields),
        lambda k, p: telemetry_codec.decode_telemetry(p, agent_of(k)),
    ),
    Schema.json("cvt_swarm.Telemetry", telemetry_codec.TELEMETRY_SCHEMA),
)
STATUS = Topic(
    "agent/{i}/status",
    (AGENT,),
    (GROUND, RECORDER),
    "1 Hz and at exit: phase (`waiting_mission`, `waiting_vehicle`, `arming`, `refused`,"
    " `ready`, `running`, `stopped`), hold, step, counters, MAVLink link counters,"
    " `autopilot` (phase, autopilot, armed, mode, refusal, released)",
    Codec(
        "JSON, agent/codec/telemetry.py",
        lambda fields: telemetry_codec.encode_status(**fields),
        lambda k, p: telemetry_codec.decode_status(p),
    ),
    Schema.json("cvt_swarm.Status", telemetry_codec.STATUS_SCHEMA),
)
TRUTH = Topic(
    "truth",
    (VEHICLES,),
    (RELAY, GROUND, RECORDER),
    "where the vehicles really are (simulation only): stamp and (index, north_m, east_m)",
    Codec(
        "agent/codec/truth.py",
        lambda sample: truth_codec.encode_truth(*sample),
        lambda k, p: truth_codec.decode_truth(p),
    ),
    Schema.binary("cvt_swarm.Truth", TRUTH_ENCODING, "agent/codec/truth.py"),
)
CLOCK_TICK = Topic(
    "clock",
    (CLOCK,),
    (AGENT, RECORDER),
    "lockstep: compute step k (+ the operator's region pose for the baselines); the clock"
    " runs in the relay's process unless `--no-clock`",
    Codec(f"{_WIRE_PY} tick", wire.encode_tick, lambda k, p: wire.decode_tick(p)),
    Schema.binary("cvt_swarm.wire.Tick", WIRE_ENCODING, f"{_WIRE_PY} KIND_TICK"),
)
RELAY_DONE = Topic(
    "relay/done",
    (RELAY,),
    (CLOCK, RECORDER),
    "the relay forwarded a step: the clock may tick the next",
    Codec(
        "JSON `{step, included, late, dead}`",
        lambda done: encode_done(done.step, done.included, done.late, done.dead),
        lambda k, p: decode_done(p),
    ),
    Schema.json(
        "cvt_swarm.RelayDone",
        schema_object(step=INTEGER, included=INTEGERS, late=INTEGERS, dead=INTEGERS),
    ),
)
RELAY_STATS = Topic(
    "relay/stats",
    (RELAY,),
    (GROUND, RECORDER),
    "1 Hz: delivered, lost, cut, per-link `[sender, receiver, delivered, lost, cut]`,"
    " malformed by topic, late robots",
    _json_object("relay stats"),
    Schema.json(
        "cvt_swarm.RelayStats", schema_object(delivered=INTEGER, lost=INTEGER, cut=INTEGER)
    ),
)
VEHICLE_STATS = Topic(
    "vehicles/stats",
    (VEHICLES,),
    (RECORDER,),
    "1 Hz: the emulator's totals, autopilot counters, vehicles that dropped anything",
    _json_object("vehicle stats"),
    Schema.json("cvt_swarm.VehicleStats", {"type": "object"}),
)
GROUND_ACK = Topic(
    "ground/ack",
    (GROUND,),
    (RELAY, RECORDER),
    "paced lockstep: the ground station took step k in (the relay forwards k only after it)",
    Codec("JSON `{step, removed}`", encode_ack, lambda k, p: decode_ack(p)),
    Schema.json("cvt_swarm.Ack", schema_object(step=INTEGER, removed=INTEGERS)),
)
GROUND_LOST = Topic(
    "ground/lost",
    (GROUND,),
    (RECORDER,),
    "a robot lost (process ended, vehicle released, refused or silent): who, when, why"
    " (docs/failures.md)",
    _json_object("lost robot"),
    Schema.json("cvt_swarm.Lost", schema_object(robot=INTEGER, step=INTEGER, reason=STRING)),
)
GROUND_REJOINED = Topic(
    "ground/rejoined",
    (GROUND,),
    (RECORDER,),
    "a lost robot back (its agent restarted): who, and the step it rejoined at"
    " (docs/failures.md)",
    _json_object("rejoined robot"),
    Schema.json("cvt_swarm.Rejoined", schema_object(robot=INTEGER, step=INTEGER)),
)
CMD = Topic(
    "cmd/{name}",
    (GROUND,),
    (AGENT, RELAY, RECORDER),
    "`stop`, `start`, `pause`, `resume`, `abort` (congestion control BLOCK)",
    Codec("JSON `{cmd, reason[, at_unix_s][, id]}`", encode_command, decode_command),
    Schema.json("cvt_swarm.Command", schema_object(cmd=STRING, reason=STRING, at_unix_s=NUMBER)),
    all_template="cmd/**",
)
LAB_EVENT = Topic(
    "lab/event",
    (GROUND,),
    (RECORDER,),
    "the network lab (`swarm up --hosts netns`): a partition's cut or heal, a robot host"
    " removed, `t_s` after step 0 (docs/lab.md)",
    _json_object("lab event"),
    Schema.json("cvt_swarm.LabEvent", schema_object(t_s=NUMBER, event=STRING)),
)
ALIVE = Topic(
    "alive/{role}/{i}",
    (AGENT, RELAY, VEHICLES, CLOCK, RECORDER),
    (RELAY, GROUND, RECORDER),
    "presence of `agent`, `netsim` (the relay), `vehicle`, `clock`, `recorder`; declared"
    ' last, so a visible token means "subscribed"',
    None,
    kind=Kind.LIVELINESS,
)

#: every topic of a swarm, in the order of docs/topics.md
TOPICS: tuple[Topic, ...] = (
    MISSION,
    AGENT_MISSION,
    AGENT_ACK,
    OPERATOR,
    TX,
    RX,
    TELEMETRY,
    STATUS,
    TRUTH,
    CLOCK_TICK,
    RELAY_DONE,
    RELAY_STATS,
    VEHICLE_STATS,
    GROUND_ACK,
    GROUND_LOST,
    GROUND_REJOINED,
    CMD,
    LAB_EVENT,
    ALIVE,
)


def topic_of(rel: str) -> Topic | None:
    """The topic of a key relative to ``swarm/<s>/`` (:func:`relative`), or None."""
    return next((t for t in TOPICS if t.pattern().fullmatch(rel)), None)


# ----------------------------------------------------------------------------------------
# key builders


def mission(s: str) -> str:
    return MISSION.at(s)


def agent_mission(s: str, i: int) -> str:
    return AGENT_MISSION.at(s, i=i)


def agent_ack(s: str, i: int) -> str:
    return AGENT_ACK.at(s, i=i)


def agent_ack_all(s: str) -> str:
    return AGENT_ACK.wildcard(s)


def operator(s: str) -> str:
    return OPERATOR.at(s)


def tx(s: str, i: int) -> str:
    return TX.at(s, i=i)


def tx_all(s: str) -> str:
    return TX.wildcard(s)


def rx(s: str, i: int) -> str:
    return RX.at(s, i=i)


def rx_all(s: str) -> str:
    return RX.wildcard(s)


def telemetry(s: str, i: int) -> str:
    return TELEMETRY.at(s, i=i)


def telemetry_all(s: str) -> str:
    return TELEMETRY.wildcard(s)


def status(s: str, i: int) -> str:
    return STATUS.at(s, i=i)


def status_all(s: str) -> str:
    return STATUS.wildcard(s)


def truth(s: str) -> str:
    return TRUTH.at(s)


def clock(s: str) -> str:
    return CLOCK_TICK.at(s)


def relay_done(s: str) -> str:
    return RELAY_DONE.at(s)


def lab_event(s: str) -> str:
    return LAB_EVENT.at(s)


def relay_stats(s: str) -> str:
    return RELAY_STATS.at(s)


def vehicle_stats(s: str) -> str:
    return VEHICLE_STATS.at(s)


def ground_ack(s: str) -> str:
    return GROUND_ACK.at(s)


def ground_lost(s: str) -> str:
    return GROUND_LOST.at(s)


def ground_rejoined(s: str) -> str:
    return GROUND_REJOINED.at(s)


def cmd(s: str, name: str) -> str:
    return CMD.at(s, name=name)


def cmd_all(s: str) -> str:
    return CMD.wildcard(s)


def alive(s: str, role: str, i: int) -> str:
    return ALIVE.at(s, role=role, i=i)


def alive_all(s: str, role: str = "*") -> str:
    return ALIVE.wildcard(s, role=role)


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


# ----------------------------------------------------------------------------------------
# docs/topics.md

DOCS_PATH = Path(__file__).resolve().parents[2] / "docs" / "topics.md"


def _roles(roles: Sequence[Role]) -> str:
    return ", ".join(str(r) for r in roles)


def topics_markdown() -> str:
    """docs/topics.md, from :data:`TOPICS`."""
    lines = [
        "# Topics",
        "",
        "Generated from `agent/net/topics.py` (`TOPICS`) by `python -m agent.net.topics`;"
        " do not edit (a test checks it is current).",
        "`<s>` is the swarm id, `<i>` a robot id; roles: "
        + ", ".join(f"`{r}`" for r in Role)
        + " (`agent i` publishes only keys with its own `<i>`).",
        "The recorder stores each key as MCAP topic `/` + the key without `swarm/<s>/`;"
        " `schema` is the MCAP schema it writes (`-`: none, stored as `cvt_swarm.Other`).",
        "",
        "| key | publishers -> subscribers | codec | schema | what |",
        "|---|---|---|---|---|",
    ]
    for t in TOPICS:
        kind = "" if t.kind is Kind.PUT else f" ({t.kind})"
        codec = "-" if t.codec is None else t.codec.what
        schema = "-" if t.schema is None else f"`{t.schema.name}`"
        lines.append(
            f"| `{t.doc_key()}`{kind} | {_roles(t.publishers)} -> {_roles(t.subscribers)} "
            f"| {codec} | {schema} | {t.what} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agent.net.topics [FILE]``: write the topic table (default docs/topics.md)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) > 1:
        print("usage: python -m agent.net.topics [FILE]", file=sys.stderr)
        return 2
    path = Path(args[0]) if args else DOCS_PATH
    try:
        path.write_text(topics_markdown())
    except OSError as exc:
        print(f"{path}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
