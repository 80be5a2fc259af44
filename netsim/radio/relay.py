"""``swarm netsim``: the simulated radio, a relay that gates every message by TRUE distance.

It hears every robot's ``.../agent/<j>/tx`` and the vehicles' ``.../truth``, and hands robot i,
on ``.../agent/<i>/rx``, only what robots within r of i (by where the vehicles really are,
never by what a message claims) sent.  On top of range it can lose messages (probability per
message and link), delay them (steps in lockstep, milliseconds in realtime), jitter the delay
per message and link (which reorders them), all drawn by :mod:`netsim.sim.impairment` exactly
as the in-process simulator draws them, and cut the swarm into partitions (groups of ids, or
a line across the plane).  Counters of what was delivered
and dropped, per link, go out on ``.../relay/stats``.

Lockstep (docs/runtime.md): for the messages of step k-1 it waits until every live robot has
sent its tx(k-1) and its vehicle's truth is stamped k (or a deadline passes: late and dead
robots are left out and reported), then publishes ONE rx batch (step k-1, maybe empty) to each
live robot, then ``.../relay/done``; the clock (:mod:`netsim.radio.clock`, in this process by
default) then ticks k.  Gating uses the positions at step k, so what robot j broadcast at the
end of step k-1 reaches robot i at step k when ``||p_j,k - p_i,k|| <= r``, exactly as
``netsim.sim.simulator`` does.

Realtime: every tx is gated on the latest truth when it arrives and forwarded (after the
latency) in a batch of one loop round.

:class:`Relay` is the protocol logic, fed events and returning what to publish; only
:func:`run` owns the Zenoh session.  Its callbacks only enqueue.
"""

from __future__ import annotations

import argparse
import heapq
import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from agent.codec.control import ControlError
from agent.codec.mission import (
    SWARM_ID,
    MissionError,
    MissionSpec,
    TimeMode,
    decode_mission,
    same_but_plan,
)
from agent.codec.plan_seal import mission_tag
from agent.codec.truth import decode_truth
from agent.codec.wire import WireError, decode_message, encode_batch
from agent.core.plausibility import Screen
from agent.core.units import from_ned_m
from agent.net import topics
from agent.net.events import (
    EVENT_LIMIT,
    Declared,
    Event,
    WakeQueue,
    reply_callback,
    sample_callback,
)
from agent.net.topics import decode_ack, decode_command, encode_done
from agent.net.zenoh_config import (
    ZenohOptions,
    ZenohSetupError,
    add_zenoh_args,
    open_session,
    options_from_args,
)
from agent.runtime.process import (
    report_to_supervisor,
    sigterm_as_interrupt,
    stderr_log,
    supervised,
)
from netsim.radio.clock import Clock
from netsim.sim.impairment import Impairment, LinkDraws

Log = Callable[[str], None]
Point = tuple[float, float]


# ----------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class Partition:
    """Links that do not exist: between different ``groups`` (robots in no group form one
    more group), or across the line through ``line[0]`` and ``line[1]`` (normalised units),
    while the step (lockstep) is in ``[from_step, until_step)``."""

    groups: tuple[frozenset[int], ...] = ()
    line: tuple[Point, Point] | None = None
    from_step: int = 0
    until_step: int | None = None

    def active(self, step: int) -> bool:
        return step >= self.from_step and (self.until_step is None or step < self.until_step)

    def group_of(self, i: int) -> int:
        for g, members in enumerate(self.groups):
            if i in members:
                return g
        return -1

    def side(self, p: Point) -> bool:
        assert self.line is not None
        (ax, ay), (bx, by) = self.line
        return (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) >= 0.0

    def cuts(self, j: int, i: int, pj: Point, pi: Point) -> bool:
        if self.groups and self.group_of(j) != self.group_of(i):
            return True
        return self.line is not None and self.side(pj) != self.side(pi)


@dataclass(frozen=True)
class RelayConfig:
    swarm: str = "default"
    #: loss, latency and jitter per link (netsim.sim.impairment, shared with the simulator)
    radio: Impairment = field(default_factory=Impairment)
    partition: Partition | None = None
    seed: int = 0
    step_deadline_s: float = 5.0  #: lockstep: wait this long for late robots
    #: lockstep: while a step waits this long, the last step's batches and tick go out again
    #: (what a router restart lost in flight: no robot then waits for a tick it never gets,
    #: nor skips a step, which would fail its vehicle over; a robot that had them keeps one
    #: message per sender and counts the tick as stale)
    repeat_s: float = 1.0
    start_deadline_s: float = 120.0  #: lockstep step -1: wait this long for every robot
    stats_period_s: float = 1.0
    clock: bool = True  #: lockstep: run the clock in this process
    #: lockstep: also wait for the ground station's ack of each step (``.../ground/ack``),
    #: which may remove robots first (fault injection at an exact step)
    paced: bool = False
    range_override: float | None = None  #: r to gate with instead of the mission's
    #: the last counters, written here as the relay ends: the supervisor's report reads them
    #: there, since the last ``relay/stats`` message, sent just before the session closes,
    #: may not reach it (seen once in CI: a report without the relay's counters)
    stats_out: Path | None = None
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)


# ----------------------------------------------------------------------------------------
# the protocol logic


@dataclass(frozen=True, slots=True)
class Publish:
    key: str
    payload: bytes
    attachment: bytes | None = None


@dataclass
class _Pending:
    payload: bytes
    sent_ns: int
    #: within what its sender could have moved (agent.core.plausibility): only such a tx
    #: stands for the robot's broadcast of its step, the one the relay waits for
    plausible: bool = True


class Relay:
    """The relay's state machine: feed it events with ``on_*``, collect publications with
    :meth:`poll`.  Needs the mission (n, r, scale, time mode) before it forwards anything."""

    def __init__(self, config: RelayConfig, log: Log) -> None:
        self.config = config
        self.log = log
        self.spec: MissionSpec | None = None
        self.mission_bytes: bytes | None = None
        self.draws = LinkDraws(config.radio, config.seed)
        self.alive: set[int] = set()
        self.removed: set[int] = set()  #: robots the ground station took out
        self.acked = -1  #: paced: the last step the ground station acknowledged
        self.ack_waited = False
        self.participants: set[int] = set()  #: robots that sent at least one valid tx
        # per robot: the stamp (-1: none yet) and normalised position of its vehicle's truth
        self.truth_stamp = np.zeros(0, dtype=np.int64)
        self.pos = np.zeros((0, 2))
        # per link [sender, receiver]: messages delivered / lost / cut by a partition
        self.delivered = np.zeros((0, 0), dtype=np.int64)
        self.dropped_loss = np.zeros((0, 0), dtype=np.int64)
        self.dropped_partition = np.zeros((0, 0), dtype=np.int64)
        self.partition_group = np.zeros(0, dtype=np.int64)  #: per robot: its partition group
        self.malformed: dict[str, int] = defaultdict(int)
        self.late_total: dict[int, int] = defaultdict(int)
        self.counts = {"tx_in": 0, "rx_out": 0, "forwarded": 0, "stale_tx": 0, "batches": 0,
                       "repeated": 0, "implausible_tx": 0, "cmd_stale": 0}  # fmt: skip
        self.last_report: dict[str, Any] = {}
        self.stopped = False
        self.first_forward_s: float | None = None  #: monotonic time of the first forwarding
        # lockstep
        self.step = -1  #: the step whose tx are being collected
        #: lockstep: every tx of each sender for each step, forwarded together as the air would
        #: (the receivers judge them, agent.core.plausibility); step -1's announcements,
        #: repeated until tick 0, replace each other
        self.txs: dict[int, dict[int, list[_Pending]]] = defaultdict(dict)
        self.delayed: dict[int, dict[int, list[_Pending]]] = defaultdict(lambda: defaultdict(list))
        self.step_started_s = 0.0
        self.last_forward: list[Publish] = []  #: what the last forwarding published
        self.repeats = 0  #: of ``last_forward`` while the current step waits
        self.clock: Clock | None = None
        self.screen: Screen | None = None  #: lockstep: which tx stands for a robot's step
        # realtime
        self.outbox: list[tuple[float, int, int, bytes, int]] = []  #: heap (due, seq, i, ...)
        self._seq = 0

    # -- events

    @property
    def spec_n(self) -> int:
        return 0 if self.spec is None else self.spec.n

    @property
    def r(self) -> float:
        assert self.spec is not None
        if self.config.range_override is not None:
            return self.config.range_override
        return self.spec.mission.params.r

    def on_mission(self, payload: bytes, now_s: float) -> None:
        try:
            spec = decode_mission(payload)
        except MissionError as exc:
            self.malformed["mission"] += 1
            self.log(f"dropped a malformed mission: {exc}")
            return
        if self.spec is not None and same_but_plan(spec, self.spec):
            if self.screen is not None:  # a waypoint revision: its legs bound the progress
                self.screen.widen(spec.mission)
            return
        if self.spec is not None or spec.swarm != self.config.swarm:
            if payload != self.mission_bytes:
                self.malformed["mission_rejected"] += 1
            return
        self.spec = spec
        self.mission_bytes = payload
        self.step_started_s = now_s
        self.screen = Screen.for_mission(spec.mission)
        n = spec.n
        self.truth_stamp = np.full(n, -1, dtype=np.int64)
        self.pos = np.full((n, 2), np.nan)
        self.delivered = np.zeros((n, n), dtype=np.int64)
        self.dropped_loss = np.zeros((n, n), dtype=np.int64)
        self.dropped_partition = np.zeros((n, n), dtype=np.int64)
        part = self.config.partition
        if part is not None and part.groups:
            self.partition_group = np.array([part.group_of(i) for i in range(n)], dtype=np.int64)
        if self.config.clock and spec.time_mode is TimeMode.LOCKSTEP:
            self.clock = Clock(spec)
        self.log(f"mission: n = {spec.n}, r = {self.r:.6g}, {spec.time_mode.value}")

    def on_alive(self, key: str, deleted: bool) -> None:
        """An agent's token: its process is up (put) or gone (delete).  A token that comes
        back after it went is the robot restarted (a companion computer that rebooted): it
        is taken back in, awaited again once it sends a tx of the current step."""
        parsed = topics.alive_of(key)
        if parsed is None or parsed[0] != "agent":
            return
        i = parsed[1]
        if deleted:
            self.alive.discard(i)
            self.removed.discard(i)  # the ground's removal was of the process that went
            self.participants.discard(i)
        elif i not in self.removed:
            self.alive.add(i)

    def on_ack(self, payload: bytes) -> None:
        try:
            ack = decode_ack(payload)
        except ControlError:
            self.malformed["ack"] += 1
            return
        gone = set(ack.removed) & self.alive  # a robot whose token went is gone already
        self.removed.update(gone)
        self.alive.difference_update(gone)
        self.acked = max(self.acked, ack.step)

    def on_truth(self, payload: bytes) -> None:
        try:
            stamp, items = decode_truth(payload)
        except ValueError:
            self.malformed["truth"] += 1
            return
        if self.spec is None:
            return
        scale = self.spec.scale_m
        for index, north_m, east_m in items:
            if index < self.spec.n and stamp >= self.truth_stamp[index]:
                self.truth_stamp[index] = stamp
                self.pos[index] = from_ned_m(north_m, east_m, scale)

    def on_cmd(self, key: str, payload: bytes) -> None:
        try:
            command = decode_command(key, payload)
        except ControlError:
            self.malformed["cmd"] += 1
            return
        if command.name != "stop":
            return
        if self.spec is not None and command.mission != mission_tag(self.spec.plan_key):
            self.counts["cmd_stale"] += 1  # another run's stop, replayed (as the agents do)
            self.log(f"dropped a stop of another mission ({command.mission or 'none named'})")
            return
        self.stopped = True

    def on_tx(self, key: str, payload: bytes, attachment: bytes | None, now_s: float) -> None:
        self.counts["tx_in"] += 1
        sender = topics.agent_of(key)
        try:
            message = decode_message(payload)
        except WireError:
            self.malformed["tx"] += 1
            return
        if sender != message.sender:
            self.malformed["tx_spoofed"] += 1
            return
        if self.spec is None:
            return
        if message.sender >= self.spec.n:
            self.malformed["tx_foreign"] += 1
            return
        sent_ns = (
            int.from_bytes(attachment, "little")
            if attachment is not None and len(attachment) == 8
            else 0
        )
        if self.spec.time_mode is TimeMode.LOCKSTEP:
            if self.step < 0 <= message.step and self.first_forward_s is None:
                self._resume(message.step, now_s)
            if message.step < self.step:  # (a restarted robot's step -1 announcement, too)
                self.counts["stale_tx"] += 1
                return
            self.participants.add(message.sender)
            # a compromised robot's forged tx (its own key) must not stand in for its genuine
            # one: the step would go out without it, and the run would not be the same
            sent = self.txs[message.step].setdefault(message.sender, [])
            if any(p.payload == payload for p in sent):  # an agent's repeat of a stalled step
                return  # (agent.runtime.loop: repeat_if_stalled): forwarded once
            assert self.screen is not None
            plausible = self.screen.admits(message)
            self.counts["implausible_tx"] += not plausible
            if message.step < 0:
                sent.clear()
            sent.append(_Pending(payload, sent_ns, plausible))
        else:
            self.participants.add(message.sender)
            self._forward_realtime(message.sender, payload, sent_ns, now_s)

    # -- gating

    def _has_truth(self, i: int) -> bool:
        return 0 <= i < len(self.truth_stamp) and self.truth_stamp[i] >= 0

    def _gate(
        self, senders: Sequence[int], receivers: Sequence[int], step: int, realtime: bool = False
    ) -> list[tuple[int, int, float]]:
        """(sender, receiver, delay) of the links that deliver: within r by true position, not
        cut by a partition, not lost; ordered by receiver, then sender; the delay in steps
        (lockstep) or seconds (realtime), drawn by :class:`LinkDraws`.  The distance of a pair
        is ``hypot(p_i - p_j)``, the very expression of ``netsim.sim.metrics.pair_stats``."""
        send = np.array([j for j in sorted(senders) if self._has_truth(j)], dtype=np.int64)
        recv = np.array([i for i in sorted(receivers) if self._has_truth(i)], dtype=np.int64)
        if not send.size or not recv.size:
            return []
        diff = self.pos[recv][:, None, :] - self.pos[send][None, :, :]
        ok = np.hypot(diff[..., 0], diff[..., 1]) <= self.r  # (receivers, senders)
        ok &= recv[:, None] != send[None, :]
        part = self.config.partition
        if part is not None and part.active(step):
            cut = np.zeros_like(ok)
            if part.groups:
                group = self.partition_group
                cut |= group[recv][:, None] != group[send][None, :]
            if part.line is not None:
                side = np.array([part.side(tuple(self.pos[i])) for i in range(self.spec_n)])
                cut |= side[recv][:, None] != side[send][None, :]
            np.add.at(self.dropped_partition, (send[None, :], recv[:, None]), ok & cut)
            ok &= ~cut
        lost, delay = self.draws.realtime(ok) if realtime else self.draws.lockstep(ok)
        if self.config.radio.loss > 0.0:
            np.add.at(self.dropped_loss, (send[None, :], recv[:, None]), lost)
            ok &= ~lost
        np.add.at(self.delivered, (send[None, :], recv[:, None]), ok)
        ri, si = np.nonzero(ok)
        return list(zip(send[si].tolist(), recv[ri].tolist(), delay[ri, si].tolist(), strict=True))

    # -- realtime

    def _forward_realtime(self, sender: int, payload: bytes, sent_ns: int, now_s: float) -> None:
        if not self._has_truth(sender):
            return
        receivers = [i for i in self.alive if i != sender]
        for _, i, delay_s in self._gate([sender], receivers, 0, realtime=True):
            self._seq += 1
            heapq.heappush(self.outbox, (now_s + delay_s, self._seq, i, payload, sent_ns))

    def _flush_realtime(self, now_s: float) -> list[Publish]:
        if self.outbox and self.first_forward_s is None:
            self.first_forward_s = now_s
        batches: dict[int, list[tuple[bytes, int]]] = defaultdict(list)
        while self.outbox and self.outbox[0][0] <= now_s:
            _, _, i, payload, sent_ns = heapq.heappop(self.outbox)
            batches[i].append((payload, sent_ns))
        assert self.spec is not None
        out = []
        for i, items in batches.items():
            out.append(self._batch(i, 0, items))
        return out

    def _batch(self, i: int, step: int, items: list[tuple[bytes, int]]) -> Publish:
        assert self.spec is not None
        self.counts["rx_out"] += 1
        self.counts["forwarded"] += len(items)
        attachment = b"".join(t.to_bytes(8, "little") for _, t in items)
        return Publish(
            topics.rx(self.spec.swarm, i), encode_batch(step, [p for p, _ in items]), attachment
        )

    # -- lockstep

    def _complete(self, now_s: float) -> tuple[bool, list[int]]:
        """Whether step ``self.step`` can be forwarded, and who is still awaited."""
        assert self.spec is not None
        s = self.step
        # step -1: everyone of the mission; then: whoever took part and is still alive
        awaited = set(range(self.spec.n)) if s < 0 else self.participants & self.alive
        if not awaited:
            # nobody left to step: forwarding would complete the next step at once, and poll's
            # loop would never return (the relay would not even see its own stop command)
            return False, []
        have = self.txs.get(s, {})
        waiting = sorted(
            i
            for i in awaited
            if i not in self.alive
            or not any(p.plausible for p in have.get(i, ()))
            or self.truth_stamp[i] < s + 1
        )
        deadline = self.config.start_deadline_s if s < 0 else self.config.step_deadline_s
        timed_out = now_s - self.step_started_s >= deadline
        if self.config.paced and s >= 0 and self.acked < s and not timed_out:
            return False, waiting
        if self.config.paced and s >= 0 and self.acked < s and not self.ack_waited:
            self.ack_waited = True
            self.log(f"step {s}: no ack from the ground station; going on without")
        return (not waiting or timed_out), waiting

    def _resume(self, step: int, now_s: float) -> None:
        """This relay was restarted mid-mission: a robot's broadcast of step ``step`` >= 0
        comes before anything was forwarded (a fresh swarm sends step -1 first).  The swarm
        waits for that step's batch and the next tick: collect it from here (the agents
        repeat their last broadcast while no tick comes, the vehicles their truth)."""
        self.step = step
        self.step_started_s = now_s
        self.acked = step - 1  # paced: the ground station took the steps before in
        self.log(f"resuming the lockstep at step {step} (a relay restarted mid-mission)")

    def _forward_lockstep(self, now_s: float, waiting: list[int]) -> list[Publish]:
        assert self.spec is not None
        s = self.step
        have = self.txs.pop(s, {})
        included = sorted(i for i in have if i in self.alive and self._has_truth(i))
        late = sorted(waiting)
        dead = sorted(i for i in have if i not in self.alive)
        for i in late:
            self.late_total[i] += 1
        receivers = sorted(i for i in self.alive if self._has_truth(i))
        for j, i, delay in self._gate(included, receivers, s + 1):
            self.delayed[s + int(delay)][i].extend(have[j])
        due = self.delayed.pop(s, {})
        out = []
        for i in receivers:
            items = [(p.payload, p.sent_ns) for p in due.get(i, [])]
            out.append(self._batch(i, s, items))
        self.counts["batches"] += 1
        if self.first_forward_s is None:
            self.first_forward_s = now_s
        out.append(
            Publish(topics.relay_done(self.spec.swarm), encode_done(s, included, late, dead))
        )
        if late or dead:
            self.log(f"step {s}: left out late {late} dead {dead}")
        if self.clock is not None:
            out.append(Publish(topics.clock(self.spec.swarm), self.clock.tick_after(s)))
        self.step = s + 1
        self.step_started_s = now_s
        self.last_forward, self.repeats = out, 0
        for old in [k for k in self.txs if k < self.step]:
            del self.txs[old]
        return out

    # -- driving

    def poll(self, now_s: float) -> list[Publish]:
        """What to publish now."""
        if self.spec is None:
            return []
        if self.spec.time_mode is TimeMode.REALTIME:
            return self._flush_realtime(now_s)
        out: list[Publish] = []
        while True:
            ready, waiting = self._complete(now_s)
            if not ready:  # repeated also when nobody is awaited but robots are alive: after a
                # router restart every token came back new, and nobody is awaited until its
                # tx of the step, which it sends once it has the tick that was lost
                return out or (self._repeat_if_due(now_s) if self.alive else [])
            out.extend(self._forward_lockstep(now_s, waiting))

    def _repeat_if_due(self, now_s: float) -> list[Publish]:
        """The last forwarding again, every ``repeat_s`` the current step waits."""
        due_s = self.step_started_s + (self.repeats + 1) * self.config.repeat_s
        if not self.last_forward or now_s < due_s:
            return []
        self.repeats += 1
        self.counts["repeated"] += 1
        return self.last_forward

    def wait_s(self, now_s: float) -> float:
        if self.spec is None:
            return 0.5
        if self.spec.time_mode is TimeMode.REALTIME:
            return max(0.0, self.outbox[0][0] - now_s) if self.outbox else 0.5
        if self.step >= 0 and not self.participants & self.alive:
            return 0.5  # nobody awaited: only an event (a token back, a tx) can change that
        deadline = self.config.start_deadline_s if self.step < 0 else self.config.step_deadline_s
        due = deadline
        if self.last_forward and self.alive:  # a repeat can be due (_repeat_if_due)
            due = min(due, (self.repeats + 1) * self.config.repeat_s)
        return max(0.0, min(0.5, self.step_started_s + due - now_s))

    def stats(self) -> dict[str, Any]:
        delivered = int(self.delivered.sum())
        lost = int(self.dropped_loss.sum())
        cut = int(self.dropped_partition.sum())
        used = np.argwhere(self.delivered + self.dropped_loss + self.dropped_partition)
        elapsed = 0.0 if self.first_forward_s is None else time.monotonic() - self.first_forward_s
        return {
            "version": 1,
            "step": self.step,
            "elapsed_s": elapsed,  #: since the first forwarding
            "alive": sorted(self.alive),
            "delivered": delivered,
            "dropped_loss": lost,
            "dropped_partition": cut,
            "malformed": dict(self.malformed),
            "late": {str(i): c for i, c in sorted(self.late_total.items())},
            **self.counts,
            #: [sender, receiver, delivered, lost, cut] of every link that carried something
            "links": [
                [
                    int(j),
                    int(i),
                    int(self.delivered[j, i]),
                    int(self.dropped_loss[j, i]),
                    int(self.dropped_partition[j, i]),
                ]
                for j, i in used
            ],
        }


# ----------------------------------------------------------------------------------------
# the process


def run(config: RelayConfig, log: Log) -> int:
    """Run the relay until a stop command or an interrupt."""
    relay = Relay(config, log)
    q = event_queue()
    session = open_session(config.zenoh, log)
    s = config.swarm
    keep: list[Declared] = [
        session.declare_subscriber(topics.tx_all(s), sample_callback(q, "tx")),
        session.declare_subscriber(topics.truth(s), sample_callback(q, "truth")),
        session.declare_subscriber(topics.mission(s), sample_callback(q, "mission")),
        session.declare_subscriber(topics.cmd_all(s), sample_callback(q, "cmd")),
        session.declare_subscriber(topics.ground_ack(s), sample_callback(q, "ack")),
        session.liveliness().declare_subscriber(
            topics.alive_all(s, "agent"), sample_callback(q, "alive"), history=True
        ),
        session.liveliness().declare_token(topics.alive(s, "netsim", 0)),  # last: ready
    ]
    session.get(topics.mission(s), reply_callback(q, "mission"), timeout=5.0)
    publishers: dict[str, zenoh.Publisher] = {}
    block = zenoh.CongestionControl.BLOCK

    def publish(p: Publish, express: bool) -> None:
        pub = publishers.get(p.key)
        if pub is None:
            pub = session.declare_publisher(p.key, congestion_control=block, express=express)
            publishers[p.key] = pub
        pub.put(p.payload, attachment=p.attachment)

    stats_pub = session.declare_publisher(topics.relay_stats(s))
    next_stats = time.monotonic() + config.stats_period_s
    next_query = time.monotonic() + 2.0
    log(f"ready: swarm {s}")
    try:
        while not relay.stopped:
            now = time.monotonic()
            for event in q.drain():
                _dispatch(relay, event, now)
            realtime = relay.spec is not None and relay.spec.time_mode is TimeMode.REALTIME
            for p in relay.poll(time.monotonic()):
                publish(p, realtime)
            now = time.monotonic()
            if relay.spec is None and now >= next_query:
                session.get(topics.mission(s), reply_callback(q, "mission"), timeout=5.0)
                next_query = now + 2.0
            if now >= next_stats:
                stats_pub.put(topics.RELAY_STATS.encode(_stats(relay, q)))
                next_stats = now + config.stats_period_s
            q.wait(min(relay.wait_s(now), max(0.0, next_stats - now)))
        log("stopped: stop command")
        return 0
    except KeyboardInterrupt:
        log("interrupted")
        return 130
    finally:
        stats = _stats(relay, q)
        if config.stats_out is not None:
            report_to_supervisor(config.stats_out, stats)
        stats_pub.put(topics.RELAY_STATS.encode(stats))
        log(
            f"totals: delivered {stats['delivered']}, lost {stats['dropped_loss']}, "
            f"cut {stats['dropped_partition']}, malformed {json.dumps(stats['malformed'])}, "
            f"events dropped {stats['events_dropped']}"
        )
        for entity in keep:
            entity.undeclare()
        session.close()
        q.close()


#: what a full event queue (agent.net.events.EVENT_LIMIT: 100 steps of tx at N = 50) never
#: drops: the truth, missions, commands, acks and liveliness changes, which nothing sends
#: again.  A tx is (the agents repeat one whose step does not come, agent.runtime.loop)
KEPT_EVENTS = frozenset({"truth", "mission", "cmd", "ack", "alive"})


def event_queue() -> WakeQueue:
    """The relay's queue of Zenoh events: bounded, only tx droppable."""
    return WakeQueue(EVENT_LIMIT, kept=KEPT_EVENTS)


def _stats(relay: Relay, q: WakeQueue) -> dict[str, Any]:
    return {**relay.stats(), "events_dropped": q.dropped}


def _dispatch(relay: Relay, event: Event, now_s: float) -> None:
    if event.kind == "tx":
        relay.on_tx(event.key, event.payload, event.attachment, now_s)
    elif event.kind == "truth":
        relay.on_truth(event.payload)
    elif event.kind == "alive":
        relay.on_alive(event.key, event.deleted)
    elif event.kind == "mission":
        relay.on_mission(event.payload, now_s)
    elif event.kind == "cmd":
        relay.on_cmd(event.key, event.payload)
    elif event.kind == "ack":
        relay.on_ack(event.payload)


# ----------------------------------------------------------------------------------------
# flags


class UsageError(ValueError):
    """Bad flags: one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def _groups(text: str) -> tuple[frozenset[int], ...]:
    try:
        groups = tuple(
            frozenset(int(x) for x in g.split(",") if x.strip()) for g in text.split("|")
        )
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected ids like 0,1,2|3,4") from None
    if len(groups) < 2 or any(not g for g in groups):
        raise argparse.ArgumentTypeError(f"{text!r}: needs at least two non-empty groups")
    return groups


def _line(text: str) -> tuple[Point, Point]:
    try:
        x0, y0, x1, y1 = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected x0,y0,x1,y1") from None
    if (x0, y0) == (x1, y1):
        raise argparse.ArgumentTypeError("the two points must differ")
    return (x0, y0), (x1, y1)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="swarm netsim", description=__doc__.splitlines()[0])
    p.add_argument("--swarm", default="default")
    p.add_argument("--loss", type=float, default=0.0, help="message loss probability per link")
    p.add_argument("--latency-steps", type=int, default=0, help="lockstep: delay in steps")
    p.add_argument("--latency-ms", type=float, default=0.0, help="realtime: delay in ms")
    p.add_argument("--jitter-steps", type=int, default=0, help="lockstep: up to this many more")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="realtime: up to this much more")
    p.add_argument("--partition", type=_groups, help="id groups that cannot hear each other")
    p.add_argument("--cut-line", type=_line, help="x0,y0,x1,y1: no link crosses this line")
    p.add_argument("--partition-from", type=int, default=0, help="first step of the partition")
    p.add_argument("--partition-until", type=int, help="step the partition heals at")
    p.add_argument("--seed", type=int, default=0, help="seed of the loss and jitter draws")
    p.add_argument("--step-deadline-s", type=float, default=5.0)
    p.add_argument("--start-deadline-s", type=float, default=120.0)
    p.add_argument("--stats-period-s", type=float, default=1.0)
    p.add_argument("--stats-out", type=Path, help="write the last counters here (JSON) at exit")
    p.add_argument("--range", type=float, dest="range_override", help="r (normalised) to gate")
    p.add_argument("--no-clock", action="store_true", help="lockstep: run the clock elsewhere")
    p.add_argument(
        "--paced", action="store_true", help="lockstep: wait for the ground station's ack"
    )
    add_zenoh_args(p)
    return p


def config_from_args(args: argparse.Namespace) -> RelayConfig:
    if not SWARM_ID.fullmatch(args.swarm):
        raise UsageError(f"--swarm {args.swarm!r} is not a valid swarm id")
    try:
        radio = Impairment(
            args.loss, args.latency_steps, args.jitter_steps, args.latency_ms, args.jitter_ms
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for name in ("step_deadline_s", "start_deadline_s", "stats_period_s"):
        if not getattr(args, name) > 0:
            raise UsageError(f"--{name.replace('_', '-')} must be > 0")
    partition = None
    if args.partition or args.cut_line:
        partition = Partition(
            args.partition or (), args.cut_line, args.partition_from, args.partition_until
        )
    return RelayConfig(
        swarm=args.swarm,
        radio=radio,
        partition=partition,
        seed=args.seed,
        step_deadline_s=args.step_deadline_s,
        start_deadline_s=args.start_deadline_s,
        stats_period_s=args.stats_period_s,
        clock=not args.no_clock,
        paced=args.paced,
        range_override=args.range_override,
        stats_out=args.stats_out,
        zenoh=options_from_args(args),
    )


def main(argv: Sequence[str] | None = None) -> int:
    supervised()  # first: die with swarm up, at its niceness
    try:
        config = config_from_args(build_parser().parse_args(argv))
    except (UsageError, ZenohSetupError) as exc:
        print(f"swarm netsim: {exc}", file=sys.stderr)
        return 2
    sigterm_as_interrupt()
    log = stderr_log("netsim")

    try:
        return run(config, log)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
