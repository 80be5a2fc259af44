"""Per-robot cost of one Alg. 2 step (cell + centroid + control), on a realistic swarm state.

Runs the corridor scenario in the simulator until mid-mission, freezes every robot's state,
position and inbox there, then times

* ``agent.core.controller.step`` for each robot, many times (what a robot's own process runs), and
* ``netsim.sim.batch.batch_step`` for all robots at once (what the vectorised simulator runs),
  amortised: the time of one batch divided by the robots in it;

and the whole simulator's cost per robot-step (step + world + metrics, initial deployment
excluded) both ways, checking that the two runs give the same result.  Prints medians (and
the best of the runs, the least disturbed by other load).  Repeatable: fixed seed; timings
vary with the machine's load.

    python bench/bench_step.py [-n 50] [--repeat 200] [--runs 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import agent.core.controller as controller
from agent.core.controller import Method, Mission
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.batch import BatchMessages, BatchState, Heard, batch_step
from netsim.sim.batch_geometry import RegionMemo
from netsim.sim.simulator import SimConfig, initial_deployment, run

ROOT = Path(__file__).resolve().parent.parent


def capture(n: int, at_step: int) -> list[tuple]:
    """(state, position, inbox, mission, broadcast) of every robot at ``at_step`` of the
    corridor run."""
    scenario = load_scenario(SCENARIO_DIR / "corridor.toml")
    params = scenario.mission_params(n=n)
    captured: list[tuple] = []
    real_step = controller.step

    def spy(state, position, inbox, mission: Mission, broadcast=None, hold=False, memory=()):
        if state.step == at_step:
            captured.append((state, position, list(inbox), mission, broadcast))
        return real_step(state, position, inbox, mission, broadcast, hold, memory)

    import netsim.sim.simulator as sim

    sim.step = spy
    try:
        run(SimConfig(scenario.trajectory, params, Method.PROPOSED, seed=1, max_steps=at_step))
    finally:
        sim.step = real_step
    return captured


def time_per_robot(cases: list[tuple], repeat: int) -> list[float]:
    """Microseconds of each ``agent.core.controller.step`` call."""
    samples: list[float] = []
    for _ in range(repeat):
        for state, position, inbox, mission, broadcast in cases:
            t0 = time.perf_counter_ns()
            controller.step(state, position, inbox, mission, broadcast)
            samples.append((time.perf_counter_ns() - t0) / 1000.0)
    return samples


def time_batched(cases: list[tuple], repeat: int) -> tuple[list[float], bool]:
    """Microseconds per robot of each ``batch_step`` over all of ``cases``, and whether its
    outputs equal the per-robot step's.  Each call gets the region memo the simulator's would
    hold (the robots' previous estimates, computed the step before)."""
    mission = cases[0][3]
    outbox_msgs = {m.sender: m for case in cases for m in case[2]}
    outbox = BatchMessages.from_messages(list(outbox_msgs.values()))
    state = BatchState.from_states([c[0] for c in cases])
    heard = Heard.from_inboxes(state.robots, [c[2] for c in cases], outbox)
    positions = np.array([c[1] for c in cases])
    told = np.array([math.nan if c[4] is None else c[4] for c in cases])

    def memo() -> RegionMemo:
        warm = RegionMemo(mission.trajectory)
        warm.rows(state.progress_prev)
        return warm

    samples: list[float] = []
    for _ in range(repeat):
        m = memo()
        t0 = time.perf_counter_ns()
        out = batch_step(state, positions, heard, outbox, mission, told, memo=m)
        samples.append((time.perf_counter_ns() - t0) / 1000.0 / len(cases))
    reference = [controller.step(*c[:3], c[3], c[4]) for c in cases]
    return samples, out.step_outputs() == reference


def whole_simulator(cfg: SimConfig, runs: int) -> tuple[list[float], object, int]:
    """Microseconds per robot-step of ``run(cfg)`` from a CVT (deployment excluded)."""
    start, _ = initial_deployment(cfg)
    walls = []
    for _ in range(runs):
        t0 = time.perf_counter()
        result = run(cfg, start)
        walls.append(time.perf_counter() - t0)
    robot_steps = sum(result.metrics["alive"])
    return [1e6 * w / robot_steps for w in walls], result, len(result.metrics["step"])


def same_result(a, b) -> bool:
    return (
        a.metrics == b.metrics
        and len(a.positions) == len(b.positions)
        and all(
            np.array_equal(x, y, equal_nan=True)
            for x, y in zip(a.positions, b.positions, strict=True)
        )
        and (a.steps, a.success, a.removed) == (b.steps, b.success, b.removed)
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=50)
    parser.add_argument("--at-step", type=int, default=25)
    parser.add_argument("--repeat", type=int, default=200)
    parser.add_argument("--runs", type=int, default=3, help="whole-simulator runs each way")
    args = parser.parse_args(argv)

    cases = capture(args.n, args.at_step)
    neighbours = np.mean([len(c[2]) for c in cases])
    print(f"Alg. 2 step per robot, n={args.n}, step {args.at_step}, "
          f"{neighbours:.1f} neighbours heard on average")
    per_robot = sorted(time_per_robot(cases, args.repeat))
    p90 = per_robot[int(0.9 * len(per_robot))]
    print(f"  agent.core.controller.step, per robot:  median {statistics.median(per_robot):7.1f} us"
          f"   p90 {p90:7.1f} us   ({len(per_robot)} calls)")
    batched, agree = time_batched(cases, args.repeat)
    print(f"  netsim.sim.batch.batch_step, amortised: median {statistics.median(batched):7.1f} us"
          f"   best {min(batched):7.1f} us   ({len(batched)} batches of {len(cases)};"
          f" outputs {'equal' if agree else 'DIFFER'})")

    scenario = load_scenario(SCENARIO_DIR / "corridor.toml")
    cfg = SimConfig(scenario.trajectory, scenario.mission_params(n=args.n), Method.PROPOSED,
                    seed=1, fault=scenario.fault, cvt_tolerance=scenario.cvt_tolerance)
    print(f"whole simulator (step + world + metrics), corridor n={args.n}, {args.runs} runs:")
    results = []
    vectorised = dataclasses.replace(cfg, vectorised=True)
    for label, c in (("per robot ", cfg), ("vectorised", vectorised)):
        us, result, steps = whole_simulator(c, args.runs)
        results.append(result)
        print(f"  {label}: {steps} steps, median {statistics.median(us):6.1f} us"
              f"   best {min(us):6.1f} us per robot-step")
    print(f"  same SimResult both ways: {same_result(*results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
