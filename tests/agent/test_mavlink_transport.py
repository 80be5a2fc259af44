"""Tests of agent.mavlink.transport: endpoint strings, TCP against a real local TCP server that
speaks MAVLink (a miniature MAVLink router in front of the emulator), serial over a real pty
pair, and the agent process refusing bad endpoint strings."""

from __future__ import annotations

import contextlib
import os
import select
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from harness import ROOT, emulator_thread, free_tcp_port, swarm, wait_for

from agent.mavlink.codec import AUTOPILOT_COMPONENT, StreamCodec
from agent.mavlink.link import VehicleLink
from agent.mavlink.setup import mavlink
from agent.mavlink.transport import DEFAULT_BAUD, Endpoint, UdpTransport, parse_endpoint
from netsim.vehicle.autopilot import AutopilotOptions
from netsim.vehicle.config import VehiclesConfig

T_MS = 100


def f32(x: float) -> float:
    return float(np.float32(x))


# --- endpoint strings ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("url", "want"),
    [
        ("tcp:127.0.0.1:5760", Endpoint("tcp", host="127.0.0.1", port=5760)),
        ("serial:/dev/ttyACM0:921600", Endpoint("serial", device="/dev/ttyACM0", baud=921600)),
        ("serial:/dev/ttyACM0", Endpoint("serial", device="/dev/ttyACM0", baud=DEFAULT_BAUD)),
        ("/dev/ttyUSB0,57600", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),  # mavutil
        ("/dev/ttyUSB0:57600", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
        ("/dev/serial0", Endpoint("serial", device="/dev/serial0", baud=DEFAULT_BAUD)),
        ("udp:0.0.0.0:14540", Endpoint("udpin", host="0.0.0.0", port=14540)),
    ],
)
def test_parse_endpoint_forms(url: str, want: Endpoint) -> None:
    assert parse_endpoint(url) == want


def test_a_device_whose_name_ends_in_colon_digits_is_taken_whole(tmp_path: Path) -> None:
    device = tmp_path / "usb-0:1"
    device.touch()
    assert parse_endpoint(str(device)) == Endpoint("serial", device=str(device), baud=DEFAULT_BAUD)
    assert str(parse_endpoint(f"serial:{device}:9600")) == f"serial:{device}:9600"


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("tcp:127.0.0.1", "expected udpout"),
        ("tcp::5760", "empty host"),
        ("serial:ttyACM0:57600", "absolute path"),
        ("serial:/dev/ttyACM0:10", "baud rate 10 is out of range"),
        ("ttyACM0,57600", "expected udpout"),
    ],
)
def test_parse_endpoint_rejects(url: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_endpoint(url)


@pytest.mark.parametrize(
    "url", ["tcp:127.0.0.1", "serial:ttyS0", "bogus:1:2", "udpout:127.0.0.1:99999", ""]
)
def test_agent_process_refuses_a_bad_endpoint_in_one_line(url: str) -> None:
    proc = subprocess.run(
        swarm("agent", "--id", "0", "--vehicle", url, "--insecure-plain-tcp"),
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "MAVLink endpoint" in lines[0], proc.stderr


# --- the stream codec ----------------------------------------------------------------------


# --- UDP pinned to its vehicle (docs/security.md) ---------------------------------------------


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _received(transport: UdpTransport, until: bytes) -> list[tuple[bytes, tuple]]:
    """What the transport reads up to and including the datagram ``until``."""
    got: list[tuple[bytes, tuple]] = []

    def more() -> bool:
        got.extend(transport.receive())
        return any(data == until for data, _ in got)

    wait_for(more, 5.0, f"the datagram {until!r}")
    return got


def test_udpout_hears_only_its_vehicle() -> None:
    with _udp() as vehicle, _udp() as intruder:
        t = UdpTransport(parse_endpoint(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}"))
        try:
            assert t.send(b"hello")
            data, agent = vehicle.recvfrom(100)
            assert data == b"hello"
            intruder.sendto(b"forged position", agent)  # first: a datagram from elsewhere
            vehicle.sendto(b"genuine", agent)  # then the vehicle's (sentinel)
            assert [d for d, _ in _received(t, b"genuine")] == [b"genuine"]
        finally:
            t.close()


def test_udpin_does_not_follow_a_new_sender() -> None:
    probe = _udp()
    address = probe.getsockname()
    probe.close()
    t = UdpTransport(parse_endpoint(f"udpin:127.0.0.1:{address[1]}"))
    try:
        with _udp() as vehicle, _udp() as intruder:
            vehicle.sendto(b"first", address)
            ((_, sender),) = _received(t, b"first")
            t.heard_from(sender)  # what the link does for a valid message
            intruder.sendto(b"forged heartbeat", address)
            vehicle.sendto(b"second", address)
            assert [d for d, _ in _received(t, b"second")] == [b"second"]
            t.heard_from(intruder.getsockname())  # even if told, it stays with the vehicle
            assert t.send(b"setpoint")
            assert vehicle.recvfrom(100)[0] == b"setpoint"
            intruder.setblocking(False)
            with pytest.raises(BlockingIOError):
                intruder.recvfrom(100)
    finally:
        t.close()


def test_stream_codec_keeps_a_frame_split_across_reads() -> None:
    sender, receiver = StreamCodec(1, 1), StreamCodec(1, 191)
    frame = sender.encode(sender.mav.local_position_ned_encode(7, 1.0, 2.0, 3.0, 0, 0, 0))
    first = receiver.parse(frame[:5])
    assert first.messages == [] and first.errors == 0  # the start waits for the rest
    (msg,) = receiver.parse(frame[5:] + frame[:3]).messages
    assert msg.time_boot_ms == 7
    assert [m.time_boot_ms for m in receiver.parse(frame[3:]).messages] == [7]
    assert receiver.parse(b"").errors == 0  # an empty read is no error on a stream


# --- TCP -------------------------------------------------------------------------------------


class TcpRouter:
    """A MAVLink router in miniature: a TCP server whose client is bridged, frame by frame, to
    a vehicle's UDP port (what mavlink-router or PX4 SITL's TCP port does for a real agent).
    :meth:`drop_client` closes the TCP connection, as a restarting router does."""

    def __init__(self, udp_port: int) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.connect(("127.0.0.1", udp_port))
        self.wake_r, self.wake_w = socket.socketpair()
        self.client: socket.socket | None = None
        self.accepted = 0
        self.frames_up = 0
        self._drop = False
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        while not self._stop:
            if self._drop and self.client is not None:
                self.client.close()
                self.client, self._drop = None, False
            socks = [self.server, self.udp, self.wake_r]
            if self.client is not None:
                socks.append(self.client)
            ready, _, _ = select.select(socks, [], [], 1.0)
            if self.wake_r in ready:
                self.wake_r.recv(100)
            if self.server in ready:
                self.client, _ = self.server.accept()
                self.accepted += 1
                parser = mavlink.MAVLink(None)
                parser.robust_parsing = True
            if self.client is not None and self.client in ready:
                try:
                    data = self.client.recv(65536)
                except OSError:  # reset: the agent was killed
                    data = b""
                if not data:
                    self.client.close()
                    self.client = None
                    continue
                for m in parser.parse_buffer(data) or []:
                    if m.get_msgId() >= 0:
                        self.udp.send(bytes(m.get_msgbuf()))  # one frame per datagram
                        self.frames_up += 1
            if self.udp in ready:
                data = self.udp.recv(65536)
                if self.client is not None:
                    with contextlib.suppress(OSError):
                        self.client.sendall(data)

    def drop_client(self) -> None:
        self._drop = True
        self.wake_w.send(b"x")

    def close(self) -> None:
        self._stop = True
        self.wake_w.send(b"x")
        self._thread.join(5.0)
        for s in (self.server, self.udp, self.wake_r, self.wake_w, self.client):
            if s is not None:
                s.close()


@pytest.fixture
def emulator_behind_tcp() -> Iterator[tuple[object, TcpRouter]]:
    config = VehiclesConfig(
        initial_m=((5.0, -5.0),), base_port=0, period_ms=T_MS, zenoh=None,
        autopilot=AutopilotOptions(start_engaged=True),
    )  # fmt: skip
    with emulator_thread(config) as emu:
        router = TcpRouter(emu.ports[0])
        try:
            yield emu, router
        finally:
            router.close()


def test_tcp_link_runs_lockstep_exactly_and_reconnects(emulator_behind_tcp) -> None:
    emu, router = emulator_behind_tcp
    lines: list[str] = []
    with VehicleLink(f"tcp:127.0.0.1:{router.port}", system_id=1, log=lines.append) as link:
        assert link.wait_position(0, 5.0) == (5.0, -5.0, 0)
        rng = np.random.default_rng(3)
        for k in range(3):
            north, east, down = (float(v) for v in rng.uniform(-500, 500, 3))
            link.send_target(north, east, down, k * T_MS)
            want = (f32(north), f32(east), (k + 1) * T_MS)
            assert link.wait_position((k + 1) * T_MS, 5.0) == want
        assert emu.positions()[0] == (f32(north), f32(east), f32(down))
        assert link.dropped == 0
        router.drop_client()  # the router restarts: the link notices, reconnects, carries on
        wait_for(lambda: (link.poll(), any("lost" in x for x in lines))[1], 5.0, "lost line")
        wait_for(lambda: (link.poll(), router.accepted == 2)[1], 5.0, "the reconnection")
        link.send_target(1.0, 2.0, 3.0, 3 * T_MS)
        assert link.wait_position(4 * T_MS, 5.0) == (1.0, 2.0, 4 * T_MS)
    assert [x for x in lines if "connected" in x and "lost" not in x][:1] == [
        f"tcp 127.0.0.1:{router.port}: connected"
    ]


def test_tcp_link_started_before_the_server_connects_when_it_comes() -> None:
    probe = socket.create_server(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    lines: list[str] = []
    with VehicleLink(f"tcp:127.0.0.1:{port}", 1, log=lines.append) as link:
        assert link.wait_position(0, 0.05) is None
        assert any("not there yet" in x for x in lines)
        server = socket.create_server(("127.0.0.1", port))
        try:
            server.settimeout(5.0)
            beat = lambda: (link.heartbeat_if_due(time.monotonic()), link.stats.sent >= 1)[1]  # noqa: E731
            wait_for(beat, 5.0, "a heartbeat sent (the runtime sends one each second)")
            conn, _ = server.accept()
            conn.settimeout(5.0)
            codec = StreamCodec(1, AUTOPILOT_COMPONENT)
            got: list = []
            while not got:
                got = codec.parse(conn.recv(4096)).messages
            assert got[0].get_type() == "HEARTBEAT"
            conn.close()
        finally:
            server.close()


# --- serial, over a real pty pair ---------------------------------------------------------------


def test_serial_link_over_a_pty_keeps_frames_split_across_writes() -> None:
    master, slave = os.openpty()
    device = os.ttyname(slave)
    lines: list[str] = []
    vehicle = StreamCodec(4, AUTOPILOT_COMPONENT)
    try:
        with VehicleLink(f"serial:{device}:57600", 4, log=lines.append) as link:
            assert lines == [f"serial {device} at 57600 baud: connected"]
            os.set_blocking(master, False)
            heard: list = []

            def read_master() -> list:
                with contextlib.suppress(BlockingIOError):
                    heard.extend(vehicle.parse(os.read(master, 4096)).messages)
                return heard

            wait_for(read_master, 5.0, "the agent's HEARTBEAT on the pty")
            assert heard[0].get_type() == "HEARTBEAT"
            assert (heard[0].get_srcSystem(), heard[0].get_srcComponent()) == (4, 191)
            position = vehicle.mav.local_position_ned_encode(900, 7.5, -2.25, 0, 0, 0, 0)
            frame = vehicle.encode(position)
            for piece in (frame[:4], frame[4:11], frame[11:]):  # a frame across several reads
                os.write(master, piece)
                link.poll()
            assert link.wait_position(900, 5.0) == (7.5, -2.25, 900)
            link.send_target(1.0, 2.0, -3.0, 1000)
            kind = "SET_POSITION_TARGET_LOCAL_NED"
            wait_for(lambda: any(m.get_type() == kind for m in read_master()), 5.0, kind)
            (sp,) = [m for m in heard if m.get_type() == kind]
            assert (sp.x, sp.y, sp.z, sp.time_boot_ms) == (1.0, 2.0, -3.0, 1000)
            assert link.dropped == 0
            os.close(master)  # the autopilot goes away: one line, no exception
            master = -1
            wait_for(lambda: (link.poll(), any("lost" in x for x in lines))[1], 5.0, "lost")
    finally:
        os.close(slave)
        if master >= 0:
            os.close(master)


def test_agent_process_reaches_its_vehicle_over_tcp(emulator_behind_tcp) -> None:
    emu, router = emulator_behind_tcp
    proc = subprocess.Popen(
        swarm("agent", "--id", "0", "--vehicle", f"tcp:127.0.0.1:{router.port}",
              # no router: it waits for one
              "--connect", f"tcp/127.0.0.1:{free_tcp_port()}", "--insecure-plain-tcp"),
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        wait_for(lambda: router.frames_up >= 1 and emu.vehicles[0].peers, 30.0, "the HEARTBEAT")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=10)
    assert f"tcp 127.0.0.1:{router.port}: connected" in err
    assert emu.totals().malformed == 0
