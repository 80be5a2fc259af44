"""Realtime runs end to end, relayed (simulated radio) and direct (every robot hears every
tx, as with real radios): agents step on their own clocks after a common start, hear each
other, and the mission is monitored to its end.  Outcomes in realtime depend on the machine's
load, so this checks that the system runs, not the coverage it reaches."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from harness import ROOT, swarm


@pytest.mark.parametrize("mode", [(), ("--direct",)], ids=["relayed", "direct"])
def test_realtime_swarm_runs(tmp_path: Path, mode: tuple[str, ...]) -> None:
    report = tmp_path / "report.json"
    proc = subprocess.run(
        swarm("up", "corridor", "-n", "5", "--realtime", "--no-fault", "--max-steps", "40",
              "--json", "--report", str(report), "--log-dir", str(tmp_path / "logs"), *mode),
        capture_output=True, text=True, timeout=120, cwd=ROOT, start_new_session=True,
    )  # fmt: skip
    assert proc.returncode in (0, 1), proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["steps"] >= 10 and summary["robots_end"] == 5
    r = json.loads(report.read_text())
    assert "all 5 agents ready" in proc.stderr
    for status in r["agent_status"].values():
        c = status["counters"]
        assert status["phase"] == "stopped" and c["steps"] >= 10
        assert c["rx_malformed"] == c["rx_spoofed"] == 0
        assert status["autopilot"]["phase"] == "engaged"  # armed, offboard, and kept there
    assert r["rx_latency_ms"]["count"] > 0  # they heard each other
    assert all(code == 0 for name, code in r["exit_codes"].items() if name.startswith("agent"))
