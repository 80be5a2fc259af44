"""When a robot steps, chosen once by the mission's time mode.

:class:`LockstepPacer` steps on clock ticks, with the step's rx batch and the vehicle at
``k * T`` (docs/runtime.md, "Lockstep protocol"); :class:`RealtimePacer` steps every
wall-clock period T on what was heard since the last step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

from agent.codec.mission import MissionSpec
from agent.codec.wire import Tick
from agent.core.controller import RobotState
from agent.core.messages import RobotMessage
from agent.net.counters import Counters
from agent.net.inbox import Heard
from agent.runtime.clock import Clock

_UINT32 = 2**32


class PositionSource(Protocol):
    """What a pacer reads of the vehicle link: its latest (north_m, east_m, time_boot_ms)."""

    def position(self) -> tuple[float, float, int] | None: ...


@dataclass(frozen=True, slots=True)
class StepPlan:
    """One step to compute now."""

    step: int
    inbox: list[RobotMessage]
    position_ned: tuple[float, float, int]  #: (north_m, east_m, time_boot_ms) used
    target_time_boot_ms: int
    broadcast: float | None
    scheduled_s: float  #: monotonic time the step was due
    batch_missing: bool = False  #: lockstep: stepping without the rx batch (deadline)


class Pacer(Protocol):
    wake_on_vehicle: bool

    def started(self) -> bool: ...
    def start(self, now_s: float, link: PositionSource) -> bool: ...
    def on_tick(self, tick: Tick, now_s: float, counters: Counters) -> None: ...
    def on_heard(self, heard: Heard, now_s: float, counters: Counters) -> None: ...
    def due(self, now_s: float, state: RobotState, link: PositionSource) -> StepPlan | None: ...
    def wait_s(self, now_s: float) -> float: ...
    def deadline_met(self, plan: StepPlan, done_s: float) -> bool: ...
    def pass_over(self, plan: StepPlan) -> None: ...


class LockstepPacer:
    """Steps on clock ticks (docs/runtime.md, "Lockstep protocol").

    Tick k: wait (at most ``timeout_s``) for the rx batch of step k-1 and for the vehicle's
    position stamped ``time_boot_ms >= k * T_ms``; then step; the target goes out stamped
    ``k * T_ms``.
    """

    wake_on_vehicle = True  #: the step waits for the vehicle's position report

    def __init__(self, spec: MissionSpec, timeout_s: float, needs_batch: bool) -> None:
        self.period_ms = spec.period_ms
        self.timeout_s = timeout_s
        self.needs_batch = needs_batch
        self.batches: dict[int, list[RobotMessage]] = {}
        self.tick: Tick | None = None
        self.tick_deadline_s = 0.0
        self.last_step = -1
        self.ticked = False  #: a tick was taken (the first one may start anywhere: a late joiner)
        self._jumped = -2  #: the last tick refused as a jump, which its successor confirms
        self._started = False

    def started(self) -> bool:
        return self._started

    def start(self, now_s: float, link: PositionSource) -> bool:
        """Ready for step -1 once the vehicle has reported its time-0 position."""
        pos = link.position()
        self._started = pos is not None
        return self._started

    def on_tick(self, tick: Tick, now_s: float, counters: Counters) -> None:
        if tick.step <= self.last_step or (self.tick is not None and tick.step <= self.tick.step):
            counters.clock_stale += 1
            return
        heard = self.last_step if self.tick is None else self.tick.step
        if self.ticked and tick.step > heard + 1 and tick.step != self._jumped + 1:
            # The clock publishes every step, reliably (BLOCK), on one link: a gap means
            # lost ticks (a reconnection) or a forged or faulty one.  A jump is taken only
            # once its successor confirms it; one stray tick (step + 1000) cannot pull the
            # robot ahead of the swarm, after which every genuine tick would be stale.
            self._jumped = tick.step
            counters.clock_jump += 1
            return
        self.ticked = True
        # a tick that comes before the previous one could be served replaces it: the steps
        # between are counted once, by the loop when it serves this one (skipped_steps)
        self.tick = tick
        self.tick_deadline_s = now_s + self.timeout_s

    def on_heard(self, heard: Heard, now_s: float, counters: Counters) -> None:
        if heard.step is None:
            return
        if heard.step < self.last_step:
            counters.rx_stale += 1
            return
        self.batches.setdefault(heard.step, []).extend(heard.messages)

    def due(self, now_s: float, state: RobotState, link: PositionSource) -> StepPlan | None:
        tick = self.tick
        if tick is None:
            return None
        k = tick.step
        want_ms = (k * self.period_ms) % _UINT32
        pos = link.position()
        # the first step of a robot that (re)started mid-mission: its vehicle is at the time
        # it was last driven to, earlier than k*T; this step's setpoint brings it to (k+1)*T
        have_pos = pos is not None and (pos[2] >= want_ms or self.last_step < 0)
        have_batch = (k - 1) in self.batches or not self.needs_batch
        timed_out = now_s >= self.tick_deadline_s
        if not ((have_pos and have_batch) or timed_out) or pos is None:
            return None
        return StepPlan(
            step=k,
            inbox=self.batches.pop(k - 1, []),
            position_ned=pos,
            target_time_boot_ms=want_ms,
            broadcast=tick.broadcast,
            scheduled_s=now_s,
            batch_missing=not have_batch,
        )

    def pass_over(self, plan: StepPlan) -> None:
        """Let this tick go by without a step (a restarted robot that has heard nobody yet):
        still never stepped, so its next first step takes its vehicle as it is."""
        self.tick = None
        for s in [s for s in self.batches if s < plan.step]:
            del self.batches[s]

    def taken(self, plan: StepPlan, counters: Counters) -> None:
        if plan.batch_missing:
            counters.timeouts_rx += 1
        if plan.position_ned[2] < plan.target_time_boot_ms:
            counters.timeouts_position += 1
        self.last_step = plan.step
        self.tick = None
        for s in [s for s in self.batches if s < plan.step - 1]:
            del self.batches[s]

    def wait_s(self, now_s: float) -> float:
        if self.tick is None:
            return 0.5
        return max(0.0, min(0.5, self.tick_deadline_s - now_s))

    def deadline_met(self, plan: StepPlan, done_s: float) -> bool:
        return True


class RealtimePacer:
    """Steps every period T of wall-clock time on the messages heard since the last step
    (a neighbour's newest message counts for ``hold_periods`` periods, so that jitter around
    a period boundary does not make it vanish for a step)."""

    wake_on_vehicle = False  #: the latest position is read when the period starts

    def __init__(self, spec: MissionSpec, hold_periods: float, clock: Clock = time) -> None:
        self.period_s = spec.period_s
        self.hold_s = hold_periods * spec.period_s
        self.clock = clock
        self.t0_s = 0.0
        self.boot_s = clock.monotonic()
        self.index = 0
        self.heard: dict[int, tuple[float, RobotMessage]] = {}
        self.start_at_s: float | None = None  #: monotonic time of step 0, from cmd/start
        self._started = False

    def started(self) -> bool:
        return self._started

    def command_start(self, at_unix_s: float | None, now_s: float) -> None:
        """``cmd/start``: step 0 at that wall-clock time (now if none), so that robots that
        share a clock step in phase."""
        delay = 0.0 if at_unix_s is None else at_unix_s - self.clock.time()
        if self.start_at_s is None:
            self.start_at_s = now_s + delay

    def start(self, now_s: float, link: PositionSource) -> bool:
        """Ready once the vehicle has a position and the start command came."""
        if link.position() is None or self.start_at_s is None:
            return False
        self._started = True
        self.t0_s = self.start_at_s
        # joining after step 0: take the current period, in phase with the others
        self.index = max(0, math.ceil((now_s - self.t0_s) / self.period_s))
        return True

    def on_tick(self, tick: Tick, now_s: float, counters: Counters) -> None:
        counters.clock_stale += 1  # no clock in realtime

    def on_heard(self, heard: Heard, now_s: float, counters: Counters) -> None:
        for m in heard.messages:
            seen = self.heard.get(m.sender)
            if seen is None or m.step >= seen[1].step:
                self.heard[m.sender] = (now_s, m)

    def due(self, now_s: float, state: RobotState, link: PositionSource) -> StepPlan | None:
        # a process starved of CPU between two steps (the soak's load, 11-44 on 2 cores) wakes
        # periods late: it steps once, now, on the current period, not on the first one it
        # missed; stamped with the missed one, its message would look that many periods older
        # to its neighbours than it is (agent.core.hearing), and theirs younger to it
        self.index = max(self.index, math.floor((now_s - self.t0_s) / self.period_s))
        scheduled = self.t0_s + self.index * self.period_s
        if now_s < scheduled:
            return None
        pos = link.position()
        if pos is None:
            return None
        fresh = now_s - self.hold_s
        inbox = [m for t, m in self.heard.values() if t >= fresh]
        return StepPlan(
            # the period's index, not the robot's own count of steps: robots that share the
            # start time then agree on the step, so the age of a message (its step against
            # the receiver's, agent.core.hearing) stays right after a robot missed periods
            step=self.index,
            inbox=inbox,
            position_ned=pos,
            target_time_boot_ms=self.time_boot_ms(now_s),
            broadcast=None,
            scheduled_s=scheduled,
        )

    def pass_over(self, plan: StepPlan) -> None:
        """Let this period go by without a step (a restarted robot that has heard nobody)."""
        self.index = self._next_index(self.clock.monotonic())

    def _next_index(self, now_s: float) -> int:
        """The period after this one, or after the one ``now_s`` is in if whole periods went
        by (skipped: the loop counts them when the next step's index jumps)."""
        return max(self.index + 1, math.floor((now_s - self.t0_s) / self.period_s) + 1)

    def time_boot_ms(self, now_s: float) -> int:
        """The setpoint stamp at monotonic time ``now_s``: ms since this pacer began (uint32)."""
        return int((now_s - self.boot_s) * 1000.0) % _UINT32

    def taken(self, plan: StepPlan, counters: Counters) -> None:
        now = self.clock.monotonic()
        self.index = self._next_index(now)
        for sender in [s for s, (t, _) in self.heard.items() if t < now - self.hold_s]:
            del self.heard[sender]

    def wait_s(self, now_s: float) -> float:
        return max(0.0, self.t0_s + self.index * self.period_s - now_s)

    def deadline_met(self, plan: StepPlan, done_s: float) -> bool:
        return done_s < plan.scheduled_s + self.period_s
