"""How a mission is judged: one step's metric row, the end, the success rule, the fault.

The one definition used by the in-process simulator (``netsim.sim.simulator.run``), the
ground station's monitor of ``swarm up`` (``groundstation.record.monitor.Monitor``) and the
report of a recording (``groundstation.record.report``, through the same Monitor), so the three
print the same numbers for the same mission.  Pure functions over arrays and dataclasses: the
callers measure (positions, the robots' reports) and keep the time; nothing here does I/O.

The paper's success (Sec. I, V): the swarm reaches a CVT over the final region while it stays
connected, no two robots collide, and the coverage of the region is high.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NotRequired, TypedDict

import numpy as np

from agent.core.cell import Cell, polygon_halfplanes
from agent.core.controller import Method
from agent.core.region import as_points, polygon_area, pose_distance
from netsim.sim.metrics import PairStats, cell_coverage, true_coverage

#: columns of the per-step metrics table, in order
METRIC_COLUMNS = (
    "step",
    "alive",
    "progress",
    "progress_spread",
    "coverage_disk",
    "coverage_cell",
    "n_min",
    "e_max",
    "d_max",
    "region_d",
    "connected",
    "collisions",
    "residual",
    "v",
    "o",
)

#: one row of the table: column -> value (``connected`` a bool, ``step``, ``alive`` and
#: ``collisions`` ints, the rest floats)
MetricRow = dict[str, float | int | bool]


class Summary(TypedDict):
    """A run's outcome (``SimResult.summary``, ``swarm sim --json``): distances / r, coverage
    as fractions; the commands that write files add their paths."""

    method: str
    success: bool
    steps: int
    failure: str
    coverage_mean: float
    coverage_min: float
    coverage_sd: float
    coverage_disk_mean: float
    coverage_disk_min: float
    n_min: float
    e_max: float
    d_max: float
    disconnected_steps: int
    collisions: int
    admissible: bool  #: no robot moved more than r in one step (:func:`inadmissible_move`)
    until_step: int  #: the last step the figures cover (the failed one, after a failure)
    robots_start: int
    robots_end: int
    r: float
    eta: float
    seed: int
    csv: NotRequired[str]  #: the per-step metrics
    png: NotRequired[str]  #: the mission figure
    md: NotRequired[str]  #: the Markdown report (``swarm gs report``)
    note: NotRequired[str]  #: what the recording could not tell (``swarm gs report``)
    lost: NotRequired[dict[str, str]]  #: robot -> why it was lost (``swarm up``)
    rejoined: NotRequired[dict[str, int]]  #: robot -> the step it came back at (``swarm up``)


@dataclass(frozen=True, slots=True)
class StepView:
    """What the metrics need of one step of every live robot (rows in live order)."""

    e: np.ndarray  #: e_i of Alg. 1
    d: np.ndarray  #: d_i of Alg. 1
    velocity: np.ndarray  #: v after the step (consensus state x)
    overspeed: np.ndarray  #: o after the step (consensus state x)
    coverage_disk: float  #: ``true_coverage(...).ratio`` (positions before the step)
    residual: float  #: ``true_coverage(...).residual``
    coverage_cell: float  #: ``cell_coverage`` of the cells the robots computed
    #: the simulator engine's own result, handed back to it (None when measured from telemetry)
    outputs: object = None


def measured_view(
    positions: np.ndarray,
    neighbours: list[np.ndarray],
    region: np.ndarray,
    r: float,
    cells: Sequence[Cell],
    e: Sequence[float] | np.ndarray,
    d: Sequence[float] | np.ndarray,
    velocity: Sequence[float] | np.ndarray,
    overspeed: Sequence[float] | np.ndarray,
    outputs: object = None,
) -> StepView:
    """One step measured with ``netsim.sim.metrics`` against the true region: the true
    positions (and who is within r of whom) give the coverage by disks and the CVT residual,
    the cells the robots computed give the coverage by cells."""
    cov = true_coverage(positions, neighbours, region, r)
    halfplanes = polygon_halfplanes(as_points(region))
    return StepView(
        np.asarray(e, dtype=float),
        np.asarray(d, dtype=float),
        np.asarray(velocity, dtype=float),
        np.asarray(overspeed, dtype=float),
        cov.ratio,
        cov.residual,
        cell_coverage(list(cells), halfplanes, polygon_area(region)),
        outputs,
    )


def region_progress(step: int, progress: np.ndarray, schedule: Sequence[float] | None) -> float:
    """The true region's progress at ``step``: the operator's schedule for the baselines
    (Sec. V: they are told the pose), else the mean of the robots' own estimates sigma^i."""
    if schedule is not None:
        return schedule[min(step, len(schedule) - 1)]
    return float(np.mean(progress))


def at_final_cvt(
    true_sigma: float,
    progress: np.ndarray,
    residual: float,
    final: float,
    schedule: Sequence[float] | None,
    cvt_tolerance: float,
) -> bool:
    """The end of a mission: the region at its final pose and the swarm at a CVT over it
    (CVT residual / r below ``cvt_tolerance``).  Proposed: every robot's own estimate has
    arrived too (its sigma^i at the final progress); baselines: the operator's pose counts."""
    at_end = true_sigma >= final and (schedule is not None or bool(np.all(progress >= final)))
    return bool(at_end and residual < cvt_tolerance)


def metric_row(
    step: int,
    true_sigma: float,
    progress: np.ndarray,
    stats: PairStats,
    view: StepView,
    region: np.ndarray,
    prev_region: np.ndarray | None,
    r: float,
    schedule: Sequence[float] | None,
) -> MetricRow:
    """Row ``step`` of the metrics table (distances / r; ``netsim.sim.metrics`` defines them).

    ``v`` is the swarm's speed: the mean consensus velocity of the robots (proposed), or the
    operator's leg of this step (baselines, eq. (4) at the constant eta)."""
    if schedule is None:
        v = float(np.mean(view.velocity))
    else:
        v = schedule[step + 1] - schedule[step] if step + 1 < len(schedule) else 0.0
    return {
        "step": step,
        "alive": len(progress),
        "progress": true_sigma,
        "progress_spread": float(np.max(progress) - np.min(progress)),
        "coverage_disk": view.coverage_disk,
        "coverage_cell": view.coverage_cell,
        "n_min": stats.n_min / r,
        "e_max": float(np.max(view.e)) / r,
        "d_max": float(np.max(view.d)) / r,
        "region_d": 0.0 if prev_region is None else pose_distance(prev_region, region) / r,
        "connected": stats.connected,
        "collisions": stats.collisions,
        "residual": view.residual,
        "v": v,
        "o": float(np.mean(view.overspeed)),
    }


def append_row(metrics: dict[str, list[float]], row: MetricRow) -> None:
    """Add ``row`` to a table held as one list per column."""
    for column in METRIC_COLUMNS:
        metrics[column].append(row[column])


def step_failure(step: int, stats: PairStats) -> str:
    """Why step ``step`` breaks the mission ("" when it does not): the r-disk graph is
    disconnected, or two robots are closer than the safety distance (Sec. IV-A)."""
    if not stats.connected:
        return f"disconnected at step {step}"
    if stats.collisions:
        return f"collision at step {step}"
    return ""


#: a robot that moves farther than this (in r) in one step makes a move the paper calls not
#: admissible in practice (Sec. IV-B, the tuning of eta)
INADMISSIBLE_STEP_R = 1.0


def inadmissible_move(metrics: dict[str, list[float]]) -> str:
    """Why the run is not admissible ("" when it is): the first step in which some robot moved
    more than r; such a run is no success, whatever else it did."""
    for k, d in zip(metrics["step"], metrics["d_max"], strict=True):
        if d > INADMISSIBLE_STEP_R:
            return f"inadmissible: a robot moved {d:.3g} r in one step at step {k}"
    return ""


def failed_row(metrics: dict[str, list[float]]) -> int | None:
    """The row of the first disconnected or colliding step (:func:`step_failure`), or None:
    a failed run's summary gives its figures up to that row."""
    for row, (connected, collisions) in enumerate(
        zip(metrics["connected"], metrics["collisions"], strict=True)
    ):
        if not connected or collisions:
            return row
    return None


@dataclass(frozen=True, slots=True)
class Outcome:
    """How a mission ended."""

    success: bool
    steps: int  #: steps until the CVT over the final region (or until the run ended)
    failure: str  #: "" on success, else the first reason


def outcome(
    cvt_reached_at: int | None,
    rows: int,
    coverage_cell: Sequence[float],
    failure: str,
    max_steps: int,
    min_coverage_mean: float,
) -> Outcome:
    """The success rule: the mission reached a CVT over the final region (``cvt_reached_at``),
    no step failed (``failure``: the first :func:`step_failure`, or why the run stopped), and
    the mean coverage by cells of the ``rows`` steps is at least ``min_coverage_mean``
    (Sec. I: "the coverage of the region is high")."""
    steps = cvt_reached_at if cvt_reached_at is not None else max(rows - 1, 0)
    if not failure and cvt_reached_at is None:
        failure = f"no CVT over the final region within {max_steps} steps"
    if not failure:
        mean = float(np.mean(coverage_cell))
        if mean < min_coverage_mean:
            failure = f"mean coverage {100 * mean:.1f}% below {100 * min_coverage_mean:.0f}%"
    return Outcome(not failure, steps, failure)


def fault_due(at_progress: float, true_sigma: float) -> bool:
    """A scenario's fault strikes once the true region has passed ``at_progress``."""
    return true_sigma >= at_progress


def fault_victims(
    live: Sequence[int], fraction: float, seed: int, method: Method, leader: int
) -> list[int]:
    """The robots a fault removes at once: ``round(fraction * len(live))`` of the live ones,
    drawn from the seeded stream ``default_rng([seed, 1])``; at least one robot survives, and
    never [14]'s leader (FF14: the operator talks to it alone)."""
    rng = np.random.default_rng([seed, 1])
    candidates = [i for i in live if not (method is Method.FF14 and i == leader)]
    count = min(len(candidates) - 1, round(fraction * len(live)))
    return sorted(rng.choice(candidates, size=max(count, 0), replace=False).tolist())


def central_leader(positions: np.ndarray, region: np.ndarray) -> int:
    """[14]'s central leader: the robot nearest the region's vertex mean."""
    centre = region.mean(axis=0)
    return int(np.argmin(np.hypot(*(positions - centre).T)))
