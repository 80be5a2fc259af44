"""Tests of agent.net.topics, the topic registry: the exact keys, every key builder inside its
wildcard (zenoh's own key-expression matching), every codec round-tripping byte for byte, the
publisher/subscriber roles, and docs/topics.md generated from it."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from harness import robot_message, small_mission

from agent.codec.telemetry import Telemetry, encode_telemetry
from agent.codec.wire import RxBatch, Tick
from agent.core.cell import Cell
from agent.net import topics
from agent.net.topics import (
    TOPICS,
    Ack,
    AgentAck,
    Command,
    Done,
    Kind,
    Role,
    Topic,
    topics_markdown,
)

S = "s1"

#: builder(args) -> the key it must give (the keys on the wire; a change here is a protocol
#: change), and the wildcard its keys must match
KEYS: list[tuple[str, str, str, Topic]] = [
    (topics.mission(S), "swarm/s1/mission", topics.mission(S), topics.MISSION),
    (topics.agent_mission(S, 3), "swarm/s1/agent/3/mission", topics.AGENT_MISSION.wildcard(S),
     topics.AGENT_MISSION),
    (topics.agent_ack(S, 3), "swarm/s1/agent/3/ack", topics.agent_ack_all(S), topics.AGENT_ACK),
    (topics.operator(S), "swarm/s1/gs/op", topics.operator(S), topics.OPERATOR),
    (topics.tx(S, 12), "swarm/s1/agent/12/tx", topics.tx_all(S), topics.TX),
    (topics.rx(S, 0), "swarm/s1/agent/0/rx", topics.rx_all(S), topics.RX),
    (topics.telemetry(S, 7), "swarm/s1/agent/7/telemetry", topics.telemetry_all(S),
     topics.TELEMETRY),
    (topics.status(S, 7), "swarm/s1/agent/7/status", topics.status_all(S), topics.STATUS),
    (topics.truth(S), "swarm/s1/truth", topics.truth(S), topics.TRUTH),
    (topics.clock(S), "swarm/s1/clock", topics.clock(S), topics.CLOCK_TICK),
    (topics.relay_done(S), "swarm/s1/relay/done", topics.relay_done(S), topics.RELAY_DONE),
    (topics.relay_stats(S), "swarm/s1/relay/stats", topics.relay_stats(S), topics.RELAY_STATS),
    (topics.vehicle_stats(S), "swarm/s1/vehicles/stats", topics.vehicle_stats(S),
     topics.VEHICLE_STATS),
    (topics.ground_ack(S), "swarm/s1/ground/ack", topics.ground_ack(S), topics.GROUND_ACK),
    (topics.ground_lost(S), "swarm/s1/ground/lost", topics.ground_lost(S), topics.GROUND_LOST),
    (topics.ground_rejoined(S), "swarm/s1/ground/rejoined", topics.ground_rejoined(S),
     topics.GROUND_REJOINED),
    (topics.cmd(S, "stop"), "swarm/s1/cmd/stop", topics.cmd_all(S), topics.CMD),
    (topics.lab_event(S), "swarm/s1/lab/event", topics.lab_event(S), topics.LAB_EVENT),
    (topics.alive(S, "agent", 4), "swarm/s1/alive/agent/4", topics.alive_all(S, "agent"),
     topics.ALIVE),
    (topics.alive(S, "netsim", 0), "swarm/s1/alive/netsim/0", topics.alive_all(S),
     topics.ALIVE),
]  # fmt: skip


def test_the_keys_are_those_on_the_wire() -> None:
    assert [got for got, _, _, _ in KEYS] == [want for _, want, _, _ in KEYS]
    assert topics.cmd_all(S) == "swarm/s1/cmd/**"
    assert topics.alive_all(S) == "swarm/s1/alive/*/*"
    assert topics.everything(S) == "swarm/s1/**"
    assert topics.alive_any(S) == "swarm/s1/alive/**"
    assert {t for _, _, _, t in KEYS} == set(TOPICS)  # every topic has a builder here


@pytest.mark.parametrize(("key", "wildcard", "topic"), [(k, w, t) for k, _, w, t in KEYS])
def test_every_key_builder_matches_its_wildcard_and_only_its_topic(
    key: str, wildcard: str, topic: Topic
) -> None:
    assert zenoh.KeyExpr(wildcard).includes(zenoh.KeyExpr(key))
    assert zenoh.KeyExpr(topic.wildcard(S)).includes(zenoh.KeyExpr(key))
    assert zenoh.KeyExpr(topics.everything(S)).includes(zenoh.KeyExpr(key))
    assert not zenoh.KeyExpr(topic.wildcard("s2")).includes(zenoh.KeyExpr(key))
    rel = topics.relative(S, key)
    assert topics.key(S, rel) == key
    assert topics.topic_of(rel) is topic
    assert topic.mcap_pattern().fullmatch("/" + rel)
    others = [t for t in TOPICS if t is not topic]
    assert not any(zenoh.KeyExpr(t.wildcard(S)).includes(zenoh.KeyExpr(key)) for t in others)


def test_the_key_parsers_read_the_builders_keys() -> None:
    assert topics.agent_of(topics.telemetry(S, 42)) == 42
    assert topics.agent_of(topics.truth(S)) is None
    assert topics.alive_of(topics.alive(S, "vehicle", 9)) == ("vehicle", 9)
    assert topics.alive_of(topics.status(S, 9)) is None
    assert topics.topic_of("agent/x/telemetry") is None
    assert topics.topic_of("cmd/a/b") is None


A, RELAY, VEHICLES, GROUND, CLOCK, RECORDER = Role
#: who publishes -> who subscribes, per key (the Zenoh access-control rules of issue #12)
ROLES = {
    "mission": ({GROUND}, {A, RELAY, CLOCK, RECORDER}),
    "agent/{i}/mission": ({GROUND}, {A, RECORDER}),
    "agent/{i}/ack": ({A}, {GROUND, RECORDER}),
    "gs/op": ({GROUND}, {GROUND}),
    "agent/{i}/tx": ({A}, {RELAY, A, RECORDER}),
    "agent/{i}/rx": ({RELAY}, {A, RECORDER}),
    "agent/{i}/telemetry": ({A}, {GROUND, RECORDER}),
    "agent/{i}/status": ({A}, {GROUND, RECORDER}),
    "truth": ({VEHICLES}, {RELAY, GROUND, RECORDER}),
    "clock": ({CLOCK}, {A, RECORDER}),
    "relay/done": ({RELAY}, {CLOCK, RECORDER}),
    "relay/stats": ({RELAY}, {GROUND, RECORDER}),
    "vehicles/stats": ({VEHICLES}, {RECORDER}),
    "ground/ack": ({GROUND}, {RELAY, RECORDER}),
    "ground/lost": ({GROUND}, {RECORDER}),
    "ground/rejoined": ({GROUND}, {RECORDER}),
    "cmd/{name}": ({GROUND}, {A, RELAY, RECORDER}),
    "lab/event": ({GROUND}, {RECORDER}),
    "alive/{role}/{i}": ({A, RELAY, VEHICLES, CLOCK, RECORDER}, {RELAY, GROUND, RECORDER}),
}


def test_the_roles_table() -> None:
    assert {t.template: (set(t.publishers), set(t.subscribers)) for t in TOPICS} == ROLES
    assert len({t.template for t in TOPICS}) == len(TOPICS)
    for t in TOPICS:  # no role twice; the recorder takes every sample (swarm/<s>/**)
        assert len(set(t.publishers)) == len(t.publishers)
        assert len(set(t.subscribers)) == len(t.subscribers)
        assert (RECORDER in t.subscribers) is (t.kind is not Kind.QUERY)
    publishes = {r: {t.template for t in TOPICS if r in t.publishers} for r in Role}
    assert publishes[A] == {"agent/{i}/ack", "agent/{i}/tx", "agent/{i}/telemetry",
                            "agent/{i}/status", "alive/{role}/{i}"}  # fmt: skip
    # agent i publishes only keys with its own id in them
    assert all("{i}" in t for t in publishes[A])
    assert publishes[RECORDER] == {"alive/{role}/{i}"}


def test_what_the_recorder_stores() -> None:
    schemas = {t.template: t.schema.name for t in TOPICS if t.schema is not None}
    assert schemas == {
        "mission": "cvt_swarm.Mission",
        "agent/{i}/tx": "cvt_swarm.wire.Message",
        "agent/{i}/rx": "cvt_swarm.wire.Batch",
        "agent/{i}/telemetry": "cvt_swarm.Telemetry",
        "agent/{i}/status": "cvt_swarm.Status",
        "truth": "cvt_swarm.Truth",
        "clock": "cvt_swarm.wire.Tick",
        "relay/done": "cvt_swarm.RelayDone",
        "relay/stats": "cvt_swarm.RelayStats",
        "vehicles/stats": "cvt_swarm.VehicleStats",
        "ground/ack": "cvt_swarm.Ack",
        "ground/lost": "cvt_swarm.Lost",
        "ground/rejoined": "cvt_swarm.Rejoined",
        "cmd/{name}": "cvt_swarm.Command",
        "lab/event": "cvt_swarm.LabEvent",
    }
    for t in TOPICS:
        if t.schema is not None and t.schema.encoding == "jsonschema":
            assert json.loads(t.schema.data)["type"] == "object"
            assert t.schema.message_encoding == "json"
    assert topics.TELEMETRY.schema is not None
    assert topics.TELEMETRY.schema.data.startswith(b'{"type":"object","properties":{"robot":')
    assert topics.TRUTH.schema is not None
    assert topics.TRUTH.schema.encoding == "cvt-swarm-truth/1"
    assert topics.TX.schema is not None and topics.TX.schema.encoding == "cvt-swarm-wire/1"


# ----------------------------------------------------------------------------------------
# codecs


CELL = Cell((0.5, 0.5), 0.25, ((0.25, 0.25), (0.75, 0.25), (0.75, 0.75), (0.25, 0.75)),
            0.19634954084936207, (0.5, 0.5))  # fmt: skip
TELEMETRY_FIELDS: dict[str, Any] = dict(
    robot=7, step=3, position=(0.5, 0.5), position_ned_m=(50.0, 50.0), time_boot_ms=1200,
    target=(0.6, 0.5), setpoint=(0.55, 0.5), hold=None, progress=0.25, progress_next=0.5,
    v=0.1, o=0.0, o_local=0.0, v_lim=0.2, n_i=float("inf"), d_i=0.125, e_i=0.0625, cell=CELL,
    neighbours=2, flood_known=3, step_s=0.002, rx_latency_ms=[1.25], counters={"steps": 3},
    link={"positions": 4}, autopilot={"phase": "running"},
)  # fmt: skip
STATUS_FIELDS: dict[str, Any] = dict(
    robot=7, phase="running", hold="zenoh-silent", step=3, revision=1, cmd_id=None,
    counters={"steps": 3}, link={"positions": 4}, autopilot={"phase": "running"},
)  # fmt: skip


def _fields(doc: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in doc.items() if k != "version"}


#: topic -> (key, value, decoded value -> what encode takes again)
SAMPLES: dict[str, tuple[str, Any, Callable[[Any], Any]]] = {
    "mission": (topics.mission(S), small_mission(S, 4), lambda v: v),
    "agent/{i}/mission": (topics.agent_mission(S, 2), small_mission(S, 4), lambda v: v),
    "agent/{i}/ack": (topics.agent_ack(S, 2), AgentAck(2, 5, 9, "pause"), lambda v: v),
    "gs/op": (topics.operator(S), {"op": "status"}, lambda v: v),
    "agent/{i}/tx": (topics.tx(S, 1), robot_message(3, 1), lambda v: v),
    "agent/{i}/rx": (topics.rx(S, 2), RxBatch(6, (robot_message(3, 1), robot_message(3, 0))),
                     lambda v: v),
    "agent/{i}/telemetry": (
        topics.telemetry(S, 7),
        TELEMETRY_FIELDS,
        lambda t: {**_fields(t.raw), "cell": t.cell},
    ),
    "agent/{i}/status": (topics.status(S, 7), STATUS_FIELDS, _fields),
    "truth": (topics.truth(S), (4, [(0, 1.5, -2.0), (3, 0.0, 7.25)]), lambda v: v),
    "clock": (topics.clock(S), Tick(8, 0.375), lambda v: v),
    "relay/done": (topics.relay_done(S), Done(5, (0, 1), (2,), (3,)), lambda v: v),
    "relay/stats": (topics.relay_stats(S), {"delivered": 3, "links": [[0, 1, 3, 0, 0]]},
                    lambda v: v),
    "vehicles/stats": (topics.vehicle_stats(S), {"count": 2, "totals": {}}, lambda v: v),
    "ground/ack": (topics.ground_ack(S), Ack(4, (1, 2)), lambda v: v),
    "ground/lost": (topics.ground_lost(S), {"robot": 3, "step": 7, "reason": "why"}, lambda v: v),
    "ground/rejoined": (topics.ground_rejoined(S), {"robot": 3, "step": 9}, lambda v: v),
    "cmd/{name}": (topics.cmd(S, "start"), Command("start", "go", 1.5e9, 3), lambda v: v),
    "lab/event": (topics.lab_event(S), {"t_s": 2.0, "event": "partition: robots [0] cut off"},
                  lambda v: v),
}  # fmt: skip


@pytest.mark.parametrize(
    "topic", [t for t in TOPICS if t.codec is not None], ids=lambda t: t.template
)
def test_every_codec_round_trips_byte_for_byte(topic: Topic) -> None:
    key, value, again = SAMPLES[topic.template]
    assert topic.pattern().fullmatch(topics.relative(S, key))
    payload = topic.encode(value)
    decoded = topic.decode(key, payload)
    assert topic.encode(again(decoded)) == payload
    if isinstance(value, AgentAck | Command | Ack | Done | Tick | dict) and topic.template not in (
        "agent/{i}/telemetry",
        "agent/{i}/status",
    ):
        assert decoded == value


def test_a_liveliness_token_has_no_codec() -> None:
    assert set(SAMPLES) == {t.template for t in TOPICS if t.codec is not None}
    with pytest.raises(TypeError, match="no payload"):
        topics.ALIVE.encode(None)


def test_telemetry_bytes_are_the_agents() -> None:
    # the exact payload an agent sends (key order, compact separators, inf n_i as null)
    payload = encode_telemetry(**TELEMETRY_FIELDS)
    assert payload == (
        b'{"version":1,"robot":7,"step":3,"position":[0.5,0.5],"position_ned_m":[50.0,50.0],'
        b'"time_boot_ms":1200,"target":[0.6,0.5],"setpoint":[0.55,0.5],"hold":null,'
        b'"progress":0.25,"progress_next":0.5,"v":0.1,"o":0.0,"o_local":0.0,"v_lim":0.2,'
        b'"n_i":null,"d_i":0.125,"e_i":0.0625,"cell":{"center":[0.5,0.5],"radius":0.25,'
        b'"vertices":[[0.25,0.25],[0.75,0.25],[0.75,0.75],[0.25,0.75]],'
        b'"area":0.19634954084936207,"centroid":[0.5,0.5]},"neighbours":2,"flood_known":3,'
        b'"step_s":0.002,"rx_latency_ms":[1.25],"counters":{"steps":3},'
        b'"link":{"positions":4},"autopilot":{"phase":"running"}}'
    )
    t = topics.TELEMETRY.decode(topics.telemetry(S, 7), payload)
    assert isinstance(t, Telemetry)
    assert (t.robot, t.step, t.progress, t.v, t.e_i, t.d_i, t.cell) == (
        7, 3, 0.25, 0.1, 0.0625, 0.125, CELL
    )  # fmt: skip


def test_telemetry_on_another_robots_key_is_refused() -> None:
    payload = encode_telemetry(**TELEMETRY_FIELDS)
    with pytest.raises(ValueError, match="robot must match the key"):
        topics.TELEMETRY.decode(topics.telemetry(S, 8), payload)


# ----------------------------------------------------------------------------------------
# docs/topics.md


def test_docs_topics_md_is_current() -> None:
    # python -m agent.net.topics
    assert topics.DOCS_PATH.read_text() == topics_markdown()


def test_the_table_has_a_row_per_topic_with_its_roles() -> None:
    rows = [line for line in topics_markdown().splitlines() if line.startswith("| `swarm/")]
    assert len(rows) == len(TOPICS)
    assert rows[6].startswith(
        "| `swarm/<s>/agent/<i>/telemetry` | agent i -> ground station, recorder | "
        "JSON, agent/codec/telemetry.py | `cvt_swarm.Telemetry` |"
    )


def test_main_writes_the_table_and_refuses_bad_arguments(tmp_path: Path) -> None:
    out = tmp_path / "topics.md"
    assert topics.main([str(out)]) == 0
    assert out.read_text() == topics_markdown()
    assert topics.main(["a", "b"]) == 2
    assert topics.main([str(tmp_path / "missing" / "t.md")]) == 2
