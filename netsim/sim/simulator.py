"""The in-process lockstep simulator: n robots running ``agent.core.controller.step``.

The world it simulates (Sec. II, V):
* a radio that delivers a robot's message only to robots within r of its TRUE position, one
  hop per step: what robot j broadcast at the end of step k-1 reaches robot i at step k when
  ||p_j,k - p_i,k|| <= r (after both moved, Assumption 3: no delay but the hop); optionally
  impaired (``SimConfig.radio``): loss, latency and jitter per link, drawn by
  :mod:`netsim.sim.impairment` in the relay's order, so that ``swarm up`` with the same
  impairment and seed reproduces the run bit for bit;
* vehicles that reach their targets within the step (Assumption 5);
* an operator who, for the baselines, gives the true region pose each step (to everyone for
  Lloyd, to the leader for [14]) and moves the region at a constant speed;
* a fault that removes a share of the robots at once when the true region passes a progress.

Before the mission clock starts the swarm is deployed as a CVT over Q_0 by static Lloyd
iterations (Sec. V: "the mission starts once the robots are deployed as a CVT formation").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from agent.core.cell import polygon_halfplanes, voronoi_cell
from agent.core.controller import (
    Method,
    Mission,
    RobotState,
    initial_message,
    initial_state,
    step,
)
from agent.core.messages import RobotMessage
from agent.core.params import Params
from agent.core.region import Trajectory, as_points
from agent.core.units import vehicle_roundtrip
from netsim.sim import batch
from netsim.sim.evaluation import (
    METRIC_COLUMNS,
    StepView,
    Summary,
    append_row,
    at_final_cvt,
    central_leader,
    failed_row,
    fault_due,
    fault_victims,
    inadmissible_move,
    measured_view,
    metric_row,
    outcome,
    region_progress,
    step_failure,
)
from netsim.sim.impairment import Impairment, LinkDraws
from netsim.sim.metrics import PairStats, pair_stats

if TYPE_CHECKING:
    from netsim.scenario.loader import Fault


def _csv_value(value: object) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def write_metrics_csv(metrics: dict[str, list[float]], path: Path) -> Path:
    """The per-step metrics table as CSV (columns METRIC_COLUMNS, one row per step)."""
    with path.open("w") as fh:
        fh.write(",".join(METRIC_COLUMNS) + "\n")
        for k in range(len(metrics["step"])):
            fh.write(",".join(_csv_value(metrics[c][k]) for c in METRIC_COLUMNS) + "\n")
    return path


@dataclass(frozen=True)
class SimConfig:
    """One simulated mission."""

    trajectory: Trajectory
    params: Params
    method: Method = Method.PROPOSED
    seed: int = 0
    #: ff14 / lloyd: the constant region speed, as the eta of eq. (4) (fraction of r per step)
    constant_eta: float = 0.1
    fault: Fault | None = None
    max_steps: int = 3000
    cvt_tolerance: float = 0.05
    #: success also needs "the coverage of the region is high" (Sec. I): the mean coverage by
    #: cells at least this; the paper counts [14] at 83% as a success
    min_coverage_mean: float = 0.8
    safety: float = 0.005  #: collision distance / r
    stop_on_failure: bool = False  #: end the run at the first disconnection or collision
    deploy_tolerance: float = 0.002  #: initial CVT: residual / r to reach
    deploy_max_iterations: int = 3000
    #: metres per normalised unit: vehicles then land where float32 MAVLink metres put them
    #: (``agent.core.units.vehicle_roundtrip``), as the multi-process runtime's vehicles do
    vehicle_scale_m: float | None = None
    #: run all robots of a step at once (``netsim.sim.batch``: the same numbers, several times
    #: faster); False runs ``agent.core.controller.step`` per robot, the reference
    vectorised: bool = False
    #: the radio's loss, latency and jitter (lockstep fields; seeded with ``seed``)
    radio: Impairment = field(default_factory=Impairment)

    @property
    def per_robot(self) -> bool:
        """Whether the run needs the per-robot path: ``netsim.sim.batch`` models neither an
        impaired radio nor age-aware neighbours (yet)."""
        return not self.vectorised or self.radio.lockstep_active or self.params.max_age > 0


@dataclass
class SimResult:
    """What a run produced: per-step metrics, positions, and the outcome."""

    config: SimConfig
    metrics: dict[str, list[float]] = field(default_factory=lambda: {c: [] for c in METRIC_COLUMNS})
    #: positions[k] is (n, 2): every robot's position at step k, NaN once removed
    positions: list[np.ndarray] = field(default_factory=list)
    removed: list[int] = field(default_factory=list)
    removed_at: int | None = None
    success: bool = False
    steps: int = 0  #: steps until the CVT over the final region (or until the run ended)
    failure: str = ""
    deploy_iterations: int = 0

    def summary(self) -> Summary:
        """The keys ``swarm sim --json`` promises, plus a few more.  After a disconnection or
        a collision the figures are those up to that step (``until_step``)."""
        m = self.metrics
        failed = failed_row(m)
        if failed is not None:
            m = {c: values[: failed + 1] for c, values in m.items()}
        cov = np.asarray(m["coverage_cell"])
        cov_disk = np.asarray(m["coverage_disk"])
        return {
            "method": self.config.method.value,
            "success": self.success,
            "steps": self.steps,
            "failure": self.failure,
            "coverage_mean": float(cov.mean()) if len(cov) else 0.0,
            "coverage_min": float(cov.min()) if len(cov) else 0.0,
            "coverage_sd": float(cov.std()) if len(cov) else 0.0,
            "coverage_disk_mean": float(cov_disk.mean()) if len(cov_disk) else 0.0,
            "coverage_disk_min": float(cov_disk.min()) if len(cov_disk) else 0.0,
            "n_min": float(np.min(m["n_min"])) if m["n_min"] else math.inf,
            "e_max": float(np.max(m["e_max"])) if m["e_max"] else 0.0,
            "d_max": float(np.max(m["d_max"])) if m["d_max"] else 0.0,
            "disconnected_steps": int(sum(1 for c in m["connected"] if not c)),
            "collisions": int(sum(m["collisions"])),
            "admissible": not inadmissible_move(self.metrics),
            "until_step": int(m["step"][-1]) if m["step"] else 0,
            "robots_start": self.config.params.n,
            "robots_end": self.config.params.n - len(self.removed),
            "r": self.config.params.r,
            "eta": self.config.params.eta
            if self.config.method is Method.PROPOSED
            else self.config.constant_eta,
            "seed": self.config.seed,
        }


def random_points_in(region: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` points uniform in a convex polygon (rejection sampling in its bounding box)."""
    lo, hi = region.min(axis=0), region.max(axis=0)
    halfplanes = np.array(polygon_halfplanes(as_points(region)))
    out = np.empty((0, 2))
    while len(out) < count:
        cand = rng.uniform(lo, hi, size=(2 * count, 2))
        inside = np.all(cand @ halfplanes[:, :2].T <= halfplanes[:, 2] + 1e-12, axis=1)
        out = np.vstack([out, cand[inside]])
    return out[:count]


def lloyd_deploy(
    region: np.ndarray,
    start: np.ndarray,
    r: float,
    tolerance: float,
    max_iterations: int,
) -> tuple[np.ndarray, int]:
    """Static distributed Lloyd on a fixed region: positions at a CVT and the iterations taken.

    Each robot moves to the centroid of its cell (Alg. 1 without feedforward); stops when the
    largest move is below ``tolerance * r``.
    """
    halfplanes = polygon_halfplanes(as_points(region))
    p = start.copy()
    for it in range(1, max_iterations + 1):
        stats = pair_stats(p, r, 0.0)
        pts = as_points(p)
        nxt = np.empty_like(p)
        for i, q in enumerate(pts):
            cell = voronoi_cell(q, [pts[j] for j in stats.neighbours[i]], halfplanes, 0.5 * r)
            nxt[i] = cell.centroid if cell.centroid is not None else q
        moved = float(np.max(np.hypot(*(nxt - p).T)))
        p = nxt
        if moved < tolerance * r:
            return p, it
    return p, max_iterations


def initial_deployment(config: SimConfig) -> tuple[np.ndarray, int]:
    """The CVT over Q_0 a mission starts from, and the Lloyd iterations it took: robots
    dropped uniformly at random (seeded) in Q_0, then static Lloyd until converged."""
    q0 = config.trajectory.vertices_at(0.0)
    start = random_points_in(q0, config.params.n, np.random.default_rng(config.seed))
    # the vectorised one: the same iterations, all cells at once
    deploy = batch.lloyd_deploy if config.vectorised else lloyd_deploy
    return deploy(q0, start, config.params.r, config.deploy_tolerance, config.deploy_max_iterations)


def constant_speed_schedule(
    trajectory: Trajectory, eta: float, r: float, steps: int
) -> list[float]:
    """The operator's region progress for steps 0..steps at the constant speed eta r per step."""
    sigma = [0.0]
    for _ in range(steps):
        s = sigma[-1]
        sigma.append(trajectory.advance(s, trajectory.limit_velocity(s, eta, r)))
    return sigma


class RobotSwarm:
    """The live robots, each running ``agent.core.controller.step`` itself (the reference path)."""

    def __init__(
        self,
        mission: Mission,
        positions: np.ndarray,
        scale_m: float | None,
        radio: LinkDraws | None = None,
    ) -> None:
        self.mission = mission
        self.scale_m = scale_m
        self.radio = radio
        #: impaired radio: messages in flight, by the relay step they are delivered with, then
        #: by receiver (netsim.radio.relay's ``delayed``)
        self.in_flight: dict[int, dict[int, list[RobotMessage]]] = {}
        self.k = 0  #: the step being simulated
        #: age-aware neighbours: what each robot remembers (``StepOutput.memory``)
        n = mission.params.n
        self.memory: dict[int, tuple[RobotMessage, ...]] = {i: () for i in range(n)}
        self.states: dict[int, RobotState] = {i: initial_state(i, mission) for i in range(n)}
        self.pos: dict[int, tuple[float, float]] = {
            i: (float(x), float(y)) for i, (x, y) in enumerate(positions)
        }
        self.outbox: dict[int, RobotMessage] = {
            i: initial_message(self.states[i], self.pos[i]) for i in range(n)
        }

    def robots(self) -> list[int]:
        return sorted(self.states)

    def positions(self) -> np.ndarray:
        return np.array([self.pos[i] for i in self.robots()])

    def progress(self) -> np.ndarray:
        return np.array([self.states[i].progress for i in self.robots()])

    def pair_stats(
        self, positions: np.ndarray, r: float, safety: float
    ) -> tuple[PairStats, list[np.ndarray]]:
        """The r-disk graph's metrics, and who hears whom (the radio)."""
        stats = pair_stats(positions, r, safety)
        return stats, stats.neighbours

    def step(
        self,
        positions: np.ndarray,
        neighbours: list[np.ndarray],
        broadcast: float | None,
        region: np.ndarray,
    ) -> StepView:
        """Every live robot's Alg. 2 step, and the step's metrics against the true region."""
        live = self.robots()
        mission = self.mission
        outs = {}
        due = self._deliver(live, neighbours) if self.radio is not None else {}
        for row, i in enumerate(live):
            if self.radio is None:
                inbox = [self.outbox[live[j]] for j in neighbours[row]]
            else:
                inbox = due.get(i, [])
            told = None
            if broadcast is not None and (mission.method is Method.LLOYD or i == mission.leader):
                told = broadcast
            # as the agent runtime: the memory stays () unless max_age >= 1 (agent.core.hearing)
            outs[i] = step(
                self.states[i], self.pos[i], inbox, mission, told, False, self.memory[i]
            )
        col = lambda f: [f(outs[i]) for i in live]  # noqa: E731
        return measured_view(
            positions,
            neighbours,
            region,
            mission.params.r,
            col(lambda o: o.report.deploy.cell),
            col(lambda o: o.report.deploy.e_i),
            col(lambda o: o.report.deploy.d_i),
            col(lambda o: o.state.velocity.x),
            col(lambda o: o.state.overspeed.x),
            outs,
        )

    def _deliver(
        self, live: list[int], neighbours: list[np.ndarray]
    ) -> dict[int, list[RobotMessage]]:
        """The impaired radio of ``netsim.radio.relay`` (lockstep): the messages of step k-1,
        gated on the positions of step k, go in flight with their drawn delays; what is due
        with the relay's batch of step k-1 is handed over."""
        assert self.radio is not None
        s = self.k - 1
        ok = np.zeros((len(live), len(live)), dtype=bool)  # (receivers, senders), by id
        for row, js in enumerate(neighbours):
            ok[row, js] = True
        lost, delay = self.radio.lockstep(ok)
        ok &= ~lost
        for ri, si in zip(*np.nonzero(ok), strict=True):
            slot = self.in_flight.setdefault(s + int(delay[ri, si]), {})
            slot.setdefault(live[ri], []).append(self.outbox[live[si]])
        return self.in_flight.pop(s, {})

    def advance(self, view: StepView) -> None:
        """Vehicles reach their targets, messages go on air."""
        outs = view.outputs
        for i in self.robots():
            out = outs[i]  # type: ignore[index]
            self.states[i] = out.state
            target = out.target
            if self.scale_m is not None:
                target = vehicle_roundtrip(target, self.scale_m)
            self.pos[i] = target
            self.outbox[i] = out.message
            self.memory[i] = out.memory
        self.k += 1

    def remove(self, gone: list[int]) -> None:
        for i in gone:
            del self.states[i], self.pos[i], self.outbox[i], self.memory[i]


def run(
    config: SimConfig,
    start_positions: np.ndarray | None = None,
    on_step: Callable[[int], None] | None = None,
) -> SimResult:
    """Simulate one mission.  ``start_positions`` skips the initial deployment (already a CVT).

    ``config.vectorised`` runs all robots of a step at once (``netsim.sim.batch``), which gives the
    same result as every robot running ``agent.core.controller.step`` itself, only faster.
    Each step is judged by ``netsim.sim.evaluation`` (as ``swarm up`` judges it).
    """
    p = config.params
    traj = config.trajectory
    result = SimResult(config)
    q0 = traj.vertices_at(0.0)
    if start_positions is None:
        positions, result.deploy_iterations = initial_deployment(config)
    else:
        positions = np.array(start_positions, dtype=float)
    if config.vehicle_scale_m is not None:  # the vehicles start where MAVLink can put them
        positions = np.array(
            [vehicle_roundtrip(tuple(q), config.vehicle_scale_m) for q in positions]
        )

    mission = Mission(traj, p, config.method, leader=central_leader(positions, q0))
    draws = LinkDraws(config.radio, config.seed) if config.radio.lockstep_active else None
    swarm: RobotSwarm | batch.BatchSwarm = (
        batch.BatchSwarm(mission, positions, config.vehicle_scale_m)
        if not config.per_robot
        else RobotSwarm(mission, positions, config.vehicle_scale_m, draws)
    )
    schedule = (
        constant_speed_schedule(traj, config.constant_eta, p.r, config.max_steps + 1)
        if config.method is not Method.PROPOSED
        else None
    )
    safety = config.safety * p.r
    prev_region: np.ndarray | None = None
    cvt_reached_at: int | None = None

    for k in range(config.max_steps + 1):
        live = swarm.robots()
        live_pos = swarm.positions()
        sig = swarm.progress()
        stats, radio = swarm.pair_stats(live_pos, p.r, safety)
        true_sigma = region_progress(k, sig, schedule)
        region = traj.vertices_at(true_sigma)

        broadcast = schedule[k] if schedule is not None else None
        view = swarm.step(live_pos, radio, broadcast, region)  # type: ignore[arg-type]

        if at_final_cvt(true_sigma, sig, view.residual, traj.final, schedule, config.cvt_tolerance):
            cvt_reached_at = k
        append_row(
            result.metrics,
            metric_row(k, true_sigma, sig, stats, view, region, prev_region, p.r, schedule),
        )
        full = np.full((p.n, 2), np.nan)
        full[live] = live_pos
        result.positions.append(full)
        prev_region = region
        if on_step is not None:
            on_step(k)

        if cvt_reached_at is not None:
            break
        failure = step_failure(k, stats)
        if failure and not result.failure:
            result.failure = failure
            if config.stop_on_failure:
                break

        swarm.advance(view)  # advance the world: vehicles reach their targets, messages go on air

        # fault injection: a share of the live robots disappears at once
        if (
            config.fault is not None
            and result.removed_at is None
            and fault_due(config.fault.at_progress, true_sigma)
        ):
            gone = fault_victims(
                live, config.fault.fraction, config.seed, config.method, mission.leader
            )
            swarm.remove(gone)
            result.removed = gone
            result.removed_at = k

    end = outcome(
        cvt_reached_at,
        len(result.metrics["step"]),
        result.metrics["coverage_cell"],
        result.failure or inadmissible_move(result.metrics),
        config.max_steps,
        config.min_coverage_mean,
    )
    result.success, result.steps, result.failure = end.success, end.steps, end.failure
    return result
