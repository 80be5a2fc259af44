"""MAVLink 2 signing (agent.mavlink.signing): key files, timestamps that keep increasing across
restarts, and the emulator requiring signatures over real UDP (rejects counted)."""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from harness import ROOT, emulator_thread, free_tcp_port, free_udp_ports, swarm, wait_for

from agent.mavlink.codec import DatagramCodec
from agent.mavlink.link import VehicleLink
from agent.mavlink.signing import (
    PERSIST_HEADROOM,
    PERSIST_PERIOD_S,
    Signing,
    SigningError,
    TimestampStore,
    load_key,
    wall_timestamp,
)
from netsim.vehicle.autopilot import AutopilotOptions
from netsim.vehicle.config import VehiclesConfig

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
T_MS = 100


def key_file(tmp_path: Path, content: bytes | str = KEY.hex(), mode: int = 0o600) -> Path:
    path = tmp_path / "signing.key"
    path.write_bytes(content.encode() if isinstance(content, str) else content)
    path.chmod(mode)
    return path


def frame_timestamp(frame: bytes) -> int:
    """The 48-bit timestamp of a signed MAVLink 2 frame (signature block: link id, 6 bytes
    timestamp, 6 bytes signature)."""
    assert frame[2] & 0x01, "not signed"
    lo, hi = struct.unpack("<IH", frame[-12:-6])
    return lo | hi << 32


def heartbeat(codec: DatagramCodec) -> bytes:
    return codec.encode(codec.mav.heartbeat_encode(18, 8, 0, 0, 4))


# --- key files ------------------------------------------------------------------------------


@pytest.mark.parametrize("content", [KEY.hex(), KEY.hex().upper() + "\n", KEY, KEY.hex()[:32]
                                     + "\n" + KEY.hex()[32:]])  # fmt: skip
def test_key_file_formats(tmp_path: Path, content: bytes | str) -> None:
    assert load_key(key_file(tmp_path, content)) == KEY


@pytest.mark.parametrize(
    ("content", "mode", "match"),
    [
        (KEY.hex(), 0o644, "permissions 0644 are too open"),
        (KEY.hex(), 0o640, "too open"),
        (KEY.hex(), 0o602, "too open"),
        (KEY.hex()[:-2], 0o600, "expected 64 hexadecimal digits or 32 raw bytes"),
        ("zz" * 32, 0o600, "expected 64 hexadecimal digits"),
    ],
)
def test_bad_key_files_are_refused(tmp_path: Path, content: str, mode: int, match: str) -> None:
    with pytest.raises(SigningError, match=match):
        load_key(key_file(tmp_path, content, mode))
    with pytest.raises(SigningError, match="No such file"):
        load_key(tmp_path / "missing.key")


def test_agent_process_refuses_an_open_key_file_in_one_line(tmp_path: Path) -> None:
    path = key_file(tmp_path, mode=0o644)
    proc = subprocess.run(
        swarm("agent", "--id", "0", "--signing-key", str(path), "--insecure-plain-tcp"),
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"swarm agent: signing key {path}: permissions 0644 are too open; it must not be "
        f"accessible by group or others (chmod 600 {path})"
    ]


def test_timestamp_store_round_trip_and_bad_content(tmp_path: Path) -> None:
    store = TimestampStore(tmp_path / "ts")
    assert store.load() is None
    store.save(12345)
    assert store.load() == 12345
    assert (tmp_path / "ts").stat().st_mode & 0o777 == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ts"]  # no temporary left behind
    (tmp_path / "ts").write_text("garbage")
    with pytest.raises(SigningError, match="not a number"):
        store.load()


# --- timestamps across restarts ------------------------------------------------------------


class Clock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_timestamps_keep_increasing_across_restarts_even_when_the_clock_goes_back(
    tmp_path: Path,
) -> None:
    store = TimestampStore(tmp_path / "ts")
    wall, mono = Clock(1.8e9), Clock(0.0)
    sent: list[int] = []
    first = Signing(KEY, store, wall=wall, clock=mono)
    codec = DatagramCodec(1, 191, first)
    assert store.load() == wall_timestamp(1.8e9) + PERSIST_HEADROOM  # persisted at once
    for _ in range(5):
        sent.append(frame_timestamp(heartbeat(codec)))
    assert sent == sorted(set(sent))
    first.close()  # clean exit: the exact next timestamp
    assert store.load() == sent[-1] + 1
    persisted = store.load()
    wall.t -= 3600.0  # restart on a clock that went back an hour (no RTC)
    second = DatagramCodec(1, 191, Signing(KEY, store, wall=wall, clock=mono))
    assert frame_timestamp(heartbeat(second)) > persisted  # the first > the last persisted


def test_after_a_crash_the_periodic_value_is_ahead_of_everything_sent(tmp_path: Path) -> None:
    store = TimestampStore(tmp_path / "ts")
    wall, mono = Clock(1.8e9), Clock(0.0)
    signing = Signing(KEY, store, wall=wall, clock=mono)
    codec = DatagramCodec(1, 191, signing)
    last = 0
    for i in range(1, 40):  # 0.5 s apart: a persist every PERSIST_PERIOD_S
        wall.t += 0.5
        mono.t += 0.5
        last = frame_timestamp(heartbeat(codec))
        assert store.load() > last  # at every moment, a crash would leave a value above it
        assert store.load() <= last + PERSIST_HEADROOM
        if i * 0.5 % PERSIST_PERIOD_S == 0:
            assert store.load() == last + PERSIST_HEADROOM  # just written
    # crash (no close), restart with the clock gone back: still above
    wall.t -= 3600.0
    restart = DatagramCodec(1, 191, Signing(KEY, store, wall=wall, clock=mono))
    assert frame_timestamp(heartbeat(restart)) > last


# --- the emulator requiring signing, over real UDP -------------------------------------------


def signed_config(**kwargs: object) -> VehiclesConfig:
    return VehiclesConfig(
        initial_m=((1.0, 2.0),), base_port=0, period_ms=T_MS, zenoh=None, signing_keys=(KEY,),
        autopilot=AutopilotOptions(start_engaged=True), **kwargs,
    )  # type: ignore[arg-type]  # fmt: skip


def test_signed_agent_and_vehicle_run_lockstep(tmp_path: Path) -> None:
    signing = Signing(KEY, TimestampStore(tmp_path / "ts"))
    with (
        emulator_thread(signed_config()) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[0]}", 1, signing=signing) as link,
    ):
        assert link.wait_position(0, 3.0) == (1.0, 2.0, 0)
        link.send_target(3.0, 4.0, 0.0, 0)
        assert link.wait_position(T_MS, 3.0) == (3.0, 4.0, T_MS)
        totals = emu.totals()
        assert (totals.setpoints, totals.unsigned, totals.bad_signature, totals.dropped) == (
            1, 0, 0, 0,
        )  # fmt: skip
        assert link.stats.unsigned == link.stats.bad_signature == link.dropped == 0
        assert link.stats.positions >= 2
    assert TimestampStore(tmp_path / "ts").load() == signing.persisted  # saved on close


def test_vehicle_rejects_and_counts_unsigned_and_wrongly_signed_frames() -> None:
    with emulator_thread(signed_config()) as emu:
        port = emu.ports[0]
        with VehicleLink(f"udpout:127.0.0.1:{port}", 1) as unsigned:
            unsigned.send_target(9.0, 9.0, 0.0, 0)
            wait_for(lambda: emu.totals().unsigned == 2, 3.0, "hello + setpoint counted")
            assert unsigned.position() is None  # the vehicle does not answer a stranger
        with VehicleLink(f"udpout:127.0.0.1:{port}", 1, signing=Signing(OTHER_KEY)) as wrong:
            wrong.send_target(9.0, 9.0, 0.0, 0)
            wait_for(lambda: emu.totals().bad_signature == 2, 3.0, "wrong key counted")
            assert wrong.position() is None
        totals = emu.totals()
        assert totals.setpoints == 0 and totals.malformed == 0
        assert totals.dropped == 4
        assert emu.positions()[0] == (1.0, 2.0, 0.0)
        assert emu.vehicles[0].peers == {}


def test_agent_rejects_an_unsigned_vehicle() -> None:
    config = VehiclesConfig(
        initial_m=((1.0, 2.0),), base_port=0, period_ms=T_MS, zenoh=None,
        autopilot=AutopilotOptions(start_engaged=True),
    )  # fmt: skip
    with (
        emulator_thread(config) as emu,
        VehicleLink(f"udpout:127.0.0.1:{emu.ports[0]}", 1, signing=Signing(KEY)) as link,
    ):
        # the unsigned vehicle takes our (signed) hello and answers, unsigned: all refused
        wait_for(lambda: (link.poll(), link.stats.unsigned >= 2)[1], 3.0, "rejected replies")
        assert link.position() is None and link.stats.positions == 0


def test_a_forged_future_timestamp_does_not_lock_out_the_real_agent() -> None:
    with emulator_thread(signed_config()) as emu:
        addr = ("127.0.0.1", emu.ports[0])
        future = Signing(OTHER_KEY, wall=lambda: 4.0e9)  # the year 2096, wrong key
        forger = DatagramCodec(1, 191, future)
        with VehicleLink(f"udpout:{addr[0]}:{addr[1]}", 1, signing=Signing(KEY)) as link:
            assert link.wait_position(0, 3.0) is not None
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:  # same stream id
                sock.sendto(heartbeat(forger), addr)
            wait_for(lambda: emu.totals().bad_signature == 1, 3.0, "the forgery counted")
            link.send_target(5.0, 6.0, 0.0, 0)
            assert link.wait_position(T_MS, 3.0) == (5.0, 6.0, T_MS)
        assert emu.totals().bad_signature == 1


def test_restarted_agent_process_is_not_taken_for_a_replay(tmp_path: Path) -> None:
    """Two `swarm agent` processes in a row (the first SIGKILLed, no clean exit) against a vehicle
    that requires signing.  The state file starts an hour ahead of the clock, so only the
    persisted timestamps (not the wall clock) can keep the second one above the first."""
    key = key_file(tmp_path)
    state = tmp_path / "agent.timestamp"
    TimestampStore(state).save(wall_timestamp() + 3600 * 100_000)
    (port,) = free_udp_ports(1)
    zenoh_port = free_tcp_port()  # nobody listens: the agents wait for a router meanwhile
    with emulator_thread(signed_config(ports=(port,))) as emu:
        for run in (1, 2):
            before = TimestampStore(state).load()
            proc = subprocess.Popen(
                swarm("agent", "--id", "0", "--vehicle", f"udpout:127.0.0.1:{port}",
                      "--signing-key", str(key), "--signing-state", str(state),
                      "--connect", f"tcp/127.0.0.1:{zenoh_port}", "--insecure-plain-tcp"),
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                start_new_session=True,
            )  # fmt: skip
            try:
                wait_for(lambda r=run: len(emu.vehicles[0].peers) == r, 30.0, f"agent {run}")
                assert TimestampStore(state).load() > before  # persisted at start
            finally:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
        totals = emu.totals()
        assert totals.bad_signature == totals.unsigned == 0



def test_mavutil_with_setup_signing_talks_to_the_signed_emulator() -> None:
    """pymavlink's mavutil, signing the way its users do (setup_signing), as a ground station
    (255/190): the vehicle answers it; the same program unsigned is refused."""
    from agent.mavlink.setup import import_mavutil

    mavutil = import_mavutil()
    with emulator_thread(signed_config()) as emu:
        url = f"udpout:127.0.0.1:{emu.ports[0]}"
        gcs = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        try:
            gcs.setup_signing(KEY, sign_outgoing=True)
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            msg = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5)
            assert msg is not None and (msg.x, msg.y) == (1.0, 2.0)
            assert gcs.mav.signing.goodsig_count >= 1  # the vehicle's frames were signed
        finally:
            gcs.close()
        plain = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        try:
            plain.mav.heartbeat_send(6, 8, 0, 0, 4)
            wait_for(lambda: emu.totals().unsigned == 1, 3.0, "the unsigned GCS counted")
        finally:
            plain.close()
        assert emu.totals().bad_signature == 0


def test_vehicles_process_requires_signing(tmp_path: Path) -> None:
    key = key_file(tmp_path)
    (port,) = free_udp_ports(1)
    proc = subprocess.Popen(
        [sys.executable, "-m", "netsim.vehicle.main", "--count", "1", "--ports", str(port),
         "--no-zenoh", "--signing-key", str(key), "--start-offboard"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        with VehicleLink(f"udpout:127.0.0.1:{port}", 1, signing=Signing(load_key(key))) as link:
            assert link.wait_position(0, 30.0) == (0.0, 0.0, 0)
            with VehicleLink(f"udpout:127.0.0.1:{port}", 1) as unsigned:
                unsigned.send_target(1.0, 1.0, 0.0, 0)
            link.send_target(2.0, 3.0, 0.0, 0)  # answered after the unsigned ones were read
            assert link.wait_position(1000, 10.0) == (2.0, 3.0, 1000)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    assert "signing required" in err
    stopped = [line for line in err.splitlines() if "stopped:" in line]
    counts = json.loads(stopped[0].split("stopped: ", 1)[1])
    assert counts["unsigned"] == 2 and counts["setpoints"] == 1 and counts["bad_signature"] == 0
    bad = subprocess.run(
        [sys.executable, "-m", "netsim.vehicle.main", "--count", "1", "--no-zenoh",
         "--signing-key", str(tmp_path / "none.key")],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        f"swarm vehicles: signing key {tmp_path / 'none.key'}: No such file or directory"
    ]


def test_each_vehicle_accepts_only_its_own_agents_key(tmp_path: Path) -> None:
    """``--signing-key DIR/signing-{i}.key``: a key per vehicle (what ``swarm up`` gives), so
    the agent of vehicle 0 (or whoever holds its key) cannot drive vehicle 1."""
    from netsim.vehicle.main import _Parser, add_arguments, config_from_args

    for i, key in enumerate((KEY, OTHER_KEY)):
        path = tmp_path / f"signing-{i}.key"
        path.write_text(key.hex())
        path.chmod(0o600)
    parser = _Parser()
    add_arguments(parser)
    args = parser.parse_args(["--count", "2", "--base-port", "0", "--no-zenoh",
                              "--signing-key", str(tmp_path / "signing-{i}.key")])  # fmt: skip
    config = config_from_args(args)
    assert config.signing_keys == (KEY, OTHER_KEY)
    config = VehiclesConfig(
        initial_m=((1.0, 2.0), (5.0, 6.0)), base_port=0, period_ms=T_MS, zenoh=None,
        signing_keys=config.signing_keys, autopilot=AutopilotOptions(start_engaged=True),
    )  # fmt: skip
    with emulator_thread(config) as emu:
        with VehicleLink(f"udpout:127.0.0.1:{emu.ports[1]}", 2, signing=Signing(KEY)) as wrong:
            wrong.send_target(9.0, 9.0, 0.0, 0)
            wait_for(lambda: emu.totals().bad_signature == 2, 3.0, "vehicle 0's key refused")
            assert wrong.position() is None
        with VehicleLink(f"udpout:127.0.0.1:{emu.ports[1]}", 2, signing=Signing(OTHER_KEY)) as own:
            assert own.wait_position(0, 3.0) == (5.0, 6.0, 0)
        assert emu.totals().setpoints == 0 and emu.positions()[1] == (5.0, 6.0, 0.0)
