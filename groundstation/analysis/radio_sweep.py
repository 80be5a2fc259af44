"""``swarm experiment radio``: the methods on an impaired radio (docs/radio.md).

A sweep over message loss x latency (steps) per link, for the proposed method and [14], on the
shipped scenarios, with a few seeds: success, steps, mean coverage, n_min and collisions, and the
cost in steps of each impairment against none.  Every run uses the in-process simulator's radio,
which draws exactly what the relay draws (``netsim.sim.impairment``), and age-aware robots
with the memory of ``agent.core.hearing.max_age_for(latency, loss)`` steps (both methods: it
is Alg. 1's, which they share).  [14] runs at the constant speed ``FF14_ETA`` (no speed search:
the question here is the radio, not the speed).  A run stops at its first collision or
disconnection; one that neither fails nor arrives within the scenario's step budget is
reported as stalled, with the region speed it had slowed to.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from agent.core.controller import Method
from agent.core.hearing import max_age_for
from groundstation.analysis import experiment
from groundstation.args import scenario_path
from netsim.scenario.loader import Scenario, load_scenario
from netsim.sim.impairment import Impairment
from netsim.sim.simulator import SimConfig, run

LOSSES = (0.0, 0.1, 0.3, 0.5, 0.7)
LATENCIES = (0, 1, 2, 3)
QUICK_LOSSES = (0.0, 0.3, 0.5)
QUICK_LATENCIES = (0, 1, 2)
SCENARIOS = ("corridor", "two_rooms")
NS = (20, 50)
#: [14]'s constant region speed, eta of eq. (4) (``swarm sim``'s default)
FF14_ETA = 0.1


@dataclass(frozen=True)
class RadioTrial:
    scenario: str
    method: Method
    n: int
    seed: int
    loss: float
    latency: int


@dataclass(frozen=True)
class RadioOutcome:
    trial: RadioTrial
    success: bool
    failure: str
    steps: int
    coverage_mean: float
    n_min: float
    collisions: int
    disconnected_steps: int
    admissible: bool
    v_end: float  #: the region speed (eq. 2's v, swarm mean) at the last step


def trials_for(
    scenarios: Sequence[str],
    methods: Sequence[Method],
    ns: Sequence[int],
    seeds: int,
    losses: Sequence[float],
    latencies: Sequence[int],
) -> list[RadioTrial]:
    """Every cell of the sweep, the longest (largest n, most impaired) first."""
    out = []
    for name in scenarios:
        base = load_scenario(scenario_path(name)).seed
        for method in methods:
            for n in ns:
                for s in range(seeds):
                    for loss in losses:
                        for latency in latencies:
                            out.append(RadioTrial(name, method, n, base + s, loss, latency))
    return sorted(out, key=lambda t: (-t.n, -(t.latency + 3 * t.loss)))


def config_for(scenario: Scenario, trial: RadioTrial) -> SimConfig:
    """Fig. 3's configuration of the cell (``experiment.config_for``), with the radio."""
    eta = scenario.mission_params().eta if trial.method is Method.PROPOSED else FF14_ETA
    base = experiment.config_for(
        scenario, experiment.Trial(trial.method, eta, trial.n, trial.seed), eta, scenario.max_steps
    )
    return replace(
        base,
        params=base.params.with_(max_age=max_age_for(trial.latency, trial.loss)),
        radio=Impairment(loss=trial.loss, latency_steps=trial.latency),
    )


def trial_config(trial: RadioTrial, **params: float) -> SimConfig:
    """The sweep's configuration of ``trial`` (its shipped scenario), with these ``Params``
    fields set (the bench scripts' variations of a cell)."""
    config = config_for(load_scenario(scenario_path(trial.scenario)), trial)
    return replace(config, params=config.params.with_(**params)) if params else config


def run_trial(trial: RadioTrial) -> RadioOutcome:
    result = run(trial_config(trial))
    s = result.summary()
    return RadioOutcome(
        trial,
        bool(s["success"]),
        str(s["failure"]),
        int(s["steps"]),
        float(s["coverage_mean"]),
        float(s["n_min"]),
        int(s["collisions"]),
        int(s["disconnected_steps"]),
        bool(s["admissible"]),
        float(result.metrics["v"][-1]),
    )


def run_sweep(
    trials: Sequence[RadioTrial],
    workers: int | None = None,
    on_done: Callable[[RadioOutcome], None] | None = None,
) -> list[RadioOutcome]:
    """Every trial, on ``workers`` processes (default one per core); ``on_done`` gets each
    outcome as its run ends (in the order they end)."""
    outcomes = []
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        for future in as_completed([pool.submit(run_trial, t) for t in trials]):
            outcome = future.result()
            outcomes.append(outcome)
            if on_done is not None:
                on_done(outcome)
    return outcomes


#: the columns of ``radio-runs.csv``, one run a row (``outcome_dict``)
RUN_COLUMNS = (
    *(f.name for f in fields(RadioTrial)),
    *(f.name for f in fields(RadioOutcome) if f.name != "trial"),
)


def outcome_dict(o: RadioOutcome) -> dict[str, object]:
    """One run as a row of ``radio-runs.csv``."""
    d = asdict(o)
    trial = d.pop("trial")
    trial["method"] = o.trial.method.value
    return {**trial, **d}


def outcome_of(row: dict[str, str]) -> RadioOutcome:
    """A row of ``radio-runs.csv`` back as the outcome it was written from (raises ValueError
    or KeyError on a row that is not one)."""
    trial = RadioTrial(
        row["scenario"],
        Method(row["method"]),
        int(row["n"]),
        int(row["seed"]),
        float(row["loss"]),
        int(row["latency"]),
    )
    return RadioOutcome(
        trial,
        row["success"] == "True",
        row["failure"],
        int(row["steps"]),
        float(row["coverage_mean"]),
        float(row["n_min"]),
        int(row["collisions"]),
        int(row["disconnected_steps"]),
        row["admissible"] == "True",
        float(row["v_end"]),
    )


class RunLog:
    """``radio-runs.csv`` as the sweep goes: every run appended (flushed) as it ends, so an
    interrupted sweep keeps what it ran, and the runs already in the file are not run again
    (``swarm experiment radio`` resumes where it stopped)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.done: dict[RadioTrial, RadioOutcome] = {}
        if path.exists():
            with path.open(newline="") as fh:
                for row in csv.DictReader(fh):
                    o = outcome_of(row)
                    self.done[o.trial] = o
        else:
            with path.open("w", newline="") as fh:
                csv.DictWriter(fh, fieldnames=RUN_COLUMNS).writeheader()

    def add(self, outcome: RadioOutcome) -> None:
        self.done[outcome.trial] = outcome
        with self.path.open("a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=RUN_COLUMNS).writerow(outcome_dict(outcome))


def _verdict(group: Sequence[RadioOutcome]) -> str:
    """ok (all seeds succeeded), or the first failure kind: collision, disconnected,
    stalled (no failure, no arrival: slowed down), coverage, inadmissible."""
    if all(o.success for o in group):
        return "ok"
    for kind in ("collision", "disconnected", "inadmissible", "coverage"):
        if any(kind in o.failure for o in group):
            return kind
    return "stalled"


def table_rows(outcomes: Sequence[RadioOutcome]) -> list[dict[str, object]]:
    """One row per (scenario, method, n, loss, latency), over the seeds; ``cost`` is the
    mean steps of the successes against the same cell without impairment."""
    groups: dict[tuple, list[RadioOutcome]] = {}
    for o in outcomes:
        t = o.trial
        groups.setdefault((t.scenario, t.method.value, t.n, t.loss, t.latency), []).append(o)
    rows = []
    for key in sorted(groups):
        group = groups[key]
        ok = [o for o in group if o.success]
        rows.append(
            {
                "scenario": key[0],
                "method": key[1],
                "n": key[2],
                "loss": key[3],
                "latency": key[4],
                "seeds": len(group),
                "succeeded": len(ok),
                "verdict": _verdict(group),
                "steps": round(float(np.mean([o.steps for o in ok]))) if ok else None,
                "coverage_mean": float(np.mean([o.coverage_mean for o in group])),
                "n_min": float(min(o.n_min for o in group)),
                "collisions": sum(o.collisions for o in group),
                "disconnected_steps": sum(o.disconnected_steps for o in group),
                "admissible": all(o.admissible for o in group),
                "v_end": float(np.mean([o.v_end for o in group])),
            }
        )
    base = {
        (r["scenario"], r["method"], r["n"]): r["steps"]
        for r in rows
        if r["loss"] == 0.0 and r["latency"] == 0
    }
    for r in rows:
        b = base.get((r["scenario"], r["method"], r["n"]))
        r["cost"] = None if (b is None or r["steps"] is None) else r["steps"] / b
    return rows


def markdown_table(rows: Sequence[dict[str, object]]) -> str:
    """One block per (scenario, method, n): a row per loss, a column per latency; each cell
    is the verdict, the steps (x the unimpaired steps), n_min / r and the collisions."""
    lats = sorted({int(r["latency"]) for r in rows})  # type: ignore[call-overload]
    cell = {(r["scenario"], r["method"], r["n"], r["loss"], r["latency"]): r for r in rows}
    out = []
    for scenario, method, n in sorted({(r["scenario"], r["method"], r["n"]) for r in rows}):
        out += [f"**{scenario}, {method}, n = {n}**", ""]
        out.append("| loss | " + " | ".join(f"latency {k}" for k in lats) + " |")
        out.append("|---|" + "---|" * len(lats))
        for loss in sorted({r["loss"] for r in rows if r["n"] == n}):  # type: ignore[type-var]
            parts = []
            for k in lats:
                r = cell.get((scenario, method, n, loss, k))
                if r is None:
                    parts.append("")
                    continue
                steps = "" if r["steps"] is None else f" {r['steps']} steps"
                cost = "" if r["cost"] is None else f" (x{float(r['cost']):.2f})"  # type: ignore[arg-type]
                parts.append(
                    f"{r['verdict']} {r['succeeded']}/{r['seeds']}{steps}{cost}, "
                    f"n_min {float(r['n_min']):.3f}, coll {r['collisions']}"  # type: ignore[arg-type]
                )
            out.append(f"| {100 * float(loss):.0f}% | " + " | ".join(parts) + " |")  # type: ignore[arg-type]
        out.append("")
    return "\n".join(out)


#: verdict colours of the figure
_COLOURS = {
    "ok": "#4caf50",
    "stalled": "#ffc107",
    "coverage": "#ff9800",
    "disconnected": "#e57373",
    "inadmissible": "#9c27b0",
    "collision": "#b71c1c",
}


def radio_figure(rows: Sequence[dict[str, object]], path: Path) -> Path:
    """One panel per (scenario, method, n): loss (rows) x latency (columns), coloured by the
    verdict, with the steps (or the failure) and n_min / r written in."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    panels = sorted({(r["scenario"], r["method"], r["n"]) for r in rows})
    losses = sorted({float(r["loss"]) for r in rows})  # type: ignore[arg-type]
    lats = sorted({int(r["latency"]) for r in rows})  # type: ignore[call-overload]
    cols = min(4, len(panels))
    nrows = -(-len(panels) // cols)
    fig = Figure(figsize=(3.2 * cols, 2.6 * nrows + 0.4))
    FigureCanvasAgg(fig)
    cell = {(r["scenario"], r["method"], r["n"], r["loss"], r["latency"]): r for r in rows}
    for index, (scenario, method, n) in enumerate(panels):
        ax = fig.add_subplot(nrows, cols, index + 1)
        for yi, loss in enumerate(losses):
            for xi, lat in enumerate(lats):
                r = cell.get((scenario, method, n, loss, lat))
                if r is None:
                    continue
                colour = _COLOURS[str(r["verdict"])]
                ax.add_patch(Rectangle((xi - 0.5, yi - 0.5), 1, 1, color=colour))
                top = str(r["steps"]) if r["steps"] is not None else str(r["verdict"])
                n_min = float(r["n_min"])  # type: ignore[arg-type]
                ax.text(xi, yi, f"{top}\n{n_min:.3f}", ha="center", va="center", fontsize=7)
        ax.set_xlim(-0.5, len(lats) - 0.5)
        ax.set_ylim(-0.5, len(losses) - 0.5)
        ax.set_xticks(range(len(lats)), [str(k) for k in lats])
        ax.set_yticks(range(len(losses)), [f"{100 * x:.0f}%" for x in losses])
        ax.set_xlabel("latency [steps]")
        ax.set_ylabel("loss")
        ax.set_title(f"{scenario}, {method}, n={n}", fontsize=9)
    fig.suptitle("radio: verdict, steps (or failure) and n_min / r", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
