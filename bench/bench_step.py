"""Per-robot cost of one Alg. 2 step (cell + centroid + control), on a realistic swarm state.

Runs the corridor scenario in the simulator until mid-mission, freezes every robot's state,
position and inbox there, then times ``agent.controller.step`` for each robot, many times.
Prints the median and p90 in microseconds, and the whole simulator's cost per robot-step
(step + world + metrics).  Repeatable: fixed seed; timings vary with the machine's load.

    python bench/bench_step.py [-n 50] [--repeat 200]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import agent.controller as controller
from agent.controller import Method, Mission
from netsim.scenario import load_scenario
from netsim.sim import SimConfig, run

ROOT = Path(__file__).resolve().parent.parent


def capture(n: int, at_step: int) -> list[tuple]:
    """(state, position, inbox, mission) of every robot at ``at_step`` of the corridor run."""
    scenario = load_scenario(ROOT / "scenarios" / "corridor.toml")
    params = scenario.mission_params(n=n)
    captured: list[tuple] = []
    real_step = controller.step

    def spy(state, position, inbox, mission: Mission, broadcast=None):
        if state.step == at_step:
            captured.append((state, position, list(inbox), mission, broadcast))
        return real_step(state, position, inbox, mission, broadcast)

    import netsim.sim as sim

    sim.step = spy
    try:
        run(SimConfig(scenario.trajectory, params, Method.PROPOSED, seed=1, max_steps=at_step))
    finally:
        sim.step = real_step
    return captured


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=50)
    parser.add_argument("--at-step", type=int, default=25)
    parser.add_argument("--repeat", type=int, default=200)
    args = parser.parse_args(argv)

    cases = capture(args.n, args.at_step)
    samples: list[float] = []
    for _ in range(args.repeat):
        for state, position, inbox, mission, broadcast in cases:
            t0 = time.perf_counter_ns()
            controller.step(state, position, inbox, mission, broadcast)
            samples.append((time.perf_counter_ns() - t0) / 1000.0)
    samples.sort()
    neighbours = np.mean([len(c[2]) for c in cases])
    print(f"Alg. 2 step per robot, n={args.n}, step {args.at_step}, "
          f"{neighbours:.1f} neighbours heard on average, {len(samples)} samples")
    p90 = samples[int(0.9 * len(samples))]
    p90 = samples[int(0.9 * len(samples))]
    print(f"  median {statistics.median(samples):7.1f} us   p90 {p90:7.1f} us")

    scenario = load_scenario(ROOT / "scenarios" / "corridor.toml")
    cfg = SimConfig(scenario.trajectory, scenario.mission_params(n=args.n), Method.PROPOSED, seed=1)
    t0 = time.perf_counter()
    result = run(cfg)
    wall = time.perf_counter() - t0
    robot_steps = sum(result.metrics["alive"])
    print(f"whole simulator (step + world + metrics), corridor n={args.n}: "
          f"{len(result.metrics['step'])} steps + {result.deploy_iterations} deploy iterations "
          f"in {wall:.2f} s = {1e6 * wall / robot_steps:.0f} us per robot-step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
