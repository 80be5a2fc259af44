"""The emulated autopilot over real UDP: the agent's arming sequence (agent.mavlink.link +
agent.mavlink.autopilot) against it, its failsafe, and MAVSDK (not our code) flying it as PX4.

Emulators run on threads with ephemeral ports; every wait polls a condition with a timeout.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator

import pytest
from harness import drive, emulator_thread, wait_for

from agent.mavlink.autopilot import Flavour, Mode, Phase
from agent.mavlink.link import VehicleLink
from agent.mavlink.setup import import_mavutil, mavlink
from netsim.vehicle.autopilot import AutopilotOptions
from netsim.vehicle.config import TimeMode, VehiclesConfig
from netsim.vehicle.emulator import VehicleEmulator

T_MS = 100


def realtime(
    *initial: tuple[float, float], down_m: float = 0.0, first_index: int = 0, **autopilot: object
) -> VehiclesConfig:
    """Realtime vehicles at 50 Hz; ``autopilot``: AutopilotOptions fields."""
    return VehiclesConfig(
        rate_hz=50.0, down_m=down_m, first_index=first_index,
        autopilot=AutopilotOptions(**autopilot),  # type: ignore[arg-type]
        initial_m=tuple(initial), base_port=0, zenoh=None, time_mode=TimeMode.REALTIME,
    )  # fmt: skip


@pytest.fixture
def lines() -> list[str]:
    return []


@pytest.mark.parametrize(
    ("flavour", "hold", "offboard"),
    [(Flavour.PX4, "AUTO.LOITER", "OFFBOARD"), (Flavour.ARDUPILOT, "LOITER", "GUIDED")],
)
def test_agent_arms_and_switches_to_offboard_after_streaming(
    lines: list[str], flavour: Flavour, hold: str, offboard: str
) -> None:
    with (
        emulator_thread(realtime((10.0, 20.0), down_m=-5.0, flavour=flavour)) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[0]}", 1, log=lines.append) as link,
    ):
        ap = emu.vehicles[0].autopilot
        link.start_control(arm=True, keepalive=True)
        assert not link.ready()
        drive(link, link.ready)
        assert ap.armed and ap.mode is Mode.OFFBOARD and ap.following
        assert ap.target == (10.0, 20.0, -5.0)  # it streamed where the vehicle is
        assert lines == [
            f"autopilot: {flavour.value}, disarmed, mode {hold}",
            f"autopilot: armed and in {offboard}",
        ]
        assert emu.totals().ignored >= 2  # setpoints before offboard: not followed
        assert emu.autopilot_totals().refused == 0 and link.stats.acks == 2
        link.send_target(12.0, 20.0, -5.0, 0)
        deadline = time.monotonic() + 1.5  # 1.5x the timeout: the stream keeps it in offboard
        drive(link, lambda: time.monotonic() > deadline)
        assert ap.following and emu.autopilot_totals().failsafes == 0
        assert math.dist(emu.positions()[0], (12.0, 20.0, -5.0)) < 1e-3
        assert link.autopilot_status()["mode"] == offboard


def test_agent_reports_a_refused_arm_and_does_not_fly(lines: list[str]) -> None:
    with (
        emulator_thread(
            realtime((0.0, 0.0), (5.0, 5.0), first_index=3, not_ready=frozenset({4}))
        ) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[1]}", 5, log=lines.append) as link,
    ):
        link.start_control(arm=True, keepalive=True)
        drive(link, lambda: link.autopilot.phase is Phase.REFUSED)
        assert not link.ready() and not emu.vehicles[1].autopilot.armed
        want = (
            "arming refused: MAV_RESULT_DENIED "
            "(autopilot: 'Arming denied: pre-arm check failed (not ready)')"
        )
        assert lines[-1] == f"autopilot: {want}; not flying"
        assert link.autopilot_status()["refusal"] == want
        assert emu.autopilot_totals().refused == 1


def test_lockstep_arming_leaves_the_first_exchange_as_it_was(lines: list[str]) -> None:
    """Arming in lockstep sends setpoints stamped 0 before offboard: they must not move the
    vehicle or advance its time, so step 0 is still answered at T exactly (test_equivalence)."""
    cfg = VehiclesConfig(initial_m=((1.0, 2.0),), base_port=0, period_ms=T_MS, zenoh=None)
    with (
        emulator_thread(cfg) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[0]}", 1, log=lines.append) as link,
    ):
        link.start_control(arm=True, keepalive=False)
        drive(link, link.ready)
        settle = time.monotonic() + 0.5  # nothing more may go out until step 0
        sent = link.stats.sent
        drive(link, lambda: time.monotonic() > settle)
        assert link.stats.sent - sent <= 1  # at most a HEARTBEAT
        assert emu.totals().setpoints == 0 and emu.vehicles[0].time_ms == 0
        assert link.position() == (1.0, 2.0, 0)
        link.send_target(3.0, 4.0, 0.0, 0)
        assert link.wait_position(T_MS, 3.0) == (3.0, 4.0, T_MS)


def test_lockstep_failsafe_runs_on_emulated_time() -> None:
    """Lockstep: the failsafe clock is k*T of the latest step sent to any vehicle of the
    process, not the wall clock: a vehicle whose agent stops while the others step on holds
    once it has missed more than max(1 s, T) of emulated time; nothing happens while the
    whole swarm waits, however long."""
    cfg = VehiclesConfig(
        initial_m=((0.0, 0.0), (5.0, 5.0)), base_port=0, period_ms=T_MS, zenoh=None,
        autopilot=AutopilotOptions(start_engaged=True),
    )  # fmt: skip
    with emulator_thread(cfg) as emu:
        links = [VehicleLink(f"udpout:127.0.0.1:{p}", i + 1) for i, p in enumerate(emu.ports)]
        try:
            for link in links:
                link.wait_position(0, 3.0)
            aps = [v.autopilot for v in emu.vehicles]
            for k in range(3):  # both step
                for link in links:
                    link.send_target(float(k), 0.0, 0.0, k * T_MS)
                for link in links:
                    assert link.wait_position((k + 1) * T_MS, 3.0) is not None
            pause = time.monotonic() + 0.8  # the swarm waits (wall clock): no failsafe
            wait_for(lambda: time.monotonic() > pause, 2.0)
            assert all(ap.following for ap in aps)
            for k in range(3, 15):  # only vehicle 0 steps on; vehicle 1's agent is gone
                links[0].send_target(float(k), 0.0, 0.0, k * T_MS)
                assert links[0].wait_position((k + 1) * T_MS, 3.0) is not None
                silent_ms = k * T_MS - 2 * T_MS  # since vehicle 1's last setpoint
                if silent_ms <= 1000:
                    assert aps[1].following, k
            wait_for(lambda: aps[1].mode is Mode.HOLD, 3.0, "vehicle 1 to hold")
            assert aps[0].following and aps[1].failsafe and emu.autopilot_totals().failsafes == 1
        finally:
            for link in links:
                link.close()


def test_setpoints_stopping_mean_hold_then_land_then_disarm() -> None:
    cfg = realtime((0.0, 0.0), down_m=-1.0, start_engaged=True, hold_before_land_ms=300)
    with (
        emulator_thread(cfg) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[0]}", 1) as link,
    ):
        ap = emu.vehicles[0].autopilot
        link.wait_position(0, 3.0)
        for _ in range(3):  # a short stream toward a far target, then silence
            link.send_target(100.0, 0.0, -1.0, 0)
            drive(link, lambda: emu.positions()[0][0] > 0.0)
        wait_for(lambda: ap.mode is Mode.HOLD, 3.0, "the failsafe hold")
        assert ap.armed and ap.failsafe
        north = emu.positions()[0][0]
        assert 0.0 < north < 20.0  # it stopped well short of the target
        wait_for(lambda: ap.mode is Mode.LAND, 3.0, "the failsafe landing")
        wait_for(lambda: not ap.armed, 5.0, "touch-down and disarm")
        n, e, d = emu.positions()[0]
        assert d == 0.0 and abs(n - north) < 5.0 and e == 0.0  # came down where it held
        assert (emu.autopilot_totals().failsafes, emu.autopilot_totals().landings) == (1, 1)
        drive(
            link, lambda: link.autopilot.custom_mode == ap.custom_mode and not link.autopilot.armed
        )
        assert link.autopilot_status()["mode"] == "AUTO.LAND"


def test_a_stall_of_the_emulator_itself_is_not_a_lost_stream() -> None:
    """The whole machine stands still (a loaded host: the agents' setpoints stop, and so does
    the emulator): its clock jumps 2 s while it was not looking.  Its autopilots leave the
    stall out, so the vehicle stays in offboard when the stream comes again (before, every
    vehicle of the process failed over at once: seen in bench/soak.py)."""
    jump = [0.0]
    cfg = realtime((0.0, 0.0), down_m=-1.0, start_engaged=True)
    with (
        emulator_thread(cfg, clock=lambda: time.monotonic() + jump[0]) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[0]}", 1) as link,
    ):
        ap = emu.vehicles[0].autopilot
        link.wait_position(0, 3.0)
        link.send_target(1.0, 0.0, -1.0, 0)
        drive(link, lambda: emu.positions()[0][0] > 0.0)
        jump[0] = 2.0  # 2 s gone at once, twice the setpoint timeout
        # the stall counted is how much later than its deadline the loop woke: 2 s when the
        # jump comes while it sleeps, 2 s less what was left to the deadline (at most a tick)
        # when it comes before (this thread and the emulator's share the GIL: under load it
        # does), and milliseconds truncated
        least = 2.0 - 1.0 / cfg.rate_hz - 0.001
        wait_for(lambda: json.loads(emu.stats_json())["stalled_s"] >= least, 3.0, "the stall")
        for _ in range(5):  # the stream again, for a while
            link.send_target(1.0, 0.0, -1.0, 0)
            deadline = time.monotonic() + 0.1
            drive(link, lambda deadline=deadline: time.monotonic() > deadline)
        assert ap.mode is Mode.OFFBOARD and ap.following and not ap.failsafe
        assert emu.autopilot_totals().failsafes == 0


# --- MAVSDK, the native 4.x binding, as a ground station ---------------------------------


@pytest.fixture(params=[Flavour.PX4, Flavour.ARDUPILOT], ids=["px4", "ardupilot"])
def mavsdk_emulator(request: pytest.FixtureRequest) -> Iterator[tuple[VehicleEmulator, object]]:
    """An emulator presenting as PX4 or ArduPilot (vehicle 0 ready, vehicle 1 not) and a
    MAVSDK instance that is ground station 255/190."""
    from mavsdk import Configuration, Mavsdk

    cfg = realtime(
        (10.0, 20.0), (0.0, 0.0), down_m=-1.0, not_ready=frozenset({1}), flavour=request.param
    )
    with emulator_thread(cfg) as emu:
        sdk = Mavsdk(Configuration.create_manual(255, 190, True))
        try:
            yield emu, sdk
        finally:
            sdk.destroy()


def test_mavsdk_connects_reads_position_arms_flies_offboard_holds_and_lands(
    mavsdk_emulator: tuple[VehicleEmulator, object],
) -> None:
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw
    from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

    emu, sdk = mavsdk_emulator
    assert sdk.add_any_connection(f"udpout://127.0.0.1:{emu.ports[0]}").value == 0  # SUCCESS
    system = sdk.first_autopilot(10.0)
    assert system is not None and system.get_system_id() == 1
    telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)

    def at(n: float, e: float, d: float) -> bool:
        p = telemetry.position_velocity_ned().position
        return math.dist((p.north_m, p.east_m, p.down_m), (n, e, d)) < 1e-3

    wait_for(lambda: at(10.0, 20.0, -1.0), 10.0, "MAVSDK to see the position")
    wait_for(lambda: telemetry.health().is_armable, 5.0, "MAVSDK to find it armable")
    health = telemetry.health()
    assert health.is_local_position_ok and health.is_global_position_ok
    assert health.is_home_position_ok
    assert telemetry.flight_mode() == FlightMode.HOLD and not telemetry.armed()
    assert abs(telemetry.position().absolute_altitude_m - 489.0) < 0.01  # 488 m + 1 m up
    action.arm()
    offboard.set_position_ned(PositionNedYaw(12.0, 23.0, -1.0, 0.0))
    offboard.start()  # MAVSDK streams at 20 Hz and sends DO_SET_MODE (GUIDED on ArduPilot)
    ap = emu.vehicles[0].autopilot
    assert ap.following and ap.mode is Mode.OFFBOARD
    wait_for(lambda: at(12.0, 23.0, -1.0), 10.0, "the vehicle to fly to MAVSDK's setpoint")
    wait_for(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD and telemetry.armed(), 5.0)
    assert emu.autopilot_totals().refused == 0 and emu.autopilot_totals().failsafes == 0
    offboard.stop()  # MAVSDK asks for hold (ArduCopter: BRAKE) and stops streaming
    wait_for(lambda: ap.mode is Mode.HOLD, 5.0, "hold after offboard.stop()")
    assert not ap.failsafe  # asked for, not a failsafe
    action.land()  # MAV_CMD_NAV_LAND: 1 m down at 1 m/s, then disarmed
    wait_for(lambda: not telemetry.armed(), 10.0, "MAVSDK to see it land and disarm")
    # the landed state comes in EXTENDED_SYS_STATE (1 Hz), the armed flag in HEARTBEAT: MAVSDK
    # may see the disarm up to a second before the ON_GROUND
    wait_for(lambda: telemetry.landed_state() == LandedState.ON_GROUND, 5.0, "ON_GROUND")
    # on the ground where it held: the hold starts wherever the vehicle is when MAVSDK stops
    # (still braking onto the setpoint, by up to a few mm on a loaded machine), not on it
    north, east, down = emu.positions()[0]
    assert (north, east) == pytest.approx((12.0, 23.0), abs=0.01) and down == 0.0
    assert emu.autopilot_totals().refused == 0
    assert emu.totals().unexpected == 0  # everything MAVSDK sent was understood (PING too)


def test_mavsdk_sees_a_refused_arm(mavsdk_emulator: tuple[VehicleEmulator, object]) -> None:
    from mavsdk.plugins.action import Action, ActionError, ActionResult

    emu, sdk = mavsdk_emulator
    sdk.add_any_connection(f"udpout://127.0.0.1:{emu.ports[1]}")
    system = sdk.first_autopilot(10.0)
    assert system is not None
    with pytest.raises(ActionError) as refused:
        Action(system).arm()
    assert refused.value.result == ActionResult.COMMAND_DENIED
    assert emu.autopilot_totals().refused == 1 and not emu.vehicles[1].autopilot.armed


def test_without_a_position_estimate_no_positions_and_arming_is_temporarily_rejected() -> None:
    mavutil = import_mavutil()
    with emulator_thread(realtime((1.0, 2.0), estimate_delay_s=600.0)) as emu:
        gcs = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{emu.ports[0]}", source_system=255, source_component=190
        )
        try:
            gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            for _ in range(2):
                assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None
            status = gcs.recv_match(type="SYS_STATUS", blocking=True, timeout=3)
            assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
            gcs.arducopter_arm()
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            assert "no position estimate" in gcs.messages["STATUSTEXT"].text
            kinds = set(gcs.messages)
            assert not kinds & {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HOME_POSITION"}
        finally:
            gcs.close()


def test_autopilot_flags_and_their_bad_values() -> None:
    from netsim.vehicle.main import UsageError, _Parser, add_arguments, config_from_args

    parser = _Parser()
    add_arguments(parser)
    # --no-zenoh: these are the autopilot's flags; the default endpoint wants TLS files
    args = ["--count", "3", "--no-zenoh", "--autopilot", "ardupilot", "--not-ready", "0, 2",
            "--estimate-delay-s", "1.5", "--start-offboard"]  # fmt: skip
    options = config_from_args(parser.parse_args(args)).autopilot
    assert options == AutopilotOptions(
        flavour=Flavour.ARDUPILOT, not_ready=frozenset({0, 2}), estimate_delay_s=1.5,
        start_engaged=True,
    )  # fmt: skip
    one = ["--count", "1", "--no-zenoh"]
    assert config_from_args(parser.parse_args(one)).autopilot == AutopilotOptions()
    for bad, match in [
        (["--not-ready", "a,b"], "--not-ready: not a list of indices: 'a,b'"),
        (["--estimate-delay-s", "-1"], "estimate delay must be >= 0 s"),
        (["--autopilot", "inav"], "invalid choice: 'inav'"),
    ]:
        with pytest.raises(UsageError, match=match):
            config_from_args(parser.parse_args([*one, *bad]))
