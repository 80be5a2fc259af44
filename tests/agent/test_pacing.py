"""agent.runtime.pacing: when the lockstep and realtime pacers step, fed ticks and messages
directly and read through a fake clock (no Zenoh, no sleep; exact times)."""

from __future__ import annotations

from dataclasses import replace

from fakes import FakeClock, FakeVehicle, corridor_spec

from agent.codec.mission import TimeMode
from agent.codec.wire import Tick
from agent.core.controller import initial_message, initial_state
from agent.core.messages import RobotMessage
from agent.net.counters import Counters
from agent.net.inbox import Heard
from agent.runtime.pacing import LockstepPacer, RealtimePacer, StepPlan

UINT32 = 2**32


def _message(sender: int, step: int) -> RobotMessage:
    spec = corridor_spec(n=5)
    return replace(initial_message(initial_state(sender, spec.mission), (0.5, 0.25)), step=step)


# ----------------------------------------------------------------------------------------
# lockstep: T = 100 ms, a 5 s deadline


def _fresh_lockstep() -> tuple[LockstepPacer, FakeVehicle, Counters]:
    """A pacer that has taken no tick yet (its first may be any step: a late joiner)."""
    pacer = LockstepPacer(corridor_spec(TimeMode.LOCKSTEP, period_s=0.1), 5.0, True)
    vehicle = FakeVehicle(pos=(1.0, 2.0, 0))
    assert pacer.start(0.0, vehicle) and pacer.started()
    return pacer, vehicle, Counters()


def _lockstep(needs_batch: bool = True) -> tuple[LockstepPacer, FakeVehicle, Counters]:
    """A pacer that has taken step 0 (its vehicle then answers each setpoint at (k+1) T)."""
    pacer = LockstepPacer(corridor_spec(TimeMode.LOCKSTEP, period_s=0.1), 5.0, needs_batch)
    vehicle = FakeVehicle(pos=(1.0, 2.0, 0))
    assert pacer.start(0.0, vehicle) and pacer.started()
    counters = Counters()
    pacer.on_heard(Heard(-1, ()), 0.0, counters)
    pacer.on_tick(Tick(0), 0.0, counters)
    plan = pacer.due(0.0, initial_state(0, corridor_spec().mission), vehicle)
    assert plan is not None and plan.step == 0
    pacer.taken(plan, counters)
    return pacer, vehicle, Counters()


def test_the_first_step_of_a_restarted_robot_takes_its_vehicle_as_it_is() -> None:
    """Tick 40 is its first: its vehicle was last driven (by the process before the restart)
    to step 12; no setpoint of this process is on its way, so it steps at once."""
    pacer = LockstepPacer(corridor_spec(TimeMode.LOCKSTEP, period_s=0.1), 5.0, True)
    vehicle = FakeVehicle(pos=(1.0, 2.0, 1200))
    counters = Counters()
    assert pacer.start(0.0, vehicle)
    pacer.on_heard(Heard(39, (_message(1, 39),)), 10.0, counters)
    pacer.on_tick(Tick(40), 10.0, counters)
    plan = pacer.due(10.0, initial_state(0, corridor_spec().mission), vehicle)
    assert plan == StepPlan(40, [_message(1, 39)], (1.0, 2.0, 1200), 4000, None, 10.0, False)
    pacer.taken(plan, counters)
    assert counters.timeouts_position == 1  # stepped on an older position: counted


def test_lockstep_starts_once_the_vehicle_reports_a_position() -> None:
    pacer = LockstepPacer(corridor_spec(), 5.0, True)
    assert not pacer.start(0.0, FakeVehicle(pos=None)) and not pacer.started()
    assert pacer.start(0.0, FakeVehicle(pos=(0.0, 0.0, 0))) and pacer.started()


def test_lockstep_steps_on_the_tick_once_batch_and_position_are_there() -> None:
    pacer, vehicle, counters = _lockstep()
    state = initial_state(0, corridor_spec().mission)
    assert pacer.due(10.0, state, vehicle) is None and pacer.wait_s(10.0) == 0.5  # no tick
    pacer.on_tick(Tick(1, broadcast=0.75), 10.0, counters)
    vehicle.pos = (1.0, 2.0, 99)  # older than tick 1's k * T = 100 ms
    assert pacer.due(10.0, state, vehicle) is None
    heard = (_message(1, 0), _message(2, 0))
    pacer.on_heard(Heard(0, heard), 10.0, counters)  # step 0's rx batch
    assert pacer.due(10.0, state, vehicle) is None  # the batch alone is not enough
    vehicle.pos = (1.0, 2.0, 100)
    plan = pacer.due(10.25, state, vehicle)
    assert plan == StepPlan(1, list(heard), (1.0, 2.0, 100), 100, 0.75, 10.25, False)
    pacer.taken(plan, counters)
    assert (pacer.last_step, pacer.tick, pacer.batches) == (1, None, {})
    assert counters == Counters()  # nothing missed, nothing counted
    assert pacer.due(10.25, state, vehicle) is None  # one step per tick


def test_lockstep_waits_until_the_deadline_then_steps_without_the_batch() -> None:
    pacer, vehicle, counters = _lockstep()
    state = initial_state(0, corridor_spec().mission)
    pacer.on_tick(Tick(1), 10.0, counters)
    vehicle.pos = (1.0, 2.0, 100)
    assert pacer.wait_s(10.0) == 0.5 and pacer.wait_s(14.75) == 0.25 and pacer.wait_s(16.0) == 0
    assert pacer.due(14.75, state, vehicle) is None
    plan = pacer.due(15.0, state, vehicle)  # tick time 10 s + the 5 s timeout
    assert plan == StepPlan(1, [], (1.0, 2.0, 100), 100, None, 15.0, True)
    pacer.taken(plan, counters)
    assert (counters.timeouts_rx, counters.timeouts_position) == (1, 0)


def test_lockstep_deadline_steps_on_an_old_position_and_counts_it() -> None:
    pacer, vehicle, counters = _lockstep()
    state = initial_state(0, corridor_spec().mission)
    pacer.on_tick(Tick(1), 10.0, counters)  # (tick 2 now would be a jump: refused)
    pacer.on_heard(Heard(0, (_message(1, 0),)), 10.0, counters)
    vehicle.pos = (1.0, 2.0, 50)  # tick 1 wants 100 ms
    assert pacer.due(14.5, state, vehicle) is None
    plan = pacer.due(15.5, state, vehicle)
    assert plan is not None and (plan.position_ned, plan.target_time_boot_ms) == ((1, 2, 50), 100)
    pacer.taken(plan, counters)
    assert (counters.timeouts_rx, counters.timeouts_position) == (0, 1)


def test_lockstep_without_a_relay_steps_on_the_position_alone() -> None:
    pacer, vehicle, counters = _lockstep(needs_batch=False)
    pacer.on_tick(Tick(1), 10.0, counters)
    vehicle.pos = (1.0, 2.0, 100)
    plan = pacer.due(10.0, initial_state(0, corridor_spec().mission), vehicle)
    assert plan == StepPlan(1, [], (1.0, 2.0, 100), 100, None, 10.0, False)


def test_lockstep_never_steps_without_any_position_even_past_the_deadline() -> None:
    pacer, vehicle, counters = _lockstep()
    pacer.on_tick(Tick(1), 10.0, counters)
    vehicle.pos = None
    assert pacer.due(100.0, initial_state(0, corridor_spec().mission), vehicle) is None


def test_lockstep_counts_skipped_and_stale_ticks() -> None:
    pacer, vehicle, counters = _lockstep()
    pacer.on_tick(Tick(1), 10.0, counters)
    pacer.on_tick(Tick(2), 10.5, counters)
    pacer.on_tick(Tick(3), 10.75, counters)
    pacer.on_tick(Tick(4), 11.0, counters)  # ticks 1..3 never served: the loop counts them
    assert (counters.skipped_steps, pacer.tick, pacer.tick_deadline_s) == (0, Tick(4), 16.0)
    pacer.on_tick(Tick(4), 11.0, counters)  # a repeat
    pacer.on_tick(Tick(2), 11.0, counters)  # an older one
    assert (counters.clock_stale, pacer.tick) == (2, Tick(4))
    vehicle.pos = (1.0, 2.0, 400)
    assert pacer.due(11.0, initial_state(0, corridor_spec().mission), vehicle) is None
    pacer.on_heard(Heard(3, ()), 11.0, counters)
    plan = pacer.due(11.0, initial_state(0, corridor_spec().mission), vehicle)
    assert plan is not None and plan.step == 4 and not plan.batch_missing
    pacer.taken(plan, counters)
    pacer.on_tick(Tick(4), 12.0, counters)  # a tick for a step already computed
    pacer.on_tick(Tick(3), 12.0, counters)
    assert counters.clock_stale == 4 and pacer.tick is None


def test_lockstep_drops_stale_batches_and_forgets_old_ones() -> None:
    pacer, vehicle, counters = _lockstep()
    state = initial_state(0, corridor_spec().mission)
    pacer.on_heard(Heard(None, (_message(1, 0),)), 0.0, counters)  # direct mode: no step
    assert pacer.batches == {}
    for s in (0, 1, 2):
        pacer.on_heard(Heard(s, (_message(1, s),)), 0.0, counters)
    pacer.on_heard(Heard(2, (_message(2, 2),)), 0.0, counters)  # two samples, one batch
    pacer.on_tick(Tick(2), 0.0, counters)  # after step 0: a jump, refused ...
    pacer.on_tick(Tick(3), 0.0, counters)  # ... until its successor confirms it
    vehicle.pos = (1.0, 2.0, 300)
    plan = pacer.due(0.0, state, vehicle)
    assert plan is not None and plan.inbox == [_message(1, 2), _message(2, 2)]
    pacer.taken(plan, counters)
    assert pacer.batches == {}  # steps 0 and 1 were too old to be used: gone
    pacer.on_heard(Heard(1, (_message(1, 1),)), 0.0, counters)  # behind the last step, 3
    pacer.on_heard(Heard(3, (_message(1, 3),)), 0.0, counters)  # the next step's batch
    assert counters.rx_stale == 1 and list(pacer.batches) == [3]


def test_lockstep_stamps_k_times_T_modulo_uint32() -> None:
    pacer, vehicle, counters = _lockstep(needs_batch=False)
    k = 42_949_673  # k * 100 ms = 2**32 + 4 ms
    pacer.on_tick(Tick(k - 1), 0.0, counters)  # a jump from step 0: taken once confirmed
    pacer.on_tick(Tick(k), 0.0, counters)
    vehicle.pos = (1.0, 2.0, 3)
    assert pacer.due(0.0, initial_state(0, corridor_spec().mission), vehicle) is None
    vehicle.pos = (1.0, 2.0, 4)
    plan = pacer.due(0.0, initial_state(0, corridor_spec().mission), vehicle)
    assert plan == StepPlan(k, [], (1.0, 2.0, 4), 4, None, 0.0, False)
    assert pacer.deadline_met(plan, 1e9)  # lockstep has no wall-clock deadline


# ----------------------------------------------------------------------------------------
# realtime: T = 0.25 s, messages count for 2 periods (0.5 s); times exact in binary


def _realtime() -> tuple[RealtimePacer, FakeClock, FakeVehicle, Counters]:
    clock = FakeClock(monotonic_s=1000.0, wall_s=1_700_000_000.0)
    pacer = RealtimePacer(corridor_spec(TimeMode.REALTIME, period_s=0.25), 2.0, clock)
    return pacer, clock, FakeVehicle(pos=(3.0, 4.0, 77)), Counters()


def test_realtime_starts_on_the_start_command_and_a_position() -> None:
    pacer, clock, vehicle, _ = _realtime()
    assert not pacer.start(1000.0, vehicle)  # no cmd/start yet
    pacer.command_start(clock.wall_s + 0.5, 1000.0)  # step 0 half a second from now
    pacer.command_start(clock.wall_s + 9.0, 1000.0)  # a repeat: the first one counts
    assert pacer.start_at_s == 1000.5
    assert not pacer.start(1000.0, FakeVehicle(pos=None)) and not pacer.started()
    assert pacer.start(1000.0, vehicle) and pacer.started()
    assert (pacer.t0_s, pacer.index, pacer.wait_s(1000.0)) == (1000.5, 0, 0.5)
    state = initial_state(0, corridor_spec().mission)
    assert pacer.due(1000.25, state, vehicle) is None
    plan = pacer.due(1000.5, state, vehicle)
    assert plan == StepPlan(0, [], (3.0, 4.0, 77), 500, None, 1000.5, False)


def test_realtime_start_without_a_time_is_now_and_a_late_joiner_takes_the_current_period() -> None:
    pacer, _, vehicle, _ = _realtime()
    pacer.command_start(None, 1000.0)
    assert pacer.start(1001.125, vehicle)  # 4.5 periods after step 0
    assert (pacer.t0_s, pacer.index, pacer.wait_s(1001.125)) == (1000.0, 5, 0.125)


def test_realtime_steps_on_what_was_heard_within_the_hold() -> None:
    pacer, _, vehicle, counters = _realtime()
    pacer.command_start(None, 1000.0)
    assert pacer.start(1000.0, vehicle)
    pacer.on_heard(Heard(None, (_message(1, 4),)), 999.5, counters)  # 0.5 s old at 1000
    pacer.on_heard(Heard(None, (_message(2, 5),)), 999.25, counters)  # 0.75 s old: gone
    pacer.on_heard(Heard(None, (_message(3, 6), _message(3, 5))), 999.75, counters)
    state = replace(initial_state(0, corridor_spec().mission), step=7)
    plan = pacer.due(1000.0, state, vehicle)
    assert plan is not None and plan.step == 0  # the period's index, whatever the robot's count
    assert plan.inbox == [_message(1, 4), _message(3, 6)]  # sender 3: its newest step
    pacer.on_tick(Tick(3), 1000.0, counters)  # realtime has no clock: a tick is stale
    assert counters == Counters(clock_stale=1)


def test_realtime_taken_in_time_keeps_the_schedule_and_prunes_old_messages() -> None:
    pacer, clock, vehicle, counters = _realtime()
    pacer.command_start(None, 1000.0)
    assert pacer.start(1000.0, vehicle)
    pacer.on_heard(Heard(None, (_message(1, 0),)), 999.5, counters)
    pacer.on_heard(Heard(None, (_message(2, 0),)), 1000.0, counters)
    plan = pacer.due(1000.0, initial_state(0, corridor_spec().mission), vehicle)
    assert plan is not None
    clock.monotonic_s = 1000.125  # the step took half a period
    pacer.taken(plan, counters)
    assert (pacer.index, counters.skipped_steps, pacer.wait_s(1000.125)) == (1, 0, 0.125)
    assert list(pacer.heard) == [2]  # sender 1's message is older than 0.5 s at 1000.125
    assert pacer.deadline_met(plan, 1000.125) and not pacer.deadline_met(plan, 1000.25)


def test_realtime_skips_the_periods_a_slow_step_ran_into_or_a_starved_process_slept() -> None:
    pacer, clock, vehicle, counters = _realtime()
    pacer.command_start(None, 1000.0)
    assert pacer.start(1000.0, vehicle)
    state = initial_state(0, corridor_spec().mission)
    plan = pacer.due(1000.0, state, vehicle)
    assert plan is not None
    clock.monotonic_s = 1000.375  # finished in period 1 (which began at 1000.25)
    pacer.taken(plan, counters)
    assert pacer.index == 2
    assert pacer.due(1000.375, state, vehicle) is None and pacer.wait_s(1000.375) == 0.125
    plan = pacer.due(1000.5, state, vehicle)
    assert plan is not None and (plan.step, plan.scheduled_s) == (2, 1000.5)  # period 1 gone
    clock.monotonic_s = 1001.25  # three periods later
    pacer.taken(plan, counters)
    assert pacer.index == 6 and not pacer.deadline_met(plan, 1001.25)
    plan = pacer.due(1001.5, state, vehicle)
    assert plan is not None and plan.step == 6  # the loop counts the jump (periods 3..5)
    clock.monotonic_s = 1001.625
    pacer.taken(plan, counters)
    assert pacer.index == 7
    # a process starved between two steps wakes in period 11, not 7: it steps once, as period
    # 11 (its message then has the age it has), and the loop counts periods 7..10 skipped
    plan = pacer.due(1002.8, state, vehicle)
    assert plan is not None and (plan.step, plan.scheduled_s) == (11, 1002.75)
    clock.monotonic_s = 1002.875
    pacer.taken(plan, counters)
    assert pacer.index == 12 and pacer.deadline_met(plan, 1002.875)
    assert counters == Counters()


def test_realtime_time_boot_ms_counts_from_the_pacer_and_wraps() -> None:
    pacer, _, _, _ = _realtime()
    assert pacer.time_boot_ms(1000.0) == 0 and pacer.time_boot_ms(1001.5) == 1500
    assert pacer.time_boot_ms(1000.0 + 1 + 2**-10) == 1000  # 1000.98 ms: whole ms, truncated
    assert pacer.time_boot_ms(1000.0 + 4_294_968.0) == 4_294_968_000 - UINT32  # 704


def test_lockstep_refuses_a_tick_that_jumps_until_its_successor_confirms_it() -> None:
    pacer, vehicle, counters = _fresh_lockstep()
    pacer.on_tick(Tick(7), 10.0, counters)  # the first tick may start anywhere (a late joiner)
    vehicle.pos = (1.0, 2.0, 700)
    pacer.on_heard(Heard(6, ()), 10.0, counters)
    plan = pacer.due(10.0, initial_state(0, corridor_spec().mission), vehicle)
    assert plan is not None and plan.step == 7
    pacer.taken(plan, counters)
    pacer.on_tick(Tick(1007), 10.5, counters)  # a forged step + 1000: refused
    pacer.on_tick(Tick(9), 10.5, counters)  # a jump of one: refused too (ticks are reliable)
    assert (counters.clock_jump, pacer.tick) == (2, None)
    pacer.on_tick(Tick(8), 11.0, counters)  # the genuine next one is taken
    assert (counters.clock_jump, counters.clock_stale, pacer.tick) == (2, 0, Tick(8))
    pacer.on_tick(Tick(20), 11.5, counters)  # ticks lost in a reconnection: 20, then 21
    pacer.on_tick(Tick(21), 12.0, counters)  # confirms it
    assert (counters.clock_jump, pacer.tick) == (3, Tick(21))
