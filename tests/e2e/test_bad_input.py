"""Malformed, truncated, oversized and wrong-version payloads on every topic a process of ours
reads (mission, rx, tx, clock, truth, cmd, ground/ack) are dropped and counted; the processes
survive and the mission runs.  (Garbage on the MAVLink ports is covered by the vehicle tests.)
"""

from __future__ import annotations

import json
import re
import subprocess
import threading
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from harness import PY, Procs, client, free_udp_ports, swarm, wait_for

from agent.codec.mission import MissionSpec, TimeMode, encode_mission, mission_to_dict
from agent.codec.truth import encode_truth
from agent.codec.wire import MAX_PAYLOAD, Tick, encode_batch, encode_message, encode_tick
from agent.core.controller import Method, Mission, initial_message, initial_state
from agent.core.units import to_ned_m, vehicle_roundtrip
from agent.net import topics
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.simulator import SimConfig, initial_deployment

N = 3
SWARM = "badin"


def _mission(scale_m: float) -> tuple[MissionSpec, np.ndarray]:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    params = sc.mission_params(n=N)
    deployed, _ = initial_deployment(SimConfig(sc.trajectory, params, seed=sc.seed))
    start = np.array([vehicle_roundtrip(tuple(q), scale_m) for q in deployed])
    mission = Mission(sc.trajectory, params, Method.PROPOSED, leader=0)
    return MissionSpec(mission, SWARM, TimeMode.LOCKSTEP, 1.0, scale_m), start


def _bad_versions(good: bytes) -> list[bytes]:
    """Truncated, oversized (trailing bytes), wrong version, wrong magic, empty, random."""
    return [
        good[: len(good) // 2],
        good + b"\0\0\0",
        good[:4] + b"\x07" + good[5:],
        b"XXXX" + good[4:],
        b"",
        np.random.default_rng(0).bytes(200),
    ]


class Latest:
    """The latest JSON sample per key (fed from a Zenoh callback: only stores)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.by_key: dict[str, Any] = {}

    def __call__(self, sample: zenoh.Sample) -> None:
        try:
            value = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self.lock:
            self.by_key[str(sample.key_expr)] = value

    def get(self, key: str) -> Any:
        with self.lock:
            return self.by_key.get(key)


def test_garbage_everywhere_is_dropped_counted_and_survived(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    scale_m = 300.0
    spec, start = _mission(scale_m)
    positions = tmp_path / "positions.json"
    positions.write_text(json.dumps([list(to_ned_m(tuple(p), scale_m)) for p in start]))
    ports = free_udp_ports(N)
    zargs = ["--connect", endpoint, "--insecure-plain-tcp"]
    procs.start("router", swarm("router", "--listen", endpoint, "--insecure-plain-tcp"))
    with client(endpoint) as session:
        status, stats, telemetry = Latest(), Latest(), Latest()
        alive: set[str] = set()
        keep = [
            session.declare_subscriber(topics.status_all(SWARM), status),
            session.declare_subscriber(topics.relay_stats(SWARM), stats),
            session.declare_subscriber(topics.telemetry_all(SWARM), telemetry),
            session.liveliness().declare_subscriber(
                topics.alive_any(SWARM),
                lambda s: (
                    alive.add(str(s.key_expr))
                    if s.kind == zenoh.SampleKind.PUT
                    else alive.discard(str(s.key_expr))
                ),
                history=True,
            ),
        ]
        procs.start(
            "vehicles",
            [PY, "-m", "netsim.vehicle.main", "--positions", str(positions), "--ports",
             ",".join(map(str, ports)), "--lockstep", "--swarm", SWARM, *zargs],
        )  # fmt: skip
        relay = procs.start(
            "netsim", swarm("netsim", "--swarm", SWARM, "--stats-period-s", "0.2", *zargs)
        )
        agents = []
        for i in range(N):
            argv = swarm("agent", "--id", str(i), "--swarm", SWARM, "--vehicle",
                         f"udpout:127.0.0.1:{ports[i]}", "--arm", *zargs)  # fmt: skip
            agents.append(procs.start(f"agent-{i}", argv))
        wanted = {topics.alive(SWARM, "agent", i) for i in range(N)}
        wanted.add(topics.alive(SWARM, "netsim", 0))
        wait_for(lambda: wanted <= alive, 60, "agents and relay alive")

        # --- garbage before the mission
        block = zenoh.CongestionControl.BLOCK

        def put(key: str, payload: bytes) -> None:
            session.put(key, payload, congestion_control=block)

        good_mission = encode_mission(spec)
        other_swarm = mission_to_dict(spec) | {"swarm": "elsewhere"}
        wrong_version = mission_to_dict(spec) | {"version": 99}
        missions = [
            b"garbage",
            b"{}",
            good_mission[:-10],
            json.dumps(wrong_version).encode(),
            b" " * (5 * 1024 * 1024),  # oversized
        ]
        for payload in missions:
            put(topics.mission(SWARM), payload)
        put(topics.mission(SWARM), json.dumps(other_swarm).encode())  # valid, not ours

        state = initial_state(0, spec.mission)
        message = encode_message(initial_message(state, (0.0, 0.0)))
        batch = encode_batch(-1, [message])
        tick = encode_tick(Tick(0))
        truth = encode_truth(0, [(0, 1.0, 2.0)])
        bad_rx = [*_bad_versions(batch), encode_batch(-1, [message[:-1]])]
        for i in range(N):
            for payload in bad_rx:
                put(topics.rx(SWARM, i), payload)
        put(topics.rx(SWARM, 0), b"\0" * (MAX_PAYLOAD + 1))  # oversized for real
        bad_tx = _bad_versions(message)
        for payload in bad_tx:
            put(topics.tx(SWARM, 0), payload)
        put(topics.tx(SWARM, 2), message)  # robot 0's message on robot 2's key: spoofed
        bad_ticks = _bad_versions(tick)
        for payload in bad_ticks:
            put(topics.clock(SWARM), payload)
        bad_truth = [truth[:-1], truth + b"\0", b"\x02" + truth[1:], b""]
        for payload in bad_truth:
            put(topics.truth(SWARM), payload)
        bad_cmd = [b"stop", b'{"cmd": "explode"}', b"[1]", b'{"cmd": "stop", "x": 1}', b"\xff"]
        for payload in bad_cmd:
            put(topics.cmd(SWARM, "stop"), payload)
        put(topics.ground_ack(SWARM), b"not an ack")

        def agent_counters(i: int) -> dict[str, int]:
            s = status.get(topics.status(SWARM, i))
            return s["counters"] if s else {}

        for i in range(N):
            want = {
                "mission_malformed": len(missions),
                "mission_rejected": 1,
                "rx_malformed": len(bad_rx) + (1 if i == 0 else 0),
                "clock_malformed": len(bad_ticks),
                "cmd_malformed": len(bad_cmd),
            }
            wait_for(
                lambda i=i, want=want: all(agent_counters(i).get(k) == v for k, v in want.items()),
                30,
                f"agent {i} to count the garbage ({want}, has {agent_counters(i)})",
            )

        def relay_malformed() -> dict[str, int]:
            s = stats.get(topics.relay_stats(SWARM))
            return s["malformed"] if s else {}

        want_relay = {
            "mission": len(missions),
            "tx": len(bad_tx),
            "tx_spoofed": 1,
            "truth": len(bad_truth),
            "cmd": len(bad_cmd),
            "ack": 1,
        }
        wait_for(
            lambda: all(relay_malformed().get(k) == v for k, v in want_relay.items()),
            30,
            f"the relay to count the garbage ({want_relay}, has {relay_malformed()})",
        )
        assert all(p.poll() is None for p in [relay, *agents])

        # --- the real mission; garbage keeps coming while it runs
        keep.append(
            session.declare_queryable(
                topics.mission(SWARM), lambda q: q.reply(topics.mission(SWARM), good_mission)
            )
        )
        put(topics.mission(SWARM), good_mission)

        def steps() -> list[int]:
            out = []
            for i in range(N):
                t = telemetry.get(topics.telemetry(SWARM, i))
                out.append(t["step"] if t else -1)
            return out

        wait_for(lambda: min(steps()) >= 3, 60, "the mission to run")
        for i in range(N):
            put(topics.rx(SWARM, i), b"more garbage")
        put(topics.clock(SWARM), b"more garbage")
        reached = min(steps())
        wait_for(lambda: min(steps()) >= reached + 5, 60, "the mission to go on")

        def tele_counters(i: int) -> dict[str, int]:
            t = telemetry.get(topics.telemetry(SWARM, i))
            return t["counters"] if t else {}

        for i in range(N):
            wait_for(
                lambda i=i: (
                    tele_counters(i).get("rx_malformed", 0)
                    == len(bad_rx) + (1 if i == 0 else 0) + 1
                    and tele_counters(i).get("clock_malformed", 0) == len(bad_ticks) + 1
                ),
                30,
                f"agent {i} to count the garbage sent during the run",
            )
            c = tele_counters(i)
            assert c["timeouts_rx"] == 0 and c["timeouts_position"] == 0

        stop = json.dumps({"cmd": "stop", "reason": "test"}).encode()
        # stop is idempotent; it is repeated because once (1 run in ~20 of the whole suite)
        # the relay had not exited 30 s after a single stop.  Should it hang again, exit_code
        # fails the test with the relay's thread stacks.
        for p in [relay, *agents]:
            assert procs.exit_code(p, 60.0, lambda: put(topics.cmd(SWARM, "stop"), stop)) == 0
        for entity in keep:
            entity.undeclare()


def test_waypoint_beyond_the_missions_extent_is_refused_by_the_server(
    procs: Procs, endpoint: str
) -> None:
    """``swarm gs waypoint add`` past 1000 sqrt(A) of the running mission (agent.core.limits):
    the CLI alone cannot know the extent, the mission server refuses it, exit 2 and one line
    naming the field (its index in the list); a waypoint within the bounds is taken."""
    s = "badwp"
    plain = "--insecure-plain-tcp"
    procs.start("router", swarm("router", "--listen", endpoint, plain))
    procs.start(
        "serve", swarm("gs", "serve", "corridor", "--swarm", s, "--connect", endpoint, plain)
    )

    def gs(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            # 10 s: the server's answer under load; only "near" waits it out (nobody acks)
            swarm("gs", *args, "--swarm", s, "--connect", endpoint, plain, "--timeout", "10"),
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip

    wait_for(lambda: gs("waypoint", "list").returncode == 0, 60, "the mission server")
    far = gs("waypoint", "add", "5000", "0")
    lines = far.stderr.strip().splitlines()
    assert far.returncode == 2 and len(lines) == 1, far.stderr
    assert re.search(r"waypoints\[6\]\.center: coordinate 5000 is beyond 1000 sqrt\(A\)", lines[0])
    near = gs("waypoint", "add", "2.9", "4.2")
    # taken (revision 1); nobody is there to acknowledge it: exit 1
    assert near.returncode == 1 and "revision 1 (7 waypoints" in near.stderr, near.stderr
