"""``swarm gs record --live PORT``: a real Foxglove WebSocket client on loopback sees the scene
and metrics channels advertised on connect, subscribes, and gets the step the recorder computed
from a mission, truth and telemetry published over a real Zenoh router."""

from __future__ import annotations

import base64
import json
import re
import signal
import socket
import struct
import subprocess
from pathlib import Path

import zenoh
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from harness import PY, Procs, client, fake_telemetry, free_tcp_port, small_mission, wait_for
from websockets.sync.client import connect

from agent.codec.mission import encode_mission
from agent.codec.truth import encode_truth
from agent.core.units import to_ned_m
from agent.net import topics
from groundstation.record.recorder import wait_ready
from groundstation.record.scene import ROBOTS, SCENE_TOPICS

SWARM = "live"
SCALE_M = 100.0
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # the SDK's, and the classic one


def _scene_class(channel: dict) -> type:
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def test_live_server_advertises_and_serves_a_step(tmp_path: Path) -> None:
    procs = Procs(tmp_path)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    try:
        procs.start(
            "router",
            [PY, "-m", "groundstation.launch.router", "--listen", ep, "--insecure-plain-tcp"],
        )
        rec = procs.start(
            "recorder",
            [PY, "-m", "groundstation.record.recorder", "record", str(tmp_path / "live.mcap"),
             "--swarm", SWARM, "--connect", ep, "--insecure-plain-tcp", "--live", "0"],
        )  # fmt: skip
        url = wait_for(
            lambda: re.search(r"live view on (ws://\S+)", procs.log("recorder")), 30.0, "live"
        ).group(1)
        with client(ep) as session, connect(url, subprotocols=SUBPROTOCOLS) as ws:
            assert wait_ready(session, SWARM, 30.0), procs.log("recorder")
            channels: dict[str, dict] = {}
            while not set(SCENE_TOPICS) | {"/derived/metrics"} <= set(channels):
                msg = json.loads(ws.recv(timeout=20))
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            robots, metrics = channels[ROBOTS], channels["/derived/metrics"]
            assert (robots["schemaName"], robots["encoding"]) == (
                "foxglove.SceneUpdate",
                "protobuf",
            )
            assert metrics["encoding"] == "json"
            subs = {1: ROBOTS, 2: "/derived/metrics"}
            wanted = [{"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))

            spec = small_mission(SWARM, 2, scale_m=SCALE_M)
            positions = [(-0.2, 0.0), (0.2, 0.05)]
            block = {"congestion_control": zenoh.CongestionControl.BLOCK}
            session.put(topics.mission(SWARM), encode_mission(spec), **block)
            truth = [(i, *to_ned_m(p, SCALE_M)) for i, p in enumerate(positions)]
            for i, p in enumerate(positions):
                session.put(topics.telemetry(SWARM, i), fake_telemetry(i, 0, p, 0.5), **block)
            session.put(topics.truth(SWARM), encode_truth(0, truth), **block)

            got: dict[str, bytes] = {}
            while len(got) < 2:
                frame = ws.recv(timeout=20)
                if isinstance(frame, bytes) and frame[0] == 0x01:  # message data
                    sub, _log_ns = struct.unpack_from("<IQ", frame, 1)
                    got[subs[sub]] = frame[13:]
        row = json.loads(got["/derived/metrics"])
        assert row["step"] == 0 and row["alive"] == 2 and 0 < row["coverage_disk"] <= 1
        update = _scene_class(robots).FromString(got[ROBOTS])
        assert [e.id for e in update.entities] == ["robot/0", "robot/1"]
        for e, (_i, north_m, east_m) in zip(update.entities, truth, strict=True):
            p = e.spheres[0].pose.position  # x east, y north, in metres
            assert (p.x, p.y) == (east_m / SCALE_M * SCALE_M, north_m / SCALE_M * SCALE_M)
        rec.send_signal(signal.SIGTERM)
        assert rec.wait(timeout=15) == 0, procs.log("recorder")
    finally:
        procs.cleanup()


def test_a_taken_port_is_one_line_and_exit_2(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run(
            [PY, "-m", "groundstation.record.recorder", "record", str(tmp_path / "x.mcap"),
             "--connect", "tcp/127.0.0.1:1", "--insecure-plain-tcp", "--live", str(port)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and f":{port}" in done.stderr
