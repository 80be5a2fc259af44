"""The deployed code is the simulated code: ``swarm up`` in lockstep (N separate agent
processes, real Zenoh, real MAVLink over UDP) gives the in-process simulator's positions at
every step, and its summary, and survives a massive failure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from harness import simulate_corridor, up_corridor


@pytest.mark.parametrize("fault", [False, True], ids=["no-fault", "scenario-fault"])
def test_lockstep_processes_reproduce_the_simulator(tmp_path: Path, fault: bool) -> None:
    n, scale_m = 10, 211.5
    code, summary, report, positions = up_corridor(
        tmp_path, "-n", str(n), "--scale-m", repr(scale_m), *(() if fault else ("--no-fault",))
    )
    sim = simulate_corridor(n, fault, scale_m)
    expected, sim_positions, removed = sim.summary(), sim.positions, sim.removed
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
        # plausibility and the tick-jump check never fire on a genuine run (docs/security.md)
        assert counters["rx_implausible"] == counters["clock_jump"] == 0
    assert report["relay"]["implausible_tx"] == 0
    # the relay's counters as it ended (the file it leaves, not its last message): all of it
    assert report["relay"] == json.loads((Path(report["log_dir"]) / "relay-stats.json").read_text())
    assert report["relay"]["delivered"] == sum(link[2] for link in report["relay"]["links"]) > 0
    # and every robot flew a vehicle it had armed and switched to offboard itself (--arm)
    for robot, status in report["agent_status"].items():
        if int(robot) not in removed:
            assert status["autopilot"]["phase"] == "engaged", status
            assert status["autopilot"]["mode"] == "OFFBOARD"


def test_massive_failure_rest_complete_the_mission(tmp_path: Path) -> None:
    """SIGKILL 10% of 20 agent processes mid-mission: the other 18 still finish."""
    code, summary, report, positions = up_corridor(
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
