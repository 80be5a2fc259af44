"""The paper's Fig. 3 experiment: methods x swarm sizes x seeds, on both cores.

For the baselines (plain Lloyd, [14]) the region moves at a constant speed that has to be
guessed; as in the paper, we report the fastest trial that succeeded.  The search starts at
``eta = 0.4`` (fraction of r per step), halves until a trial succeeds, then bisects (in log
scale) between the fastest success and the slowest failure.  Success is monotone in speed
only roughly, so this finds *a* fast success, not provably the fastest: the table says which
speed it was.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict

import numpy as np

from agent.core.controller import Method
from netsim.scenario.loader import Scenario
from netsim.sim.simulator import SimConfig, SimResult, run
from netsim.sim.simulator import initial_deployment as sim_initial_deployment

DEFAULT_NS = (10, 20, 50, 100, 150, 200, 300)
DEFAULT_ETAS = (0.2, 0.4, 0.6)


@dataclass(frozen=True)
class Trial:
    """One table cell: a method (with its eta) on n robots with one seed."""

    method: Method
    eta: float  #: proposed: the prudency; baselines: ignored (searched)
    n: int
    seed: int


@dataclass(frozen=True)
class Outcome:
    trial: Trial
    success: bool
    steps: int
    coverage_mean: float
    coverage_sd: float
    coverage_disk_mean: float
    n_min: float
    e_max: float
    speed: float  #: the eta that ran (proposed: the prudency; baselines: the speed found)
    trials_run: int  #: simulations this cell took (baseline speed search)


def config_for(scenario: Scenario, trial: Trial, eta: float, max_steps: int) -> SimConfig:
    params = scenario.mission_params(
        n=trial.n, eta=trial.eta if trial.method is Method.PROPOSED else 0.4
    )
    return SimConfig(
        trajectory=scenario.trajectory,
        params=params,
        method=trial.method,
        seed=trial.seed,
        constant_eta=eta,
        fault=scenario.fault,
        max_steps=max_steps,
        cvt_tolerance=scenario.cvt_tolerance,
        stop_on_failure=True,
        vectorised=True,  # netsim.sim.batch: the per-robot step's numbers, several times faster
    )


def initial_deployment(scenario: Scenario, n: int, seed: int) -> np.ndarray:
    """The CVT over Q_0 every method of (n, seed) starts from (the one ``sim.run`` makes)."""
    return sim_initial_deployment(
        config_for(scenario, Trial(Method.PROPOSED, 0.4, n, seed), 0.4, 1)
    )[0]


def _steps_budget(scenario: Scenario, r: float, eta: float) -> int:
    """Steps a constant-speed run needs to cross the trajectory, with room to converge."""
    path = sum(scenario.trajectory.leg_lengths)
    return min(scenario.max_steps * 20, math.ceil(1.5 * path / (eta * r)) + 500)


def _outcome(trial: Trial, result: SimResult, speed: float, trials_run: int) -> Outcome:
    s = result.summary()
    return Outcome(
        trial,
        bool(s["success"]),
        int(s["steps"]),
        float(s["coverage_mean"]),
        float(s["coverage_sd"]),
        float(s["coverage_disk_mean"]),
        float(s["n_min"]),
        float(s["e_max"]),
        speed,
        trials_run,
    )


def run_trial(scenario: Scenario, trial: Trial, start: np.ndarray, refine: int = 3) -> Outcome:
    """One table cell (module docstring for the baselines' speed search)."""
    r = scenario.mission_params(n=trial.n).r
    if trial.method is Method.PROPOSED:
        cfg = config_for(scenario, trial, trial.eta, scenario.max_steps)
        return _outcome(trial, run(cfg, start), trial.eta, 1)

    def attempt(eta: float) -> SimResult:
        return run(config_for(scenario, trial, eta, _steps_budget(scenario, r, eta)), start)

    eta, count = 0.4, 0
    best: tuple[float, SimResult] | None = None
    slowest_fail: float | None = None
    last: SimResult | None = None
    while eta >= 0.002:
        count += 1
        last = attempt(eta)
        if last.success:
            best = (eta, last)
            break
        slowest_fail = eta
        eta /= 2.0
    if best is None:
        assert last is not None
        return _outcome(trial, last, eta * 2.0, count)
    if slowest_fail is not None:
        lo, hi = best[0], slowest_fail
        for _ in range(refine):
            mid = math.sqrt(lo * hi)
            count += 1
            res = attempt(mid)
            if res.success:
                lo, best = mid, (mid, res)
            else:
                hi = mid
    return _outcome(trial, best[1], best[0], count)


def trials_for(
    ns: Sequence[int],
    etas: Sequence[float],
    seeds: Sequence[int],
    methods: Iterable[Method],
    lloyd_max_n: int,
) -> list[Trial]:
    """The sweep; Lloyd only up to ``lloyd_max_n`` robots (the paper stops at 50)."""
    out: list[Trial] = []
    for n in ns:
        for seed in seeds:
            for method in methods:
                if method is Method.PROPOSED:
                    out.extend(Trial(method, eta, n, seed) for eta in etas)
                elif method is Method.LLOYD and n > lloyd_max_n:
                    continue
                else:
                    out.append(Trial(method, 0.0, n, seed))
    # longest first, so the two cores finish together
    cost = {Method.LLOYD: 40.0, Method.FF14: 6.0, Method.PROPOSED: 1.0}
    return sorted(out, key=lambda t: -cost[t.method] * t.n**1.5)


def _deploy_job(args: tuple[Scenario, int, int]) -> tuple[int, int, np.ndarray]:
    scenario, n, seed = args
    return n, seed, initial_deployment(scenario, n, seed)


def _trial_job(args: tuple[Scenario, Trial, np.ndarray]) -> Outcome:
    scenario, trial, start = args
    return run_trial(scenario, trial, start)


def run_sweep(
    scenario: Scenario,
    trials: Sequence[Trial],
    workers: int | None = None,
    on_done: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """Run every trial, ``workers`` processes (default: one per core)."""
    workers = workers or os.cpu_count() or 1
    keys = sorted({(t.n, t.seed) for t in trials})
    outcomes: list[Outcome] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        starts = {
            (n, seed): pos
            for n, seed, pos in pool.map(_deploy_job, [(scenario, n, s) for n, s in keys])
        }
        jobs = [(scenario, t, starts[(t.n, t.seed)]) for t in trials]
        for outcome in pool.map(_trial_job, jobs):
            outcomes.append(outcome)
            if on_done is not None:
                on_done(outcome)
    return outcomes


def label(method: Method, eta: float) -> str:
    return (
        f"proposed eta={eta:g}"
        if method is Method.PROPOSED
        else {
            Method.FF14: "[14] feedforward",
            Method.LLOYD: "Lloyd",
        }[method]
    )


class TableRow(TypedDict):
    """One (method, eta, n) of Fig. 3: over its seeds, the mean of each figure (``steps`` over
    the successful seeds, None when none succeeded), the worst n_min and e_max."""

    method: str
    label: str
    eta: float
    n: int
    seeds: int
    succeeded: int
    success: bool
    steps: int | None
    coverage_mean: float
    coverage_sd: float
    coverage_disk_mean: float
    n_min: float
    e_max: float
    speed: float
    trials_run: int


def table_rows(outcomes: Sequence[Outcome]) -> list[TableRow]:
    """One row per (method, eta, n): means over seeds."""
    groups: dict[tuple[Method, float, int], list[Outcome]] = {}
    for o in outcomes:
        groups.setdefault((o.trial.method, o.trial.eta, o.trial.n), []).append(o)
    order = {Method.LLOYD: 0, Method.FF14: 1, Method.PROPOSED: 2}
    rows: list[TableRow] = []
    for (method, eta, n), group in sorted(
        groups.items(), key=lambda kv: (order[kv[0][0]], kv[0][1], kv[0][2])
    ):
        ok = [o for o in group if o.success]
        rows.append(
            {
                "method": method.value,
                "label": label(method, eta),
                "eta": eta,
                "n": n,
                "seeds": len(group),
                "succeeded": len(ok),
                "success": len(ok) == len(group),
                "steps": round(float(np.mean([o.steps for o in ok]))) if ok else None,
                "coverage_mean": float(np.mean([o.coverage_mean for o in group])),
                "coverage_sd": float(np.sqrt(np.mean([o.coverage_sd**2 for o in group]))),
                "coverage_disk_mean": float(np.mean([o.coverage_disk_mean for o in group])),
                "n_min": float(min(o.n_min for o in group)),
                "e_max": float(max(o.e_max for o in group)),
                "speed": float(np.mean([o.speed for o in group])),
                "trials_run": sum(o.trials_run for o in group),
            }
        )
    return rows


def write_csv(rows: Sequence[Mapping[str, object]], path: Path) -> None:
    """The rows as CSV, one column per key of the first (Fig. 3's table, the radio sweep's)."""
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def markdown_table(rows: Sequence[TableRow]) -> str:
    """The table as Markdown: one line per method, one column per n (steps, coverage)."""
    ns = sorted({r["n"] for r in rows})
    labels: list[str] = []
    for r in rows:
        if r["label"] not in labels:
            labels.append(r["label"])
    cell = {(r["label"], r["n"]): r for r in rows}
    out = ["| method | " + " | ".join(f"n={n}" for n in ns) + " |", "|---|" + "---|" * len(ns)]
    for lab in labels:
        parts = []
        for n in ns:
            row = cell.get((lab, n))
            if row is None:
                parts.append("")
                continue
            steps = "fail" if row["steps"] is None else f"{row['steps']} steps"
            extra = f", v={row['speed']:.3g}" if row["method"] != "proposed" else ""
            parts.append(
                f"{steps}, {100 * row['coverage_mean']:.1f}% "
                f"({row['succeeded']}/{row['seeds']} ok{extra})"
            )
        out.append(f"| {lab} | " + " | ".join(parts) + " |")
    return "\n".join(out)
