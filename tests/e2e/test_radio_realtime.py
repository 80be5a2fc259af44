"""Issue #10's realtime "must show", with real processes: ``swarm up corridor -n 10
--realtime`` (T = 0.1 s) on a relay that delays every message 150 ms plus up to 10 ms of
jitter and loses 20% of them, with age-aware robots: the mission succeeds without a collision
or a disconnection (the scenario's fault included: a tenth of the robots SIGKILLed after the
turn).

Realtime ages are in steps, from the step a message carries against the receiver's, and a
realtime robot's step is the index of its wall-clock period (agent.runtime.pacing), so robots
that share the start agree on it even after one missed periods.  ``--max-age auto`` is the
sweep's rule (``agent.core.hearing.max_age_for``) with the latency in whole periods, rounded
up: ceil((150 + 10) / 100) = 2, plus 4 for 20% loss, so 6 (docs/radio.md, "max_age").

The assertions are on the run's outcome, not on its timing: the run may take several times its
unloaded 55 s on a loaded machine (more steps are then skipped; the summary still counts).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from harness import ROOT, swarm

LATENCY_MS, JITTER_MS, LOSS = 150.0, 10.0, 0.2  # at the default T = 0.1 s


def test_realtime_corridor_on_a_late_lossy_radio_succeeds_without_collision(
    tmp_path: Path,
) -> None:
    report = tmp_path / "report.json"
    proc = subprocess.run(
        swarm("up", "corridor", "-n", "10", "--realtime", "--latency-ms", repr(LATENCY_MS),
              "--jitter-ms", repr(JITTER_MS), "--loss", repr(LOSS), "--max-age", "auto",
              "--json", "--report", str(report), "--log-dir", str(tmp_path / "logs")),
        capture_output=True, text=True, timeout=900, cwd=ROOT, start_new_session=True,
    )  # fmt: skip
    assert proc.stdout.strip(), proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["success"], summary
    assert summary["failure"] == "" and summary["admissible"]
    assert summary["collisions"] == 0 and summary["disconnected_steps"] == 0
    assert summary["n_min"] > 0.005  # above the collision distance over the whole run
    assert proc.returncode == 0, proc.stderr
    r = json.loads(report.read_text())
    relay = r["relay"]
    # the radio was what was asked: a fifth lost, every delivery at least 150 ms late
    lost = relay["dropped_loss"] / (relay["dropped_loss"] + relay["delivered"])
    assert 0.15 < lost < 0.25, relay
    assert r["rx_latency_ms"]["median"] >= LATENCY_MS
