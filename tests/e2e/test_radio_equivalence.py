"""An impaired radio, deployed: ``swarm up`` in lockstep with loss, latency and jitter on the
relay and age-aware agents gives the in-process simulator's positions at every step, bit for
bit, under the same impairment and seed (netsim.sim.impairment draws for both)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
from harness import CORRIDOR, ROOT, swarm

from netsim.scenario.loader import load_scenario
from netsim.sim.impairment import Impairment
from netsim.sim.simulator import SimConfig, run


def test_impaired_lockstep_processes_reproduce_the_simulator(tmp_path: Path) -> None:
    n, scale_m, max_steps = 8, 211.5, 40
    radio = Impairment(loss=0.3, latency_steps=1, jitter_steps=1)
    positions = tmp_path / "positions.npy"
    proc = subprocess.run(
        swarm("up", str(CORRIDOR), "--json", "--positions-out", str(positions),
              "--log-dir", str(tmp_path / "logs"), "-n", str(n), "--scale-m", repr(scale_m),
              "--no-fault", "--max-steps", str(max_steps), "--loss", "0.3",
              "--latency-steps", "1", "--jitter-steps", "1", "--max-age", "3"),
        capture_output=True,
        text=True,
        timeout=180.0,
        cwd=ROOT,
        start_new_session=True,
    )  # fmt: skip
    assert proc.stdout.strip(), proc.stderr
    summary = json.loads(proc.stdout)
    sc = load_scenario(CORRIDOR)
    result = run(
        SimConfig(
            sc.trajectory,
            sc.mission_params(n=n, max_age=3),
            seed=sc.seed,
            max_steps=max_steps,
            cvt_tolerance=sc.cvt_tolerance,
            vehicle_scale_m=scale_m,
            radio=radio,
        )
    )
    got, want = np.load(positions), np.array(result.positions)
    assert got.shape == want.shape
    assert np.array_equal(got, want, equal_nan=True)  # bit for bit
    assert summary == result.summary()
