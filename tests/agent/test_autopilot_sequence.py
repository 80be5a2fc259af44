"""Tests of agent.mavlink.autopilot.Sequencer: the agent's arming / offboard sequence, with no
socket.

The autopilot's side is played by hand (HEARTBEATs and COMMAND_ACKs as plain arguments); time
is a number passed in.
"""

from __future__ import annotations

import pytest

from agent.mavlink.autopilot import (
    ACK_TIMEOUT_S,
    MAX_TRIES,
    RETRY_S,
    STREAM_BEFORE_S,
    Flavour,
    Mode,
    Phase,
    Sequencer,
    custom_mode_for,
)
from agent.mavlink.setup import mavlink

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
OK = mavlink.MAV_RESULT_ACCEPTED
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
PX4 = mavlink.MAV_AUTOPILOT_PX4
HOLD_PX4 = custom_mode_for(Flavour.PX4, Mode.HOLD)
OFFBOARD_PX4 = custom_mode_for(Flavour.PX4, Mode.OFFBOARD)


def ready_sequencer(autopilot: int = PX4, custom: int = HOLD_PX4) -> tuple[Sequencer, list[str]]:
    """Heard a disarmed autopilot and a position; asked to engage at t = 0."""
    lines: list[str] = []
    seq = Sequencer(lines.append)
    seq.on_heartbeat(0.0, autopilot, CUSTOM, custom)
    seq.on_position(0.0)
    seq.request(0.0)
    return seq, lines


def test_px4_sequence_streams_then_arms_then_switches_to_offboard() -> None:
    seq, lines = ready_sequencer()
    assert lines == ["autopilot: px4, disarmed, mode AUTO.LOITER"]
    assert seq.phase is Phase.STREAMING and seq.streams_before_arming
    assert seq.poll(STREAM_BEFORE_S - 0.01) is None  # streaming first, as PX4 wants
    arm = seq.poll(STREAM_BEFORE_S)
    assert arm is not None and (arm.command, arm.params[0], arm.confirmation) == (ARM, 1.0, 0)
    assert seq.phase is Phase.ARMING and seq.streams_before_arming
    assert seq.poll(STREAM_BEFORE_S + 0.1) is None  # waiting for the ACK
    seq.on_ack(0.7, ARM, OK)
    mode = seq.poll(0.7)
    assert mode is not None and mode.command == SET_MODE and mode.params[:3] == (1.0, 6.0, 0.0)
    assert seq.phase is Phase.SWITCHING and not seq.streams_before_arming  # lockstep: quiet now
    seq.on_ack(0.8, SET_MODE, OK)
    assert seq.engaged and lines[-1] == "autopilot: armed and in OFFBOARD"
    seq.on_heartbeat(0.9, PX4, CUSTOM, HOLD_PX4)  # sent before the switch: within the grace
    assert seq.engaged
    assert seq.status() == {
        "phase": "engaged", "autopilot": "px4", "armed": False, "mode": "AUTO.LOITER",
        "refusal": None, "released": None,
    }  # fmt: skip


def test_ardupilot_gets_guided_and_an_armed_vehicle_is_not_armed_again() -> None:
    lines: list[str] = []
    seq = Sequencer(lines.append)
    seq.request(0.0)  # asked before anything was heard: waits
    seq.on_position(0.0)
    assert seq.phase is Phase.WAITING and seq.poll(5.0) is None
    seq.on_heartbeat(1.0, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, CUSTOM | ARMED, 5)
    assert seq.phase is Phase.STREAMING
    mode = seq.poll(1.0 + STREAM_BEFORE_S)
    assert mode is not None and mode.command == SET_MODE and mode.params[:3] == (1.0, 4.0, 0.0)
    seq.on_ack(2.0, SET_MODE, OK)
    assert seq.engaged and lines[-1] == "autopilot: armed and in GUIDED"


def test_already_engaged_needs_no_command() -> None:
    seq, _ = ready_sequencer(custom=OFFBOARD_PX4)
    seq.on_heartbeat(0.1, PX4, CUSTOM | ARMED, OFFBOARD_PX4)
    assert seq.poll(STREAM_BEFORE_S) is None and seq.engaged


def test_a_denied_arm_is_one_clear_line_with_the_autopilots_reason() -> None:
    seq, lines = ready_sequencer()
    seq.poll(STREAM_BEFORE_S)
    seq.on_statustext("Arming denied: pre-arm check failed (not ready)")
    seq.on_ack(0.6, ARM, mavlink.MAV_RESULT_DENIED)
    assert seq.phase is Phase.REFUSED and seq.poll(10.0) is None
    want = (
        "arming refused: MAV_RESULT_DENIED "
        "(autopilot: 'Arming denied: pre-arm check failed (not ready)')"
    )
    assert seq.refusal == want and lines[-1] == f"autopilot: {want}; not flying"
    assert seq.status()["refusal"] == want


def test_temporarily_rejected_is_retried_after_a_pause_then_accepted() -> None:
    seq, _ = ready_sequencer()
    t = STREAM_BEFORE_S
    first = seq.poll(t)
    assert first is not None
    seq.on_ack(t, ARM, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
    assert seq.poll(t + RETRY_S - 0.01) is None and seq.streams_before_arming
    again = seq.poll(t + RETRY_S)
    assert again is not None and again.command == ARM and again.confirmation == 1
    seq.on_ack(t + RETRY_S, ARM, OK)
    assert seq.phase is Phase.SWITCHING


def test_temporarily_rejected_every_time_gives_up_after_max_tries() -> None:
    seq, lines = ready_sequencer()
    t, sent = STREAM_BEFORE_S, 0
    while seq.phase is Phase.ARMING or sent == 0:
        if seq.poll(t) is not None:
            sent += 1
            seq.on_ack(t, ARM, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        t += 0.25
    assert sent == MAX_TRIES and seq.phase is Phase.REFUSED
    assert lines[-1] == (
        f"autopilot: arming refused: MAV_RESULT_TEMPORARILY_REJECTED after {MAX_TRIES} tries; "
        "not flying"
    )


def test_no_ack_is_resent_with_a_rising_confirmation_then_given_up() -> None:
    seq, lines = ready_sequencer()
    t, confirmations = STREAM_BEFORE_S, []
    while seq.phase is Phase.ARMING or not confirmations:
        request = seq.poll(t)
        if request is not None:
            confirmations.append(request.confirmation)
        t += ACK_TIMEOUT_S / 4
    assert confirmations == list(range(MAX_TRIES))
    assert lines[-1] == f"autopilot: arming: no COMMAND_ACK after {MAX_TRIES} tries; not flying"


def test_acks_for_other_commands_are_ignored() -> None:
    seq, _ = ready_sequencer()
    seq.poll(STREAM_BEFORE_S)
    seq.on_ack(0.6, SET_MODE, mavlink.MAV_RESULT_DENIED)  # not what we asked
    seq.on_ack(0.6, ARM, mavlink.MAV_RESULT_IN_PROGRESS)
    assert seq.phase is Phase.ARMING and seq.poll(0.6 + ACK_TIMEOUT_S - 0.01) is None


def test_an_unknown_autopilot_is_refused() -> None:
    seq, lines = ready_sequencer(autopilot=mavlink.MAV_AUTOPILOT_GENERIC, custom=0)
    assert seq.phase is Phase.REFUSED
    assert "autopilot type 0: not PX4 or ArduPilot" in lines[-1]


@pytest.mark.parametrize(
    ("base", "custom", "why"),
    [(CUSTOM, OFFBOARD_PX4, "the vehicle disarmed"),
     (CUSTOM | ARMED, HOLD_PX4, "the vehicle left offboard: now AUTO.LOITER")],
)  # fmt: skip
def test_losing_offboard_is_reported_and_respected(base: int, custom: int, why: str) -> None:
    seq, lines = ready_sequencer()
    seq.poll(STREAM_BEFORE_S)
    seq.on_ack(0.6, ARM, OK)
    seq.poll(0.6)
    seq.on_ack(0.7, SET_MODE, OK)
    seq.on_heartbeat(2.0, PX4, CUSTOM | ARMED, OFFBOARD_PX4)
    assert seq.engaged
    seq.on_heartbeat(3.0, PX4, base, custom)
    assert seq.phase is Phase.RELEASED and seq.released == why
    assert lines[-1] == f"autopilot: {why}; not taking control back"
    assert seq.poll(10.0) is None  # no re-arming, no mode change


def test_a_lost_ack_is_made_up_for_by_the_heartbeat() -> None:
    seq, _ = ready_sequencer()
    assert seq.poll(STREAM_BEFORE_S) is not None  # ARM sent; its ACK never comes
    seq.on_heartbeat(1.0, PX4, CUSTOM | ARMED, HOLD_PX4)
    mode = seq.poll(1.0)
    assert seq.phase is Phase.SWITCHING and mode is not None and mode.command == SET_MODE
    seq.on_heartbeat(2.0, PX4, CUSTOM | ARMED, OFFBOARD_PX4)
    assert seq.engaged and seq.poll(5.0) is None


def test_a_vehicle_that_disarmed_during_the_takeover_is_armed_again_once() -> None:
    """Taken over armed in its failsafe hold (its agent restarted), the vehicle lands and
    disarms between our look and our mode change: the engagement rested on a stale "armed",
    so the sequence arms it again, once; a second disarm before a confirmation is a release.
    (The soak's restarted robot 6 was lost this way 0.7 s after taking OFFBOARD.)"""
    lines: list[str] = []
    seq = Sequencer(lines.append)
    seq.on_heartbeat(0.0, PX4, CUSTOM | ARMED, HOLD_PX4)  # armed, in its failsafe hold
    seq.on_position(0.0)
    seq.request(0.0)
    mode = seq.poll(STREAM_BEFORE_S)
    assert mode is not None and mode.command == SET_MODE  # armed: no ARM first
    seq.on_ack(0.6, SET_MODE, OK)  # meanwhile it landed and disarmed
    assert seq.engaged and lines[-1] == "autopilot: armed and in OFFBOARD"
    seq.on_heartbeat(1.3, PX4, CUSTOM, OFFBOARD_PX4)  # disarmed, in offboard
    assert seq.phase is Phase.ARMING and seq.released is None
    assert lines[-1] == "autopilot: the vehicle disarmed before it was seen engaged; arming again"
    arm = seq.poll(1.3)
    assert arm is not None and (arm.command, arm.params[0]) == (ARM, 1.0)
    seq.on_ack(1.4, ARM, OK)
    assert seq.engaged
    seq.on_heartbeat(2.3, PX4, CUSTOM, OFFBOARD_PX4)  # disarmed again: no second time
    assert seq.phase is Phase.RELEASED and seq.released == "the vehicle disarmed"


def test_a_disarm_after_the_engagement_was_seen_is_respected() -> None:
    """Once a HEARTBEAT said armed and in offboard, a disarm is the vehicle's (or an
    operator's) decision: released, never armed again."""
    seq, _ = ready_sequencer()
    seq.poll(STREAM_BEFORE_S)
    seq.on_ack(0.6, ARM, OK)
    seq.poll(0.6)
    seq.on_ack(0.7, SET_MODE, OK)
    seq.on_heartbeat(1.5, PX4, CUSTOM | ARMED, OFFBOARD_PX4)  # seen engaged
    seq.on_heartbeat(2.5, PX4, CUSTOM, OFFBOARD_PX4)
    assert seq.phase is Phase.RELEASED and seq.poll(10.0) is None
