"""A dead robot's ghost against the memory (``max_age``): the runs that chose ``max_age_for``.

``python bench/ghost.py --seeds 80 --max-age 10 6 [--workers 2]``: the realtime radio test's
mission in the simulator, with its radio in steps (corridor, N = 10, 20% loss, latency 1 step,
which is what 150 ms at T = 0.1 s gives in realtime: a message sent in period k is heard in
k + 2, age 1), the scenario's fault, the radio sweep's configuration
(``groundstation.analysis.radio_sweep.trial_config``: stop at the first collision or
disconnection), seeds 1 .. S of each ``max_age``.  Prints each failed run (max_age, seed,
steps, n_min / r, failure) and one line per ``max_age``: failures of S, the seeds that failed,
the mean steps and the smallest n_min of all runs.  The failure it counts is the one of
docs/radio.md, "max_age": the fault's dead robot remembered by its neighbour, which stands off
the hole while the swarm moves on.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor

from agent.core.controller import Method
from groundstation.analysis.radio_sweep import RadioTrial, trial_config
from netsim.sim.simulator import run

LOSS, LATENCY, N = 0.2, 1, 10


def run_one(job: tuple[int, int]) -> tuple[int, int, bool, int, float, str]:
    """The mission of seed ``seed`` with memory ``max_age``: (max_age, seed, success, steps,
    n_min, failure)."""
    max_age, seed = job
    trial = RadioTrial("corridor", Method.PROPOSED, N, seed, LOSS, LATENCY)
    s = run(trial_config(trial, max_age=max_age)).summary()
    return max_age, seed, bool(s["success"]), int(s["steps"]), float(s["n_min"]), str(s["failure"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--max-age", type=int, nargs="+", default=[10, 6])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    jobs = [(a, s) for a in args.max_age for s in range(1, args.seeds + 1)]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run_one, jobs))
    for a, seed, ok, steps, n_min, failure in rows:
        if not ok:
            print(f"max_age {a} seed {seed}: {steps} steps, n_min {n_min:.4f} r, {failure}")
    for a in args.max_age:
        mine = [r for r in rows if r[0] == a]
        failed = [r[1] for r in mine if not r[2]]
        print(
            f"max_age {a}: failures {len(failed)} of {len(mine)} {failed}, "
            f"mean steps {sum(r[3] for r in mine) / len(mine):.1f}, "
            f"smallest n_min {min(r[4] for r in mine):.4f} r"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
