"""agent.runtime.loop.AgentRuntime fed events directly, with a fake vehicle link, publishers
that record and a fake clock: what it drops and counts, adopts, steps, sends and holds (no
Zenoh session, no process, no sleep)."""

from __future__ import annotations

import json
from dataclasses import replace

import zenoh
from fakes import FakeClock, FakeVehicle, RecordingPublishers, corridor_spec

from agent.codec.mission import (
    MissionSpec,
    TimeMode,
    encode_mission,
    mission_to_dict,
    waypoints_to_list,
    with_plan,
)
from agent.codec.plan_seal import PlanSigner, mission_tag
from agent.codec.wire import (
    Tick,
    decode_message,
    decode_message_plan,
    encode_batch,
    encode_batch_messages,
    encode_message,
    encode_tick,
)
from agent.core import controller
from agent.core.controller import initial_message, initial_state
from agent.core.messages import RobotMessage
from agent.core.plan import Plan, append
from agent.core.safety import Hold
from agent.core.units import to_ned_m
from agent.net import topics
from agent.net.counters import Counters
from agent.net.events import EVENT_LIMIT, Event
from agent.net.inbox import InboxMode
from agent.net.topics import AgentAck, Command, decode_agent_ack, encode_command
from agent.runtime.loop import AgentConfig, AgentRuntime
from agent.runtime.pacing import LockstepPacer, RealtimePacer

S = "s1"
ROBOT = 1
SCALE_M = 100.0  #: corridor_spec's metres per normalised unit
#: robot 1 at normalised (0.25, 0), 25 m east: exact in binary, so positions compare exactly
POS_NED = (0.0, 25.0, 0)
BLOCK = zenoh.CongestionControl.BLOCK
DROP = zenoh.CongestionControl.DROP


class Robot:
    """Robot 1 of 3 with its fakes; ``events`` go in as Zenoh would hand them over."""

    def __init__(self, inbox: InboxMode = InboxMode.RELAYED) -> None:
        self.clock = FakeClock()
        self.vehicle = FakeVehicle(pos=POS_NED, last_heard_monotonic=self.clock.monotonic_s)
        self.pubs = RecordingPublishers()
        self.logs: list[str] = []
        cfg = AgentConfig(ROBOT, S, "udpin:127.0.0.1:0", 1, inbox=inbox)
        self.rt = AgentRuntime(cfg, self.vehicle, self.logs.append, self.pubs, self.clock)

    def now(self) -> float:
        return self.clock.monotonic_s

    def event(self, kind: str, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        self.rt.on_event(Event(kind, key, payload, attachment), self.now())

    def mission(self, spec: MissionSpec, kind: str = "mission") -> None:
        key = topics.mission(S) if kind == "mission" else topics.agent_mission(S, ROBOT)
        self.event(kind, key, encode_mission(spec))

    def command(self, name: str, cid: int | None, at_unix_s: float | None = None) -> None:
        payload = encode_command(Command(name, "operator", at_unix_s, cid))
        self.event("cmd", topics.cmd(S, name), payload)

    def tx(self) -> list[tuple[bytes, bytes | None]]:
        return self.pubs.puts(topics.tx(S, ROBOT))

    def telemetry(self) -> list[dict]:
        return [json.loads(p) for p, _ in self.pubs.puts(topics.telemetry(S, ROBOT))]

    def acks(self) -> list[AgentAck]:
        key = topics.agent_ack(S, ROBOT)
        return [decode_agent_ack(key, p) for p, _ in self.pubs.puts(key)]


def _dict(spec: MissionSpec | None) -> dict | None:
    """A mission as plain data (MissionSpec holds numpy arrays: no ==)."""
    return None if spec is None else mission_to_dict(spec)


def _neighbour(j: int, x: float, step: int = -1) -> RobotMessage:
    state = initial_state(j, corridor_spec().mission)
    return replace(initial_message(state, (x, 0.0)), step=step)


def test_only_the_status_and_ack_publishers_exist_before_a_mission() -> None:
    robot = Robot()
    assert {k: p.options for k, p in robot.pubs.by_key.items()} == {
        topics.agent_ack(S, ROBOT): {"congestion_control": BLOCK},
        topics.status(S, ROBOT): {},
    }


def test_malformed_payloads_are_dropped_and_counted() -> None:
    robot = Robot()
    robot.event("mission", topics.mission(S), b'{"format": "not a mission"')
    robot.event("cmd", topics.cmd(S, "pause"), b"pause!")
    robot.event("cmd", topics.cmd(S, "pause"), encode_command(Command("abort")))  # key != cmd
    robot.event("clock", topics.clock(S), b"\x00tick")
    robot.event("heard", topics.rx(S, ROBOT), b"\x01\x02")
    assert robot.rt.counters == Counters(
        mission_malformed=1, cmd_malformed=2, clock_malformed=1, rx_malformed=1
    )
    assert (robot.rt.spec, robot.rt.pacer, robot.rt.orders) == (None, None, None)
    assert robot.vehicle.control == [] and robot.tx() == []
    assert robot.logs[-1].startswith("dropped a malformed mission: ")
    # a mission after all that is taken as if nothing had happened
    robot.mission(corridor_spec())
    assert _dict(robot.rt.spec) == _dict(corridor_spec())
    assert robot.rt.counters.mission_malformed == 1


def test_a_mission_is_adopted_once() -> None:
    robot = Robot()
    spec = corridor_spec()
    robot.mission(spec)
    rt = robot.rt
    pacer, state = rt.pacer, rt.state
    assert isinstance(pacer, LockstepPacer) and state == initial_state(ROBOT, spec.mission)
    assert robot.vehicle.control == [(False, False)]  # no arming, one setpoint per step
    assert robot.pubs.by_key[topics.tx(S, ROBOT)].options == {
        "congestion_control": BLOCK,
        "express": False,
    }
    assert robot.pubs.by_key[topics.telemetry(S, ROBOT)].options == {"congestion_control": BLOCK}
    robot.mission(spec)  # the same again (the queryable's reply after the put): nothing new,
    assert robot.acks() == [AgentAck(ROBOT, 0)]  # but the robot says where it stands
    robot.mission(replace(spec, period_s=0.2))  # another mission while one runs: refused
    assert _dict(rt.spec) == _dict(spec) and rt.pacer is pacer and rt.state is state
    assert rt.counters == Counters(mission_rejected=1) and len(robot.acks()) == 1
    assert robot.vehicle.control == [(False, False)]  # the publishers were declared once, too


def test_a_mission_for_another_swarm_or_size_or_a_direct_lockstep_is_refused() -> None:
    for spec, inbox in (
        (corridor_spec(swarm="other"), InboxMode.RELAYED),
        (corridor_spec(n=1), InboxMode.RELAYED),  # robot 1 is not in a swarm of 1
        (corridor_spec(TimeMode.LOCKSTEP), InboxMode.DIRECT),
    ):
        robot = Robot(inbox)
        robot.mission(spec)
        assert robot.rt.spec is None and robot.rt.counters == Counters(mission_rejected=1)
    robot = Robot(InboxMode.DIRECT)
    robot.mission(corridor_spec(TimeMode.REALTIME))
    assert isinstance(robot.rt.pacer, RealtimePacer)
    assert robot.pubs.by_key[topics.tx(S, ROBOT)].options == {
        "congestion_control": DROP,
        "express": True,
    }
    assert robot.vehicle.control == [(False, True)]  # realtime: the setpoint stream goes on


def test_a_revision_of_the_running_mission_updates_the_plan_and_is_acknowledged() -> None:
    robot = Robot()
    spec = corridor_spec()
    robot.mission(spec)
    pacer = robot.rt.pacer
    traj = spec.mission.trajectory
    plan = append(Plan(0, traj), traj.waypoints[-1])
    robot.mission(with_plan(spec, plan.revision, plan.trajectory))
    assert _dict(robot.rt.spec) == _dict(with_plan(spec, 1, plan.trajectory))
    assert robot.rt.pacer is pacer
    assert robot.acks() == [AgentAck(ROBOT, 1)]
    assert robot.rt.counters == Counters()


def test_a_flooded_revision_is_adopted_only_with_the_mission_servers_seal() -> None:
    """agent.codec.plan_seal: a neighbour (robot 3, compromised) floods revision 2^32 - 1,
    unsealed or sealed by another key: refused and counted, not acknowledged; the server's
    own revisions, flooded or sent, are adopted and acknowledged as before."""
    server, other = PlanSigner(), PlanSigner()
    spec = replace(corridor_spec(), plan_key=server.public_key)
    robot = Robot()
    robot.mission(spec)
    traj = spec.mission.trajectory

    def flood(plan: Plan) -> None:
        payload = encode_batch(-1, [encode_message(_neighbour(0, -0.25), plan)])
        robot.event("heard", topics.rx(S, ROBOT), payload)

    forged = append(Plan(2**32 - 2, traj), traj.waypoints[-1])
    flood(forged)
    flood(replace(forged, seal=other.seal(S, forged)))
    assert (robot.rt.spec.revision, robot.rt.counters.plan_unsealed, robot.acks()) == (0, 2, [])
    one = append(Plan(0, traj), traj.waypoints[-1])
    flood(replace(one, seal=server.seal(S, one)))  # the server's, from a neighbour
    assert robot.rt.spec.revision == 1 and robot.acks() == [AgentAck(ROBOT, 1)]
    two = append(one, traj.waypoints[-2])
    robot.mission(with_plan(spec, 2, two.trajectory, server.seal(S, two)))  # sent to all
    assert robot.rt.spec.revision == 2 and robot.acks()[1:] == [AgentAck(ROBOT, 2)]
    assert robot.rt.counters.plan_unsealed == 2


def test_a_command_of_another_mission_is_dropped_as_a_replay() -> None:
    """Command ids restart with every mission server: an abort recorded in an earlier run
    names that run's mission (agent.codec.plan_seal.mission_tag) and is not obeyed here."""
    this, earlier = PlanSigner(), PlanSigner()
    robot = Robot()
    robot.mission(replace(corridor_spec(), plan_key=this.public_key))
    recorded = Command("abort", "operator", id=9, mission=mission_tag(earlier.public_key))
    robot.event("cmd", topics.cmd(S, "abort"), encode_command(recorded))
    assert robot.rt.orders is not None and not robot.rt.orders.aborted
    assert (robot.rt.counters.cmd_stale, robot.acks()) == (1, [])
    genuine = replace(recorded, mission=mission_tag(this.public_key))
    robot.event("cmd", topics.cmd(S, "abort"), encode_command(genuine))
    assert robot.rt.orders.aborted and [a.cmd for a in robot.acks()] == ["abort"]


def test_a_stop_of_another_mission_is_dropped_and_before_any_mission_taken() -> None:
    """``stop`` has no id but names its mission like the other commands: a stop recorded in
    an earlier run (or naming none) does not end this one; before its mission a robot has
    no run to tell it by and stops on any."""
    this, earlier = PlanSigner(), PlanSigner()
    robot = Robot()
    robot.mission(replace(corridor_spec(), plan_key=this.public_key))
    for tag in (mission_tag(earlier.public_key), ""):
        robot.event("cmd", topics.cmd(S, "stop"), encode_command(Command("stop", "x", mission=tag)))
    assert (robot.rt.stop_reason, robot.rt.counters.cmd_stale) == (None, 2)
    genuine = Command("stop", "mission ended", mission=mission_tag(this.public_key))
    robot.event("cmd", topics.cmd(S, "stop"), encode_command(genuine))
    assert robot.rt.stop_reason == "mission ended"
    waiting = Robot()
    waiting.event("cmd", topics.cmd(S, "stop"), encode_command(replace(genuine, reason="early")))
    assert (waiting.rt.stop_reason, waiting.rt.counters.cmd_stale) == ("early", 0)


def test_a_lockstep_step_publishes_one_tx_and_sends_one_target() -> None:
    robot = Robot()
    spec = corridor_spec()
    robot.mission(spec)
    assert not robot.rt.step_if_due(robot.now())  # step -1: the announcement only
    own = initial_message(initial_state(ROBOT, spec.mission), (0.25, 0.0))
    assert [decode_message_plan(p) for p, _ in robot.tx()] == [(own, None)]  # no plan flooded
    assert robot.tx()[0][1] == robot.clock.time_ns().to_bytes(8, "little")
    assert robot.vehicle.targets == []
    # tick 0, and the relay's batch of step -1 (our own announcement among them)
    robot.event("clock", topics.clock(S), encode_tick(Tick(0)))
    inbox = [_neighbour(0, -0.25), own, _neighbour(2, 0.75)]
    robot.event("heard", topics.rx(S, ROBOT), encode_batch_messages(-1, inbox))
    robot.clock.advance(0.5)
    assert robot.rt.step_if_due(robot.now())
    out = controller.step(initial_state(ROBOT, spec.mission), (0.25, 0.0), inbox, spec.mission)
    tx = robot.tx()
    assert len(tx) == 2 and decode_message(tx[1][0]) == out.message
    north_m, east_m = to_ned_m(out.target, SCALE_M)
    assert robot.vehicle.targets == [(north_m, east_m, -10.0, 0)]  # stamped k T = 0 ms
    assert robot.rt.state == out.state
    (telemetry,) = robot.telemetry()
    assert (telemetry["step"], telemetry["target"], telemetry["time_boot_ms"]) == (
        0,
        list(out.target),
        0,
    )
    assert telemetry["counters"] == Counters(steps=1).as_dict()
    assert not robot.rt.step_if_due(robot.now())  # no second step without a tick
    assert len(robot.tx()) == 2 and len(robot.vehicle.targets) == 1


def test_ticks_it_could_not_serve_are_counted_once_as_skipped_steps() -> None:
    """Ticks 1, 2 and 3 come before step 1 could be taken (a stall of this process): step 3
    is taken, and steps 1 and 2 are counted once (the pacer counted them too: 4)."""
    robot = Robot()
    spec = corridor_spec()
    robot.mission(spec)
    robot.rt.step_if_due(robot.now())
    robot.event("clock", topics.clock(S), encode_tick(Tick(0)))
    batch = encode_batch_messages(-1, [_neighbour(0, -0.25), _neighbour(2, 0.75)])
    robot.event("heard", topics.rx(S, ROBOT), batch)
    assert robot.rt.step_if_due(robot.now())  # step 0
    for k in (1, 2, 3):
        robot.event("clock", topics.clock(S), encode_tick(Tick(k)))
    robot.vehicle.pos = (0.0, 25.0, 3 * spec.period_ms)
    batch = encode_batch_messages(2, [_neighbour(0, -0.25, 2), _neighbour(2, 0.75, 2)])
    robot.event("heard", topics.rx(S, ROBOT), batch)
    assert robot.rt.step_if_due(robot.now())
    assert (robot.rt.state.step, robot.rt.counters.skipped_steps) == (4, 2)


def test_foreign_senders_are_counted_and_left_out_of_the_inbox() -> None:
    robot = Robot()
    robot.mission(corridor_spec())
    robot.rt.step_if_due(robot.now())
    batch = [_neighbour(0, -0.25), replace(_neighbour(2, 0.75), sender=7)]
    robot.event("heard", topics.rx(S, ROBOT), encode_batch_messages(-1, batch))
    assert robot.rt.counters.rx_foreign == 1
    assert isinstance(robot.rt.pacer, LockstepPacer)
    assert robot.rt.pacer.batches == {-1: [batch[0]]}


def test_pause_is_the_cores_hold_input_and_is_acknowledged() -> None:
    robot = Robot()
    spec = corridor_spec()
    robot.command("pause", 4)  # ahead of the mission: kept until it comes
    assert robot.acks() == []
    robot.mission(spec)
    assert robot.acks() == [AgentAck(ROBOT, 0, 4, "pause", True, "")]
    robot.rt.step_if_due(robot.now())
    robot.event("clock", topics.clock(S), encode_tick(Tick(0)))
    inbox = [_neighbour(0, -0.25), _neighbour(2, 0.75)]
    robot.event("heard", topics.rx(S, ROBOT), encode_batch_messages(-1, inbox))
    assert robot.rt.step_if_due(robot.now())
    state = initial_state(ROBOT, spec.mission)
    held = controller.step(state, (0.25, 0.0), inbox, spec.mission, None, True)
    flying = controller.step(state, (0.25, 0.0), inbox, spec.mission)
    assert (held.state.progress, flying.state.progress) == (0.0, 1 / 12)  # the region stays
    assert decode_message(robot.tx()[-1][0]) == held.message and robot.rt.state == held.state
    assert robot.telemetry()[-1]["progress_next"] == 0.0


def test_a_full_event_queue_turns_away_ticks_counted_but_never_a_command() -> None:
    """The loop fell EVENT_LIMIT events behind: the next ticks are dropped and counted (they
    come again), the operator's stop is kept."""
    robot = Robot()
    for _ in range(EVENT_LIMIT + 2):  # as Zenoh's callbacks queue them
        robot.rt.queue.put(Event("clock", topics.clock(S), b"not a tick"))
    stop = Command("stop", "operator", None, None)
    robot.rt.queue.put(Event("cmd", topics.cmd(S, "stop"), encode_command(stop)))
    robot.rt.handle_queued(robot.now())
    c = robot.rt.counters
    assert (c.events_dropped, c.clock_malformed, robot.rt.stop_reason) == (2, EVENT_LIMIT,
                                                                           "operator")  # fmt: skip


def test_abort_holds_the_vehicle_where_it_is() -> None:
    robot = Robot()
    robot.mission(corridor_spec())
    robot.vehicle.pos = (0.0, 25.0, 1234)
    robot.command("abort", 9)
    assert robot.vehicle.holds == [1234]
    assert robot.acks() == [AgentAck(ROBOT, 0, 9, "abort", True, "")]
    robot.command("resume", 10)
    assert robot.acks()[-1] == AgentAck(ROBOT, 0, 10, "resume", False, "the mission was aborted")
    robot.command("stop", None)
    assert robot.rt.stop_reason == "operator"


def test_a_late_starter_hearing_only_announcements_steps_from_its_step_0_state() -> None:
    """Realtime, the start 0.8 s ago (T = 0.25 s): its first step is a period > 3, and its
    neighbours have not stepped either (only their announcements, step -1, are heard).  It
    steps, from its own step-0 state (what they announce), instead of waiting for a stepped
    neighbour (which held half of an e2e swarm through a waypoint revision)."""
    robot = Robot()
    spec = corridor_spec(TimeMode.REALTIME, period_s=0.25)
    robot.mission(spec, kind="teleop")
    robot.command("start", None, at_unix_s=robot.clock.time() - 0.8)
    announced = [_neighbour(0, -0.25), _neighbour(2, 0.75)]
    robot.event("heard", topics.rx(S, ROBOT), encode_batch_messages(-1, announced))
    stepped = []
    for _ in range(4):  # half a period each: the announcements stay fresh (hold_s = 2 T)
        robot.clock.advance(0.125)
        stepped.append(robot.rt.step_if_due(robot.now()))
    assert any(stepped) and robot.rt.state.step > 4 and robot.rt.state.progress > 0.0
    assert not any("hearing nobody" in line for line in robot.logs)


def test_realtime_holds_while_the_vehicle_is_silent_and_counts_the_late_step() -> None:
    robot = Robot()  # vehicle_timeout_s 3 s, zenoh_timeout_s 5 s (the defaults)
    spec = corridor_spec(TimeMode.REALTIME, period_s=0.25)
    robot.mission(spec, kind="teleop")
    robot.command("start", 1)  # step 0 now (no time given)
    t0 = robot.now()
    assert robot.rt.step_if_due(t0)  # started: the announcement, then step 0
    assert len(robot.tx()) == 2 and len(robot.vehicle.targets) == 1
    # joined on a teleoperated revision: it floods the plan on its broadcasts
    plans = [decode_message_plan(p)[1] for p, _ in robot.tx()]
    flooded = [(p.revision, waypoints_to_list(p.trajectory)) for p in plans if p is not None]
    assert flooded == [(0, waypoints_to_list(spec.mission.trajectory))] * 2
    robot.rt.watch_links(t0)
    assert robot.rt.hold is None
    robot.clock.advance(3.5)  # the vehicle said nothing for 3.5 s; Zenoh (the start) 3.5 s
    robot.rt.watch_links(robot.now())
    assert robot.rt.hold is Hold.VEHICLE and robot.rt.counters.holds == 1
    assert robot.vehicle.holds == [3500]  # the position as setpoint, at once
    # woken 3.25 s after step 1 was due: it steps once, on the current period (14), periods
    # 1..13 skipped (agent.runtime.pacing: its message then has the age it has)
    assert robot.rt.step_if_due(robot.now())
    assert robot.vehicle.targets[-1] == (0.0, 25.0, -10.0, 3500)  # holding: where it is
    c = robot.rt.counters
    assert (robot.rt.state.step, c.steps, c.deadline_missed, c.skipped_steps) == (15, 2, 0, 13)
    robot.vehicle.last_heard_monotonic = robot.now()
    robot.rt.watch_links(robot.now())
    assert robot.rt.hold is None and robot.rt.counters.holds == 1
    robot.clock.advance(0.25)
    robot.rt.watch_links(robot.now())
    assert robot.rt.step_if_due(robot.now())
    assert robot.vehicle.targets[-1][:2] != (0.0, 25.0)  # flying the mission again
    assert (robot.rt.state.step, c.skipped_steps) == (16, 13)  # step 15, the next period
    robot.clock.advance(5.25)  # now Zenoh too is silent; the vehicle first
    robot.vehicle.last_heard_monotonic = robot.now()
    robot.rt.watch_links(robot.now())
    assert robot.rt.hold is Hold.ZENOH and robot.rt.counters.holds == 2
