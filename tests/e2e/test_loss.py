"""A lost robot is a lost robot (issue 11): three agents SIGKILLed from outside a running
``swarm up``, or one vehicle DISARMed by a third party, leave the swarm; the others finish the
mission and the summary names every lost robot and why.  ``--strict`` fails at once naming
every dead robot.  Infrastructure killed mid-mission (router, recorder, vehicle emulator) is
restarted and the mission goes on.  Lockstep, N = 10: outcomes and step counts, never times."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
from pathlib import Path
from typing import Any

import numpy as np
from harness import (
    Procs,
    Ticks,
    children_of,
    client,
    cmdline,
    gs,
    last_summary,
    simulate_corridor,
    swarm,
    wait_for,
)
from mcap.reader import make_reader
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from agent.codec.mission import decode_mission
from agent.net import topics

N = 10
FORCE_MAGIC = 21196  #: param2 of ARM_DISARM that forces a disarm in the air (PX4, ArduPilot)


def _up(procs: Procs, endpoint: str, s: str, tmp_path: Path, *extra: str):
    return procs.start(
        "up",
        swarm("up", "corridor", "-n", str(N), "--no-fault", "--swarm", s, "--endpoint", endpoint,
              "--log-dir", str(tmp_path / "logs"), "--report", str(tmp_path / "report.json"),
              "--json", "--insecure-plain-tcp", *extra),
    )  # fmt: skip


def _at_step(endpoint: str, s: str, step: int) -> int:
    """Wait until the lockstep clock has ticked ``step``; the mission's leader."""
    with client(endpoint) as session:
        ticks = Ticks(session, s)
        wait_for(lambda: any(t >= step for t in ticks.seen()), 180, f"step {step}", 0.05)
        replies = list(session.get(topics.mission(s), timeout=30.0))
        ticks.close()
    payload = next(r.ok.payload.to_bytes() for r in replies if r.ok is not None)
    return decode_mission(payload).mission.leader


def _agents(up_pid: int) -> dict[int, int]:
    """Robot id -> pid of ``swarm up``'s agent processes."""
    out = {}
    for pid in children_of(up_pid):
        argv = cmdline(pid)
        if "agent.main" in argv:
            out[int(argv[argv.index("--id") + 1])] = pid
    return out


def _start_paused(s: str, endpoint: str) -> None:
    """``swarm up --wait-start``: started paused (the robots step, the region waits on
    waypoint 0), so the mission cannot end before what the test does has been seen."""
    wait_for(lambda: gs(s, endpoint, "waypoint", "list").returncode == 0, 180,
             "the mission server")  # fmt: skip
    for op in ("pause", "start"):
        done = gs(s, endpoint, op)
        assert done.returncode == 0, done.stdout + done.stderr


def _victims(leader: int) -> list[int]:
    return [i for i in (2, 5, 7, 8) if i != leader][:3]


def test_three_agents_killed_from_outside_are_lost_and_the_rest_finish(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    up = _up(procs, endpoint, "lost3", tmp_path, "--record", str(tmp_path / "run.mcap"))
    leader = _at_step(endpoint, "lost3", 3)
    agents = _agents(up.pid)
    victims = _victims(leader)
    for i in victims:
        os.kill(agents[i], signal.SIGKILL)
    assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == N - 3
    assert summary["lost"] == {str(i): "agent process ended (killed by signal 9)" for i in victims}
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["crashed"] == [] and sorted(map(int, report["lost"])) == victims
    assert all(report["relay"]["late"].get(str(i), 0) <= 1 for i in victims), report["relay"]
    with (tmp_path / "run.mcap").open("rb") as f:  # the recording names them too
        recorded = [
            json.loads(m.data)
            for _s, _c, m in make_reader(f).iter_messages(topics=["/ground/lost"])
        ]
    assert sorted(x["robot"] for x in recorded) == victims
    assert all(x["reason"] == summary["lost"][str(x["robot"])] for x in recorded)


def test_strict_fails_at_once_naming_every_dead_robot(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    up = _up(procs, endpoint, "strict3", tmp_path, "--strict")
    victims = _victims(_at_step(endpoint, "strict3", 3))
    agents = _agents(up.pid)
    for i in victims:
        os.kill(agents[i], signal.SIGKILL)
    assert procs.exit_code(up, 120) == 1
    log = procs.log("up")
    for i in victims:
        assert f"agent {i} exited with code -9" in log, log[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    assert len(report["crashed"]) == 3 and report["lost"] == {}


def test_a_disarmed_vehicle_is_a_lost_robot_and_the_mission_completes(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    up = _up(procs, endpoint, "disarm", tmp_path, "--wait-start")
    _start_paused("disarm", endpoint)  # the mission went on too fast to see the loss, 1 in 4
    leader = _at_step(endpoint, "disarm", 3)
    victim = _victims(leader)[0]
    argv = cmdline(_agents(up.pid)[victim])
    port = int(argv[argv.index("--vehicle") + 1].rsplit(":", 1)[1])
    # a third party on the vehicle's link (a ground station, a pilot's radio): DISARM, forced
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    try:

        def disarmed() -> bool:
            gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            gcs.mav.command_long_send(
                0, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                0.0, float(FORCE_MAGIC), 0, 0, 0, 0, 0,
            )  # fmt: skip
            return "robot lost" in procs.log(f"logs/agent-{victim}")

        wait_for(disarmed, 120, "the agent to declare its robot lost", 0.5)
    finally:
        gcs.close()
    wait_for(lambda: f"up: robot {victim} lost" in procs.log("up"), 60, "swarm up to see it")
    assert gs("disarm", endpoint, "resume").returncode == 0
    assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == N - 1
    (why,) = summary["lost"].values()
    assert list(summary["lost"]) == [str(victim)]
    assert why.startswith("vehicle released: ") and why.endswith("(exit code 3)"), why
    report = json.loads((tmp_path / "report.json").read_text())
    # no crawl: the relay waited out its step deadline for the lost robot once at most
    assert report["relay"]["late"].get(str(victim), 0) <= 1, report["relay"]["late"]


def _recorder_pid(up_pid: int) -> int | None:
    pids = [p for p in children_of(up_pid) if "groundstation.record.recorder" in cmdline(p)]
    return pids[0] if len(pids) == 1 else None




def test_a_killed_recorder_costs_a_gap_in_the_recording_not_the_mission(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """SIGKILL the recorder mid-mission: the mission completes as without it; a new recorder
    writes ``run.1.mcap``, which marks the gap and carries the rest of the run (its metrics
    rows up to the last step); the dead recorder's file is readable up to its death."""
    from groundstation.record.recorder import recover, wait_ready
    from groundstation.record.report import read_recording, replay

    first, second = tmp_path / "run.mcap", tmp_path / "run.1.mcap"
    up = _up(procs, endpoint, "recgap", tmp_path, "--record", str(first), "--wait-start")
    # started paused: the robots step, the region waits on waypoint 0, so the mission cannot
    # end while the new recorder starts (seconds of imports on a loaded machine)
    _start_paused("recgap", endpoint)
    _at_step(endpoint, "recgap", 5)

    def rows(path: Path) -> list[int]:
        with path.open("rb") as f:
            return [json.loads(m.data)["step"] for _s, _c, m in
                    make_reader(f).iter_messages(topics=["/derived/metrics"])]  # fmt: skip

    def flushed_rows() -> list[int]:  # what a SIGKILL now would leave of the metrics rows
        try:
            recover(first, tmp_path / "peek.mcap")
        except ValueError:  # not even a whole header yet
            return []
        return rows(tmp_path / "peek.mcap")

    wait_for(flushed_rows, 120, "a metrics row on disk", 0.5)  # (none yet: nothing to test)
    dead = _recorder_pid(up.pid)
    os.kill(dead, signal.SIGKILL)
    with client(endpoint) as session:
        wait_for(lambda: _recorder_pid(up.pid) not in (None, dead), 30, "a new recorder")
        assert wait_ready(session, "recgap", 120.0)
    _at_step(endpoint, "recgap", 10)  # rows in the new segment before and after the resume
    assert gs("recgap", endpoint, "resume").returncode == 0
    assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == N and "lost" not in summary
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["crashed"] == []
    assert report["recording"]["segments"] == [str(first), str(second)]
    (gap,) = report["recording"]["gaps"]
    assert gap["previous"] == str(first) and gap["exit_code"] == -9

    assert not read_recording(first).complete  # cut by the SIGKILL: recovered, read up to there
    recovered = recover(first, tmp_path / "run.recovered.mcap")
    assert not recovered.complete and recovered.messages
    with second.open("rb") as f:
        (marked,) = [json.loads(m.data) for _s, _c, m in
                     make_reader(f).iter_messages(topics=["/recorder/gap"])]  # fmt: skip
    assert marked["previous"] == str(first)
    assert marked["since_unix_s"] == gap["since_unix_s"] <= marked["until_unix_s"]
    before, after = rows(tmp_path / "run.recovered.mcap"), rows(second)
    assert before and after and before[-1] < after[0]  # the gap: steps in neither file
    assert after == list(range(after[0], after[-1] + 1))
    assert after[-1] + 1 == summary["steps"] or after[-1] == summary["steps"]
    assert replay(read_recording(second)).result.metrics["step"] == after


def test_a_killed_router_is_restarted_and_the_lockstep_mission_goes_on(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """SIGKILL the Zenoh router mid-mission: ``swarm up`` starts it again on its endpoint,
    every session reconnects (Zenoh's own retry), the relay repeats the last step's batches
    and tick until they are heard (what was in flight is lost), the Monitor skips a row of
    which it lost part, and the mission succeeds with every robot."""
    up = _up(procs, endpoint, "rtrkill", tmp_path)
    _at_step(endpoint, "rtrkill", 5)
    (router,) = [p for p in children_of(up.pid) if "groundstation.launch.router" in cmdline(p)]
    os.kill(router, signal.SIGKILL)
    assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == N and "lost" not in summary
    assert summary["collisions"] == 0 and summary["disconnected_steps"] == 0
    assert "the router exited with code -9; restarted (restart 1)" in procs.log("up")
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["crashed"] == [] and report["lost"] == {}
    assert report["restarted"] == {"router": 1}


def test_a_stuck_vehicle_is_a_lost_robot_named_in_summary_and_recording(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """Vehicle 3 frozen at step 4 (armed, in offboard, reporting, not moving): its agent finds
    it stuck after 5 s of vehicle time (5 steps) and leaves; the others finish."""
    up = _up(procs, endpoint, "stuck", tmp_path, "--freeze", "3@4",
             "--record", str(tmp_path / "run.mcap"))  # fmt: skip
    assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == N - 1
    (why,) = summary["lost"].values()
    assert list(summary["lost"]) == ["3"]
    assert why.startswith("stuck: ") and why.endswith("(exit code 3)"), why
    assert "vehicle 3 frozen" in procs.log("logs/vehicles")
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["crashed"] == [] and report["lost"] == summary["lost"]
    assert report["relay"]["late"].get("3", 0) <= 1, report["relay"]["late"]
    with (tmp_path / "run.mcap").open("rb") as f:
        (recorded,) = [
            json.loads(m.data)
            for _s, _c, m in make_reader(f).iter_messages(topics=["/ground/lost"])
        ]
    assert recorded["robot"] == 3 and recorded["reason"] == why
    assert " in 5 s of vehicle time " in why  # lockstep: exactly 5 steps of T = 1 s


def test_a_restarted_agent_rejoins_and_the_swarm_takes_it_back(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """A companion computer that reboots: the operator pauses the swarm at step 3 (the region
    holds where it got to, so the robot's neighbours are still in radio range when it is back:
    a lockstep swarm is faster than a process restart), agent 5's process is SIGKILLed, lost,
    and started again with the same command line.  It rejoins the running mission (its region
    estimate from its neighbours), the relay and the monitor take it back; resumed, the
    mission ends with all N robots.  eta 0.05: a mission of about 290 steps."""
    s = "rejoin"
    up = _up(procs, endpoint, s, tmp_path, "--record", str(tmp_path / "run.mcap"),
             "--eta", "0.05")  # fmt: skip
    victim = _victims(_at_step(endpoint, s, 3))[1]
    assert gs(s, endpoint, "pause").returncode == 0
    pid = _agents(up.pid)[victim]
    argv = cmdline(pid)[:-1]  # /proc's cmdline ends with a NUL
    os.kill(pid, signal.SIGKILL)
    wait_for(lambda: f"robot {victim} lost" in procs.log("up"), 120, "the loss", 0.2)
    again = procs.start("again", argv)
    wait_for(lambda: f"robot {victim} rejoined" in procs.log("up"), 180, "the rejoin", 0.2)
    assert gs(s, endpoint, "resume").returncode == 0
    assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
    assert procs.exit_code(again, 60) == 0, procs.log("again")[-3000:]  # stopped with the rest
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == N, summary
    assert summary["lost"] == {str(victim): "agent process ended (killed by signal 9)"}
    (back,) = summary["rejoined"].items()
    assert back[0] == str(victim) and 3 < back[1] < summary["steps"]
    joined = re.search(rf"joined the running mission at step {back[1]}: region estimate "
                       r"(\S+) from (\d+) messages heard", procs.log("again"))  # fmt: skip
    assert joined is not None and float(joined[1]) > 0.0 and int(joined[2]) > 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["crashed"] == []
    with (tmp_path / "run.mcap").open("rb") as f:
        recorded = [
            json.loads(m.data)
            for _s, _c, m in make_reader(f).iter_messages(topics=["/ground/rejoined"])
        ]
    assert recorded == [{"robot": victim, "step": back[1]}]
    # the relay took it back: it forwarded the restarted robot's tx after its rejoin, and
    # delivered batches to it (read from the recording, not from the relay's last stats,
    # which may be published after the stop, when every agent has left)
    with (tmp_path / "run.mcap").open("rb") as f:
        batches = [
            json.loads(m.data)
            for _s, c, m in make_reader(f).iter_messages()
            if c.topic.startswith("/agent/") and c.topic.endswith("/rx/decoded")
        ]
    after = [b for b in batches if b["step"] > back[1]]
    assert any(victim in b["senders"] for b in after if b["receiver"] != victim)
    assert any(b["receiver"] == victim for b in after)


SCALE_M = 211.5  #: as tests/e2e/test_equivalence.py: the simulator's positions, bit for bit


def _survived_the_vehicles_restart(procs: Procs, tmp_path: Path) -> tuple[dict, dict]:
    """What both vehicle-emulator restart tests check once ``swarm up`` ended: the run
    succeeded with every robot, the emulator was restarted once and resumed its checkpoint
    with every vehicle armed, and every robot flew to the end the vehicle it had armed (an
    offboard failsafe would have released it, and its agent left: lost; the emulator's own
    count also has the failsafes of the run's end, when the agents stopped before it).
    Returns the summary and the report."""
    summary = last_summary(procs.log("up"))
    assert summary["success"] and summary["robots_end"] == N and "lost" not in summary
    assert summary["collisions"] == 0
    assert "the vehicles exited with code -9; restarted (restart 1)" in procs.log("up")
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["crashed"] == [] and report["lost"] == {}
    assert report["restarted"] == {"vehicles": 1}
    log = procs.log("logs/vehicles")
    assert "resumed from " in log and f"{N} of {N} armed" in log
    for status in report["agent_status"].values():
        assert status["autopilot"]["phase"] == "engaged", status
    return summary, report


def _vehicles(up_pid: int) -> int:
    (pid,) = [p for p in children_of(up_pid) if "netsim.vehicle.main" in cmdline(p)]
    return pid


def test_a_killed_vehicle_emulator_resumes_and_the_lockstep_run_is_the_simulators(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """Lockstep, N = 10, ``--strict``: SIGKILL the vehicles process at step 15.  swarm up
    restarts it (infrastructure: also under --strict); it resumes its checkpoint on the same
    ports; each agent repeats its step's unanswered setpoint
    (agent.mavlink.link.VehicleLink.repeat_unanswered); the run succeeds with every robot and
    no collision, and its positions at every step are the simulator's, bit for bit (the
    restart costs time, never a step)."""
    s = "vehres"
    positions = tmp_path / "positions.npy"
    # a generous step deadline: the restart (a new Python process and Zenoh session) must not
    # make the relay give up on a robot on a loaded machine, which would change the run
    # --strict: a robot that dies ends the run; the emulator is infrastructure, restarted
    up = _up(procs, endpoint, s, tmp_path, "--scale-m", repr(SCALE_M), "--strict",
             "--positions-out", str(positions), "--step-timeout-s", "30")  # fmt: skip
    with client(endpoint) as session:
        ticks = Ticks(session, s)
        wait_for(lambda: any(t >= 15 for t in ticks.seen()), 180, "step 15", 0.05)
        first = _vehicles(up.pid)
        os.kill(first, signal.SIGKILL)
        assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
        seen = sorted(set(ticks.seen()))
        ticks.close()
    summary, report = _survived_the_vehicles_restart(procs, tmp_path)
    assert seen == list(range(seen[0], seen[-1] + 1))  # every step ticked: none skipped
    sim = simulate_corridor(N, False, SCALE_M)
    assert summary == sim.summary()
    got, want = np.load(positions), np.array(sim.positions)
    assert got.shape == want.shape
    assert np.array_equal(got, want, equal_nan=True)  # bit for bit
    counters = report["agent_counters"]
    assert all(c["timeouts_rx"] == c["timeouts_position"] == 0 for c in counters.values())


def test_a_killed_vehicle_emulator_resumes_and_the_realtime_run_holds_then_goes_on(
    procs: Procs, endpoint: str, tmp_path: Path
) -> None:
    """Realtime (T = 0.1 s), N = 10: SIGKILL the vehicles process once the robots have
    stepped 30 periods.  The vehicles stand still while no emulator runs (the world's clock
    with them: it goes on from the checkpoint's millisecond), the agents ride out the silence
    (well within their 10 s link-lost bound), no autopilot's offboard failsafe fires because
    of it, and the mission succeeds with every robot."""
    s = "vehresrt"
    steps: list[int] = []

    def on_telemetry(sample: Any) -> None:
        with contextlib.suppress(ValueError, KeyError):
            steps.append(int(json.loads(sample.payload.to_bytes())["step"]))

    up = _up(procs, endpoint, s, tmp_path, "--realtime", "--eta", "0.05")
    with client(endpoint) as session:
        sub = session.declare_subscriber(topics.telemetry_all(s), on_telemetry)
        wait_for(lambda: max(steps, default=-1) >= 30, 180, "step 30", 0.05)
        os.kill(_vehicles(up.pid), signal.SIGKILL)
        assert procs.exit_code(up, 600) == 0, procs.log("up")[-3000:]
        sub.undeclare()
    _survived_the_vehicles_restart(procs, tmp_path)
