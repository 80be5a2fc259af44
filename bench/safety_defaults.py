"""How close the shipped scenarios come to the agent's default safety limits
(``agent.core.safety``: geofence margin 1 r around the region's bounding box, max step 2 r).

Runs every scenario in ``scenarios/`` with n = 10, 20, 50 and every method (the vectorised
simulator, scenario seed and fault), and prints, in units of r, the largest distance a robot
moved in one step and the largest distance it got outside the region's bounding box (margin
0).  Both must stay below the defaults for a default agent to reproduce the simulator.

    python bench/safety_defaults.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agent.core.controller import Method
from agent.core.safety import DEFAULT_MARGIN_R, DEFAULT_MAX_STEP_R, mission_fence
from netsim.scenario.loader import load_scenario
from netsim.sim.simulator import SimConfig, run

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def main() -> None:
    worst_step = worst_out = 0.0
    for path in sorted(SCENARIOS.glob("*.toml")):
        sc = load_scenario(path)
        box = mission_fence(sc.trajectory, 0.0)
        lo, hi = np.array([box.x_min, box.y_min]), np.array([box.x_max, box.y_max])
        for n in (10, 20, 50):
            for method in Method:
                p = sc.mission_params(n=n)
                result = run(
                    SimConfig(sc.trajectory, p, method=method, seed=sc.seed, fault=sc.fault,
                              max_steps=sc.max_steps, cvt_tolerance=sc.cvt_tolerance,
                              vectorised=True)
                )  # fmt: skip
                pos = np.array(result.positions)
                step = float(np.nanmax(np.linalg.norm(np.diff(pos, axis=0), axis=2))) / p.r
                out = float(np.nanmax(np.maximum(np.maximum(lo - pos, pos - hi), 0.0))) / p.r
                worst_step, worst_out = max(worst_step, step), max(worst_out, out)
                print(
                    f"{path.stem:10s} n={n:3d} {method.value:8s} steps={len(pos):4d} "
                    f"max step {step:.3f} r, max outside box {out:.3f} r",
                    flush=True,
                )
    print(
        f"largest step {worst_step:.2f} r (default limit {DEFAULT_MAX_STEP_R:g} r); "
        f"farthest outside {worst_out:.2f} r (default margin {DEFAULT_MARGIN_R:g} r)"
    )


if __name__ == "__main__":
    main()
