"""Tests of netsim.vehicle.autopilot: the emulated autopilot's state machine, with no socket.

Messages go in as pymavlink message objects, time as integers (ms); what comes out is
checked field by field.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent.mavlink.autopilot import (
    Flavour,
    Mode,
    custom_mode_for,
    mode_from_command,
    mode_name,
    mode_of,
    set_mode_params,
)
from agent.mavlink.setup import mavlink
from netsim.vehicle.autopilot import (
    FORCE_MAGIC,
    GEODETIC_ORIGIN,
    Autopilot,
    AutopilotConfig,
    LandedState,
    home_message,
    ping_reply,
    position_messages,
)

HOME = home_message(GEODETIC_ORIGIN, (0.0, 0.0, 0.0))
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE


def command(cmd: int, *params: float) -> mavlink.MAVLink_message:
    p = (*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)[:7]
    msg = mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p)
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=255, srcComponent=190)
    return msg


def send(ap: Autopilot, now_ms: int, msg: mavlink.MAVLink_message) -> tuple[int, list[str]]:
    """The COMMAND_ACK result and the STATUSTEXTs of one command."""
    replies = ap.handle(now_ms, msg, -5.0, HOME)
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].command == getattr(msg, "command", 11)
    assert (acks[0].target_system, acks[0].target_component) == (255, 190)
    return acks[0].result, [m.text for m in replies if m.get_type() == "STATUSTEXT"]


def offboard(flavour: Flavour = Flavour.PX4) -> mavlink.MAVLink_message:
    return command(SET_MODE, *set_mode_params(flavour, Mode.OFFBOARD))


def engaged(**kwargs: object) -> Autopilot:
    """Armed, in offboard, following a setpoint received at t = 0."""
    kwargs.setdefault("setpoint_timeout_ms", 500)  # the times below are written for 500 ms
    ap = Autopilot(AutopilotConfig(**kwargs))  # type: ignore[arg-type]
    assert send(ap, 0, command(ARM, 1.0))[0] == mavlink.MAV_RESULT_ACCEPTED
    ap.on_setpoint(0, (1.0, 2.0, -5.0))
    assert send(ap, 0, offboard(ap.config.flavour))[0] == mavlink.MAV_RESULT_ACCEPTED
    assert ap.following
    return ap


# --- the mode tables (agent.mavlink.autopilot), as PX4 and ArduPilot define them
# --------------------


def test_mode_encodings_are_px4s_and_arducopters() -> None:
    assert custom_mode_for(Flavour.PX4, Mode.OFFBOARD) == 6 << 16
    assert custom_mode_for(Flavour.PX4, Mode.HOLD) == (4 << 16) | (3 << 24)  # AUTO.LOITER
    assert custom_mode_for(Flavour.PX4, Mode.LAND) == (4 << 16) | (6 << 24)  # AUTO.LAND
    assert [custom_mode_for(Flavour.ARDUPILOT, m) for m in Mode] == [5, 4, 9]
    assert mode_name(Flavour.PX4, 4 << 16 | 3 << 24) == "AUTO.LOITER"
    assert mode_name(Flavour.PX4, 3 << 16) == "POSCTL" and mode_of(Flavour.PX4, 3 << 16) is None
    assert mode_name(Flavour.ARDUPILOT, 4) == "GUIDED"
    assert set_mode_params(Flavour.PX4, Mode.OFFBOARD) == (1.0, 6.0, 0.0)
    assert set_mode_params(Flavour.ARDUPILOT, Mode.OFFBOARD) == (1.0, 4.0, 0.0)
    for flavour in Flavour:
        for mode in Mode:
            custom = mode_from_command(flavour, *set_mode_params(flavour, mode))
            assert custom is not None and mode_of(flavour, custom) is mode
    assert mode_from_command(Flavour.PX4, 29.0, 6.0, 0.0) == 6 << 16  # mavutil's param1
    assert mode_from_command(Flavour.PX4, 0.0, 6.0, 0.0) is None  # not a custom mode
    assert mode_from_command(Flavour.PX4, math.nan, 6.0, 0.0) is None


# --- boot, HEARTBEAT, status ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flavour", "autopilot", "hold"),
    [(Flavour.PX4, mavlink.MAV_AUTOPILOT_PX4, 4 << 16 | 3 << 24),
     (Flavour.ARDUPILOT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 5)],
)  # fmt: skip
def test_boots_disarmed_in_hold_and_says_so(flavour: Flavour, autopilot: int, hold: int) -> None:
    ap = Autopilot(AutopilotConfig(flavour=flavour, setpoint_timeout_ms=500))
    hb = ap.heartbeat_message()
    assert (hb.type, hb.autopilot, hb.custom_mode) == (mavlink.MAV_TYPE_QUADROTOR, autopilot, hold)
    assert hb.base_mode == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert ap.extended_sys_state_message().landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert ap.position_target_message(0) is None
    armed = engaged(flavour=flavour).heartbeat_message()
    assert armed.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert armed.custom_mode == custom_mode_for(flavour, Mode.OFFBOARD)
    assert armed.system_status == mavlink.MAV_STATE_ACTIVE


def test_sys_status_prearm_bit_follows_readiness() -> None:
    bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert Autopilot().sys_status_message().onboard_control_sensors_health & bit
    not_ready = Autopilot(AutopilotConfig(ready=False)).sys_status_message()
    assert not not_ready.onboard_control_sensors_health & bit
    assert not_ready.onboard_control_sensors_present & bit


def test_requested_messages_come_with_their_ack() -> None:
    ap = Autopilot(AutopilotConfig(system_id=7))
    replies = ap.handle(0, command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148.0), 0.0, HOME)
    assert [m.get_type() for m in replies] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    version = replies[1]
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and version.uid == 7
    assert version.flight_sw_version >> 16 == (1 << 8) | 15  # PX4 v1.15
    replies = ap.handle(0, command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242.0), 0.0, HOME)
    assert replies[1] is HOME
    caps = ap.handle(0, command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0), 0.0, HOME)
    assert caps[1].get_type() == "AUTOPILOT_VERSION"
    assert send(ap, 0, command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999.0))[0] == (
        mavlink.MAV_RESULT_UNSUPPORTED
    )
    assert send(ap, 0, command(mavlink.MAV_CMD_NAV_TAKEOFF))[0] == mavlink.MAV_RESULT_UNSUPPORTED
    assert ap.counters.commands == 5 and ap.counters.refused == 2


# --- arming ---------------------------------------------------------------------------------


def test_arm_refused_when_not_ready_or_without_a_position_estimate() -> None:
    ap = Autopilot(AutopilotConfig(ready=False))
    result, texts = send(ap, 0, command(ARM, 1.0))
    assert result == mavlink.MAV_RESULT_DENIED and "pre-arm check failed" in texts[0]
    assert not ap.armed
    assert send(ap, 0, command(ARM, 1.0, FORCE_MAGIC))[0] == mavlink.MAV_RESULT_ACCEPTED
    warming = Autopilot(has_estimate=False)
    result, texts = send(warming, 0, command(ARM, 1.0))
    assert result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and "no position estimate" in texts[0]
    warming.has_estimate = True
    assert send(warming, 100, command(ARM, 1.0))[0] == mavlink.MAV_RESULT_ACCEPTED
    assert warming.armed and warming.landed is LandedState.IN_AIR
    assert ap.counters.refused == 1 and warming.counters.refused == 1


def test_disarm_in_the_air_needs_force() -> None:
    ap = engaged()
    result, texts = send(ap, 0, command(ARM, 0.0))
    assert result == mavlink.MAV_RESULT_DENIED and "not landed" in texts[0] and ap.armed
    assert send(ap, 0, command(ARM, 0.0, FORCE_MAGIC))[0] == mavlink.MAV_RESULT_ACCEPTED
    assert not ap.armed and not ap.following


# --- modes ----------------------------------------------------------------------------------


def test_px4_refuses_offboard_without_a_setpoint_stream() -> None:
    ap = Autopilot(AutopilotConfig(setpoint_timeout_ms=500))  # the times below: for 500 ms
    send(ap, 0, command(ARM, 1.0))
    result, texts = send(ap, 0, offboard())
    assert result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and "no setpoint stream" in texts[0]
    assert not ap.on_setpoint(1000, (3.0, 4.0, -5.0))  # remembered, not followed
    echo = ap.position_target_message(1000)
    assert echo is not None and (echo.x, echo.y, echo.z) == (3.0, 4.0, -5.0)
    assert send(ap, 1600, offboard())[0] == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # 600 ms old
    ap.on_setpoint(1700, (3.0, 4.0, -5.0))
    assert send(ap, 2200, offboard())[0] == mavlink.MAV_RESULT_ACCEPTED  # 500 ms: still a stream
    assert ap.following and ap.mode_name == "OFFBOARD"


def test_ardupilot_guided_needs_no_stream_and_unknown_modes_are_denied() -> None:
    ap = Autopilot(AutopilotConfig(flavour=Flavour.ARDUPILOT))
    send(ap, 0, command(ARM, 1.0))
    assert send(ap, 0, offboard(Flavour.ARDUPILOT))[0] == mavlink.MAV_RESULT_ACCEPTED
    assert ap.following and ap.mode_name == "GUIDED"
    result, texts = send(ap, 0, command(SET_MODE, 1.0, 0.0))  # STABILIZE: not emulated
    assert result == mavlink.MAV_RESULT_DENIED and "STABILIZE not available" in texts[0]
    set_mode = mavlink.MAVLink_set_mode_message(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)
    set_mode._header = mavlink.MAVLink_header(11, srcSystem=255, srcComponent=190)
    assert send(ap, 0, set_mode)[0] == mavlink.MAV_RESULT_ACCEPTED  # the SET_MODE message too
    assert ap.mode is Mode.HOLD and not ap.following
    assert send(ap, 0, offboard(Flavour.ARDUPILOT))[0] == mavlink.MAV_RESULT_ACCEPTED
    assert send(ap, 0, command(SET_MODE, 1.0, 17.0))[0] == mavlink.MAV_RESULT_ACCEPTED  # BRAKE
    assert ap.mode is Mode.HOLD and ap.mode_name == "LOITER"


def test_nav_land_lands_where_it_is() -> None:
    ap = engaged()
    assert send(ap, 1000, command(mavlink.MAV_CMD_NAV_LAND))[0] == mavlink.MAV_RESULT_ACCEPTED
    assert ap.mode is Mode.LAND and ap.landed is LandedState.LANDING and not ap.failsafe
    assert ap.land_down_m(3000) == pytest.approx(-3.0)
    assert [t.text for t in ap.update(6000, 0.0)] == ["Landing detected, disarmed"]
    assert not ap.armed and ap.counters.landings == 0  # asked for: not a failsafe landing


@given(
    cmd=st.sampled_from([ARM, SET_MODE, mavlink.MAV_CMD_REQUEST_MESSAGE, 511, 520, 0, 65535]),
    params=st.lists(st.floats(width=32), min_size=7, max_size=7),
)
def test_any_params_get_an_answer_never_an_exception(cmd: int, params: list[float]) -> None:
    """MAVSDK sends NaN for unused params; garbage must not crash the emulator either."""
    ap = Autopilot()
    replies = ap.handle(0, command(cmd, *params), 0.0, HOME)
    assert [m.get_type() for m in replies].count("COMMAND_ACK") == 1


# --- failsafe -------------------------------------------------------------------------------


def test_failsafe_holds_when_setpoints_stop_then_lands_and_disarms() -> None:
    ap = engaged()
    assert ap.update(500, -5.0) == [] and ap.following  # 500 ms is not "more than 0.5 s"
    texts = ap.update(501, -5.0)
    assert [t.text for t in texts] == ["Failsafe: offboard lost, AUTO.LOITER"]
    assert ap.mode is Mode.HOLD and ap.armed and ap.failsafe and not ap.following
    assert ap.heartbeat_message().system_status == mavlink.MAV_STATE_CRITICAL
    ap.on_setpoint(600, (9.0, 9.0, -5.0))  # coming back does not re-engage (as PX4)
    assert not ap.following
    assert ap.update(2500, -5.0) == [] and ap.land_down_m(2500) is None
    assert [t.text for t in ap.update(2501, -5.0)] == ["Failsafe: AUTO.LAND"]
    assert ap.landed is LandedState.LANDING
    assert ap.extended_sys_state_message().landed_state == mavlink.MAV_LANDED_STATE_LANDING
    assert ap.land_down_m(4501) == pytest.approx(-3.0)  # 1 m/s
    assert ap.update(7000, -0.5) == [] and ap.armed
    assert [t.text for t in ap.update(7501, 0.0)] == ["Landing detected, disarmed"]
    assert not ap.armed and ap.landed is LandedState.ON_GROUND
    assert (ap.counters.failsafes, ap.counters.landings) == (1, 1)


def test_lockstep_step_is_not_a_lost_stream_but_two_are() -> None:
    ap = engaged(step_ms=1000)  # T = 1 s: one setpoint per second is the stream
    assert ap.update(1000, -5.0) == [] and ap.following
    ap.on_setpoint(1000, (1.0, 2.0, -5.0))
    assert ap.update(2000, -5.0) == [] and ap.following
    assert ap.update(2001, -5.0) and ap.mode is Mode.HOLD  # more than one step missed


def test_asking_for_offboard_again_after_a_failsafe_works_with_a_stream() -> None:
    ap = engaged()
    ap.update(600, -5.0)
    assert ap.mode is Mode.HOLD
    ap.on_setpoint(700, (1.0, 1.0, -5.0))
    assert send(ap, 800, offboard())[0] == mavlink.MAV_RESULT_ACCEPTED
    assert ap.following and not ap.failsafe


def test_position_messages_put_local_ned_on_the_documented_origin() -> None:
    local, glob, att = position_messages(1234, (111.0, -222.0, -10.0), (1.0, -2.0, 0.5))
    assert (local.x, local.y, local.z, local.time_boot_ms) == (111.0, -222.0, -10.0, 1234)
    r = 6378137.0
    lat = GEODETIC_ORIGIN.lat_deg + math.degrees(111.0 / r)
    lon = GEODETIC_ORIGIN.lon_deg + math.degrees(
        -222.0 / (r * math.cos(math.radians(GEODETIC_ORIGIN.lat_deg)))
    )
    assert (glob.lat, glob.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert (glob.alt, glob.relative_alt) == (498_000, 10_000)
    assert (glob.vx, glob.vy, glob.vz) == (100, -200, 50) and att.yaw == 0.0


def test_ping_requests_are_answered_to_the_sender() -> None:
    ping = mavlink.MAVLink_ping_message(123456789, 7, 0, 0)
    ping._header = mavlink.MAVLink_header(ping.id, srcSystem=255, srcComponent=190)
    reply = ping_reply(ping)
    assert reply is not None
    assert (reply.time_usec, reply.seq, reply.target_system, reply.target_component) == (
        123456789, 7, 255, 190,
    )  # fmt: skip
    answer = mavlink.MAVLink_ping_message(1, 1, 1, 1)  # an answer: not answered again
    assert ping_reply(answer) is None
