"""Tests of netsim.vehicle (the kinematic MAVLink vehicle emulator) and agent.codec.truth.

Real UDP on 127.0.0.1 with ephemeral ports; emulators run on threads (or, once, as a process
of their own, stopped with SIGTERM); every wait is on a condition with a timeout.
"""

from __future__ import annotations

import json
import math
import os
import queue
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from harness import emulator_thread, wait_for

from agent.codec.truth import TRUTH_VERSION, decode_truth, encode_truth
from agent.mavlink.codec import POSITION_ONLY_TYPE_MASK, DatagramCodec
from agent.mavlink.link import VehicleLink
from agent.mavlink.setup import import_mavutil, mavlink
from agent.net import topics
from netsim.vehicle.autopilot import AutopilotOptions
from netsim.vehicle.config import TimeMode, VehiclesConfig, system_id_for
from netsim.vehicle.emulator import PortInUseError, VehicleEmulator
from netsim.vehicle.kinematics import kinematic_step
from netsim.vehicle.main import config_from_args

ROOT = Path(__file__).resolve().parents[2]
T_MS = 100


def config(*initial: tuple[float, float], **kwargs: object) -> VehiclesConfig:
    kwargs.setdefault("base_port", 0)
    kwargs.setdefault("period_ms", T_MS)
    kwargs.setdefault("zenoh", None)
    # armed, in offboard: setpoints move it at once
    kwargs.setdefault("autopilot", AutopilotOptions(start_engaged=True))
    return VehiclesConfig(initial_m=tuple(initial), **kwargs)  # type: ignore[arg-type]


class Gcs:
    """A bare ground station socket (system 255, component 190) that keeps every message."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", port)
        self.codec = DatagramCodec(255, 190)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.sock.sendto(self.codec.encode(msg), self.addr)

    def hello(self) -> None:
        self.send(self.codec.mav.heartbeat_encode(6, 8, 0, 0, 4))

    def setpoint(self, n: float, e: float, d: float = 0.0, t_ms: int = 0, **fields: int) -> None:
        args = dict(target_system=1, target_component=1, coordinate_frame=1)
        args.update(fields)
        self.send(
            self.codec.mav.set_position_target_local_ned_encode(
                t_ms, args["target_system"], args["target_component"],
                args["coordinate_frame"], args.get("type_mask", POSITION_ONLY_TYPE_MASK),
                n, e, d, 0, 0, 0, 0, 0, 0, 0, 0,
            )
        )  # fmt: skip

    def recv(self, kind: str, timeout_s: float = 3.0) -> mavlink.MAVLink_message:
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            if select.select([self.sock], [], [], left)[0]:
                for m in self.codec.parse(self.sock.recv(65535)).messages:
                    if m.get_type() == kind:
                        return m
        pytest.fail(f"no {kind} within {timeout_s} s")

    def close(self) -> None:
        self.sock.close()


# --- truth codec -------------------------------------------------------------------------------


def test_truth_round_trip() -> None:
    items = [(0, 1.5, -2.25), (299, 1e6, -1e-9), (7, 0.0, -0.0)]
    assert decode_truth(encode_truth(42, items)) == (42, items)
    assert decode_truth(encode_truth(0, [])) == (0, [])
    payload = encode_truth(3, [(1, 2.0, 3.0)])
    assert payload[0] == TRUTH_VERSION and len(payload) == 13 + 20


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"", "too short"),
        (b"\x01\x00\x00", "too short"),
        (b"\x02" + bytes(12), "version 2"),
        (encode_truth(1, [(1, 2.0, 3.0)])[:-1], "expected 33"),
        (encode_truth(1, [(1, 2.0, 3.0)]) + b"\x00", "expected 33"),
        (struct.pack("<BqI", 1, 1, 10**6), "expected"),  # a count that lies
        (struct.pack("<BqI", 1, -1, 0), "negative"),
        (struct.pack("<BqIIdd", 1, 1, 1, 4, math.nan, 0.0), "non-finite"),
        (struct.pack("<BqIIddIdd", 1, 1, 2, 4, 0.0, 0.0, 4, 1.0, 1.0), "twice"),
    ],
)
def test_malformed_truth_raises_value_error(payload: bytes, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        decode_truth(payload)


def test_encode_truth_refuses_what_decode_would() -> None:
    with pytest.raises(ValueError, match="stamp"):
        encode_truth(-1, [])
    with pytest.raises(ValueError, match="non-finite"):
        encode_truth(0, [(0, math.inf, 0.0)])
    with pytest.raises(ValueError, match="twice"):
        encode_truth(0, [(0, 0.0, 0.0), (0, 1.0, 1.0)])


# --- ids, config, kinematics -------------------------------------------------------------------


def test_system_ids_wrap_at_254_and_leave_255_free() -> None:
    assert [system_id_for(i) for i in (0, 1, 253, 254, 299, 508)] == [1, 2, 254, 1, 46, 1]
    assert max(system_id_for(i) for i in range(1000)) == 254


def test_config_rejects_duplicate_and_out_of_range_ports() -> None:
    with pytest.raises(ValueError, match=r"duplicate vehicle port\(s\): \[15000\]"):
        config((0, 0), (1, 1), (2, 2), ports=(15000, 15001, 15000))
    with pytest.raises(ValueError, match=r"leave 1\.\.65535"):
        config((0, 0), (1, 1), base_port=65535)
    with pytest.raises(ValueError, match="swarm id"):
        config((0, 0), swarm="a/b")
    # a port is taken per network namespace: the lab's robots may have the same one
    config((0, 0), (1, 1), ports=(15000, 15000), netns=("lab-r0", "lab-r1"))
    with pytest.raises(ValueError, match=r"duplicate vehicle port\(s\): \[15000\]"):
        config((0, 0), (1, 1), ports=(15000, 15000), netns=("lab-r0", "lab-r0"))


def test_cli_positions_are_indexed_by_vehicle(tmp_path: Path) -> None:
    from netsim.vehicle.main import _Parser, add_arguments

    parser = _Parser()
    add_arguments(parser)
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[0, 0], [1, 2], [3, 4], [5, 6]]))
    plain = ["--insecure-plain-tcp"]  # (what this test is about is not the Zenoh link)
    args = parser.parse_args(
        ["--positions", str(path), "--first-index", "2", "--count", "1", *plain]
    )
    cfg = config_from_args(args)
    assert cfg.initial_m == ((3.0, 4.0),) and cfg.first_index == 2 and cfg.port_for(2) == 14602
    assert cfg.time_mode is TimeMode.LOCKSTEP and cfg.period_ms == 1000
    inline = parser.parse_args(
        ["--positions", "[[1, 1]]", "--realtime", "--period-s", "0.1", *plain]
    )
    assert config_from_args(inline).time_mode is TimeMode.REALTIME
    for bad in (["--positions", "[[1, 1], [2]]"], ["--count", "2", "--period-s", "0.0005"]):
        with pytest.raises(ValueError):
            config_from_args(parser.parse_args(bad))


def test_kinematic_step_respects_both_limits_exactly() -> None:
    rng = np.random.default_rng(3)
    n, dt, v_max, a_max = 200, 0.01, 4.0, 3.0
    pos, vel = rng.uniform(-50, 50, (n, 3)), rng.uniform(-2, 2, (n, 3))
    for step in range(3000):
        if step % 300 == 0 and step <= 1500:  # the targets jump now and then, then stay
            target = rng.uniform(-10, 10, (n, 3))
        new_pos, new_vel = kinematic_step(pos, vel, target, dt, v_max, a_max)
        assert np.all(np.linalg.norm(new_vel, axis=1) <= v_max * (1 + 1e-12))
        assert np.all(np.linalg.norm(new_vel - vel, axis=1) <= a_max * dt * (1 + 1e-9))
        pos, vel = new_pos, new_vel
    assert np.max(np.linalg.norm(target - pos, axis=1)) < 1e-6  # and it gets there


# --- the emulator over UDP ---------------------------------------------------------------------


def test_mavutil_ground_station_reads_px4_modes_position_and_arms() -> None:
    """pymavlink's mavutil (not our code) as a ground station, 255/190: it decodes our
    HEARTBEAT as PX4 (disarmed, LOITER), reads the positions, arms with its own helper and
    switches to OFFBOARD with its own PX4 mode table; then a setpoint moves the vehicle."""
    mavutil = import_mavutil()
    with emulator_thread(config((10.0, 20.0), (30.0, 40.0), autopilot=AutopilotOptions())) as emu:
        gcs = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{emu.ports[1]}", source_system=255, source_component=190
        )
        try:
            gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
            assert hb is not None and hb.type == mavlink.MAV_TYPE_QUADROTOR
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (2, 1)
            assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            assert gcs.flightmode == "LOITER" and not gcs.motors_armed()
            pos = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=3)
            assert (pos.x, pos.y, pos.time_boot_ms) == (30.0, 40.0, 0)
            glob = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
            assert abs(glob.lat / 1e7 - (47.397742 + math.degrees(30.0 / 6378137.0))) < 1e-7
            assert (
                gcs.recv_match(type="EXTENDED_SYS_STATE", blocking=True, timeout=3).landed_state
                == 1
            )
            assert gcs.target_system == 2  # mavutil locked onto the vehicle
            gcs.arducopter_arm()
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert (ack.command, ack.result) == (400, mavlink.MAV_RESULT_ACCEPTED)
            assert (ack.target_system, ack.target_component) == (255, 190)
            gcs.set_mode("OFFBOARD")  # no setpoint stream yet: PX4 says not now
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            assert "no setpoint stream" in gcs.messages["STATUSTEXT"].text  # came with the ACK
            setpoint = (
                0, 2, 1, mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY_TYPE_MASK,
                1.25, 2.5, -3.0, 0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
            gcs.mav.set_position_target_local_ned_send(*setpoint)
            echo = gcs.recv_match(type="POSITION_TARGET_LOCAL_NED", blocking=True, timeout=3)
            assert (echo.x, echo.y, echo.z) == (1.25, 2.5, -3.0)
            assert emu.positions()[1] == (30.0, 40.0, 0.0)  # armed, but not in offboard
            gcs.set_mode("OFFBOARD")
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED

            def offboard_heartbeat() -> bool:  # mavutil decodes the mode from HEARTBEATs
                gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                return gcs.flightmode == "OFFBOARD"

            wait_for(offboard_heartbeat, what="a HEARTBEAT in OFFBOARD")
            assert gcs.flightmode == "OFFBOARD" and gcs.motors_armed()
            gcs.mav.set_position_target_local_ned_send(*setpoint)  # lockstep: step 0 -> 1
            moved = gcs.recv_match(
                type="LOCAL_POSITION_NED", condition="LOCAL_POSITION_NED.time_boot_ms>0",
                blocking=True, timeout=3,
            )  # fmt: skip
            assert (moved.x, moved.y, moved.z, moved.time_boot_ms) == (1.25, 2.5, -3.0, T_MS)
            assert gcs.WIRE_PROTOCOL_VERSION == "2.0"
            assert emu.autopilot_totals().refused == 1
        finally:
            gcs.close()


def test_lockstep_initial_position_and_truth_repeat_until_the_first_setpoint() -> None:
    truth: list[bytes] = []
    with emulator_thread(config((1.0, 2.0), rate_hz=100.0), publish_truth=truth.append) as emu:
        wait_for(lambda: len(truth) >= 3)  # stamp-0 truth repeats even before anyone speaks
        assert all(decode_truth(p) == (0, [(0, 1.0, 2.0)]) for p in truth[:3])
        gcs = Gcs(emu.ports[0])
        try:
            gcs.hello()
            first = gcs.recv("LOCAL_POSITION_NED")
            again = gcs.recv("LOCAL_POSITION_NED")  # re-sent while no setpoint came
            assert first.time_boot_ms == again.time_boot_ms == 0
            gcs.setpoint(5.0, 6.0, t_ms=0)
            moved = gcs.recv("LOCAL_POSITION_NED")
            while moved.time_boot_ms == 0:  # re-sends already on their way
                moved = gcs.recv("LOCAL_POSITION_NED")
            assert (moved.x, moved.y, moved.time_boot_ms) == (5.0, 6.0, T_MS)
            wait_for(lambda: decode_truth(truth[-1])[0] == 1)
            assert decode_truth(truth[-1]) == (1, [(0, 5.0, 6.0)])
        finally:
            gcs.close()


def test_a_frozen_lockstep_vehicle_keeps_its_time_and_its_place() -> None:
    """--freeze 0@0.2 (T = 0.1 s): steps 0 and 1 move it; from vehicle time 200 ms on it
    answers every setpoint at the next step's time, where it was (a stuck robot)."""
    truth: list[bytes] = []
    cfg = config((0.0, 0.0), freeze=((0, 2 * T_MS),))
    with emulator_thread(cfg, publish_truth=truth.append) as emu:
        gcs = Gcs(emu.ports[0])
        try:
            gcs.hello()
            gcs.recv("LOCAL_POSITION_NED")
            seen = []
            for k in range(5):
                gcs.setpoint(10.0 * (k + 1), 0.0, t_ms=k * T_MS)
                m = gcs.recv("LOCAL_POSITION_NED")
                while m.time_boot_ms != (k + 1) * T_MS:  # re-sends of the previous answer
                    m = gcs.recv("LOCAL_POSITION_NED")
                seen.append((m.time_boot_ms, m.x, m.vx))
        finally:
            gcs.close()
        wait_for(lambda: bool(truth) and decode_truth(truth[-1])[0] == 5)
    assert seen == [(100, 10.0, 100.0), (200, 20.0, 100.0), (300, 20.0, 0.0),
                    (400, 20.0, 0.0), (500, 20.0, 0.0)]  # fmt: skip
    assert decode_truth(truth[-1]) == (5, [(0, 20.0, 0.0)])


def test_a_frozen_realtime_vehicle_does_not_move() -> None:
    cfg = config((0.0, 0.0), time_mode=TimeMode.REALTIME, rate_hz=100.0, freeze=((0, 0),))
    with emulator_thread(cfg) as emu:
        gcs = Gcs(emu.ports[0])
        try:
            gcs.hello()
            for _ in range(30):  # 0.3 s of a setpoint stream 50 m away
                gcs.setpoint(50.0, 0.0, 0.0)
                m = gcs.recv("LOCAL_POSITION_NED")
                assert (m.x, m.y, m.vx, m.vy) == (0.0, 0.0, 0.0, 0.0)
        finally:
            gcs.close()


def test_freeze_flags_are_checked() -> None:
    with pytest.raises(ValueError, match="freeze: no vehicle 3 here"):
        config((0.0, 0.0), freeze=((3, 0),))


def test_realtime_trajectory_respects_max_speed_and_acceleration() -> None:
    v_max, a_max = 5.0, 20.0
    cfg = config(
        (0.0, 0.0), time_mode=TimeMode.REALTIME, rate_hz=100.0,
        max_speed_mps=v_max, max_accel_mps2=a_max,
    )  # fmt: skip
    truth: list[bytes] = []
    with emulator_thread(cfg, publish_truth=truth.append) as emu:
        gcs = Gcs(emu.ports[0])
        try:
            gcs.hello()
            gcs.recv("LOCAL_POSITION_NED")
            gcs.setpoint(3.0, 4.0, 0.0)  # 5 m away: accelerate, cruise at v_max, brake
            samples = []
            while True:
                m = gcs.recv("LOCAL_POSITION_NED")
                gcs.setpoint(3.0, 4.0, 0.0)  # a stream (or the failsafe would hold it)
                if samples and m.time_boot_ms / 1000.0 <= samples[-1][0]:
                    continue  # two ticks in one millisecond repeat the same sample
                samples.append((m.time_boot_ms / 1000.0, m.x, m.y, m.vx, m.vy))
                if math.hypot(m.x - 3.0, m.y - 4.0) < 1e-4 and math.hypot(m.vx, m.vy) < 1e-3:
                    break
                assert m.time_boot_ms < 10_000
        finally:
            gcs.close()
    s = np.array(samples)
    t, p, v = s[:, 0], s[:, 1:3], s[:, 3:5]
    dt = np.diff(t)
    assert np.all(dt > 0) and len(s) > 50
    speed = np.linalg.norm(v, axis=1)
    eps = 1e-5  # float32 on the wire
    assert speed.max() <= v_max + eps and speed.max() > 0.99 * v_max  # it does cruise
    assert np.all(np.linalg.norm(np.diff(p, axis=0), axis=1) / dt <= v_max + 1e-3)
    assert np.all(np.linalg.norm(np.diff(v, axis=0), axis=1) / dt <= a_max + 1e-3)
    assert 5.0 / v_max < t[-1] - t[0] < 5.0 / v_max + v_max / a_max + 0.5  # plausible duration
    stamps = [decode_truth(x)[0] for x in truth]
    assert stamps == sorted(stamps) and max(stamps) > 1000  # truth stamped in ms, in order


def test_garbage_is_dropped_and_counted_and_the_vehicle_keeps_serving() -> None:
    with emulator_thread(config((0.0, 0.0))) as emu:
        gcs = Gcs(emu.ports[0])
        try:
            rng = np.random.default_rng(11)
            good = gcs.codec.encode(gcs.codec.mav.heartbeat_encode(6, 8, 0, 0, 4))
            for _ in range(50):
                gcs.sock.sendto(rng.bytes(int(rng.integers(1, 400))), gcs.addr)
            gcs.sock.sendto(good[:-5], gcs.addr)  # truncated
            gcs.sock.sendto(b"", gcs.addr)
            gcs.sock.sendto(b"\xfd" + bytes(60000), gcs.addr)  # oversized nonsense
            gcs.send(gcs.codec.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            gcs.setpoint(math.nan, 1.0, 1.0)
            gcs.setpoint(1.0, 1.0, 1.0, type_mask=0b110111000111)  # velocity only
            gcs.setpoint(1.0, 1.0, 1.0, coordinate_frame=mavlink.MAV_FRAME_BODY_NED)
            gcs.setpoint(1.0, 1.0, 1.0, target_system=9)  # another vehicle's
            wait_for(lambda: emu.totals().datagrams >= 58)
            totals = emu.totals()
            assert totals.malformed >= 52
            assert totals.invalid == 3
            assert totals.unexpected == 1  # the setpoint for system 9
            assert emu.autopilot_totals().commands == 1  # the arm command was answered
            assert totals.setpoints == 0 and emu.positions()[0] == (0.0, 0.0, 0.0)
            gcs.hello()  # garbage never made anyone a peer; a heartbeat does
            gcs.setpoint(7.0, 8.0, -1.0, t_ms=0)
            moved = gcs.recv("LOCAL_POSITION_NED")
            while moved.time_boot_ms == 0:
                moved = gcs.recv("LOCAL_POSITION_NED")
            assert (moved.x, moved.y, moved.time_boot_ms) == (7.0, 8.0, T_MS)
            stats = json.loads(emu.stats_json())
            assert stats["totals"]["dropped"] == totals.dropped > 0
            assert stats["dropped_by_vehicle"] == {"0": totals.dropped}
        finally:
            gcs.close()


def test_stats_are_published_periodically_as_json() -> None:
    stats: list[bytes] = []
    with emulator_thread(config((0.0, 0.0), stats_period_s=0.05), publish_stats=stats.append):
        wait_for(lambda: len(stats) >= 2)
    doc = json.loads(stats[-1])
    assert doc["count"] == 1 and doc["time_mode"] == "lockstep" and "dropped" in doc["totals"]


def test_many_vehicles_in_one_loop_with_wrapped_system_ids() -> None:
    initial = [(float(i), -float(i)) for i in range(6)]
    cfg = config(*initial, first_index=252)  # indices 252..257: system ids 253, 254, 1, 2, 3, 4
    with emulator_thread(cfg) as emu:
        links = [
            VehicleLink(f"udpout:127.0.0.1:{port}", system_id_for(252 + j))
            for j, port in enumerate(emu.ports)
        ]
        try:
            for link, (n, e) in zip(links, initial, strict=True):
                assert link.wait_position(0, 3.0) == (n, e, 0)
            for k in range(3):
                for j, link in enumerate(links):
                    link.send_target(100.0 * j + k, 0.5, 0.0, k * T_MS)
                for j, link in enumerate(links):
                    want = (100.0 * j + k, 0.5, (k + 1) * T_MS)
                    assert link.wait_position((k + 1) * T_MS, 3.0) == want
        finally:
            for link in links:
                link.close()
    assert [system_id_for(252 + j) for j in range(6)] == [253, 254, 1, 2, 3, 4]


def test_a_taken_port_is_rejected_clearly() -> None:
    mavutil = import_mavutil()
    squatter = mavutil.mavlink_connection("udpin:127.0.0.1:0")  # SO_REUSEADDR, as pymavlink does
    port = squatter.port.getsockname()[1]
    try:
        with pytest.raises(PortInUseError, match=rf"vehicle 0: UDP 127.0.0.1:{port} is already"):
            VehicleEmulator(config((0.0, 0.0), ports=(port,)))
    finally:
        squatter.close()
    with VehicleEmulator(config((0.0, 0.0), (1.0, 1.0))) as first:  # and our own vehicles
        taken = first.ports[1]
        with pytest.raises(PortInUseError, match=f"vehicle 5: UDP 127.0.0.1:{taken}"):
            VehicleEmulator(config((0.0, 0.0), first_index=5, ports=(taken,)))


# --- as a process of its own -------------------------------------------------------------------


def _reader(stream: object, lines: queue.Queue[str]) -> None:
    for line in stream:  # type: ignore[attr-defined]
        lines.put(line)


def _wait_line(lines: queue.Queue[str], pattern: str, timeout_s: float = 10.0) -> re.Match:
    deadline = time.monotonic() + timeout_s
    seen = []
    while (left := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        seen.append(line)
        if m := re.search(pattern, line):
            return m
    pytest.fail(f"no line matching {pattern!r}; got {''.join(seen)!r}")


@pytest.fixture
def zenoh_router() -> Iterator[str]:
    """An embedded Zenoh router on a free loopback port; yields its endpoint."""
    import zenoh

    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    endpoint = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    probe.close()
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"router"')
    cfg.insert_json5("listen/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(cfg):
        yield endpoint


def test_vehicles_process_serves_publishes_and_stops_on_sigterm(zenoh_router: str) -> None:
    import zenoh

    client = zenoh.Config()
    client.insert_json5("mode", '"client"')
    client.insert_json5("connect/endpoints", json.dumps([zenoh_router]))
    client.insert_json5("scouting/multicast/enabled", "false")
    truth: queue.Queue[bytes] = queue.Queue()
    stats: queue.Queue[bytes] = queue.Queue()
    with zenoh.open(client) as session:
        session.declare_subscriber(topics.truth("t1"), lambda s: truth.put(bytes(s.payload)))
        session.declare_subscriber(
            topics.vehicle_stats("t1"), lambda s: stats.put(bytes(s.payload))
        )
        code = "import sys; from netsim.vehicle.main import main; sys.exit(main(sys.argv[1:]))"
        proc = subprocess.Popen(
            [sys.executable, "-c", code, "--positions", "[[1.0, 2.0], [3.0, 4.0]]",
             "--base-port", "0", "--period-s", "0.1", "--swarm", "t1",
             "--stats-period-s", "0.2", "--start-offboard", "--connect", zenoh_router,
             "--insecure-plain-tcp"],
            cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
            start_new_session=True,
        )  # fmt: skip
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=_reader, args=(proc.stderr, lines), daemon=True).start()
        try:
            ports = json.loads(_wait_line(lines, r"ready: .* ports=(\[[\d, ]+\])").group(1))

            def alive() -> list[str]:  # tokens reach the router shortly after "ready"
                replies = session.liveliness().get(topics.alive_all("t1", "vehicle"), timeout=1.0)
                return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)

            wait_for(lambda: len(alive()) == 2, timeout_s=30.0)
            assert alive() == [topics.alive("t1", "vehicle", i) for i in (0, 1)]
            with VehicleLink(f"udpout:127.0.0.1:{ports[1]}", 2) as link:
                assert link.wait_position(0, 5.0) == (3.0, 4.0, 0)
                link.send_target(-7.5, 8.25, 0.0, 0)
                assert link.wait_position(T_MS, 5.0) == (-7.5, 8.25, T_MS)
            deadline = time.monotonic() + 5.0
            while (sample := decode_truth(truth.get(timeout=5.0)))[0] != 1:
                assert time.monotonic() < deadline
            assert sample == (1, [(1, -7.5, 8.25)])
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
                junk.sendto(b"\x00garbage", ("127.0.0.1", ports[0]))
            while (doc := json.loads(stats.get(timeout=5.0)))["totals"]["malformed"] < 1:
                assert time.monotonic() < deadline
            assert doc["count"] == 2 and doc["dropped_by_vehicle"] == {"0": 1}
            os.killpg(proc.pid, signal.SIGTERM)
            assert proc.wait(timeout=5.0) == 0
            _wait_line(lines, r'stopped: \{.*"setpoints":1')
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def test_vehicles_process_reports_a_taken_port_with_exit_2() -> None:
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        code = "import sys; from netsim.vehicle.main import main; sys.exit(main(sys.argv[1:]))"
        done = subprocess.run(
            [sys.executable, "-c", code, "--count", "1", "--ports", str(port), "--no-zenoh"],
            cwd=ROOT, capture_output=True, text=True, timeout=10,
        )  # fmt: skip
        assert done.returncode == 2
        assert f"127.0.0.1:{port} is already in use" in done.stderr
        bad = subprocess.run(
            [sys.executable, "-c", code, "--count", "0", "--no-zenoh"],
            cwd=ROOT, capture_output=True, text=True, timeout=10,
        )  # fmt: skip
        assert bad.returncode == 2 and "Traceback" not in bad.stderr
    finally:
        holder.close()
