"""The feedforward mismatch's share (``Params.mismatch_shrink``) over many seeds of one cell.

``python bench/mismatch_seeds.py SCENARIO N LOSS LATENCY [--seeds S] [--shares 0 0.5]
[--workers 2]``: the radio sweep's run of that cell (``groundstation.analysis.radio_sweep.
trial_config``: its memory, its stop at the first collision or disconnection) for seeds
1 .. S, once per share (0 is the cell without the term).  Prints one line per share: runs
that failed, runs whose n_min is below 0.05 r (the issue's bound), the smallest and the
median n_min / r, and the mean steps.  The sweep's cells have one or three seeds, and a
closest approach moves with any small change of the trajectory: this is the count behind
docs/radio.md's "A turn's feedforward".
"""

from __future__ import annotations

import argparse
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor

from agent.core.controller import Method
from groundstation.analysis.radio_sweep import RadioTrial, trial_config
from netsim.sim.simulator import run

#: the issue's bound on n_min, as a fraction of r
BOUND = 0.05


def run_one(job: tuple[RadioTrial, float]) -> tuple[float, int, bool, int, float]:
    """(share, seed, success, steps, n_min / r) of one run."""
    trial, share = job
    config = trial_config(trial, mismatch_shrink=share)
    s = run(config).summary()
    return share, trial.seed, bool(s["success"]), int(s["steps"]), float(s["n_min"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("n", type=int)
    parser.add_argument("loss", type=float)
    parser.add_argument("latency", type=int)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--shares", type=float, nargs="+", default=[0.0, 0.5])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    jobs = [
        (RadioTrial(args.scenario, Method.PROPOSED, args.n, seed, args.loss, args.latency), x)
        for x in args.shares
        for seed in range(1, args.seeds + 1)
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run_one, jobs))
    for x in args.shares:
        mine = [r for r in rows if r[0] == x]
        n_min = [r[4] for r in mine]
        low = [r[1] for r in mine if r[4] < BOUND]
        failed = [r[1] for r in mine if not r[2]]
        print(
            f"mismatch_shrink {x}: failed {len(failed)} of {len(mine)} {failed}, "
            f"n_min < {BOUND} r in {len(low)} {low}, smallest {min(n_min):.4f} r, "
            f"median {statistics.median(n_min):.4f} r, "
            f"mean steps {sum(r[3] for r in mine) / len(mine):.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
