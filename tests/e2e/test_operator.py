"""The operator's CLI against a running ``swarm up`` (real processes on loopback, lockstep):
bad input, acknowledged commands, a teleoperated waypoint that floods hop by hop through the
range-gated relay and is then flown through, a killed agent shown as not alive, a stopped one
as not acknowledging, and abort."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
from pathlib import Path

import numpy as np
from harness import (
    CORRIDOR,
    Procs,
    children_of,
    client,
    cmdline,
    free_udp_ports,
    gs,
    last_summary,
    swarm,
    wait_for,
)

from agent.codec.mission import decode_mission
from agent.net import topics
from groundstation.launch.up import DEFAULT_RANGE_M
from netsim.sim.metrics import hop_counts


def _up(
    procs: Procs, tmp_path: Path, s: str, endpoint: str, n: int, *args: str
) -> subprocess.Popen:
    return procs.start(
        "up",
        swarm("up", str(CORRIDOR), "-n", str(n), "--no-fault", "--wait-start", "--json",
              "--swarm", s, "--endpoint", endpoint, "--insecure-plain-tcp",
              "--log-dir", str(tmp_path / "logs"),
              "--positions-out", str(tmp_path / "positions.npy"), *args),
    )  # fmt: skip


def _served(s: str, endpoint: str, n: int) -> str:
    """The waypoint listing, once the server answers and all n agents are up."""

    def ready() -> str | None:
        done = gs(s, endpoint, "waypoint", "list", "--timeout", "2")
        return done.stdout if done.returncode == 0 else None

    listing = wait_for(ready, 90, "the mission server to answer", poll_s=0.2)
    wait_for(lambda: _status(s, endpoint)["alive"] == n, 90, f"{n} agents", poll_s=0.2)
    return listing


def _bad(done: subprocess.CompletedProcess, match: str) -> None:
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(match, lines[0]), done.stderr
    assert "Traceback" not in done.stderr


def _status(s: str, endpoint: str) -> dict:
    done = gs(s, endpoint, "status", "--once", "--json")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _stepped(table: dict) -> dict | None:
    """The status table once every robot has stepped (and reported) at least once."""
    return table if all(r["v"] is not None for r in table["per_robot"]) else None


def _agent_pid(up: subprocess.Popen, robot: int) -> int:
    for pid in children_of(up.pid):
        argv = cmdline(pid)
        if "agent.main" in argv and argv[argv.index("--id") + 1] == str(robot):
            return pid
    raise AssertionError(f"no agent {robot} under swarm up")


def _inside_added_waypoint(positions: np.ndarray) -> bool:
    """Every robot inside the added waypoint's region: W5's ellipse (semi-axes 0.65 along
    its body x, turned 90 deg, and 0.49) centred on (2.9, 4.2), where W5 is 1.1 or more away."""
    x, y = positions[:, 0] - 2.9, positions[:, 1] - 4.2
    return bool(np.all((x / 0.49) ** 2 + (y / 0.65) ** 2 <= 1.0))


def _hops(positions_m: list[list[float]]) -> list[list[int]]:
    """Hop counts between robots within swarm up's r of each other."""
    return hop_counts(np.array(positions_m), DEFAULT_RANGE_M).tolist()


def test_operator_drives_a_running_swarm(procs: Procs, tmp_path: Path, endpoint: str) -> None:
    s, n = "ops1", 10
    # a relay step deadline longer than any stop below: the SIGSTOPped robot misses no step
    # however long the operator's call takes on a loaded machine
    up = _up(procs, tmp_path, s, endpoint, n, "--step-timeout-s", "60")
    listing = _served(s, endpoint, n)
    assert "held until start" in listing and len(listing.splitlines()) == 1 + 6

    # bad input: one line, exit 2, nothing sent
    bad_file = tmp_path / "bad.toml"
    bad_file.write_text(CORRIDOR.read_text().replace("a = 0.65, b = 0.49", "a = -1, b = 0.49"))
    _bad(gs(s, endpoint, "mission", "load", str(bad_file)), r"waypoint\[0\]\.shape\.a")
    _bad(gs(s, endpoint, "mission", "load", str(tmp_path / "nope.toml")), "no such scenario")
    _bad(gs(s, endpoint, "waypoint", "add", "1", "nan"), "must be finite")
    _bad(gs(s, endpoint, "waypoint", "add", "1", "2", "--to", "99"), r"robot ids in 0\.\.9")
    _bad(gs(s, endpoint, "waypoint", "clear-after", "-1"), "waypoint -1 does not exist")
    nobody = gs("elsewhere", endpoint, "pause", "--timeout", "1")
    assert nobody.returncode == 1 and "no mission server for swarm 'elsewhere'" in nobody.stderr

    # paused before the start: every robot starts with the region held on waypoint 0
    held = gs(s, endpoint, "pause")
    assert held.returncode == 0 and "held; the mission starts paused" in held.stdout
    started = gs(s, endpoint, "start")
    assert started.returncode == 0, started.stdout + started.stderr
    assert f"acknowledged by {n}/{n} live agents" in started.stdout
    table = wait_for(lambda: _stepped(_status(s, endpoint)), 60, "telemetry from every robot")
    assert table["state"] == "paused" and table["alive"] == n and table["revision"] == 0
    assert table["not_acknowledged"] == []
    assert {r["phase"] for r in table["per_robot"]} == {"paused"}
    assert all(r["v"] == 0.0 for r in table["per_robot"])
    _bad(gs(s, endpoint, "waypoint", "clear-after", "0"), "cannot remove waypoint 1")

    # a mission file on a running swarm: only the waypoints after the current one may change
    moved_w1 = tmp_path / "moved_w1.toml"
    moved_w1.write_text(CORRIDOR.read_text().replace("center = [1.4, 0.0]", "center = [1.5, 0.0]"))
    _bad(gs(s, endpoint, "mission", "load", str(moved_w1)), "waypoint 1 differs")
    moved_w5 = tmp_path / "moved_w5.toml"
    moved_w5.write_text(CORRIDOR.read_text().replace("center = [2.9, 3.0]", "center = [2.9, 3.1]"))
    loaded = gs(s, endpoint, "mission", "load", str(moved_w5))
    assert loaded.returncode == 0, loaded.stdout + loaded.stderr
    assert f"revision 1 (6 waypoints, sent to every robot): acknowledged by {n}/{n}" in (
        loaded.stdout
    )

    # teleoperated: the new waypoint goes to the robot farthest (in hops) from the others
    hops = _hops(json.loads((tmp_path / "logs" / "positions.json").read_text()))
    target = int(np.argmax([max(h) for h in hops]))
    assert min(min(h) for h in hops) >= 0 and max(hops[target]) >= 2  # connected, multi-hop
    added = gs(s, endpoint, "waypoint", "add", "2.9", "4.2", "--to", str(target))
    assert added.returncode == 0, added.stdout + added.stderr
    assert f"sent to robots [{target}], flooding): acknowledged by {n}/{n}" in added.stdout
    heard_from: dict[int, int] = {}
    for i in range(n):
        log = (tmp_path / "logs" / f"agent-{i}.log").read_text()
        how = re.search(r"waypoints: revision 2 \((teleop|heard from (\d+))\), 7 waypoints", log)
        assert how, log
        assert (how.group(1) == "teleop") == (i == target)
        if i != target:
            heard_from[i] = int(how.group(2))
    far = [i for i in heard_from if hops[target][i] >= 2]
    assert far and all(heard_from[i] != target for i in far)  # relayed by another robot
    listing = gs(s, endpoint, "waypoint", "list").stdout
    assert listing.startswith("revision 2, paused") and "  6  x    2.9000  y    4.2000" in listing
    assert "  5  x    2.9000  y    3.1000" in listing

    # a robot that does not answer (stopped) is named, exit 1; it acknowledges once resumed
    quiet = 1 if target != 1 else 2
    pid = _agent_pid(up, quiet)
    late: list[topics.AgentAck] = []
    with client(endpoint) as session:
        key = topics.agent_ack(s, quiet)
        sub = session.declare_subscriber(
            key, lambda sample: late.append(topics.decode_agent_ack(key, sample.payload.to_bytes()))
        )
        os.kill(pid, signal.SIGSTOP)
        try:
            # the stopped robot stays stopped for the whole call: the timeout only has to let
            # the n - 1 live ones answer on a loaded machine (2 s did not, twice); the relay's
            # step deadline (60 s above) outlasts it, so the stopped robot misses no step.
            # Well below Zenoh's 10 s session lease, with the CLI's own start: a robot stopped
            # for longer loses its session, and the CLI then rightly says it "died meanwhile"
            resumed = gs(s, endpoint, "resume", "--timeout", "5")
        finally:
            os.kill(pid, signal.SIGCONT)
        assert resumed.returncode == 1
        assert f"acknowledged by {n - 1}/{n} live agents; not acknowledged by [{quiet}]" in (
            resumed.stdout
        )
        cid = int(re.search(r"resume \(command (\d+)\)", resumed.stdout).group(1))
        wait_for(lambda: any(a.cmd_id == cid and a.ok for a in late), 30, "the late ack")
        sub.undeclare()

    # the mission flies through the added waypoint and ends there
    assert up.wait(timeout=180) == 0, procs.log("up")
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == n
    assert _inside_added_waypoint(np.load(tmp_path / "positions.npy")[-1])


def test_killed_agent_is_not_alive_and_abort_ends_the_mission(
    procs: Procs, tmp_path: Path, endpoint: str
) -> None:
    s, n = "ops2", 4
    # swarm up SIGKILLs one of the four at step 2 (the scripted fault: a known step)
    up = _up(procs, tmp_path, s, endpoint, n, "--kill-at", "2", "--kill-fraction", "0.25")
    _served(s, endpoint, n)
    assert gs(s, endpoint, "pause").returncode == 0
    assert gs(s, endpoint, "start").returncode == 0
    table = wait_for(
        lambda: (t := _status(s, endpoint))["alive"] == n - 1 and t, 30, "a robot to be gone"
    )
    dead = [r["robot"] for r in table["per_robot"] if not r["alive"]]
    assert len(dead) == 1 and table["not_acknowledged"] == []  # the dead owe nothing
    _bad(gs(s, endpoint, "waypoint", "add", "3", "1", "--to", str(dead[0])), "not alive")
    aborted = gs(s, endpoint, "abort")
    assert aborted.returncode == 0, aborted.stdout + aborted.stderr
    assert "acknowledged by 3/3 live agents" in aborted.stdout
    assert up.wait(timeout=60) == 1
    assert "aborted by the operator" in procs.log("up")
    for i in set(range(n)) - set(dead):
        assert "aborted: holding position" in (tmp_path / "logs" / f"agent-{i}.log").read_text()


def test_teleoperated_waypoint_floods_while_the_swarm_moves(
    procs: Procs, tmp_path: Path, endpoint: str
) -> None:
    """Realtime (T = 0.2 s, so the mission lasts long enough for an operator): the next
    waypoint is given to one robot while the region is moving; every robot has it before the
    swarm reaches the old last waypoint, and the swarm flies through it."""
    s, n = "ops3", 10
    up = _up(procs, tmp_path, s, endpoint, n, "--realtime", "--period-s", "0.2", "--eta", "0.15")
    _served(s, endpoint, n)
    assert gs(s, endpoint, "start").returncode == 0
    added = gs(s, endpoint, "waypoint", "add", "2.9", "4.2", "--teleop", "1")
    assert added.returncode == 0, added.stdout + added.stderr
    assert f"sent to robots [0], flooding): acknowledged by {n}/{n}" in added.stdout
    old_final = 5.0
    for i in range(n):
        log = (tmp_path / "logs" / f"agent-{i}.log").read_text()
        how = re.search(r"waypoints: revision 1 \((teleop|heard from \d+)\).* progress (\S+)", log)
        assert how, log
        assert (how.group(1) == "teleop") == (i == 0)
        assert float(how.group(2)) < old_final - 1.0  # well before it is needed
    # the run ends at the CVT over the added waypoint's region (what realtime stepping under
    # CPU load does to connectivity is bench/bench_realtime.py's business; the lockstep test
    # above asserts the whole mission's success)
    assert up.wait(timeout=180) in (0, 1), procs.log("up")
    summary = last_summary(procs.log("up"))
    assert summary["robots_end"] == n and "no CVT" not in summary.get("failure", ""), summary
    assert _inside_added_waypoint(np.load(tmp_path / "positions.npy")[-1])


def test_serve_alone_takes_a_mission_and_a_late_agent_takes_the_standing_orders(
    procs: Procs, tmp_path: Path, endpoint: str
) -> None:
    """``swarm gs serve`` without ``swarm up`` (a field deployment): no mission until
    ``mission load``; an agent that joins after ``start`` and ``pause`` gets the mission, its
    revision and the commands in force from the mission queryable, and acknowledges them."""
    s = "ops4"
    procs.start("router", swarm("router", "--listen", endpoint, "--insecure-plain-tcp"))
    procs.start(
        "serve", swarm("gs", "serve", "--swarm", s, "--connect", endpoint, "--insecure-plain-tcp")
    )
    none = wait_for(
        lambda: (d := gs(s, endpoint, "waypoint", "list", "--timeout", "2")).returncode == 2 and d,
        60,
        "the server",
        poll_s=0.2,
    )
    assert "no mission loaded yet" in none.stderr
    loaded = gs(s, endpoint, "mission", "load", "corridor", "-n", "1", "--realtime")
    assert loaded.returncode == 1 and "no live agent to acknowledge it" in loaded.stderr
    added = gs(s, endpoint, "waypoint", "add", "2.9", "4.2", "--scale", "0.5", "--timeout", "1")
    assert added.returncode == 1 and "no live agent" in added.stderr
    for command in ("start", "pause"):
        assert gs(s, endpoint, command, "--timeout", "1").returncode == 1  # nobody there yet
    with client(endpoint) as session:
        replies = list(session.get(topics.mission(s), timeout=5.0))
        for garbage in (b"\xff", b"[]", b'{"op": "fly"}', b'{"op": "waypoint_add"}'):
            answer = list(session.get(topics.operator(s), payload=garbage, timeout=5.0))
            assert json.loads(answer[0].ok.payload.to_bytes())["ok"] is False  # and it goes on
    spec = decode_mission(replies[0].ok.payload.to_bytes())
    assert (spec.n, spec.revision, spec.time_mode.value) == (1, 1, "realtime")
    assert len(spec.mission.trajectory.waypoints) == 7

    port = free_udp_ports(1)[0]
    procs.start(
        "vehicles",
        swarm("vehicles", "--positions", "[[10.0, 20.0]]", "--ports", str(port), "--realtime",
              "--swarm", s, "--connect", endpoint, "--insecure-plain-tcp"),
    )  # fmt: skip
    procs.start(
        "agent",
        swarm("agent", "--id", "0", "--swarm", s, "--vehicle", f"udpout:127.0.0.1:{port}",
              "--connect", endpoint, "--insecure-plain-tcp"),
    )  # fmt: skip
    table = wait_for(
        lambda: (t := _status(s, endpoint))["per_robot"][0]["phase"] == "paused" and t,
        60,
        "the late agent to be paused",
    )
    assert table["not_acknowledged"] == [] and table["per_robot"][0]["revision"] == 1
    listing = gs(s, endpoint, "waypoint", "list").stdout
    assert listing.startswith("revision 1, paused, heading to waypoint 1")
    text = gs(s, endpoint, "status", "--once").stdout.splitlines()
    assert text[0].startswith("swarm ops4: 1/1 alive, paused, revision 1 (7 waypoints)")
    assert text[2].startswith("robot alive           phase  step  wp       v       o     n_i")
    assert text[3].split()[:3] == ["0", "yes", "paused"]
