"""groundstation.operator.mission_server.MissionServer fed operator requests as bytes, with a
publish function that records and a fake clock: the replies, the revisions sent (to whom), the
commands and their ids, and what a late joiner is told (no Zenoh session)."""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Any

from fakes import FakeClock, corridor_spec

from agent.codec.mission import (
    MissionSpec,
    decode_mission,
    mission_to_dict,
    waypoints_to_list,
)
from agent.codec.plan_seal import mission_tag, sealed_by
from agent.core.controller import Method
from agent.core.plan import Plan
from agent.net import topics
from agent.net.events import Event
from agent.net.topics import Command, decode_command
from agent.runtime.orders import decode_standing
from groundstation.operator.mission_server import ABORT_GRACE_S, MissionServer

S = "s1"


class Server:
    def __init__(self, spec: MissionSpec | None = None, held: bool = False) -> None:
        self.clock = FakeClock()
        self.puts: list[tuple[str, bytes]] = []
        self.logs: list[str] = []
        self.changes: list[MissionSpec] = []
        self.server = MissionServer(
            lambda key, payload: self.puts.append((key, payload)),
            S,
            self.logs.append,
            spec,
            held=held,
            on_change=self.changes.append,
            clock=self.clock,
        )

    def ask(self, **request: Any) -> dict[str, Any]:
        return json.loads(self.server.answer(json.dumps(request).encode()))

    def keys(self) -> list[str]:
        return [key for key, _ in self.puts]

    def commands(self) -> list[Command]:
        return [decode_command(k, p) for k, p in self.puts if "/cmd/" in k]


def _waypoints(spec: MissionSpec) -> list[dict[str, Any]]:
    return waypoints_to_list(spec.mission.trajectory)


def test_bad_requests_get_a_reason_and_change_nothing() -> None:
    s = Server()
    for raw, error in (
        (b"nope", "request: not JSON: Expecting value: line 1 column 1 (char 0)"),
        (b"[1]", "request: must be a JSON object"),
        (b'{"op": "fly"}', "unknown request 'fly'"),
        (b'{"op": "get"}', "no mission loaded yet (swarm gs mission load FILE)"),
        (
            b'{"op": "command", "cmd": "start"}',
            "no mission loaded yet (swarm gs mission load FILE)",
        ),
    ):
        assert json.loads(s.server.answer(raw)) == {"ok": False, "error": error}
    assert s.puts == [] and s.server.spec is None and s.server.mission_reply() is None
    assert s.server.malformed == 0  # each one named by a check


def test_the_first_load_becomes_revision_0_and_goes_to_every_robot() -> None:
    s = Server()
    spec = corridor_spec()
    data = mission_to_dict(spec) | {"revision": 7}  # the file's revision does not count
    reply = s.ask(op="load", mission=data)
    assert reply["ok"] and reply["revision"] == 0 and reply["mission"] == mission_to_dict(spec)
    assert s.keys() == [topics.mission(S)]
    sent = decode_mission(s.puts[0][1])
    assert mission_to_dict(replace(sent, plan_key=b"", plan_seal=b"")) == mission_to_dict(spec)
    assert sealed_by(sent.plan_key, S, Plan(0, spec.mission.trajectory, sent.plan_seal))
    assert s.server.mission_reply() == (s.puts[0][1], None)  # no standing commands yet
    assert [c.revision for c in s.changes] == [0]
    other = mission_to_dict(corridor_spec(swarm="s2"))
    assert s.ask(op="load", mission=other) == {
        "ok": False,
        "error": "the mission is for swarm 's2', this is 's1'",
    }
    assert len(s.puts) == 1


def test_get_describes_the_mission() -> None:
    s = Server(corridor_spec())
    s.server.on_event(Event("alive", topics.alive(S, "agent", 2), b""))
    s.server.on_event(Event("alive", topics.alive(S, "agent", 0), b""))
    s.server.on_event(Event("alive", topics.alive(S, "agent", 2), b"", deleted=True))
    s.server.on_event(Event("telemetry", topics.telemetry(S, 1), b'{"progress": 2.5}'))
    s.server.on_event(Event("telemetry", topics.telemetry(S, 0), b"not json"))  # ignored
    s.server.on_event(Event("telemetry", topics.telemetry(S, 2), b'{"progress": NaN}'))
    assert s.server.progress == {1: 2.5}
    assert s.ask(op="get") == {
        "ok": True,
        "revision": 0,
        "state": "running",
        "held": False,
        "current_waypoint": 3,  # sigma 2.5: heading to waypoint 3
        "alive": [0],
        "last_command": {},
        "teleop_targets": None,
        "mission": mission_to_dict(corridor_spec()),
    }
    assert s.puts == []


def test_a_waypoint_edit_is_a_new_revision_sent_once() -> None:
    s = Server(corridor_spec())
    before = _waypoints(corridor_spec())
    reply = s.ask(op="waypoint_add", center=[9.0, 0.5], scale=0.5)
    assert (reply["ok"], reply["revision"], reply["targets"]) == (True, 1, None)
    added = {
        "center": [9.0, 0.5],
        "angle_rad": before[-1]["angle_rad"],
        "shape": [[0.5 * x, 0.5 * y] for x, y in before[-1]["shape"]],
    }
    assert reply["mission"]["waypoints"] == [*before, added]
    assert s.keys() == [topics.mission(S)]
    sent = decode_mission(s.puts[0][1])
    assert sent.revision == 1 and _waypoints(sent) == [*before, added]
    # clear after the new one's predecessor: revision 2, the old list again
    reply = s.ask(op="clear_after", index=len(before) - 1)
    assert reply["revision"] == 2 and reply["mission"]["waypoints"] == before
    assert [decode_mission(p).revision for _, p in s.puts] == [1, 2]
    assert [c.revision for c in s.changes] == [1, 2]


def test_edits_that_break_a_rule_are_refused_and_not_sent() -> None:
    s = Server(corridor_spec())
    s.server.on_telemetry(0, 2.5)  # heading to waypoint 3
    assert s.ask(op="clear_after", index=2) == {
        "ok": False,
        "error": "cannot remove waypoint 3: the swarm has passed or is approaching waypoint 3",
    }
    assert s.ask(op="waypoint_add", center=[1, 2], scale=0) == {
        "ok": False,
        "error": "--scale must be a positive number, got 0",
    }
    assert s.ask(op="clear_after", index="2")["error"] == "clear-after: INDEX must be an integer"
    assert s.ask(op="waypoint_add", center=[1, 2], to=[3])["error"] == "--to: robot ids in 0..2"
    assert s.puts == [] and s.server.spec.revision == 0  # type: ignore[union-attr]
    baseline = Server(corridor_spec(method=Method.LLOYD))
    assert baseline.ask(op="waypoint_add", center=[1, 2])["error"].startswith(
        "waypoint edits need the proposed method"
    )


def test_a_teleoperated_revision_goes_to_the_robots_named_or_the_lowest_live_ones() -> None:
    s = Server(corridor_spec())
    reply = s.ask(op="waypoint_add", center=[9.0, 0.0], to=[2, 0, 2])
    assert (reply["targets"], reply["teleop_targets"]) == ([0, 2], [0, 2])
    assert s.keys() == [topics.agent_mission(S, 0), topics.agent_mission(S, 2)]
    assert s.puts[0][1] == s.puts[1][1] and decode_mission(s.puts[0][1]).revision == 1
    for i in (1, 2):
        s.server.on_alive(topics.alive(S, "agent", i), False)
    assert s.ask(op="waypoint_add", center=[9.5, 0.0], to=[0])["error"] == (
        "--to: robot(s) [0] not alive"
    )
    reply = s.ask(op="waypoint_add", center=[9.5, 0.0], teleop=1)
    assert reply["targets"] == [1] and s.keys()[2:] == [topics.agent_mission(S, 1)]


def test_every_revision_is_sealed_by_the_one_key_in_the_mission() -> None:
    """agent.codec.plan_seal: what robots check a flooded revision with."""
    s = Server(corridor_spec())
    s.ask(op="waypoint_add", center=[9.0, 0.0], to=[0])
    s.ask(op="waypoint_add", center=[9.5, 0.0])
    sent = [decode_mission(p) for _, p in s.puts]
    assert [m.revision for m in sent] == [1, 2] and sent[0].plan_key == sent[1].plan_key
    for m in sent:
        plan = Plan(m.revision, m.mission.trajectory, m.plan_seal)
        assert sealed_by(m.plan_key, S, plan)
        assert not sealed_by(m.plan_key, "other", plan)  # bound to the swarm
        assert not sealed_by(m.plan_key, S, replace(plan, revision=2**32 - 1))  # and revision
    assert s.server.mission_reply()[0] == s.puts[-1][1]  # late joiners: sealed too
    assert Server(corridor_spec()).server.spec.plan_key != sent[0].plan_key  # one per server


def test_commands_get_ids_and_stand_for_late_joiners() -> None:
    s = Server(corridor_spec())
    reply = s.ask(op="command", cmd="start")
    assert (reply["cmd_id"], reply["state"]) == (1, "running")
    tag = mission_tag(s.server.spec.plan_key)  # this mission's, not another run's
    assert len(tag) == 16
    assert s.commands() == [Command("start", "operator", s.clock.wall_s + 0.3, 1, tag)]
    reply = s.ask(op="command", cmd="pause")
    assert (reply["cmd_id"], reply["state"], reply["last_command"]) == (
        2,
        "paused",
        {"cmd": "pause", "id": 2},
    )
    mission = s.server.mission_reply()
    assert mission is not None
    standing = decode_standing(S, mission[1])
    assert [(c.name, c.id) for c in standing] == [("start", 1), ("pause", 2)]
    s.ask(op="command", cmd="resume")
    mission = s.server.mission_reply()
    assert mission is not None and [c.name for c in decode_standing(S, mission[1])] == ["start"]
    assert [(c.name, c.id) for c in s.commands()] == [("start", 1), ("pause", 2), ("resume", 3)]
    assert s.ask(op="command", cmd="land")["error"] == (
        "unknown command 'land' (one of start, pause, resume, abort)"
    )


def test_abort_is_final_and_ends_after_the_grace() -> None:
    s = Server(corridor_spec())
    assert s.ask(op="command", cmd="abort")["state"] == "aborted"
    assert not s.server.ended()
    s.clock.advance(ABORT_GRACE_S)
    assert not s.server.ended()  # only once more than the grace went by
    s.clock.advance(0.125)
    assert s.server.ended()
    for request in ({"op": "command", "cmd": "resume"}, {"op": "waypoint_add", "center": [1, 2]}):
        assert s.ask(**request) == {"ok": False, "error": "the mission was aborted"}
    assert [c.name for c in s.commands()] == ["abort"]


def test_held_the_mission_waits_for_start_and_starts_as_ordered() -> None:
    s = Server(corridor_spec(), held=True)
    s.server.announce()
    assert s.server.mission_reply() is None and s.puts == []  # nobody gets it yet
    s.server.on_telemetry(0, 2.5)
    assert s.ask(op="get")["current_waypoint"] == 0  # deployed on waypoint 0 until the start
    reply = s.ask(op="command", cmd="pause")
    assert (reply["cmd_id"], reply["state"], reply["held"]) == (None, "paused", True)
    assert s.ask(op="waypoint_add", center=[9.0, 0.0])["revision"] == 1
    assert s.puts == []  # a revision while held is kept, not sent
    reply = s.ask(op="command", cmd="start")
    assert (reply["cmd_id"], reply["held"], reply["state"]) == (2, False, "paused")
    assert s.keys() == [topics.mission(S), topics.cmd(S, "pause"), topics.cmd(S, "start")]
    assert decode_mission(s.puts[0][1]).revision == 1
    assert [(c.name, c.id) for c in s.commands()] == [("pause", 1), ("start", 2)]
    mission = s.server.mission_reply()
    assert mission is not None and mission[0] == s.puts[0][1]
