"""Tests of agent.mavlink.link (and agent.mavlink.codec) over real UDP on 127.0.0.1.

The vehicle side is either the emulator of netsim.vehicle.emulator, run in a thread, or a bare
socket
speaking through DatagramCodec when a test needs to send what no honest vehicle would.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Iterator

import numpy as np
import pytest
from harness import emulator_thread, wait_for

from agent.codec.truth import decode_truth
from agent.core.units import vehicle_roundtrip
from agent.mavlink.codec import (
    AUTOPILOT_COMPONENT,
    ONBOARD_COMPONENT,
    POSITION_ONLY_TYPE_MASK,
    DatagramCodec,
)
from agent.mavlink.link import VehicleLink, parse_endpoint
from agent.mavlink.setup import import_mavutil, mavlink
from netsim.vehicle.autopilot import AutopilotOptions
from netsim.vehicle.config import VehiclesConfig

T_MS = 100


def lockstep_config(*initial: tuple[float, float], **kwargs: object) -> VehiclesConfig:
    return VehiclesConfig(
        initial_m=tuple(initial),
        base_port=0,
        period_ms=T_MS,
        zenoh=None,
        autopilot=AutopilotOptions(start_engaged=True),
        **kwargs,
    )  # type: ignore[arg-type]


class FakeVehicle:
    """A socket that plays the vehicle (system ``sysid``, component 1) to a link."""

    def __init__(self, sysid: int = 1, component: int = AUTOPILOT_COMPONENT) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]
        self.codec = DatagramCodec(sysid, component)

    def recv(self) -> tuple[list[mavlink.MAVLink_message], tuple[str, int]]:
        data, addr = self.sock.recvfrom(65535)
        return self.codec.parse(data).messages, addr

    def position(self, addr: tuple[str, int], t_ms: int, n: float, e: float) -> None:
        msg = self.codec.mav.local_position_ned_encode(t_ms, n, e, -1.0, 0.0, 0.0, 0.0)
        self.sock.sendto(self.codec.encode(msg), addr)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def fake_vehicle() -> Iterator[FakeVehicle]:
    vehicle = FakeVehicle()
    yield vehicle
    vehicle.close()


def f32(x: float) -> float:
    return float(np.float32(x))


# --- endpoints and the codec ---------------------------------------------------------------


def test_parse_endpoint_accepts_udp_forms() -> None:
    assert str(parse_endpoint("udpout:127.0.0.1:14601")) == "udpout:127.0.0.1:14601"
    assert parse_endpoint("udpin:0.0.0.0:14550").scheme == "udpin"
    assert parse_endpoint("udp:0.0.0.0:14550").scheme == "udpin"


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("udpout:127.0.0.1", "expected udpout"),
        ("tcpin:127.0.0.1:5760", "unsupported scheme"),
        ("udpout:127.0.0.1:http", "not a number"),
        ("udpout:127.0.0.1:0", "1..65535"),
        ("udpin::14550", "empty host"),
        ("ttyACM0", "expected udpout"),
    ],
)
def test_parse_endpoint_rejects_with_the_reason(url: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_endpoint(url)


def test_mavlink2_is_selected_for_mavutil_too() -> None:
    assert mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    assert import_mavutil().mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    frame = DatagramCodec(3, 191).encode(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    assert frame[0] == mavlink.PROTOCOL_MARKER_V2


def test_codec_counts_a_truncated_frame_without_losing_the_next_datagram() -> None:
    sender, receiver = DatagramCodec(1, 1), DatagramCodec(2, 191)
    good = sender.encode(sender.mav.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0, 0, 0))
    assert receiver.parse(good[:-4]).errors == 1  # truncated: counted, then discarded
    result = receiver.parse(good)
    assert result.errors == 0 and [m.time_boot_ms for m in result.messages] == [5]
    two = receiver.parse(good + good)  # two frames in one datagram are both taken
    assert len(two.messages) == 2 and two.errors == 0
    assert receiver.parse(b"").errors == 1
    assert receiver.parse(b"\x00garbage" + good).messages[0].time_boot_ms == 5


# --- against the emulator, lockstep ----------------------------------------------------------


def test_lockstep_setpoint_at_step_k_gives_position_at_k_plus_1_exactly_float32() -> None:
    truth: list[bytes] = []
    with (
        emulator_thread(
            lockstep_config((0.0, 0.0), (5.0, -5.0)), publish_truth=truth.append
        ) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[1]}", system_id=2) as link,
    ):
        assert link.wait_position(0, 3.0) == (5.0, -5.0, 0)
        rng = np.random.default_rng(7)
        for k in range(5):
            north, east, down = (float(v) for v in rng.uniform(-500, 500, 3))
            link.send_target(north, east, down, k * T_MS)
            got = link.wait_position((k + 1) * T_MS, 3.0)
            assert got == (f32(north), f32(east), (k + 1) * T_MS)
            assert link.down_m() == f32(down)
            assert emu.positions()[1] == (f32(north), f32(east), f32(down))
        wait_for(lambda: any(decode_truth(p)[0] == 5 for p in truth))
        stamps = [decode_truth(p) for p in truth]
        assert (5, [(1, f32(north), f32(east))]) in stamps  # truth of vehicle index 1, step 5
        assert emu.positions()[0] == (0.0, 0.0, 0.0)  # the other vehicle never moved
        assert link.dropped == 0


def test_normalised_points_land_where_the_simulator_says() -> None:
    scale_m = 417.0
    point = (0.123456789, 0.987654321)
    with (
        emulator_thread(lockstep_config((0.0, 0.0))) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[0]}", 1, scale_m=scale_m) as link,
    ):
        assert link.wait_position(0, 3.0) is not None
        link.send_point(point, 0)
        assert link.wait_position(T_MS, 3.0) is not None
        assert link.position_point() == vehicle_roundtrip(point, scale_m)


def test_a_repeated_setpoint_only_repeats_the_position() -> None:
    with (
        emulator_thread(lockstep_config((1.0, 1.0))) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[0]}", 1) as link,
    ):
        link.wait_position(0, 3.0)
        link.send_target(2.0, 2.0, 0.0, 0)
        assert link.wait_position(T_MS, 3.0) == (2.0, 2.0, T_MS)
        link.send_target(9.0, 9.0, 0.0, 0)  # step 0 again: stale
        wait_for(lambda: emu.totals().stale == 1)
        link.poll()
        assert link.position() == (2.0, 2.0, T_MS)
        assert emu.totals().setpoints == 1


def test_agent_started_before_its_vehicle_finds_it() -> None:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    with VehicleLink(f"udpout:127.0.0.1:{port}", 1) as link:  # first HEARTBEAT goes nowhere
        assert link.wait_position(0, 0.05) is None
        with emulator_thread(lockstep_config((3.0, 4.0), ports=(port,))):
            assert link.wait_position(0, 3.0) == (3.0, 4.0, 0)  # the repeated hello got there


def test_wait_position_times_out() -> None:
    with VehicleLink("udpout:127.0.0.1:9", 1) as link:  # discard port: nobody answers
        start = time.monotonic()
        assert link.wait_position(0, 0.1) is None
        assert time.monotonic() - start < 1.0


# --- what the link sends ------------------------------------------------------------------


def test_setpoint_fields_and_addressing(fake_vehicle: FakeVehicle) -> None:
    with VehicleLink(f"udpout:127.0.0.1:{fake_vehicle.port}", 7) as link:
        hello, _ = fake_vehicle.recv()
        assert hello[0].get_type() == "HEARTBEAT"
        assert hello[0].type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        assert (hello[0].get_srcSystem(), hello[0].get_srcComponent()) == (7, 191)
        link.send_target(1.5, -2.5, -10.0, 4200)
        (msg,), _ = fake_vehicle.recv()
        assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
        assert (msg.target_system, msg.target_component) == (7, AUTOPILOT_COMPONENT)
        assert msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        assert msg.type_mask == POSITION_ONLY_TYPE_MASK == 0b110111111000
        assert (msg.x, msg.y, msg.z, msg.time_boot_ms) == (1.5, -2.5, -10.0, 4200)
        for bad in (math.nan, math.inf):
            with pytest.raises(ValueError, match="finite"):
                link.send_target(bad, 0.0, 0.0, 0)
        with pytest.raises(ValueError, match="uint32"):
            link.send_target(0.0, 0.0, 0.0, 2**32)


def test_heartbeat_if_due_is_1_hz_on_the_given_clock(fake_vehicle: FakeVehicle) -> None:
    with VehicleLink(f"udpout:127.0.0.1:{fake_vehicle.port}", 1) as link:
        for now_s in (10.0, 10.5, 10.99, 11.0, 11.2, 12.3):
            link.heartbeat_if_due(now_s)
        link.send_target(0.0, 0.0, 0.0, 0)  # a marker after the heartbeats
        kinds = []
        while not kinds or kinds[-1] != "SET_POSITION_TARGET_LOCAL_NED":
            kinds += [m.get_type() for m in fake_vehicle.recv()[0]]
        assert kinds.count("HEARTBEAT") == 1 + 3  # on connect, then at 10.0, 11.0, 12.3


def test_udpin_link_answers_the_vehicle_that_spoke(fake_vehicle: FakeVehicle) -> None:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    with VehicleLink(f"udpin:127.0.0.1:{port}", 1) as link:
        link.send_target(1.0, 1.0, 0.0, 0)  # nobody to send to yet: nothing happens
        fake_vehicle.position(("127.0.0.1", port), 250, 4.0, 5.0)
        assert link.wait_position(250, 2.0) == (4.0, 5.0, 250)
        link.send_target(6.0, 7.0, 0.0, 250)
        (msg,), _ = fake_vehicle.recv()
        assert (msg.x, msg.y) == (6.0, 7.0)


# --- what the link refuses ------------------------------------------------------------------


def test_link_drops_and_counts_bad_datagrams_and_keeps_working(fake_vehicle: FakeVehicle) -> None:
    with VehicleLink(f"udpout:127.0.0.1:{fake_vehicle.port}", 1) as link:
        _, agent_addr = fake_vehicle.recv()  # the hello tells us where the agent is
        other = DatagramCodec(2, 1)  # another vehicle's system id
        frame = fake_vehicle.codec.encode(
            fake_vehicle.codec.mav.local_position_ned_encode(1, 1.0, 1.0, 1.0, 0, 0, 0)
        )
        nan_frame = fake_vehicle.codec.encode(
            fake_vehicle.codec.mav.local_position_ned_encode(2, math.nan, 1.0, 1.0, 0, 0, 0)
        )
        garbage = [
            b"",
            bytes(np.random.default_rng(1).integers(0, 256, 300, dtype=np.uint8)),
            frame[:-3],  # truncated
            frame[:10] + b"\xff" + frame[11:],  # corrupted payload: bad CRC
            b"\xfd" * 2000,
            nan_frame,  # well-formed, not usable
        ]
        for g in garbage:
            fake_vehicle.sock.sendto(g, agent_addr)
        foreign = other.encode(other.mav.local_position_ned_encode(3, 9.0, 9.0, 9.0, 0, 0, 0))
        fake_vehicle.sock.sendto(foreign, agent_addr)
        fake_vehicle.position(agent_addr, 40, 2.0, 3.0)
        assert link.wait_position(40, 2.0) == (2.0, 3.0, 40)
        assert link.stats.invalid == 1
        assert link.stats.foreign == 1
        assert link.stats.malformed >= 5
        assert link.dropped == link.stats.malformed + link.stats.invalid


def test_link_learns_the_autopilot_component_and_reports_a_wrong_system_once(
    fake_vehicle: FakeVehicle,
) -> None:
    lines: list[str] = []
    with VehicleLink(f"udpout:127.0.0.1:{fake_vehicle.port}", 1, log=lines.append) as link:
        _, agent_addr = fake_vehicle.recv()
        elsewhere = DatagramCodec(9, 1)
        px4_heartbeat = (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 1, 1 << 16, 3)
        for _ in range(2):
            fake_vehicle.sock.sendto(
                elsewhere.encode(elsewhere.mav.heartbeat_encode(*px4_heartbeat)), agent_addr
            )
        companion = DatagramCodec(1, 42)  # an autopilot on component 42 of our system
        fake_vehicle.sock.sendto(
            companion.encode(companion.mav.heartbeat_encode(*px4_heartbeat)), agent_addr
        )
        wait_for(lambda: (link.poll(), link.stats.heartbeats_in == 1)[1])
        assert lines == [
            "autopilot heard on system 9, but this agent is system 1: ignoring it (check --sysid)",
            "autopilot: px4, disarmed, mode MANUAL",
        ]
        assert link.autopilot_component == 42 and link.stats.foreign == 2
        link.send_target(1.0, 2.0, 0.0, 0)  # now addressed to component 42
        msgs, _ = fake_vehicle.recv()
        while msgs[0].get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            msgs, _ = fake_vehicle.recv()
        assert (msgs[0].target_system, msgs[0].target_component) == (1, 42)


def test_link_with_learn_system_id_joins_the_autopilots_system() -> None:
    lines: list[str] = []
    vehicle = FakeVehicle(sysid=42)
    try:
        url = f"udpout:127.0.0.1:{vehicle.port}"
        with VehicleLink(url, 1, log=lines.append, learn_system_id=True) as link:
            msgs, agent_addr = vehicle.recv()
            assert msgs[0].get_srcSystem() == 1  # provisional, until an autopilot is heard
            px4_heartbeat = (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 1, 1 << 16, 3)
            vehicle.sock.sendto(
                vehicle.codec.encode(vehicle.codec.mav.heartbeat_encode(*px4_heartbeat)),
                agent_addr,
            )
            vehicle.position(agent_addr, 100, 3.0, 4.0)
            wait_for(lambda: (link.poll(), link.position())[1] is not None)
            assert link.system_id == 42 and link.position() == (3.0, 4.0, 100)
            assert "joined system 42: its autopilot's (--learn-sysid)" in lines
            link.send_target(1.0, 2.0, 0.0, 0)
            msgs, _ = vehicle.recv()
            while msgs[0].get_type() != "SET_POSITION_TARGET_LOCAL_NED":
                msgs, _ = vehicle.recv()
            sp = msgs[0]
            assert (sp.get_srcSystem(), sp.get_srcComponent()) == (42, ONBOARD_COMPONENT)
            assert (sp.target_system, sp.target_component) == (42, AUTOPILOT_COMPONENT)
    finally:
        vehicle.close()
