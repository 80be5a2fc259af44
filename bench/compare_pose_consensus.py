"""Alg. 2 with and without averaging the region pose (progress) between neighbours.

For the corridor scenario, prints per (n, eta) the spread of the robots' progress estimates
(max - min over the live robots, mean and p90 over the steps), the steps to complete the
mission and the mean coverage by cells, with ``Params.pose_consensus`` off (Alg. 2 l.6
literally) and on (the default).  Deterministic: seed 1.

    python bench/compare_pose_consensus.py [--n 50,150,300] [--etas 0.4,0.6]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from agent.core.controller import Method
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.simulator import SimConfig, run

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", default="50,150,300")
    parser.add_argument("--etas", default="0.4,0.6")
    args = parser.parse_args(argv)
    scenario = load_scenario(SCENARIO_DIR / "corridor.toml")
    print("| n | eta | pose consensus | spread mean | spread p90 | steps | coverage |")
    print("|---|---|---|---|---|---|---|")
    for n in (int(x) for x in args.n.split(",")):
        for eta in (float(x) for x in args.etas.split(",")):
            for on in (False, True):
                params = scenario.mission_params(n=n, eta=eta, pose_consensus=on)
                cfg = SimConfig(
                    scenario.trajectory, params, Method.PROPOSED, seed=1, fault=scenario.fault
                )
                result = run(cfg)
                spread = np.asarray(result.metrics["progress_spread"])
                s = result.summary()
                print(
                    f"| {n} | {eta:g} | {'on' if on else 'off'} | {spread.mean():.4f} | "
                    f"{np.quantile(spread, 0.9):.4f} | {s['steps']} | "
                    f"{100 * float(s['coverage_mean']):.1f}% |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
