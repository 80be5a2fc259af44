"""The swarm across hosts (``swarm up --hosts netns``, netsim.lab): every robot on a network
host of its own (a Linux network namespace) with its own address, the ground station on
another, Zenoh over real IP links through a bridge.  Needs root; skipped with the reason
otherwise.  Every test also checks that nothing of its lab is left: no namespace, no process,
no record."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from harness import (
    CORRIDOR,
    PY,
    ROOT,
    children_of,
    cmdline,
    last_summary,
    simulate_corridor,
    swarm,
    up_corridor,
    wait_for,
)

from netsim.lab.hosts import STATE_DIR
from netsim.lab.netns import LabUnavailable, check_rights, namespaces, pids_in, run

#: secure by default, as on one host: TLS on every link, access control, MAVLink signing
LAB = ("--hosts", "netns")


def _unavailable() -> str | None:
    try:
        check_rights()
    except LabUnavailable as exc:
        return str(exc)
    return None


REASON = _unavailable()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"network lab: {REASON}")


def lab_remains(prefix: str) -> list[str]:
    """What is left of lab ``prefix``: namespaces, processes naming it, its record files."""
    left = [f"namespace {ns}" for ns in namespaces() if ns.startswith(f"{prefix}-")]
    for entry in os.listdir("/proc"):
        line = " ".join(cmdline(int(entry))) if entry.isdigit() else ""
        if prefix in line and int(entry) != os.getpid():
            left.append(f"process {entry}: {line}")
    left += [f"file {p}" for p in STATE_DIR.glob(f"{prefix}.*")] if STATE_DIR.is_dir() else []
    return left


@pytest.mark.parametrize("fault", [False, True], ids=["no-fault", "hosts-deleted"])
def test_lockstep_in_namespaces_reproduces_the_simulator(tmp_path: Path, fault: bool) -> None:
    """N = 10 robot hosts, no impairment: the in-process simulator's positions bit for bit.
    With the scenario's fault, the failed robots' hosts are deleted (namespace and link,
    not only the processes) and the rest complete the mission, as in the simulator."""
    n, scale_m = 10, 211.5
    code, summary, report, positions = up_corridor(
        tmp_path, *LAB, "-n", str(n), "--scale-m", repr(scale_m),
        *(() if fault else ("--no-fault",)), timeout_s=400.0,
    )  # fmt: skip
    sim = simulate_corridor(n, fault, scale_m)
    expected, sim_positions, removed = sim.summary(), sim.positions, sim.removed
    assert code == 0, summary
    got, want = np.load(positions), np.array(sim_positions)
    assert got.shape == want.shape
    assert np.array_equal(got, want, equal_nan=True)  # bit for bit
    assert summary == expected
    assert report["killed"] == removed
    assert bool(removed) == fault
    events = [e["event"] for e in report["lab"]["events"]]
    assert events == [f"robot host {i} removed" for i in removed]
    for counters in report["agent_counters"].values():
        assert counters["timeouts_rx"] == counters["timeouts_position"] == 0
    assert lab_remains(report["lab"]["prefix"]) == []


@pytest.mark.parametrize("fault", [False, True], ids=["no-fault", "hosts-deleted"])
def test_a_killed_vehicle_emulator_is_restarted_in_the_lab(tmp_path: Path, fault: bool) -> None:
    """The lab's emulator (one process in the ground host, each vehicle's socket in its robot
    host) SIGKILLed mid-mission (with the scenario's fault: a few steps after the failed
    robots' hosts were deleted): swarm up restarts it as on one host, each socket again in its
    robot's namespace on its port (a deleted host's vehicle, which nobody can reach, bound in
    the ground host); the run is the simulator's, bit for bit."""
    n, scale_m = 10 if fault else 6, 211.5
    positions, report = tmp_path / "positions.npy", tmp_path / "report.json"
    proc, err = _start(tmp_path, "-n", str(n), "--scale-m", repr(scale_m),
                       *(() if fault else ("--no-fault",)), "--json", "--report", str(report),
                       "--positions-out", str(positions), "--step-timeout-s", "30")  # fmt: skip
    checkpoint = tmp_path / "logs" / "vehicles-checkpoint.json"

    def at_step(k: int) -> bool:
        with contextlib.suppress(OSError, ValueError):
            doc = json.loads(checkpoint.read_text())
            return max(v["time_ms"] for v in doc["vehicles"]) >= k * 1000
        return False

    def removed_at() -> int | None:
        found = re.search(r"up: step (\d+): SIGKILLed agents", err.read_text())
        return None if found is None else int(found[1])

    def emulator() -> int | None:
        found = [k for k in children_of(proc.pid) if "netsim.vehicle.main" in cmdline(k)]
        return found[0] if len(found) == 1 else None

    try:
        # the emulator's pid first: between the fault (step 28) and the end (step 41) the
        # window is 13 lockstep steps, which a scan of the lab's processes after the fault
        # took up once beside two busy loops (the kill came after the end: no restart)
        pid = wait_for(emulator, 120, "the vehicle emulator")
        kill_at = (wait_for(removed_at, 300, "the fault") + 1) if fault else 10
        wait_for(lambda: at_step(kill_at), 300, f"step {kill_at}", 0.05)
        os.kill(pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, err.read_text()[-3000:]
    sim = simulate_corridor(n, fault, scale_m)
    assert last_summary(out) == sim.summary()
    assert np.array_equal(np.load(positions), np.array(sim.positions), equal_nan=True)
    r = json.loads(report.read_text())
    assert r["restarted"] == {"vehicles": 1} and r["crashed"] == []
    assert r["killed"] == sim.removed and bool(sim.removed) == fault
    log = (tmp_path / "logs" / "vehicles.log").read_text()
    assert "resumed from " in log
    assert log.count("is gone; bound in this one") == len(sim.removed)
    assert lab_remains(r["lab"]["prefix"]) == []


def _start(
    tmp_path: Path, *args: str, scenario: str = "corridor"
) -> tuple[subprocess.Popen[bytes], Path]:
    err = tmp_path / "up.err"
    with err.open("wb") as stderr:
        proc = subprocess.Popen(
            swarm("up", scenario, *LAB, "--log-dir", str(tmp_path / "logs"),
                  *args),
            stdout=subprocess.PIPE, stderr=stderr, cwd=ROOT, start_new_session=True,
        )  # fmt: skip
    return proc, err


def _prefix(err: Path) -> str:
    """The lab's prefix, from ``up: lab PREFIX: ...`` on stderr."""
    line = wait_for(
        lambda: next((x for x in err.read_text().splitlines() if x.startswith("up: lab ")), None),
        60.0,
        "the lab to be built",
    )
    return line.split()[2].rstrip(":")


def test_partition_of_a_third_heals_without_collision(tmp_path: Path) -> None:
    """Realtime corridor, 9 robot hosts, T = 0.3 s (the mission lasts about 60 steps, 18 s);
    robots 0..2 (a third) cut off 2 s after the start for 5 s, then healed, with the
    partition rule (``--max-age 2 --silent-hold 40``: the cut robots hold, the ground
    station pauses the region for the others; docs/lab.md): no collision, no process
    crashes, every agent stops on the ground station's command, the cut, the heal, the pause
    and the resume are in the log, the report and the recording, the region stands still
    during the cut and the swarm reconverges after the heal (the per-step CSV)."""
    record = tmp_path / "run.mcap"
    report_path = tmp_path / "report.json"
    proc, err = _start(
        tmp_path, "-n", "9", "--realtime", "--period-s", "0.3", "--no-fault", "--max-steps",
        "200", "--partition", "0-2@2+5", "--max-age", "2", "--silent-hold", "40",
        "--swarm", "labpart", "--record", str(record),
        "--report", str(report_path), "--json", "--out", str(tmp_path / "out"),
    )  # fmt: skip
    try:
        prefix = _prefix(err)
        # each agent in its own robot host; the ground processes in the ground host
        for i in range(9):
            ns = f"{prefix}-r{i}"
            agents = wait_for(
                lambda ns=ns: [p for p in pids_in(ns) if "agent.main" in cmdline(p)],
                60.0,
                f"agent in {ns}",
            )
            assert str(i) == cmdline(agents[0])[cmdline(agents[0]).index("--id") + 1]
        ground = " ".join(" ".join(cmdline(p)) for p in pids_in(f"{prefix}-g"))
        for module in ("launch.router", "netsim.radio.relay", "netsim.vehicle.main", "recorder"):
            assert module in ground
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    stderr = err.read_text()
    assert proc.returncode in (0, 1), stderr  # 200 steps may not finish the corridor
    summary = json.loads(out)
    report = json.loads(report_path.read_text())
    assert report["crashed"] == [], stderr
    # the closest approach of two robots from the cut to 3 s after the heal was 0.005 to
    # 0.027 r without the rule (a collision is closer than 0.005 r), 0.113 to 0.175 r with it
    # (bench/partition.py, docs/lab.md)
    assert summary["collisions"] == 0 and summary["n_min"] > 0.005, summary
    assert summary["robots_end"] == 9
    assert all(code == 0 for name, code in report["exit_codes"].items() if name.startswith("agent"))
    assert {s["phase"] for s in report["agent_status"].values()} == {"stopped"}
    events = report["lab"]["events"]
    assert [e["event"] for e in events] == [
        "partition: robots [0, 1, 2] cut off",
        "partition: robots [0, 1, 2] healed",
    ]
    assert events[0]["t_s"] >= 2.0 and events[1]["t_s"] >= 7.0
    # (a loaded machine may add a pause for a robot late for another reason: harmless)
    said = [line for line in stderr.splitlines() if "the region" in line]
    assert any("silent for 0.45 s: the region paused" in line for line in said), said
    assert "every robot heard again: the region resumed" in said[-1], said
    _paused_and_reconverged(Path(summary["csv"]), events[0]["t_s"], events[1]["t_s"], 0.3)
    topics_recorded = _topics(record)  # recorded relative to swarm/<s>/
    assert {"/lab/event", "/cmd/pause", "/cmd/resume"} <= topics_recorded
    assert lab_remains(prefix) == []


def _paused_and_reconverged(csv: Path, cut_s: float, heal_s: float, period_s: float) -> None:
    """The per-step CSV shows the partition and the recovery: from 2 s after the cut (the
    pause has reached every robot and the cut ones hold) to 2 steps before the heal, the mean
    region estimate (progress) stands still; after the heal a step comes where the spread of
    the estimates is under 0.3 with the region covered (>= 90%, the disks), and the last
    step is covered and connected."""
    header, *lines = csv.read_text().splitlines()
    columns = header.split(",")
    rows = [dict(zip(columns, map(float, line.split(",")), strict=True)) for line in lines]
    # (to 2 steps before the heal: the lab's clock and the steps' are not the same to a step)
    held = [x["progress"] for x in rows if cut_s + 2.0 <= x["step"] * period_s < heal_s - 0.6]
    assert len(held) >= 6 and max(held) - min(held) < 0.01, held
    after = [x for x in rows if x["step"] * period_s >= heal_s]
    assert any(x["progress_spread"] < 0.3 and x["coverage_disk"] >= 0.9 for x in after), after
    assert rows[-1]["coverage_disk"] >= 0.9 and rows[-1]["connected"] == 1.0, rows[-1]


def _topics(mcap: Path) -> set[str]:
    from mcap.reader import make_reader

    with mcap.open("rb") as f:
        return {channel.topic for channel in make_reader(f).get_summary().channels.values()}


@pytest.mark.parametrize("how", ["SIGINT", "SIGKILL"])
def test_nothing_left_behind(tmp_path: Path, how: str) -> None:
    """Ctrl-C removes the lab at once; a SIGKILLed ``swarm up`` leaves it (nobody is left to
    clean), and ``swarm lab clean`` removes it."""
    proc, err = _start(tmp_path, "-n", "3", "--no-fault", "--max-steps", "100000")
    try:
        prefix = _prefix(err)
        wait_for(lambda: pids_in(f"{prefix}-r2"), 60.0, "robot 2's agent")
        proc.send_signal(getattr(signal, how))
        assert proc.wait(timeout=60) == (130 if how == "SIGINT" else -9)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    if how == "SIGKILL":
        assert f"{prefix}-g" in namespaces()
        clean = subprocess.run(swarm("lab", "clean"), capture_output=True, text=True, timeout=60)
        assert clean.returncode == 0 and f"removed {prefix}" in clean.stderr
    wait_for(lambda: not lab_remains(prefix), 60.0, f"nothing left of {prefix}")


def test_without_root_one_line_and_exit_2() -> None:
    """``swarm up --hosts netns`` as a user who is not root: one line, exit 2, nothing made."""
    # the interpreter's own files are root's here: import first, then become nobody
    code = (
        "import os, sys; import groundstation.cli as cli, groundstation.launch.up, "
        "netsim.scenario.loader; os.setuid(65534); sys.exit(cli.main(sys.argv[1:]))"
    )
    proc = subprocess.run([PY, "-c", code, "up", "corridor", *LAB, "-n", "2"],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: the network lab needs root (ip netns, veth, tc): run as root"
    ]


@pytest.mark.parametrize(
    "flags",
    [("--link-loss", "0.05"), ("--robot-link", "0:loss=0.1"), ("--topology", "peer")],
)
def test_link_flags_need_the_lab(flags: tuple[str, ...]) -> None:
    proc = subprocess.run(swarm("up", "corridor", *flags), capture_output=True,
                          text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 2 and "add --hosts netns" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("flags", "why"),
    [
        (("--robot-link", "9:loss=0.1"), "--robot-link names robot 9, but there are 4 robots"),
        (("--robot-link", "0:speed=3"), "not KEY=VALUE with KEY one of loss"),
        (("--topology", "routers", "--groups", "5"), "--groups must be in 1..4"),
    ],
)
def test_bad_lab_flags_one_line_and_exit_2(flags: tuple[str, ...], why: str) -> None:
    proc = subprocess.run(swarm("up", "corridor", "-n", "4", *LAB, *flags), capture_output=True,
                          text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and why in lines[0] and "Traceback" not in proc.stderr


def test_a_bad_lab_table_one_line_naming_the_file(tmp_path: Path) -> None:
    """A [lab] value out of range in the scenario file: one line that names the file, exit 2."""
    scenario = tmp_path / "lossy.toml"
    scenario.write_text(CORRIDOR.read_text() + "\n[lab]\nlink_loss = 1.5\n")
    proc = subprocess.run(swarm("up", str(scenario), "-n", "2", *LAB), capture_output=True,
                          text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"error: link loss must be in [0, 1), got 1.5 (the flags, or [lab] in {scenario})"
    ]


@pytest.mark.skipif(
    shutil.which("iptables") is None, reason="a link delay needs iptables (apt install iptables)"
)
def test_direct_hearing_across_hosts_through_delayed_links(tmp_path: Path) -> None:
    """The other radio model (``--direct``: every agent hears every tx through the router and
    keeps those within r) across robot hosts, with 10 ms each way on every robot link: the
    robots hear each other, and no tx reaches another robot sooner than its two links allow
    (robot -> router -> robot: 2 x 10 ms)."""
    code, summary, report, _ = up_corridor(
        tmp_path, *LAB, "-n", "4", "--realtime", "--direct", "--no-fault",
        "--max-steps", "30", "--link-delay-ms", "10", timeout_s=300.0,
    )  # fmt: skip
    assert code in (0, 1) and summary["robots_end"] == 4
    assert report["crashed"] == []
    assert all(c == 0 for name, c in report["exit_codes"].items() if name.startswith("agent"))
    latency = report["rx_latency_ms"]
    assert latency["count"] > 0 and latency["median"] >= 20.0
    assert lab_remains(report["lab"]["prefix"]) == []


def _up(
    tmp_path: Path, *args: str, scenario: str = "corridor"
) -> tuple[subprocess.Popen[bytes], Path, str]:
    """``swarm up`` in the lab, running: the process, its stderr, its lab's prefix."""
    proc, err = _start(
        tmp_path, "--json", "--positions-out", str(tmp_path / "positions.npy"),
        "--report", str(tmp_path / "report.json"), *args, scenario=scenario,
    )  # fmt: skip
    try:
        return proc, err, _prefix(err)
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise


def _finish(proc: subprocess.Popen[bytes], err: Path, tmp_path: Path) -> tuple[dict, dict]:
    """Wait for ``swarm up`` to end: its summary and report."""
    try:
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert out.strip(), err.read_text()
    return json.loads(out), json.loads((tmp_path / "report.json").read_text())


def _operator_start(tmp_path: Path, prefix: str, s: str) -> None:
    """``swarm gs start`` as the operator runs it against a lab: inside the ground host, to
    the router's TLS endpoint, with the ground station's identity (retried until every
    robot is there to acknowledge)."""
    keys = tmp_path / "logs" / "keys"
    argv = ["ip", "netns", "exec", f"{prefix}-g", *swarm(
        "gs", "start", "--swarm", s, "--timeout", "5", "--connect", "tls/10.213.0.1:7448",
        "--tls-ca", str(keys / "ca.pem"), "--tls-certificate", str(keys / "ground.pem"),
        "--tls-key", str(keys / "ground.key"),
    )]  # fmt: skip

    def started() -> bool:
        return subprocess.run(argv, capture_output=True, timeout=60, cwd=ROOT).returncode == 0

    wait_for(started, 120.0, "the operator's start to be acknowledged", poll_s=0.5)


def _sessions(ns: str) -> set[str]:
    """The peers' addresses of the established TCP sessions inside namespace ``ns``."""
    out = subprocess.run(["ip", "netns", "exec", ns, "ss", "-Htn", "state", "established"],
                         capture_output=True, text=True, timeout=30).stdout  # fmt: skip
    return {line.split()[-1].rsplit(":", 1)[0] for line in out.splitlines() if line.strip()}


@pytest.mark.skipif(shutil.which("iptables") is None, reason="a link delay needs iptables")
def test_a_router_per_group_reproduces_the_simulator_with_one_robot_impaired(
    tmp_path: Path,
) -> None:
    """``--topology routers --groups 2``: 4 robots, two groups, each group's router on a
    host of its own, linked to the ground router; lockstep.  Robot 0's own link loses 10%
    (the scenario file's [lab] table) and waits 15 ms each way (``--robot-link``, on top of
    the file's), the others are clean: the per-step positions are still the simulator's,
    bit for bit (lockstep waits for every message), and the impairment is on robot 0's link
    only."""
    n, scale_m = 4, 211.5
    scenario = tmp_path / "corridor-lab.toml"  # the corridor, and robot 0's loss
    scenario.write_text(CORRIDOR.read_text() + '\n[lab]\nrobot_link = ["0:loss=0.1"]\n')
    proc, err, prefix = _up(
        tmp_path, "-n", str(n), "--scale-m", repr(scale_m), "--no-fault", "--topology",
        "routers", "--groups", "2", "--robot-link", "0:delay_ms=15", "--wait-start",
        "--swarm", "labgroups", scenario=str(scenario),
    )  # fmt: skip
    # each group's router in its router host, its robots connected to it over TLS
    for group, robot in ((0, 1), (1, 3)):
        ns = f"{prefix}-h{group}"
        wait_for(lambda ns=ns: [p for p in pids_in(ns)
                                if "groundstation.launch.router" in cmdline(p)],
                 60.0, f"the router of group {group}")  # fmt: skip
        address = f"10.213.255.{254 - group}"
        wait_for(lambda r=robot, a=address: a in _sessions(f"{prefix}-r{r}"), 120.0,
                 f"robot {robot}'s session with its group's router")  # fmt: skip
    # the loss filter and the delay rules on robot 0's link, nothing on robot 1's
    filters = {i: run(["tc", "-n", f"{prefix}-r{i}", "filter", "show", "dev", "radio", "egress"])
               for i in (0, 1)}  # fmt: skip
    assert "bpf" in filters[0] and "bpf" not in filters[1]
    rules = {i: run(["ip", "netns", "exec", f"{prefix}-r{i}", "iptables", "-S"]) for i in (0, 1)}
    assert "NFQUEUE" in rules[0] and "NFQUEUE" not in rules[1]
    _operator_start(tmp_path, prefix, "labgroups")
    summary, report = _finish(proc, err, tmp_path)
    sim = simulate_corridor(n, False, scale_m)
    assert proc.returncode == 0, err.read_text()
    assert np.array_equal(np.load(tmp_path / "positions.npy"), np.array(sim.positions),
                          equal_nan=True)  # fmt: skip
    assert summary == sim.summary()
    assert report["lab"]["topology"] == "routers"
    assert report["lab"]["links"] == {
        "0": {"loss": 0.1, "delay_ms": 15.0, "jitter_ms": 0.0, "rate": None}
    }
    assert report["crashed"] == []
    assert lab_remains(prefix) == []


def test_peers_hear_each_other_directly(tmp_path: Path) -> None:
    """``--topology peer``, realtime, ``--direct``: every robot is a Zenoh peer with a TLS
    session to every other robot (a full mesh), so a robot's tx goes to the others in one
    hop, through no router, and each peer enforces the access control itself.  The mission
    runs, the robots hear each other, nobody crashes."""
    n = 4
    proc, err, prefix = _up(
        tmp_path, "-n", str(n), "--realtime", "--direct", "--no-fault", "--max-steps", "30",
        "--topology", "peer", "--swarm", "labpeer", "--wait-start",
    )  # fmt: skip
    for i in range(n):  # robot i's sessions: the ground router and the three other robots
        peers = {"10.213.0.1", *(f"10.213.0.{j + 2}" for j in range(n) if j != i)}
        wait_for(lambda i=i, o=peers: o <= _sessions(f"{prefix}-r{i}"), 120.0,
                 f"robot {i}'s sessions with the ground router and its peers")  # fmt: skip
    _operator_start(tmp_path, prefix, "labpeer")
    summary, report = _finish(proc, err, tmp_path)
    assert proc.returncode in (0, 1) and summary["robots_end"] == n  # 30 steps may not finish
    assert report["crashed"] == [] and report["lab"]["topology"] == "peer"
    assert all(c == 0 for name, c in report["exit_codes"].items() if name.startswith("agent"))
    assert report["rx_latency_ms"]["count"] > 0  # tx heard by other robots
    for counters in report["agent_counters"].values():
        assert counters["rx_spoofed"] == counters["rx_malformed"] == 0
    assert lab_remains(prefix) == []
