"""Authentication and access control with real processes (docs/security.md): a router with
mutual TLS and the generated access control, clients holding keystore identities (or none,
or foreign ones), and ``swarm up`` under attack by a compromised robot.

Absence without a timed wait: a client's samples reach a subscriber in the order it sent
them (one link, one priority), so once an allowed *sentinel* sent last has arrived, every
forbidden message sent before it would have arrived too."""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import zenoh
from harness import (
    ROOT,
    Procs,
    children_of,
    client,
    cmdline,
    free_tcp_port,
    last_summary,
    simulate_corridor,
    swarm,
    wait_for,
)

from agent.codec.wire import Tick, decode_message, decode_tick, encode_message, encode_tick
from agent.core.messages import RobotMessage
from agent.core.plan import Plan, append
from agent.core.plausibility import reach
from agent.net import topics
from agent.net.access import access_control, roles
from agent.net.zenoh_config import TlsFiles, ZenohOptions, open_session
from groundstation.keys import Keystore, create_keystore
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.simulator import SimConfig, run

S = "sec"
ROBOTS = 5


def identity(store: Keystore, name: str) -> TlsFiles:
    return TlsFiles(store.ca_certificate, store.certificate(name), store.key(name))


@pytest.fixture
def keystore(tmp_path: Path) -> Keystore:
    return create_keystore(tmp_path / "keys", ROBOTS)


@pytest.fixture
def router(procs: Procs, keystore: Keystore, tmp_path: Path) -> Iterator[tuple[str, Procs]]:
    """``swarm router`` with TLS and swarm S's access control; yields its endpoint."""
    acl = tmp_path / "acl.json"
    acl.write_text(json.dumps(access_control(roles(S, range(ROBOTS)))))
    port = free_tcp_port()
    me = identity(keystore, "router")
    p = procs.start(
        "router",
        swarm("router", "--listen", f"tls/127.0.0.1:{port}", "--tls-ca", str(me.ca),
              "--tls-certificate", str(me.certificate), "--tls-key", str(me.key),
              "--access-control", str(acl)),
    )  # fmt: skip
    wait_for(lambda: "router: ready" in procs.log("router"), 30, "the router")
    yield f"tls/127.0.0.1:{port}", procs
    assert p.poll() is None, procs.log("router")  # it survived whatever the test did


def _open(endpoint: str, config_items: dict[str, object]) -> zenoh.Session:
    """A raw Zenoh client (not through our checks: attackers do not use them)."""
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    for key, value in config_items.items():
        config.insert_json5(key, json.dumps(value))
    return zenoh.open(config)


def test_no_certificate_or_another_authority_cannot_connect(
    router: tuple[str, Procs], keystore: Keystore, tmp_path: Path
) -> None:
    endpoint, _ = router
    ca = str(keystore.ca_certificate)
    with pytest.raises(zenoh.ZError):  # trusts our router, but has no certificate to show
        _open(endpoint, {"transport/link/tls/root_ca_certificate": ca})
    with pytest.raises(zenoh.ZError):  # plain TCP to the TLS port
        _open(endpoint.replace("tls/", "tcp/"), {})
    other = create_keystore(tmp_path / "other", ROBOTS)  # a robot3 of somebody else's CA
    for trusted in (other.ca_certificate, keystore.ca_certificate):
        with pytest.raises(zenoh.ZError):
            _open(endpoint, {
                "transport/link/tls/root_ca_certificate": str(trusted),
                "transport/link/tls/enable_mtls": True,
                "transport/link/tls/connect_certificate": str(other.certificate("robot3")),
                "transport/link/tls/connect_private_key": str(other.key("robot3")),
            })  # fmt: skip
    with client(endpoint, identity(keystore, "robot3")):  # the genuine one does
        pass


class Seen:
    """Keys of the samples a subscriber got, in order."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.keys.append(str(sample.key_expr))

    def has(self, key: str) -> bool:
        with self.lock:
            return key in self.keys


def test_robot3_cannot_speak_for_others_command_or_load_a_mission(
    router: tuple[str, Procs], keystore: Keystore
) -> None:
    endpoint, _ = router
    asked: list[str] = []
    with (
        client(endpoint, identity(keystore, "ground")) as ground,
        client(endpoint, identity(keystore, "recorder")) as recorder,  # hears everything
        client(endpoint, identity(keystore, "relay")) as relay,
        client(endpoint, identity(keystore, "robot3")) as robot3,
        client(endpoint, identity(keystore, "robot3")) as ear,  # not robot3's local delivery
    ):
        seen, heard, alive = Seen(), Seen(), Seen()
        keep = [
            recorder.declare_subscriber(f"swarm/{S}/**", seen),
            ground.liveliness().declare_subscriber(f"swarm/{S}/alive/**", alive),
            ground.declare_queryable(topics.operator(S), lambda q: asked.append(str(q.key_expr))),
            ear.declare_subscriber(topics.rx(S, 4), heard),  # someone else's radio
            ear.declare_subscriber(f"swarm/{S}/**", heard),  # everything
            ear.declare_subscriber(topics.rx(S, 3), heard),  # its own
        ]
        forged = [topics.tx(S, 4), topics.telemetry(S, 4), topics.status(S, 4),
                  topics.agent_ack(S, 4), topics.cmd(S, "stop"), topics.cmd(S, "abort"),
                  topics.cmd(S, "pause"), topics.mission(S), topics.agent_mission(S, 4),
                  topics.truth(S), topics.clock(S), topics.ground_ack(S), topics.rx(S, 4),
                  topics.relay_stats(S), topics.operator(S)]  # fmt: skip
        for key in forged:
            robot3.put(key, b"forged")
        robot3.put(topics.tx(S, 3), b"sentinel")  # its own key: allowed
        wait_for(lambda: seen.has(topics.tx(S, 3)), 10, "robot 3's own tx")
        assert seen.keys == [topics.tx(S, 3)]

        keep.append(robot3.liveliness().declare_token(topics.alive(S, "agent", 4)))
        keep.append(robot3.liveliness().declare_token(topics.alive(S, "agent", 3)))
        wait_for(lambda: alive.has(topics.alive(S, "agent", 3)), 10, "robot 3's token")
        assert alive.keys == [topics.alive(S, "agent", 3)]

        # loading a mission is a query of the mission server: it never reaches it
        replies = list(robot3.get(topics.operator(S), payload=b'{"op": "abort"}', timeout=2.0))
        assert [r for r in replies if r.ok is not None] == [] and asked == []
        ground.get(topics.operator(S), payload=b"{}", timeout=30.0)  # (this queryable: no reply)
        wait_for(lambda: asked, 30, "the ground station's query")  # the same query from it does
        assert asked == [topics.operator(S)]

        # it hears its own rx only
        relay.put(topics.rx(S, 4), b"not for robot 3")
        relay.put(topics.rx(S, 3), b"for robot 3")
        wait_for(lambda: heard.has(topics.rx(S, 3)), 10, "robot 3's rx")
        assert set(heard.keys) == {topics.rx(S, 3)}  # (once per matching local subscriber)
        for entity in keep:
            entity.undeclare()


def test_garbage_on_the_tls_listener_does_not_crash_the_router(
    router: tuple[str, Procs], keystore: Keystore
) -> None:
    endpoint, procs = router
    port = int(endpoint.rsplit(":", 1)[1])
    rng = random.Random(12)
    idle = socket.create_connection(("127.0.0.1", port))  # opened, never speaks
    try:
        for round_ in range(40):
            with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
                if round_ % 4 == 0:  # a TLS record header announcing a huge ClientHello
                    s.sendall(b"\x16\x03\x01\xff\xff\x01\xff\xff\xff" + rng.randbytes(512))
                elif round_ % 4 == 1:  # a handshake record full of noise
                    s.sendall(b"\x16\x03\x03\x00\x40" + rng.randbytes(64))
                elif round_ % 4 == 2:
                    s.sendall(rng.randbytes(rng.randrange(1, 65536)))
                # round_ % 4 == 3: connect and close at once
        with (
            client(endpoint, identity(keystore, "recorder")) as recorder,
            client(endpoint, identity(keystore, "robot1")) as robot1,
        ):
            seen = Seen()
            sub = recorder.declare_subscriber(topics.tx(S, 1), seen)
            wait_for(
                lambda: robot1.put(topics.tx(S, 1), b"x") or seen.has(topics.tx(S, 1)),
                30,
                "a sample through the router after the garbage",
                poll_s=0.2,
            )
            sub.undeclare()
    finally:
        idle.close()
    assert procs.started[0].poll() is None, procs.log("router")


def _simulated(n: int, max_steps: int, scale_m: float) -> tuple[dict, np.ndarray]:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    config = SimConfig(
        sc.trajectory, sc.mission_params(n=n), seed=sc.seed, fault=None, max_steps=max_steps,
        cvt_tolerance=sc.cvt_tolerance, vehicle_scale_m=scale_m,
    )  # fmt: skip
    result = run(config)
    return result.summary(), np.array(result.positions)


def _forgeries(genuine: RobotMessage, last_step: int, n: int) -> list[RobotMessage]:
    """Robot 3's broadcasts of the steps after ``genuine`` up to ``last_step``, forged on
    its own key: one progress beyond the farthest it could have got (``progress + 1``), and
    one teleported.  Future steps: the relay holds them until their step is forwarded."""
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    bound = reach(sc.mission_params(n=n), sc.trajectory, True)
    assert bound.progress is not None
    forged = []
    for step in range(genuine.step + 2, last_step + 1):
        ahead = step - genuine.step
        if step % 2:
            x, y = genuine.position
            forged.append(replace(genuine, step=step, position=(x + 40.0, y - 40.0)))
        else:
            progress = genuine.progress + ahead * bound.progress + 1.0
            forged.append(replace(genuine, step=step, progress=progress))
    return forged


def test_a_compromised_robot_cannot_disturb_a_secure_swarm_up(
    procs: Procs, keystore: Keystore, tmp_path: Path
) -> None:
    """``swarm up`` (secure by default) with the test's keystore; once step 3 is ticked, a
    client holding robot 3's identity forges every command, a mission, other robots' and
    services' keys, a clock jump and an operator abort: refused at the router.  On its own
    key it broadcasts progress + 1 and a teleported position for the coming steps, which
    its neighbours drop and count; a faulty clock (the relay's identity) ticks step + 1000,
    which every agent refuses and counts.  The run ends exactly as the simulator's
    (positions bit for bit)."""
    n, steps, scale_m = 4, 12, 211.5
    port = free_tcp_port()
    endpoint = f"tls/127.0.0.1:{port}"
    out = tmp_path / "positions.npy"
    report_path = tmp_path / "report.json"
    up = procs.start(
        "up",
        swarm("up", "corridor", "-n", str(n), "--no-fault", "--max-steps", str(steps),
              "--scale-m", repr(scale_m), "--swarm", S, "--keystore", str(keystore.root),
              "--endpoint", endpoint, "--json", "--positions-out", str(out),
              "--log-dir", str(tmp_path / "logs"), "--report", str(report_path)),
    )  # fmt: skip
    ticks: list[int] = []
    held = False  # the relay SIGSTOPped (below)
    robot3: list[RobotMessage] = []  # its genuine broadcasts, as the recorder hears them
    options = ZenohOptions("client", (endpoint,), tls=identity(keystore, "robot3"))
    attacker = open_session(options, lambda _t: None, give_up_s=60.0)
    ear = open_session(replace(options, tls=identity(keystore, "recorder")), lambda _t: None)
    clock = open_session(replace(options, tls=identity(keystore, "relay")), lambda _t: None)
    relay = 0
    try:
        from agent.codec.wire import decode_tick

        def relays() -> list[int]:
            return [k for k in children_of(up.pid) if "netsim.radio.relay" in cmdline(k)]

        wait_for(lambda: len(relays()) == 1, 120, "the relay")
        (relay,) = relays()

        def on_tick(sample: zenoh.Sample) -> None:
            # the relay (and its clock) held at tick 3, from the tick's own callback, while
            # the attack goes out: the 12-step run must not go past the forged steps before
            # they land, whatever the machine's load (lockstep: nothing else changes).  Held
            # after a poll of the ticks instead, a loaded run had passed them (none dropped)
            nonlocal held
            ticks.append(decode_tick(sample.payload.to_bytes()).step)
            if ticks[-1] >= 3 and not held:
                os.kill(relay, signal.SIGSTOP)
                held = True

        sub = attacker.declare_subscriber(topics.clock(S), on_tick)
        heard = ear.declare_subscriber(
            topics.tx(S, 3), lambda s: robot3.append(decode_message(s.payload.to_bytes()))
        )
        wait_for(lambda: held, 120, "step 3 of the mission", poll_s=0.05)
        wait_for(lambda: any(m.step >= 2 for m in robot3), 60, "robot 3's broadcast of step 2")
        for forged in _forgeries(max(robot3, key=lambda m: m.step), steps - 2, n):
            attacker.put(topics.tx(S, 3), encode_message(forged))
        clock.put(topics.clock(S), encode_tick(Tick(max(ticks) + 1000)))
        heard.undeclare()
        stop = topics.encode_command(topics.Command("stop", "forged"))
        for name in ("abort", "pause", "stop"):
            attacker.put(topics.cmd(S, name), stop.replace(b'"stop"', f'"{name}"'.encode()))
        attacker.put(topics.clock(S), encode_tick(Tick(max(ticks) + 1000)))
        attacker.put(topics.ground_ack(S), topics.encode_ack(topics.Ack(10**6, (0, 1, 2))))
        attacker.put(topics.mission(S), b"forged mission")
        attacker.put(topics.agent_mission(S, 1), b"forged waypoints")
        attacker.put(topics.tx(S, 2), b"forged tx")
        attacker.put(topics.truth(S), b"forged truth")
        list(attacker.get(topics.operator(S), payload=b'{"op": "abort"}', timeout=1.0))
        sub.undeclare()
    finally:
        attacker.close()
        ear.close()
        clock.close()
        if held:
            os.kill(relay, signal.SIGCONT)
    code = procs.exit_code(up, 240)
    summary = last_summary(procs.log("up"))
    expected, positions = _simulated(n, steps, scale_m)
    assert summary == expected  # (12 steps: short of the final CVT, in both)
    assert code == (0 if expected["success"] else 1), procs.log("up")
    assert np.array_equal(np.load(out), positions, equal_nan=True)
    assert "TLS + access control" in procs.log("up")
    report = json.loads(report_path.read_text())
    counters = report["agent_counters"]
    assert sum(c["rx_implausible"] for c in counters.values()) > 0  # its neighbours dropped them
    assert all(c["clock_jump"] == 1 for c in counters.values())
    assert report["relay"]["implausible_tx"] > 0  # and none stood for robot 3's own


def test_swarm_up_refuses_plain_tcp_unless_told(tmp_path: Path) -> None:
    done = subprocess.run(
        swarm("up", "corridor", "-n", "2", "--endpoint", "tcp/127.0.0.1:1"),
        capture_output=True, text=True, cwd=ROOT, timeout=120,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    assert done.returncode == 2
    assert "--insecure-plain-tcp" in done.stderr and len(done.stderr.strip().splitlines()) == 1


def _gs_argv(keystore: Keystore, endpoint: str, *args: str) -> list[str]:
    me = identity(keystore, "ground")
    return swarm("gs", *args, "--swarm", S, "--connect", endpoint, "--tls-ca", str(me.ca),
                 "--tls-certificate", str(me.certificate), "--tls-key", str(me.key))  # fmt: skip


def _gs(keystore: Keystore, endpoint: str, *args: str) -> subprocess.CompletedProcess:
    argv = _gs_argv(keystore, endpoint, *args)
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_forged_revisions_and_replayed_commands_change_nothing_in_a_secure_swarm(
    procs: Procs, keystore: Keystore, tmp_path: Path
) -> None:
    """Realtime ``swarm up`` (secure), started paused.  Robot 3's identity floods a waypoint
    revision numbered 2^32 - 1 on otherwise genuine broadcasts: its neighbours refuse it
    (no seal of the mission server, ``plan_unsealed``), and the server's next revision,
    teleoperated to one robot, floods and is acknowledged by every robot.  The genuine
    ``pause``, recorded off the network, replayed after the ``resume`` with the ground
    station's identity is dropped by every agent (``cmd_stale``), with robot 3's refused at
    the router; the mission, not paused, flies to its end."""
    n = 5
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    report_path, logs = tmp_path / "report.json", tmp_path / "logs"
    up = procs.start(
        "up",
        swarm("up", "corridor", "-n", str(n), "--no-fault", "--wait-start", "--realtime",
              "--period-s", "0.2", "--swarm", S, "--keystore", str(keystore.root),
              "--endpoint", endpoint, "--json", "--log-dir", str(logs),
              "--report", str(report_path)),
    )  # fmt: skip
    options = ZenohOptions("client", (endpoint,), tls=identity(keystore, "robot3"))
    attacker = open_session(options, lambda _t: None, give_up_s=60.0)
    ear = open_session(replace(options, tls=identity(keystore, "recorder")), lambda _t: None)
    ground = open_session(replace(options, tls=identity(keystore, "ground")), lambda _t: None)
    recorded: dict[str, bytes] = {}  # what robot 3 may hear: every command
    robot3: list[RobotMessage] = []
    try:
        keep = [
            attacker.declare_subscriber(
                topics.cmd_all(S),
                lambda s: recorded.setdefault(str(s.key_expr), s.payload.to_bytes()),
            ),
            ear.declare_subscriber(
                topics.tx(S, 3), lambda s: robot3.append(decode_message(s.payload.to_bytes()))
            ),
        ]
        wait_for(lambda: _gs(keystore, endpoint, "waypoint", "list", "--timeout", "2")
                 .returncode == 0, 90, "the mission server", poll_s=0.2)  # fmt: skip
        wait_for(lambda: json.loads(_gs(keystore, endpoint, "status", "--once", "--json")
                                    .stdout)["alive"] == n, 90, f"{n} agents")  # fmt: skip
        assert _gs(keystore, endpoint, "pause").returncode == 0  # held: starts paused
        started = _gs(keystore, endpoint, "start")
        assert f"acknowledged by {n}/{n}" in started.stdout, started.stdout + started.stderr
        wait_for(lambda: topics.cmd(S, "pause") in recorded, 30, "the genuine pause")
        wait_for(lambda: any(m.step >= 2 for m in robot3), 60, "robot 3's broadcasts")

        sc = load_scenario(SCENARIO_DIR / "corridor.toml")
        traj = sc.trajectory
        forged = append(Plan(2**32 - 2, traj), traj.waypoints[-1])  # revision 2^32 - 1
        for _ in range(5):  # its own broadcasts, as they were, with the revision along
            attacker.put(topics.tx(S, 3), encode_message(robot3[-1], forged))
        added = _gs(keystore, endpoint, "waypoint", "add", "2.9", "4.2", "--teleop", "1")
        assert added.returncode == 0, added.stdout + added.stderr
        assert f"flooding): acknowledged by {n}/{n}" in added.stdout

        resumed = _gs(keystore, endpoint, "resume")
        assert f"acknowledged by {n}/{n}" in resumed.stdout, resumed.stdout + resumed.stderr
        pause = recorded[topics.cmd(S, "pause")]
        assert topics.decode_command(topics.cmd(S, "pause"), pause).id is not None
        attacker.put(topics.cmd(S, "pause"), pause)  # refused at the router
        ground.put(topics.cmd(S, "pause"), pause)  # taken to every agent: stale there
        for entity in keep:
            entity.undeclare()
    finally:
        for session in (attacker, ear, ground):
            session.close()
    code = procs.exit_code(up, 240)
    summary = last_summary(procs.log("up"))
    assert code == 0 and summary["success"], procs.log("up")  # not paused again
    report = json.loads(report_path.read_text())
    statuses = [report["agent_status"][str(i)]["counters"] for i in range(n)]
    assert sum(c["plan_unsealed"] for c in statuses) > 0  # robot 3's neighbours refused it
    assert all(c["cmd_stale"] == 1 for c in statuses)  # the replayed pause, by everyone
    for i in range(n):
        log = (logs / f"agent-{i}.log").read_text()
        assert "waypoints: revision 1 (" in log and "revision 4294967295" not in log


def _up_held(
    procs: Procs, name: str, keystore: Keystore, tmp_path: Path, *more: str
) -> tuple[subprocess.Popen[bytes], str, zenoh.Session]:
    """A secure lockstep ``swarm up corridor -n 4 --wait-start`` with the test's keystore, once
    every agent is alive (its mission server answers before the agents start): the process,
    its router endpoint and a session with the recorder's identity (the caller closes it)."""
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    up = procs.start(
        name,
        swarm("up", "corridor", "-n", "4", "--no-fault", "--wait-start", "--swarm", S,
              "--keystore", str(keystore.root), "--endpoint", endpoint, "--json",
              "--log-dir", str(tmp_path / name), *more),
    )  # fmt: skip
    options = ZenohOptions("client", (endpoint,), tls=identity(keystore, "recorder"))
    ear = open_session(options, lambda _t: None, give_up_s=90.0)
    alive = Seen()
    watch = ear.liveliness().declare_subscriber(topics.alive_all(S, "agent"), alive, history=True)
    wait_for(lambda: len(set(alive.keys)) == 4, 90, "4 agents")
    watch.undeclare()
    return up, endpoint, ear


def test_a_recorded_abort_and_stop_replayed_in_a_later_run_are_dropped(
    procs: Procs, keystore: Keystore, tmp_path: Path
) -> None:
    """Run 1 (secure lockstep ``swarm up``, started paused so that it is still flying): the
    operator's genuine ``abort``; the recorder's identity (the ground station's may publish
    commands but not hear them) records the raw samples of ``cmd/abort`` and of the
    ``cmd/stop`` that ends the run.  Run 2, same keystore: once every agent has taken the
    start and the relay ticks, the ground station's identity replays both, as recorded.
    They name run 1's mission: every agent drops both (``cmd_stale`` 2), the relay the stop
    (its log), and run 2 ends as the simulator's (summary and positions bit for bit)."""
    n, scale_m = 4, 211.5
    recorded: dict[str, tuple[bytes, bytes | None]] = {}

    def record(sample: zenoh.Sample) -> None:
        extra = None if sample.attachment is None else sample.attachment.to_bytes()
        recorded.setdefault(str(sample.key_expr), (sample.payload.to_bytes(), extra))

    up1, endpoint, ear = _up_held(procs, "up1", keystore, tmp_path)
    try:
        sub = ear.declare_subscriber(topics.cmd_all(S), record)
        assert _gs(keystore, endpoint, "pause").returncode == 0  # held: starts paused
        started = _gs(keystore, endpoint, "start")
        assert f"acknowledged by {n}/{n}" in started.stdout, started.stdout + started.stderr
        aborted = _gs(keystore, endpoint, "abort")
        assert f"acknowledged by {n}/{n}" in aborted.stdout, aborted.stdout + aborted.stderr
        wait_for(lambda: topics.cmd(S, "stop") in recorded, 60, "run 1's stop")
        sub.undeclare()
    finally:
        ear.close()
    assert procs.exit_code(up1, 120) == 1  # aborted
    assert last_summary(procs.log("up1"))["failure"] == (
        "aborted by the operator"
    )
    abort, stop = (recorded[topics.cmd(S, name)] for name in ("abort", "stop"))
    run1 = topics.decode_command(topics.cmd(S, "abort"), abort[0])
    assert run1.id is not None and run1.mission
    assert topics.decode_command(topics.cmd(S, "stop"), stop[0]).mission == run1.mission

    out, report_path = tmp_path / "positions.npy", tmp_path / "report.json"
    more = ("--scale-m", repr(scale_m), "--positions-out", str(out), "--report", str(report_path))
    up2, endpoint, ear = _up_held(procs, "up2", keystore, tmp_path, *more)
    ground = open_session(ZenohOptions("client", (endpoint,), tls=identity(keystore, "ground")),
                          lambda _t: None)  # fmt: skip
    took: set[int] = set()

    def on_ack(sample: zenoh.Sample) -> None:
        ack = topics.decode_agent_ack(str(sample.key_expr), sample.payload.to_bytes())
        if ack.cmd == "start":  # it has its mission, and the mission is under way
            took.add(ack.robot)

    ticks: list[int] = []
    try:
        acks = ear.declare_subscriber(topics.agent_ack_all(S), on_ack)
        clock = ear.declare_subscriber(
            topics.clock(S), lambda s: ticks.append(decode_tick(s.payload.to_bytes()).step)
        )
        starting = procs.start("start", _gs_argv(keystore, endpoint, "start"))
        # every agent has the mission (it took the start), and so has the relay (it ticks
        # only then): none of them would take a stop as it is before its mission
        wait_for(lambda: len(took) == n and ticks, 90, "the start taken, and the first tick")
        replayed_at = max(ticks)  # the step it was under way at (for a failure)
        for key, (payload, attachment) in ((topics.cmd(S, "abort"), abort),
                                           (topics.cmd(S, "stop"), stop)):  # fmt: skip
            ground.put(key, payload, attachment=attachment,
                       congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
        assert procs.exit_code(starting, 120) == 0, procs.log("start")
        acks.undeclare()
        clock.undeclare()
    finally:
        ear.close()
        ground.close()
    code = procs.exit_code(up2, 240)
    summary = last_summary(procs.log("up2"))
    sim = simulate_corridor(n, False, scale_m)
    assert summary == sim.summary()
    assert code == 0, procs.log("up2")
    assert np.array_equal(np.load(out), np.array(sim.positions), equal_nan=True)
    report = json.loads(report_path.read_text())
    stale = [c["cmd_stale"] for c in report["agent_counters"].values()]
    assert stale == [2] * n, f"replayed at step {replayed_at}"
    # the relay's (its last counters may miss the report: up takes its periodic ones)
    relay_log = (tmp_path / "up2" / "netsim.log").read_text()
    assert relay_log.count("dropped a stop of another") == 1, relay_log
