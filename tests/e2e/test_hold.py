"""Link-loss hold, end to end: a realtime `swarm agent` process (direct mode, as on a real
robot) flying an emulated vehicle through a UDP proxy that records every MAVLink frame.

Cut the vehicle link (the proxy stops forwarding): the agent holds, its setpoints become its
last position, telemetry says ``"hold": "vehicle-silent"``; restore it: the hold ends.  Then
SIGKILL the Zenoh router: the agent holds with ``zenoh-silent`` and its setpoints are again
its own position.  One log line on entering and on leaving each hold."""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import socket
import threading
import time
from typing import Any

import zenoh
from harness import Procs, client, emulator_thread, small_mission, swarm, wait_for

from agent.codec.mission import MissionSpec, encode_mission
from agent.codec.wire import encode_message
from agent.core.controller import initial_message, initial_state
from agent.mavlink.setup import mavlink
from agent.net import topics
from agent.net.topics import Command, encode_command
from netsim.vehicle.autopilot import AutopilotOptions
from netsim.vehicle.config import TimeMode as VehicleTime
from netsim.vehicle.config import VehiclesConfig

SWARM = "hold"
SCALE_M = 100.0


class RecordingProxy:
    """UDP between the agent and its vehicle, recording LOCAL_POSITION_NED (vehicle -> agent)
    and SET_POSITION_TARGET_LOCAL_NED (agent -> vehicle) in the order they passed.
    :attr:`cut` drops everything both ways (the vehicle link goes silent)."""

    def __init__(self, vehicle_port: int) -> None:
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.connect(("127.0.0.1", vehicle_port))
        self.agent: Any = None
        self.cut = False
        self.lock = threading.Lock()
        self.events: list[tuple[str, float, float]] = []  #: ("pos" | "sp", north, east)
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _record(self, parser: mavlink.MAVLink, data: bytes) -> None:
        for m in parser.parse_buffer(data) or []:
            kind = {"LOCAL_POSITION_NED": "pos", "SET_POSITION_TARGET_LOCAL_NED": "sp"}.get(
                m.get_type()
            )
            if kind is not None:
                with self.lock:
                    self.events.append((kind, m.x, m.y))

    def _run(self) -> None:
        up, down = mavlink.MAVLink(None), mavlink.MAVLink(None)
        while not self._stop:
            ready, _, _ = select.select([self.front, self.back], [], [], 0.2)
            if self.front in ready:
                data, self.agent = self.front.recvfrom(65535)
                if not self.cut:
                    self._record(up, data)
                    self.back.send(data)
            if self.back in ready:
                with contextlib.suppress(ConnectionRefusedError):
                    data = self.back.recv(65535)
                    if not self.cut and self.agent is not None:
                        self._record(down, data)
                        self.front.sendto(data, self.agent)

    def setpoints_since(self, index: int) -> list[tuple[float, float]]:
        with self.lock:
            return [(n, e) for kind, n, e in self.events[index:] if kind == "sp"]

    def positions(self) -> list[tuple[float, float]]:
        with self.lock:
            return [(n, e) for kind, n, e in self.events if kind == "pos"]

    def mark(self) -> int:
        with self.lock:
            return len(self.events)

    def close(self) -> None:
        self._stop = True
        self._thread.join(5.0)
        self.front.close()
        self.back.close()


class LatestTelemetry:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.samples: list[dict] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.samples.append(json.loads(sample.payload.to_bytes()))

    def latest(self) -> dict | None:
        with self.lock:
            return self.samples[-1] if self.samples else None


def _mission() -> MissionSpec:
    return small_mission(SWARM, 2, realtime=True, scale_m=SCALE_M)


def _log_has(procs: Procs, name: str, text: str) -> bool:
    return text in procs.log(name)


def test_agent_holds_position_when_the_vehicle_or_zenoh_goes_silent(
    procs: Procs, endpoint: str
) -> None:
    spec = _mission()
    payload = encode_mission(spec)
    neighbour = initial_message(initial_state(1, spec.mission), (0.05, 0.05))
    router = procs.start("router", swarm("router", "--listen", endpoint, "--insecure-plain-tcp"))
    # the cut below stops the setpoints too: an autopilot that failsafes after PX4's 0.5 s would
    # release the vehicle, and a released vehicle is a lost robot (the agent leaves); this test
    # is about the agent's own hold, so the autopilot waits longer than the cut
    vehicles = VehiclesConfig(initial_m=((0.0, 0.0),), base_port=0, zenoh=None,
                              time_mode=VehicleTime.REALTIME, rate_hz=20.0,
                              autopilot=AutopilotOptions(setpoint_timeout_ms=10_000))  # fmt: skip
    with emulator_thread(vehicles) as emu, client(endpoint) as session:
        proxy = RecordingProxy(emu.ports[0])
        telemetry = LatestTelemetry()
        keep = [
            session.declare_subscriber(topics.telemetry(SWARM, 0), telemetry),
            session.declare_queryable(
                topics.mission(SWARM), lambda q: q.reply(topics.mission(SWARM), payload)
            ),
        ]
        talking = threading.Event()
        talking.set()
        stop = threading.Event()

        def neighbour_talks() -> None:  # robot 1, heard directly, keeps Zenoh alive
            pub = session.declare_publisher(topics.tx(SWARM, 1))
            while not stop.wait(0.1):
                if talking.is_set():
                    pub.put(encode_message(neighbour))

        talker = threading.Thread(target=neighbour_talks, daemon=True)
        talker.start()
        try:
            procs.start("agent", swarm(
                "agent", "--id", "0", "--swarm", SWARM, "--direct", "--connect", endpoint,
                "--insecure-plain-tcp",
                "--vehicle", f"udpout:127.0.0.1:{proxy.port}",
                "--zenoh-timeout-s", "1.0", "--vehicle-timeout-s", "1.0", "--arm",
            ))  # fmt: skip
            wait_for(lambda: _log_has(procs, "agent", "realtime, T = 0.1"), 30, "the mission")
            start = session.declare_publisher(topics.cmd(SWARM, "start"))
            start.put(encode_command(Command("start", "test", time.time())))
            wait_for(lambda: (telemetry.latest() or {}).get("step", 0) >= 3, 30, "steps")
            first = telemetry.latest()
            assert first is not None and first["hold"] is None
            assert first["setpoint"] == first["target"]  # the defaults do not bind here
            # armed and in offboard: the vehicle follows the setpoints (so holding means a change)
            wait_for(lambda: emu.positions()[0][:2] != (0.0, 0.0), 10, "the vehicle to move")

            # --- the vehicle goes silent
            proxy.cut = True
            wait_for(lambda: (telemetry.latest() or {}).get("hold") == "vehicle-silent", 10,
                     "vehicle-silent in telemetry")  # fmt: skip
            held = telemetry.latest()
            assert held is not None and held["setpoint"] == held["position"]
            assert held["counters"]["holds"] == 1
            assert _log_has(procs, "agent", "holding position: vehicle-silent")
            mark = proxy.mark()
            proxy.cut = False
            wait_for(lambda: (telemetry.latest() or {}).get("hold") is None, 10, "hold ended")
            assert _log_has(procs, "agent", "hold ended (vehicle-silent)")
            log = procs.log("agent")
            assert log.count("holding position:") == log.count("hold ended") == 1  # one each
            wait_for(lambda: len(proxy.setpoints_since(mark)) >= 3, 10, "setpoints again")

            # --- Zenoh goes silent: the router dies
            talking.clear()  # (nothing would get through anyway)
            os.killpg(router.pid, signal.SIGKILL)
            router.wait(10)
            wait_for(lambda: _log_has(procs, "agent", "holding position: zenoh-silent"), 15,
                     "the zenoh-silent hold")  # fmt: skip
            mark = proxy.mark()
            wait_for(lambda: len(proxy.setpoints_since(mark)) >= 4, 10, "hold setpoints")
            reported = set(proxy.positions())
            held_setpoints = proxy.setpoints_since(mark)[1:]  # sent well after the log line
            assert held_setpoints and all(sp in reported for sp in held_setpoints)
            # the vehicle was asked to stay where it had reported it was, exactly (float32)
        finally:
            stop.set()
            talker.join(5.0)
            for entity in keep:
                entity.undeclare()
            proxy.close()
