"""Processes come and go cleanly: an agent started before its router waits for it (one log
line) and then works; Ctrl-C of ``swarm up`` leaves no process behind; a child that crashes
brings the whole run down, reported, with no orphan."""

from __future__ import annotations

import json
import os
import re
import signal
import threading
from pathlib import Path

import zenoh
from harness import (
    PY,
    Procs,
    Ticks,
    alive,
    children_of,
    client,
    cmdline,
    free_udp_ports,
    last_summary,
    log_tails,
    process_states,
    swarm,
    wait_for,
)

from agent.codec.mission import MissionSpec, TimeMode, encode_mission
from agent.codec.wire import decode_message
from agent.core.controller import Method, Mission
from agent.net import topics
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR


def test_agent_waits_for_the_router_then_works(procs: Procs, endpoint: str) -> None:
    s = "late"
    port = free_udp_ports(1)[0]
    zargs = ["--connect", endpoint, "--insecure-plain-tcp"]
    procs.start(
        "vehicles",
        [PY, "-m", "netsim.vehicle.main", "--positions", "[[10.0, 20.0]]", "--ports", str(port),
         "--lockstep", "--swarm", s, *zargs],
    )  # fmt: skip
    agent = procs.start(
        "agent", swarm("agent", "--id", "0", "--swarm", s, "--vehicle", f"udpout:127.0.0.1:{port}",
                       *zargs)
    )  # fmt: skip
    wait_for(lambda: "retrying with backoff" in procs.log("agent"), 30, "the agent's retry line")
    assert agent.poll() is None
    procs.start("router", swarm("router", "--listen", endpoint, "--insecure-plain-tcp"))
    wait_for(lambda: "zenoh: connected" in procs.log("agent"), 30, "the agent to connect")
    assert procs.log("agent").count("retrying") == 1  # one line, not one per attempt

    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    mission = Mission(sc.trajectory, sc.mission_params(n=1), Method.PROPOSED, 0)
    payload = encode_mission(MissionSpec(mission, s, TimeMode.LOCKSTEP, 1.0, 100.0))
    heard: list[bytes] = []
    lock = threading.Lock()

    def on_tx(sample: zenoh.Sample) -> None:
        with lock:
            heard.append(sample.payload.to_bytes())

    with client(endpoint) as session:
        sub = session.declare_subscriber(topics.tx(s, 0), on_tx)
        queryable = session.declare_queryable(
            topics.mission(s), lambda q: q.reply(topics.mission(s), payload)
        )
        wait_for(lambda: heard, 30, "the agent's first broadcast")
        with lock:
            first = decode_message(heard[0])
        assert first.sender == 0 and first.step == -1
        # its position is its vehicle's (north 10 m, east 20 m at 100 m per unit)
        assert first.position == (0.2, 0.1)
        session.put(topics.cmd(s, "stop"), json.dumps({"cmd": "stop"}).encode())
        assert agent.wait(timeout=30) == 0
        sub.undeclare()
        queryable.undeclare()


def _up_long(procs: Procs, endpoint: str, s: str, tmp_path: Path):
    """``swarm up`` on a mission long enough to interrupt, all N agents alive."""
    up = procs.start(
        "up",
        swarm("up", "corridor", "-n", "10", "--realtime", "--period-s", "0.5", "--no-fault",
              "--swarm", s, "--endpoint", endpoint, "--insecure-plain-tcp",
              "--log-dir", str(tmp_path / "logs")),
    )  # fmt: skip
    alive_keys: set[str] = set()

    def on_alive(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            alive_keys.add(str(sample.key_expr))

    session_cm = client(endpoint)
    session = session_cm.__enter__()
    sub = session.liveliness().declare_subscriber(topics.alive_any(s), on_alive, history=True)
    wanted = {topics.alive(s, "agent", i) for i in range(10)} | {topics.alive(s, "netsim", 0)}
    wait_for(lambda: wanted <= alive_keys, 90, "every agent and the relay alive")
    sub.undeclare()
    session_cm.__exit__(None, None, None)
    kids = children_of(up.pid)
    assert len(kids) == 10 + 3  # router, vehicles, netsim, agents
    return up, kids


def test_ctrl_c_of_swarm_up_leaves_no_orphan(procs: Procs, endpoint: str, tmp_path: Path) -> None:
    up, kids = _up_long(procs, endpoint, "ctrlc", tmp_path)
    os.kill(up.pid, signal.SIGINT)  # what Ctrl-C sends to the foreground process (group)
    assert up.wait(timeout=30) == 130
    assert [k for k in kids if alive(k)] == []
    assert "interrupted" in procs.log("up")


def test_a_child_that_keeps_crashing_brings_the_run_down(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """The vehicle emulator is restarted when it dies (tests/e2e/test_loss.py), at
    most MAX_RESTARTS = 5 times: killed a sixth time, it ends the run, and no child is left."""
    up, kids = _up_long(procs, endpoint, "crash", tmp_path)

    def vehicles() -> list[int]:
        return [k for k in children_of(up.pid) if "netsim.vehicle.main" in cmdline(k)]

    for restart in range(1, 6):
        (pid,) = vehicles()
        os.kill(pid, signal.SIGKILL)
        wait_for(lambda pid=pid: vehicles() not in ([], [pid]), 60, f"restart {restart}")
        # swarm up logs the restart once the new child is started: it may be seen first
        wait_for(lambda r=restart: f"restarted (restart {r})" in procs.log("up"), 30,
                 f"restart {restart} logged")  # fmt: skip
    kids = children_of(up.pid)
    os.kill(vehicles()[0], signal.SIGKILL)
    assert up.wait(timeout=30) == 1
    assert [k for k in kids if alive(k)] == []
    assert "up: vehicles exited with code -9" in procs.log("up")
    assert "restart 6" not in procs.log("up")


def test_a_killed_relay_is_restarted_and_the_lockstep_resumes_where_it_was(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """SIGKILL of the relay (and its clock) at step 20 of a lockstep run: swarm up starts it
    again; the new relay takes the mission, resumes at the step the agents' repeated
    broadcasts name, with the vehicles' repeated truth; the mission succeeds with every robot
    and every step (no step skipped, none twice)."""
    s = "relay9"
    report = tmp_path / "report.json"
    up = procs.start(
        "up",
        swarm("up", "corridor", "-n", "6", "--no-fault", "--eta", "0.05", "--swarm", s,
              "--endpoint", endpoint, "--insecure-plain-tcp", "--json", "--report", str(report),
              "--log-dir", str(tmp_path / "logs")),
    )  # fmt: skip
    with client(endpoint) as session:
        ticks = Ticks(session, s)
        wait_for(lambda: any(t >= 20 for t in ticks.seen()), 180, "step 20", 0.05)
        relay = next(k for k in children_of(up.pid) if "netsim.radio.relay" in cmdline(k))
        os.kill(relay, signal.SIGKILL)
        assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
        ticks.close()
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == 6 and "lost" not in summary
    r = json.loads(report.read_text())
    resumed = re.search(r"resuming the lockstep at step (\d+)", procs.log("logs/netsim"))
    assert resumed is not None and int(resumed[1]) >= 20
    seen = sorted(set(ticks.seen()))
    assert seen == list(range(seen[0], seen[-1] + 1))  # every step ticked: none skipped
    assert r["rows"] == summary["steps"] + 1  # and the monitor a row for each, 0 to the end
    assert r["restarted"] == {"netsim": 1}


def test_sigkill_of_swarm_up_takes_every_child_down(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """SIGKILL leaves ``swarm up`` no cleanup: each child asked the kernel itself, first thing
    in its main, for SIGTERM when its supervisor dies, and ends itself if its shutdown takes
    longer than the grace (agent.runtime.process.supervised)."""
    up, kids = _up_long(procs, endpoint, "kill9", tmp_path)
    os.kill(up.pid, signal.SIGKILL)
    assert up.wait(timeout=30) == -signal.SIGKILL

    def left() -> list[int]:
        return [k for k in kids if alive(k)]

    def where() -> str:
        return f"{process_states(left())}\nlogs:\n{log_tails(tmp_path / 'logs')}"

    wait_for(lambda: not left(), 60, "every child of swarm up to exit", on_timeout=where)


def test_two_launches_at_once_bind_their_own_ports(procs: Procs, tmp_path: Path) -> None:
    """No --endpoint: each router binds port 0 and reports the port, each vehicle emulator
    binds ephemeral ports and reports them; two swarms started together both finish."""
    ups = {}
    for name in ("left", "right"):
        ups[name] = procs.start(
            name,
            swarm("up", "corridor", "-n", "4", "--no-fault", "--swarm", name, "--json",
                  "--insecure-plain-tcp", "--log-dir", str(tmp_path / name)),
        )  # fmt: skip
    for name, up in ups.items():
        assert procs.exit_code(up, 600) == 0, procs.log(name)[-3000:]
        assert last_summary(procs.log(name))["success"]
    routers = [json.loads((tmp_path / n / "router-ready.json").read_text()) for n in ups]
    vehicles = [json.loads((tmp_path / n / "vehicles-ready.json").read_text()) for n in ups]
    assert routers[0]["listen"] != routers[1]["listen"]
    assert not set(vehicles[0]["ports"]) & set(vehicles[1]["ports"])
    for name, doc in zip(ups, routers, strict=True):  # what it reported is what all used
        assert f"router {doc['listen'][0]}," in procs.log(name)
