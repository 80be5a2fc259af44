"""The spread alarm's thresholds (eq. 1's fourth term, docs/radio.md): the runs they were chosen on.

``python bench/spread_thresholds.py WARNING ALARM [--workers 2]``: the proposed method at 30%
and 50% loss, latency 0 (where the term acts: with latency it is 0), both shipped scenarios,
n = 20 and 50, three seeds each: the radio sweep's cells and configuration
(``groundstation.analysis.radio_sweep``: its seeds, its memory ``max_age_for``, its stop at
the first collision or disconnection; docs/radio.md's table was measured with ``max_age`` 8 at
both losses, before that rule), with ``Params.spread_warning`` and ``spread_alarm`` set.  Prints
one line per run (scenario, n, seed, loss, success, steps, n_min / r, failure) and a last
line: failures, the smallest n_min, how many below 0.05 r, and the steps of all runs
together.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor

from agent.core.controller import Method
from groundstation.analysis.radio_sweep import RadioTrial, trial_config, trials_for
from netsim.sim.simulator import run


def run_one(job: tuple[RadioTrial, float, float]) -> tuple[RadioTrial, bool, int, float, str]:
    """The sweep's run of ``trial`` with the two thresholds: (trial, success, steps, n_min,
    failure)."""
    trial, warning, alarm = job
    s = run(trial_config(trial, spread_warning=warning, spread_alarm=alarm)).summary()
    return trial, bool(s["success"]), int(s["steps"]), float(s["n_min"]), str(s["failure"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("warning", type=float)
    parser.add_argument("alarm", type=float)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    trials = trials_for(["corridor", "two_rooms"], [Method.PROPOSED], [20, 50], 3, [0.3, 0.5], [0])
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run_one, [(t, args.warning, args.alarm) for t in trials]))
    for t, success, steps, n_min, failure in rows:
        print(t.scenario, t.n, t.seed, t.loss, success, steps, round(n_min, 4), failure)
    print(
        f"warning {args.warning} r, alarm {args.alarm} r: "
        f"failures {sum(1 for r in rows if not r[1])} of {len(rows)}, "
        f"smallest n_min {round(min(r[3] for r in rows), 4)}, "
        f"below 0.05 r: {sum(1 for r in rows if r[3] < 0.05)}, "
        f"steps {sum(r[2] for r in rows)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
