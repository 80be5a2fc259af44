"""A robot that misses periods (its process starved of CPU): how near do its neighbours come?

In the in-process simulator (per-robot path, ``netsim.sim.simulator.RobotSwarm``), the shipped
corridor with ``-n`` robots at ``--eta``: from step ``--at`` on, one robot neither steps nor is
heard for ``--periods`` steps, its vehicle staying at its last target (where a robot whose
agent gets no CPU stays), while the others step on.  Prints, for each robot as the one that
stalls and each ``--max-age``, the smallest distance / r of another robot to it from the
stall's start until 30 steps after its end, the step and that robot (docs/failures.md, "Soak").

    python bench/stall.py                      # n = 20, eta 0.02, 20 periods, max_age 0 and 8
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from agent.core.controller import Method, Mission
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.evaluation import central_leader, region_progress
from netsim.sim.metrics import pair_stats
from netsim.sim.simulator import RobotSwarm, SimConfig, initial_deployment


def nearest_to_stalled(
    n: int, eta: float, max_age: int, at: int, periods: int, victim: int
) -> tuple[float, int, int]:
    """(smallest distance / r to ``victim``, its step, the other robot)."""
    scenario = load_scenario(SCENARIO_DIR / "corridor.toml")
    params = scenario.mission_params(n=n, eta=eta, max_age=max_age)
    traj = scenario.trajectory
    positions, _ = initial_deployment(SimConfig(traj, params, seed=scenario.seed))
    leader = central_leader(positions, traj.vertices_at(0.0))
    swarm = RobotSwarm(Mission(traj, params, Method.PROPOSED, leader=leader), positions, None)
    r = params.r
    worst, worst_k, worst_j = np.inf, -1, -1
    for k in range(at + periods + 30):
        pos = swarm.positions()
        heard = pair_stats(pos, r, 0.005 * r).neighbours
        stalled = at <= k < at + periods
        if stalled:  # nobody hears it
            heard = [js if row == victim else js[js != victim] for row, js in enumerate(heard)]
        if k >= at:
            d = np.hypot(*(pos - pos[victim]).T)
            d[victim] = np.inf
            if d.min() < worst:
                worst, worst_k, worst_j = float(d.min()), k, int(d.argmin())
        region = traj.vertices_at(region_progress(k, swarm.progress(), None))
        view = swarm.step(pos, heard, None, region)
        kept = (swarm.states[victim], swarm.pos[victim], swarm.outbox[victim],
                swarm.memory[victim])  # fmt: skip
        swarm.advance(view)
        if stalled:  # it did not step: state, vehicle and last broadcast as they were
            (swarm.states[victim], swarm.pos[victim], swarm.outbox[victim],
             swarm.memory[victim]) = kept  # fmt: skip
    return worst / r, worst_k, worst_j


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=20)
    parser.add_argument("--eta", type=float, default=0.02)
    parser.add_argument("--at", type=int, default=200)
    parser.add_argument("--periods", type=int, default=20)
    parser.add_argument("--max-age", type=int, nargs="+", default=[0, 8])
    args = parser.parse_args(argv)
    print("max_age  stalled  nearest/r  step  robot")
    for max_age in args.max_age:
        for victim in range(args.n):
            d, k, j = nearest_to_stalled(args.n, args.eta, max_age, args.at, args.periods, victim)
            print(f"{max_age:7d}  {victim:7d}  {d:9.3f}  {k:4d}  {j:5d}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
