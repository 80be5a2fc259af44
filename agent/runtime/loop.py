"""One robot's process: the core step (``agent.core.controller.step``, unchanged) between its
Zenoh links (mission, neighbours, clock, commands, telemetry) and its MAVLink vehicle.

Two independent choices, each made once, as an object, not as ``if``s through the loop:

* where neighbours' messages come from, an :class:`agent.net.inbox.InboxSource`: the relay's rx
  batches (simulation) or every robot's tx heard directly (real radios);
* when to step, an :class:`agent.runtime.pacing.Pacer` chosen by the mission's time mode: on
lockstep
  clock ticks, or every wall-clock period T.

Zenoh callbacks only enqueue (:mod:`agent.net.events`); decoding, stepping and publishing happen in
:meth:`AgentRuntime.run`'s loop.  Every target goes through :mod:`agent.core.safety` (geofence, step
limit) before it reaches the vehicle; in realtime, a silent vehicle or Zenoh link makes the
robot hold its position (lockstep needs no hold: without clock ticks nothing is sent).  Every
payload that does not decode is dropped and counted; the counters go out with the telemetry.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import zenoh

from agent.codec.control import ControlError
from agent.codec.mission import (
    MissionError,
    MissionSpec,
    TimeMode,
    decode_mission,
    same_but_plan,
    with_plan,
)
from agent.codec.plan_seal import mission_tag, sealed_by
from agent.codec.telemetry import encode_status, encode_telemetry
from agent.codec.wire import (
    WireError,
    decode_tick,
    encode_message,
)
from agent.core.controller import (
    Method,
    RobotState,
    StepOutput,
    initial_message,
    initial_state,
    step,
)
from agent.core.messages import RobotMessage
from agent.core.plan import Plan
from agent.core.plausibility import Screen
from agent.core.rejoin import rejoined_state
from agent.core.safety import (
    DEFAULT_MARGIN_R,
    DEFAULT_MAX_STEP_R,
    Fence,
    Hold,
    hold_reason,
    mission_fence,
    safe_target,
)
from agent.core.stuck import StuckWatch
from agent.core.units import from_ned_m, to_ned_m
from agent.net import topics
from agent.net.counters import Counters
from agent.net.events import (
    EVENT_LIMIT,
    Declared,
    Event,
    WakeQueue,
    reply_callback,
    sample_callback,
)
from agent.net.inbox import INBOX_SOURCES, InboxMode, screened
from agent.net.topics import AgentAck, decode_command, encode_agent_ack
from agent.net.zenoh_config import ZenohOptions
from agent.runtime.clock import Clock
from agent.runtime.orders import Orders, decode_standing
from agent.runtime.pacing import LockstepPacer, RealtimePacer, StepPlan

Log = Callable[[str], None]
Point = tuple[float, float]
#: the exit code of an agent whose robot is lost (its vehicle released, refused once flying,
#: or silent): the paper's failure, the swarm goes on without it (docs/failures.md)
EXIT_LOST = 3

#: how often the robot publishes its status (phase and counters) on ``.../agent/<i>/status``
STATUS_PERIOD_S = 1.0
#: realtime: the loop wakes at least this often, for the vehicle link's setpoint stream
VEHICLE_SERVICE_S = 0.1
#: what a full event queue (agent.net.events.EVENT_LIMIT) never drops: missions, commands
#: and waypoint revisions, each a change no later sample repeats.  Batches and ticks come
#: again (the relay repeats them while a step waits; realtime, the next supersedes)
KEPT_EVENTS = frozenset({"mission", "cmd", "teleop"})


@dataclass(frozen=True, slots=True)
class AgentConfig:
    """Everything one robot process is started with."""

    robot: int
    swarm: str
    vehicle_url: str
    system_id: int
    learn_system_id: bool = False  #: join the system of the first autopilot heard instead
    inbox: InboxMode = InboxMode.RELAYED
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    step_timeout_s: float = 5.0  #: lockstep: longest wait for the rx batch and the position
    mission_timeout_s: float = 0.0  #: give up without a mission after this; 0: wait for ever
    initial_repeat_s: float = 0.5  #: lockstep: re-announce the step -1 message until tick 0
    hold_periods: float = 2.0  #: realtime: a neighbour's message counts this many periods
    signing_key: str | None = None  #: MAVLink 2 signing key file (agent.mavlink.signing)
    signing_state: str | None = None  #: its timestamp file
    geofence_margin_m: float | None = None  #: around the region's box; None: the mission's r
    max_step_m: float | None = None  #: setpoint distance limit; None: 2 r of the mission
    zenoh_timeout_s: float = 5.0  #: realtime: hold after this long without any Zenoh input
    vehicle_timeout_s: float = 3.0  #: realtime: hold after this long without the vehicle
    #: the robot is lost (it leaves the mission, :data:`EXIT_LOST`) after this long without
    #: the vehicle, once it has been heard
    vehicle_lost_s: float = 10.0
    arm: bool = False  #: arm and switch to offboard / GUIDED itself (agent.mavlink.autopilot)
    #: the robot is lost as stuck (agent.core.stuck) when its vehicle, sent setpoints at
    #: least ``stuck_tolerance_r`` (of the mission's r) away, has not moved that far for
    #: this long of the vehicle's clock; 0: never
    stuck_s: float = 5.0
    stuck_tolerance_r: float = 0.01


class VehicleIO(Protocol):
    """What the runtime needs of ``agent.mavlink.link.VehicleLink``."""

    last_heard_monotonic: float | None  #: when the vehicle's last HEARTBEAT or position came

    def poll(self) -> None: ...
    def fileno(self) -> int: ...
    def position(self) -> tuple[float, float, int] | None: ...
    def down_m(self) -> float | None: ...
    def send_target(
        self, north_m: float, east_m: float, down_m: float, time_boot_ms: int
    ) -> None: ...
    def heartbeat_if_due(self, now_s: float) -> None: ...
    def service(self, now_s: float) -> None: ...
    def start_control(self, arm: bool, keepalive: bool) -> None: ...
    def hold_here(self, time_boot_ms: int) -> tuple[float, float, int] | None: ...
    def repeat_unanswered(self, now_s: float, period_ms: int) -> bool: ...
    def ready(self) -> bool: ...
    def autopilot_status(self) -> dict[str, object]: ...
    def close(self) -> None: ...


class Publisher(Protocol):
    """What the runtime does with a declared publisher (``zenoh.Publisher``)."""

    def put(self, payload: bytes, *, attachment: bytes | None = None) -> None: ...


class Publishers(Protocol):
    """Declares the runtime's publishers: :class:`SessionPublishers` on its Zenoh session
    (None: Zenoh's default)."""

    def declare(
        self,
        key: str,
        *,
        congestion_control: zenoh.CongestionControl | None = None,
        express: bool | None = None,
    ) -> Publisher: ...


@dataclass(frozen=True, slots=True)
class SessionPublishers:
    """Publishers declared on a Zenoh session."""

    session: zenoh.Session

    def declare(
        self,
        key: str,
        *,
        congestion_control: zenoh.CongestionControl | None = None,
        express: bool | None = None,
    ) -> Publisher:
        return self.session.declare_publisher(
            key, congestion_control=congestion_control, express=express
        )


# ----------------------------------------------------------------------------------------
# the robot


class AgentRuntime:
    """The robot process's loop: :meth:`run` on a Zenoh session; the vehicle link, the
    publishers and the clock are handed in (tests/agent/test_runtime_loop.py hands in fakes)."""

    def __init__(
        self,
        config: AgentConfig,
        link: VehicleIO,
        log: Log,
        publishers: Publishers,
        clock: Clock = time,
    ) -> None:
        self.config = config
        self.link = link
        self.log = log
        self.publishers = publishers
        self.clock = clock
        self.ack_pub = publishers.declare(
            topics.agent_ack(config.swarm, config.robot),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self.status_pub = publishers.declare(topics.status(config.swarm, config.robot))
        self.counters = Counters()
        self.queue = WakeQueue(EVENT_LIMIT, kept=KEPT_EVENTS)
        self.inbox_source = INBOX_SOURCES[config.inbox]()
        self.spec: MissionSpec | None = None
        self.mission_bytes: bytes | None = None
        self.state: RobotState | None = None
        #: neighbours' messages that move farther than possible are dropped (plausibility)
        self.screen: Screen | None = None
        #: age-aware neighbours: what the core remembers of them (``StepOutput.memory``)
        self.memory: tuple[RobotMessage, ...] = ()
        self.pacer: LockstepPacer | RealtimePacer | None = None
        self.stop_reason: str | None = None
        # the operator's pause / abort / plan (agent.runtime.orders)
        self.orders: Orders | None = None
        self._early_commands: list[topics.Command] = []  #: taken once the mission is there
        self._latencies_ms: list[float] = []
        self._next_initial_s = 0.0
        self._keep: list[Declared] = []  # Zenoh entities, alive as long as the loop
        self.fence: Fence | None = None  #: normalised, from the mission (agent.core.safety)
        self.max_step = math.inf  #: normalised
        self.hold: Hold | None = None
        self._zenoh_heard_s: float | None = None
        self._own_tx_key = topics.tx(config.swarm, config.robot)  #: our broadcasts' echo
        self._last_setpoint: Point | None = None
        self.stuck: StuckWatch | None = None  #: agent.core.stuck, in metres (NED)
        self._sent_ned_m: Point | None = None  #: the last setpoint sent, (north_m, east_m)
        self._stuck_reason: str | None = None
        self._joining_alone = False  #: restarted mid-mission, not stepping until it hears one
        self._last_tx: tuple[RobotMessage, float] | None = None  #: what it last broadcast, when

    # -- setup

    def _declare(self, session: zenoh.Session) -> None:
        c = self.config
        s = c.swarm
        q = self.queue
        self._keep.append(
            session.declare_subscriber(topics.mission(s), sample_callback(q, "mission"))
        )
        self._keep.append(session.declare_subscriber(topics.cmd_all(s), sample_callback(q, "cmd")))
        self._keep.append(  # teleoperated waypoints: a revision for this robot alone
            session.declare_subscriber(
                topics.agent_mission(s, c.robot), sample_callback(q, "teleop")
            )
        )
        self._keep.append(session.declare_subscriber(topics.clock(s), sample_callback(q, "clock")))
        self._keep.append(
            session.declare_subscriber(
                self.inbox_source.key(s, c.robot), sample_callback(q, "heard")
            )
        )
        # the token last: once it is visible, this robot hears everything addressed to it
        self._keep.append(session.liveliness().declare_token(topics.alive(s, "agent", c.robot)))
        self._query_mission(session)

    def _query_mission(self, session: zenoh.Session) -> None:
        session.get(
            topics.mission(self.config.swarm), reply_callback(self.queue, "mission"), timeout=5.0
        )

    def _publishers(self, spec: MissionSpec) -> None:
        c = self.config
        lockstep = spec.time_mode is TimeMode.LOCKSTEP
        # lockstep: nothing may be lost (determinism); realtime: stale state is worthless
        cc = zenoh.CongestionControl.BLOCK if lockstep else zenoh.CongestionControl.DROP
        self.tx_pub = self.publishers.declare(
            topics.tx(c.swarm, c.robot), congestion_control=cc, express=not lockstep
        )
        self.telemetry_pub = self.publishers.declare(
            topics.telemetry(c.swarm, c.robot), congestion_control=cc
        )

    # -- events

    def _on_mission(self, event: Event) -> None:
        try:
            spec = decode_mission(event.payload)
        except MissionError as exc:
            self.counters.mission_malformed += 1
            self.log(f"dropped a malformed mission: {exc}")
            return
        if self.spec is not None and self.orders is not None and same_but_plan(spec, self.spec):
            self._on_plan(Plan(spec.revision, spec.mission.trajectory, spec.plan_seal), event.kind)
            return
        if self.spec is not None:
            if event.payload != self.mission_bytes:
                self.counters.mission_rejected += 1
                self.log("ignored a different mission while one is running")
            return
        if spec.swarm != self.config.swarm or not 0 <= self.config.robot < spec.n:
            self.counters.mission_rejected += 1
            self.log(f"ignored a mission for swarm {spec.swarm!r} with n = {spec.n}")
            return
        if self.config.inbox is InboxMode.DIRECT and spec.time_mode is TimeMode.LOCKSTEP:
            self.counters.mission_rejected += 1
            self.log("ignored a lockstep mission: direct mode runs in realtime only")
            return
        self.spec = spec
        self.mission_bytes = event.payload
        self._safety_limits(spec)
        if self.config.stuck_s > 0:
            tolerance_m = self.config.stuck_tolerance_r * spec.mission.params.r * spec.scale_m
            self.stuck = StuckWatch(self.config.stuck_s, tolerance_m)
        self.state = initial_state(self.config.robot, spec.mission)
        self.screen = Screen.for_mission(spec.mission)
        plan = Plan(spec.revision, spec.mission.trajectory, spec.plan_seal)
        # a flooded plan is passed on as long as a flooded n, d, e entry lives: more hops
        # than the swarm's diameter (agent.core.params.auto_flood_max_age)
        self.orders = Orders(self.config.robot, plan, spec.mission.params.flood_max_age)
        if event.kind == "teleop":  # joined on a teleoperated revision: pass it on
            self.orders.flood_from(0)
        if spec.time_mode is TimeMode.LOCKSTEP:
            self.pacer = LockstepPacer(
                spec, self.config.step_timeout_s, self.config.inbox is InboxMode.RELAYED
            )
        else:
            self.pacer = RealtimePacer(spec, self.config.hold_periods, self.clock)
            if spec.mission.method is not Method.PROPOSED:
                self.log("realtime baseline: no operator broadcast, the robot uses its own pose")
        # realtime: the setpoint stream keeps going between steps; lockstep: one per step
        self.link.start_control(self.config.arm, spec.time_mode is TimeMode.REALTIME)
        self._publishers(spec)
        self.log(
            f"mission: n = {spec.n}, {spec.time_mode.value}, T = {spec.period_s} s, "
            f"{spec.mission.method.value}"
        )
        # commands that came ahead of the mission, and those in force when it was asked for
        self._early_commands += self._standing_commands(event.attachment)
        for command in self._early_commands:
            self._on_command(command, self.clock.monotonic())
        self._early_commands.clear()

    def _standing_commands(self, attachment: bytes | None) -> list[topics.Command]:
        try:
            return decode_standing(self.config.swarm, attachment)
        except ControlError:
            self.counters.cmd_malformed += 1
            return []

    def _on_plan(self, plan: Plan, source: str) -> None:
        """A waypoint revision from the ground station ("mission": to all, "teleop": to this
        robot alone) or flooded by a neighbour ("heard from J"): merged by agent.core.plan's
        rule."""
        assert self.orders is not None and self.state is not None and self.spec is not None
        flooded = source not in ("mission", "teleop")
        if (flooded and plan.revision > self.orders.plan.revision
                and not sealed_by(self.spec.plan_key, self.spec.swarm, plan)):  # fmt: skip
            self.counters.plan_unsealed += 1  # not the server's: no revision past its own
            return
        if plan.revision > self.orders.plan.revision:  # a candidate: within the bounds?
            try:
                with_plan(self.spec, plan.revision, plan.trajectory)  # agent.core.limits
            except MissionError:
                self.counters.mission_rejected += 1
                return
        sigma = self.state.progress
        adopted, ack = self.orders.on_plan(plan, sigma, not flooded)
        if adopted:
            self.spec = with_plan(self.spec, plan.revision, plan.trajectory, plan.seal)
            self._safety_limits(self.spec)  # the geofence covers the new waypoints too
            if self.screen is not None:  # its legs bound the neighbours' progress too
                self.screen.widen(self.spec.mission)
            if source != "mission":  # teleoperated or flooded: pass it on through the radio
                self.orders.flood_from(self.state.step)
            self.log(f"waypoints: revision {plan.revision} ({source}), "
                     f"{len(plan.trajectory.waypoints)} waypoints, at step {self.state.step}, "
                     f"progress {sigma!r}")  # fmt: skip
        if ack is not None:
            self._ack(ack)

    def _ack(self, ack: AgentAck) -> None:
        self.ack_pub.put(encode_agent_ack(ack))

    def _on_command(self, command: topics.Command, now_s: float) -> None:
        """The operator's start / pause / resume / abort (groundstation.operator.commands):
        acknowledged."""
        if self.orders is None:  # Zenoh may hand it over before the mission sent ahead of it
            self._early_commands.append(command)
            return
        assert self.spec is not None
        foreign = command.id is not None and command.mission != mission_tag(self.spec.plan_key)
        if foreign or self.orders.stale(command):  # recorded in another run; an older pause
            self.counters.cmd_stale += 1  # replayed after a resume, ...
            return
        if command.name == "start" and isinstance(self.pacer, RealtimePacer):
            self.pacer.command_start(command.at_unix_s, now_s)
        ack = self.orders.on_command(command)
        if command.name == "abort" and ack is not None and ack.ok:
            self._hold_position()
        if ack is not None and command.id is not None:
            self._ack(ack)

    def _on_stop(self, command: topics.Command) -> None:
        """The run is over: exit, unless the stop names another mission (recorded in another
        run and replayed: dropped and counted).  Before its mission a robot has no run to
        tell it by, and nothing of a run to lose: it takes any stop."""
        if self.spec is not None and command.mission != mission_tag(self.spec.plan_key):
            self.counters.cmd_stale += 1
            return
        self.stop_reason = command.reason or "stop command"

    def _hold_position(self) -> None:
        """Abort: the vehicle's target becomes where it is now."""
        pos = self.link.position()
        if pos is not None:
            self.link.hold_here(pos[2])
        self.log("aborted: holding position")

    def on_event(self, event: Event, now_s: float) -> None:
        """Take one event off the queue in (decoded here; what does not decode is counted)."""
        kind = event.kind
        if event.key != self._own_tx_key:  # not our own echo
            self._zenoh_heard_s = now_s
        if kind in ("mission", "teleop"):
            self._on_mission(event)
        elif kind == "cmd":
            try:
                command = decode_command(event.key, event.payload)
            except ControlError:
                self.counters.cmd_malformed += 1
                return
            if command.name == "stop":
                self._on_stop(command)
                return
            self._on_command(command, now_s)
        elif kind == "clock":
            try:
                tick = decode_tick(event.payload)
            except WireError:
                self.counters.clock_malformed += 1
                return
            if self.pacer is not None and self.pacer.started():
                self.pacer.on_tick(tick, now_s, self.counters)
        elif kind == "heard":
            heard = self.inbox_source.decode(event, self.config.robot, self.counters)
            if heard is None or self.spec is None or self.pacer is None or self.screen is None:
                return
            heard = screened(heard, self.spec.n, self.screen, self.counters)
            for message, plan in zip(heard.messages, heard.plans, strict=False):
                if plan is not None:
                    self._on_plan(plan, f"heard from {message.sender}")
            got_ns = event.received_ns  # when Zenoh handed it over, not when the loop got to it
            self._latencies_ms.extend((got_ns - t) / 1e6 for t in heard.sent_ns)
            self.pacer.on_heard(heard, now_s, self.counters)

    # -- stepping

    def _publish_message(self, message: RobotMessage) -> None:
        self._last_tx = (message, self.clock.monotonic())
        plan = None if self.orders is None else self.orders.flooded_plan(message.step)
        self.tx_pub.put(
            encode_message(message, plan), attachment=self.clock.time_ns().to_bytes(8, "little")
        )

    def _maybe_announce(self, now_s: float) -> None:
        """Lockstep step -1: (re)publish the initial message until the first tick."""
        assert self.spec is not None and self.state is not None and self.pacer is not None
        if not self.pacer.started():
            if not self.link.ready() or not self.pacer.start(now_s, self.link):
                return
            if isinstance(self.pacer, RealtimePacer):
                self._publish_message(initial_message(self.state, self._position()))
                return
        if (
            isinstance(self.pacer, LockstepPacer)
            and self.pacer.last_step < 0
            and self.pacer.tick is None
            and now_s >= self._next_initial_s
        ):
            self._publish_message(initial_message(self.state, self._position()))
            self._next_initial_s = now_s + self.config.initial_repeat_s

    def _position(self) -> Point:
        assert self.spec is not None
        pos = self.link.position()
        assert pos is not None
        return from_ned_m(pos[0], pos[1], self.spec.scale_m)

    def _step(self, plan: StepPlan, now_s: float) -> None:
        spec, state, pacer = self.spec, self.state, self.pacer
        assert spec is not None and state is not None and pacer is not None
        c = self.counters
        if c.steps == 0 and plan.step > 0:  # (re)started mid-mission (realtime: its period)
            state = rejoined_state(state, plan.step, plan.inbox)  # agent.core.rejoin
            self._joining_alone = False
            self.log(f"joined the running mission at step {plan.step}: region estimate "
                     f"{state.progress!r} from {len(plan.inbox)} messages heard")  # fmt: skip
        elif plan.step != state.step:  # the swarm went on without us: catch up
            c.skipped_steps += max(0, plan.step - state.step)
            state = replace(state, step=plan.step)
        mission = spec.mission
        position = from_ned_m(plan.position_ned[0], plan.position_ned[1], spec.scale_m)
        self._watch_stuck(plan.position_ned)
        broadcast = None
        if mission.method is Method.LLOYD or (
            mission.method is Method.FF14 and self.config.robot == mission.leader
        ):
            broadcast = plan.broadcast
        hold = self.orders is not None and self.orders.paused
        out = step(state, position, plan.inbox, mission, broadcast, hold, self.memory)
        setpoint = self._safe_setpoint(out.target, position)
        north_m, east_m = to_ned_m(setpoint, spec.scale_m)
        down = self.link.down_m()
        self.link.send_target(north_m, east_m, down if down is not None else 0.0,
                              plan.target_time_boot_ms)  # fmt: skip
        self._sent_ned_m = (north_m, east_m)
        self._publish_message(out.message)
        pacer.taken(plan, c)
        done_s = self.clock.monotonic()
        c.steps += 1
        if not pacer.deadline_met(plan, done_s):
            c.deadline_missed += 1
        self.telemetry_pub.put(self._telemetry(plan, position, state, out, done_s - now_s))
        self.state = out.state
        self.memory = out.memory

    def _watch_stuck(self, position_ned: tuple[float, float, int]) -> None:
        """agent.core.stuck on the vehicle's report (its own clock, time_boot_ms) against the
        last setpoint sent; a verdict makes :meth:`lost_reason` say why."""
        if self.stuck is None or self._stuck_reason is not None:
            return
        north_m, east_m, time_boot_ms = position_ned
        stuck_for = self.stuck.observe((north_m, east_m), self._sent_ned_m, time_boot_ms / 1000)
        if stuck_for is not None:
            self._stuck_reason = (
                f"stuck: moved less than {self.stuck.tolerance:.3g} m in {stuck_for:g} s of "
                f"vehicle time while sent setpoints up to {self.stuck.asked:.1f} m away"
            )

    def _telemetry(
        self, plan: StepPlan, position: Point, state: RobotState, out: StepOutput, took_s: float
    ) -> bytes:
        d = out.report.deploy
        latencies, self._latencies_ms = self._latencies_ms, []
        return encode_telemetry(
            robot=self.config.robot,
            step=plan.step,
            position=position,
            position_ned_m=plan.position_ned[:2],
            time_boot_ms=plan.position_ned[2],
            target=out.target,
            setpoint=self._last_setpoint,
            hold=None if self.hold is None else self.hold.value,
            progress=state.progress,
            progress_next=out.state.progress,
            v=out.state.velocity.x,
            o=out.state.overspeed.x,
            o_local=out.report.overspeed_local,
            v_lim=out.report.v_lim,
            n_i=d.n_i,
            d_i=d.d_i,
            e_i=d.e_i,
            cell=d.cell,
            neighbours=out.message.degree,
            flood_known=out.state.flood.count(),
            step_s=took_s,
            rx_latency_ms=[round(x, 3) for x in latencies],
            counters=self.counters.as_dict(),
            link=_link_stats(self.link),
            autopilot=self.link.autopilot_status(),
        )

    # -- the loop

    def run(self, session: zenoh.Session) -> int:
        """Run on ``session`` until a stop command (0), a mission timeout (1) or an interrupt
        (raised)."""
        c = self.config
        self._declare(session)
        self.log(f"up: vehicle {c.vehicle_url} (system {c.system_id}), inbox {c.inbox.value}")
        started = self.clock.monotonic()
        next_query = started + 2.0
        next_status = started
        try:
            while self.stop_reason is None:
                now = self.clock.monotonic()
                if now >= next_status:
                    self._publish_status()
                    next_status = now + STATUS_PERIOD_S
                self.link.poll()
                self.link.heartbeat_if_due(now)
                self.link.service(now)
                self.handle_queued(now)
                if self.stop_reason is not None:
                    break
                self.watch_links(now)
                lost = self.lost_reason(now)
                if lost is not None:
                    self.log(f"robot lost: {lost}; leaving the mission")
                    self._publish_status("lost", lost)
                    return EXIT_LOST
                if self.spec is None:
                    if c.mission_timeout_s and now - started > c.mission_timeout_s:
                        self.log(f"no mission within {c.mission_timeout_s} s")
                        return 1
                    if now >= next_query:  # nobody served it yet: ask again
                        self._query_mission(session)
                        next_query = now + 2.0
                    self.queue.wait(0.5, [self.link.fileno()])
                    continue
                assert self.pacer is not None
                if self.orders is not None and self.orders.aborted:  # holds until stopped
                    self.queue.wait(0.5, [self.link.fileno()])
                    continue
                if self.step_if_due(now):
                    continue
                self.repeat_if_stalled(now)
                if isinstance(self.pacer, LockstepPacer) and self.pacer.last_step >= 0:
                    self.link.repeat_unanswered(now, self.pacer.period_ms)  # a restarted vehicle
                wait = self.pacer.wait_s(now) if self.pacer.started() else 0.1
                if isinstance(self.pacer, LockstepPacer) and self.pacer.last_step < 0:
                    wait = min(wait, max(0.0, self._next_initial_s - now))
                # lockstep waits for the vehicle's report; realtime reads it at step time only
                wake_on = [self.link.fileno()] if self.pacer.wake_on_vehicle else []
                if isinstance(self.pacer, RealtimePacer):  # the setpoint stream between steps
                    wait = min(wait, VEHICLE_SERVICE_S)
                self.queue.wait(min(wait, 1.0), wake_on)
            self.log(f"stopped: {self.stop_reason}")
            self._publish_status("stopped")
            return 0
        finally:
            self.close()

    def handle_queued(self, now_s: float) -> None:
        """Every queued event, oldest first; what the full queue turned away into the
        counters."""
        for event in self.queue.drain():
            self.on_event(event, now_s)
        self.counters.events_dropped = self.queue.dropped

    def repeat_if_stalled(self, now_s: float) -> None:
        """Lockstep: no tick for ``step_timeout_s`` since its last broadcast (of a step >= 0):
        broadcast it again.  A relay restarted mid-mission never had it, and resumes at its
        step (netsim.radio.relay); to a relay that has it, a repeat is the same message."""
        pacer, last = self.pacer, self._last_tx
        if not isinstance(pacer, LockstepPacer) or last is None or pacer.tick is not None:
            return
        message, sent_s = last
        if message.step >= 0 and now_s - sent_s >= self.config.step_timeout_s:
            self.counters.tx_repeated += 1
            self._publish_message(message)

    def step_if_due(self, now_s: float) -> bool:
        """Announce (step -1) or step, when the pacer says so; whether a step was taken."""
        assert self.pacer is not None and self.state is not None
        self._maybe_announce(now_s)
        if not self.pacer.started():
            return False
        plan = self.pacer.due(now_s, self.state, self.link)
        if plan is None:
            return False
        joining = self.counters.steps == 0 and plan.step > 0
        # (re)started mid-mission, nobody heard yet.  Announcements alone do start it: around
        # a robot that starts late (realtime: a first period after the start) its neighbours
        # may not have stepped either (waiting for a stepped one held half of a realtime
        # swarm through an operator's waypoint revision); rejoined_state leaves them out
        # (agent.core.messages.exchanges): it starts from its own step-0 state, what they say
        if joining and not plan.inbox:
            if not self._joining_alone:
                self.log(f"restarted mid-mission (step {plan.step}): hearing nobody, no word "
                         "on where the region is; not stepping until a neighbour is heard")
            self._joining_alone = True
            self.pacer.pass_over(plan)
            return False
        self._step(plan, now_s)
        return True

    def _phase(self) -> str:
        if self.spec is None:
            return "waiting_mission"
        if self.pacer is None or self.link.position() is None:
            return "waiting_vehicle"
        if not self.pacer.started() and not self.link.ready():
            refused = self.link.autopilot_status().get("refusal")
            return "refused" if refused else "arming"  # why: the status's "autopilot"
        if not self.pacer.started():
            return "ready"  # realtime: waiting for cmd/start
        if self.orders is not None and (self.orders.aborted or self.orders.paused):
            return "aborted" if self.orders.aborted else "paused"
        return "running"

    def lost_reason(self, now_s: float) -> str | None:
        """Why this robot can no longer fly the mission, once it has it and has begun: its
        vehicle disarmed, failed safe or taken over (the autopilot released it), stuck (alive
        but not moving to its setpoints, agent.core.stuck), or silent for
        ``vehicle_lost_s``; None while it can.  The paper's robot failure: the agent
        leaves, the relay and the ground station stop waiting for it."""
        if self.spec is None or self.pacer is None or not self.pacer.started():
            return None
        released = self.link.autopilot_status().get("released")
        if released:
            return f"vehicle released: {released}"
        if self._stuck_reason is not None:
            return self._stuck_reason
        heard = self.link.last_heard_monotonic
        if heard is not None and now_s - heard > self.config.vehicle_lost_s:
            return f"vehicle link lost: silent for more than {self.config.vehicle_lost_s:g} s"
        return None

    def _publish_status(self, phase: str | None = None, lost: str | None = None) -> None:
        """Counters also when no step runs (waiting for the mission, or stopped)."""
        self.status_pub.put(
            encode_status(
                robot=self.config.robot,
                phase=phase or self._phase(),
                hold=None if self.hold is None else self.hold.value,
                step=None if self.state is None else self.state.step,
                revision=None if self.spec is None else self.spec.revision,
                cmd_id=None if self.orders is None else self.orders.last_cmd_id,
                counters=self.counters.as_dict(),
                link=_link_stats(self.link),
                autopilot=self.link.autopilot_status(),
                lost=lost,
            )
        )

    # -- safety (agent.core.safety)

    def _safety_limits(self, spec: MissionSpec) -> None:
        """The mission's geofence and max step, normalised (defaults in units of its r)."""
        c, r, scale = self.config, spec.mission.params.r, spec.scale_m
        margin = DEFAULT_MARGIN_R * r
        if c.geofence_margin_m is not None:
            margin = c.geofence_margin_m / scale
        self.fence = mission_fence(spec.mission.trajectory, margin)
        self.max_step = DEFAULT_MAX_STEP_R * r if c.max_step_m is None else c.max_step_m / scale
        self.log(
            f"safety: geofence {margin * scale:.1f} m around the region's box, "
            f"max step {self.max_step * scale:.1f} m"
        )

    def _safe_setpoint(self, target: Point, position: Point) -> Point:
        """What to send for the core's ``target``: the position while holding, otherwise the
        target within the geofence and the step limit (counted when they bind)."""
        if self.hold is not None:
            point = position
        else:
            assert self.fence is not None
            safe = safe_target(target, position, self.fence, self.max_step)
            self.counters.fence_clamped += safe.fenced
            self.counters.step_clamped += safe.stepped
            point = safe.point
        self._last_setpoint = point
        return point

    def watch_links(self, now_s: float) -> None:
        """Realtime: enter or leave the hold (one log line each).  Entering it sends the current
        position as the setpoint at once; from then on each step sends the position
        (:meth:`_safe_setpoint`) and the link's keepalive repeats it between steps, so the
        stream stays above PX4's 2 Hz.  Lockstep sends nothing without a tick, so it never
        needs to hold."""
        pacer = self.pacer
        if not isinstance(pacer, RealtimePacer) or not pacer.started():
            return
        c = self.config
        reason = hold_reason(now_s, self.link.last_heard_monotonic, self._zenoh_heard_s,
                             c.vehicle_timeout_s, c.zenoh_timeout_s)  # fmt: skip
        if reason != self.hold:
            if reason is None:
                self.log(f"hold ended ({self.hold}): flying the mission again")
            else:
                self.log(f"holding position: {reason} (no input for more than "
                         f"{c.vehicle_timeout_s if reason is Hold.VEHICLE else c.zenoh_timeout_s}"
                         " s)")  # fmt: skip
                if self.hold is None:
                    self.counters.holds += 1
                    self._send_hold_setpoint(now_s, pacer)
            self.hold = reason

    def _send_hold_setpoint(self, now_s: float, pacer: RealtimePacer) -> None:
        pos = self.link.hold_here(pacer.time_boot_ms(now_s))
        if pos is not None:
            assert self.spec is not None
            self._last_setpoint = from_ned_m(pos[0], pos[1], self.spec.scale_m)

    def close(self) -> None:
        for entity in reversed(self._keep):
            with contextlib.suppress(Exception):  # closing: nothing useful to do with it
                entity.undeclare()
        self._keep.clear()
        self.queue.close()


def _link_stats(link: VehicleIO) -> dict[str, int]:
    stats = getattr(link, "stats", None)
    as_dict = getattr(stats, "as_dict", None)
    return as_dict() if callable(as_dict) else {}
