"""The deployed code is the simulated code: ``swarm up`` in lockstep (N separate agent
processes, real Zenoh, real MAVLink over UDP) gives the in-process simulator's positions at
every step, and its summary, and survives a massive failure."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from harness import ROOT, swarm

from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.simulator import SimConfig, run

CORRIDOR = SCENARIO_DIR / "corridor.toml"


def _up(tmp_path: Path, *args: str, timeout_s: float = 120.0) -> tuple[int, dict, dict, Path]:
    positions = tmp_path / "positions.npy"
    report = tmp_path / "report.json"
    proc = subprocess.run(
        swarm("up", str(CORRIDOR), "--json", "--positions-out", str(positions),
              "--report", str(report), "--log-dir", str(tmp_path / "logs"), *args),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
        start_new_session=True,
    )  # fmt: skip
    assert proc.stdout.strip(), proc.stderr
    return proc.returncode, json.loads(proc.stdout), json.loads(report.read_text()), positions


def _simulate(n: int, fault: bool, scale_m: float) -> tuple[dict, list[np.ndarray], list[int]]:
    sc = load_scenario(CORRIDOR)
    p = sc.mission_params(n=n)
    config = SimConfig(
        sc.trajectory,
        p,
        seed=sc.seed,
        fault=sc.fault if fault else None,
        max_steps=sc.max_steps,
        cvt_tolerance=sc.cvt_tolerance,
        vehicle_scale_m=scale_m,
    )
    result = run(config)
    return result.summary(), result.positions, result.removed


@pytest.mark.parametrize("fault", [False, True], ids=["no-fault", "scenario-fault"])
def test_lockstep_processes_reproduce_the_simulator(tmp_path: Path, fault: bool) -> None:
    n, scale_m = 10, 211.5
    code, summary, report, positions = _up(
        tmp_path, "-n", str(n), "--scale-m", repr(scale_m), *(() if fault else ("--no-fault",))
    )
    expected, sim_positions, removed = _simulate(n, fault, scale_m)
    assert code == 0
    got = np.load(positions)
    want = np.array(sim_positions)
    assert got.shape == want.shape  # same number of steps
    assert np.isnan(got).tolist() == np.isnan(want).tolist()  # the same robots, removed at once
    assert np.nanmax(np.abs(got - want)) <= 1e-9
    assert np.array_equal(got, want, equal_nan=True)  # in fact, bit for bit
    assert summary == expected
    assert report["killed"] == removed
    # nobody was waited for, nobody's data was dropped
    assert report["left_out"] == {}
    assert all(not any(c.values()) for c in [report["monitor_malformed"]])
    for counters in report["agent_counters"].values():
        assert counters["timeouts_rx"] == counters["timeouts_position"] == 0
        assert counters["rx_malformed"] == 0
    # and every robot flew a vehicle it had armed and switched to offboard itself (--arm)
    for robot, status in report["agent_status"].items():
        if int(robot) not in removed:
            assert status["autopilot"]["phase"] == "engaged", status
            assert status["autopilot"]["mode"] == "OFFBOARD"


def test_massive_failure_rest_complete_the_mission(tmp_path: Path) -> None:
    """SIGKILL 10% of 20 agent processes mid-mission: the other 18 still finish."""
    code, summary, report, positions = _up(
        tmp_path, "-n", "20", "--kill-at", "12", "--kill-fraction", "0.1", "--no-fault"
    )
    assert len(report["killed"]) == 2 and report["removed_at"] == 12
    for i in report["killed"]:
        assert report["exit_codes"][f"agent {i}"] == -9  # really SIGKILLed
    assert summary["robots_start"] == 20 and summary["robots_end"] == 18
    assert code == 0, summary
    assert summary["success"] and summary["disconnected_steps"] == 0
    got = np.load(positions)
    assert not np.isnan(got[12]).any() and np.isnan(got[13]).sum() == 2 * 2
    # the relay took them out at once: nobody waited on a dead robot
    assert report["relay"]["late"] == {}
