"""Where a radio sweep run comes closest, and what one robot did meanwhile.

``python bench/closest_approach.py SCENARIO N SEED LOSS LATENCY [--max-age A]
[--mismatch-shrink M] [--robot I --steps K0 K1]``: the sweep's run of that cell
(``groundstation.analysis.radio_sweep.trial_config``: its memory unless ``--max-age``, the
feedforward mismatch's share unless ``--mismatch-shrink``, 0 being the cell without it; its
stop at the first collision or disconnection).  Prints the
summary, the five steps with the closest pairs (step, robots, distance / r), and with
``--robot`` that robot's step reports from K0 to K1: its n_i, d_i, o, u (fractions of r), v,
progress, and each neighbour within r it used with its age and rho_j / r.  Used for
docs/radio_sweep.md's n = 50 corridor at 10% loss + latency 1.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np

import agent.core.controller as controller
import netsim.sim.simulator as simulator
from agent.core.controller import Method, Point, RobotState, StepOutput
from groundstation.analysis.radio_sweep import RadioTrial, trial_config


def closest_pairs(
    positions: list[np.ndarray], r: float, count: int
) -> list[tuple[float, int, int, int]]:
    """(distance / r, step, i, j) of each step's closest pair of live robots, closest first."""
    out = []
    for k, q in enumerate(positions):
        live = np.nonzero(~np.isnan(q[:, 0]))[0]
        d = np.linalg.norm(q[live, None] - q[None, live], axis=2)
        np.fill_diagonal(d, np.inf)
        a, b = np.unravel_index(np.argmin(d), d.shape)
        out.append((float(d[a, b]) / r, k, int(live[a]), int(live[b])))
    return sorted(out)[:count]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("n", type=int)
    parser.add_argument("seed", type=int)
    parser.add_argument("loss", type=float)
    parser.add_argument("latency", type=int)
    parser.add_argument("--max-age", type=int)
    parser.add_argument("--mismatch-shrink", type=float)
    parser.add_argument("--robot", type=int)
    parser.add_argument("--steps", type=int, nargs=2, default=(0, 10**9))
    args = parser.parse_args(argv)
    trial = RadioTrial(args.scenario, Method.PROPOSED, args.n, args.seed, args.loss, args.latency)
    overrides: dict[str, float] = {}
    if args.max_age is not None:
        overrides["max_age"] = args.max_age
    if args.mismatch_shrink is not None:
        overrides["mismatch_shrink"] = args.mismatch_shrink
    config = trial_config(trial, **overrides)
    r = config.params.r
    k0, k1 = args.steps
    watched = {"on": False}

    # the step function the simulator calls, and the neighbourhood inside it, wrapped to print
    step, neighbourhood = simulator.step, controller.neighbourhood

    def used(*a: Any, **kw: Any) -> tuple[list[tuple[int, Point]], list[float], list[int]]:
        near, rho, ages = neighbourhood(*a, **kw)
        if watched["on"]:
            p = a[5]
            for (j, q), x, age in zip(near, rho, ages, strict=True):
                if math.hypot(q[0] - p[0], q[1] - p[1]) <= r:
                    print(f"    neighbour {j}: age {age}, rho {x / r:.4f}")
        return near, rho, ages

    def reported(state: RobotState, *a: Any) -> StepOutput:
        watched["on"] = state.robot == args.robot and k0 <= state.step <= k1
        if watched["on"]:
            print(f"  step {state.step}, robot {state.robot}:")
        out = step(state, *a)
        if watched["on"]:
            d, rep = out.report.deploy, out.report
            print(
                f"    n_i {d.n_i / r:.3f}, d_i {d.d_i / r:.3f}, o {rep.overspeed_local:.2f}, "
                f"u {rep.staleness / r:.3f}, v {out.state.velocity.x:.4f}, "
                f"progress {out.state.progress:.4f}"
            )
        return out

    simulator.step = reported  # type: ignore[assignment]
    controller.neighbourhood = used
    result = simulator.run(config)
    s = result.summary()
    print(
        f"max_age {config.params.max_age}, mismatch_shrink {config.params.mismatch_shrink}: "
        f"success {s['success']}, {s['steps']} steps, "
        f"n_min {s['n_min']:.4f} r {s['failure']}"
    )
    for d, k, i, j in closest_pairs(result.positions, r, 5):
        print(f"step {k}: robots {i} and {j} at {d:.4f} r")
    return 0


if __name__ == "__main__":
    sys.exit(main())
