"""Alg. 2 for every live robot of one simulator step at once: ``agent.core.controller.step``,
batched.

``batch_step`` computes, for all robots together, what calling ``agent.core.controller.step``
on each robot computes, to the last bit.  The robots' memories and messages are arrays with
one row per robot (:class:`BatchState`, :class:`BatchMessages`); conversions to and from the
per-robot objects (:meth:`BatchState.from_states`, :meth:`BatchOutput.step_outputs`) let the
tests compare the two paths field by field.

The per-robot function stays the reference, and what a robot's own process runs; this module is
for the simulator (``SimConfig.vectorised``) and the experiments, where the per-robot Python
overhead (about 0.1 ms per robot-step) dominates.  The stages of one step:

1. region estimate Q^i_k and feedforward motion A^_{k+1} per robot (Alg. 1 l.3-6),
2. Alg. 1 itself: neighbours, re-entry, cell, centroid, target (l.1-2, 7-16),
3. flooding of n, d, e (Alg. 2 l.2) as an (m, n) table of ages,
4. overspeed, speed limit, drag, velocity, the PI average consensus, the pose consensus and
   the region advance (Alg. 2 l.3-6, eqs. 1, 2, 4, 5, 6).

Stages 1-3 are geometry and tables, and have a second, vectorised form here and in
``netsim.sim.batch_geometry`` (same operations, same order, Python's own ``math`` where NumPy
differs).  Stage 4 has one form: ``agent.core.speed``, ``agent.core.consensus``,
``agent.core.regulation`` and ``Trajectory.advance`` take floats or rows
(``agent.core.rows``), and this module only lays out the rows they read.

With the true region given, the same pass also computes the simulator's metrics against it
(``netsim.sim.metrics``: coverage by disks, CVT residual, coverage by cells), and
:class:`BatchSwarm` is ``netsim.sim.simulator``'s vectorised engine.

A change of the per-robot step needs its twin here; ``tests/netsim/test_batch.py`` (captured
and perturbed swarms, naming the first field that differs, and the inputs of both
functions) and ``tests/agent/test_controller.py`` (every behaviour on both paths) fail until
it is made (docs/batch.md).
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from agent.core.cell import Cell, polygon_halfplanes
from agent.core.consensus import UNKNOWN_AGE, ConsensusState, FloodTable, metropolis_weights
from agent.core.controller import Method, Mission, RobotState, StepOutput, StepReport
from agent.core.deploy import DeployResult, split_halfplane, toward_within_voronoi
from agent.core.messages import RobotMessage
from agent.core.params import Params
from agent.core.region import RigidMotion, Trajectory, as_points, extrapolate, polygon_area
from agent.core.regulation import Neighbours, regulate
from agent.core.rows import column
from agent.core.speed import limit_velocity, overspeed
from netsim.sim.batch_geometry import (
    BoolArray,
    CellJob,
    Cells,
    FloatArray,
    IntArray,
    Motions,
    Polygons,
    RegionBatch,
    RegionMemo,
    cell_job,
    clipped_areas,
    clipped_job,
    closest_boundary_rows,
    contains_rows,
    estimate_motions,
    exact_map,
    exact_map_where,
    polygon_halfplanes_rows,
    py_square,
    run_cell_jobs,
    voronoi_cells,
    voronoi_job,
)
from netsim.sim.evaluation import StepView
from netsim.sim.metrics import PairStats
from netsim.sim.metrics import pair_stats as reference_pair_stats

# ------------------------------------------------------------------------------------------
# the swarm's memories and messages, one row per robot


@dataclass(slots=True)
class BatchState:
    """``RobotState`` of every robot (rows in ascending id order), all at the same step."""

    robots: IntArray  #: (m,) robot ids
    step: int  #: the step k these states are for
    progress: FloatArray
    progress_prev: FloatArray
    velocity_x: FloatArray
    velocity_z: FloatArray
    overspeed_x: FloatArray
    overspeed_z: FloatArray
    flood_ages: IntArray  #: (m, n) int32
    flood_values: FloatArray  #: (3, m, n): planes of n_j, d_j, e_j
    region_stamp: IntArray
    region_progress: FloatArray
    region_progress_prev: FloatArray

    @classmethod
    def from_states(cls, states: Sequence[RobotState]) -> BatchState:
        steps = {s.step for s in states}
        if len(steps) != 1:
            raise ValueError(f"a batch needs every robot at the same step, got {sorted(steps)}")
        col = lambda f: np.array([f(s) for s in states], dtype=float)  # noqa: E731
        return cls(
            robots=np.array([s.robot for s in states], dtype=np.int64),
            step=steps.pop(),
            progress=col(lambda s: s.progress),
            progress_prev=col(lambda s: s.progress_prev),
            velocity_x=col(lambda s: s.velocity.x),
            velocity_z=col(lambda s: s.velocity.z),
            overspeed_x=col(lambda s: s.overspeed.x),
            overspeed_z=col(lambda s: s.overspeed.z),
            flood_ages=np.stack([s.flood.ages for s in states]).astype(np.int32),
            flood_values=np.ascontiguousarray(
                np.stack([s.flood.values for s in states]).astype(float).transpose(2, 0, 1)
            ),
            region_stamp=np.array([s.region_stamp for s in states], dtype=np.int64),
            region_progress=col(lambda s: s.region_progress),
            region_progress_prev=col(lambda s: s.region_progress_prev),
        )

    def state(self, row: int) -> RobotState:
        """Row ``row`` as the per-robot object."""
        return RobotState(
            robot=int(self.robots[row]),
            step=self.step,
            progress=float(self.progress[row]),
            progress_prev=float(self.progress_prev[row]),
            velocity=ConsensusState(float(self.velocity_x[row]), float(self.velocity_z[row])),
            overspeed=ConsensusState(float(self.overspeed_x[row]), float(self.overspeed_z[row])),
            flood=FloodTable(
                self.flood_ages[row].copy(), np.ascontiguousarray(self.flood_values[:, row].T)
            ),
            region_stamp=int(self.region_stamp[row]),
            region_progress=float(self.region_progress[row]),
            region_progress_prev=float(self.region_progress_prev[row]),
        )

    def states(self) -> list[RobotState]:
        return [self.state(i) for i in range(len(self.robots))]

    def take(self, rows: IntArray | BoolArray) -> BatchState:
        """The robots of ``rows`` only (e.g. after a fault removed the others)."""
        return BatchState(
            self.robots[rows],
            self.step,
            self.progress[rows],
            self.progress_prev[rows],
            self.velocity_x[rows],
            self.velocity_z[rows],
            self.overspeed_x[rows],
            self.overspeed_z[rows],
            self.flood_ages[rows],
            self.flood_values[:, rows],
            self.region_stamp[rows],
            self.region_progress[rows],
            self.region_progress_prev[rows],
        )


@dataclass(slots=True)
class BatchMessages:
    """``RobotMessage`` of every sender (rows in ascending sender order), all of one step.

    What a robot broadcasts is its new state plus where it goes and how many it heard, so the
    state arrays are shared, not copied.
    """

    state: BatchState  #: the senders' states after the step (``progress`` etc.)
    step: int  #: the step the messages were sent at (``RobotMessage.step``)
    position_x: FloatArray  #: where each sender will be (its target)
    position_y: FloatArray
    degree: IntArray  #: neighbours each sender heard

    @property
    def senders(self) -> IntArray:
        return self.state.robots

    @classmethod
    def from_messages(cls, messages: Sequence[RobotMessage]) -> BatchMessages:
        """Rows from messages of distinct senders (sorted here by sender)."""
        ordered = sorted(messages, key=lambda m: m.sender)
        steps = {m.step for m in ordered}
        if len(steps) != 1 or len({m.sender for m in ordered}) != len(ordered):
            raise ValueError("a message batch needs one message per sender, all of one step")
        fake = [
            RobotState(
                m.sender,
                0,
                m.progress,
                0.0,
                m.velocity,
                m.overspeed,
                m.flood,
                m.region_stamp,
                m.region_progress,
                m.region_progress_prev,
            )
            for m in ordered
        ]
        return cls(
            BatchState.from_states(fake),
            steps.pop(),
            np.array([m.position[0] for m in ordered], dtype=float),
            np.array([m.position[1] for m in ordered], dtype=float),
            np.array([m.degree for m in ordered], dtype=np.int64),
        )

    def message(self, row: int) -> RobotMessage:
        s = self.state.state(row)
        return RobotMessage(
            sender=s.robot,
            step=self.step,
            position=(float(self.position_x[row]), float(self.position_y[row])),
            degree=int(self.degree[row]),
            progress=s.progress,
            overspeed=s.overspeed,
            velocity=s.velocity,
            flood=s.flood,
            region_stamp=s.region_stamp,
            region_progress=s.region_progress,
            region_progress_prev=s.region_progress_prev,
        )


def initial_batch(
    robots: Sequence[int], positions: FloatArray, mission: Mission
) -> tuple[BatchState, BatchMessages]:
    """``initial_state`` and ``initial_message`` of every robot (step 0, knowing nobody)."""
    m = len(robots)
    n = mission.params.n
    ids = np.asarray(robots, dtype=np.int64)
    if m and (ids.min() < 0 or ids.max() >= n):
        raise ValueError(f"robot ids outside 0..{n - 1}")
    z = np.zeros(m)
    state = BatchState(
        ids,
        0,
        z.copy(),
        z.copy(),
        z.copy(),
        z.copy(),
        z.copy(),
        z.copy(),
        np.full((m, n), UNKNOWN_AGE, dtype=np.int32),
        np.zeros((3, m, n)),
        np.zeros(m, dtype=np.int64),
        z.copy(),
        z.copy(),
    )
    positions = np.asarray(positions, dtype=float)
    return state, BatchMessages(
        state, -1, positions[:, 0].copy(), positions[:, 1].copy(), np.zeros(m, dtype=np.int64)
    )


@dataclass(slots=True)
class Heard:
    """Which messages each robot heard: ``index[i, :count_i]`` are message rows, by sender."""

    index: IntArray  #: (m, K), padding 0
    valid: BoolArray  #: (m, K)

    @classmethod
    def from_lists(cls, rows: Sequence[Sequence[int] | np.ndarray]) -> Heard:
        """From per-robot lists of message rows (each ascending, as ``pair_stats`` gives)."""
        m = len(rows)
        lengths = np.array([len(r) for r in rows], dtype=np.int64)
        width = int(lengths.max()) if m else 0
        index = np.zeros((m, max(width, 1)), dtype=np.int64)
        valid = np.arange(max(width, 1)) < lengths[:, None]
        if width:
            index[valid] = np.concatenate([np.asarray(r, dtype=np.int64) for r in rows])
        return cls(index, valid)

    @classmethod
    def from_inboxes(
        cls, robots: IntArray, inboxes: Sequence[Sequence[RobotMessage]], outbox: BatchMessages
    ) -> Heard:
        """From per-robot inboxes whose messages are rows of ``outbox``: the newest message of
        each other sender, by sender (``agent.core.messages.latest_by_sender``)."""
        row_of = {int(s): j for j, s in enumerate(outbox.senders)}
        lists = []
        for robot, inbox in zip(robots.tolist(), inboxes, strict=True):
            newest = {m.sender: m for m in inbox if m.sender != robot}  # one per sender here
            for m in newest.values():
                if m.step != outbox.step or m.position != (
                    outbox.position_x[row_of[m.sender]],
                    outbox.position_y[row_of[m.sender]],
                ):
                    raise ValueError(f"robot {robot} heard a message of {m.sender} not in outbox")
            lists.append([row_of[s] for s in sorted(newest)])
        return cls.from_lists(lists)

    @property
    def degree(self) -> IntArray:
        return self.valid.sum(axis=1)


# ------------------------------------------------------------------------------------------
# 1. region estimate and feedforward (Alg. 1 l.3-6)


@dataclass(slots=True)
class RegionEstimate:
    """Per robot: Q^i_k (vertices, half-planes), A^_{k+1}, and the ff14 pose it now knows."""

    region: RegionBatch
    motion: Motions
    stamp: IntArray
    stamp_progress: FloatArray
    stamp_prev: FloatArray


def _estimate_proposed(state: BatchState, memo: RegionMemo) -> RegionEstimate:
    """h_i = 0 (Alg. 2 l.1): the robot's own estimate, moved as it moved last step."""
    now, before = memo.rows(state.progress), memo.rows(state.progress_prev)
    motion = estimate_motions(before, now, state.progress != state.progress_prev)
    return RegionEstimate(
        now, motion, state.region_stamp, state.region_progress, state.region_progress_prev
    )


def _estimate_lloyd(state: BatchState, memo: RegionMemo, broadcast: FloatArray) -> RegionEstimate:
    """The operator's pose (or the robot's last one), no feedforward."""
    sigma = np.where(np.isnan(broadcast), state.progress, broadcast)
    return RegionEstimate(
        memo.rows(sigma),
        Motions.none(len(sigma)),
        state.region_stamp,
        state.region_progress,
        state.region_progress_prev,
    )


def _estimate_ff14(
    state: BatchState,
    heard: Heard,
    outbox: BatchMessages,
    mission: Mission,
    broadcast: FloatArray,
    memo: RegionMemo,
) -> RegionEstimate:
    """[14]: the most recent pose known to the robot, its neighbours or the operator (l.3),
    its motion (l.4), extrapolated over the h_i steps it is old (l.6, Def. 3)."""
    k = state.step
    traj = mission.trajectory
    stamp = state.region_stamp.copy()
    sp = state.region_progress.copy()
    spp = state.region_progress_prev.copy()
    told = ~np.isnan(broadcast) & (state.robots == mission.leader)
    spp = np.where(told, np.where(stamp == k - 1, sp, broadcast), spp)
    sp = np.where(told, broadcast, sp)
    stamp = np.where(told, k, stamp)
    # the first heard message with the largest stamp, if newer (the loop's strict >)
    theirs = np.where(heard.valid, outbox.state.region_stamp[heard.index], np.iinfo(np.int64).min)
    best = np.argmax(theirs, axis=1)
    row = heard.index[np.arange(len(best)), best]
    newer = theirs[np.arange(len(best)), best] > stamp
    stamp = np.where(newer, outbox.state.region_stamp[row], stamp)
    sp = np.where(newer, outbox.state.region_progress[row], sp)
    spp = np.where(newer, outbox.state.region_progress_prev[row], spp)

    known, before = memo.rows(sp), memo.rows(spp)
    motion = estimate_motions(before, known, sp != spp)
    old = motion.present & (k > stamp)
    region = _extrapolated(known, motion, traj, sp, spp, k - stamp, old) if old.any() else known
    return RegionEstimate(region, motion, stamp, sp, spp)


def _extrapolated(
    known: RegionBatch,
    motion: Motions,
    traj: Trajectory,
    sp: FloatArray,
    spp: FloatArray,
    age: IntArray,
    old: BoolArray,
) -> RegionBatch:
    """Rows ``old`` replaced by ``extrapolate(known, motion, age)``, once per distinct pose.

    ``RigidMotion.apply_all`` is a matrix product whose rounding depends on the BLAS, so the
    per-robot function itself runs, once for each (pose, previous pose, age) in the swarm.
    """
    rows = np.flatnonzero(old)
    keys = list(zip(sp[rows].tolist(), spp[rows].tolist(), age[rows].tolist(), strict=True))
    first_row: dict[tuple[float, float, int], int] = {}
    for i, key in zip(rows.tolist(), keys, strict=True):
        first_row.setdefault(key, i)
    pts = []
    for (key_sp, _, key_age), i in first_row.items():
        rigid = RigidMotion(
            float(motion.angle[i]),
            (float(motion.pivot_x[i]), float(motion.pivot_y[i])),
            (float(motion.shift_x[i]), float(motion.shift_y[i])),
        )
        pts.append(extrapolate(traj.geometry(key_sp).vertices, rigid, key_age))
    xy = np.stack(pts)
    hp, emit = polygon_halfplanes_rows(xy[:, :, 0].copy(), xy[:, :, 1].copy())
    slot = {key: j for j, key in enumerate(first_row)}
    which = np.array([slot[key] for key in keys])
    out = RegionBatch(known.x.copy(), known.y.copy(), known.halfplanes.copy(), known.active.copy())
    out.x[rows], out.y[rows] = xy[which, :, 0], xy[which, :, 1]
    out.halfplanes[rows], out.active[rows] = hp[which], emit[which]
    return out


# ------------------------------------------------------------------------------------------
# 2. Alg. 1: neighbours, re-entry, cell, centroid, target


@dataclass(slots=True)
class DeployBatch:
    """``DeployResult`` of every robot."""

    target_x: FloatArray
    target_y: FloatArray
    n_i: FloatArray
    d_i: FloatArray
    e_i: FloatArray
    cells: Cells  #: centred on the anchors
    anchor_x: FloatArray
    anchor_y: FloatArray


def _bisectors(
    state: BatchState,
    px: FloatArray,
    py: FloatArray,
    qx: FloatArray,
    qy: FloatArray,
    near: BoolArray,
    senders: IntArray,
    margin: float,
) -> FloatArray:
    """(m, K, 3): ``bisector_halfplane(p_i, q_j, margin)`` for the neighbours within r, or
    ``split_halfplane`` for a neighbour at exactly the same point."""
    dx = qx - px[:, None]
    dy = qy - py[:, None]
    d = exact_map_where(math.hypot, near, dx, dy, fill=1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nx = dx / d
        ny = dy / d
    c = nx * 0.5 * (px[:, None] + qx) + ny * 0.5 * (py[:, None] + qy) - margin
    out = np.stack([nx, ny, c], axis=2)
    for i, slot in zip(*np.nonzero(near & (d == 0.0)), strict=True):
        robot, other = int(state.robots[i]), int(senders[i, slot])
        out[i, slot] = split_halfplane(robot, other, (float(px[i]), float(py[i])), margin)
    return out


#: |(dx ** 2 + dy ** 2) - (dx * dx + dy * dy)| is a few ulp (libm's pow is within 1 ulp):
#: a relative margin far above that decides which comparisons need Python's own ``** 2``
_SQUARE_MARGIN = 1e-12


def _neighbours_within(
    px: FloatArray, py: FloatArray, qx: FloatArray, qy: FloatArray, valid: BoolArray, r: float
) -> tuple[BoolArray, FloatArray]:
    """Alg. 1 l.1-2 as ``deploy_step`` computes them: who is within r
    (``(qx - px) ** 2 + (qy - py) ** 2 <= r * r``) and the distance to the nearest of them.

    Python's ``** 2`` is libm's ``pow``, not always ``x * x``; NumPy's squares decide every
    comparison that is not within ``_SQUARE_MARGIN`` of a tie, and Python's own squares the
    rest, so the result is exactly the per-robot one at a few Python calls per step.
    """
    r2 = r * r
    dx, dy = qx - px[:, None], qy - py[:, None]
    fast = np.where(valid, dx * dx + dy * dy, np.inf)
    near = fast <= r2
    unsure = valid & (np.abs(fast - r2) <= _SQUARE_MARGIN * r2)
    if unsure.any():
        near[unsure] = (py_square(dx[unsure]) + py_square(dy[unsure])) <= r2
    nearest = np.where(near, fast, np.inf).min(axis=1, initial=np.inf)
    # the rows' nearest neighbour by Python's squares is among those tied with NumPy's
    tied = near & (fast <= nearest[:, None] * (1.0 + _SQUARE_MARGIN))
    exact = np.full(fast.shape, np.inf)
    exact[tied] = py_square(dx[tied]) + py_square(dy[tied])
    return near, np.sqrt(exact.min(axis=1, initial=np.inf))


@dataclass(slots=True)
class _DeployPlan:
    """Alg. 1 up to the cell: what ``_deploy_finish`` needs once the cells are computed."""

    n_i: FloatArray
    e_i: FloatArray
    anchor_x: FloatArray
    anchor_y: FloatArray
    bisectors: FloatArray  #: (m, K, 3)
    near: BoolArray  #: (m, K): the neighbours within r (l.1)
    job: CellJob  #: W_i (l.11)


def _deploy_plan(
    state: BatchState,
    px: FloatArray,
    py: FloatArray,
    heard: Heard,
    outbox: BatchMessages,
    estimate: RegionEstimate,
    params: Params,
) -> _DeployPlan:
    """``agent.core.deploy.deploy_step`` up to its cell (Alg. 1 l.1-2, 7-11)."""
    r = params.r
    margin = params.cell_margin * params.r
    idx = heard.index
    qx, qy = outbox.position_x[idx], outbox.position_y[idx]
    near, n_i = _neighbours_within(px, py, qx, qy, heard.valid, r)  # l.1-2

    region = estimate.region
    ax, ay, e_i = px.copy(), py.copy(), np.zeros(len(px))
    out = ~contains_rows(region.x, region.y, px, py)  # l.7
    if out.any():  # l.8-9: the closest boundary point, and the effort to get there
        bx, by, dist = closest_boundary_rows(region.x[out], region.y[out], px[out], py[out])
        ax[out], ay[out], e_i[out] = bx, by, dist

    bis = _bisectors(state, px, py, qx, qy, near, outbox.senders[idx], margin)
    halfplanes = np.concatenate([region.halfplanes, bis], axis=1)
    active = np.concatenate([region.active, near], axis=1)
    # the disk of a robot outside its region shrinks to r/2 - e_i (agent.core.deploy.deploy_step)
    shrunk = 0.5 * r - e_i
    job = cell_job(ax, ay, np.where(shrunk < 0.0, 0.0, shrunk), halfplanes, active)
    return _DeployPlan(n_i, e_i, ax, ay, bis, near, job)


def _deploy_finish(
    plan: _DeployPlan,
    cells: Cells,
    px: FloatArray,
    py: FloatArray,
    estimate: RegionEstimate,
    r: float,
) -> DeployBatch:
    """``agent.core.deploy.deploy_step`` from its cell on (Alg. 1 l.12-16)."""
    fx, fy = cells.centroid_x.copy(), cells.centroid_y.copy()
    for i in np.flatnonzero(cells.empty):  # the safe fallback of an empty cell
        voronoi = [tuple(h) for h in plan.bisectors[i][plan.near[i]].tolist()]
        position = (float(px[i]), float(py[i]))
        anchor = (float(plan.anchor_x[i]), float(plan.anchor_y[i]))
        fx[i], fy[i] = toward_within_voronoi(position, anchor, voronoi, r)
    tx, ty = estimate.motion.apply(fx, fy)  # l.15
    d_i = exact_map(math.hypot, tx - px, ty - py)  # l.16
    return DeployBatch(tx, ty, plan.n_i, d_i, plan.e_i, cells, plan.anchor_x, plan.anchor_y)


# ------------------------------------------------------------------------------------------
# 3. flooding of n, d, e (Alg. 2 l.2)


def _merge_flood(
    state: BatchState, heard: Heard, outbox: BatchMessages, own: FloatArray, max_age: int
) -> tuple[IntArray, FloatArray]:
    """``agent.core.consensus.merge_flood`` for every robot: the youngest entry among its own table
    and its neighbours' (ties to its own, then by sender), one hop older; its own at age 0.

    Each candidate is keyed ``age << bits | rank`` (rank 0 its own table, k + 1 its k-th
    neighbour's), so one running minimum finds the youngest entry and, among equally old
    ones, the first; min(a_j + 1) = min(a_j) + 1, so the tables are aged once, at the end.
    Ages are all <= max_age or unknown, so unknown can be keyed as max_age + 1 (same order,
    same ties, and aged past max_age it is unknown again): the keys fit in 16 bits.  Rows
    are taken by decreasing degree, so that those with a k-th neighbour are a prefix.
    """
    m, n = state.flood_ages.shape
    width = heard.index.shape[1]
    bits = int(width + 1).bit_length()
    key_type = np.int16 if (max_age + 2) << bits <= np.iinfo(np.int16).max else np.int32
    rows = np.arange(m)
    # one table holding every candidate row: the outbox's, a sentinel that never wins, and
    # (unless the outbox is these very states, as in the simulator) the robots' own
    shared = outbox.state is state
    ages = [outbox.state.flood_ages]
    table = outbox.state.flood_values
    if not shared:
        ages.append(state.flood_ages)
        table = np.concatenate((table, state.flood_values), axis=1)
    capped = np.minimum(np.concatenate(ages), max_age + 1).astype(key_type) << key_type(bits)
    never = np.full((1, n), np.iinfo(key_type).max, dtype=key_type)
    keys = np.concatenate((capped[: len(outbox.senders)], never, capped[len(outbox.senders) :]))
    mine = rows if shared else len(outbox.senders) + 1 + rows
    sentinel = len(outbox.senders)
    sources = np.column_stack((mine, np.where(heard.valid, heard.index, sentinel)))
    degree = heard.degree
    order = np.argsort(-degree, kind="stable")
    active = np.searchsorted(-degree[order], -np.arange(width), side="right")
    by_degree = sources[order]
    best = keys[by_degree[:, 0]]
    for slot in range(width):
        a = int(active[slot])
        cand = keys[by_degree[:a, slot + 1]]
        cand |= key_type(slot + 1)
        np.minimum(best[:a], cand, out=best[:a])
    best = best[np.argsort(order)]
    rank = best & key_type((1 << bits) - 1)
    source = np.take_along_axis(sources, rank.astype(np.intp), axis=1)
    # the table has no sentinel row: past it, rows are one further down
    source -= source > sentinel
    flat = source * n + np.arange(n)
    merged = np.stack([np.take(plane.ravel(), flat) for plane in table])
    aged = ((best >> key_type(bits)) + 1).astype(np.int32)
    aged[aged > max_age] = UNKNOWN_AGE
    aged[rows, state.robots] = 0
    merged[:, rows, state.robots] = own.T
    return aged, merged


# ------------------------------------------------------------------------------------------
# 4. the rows that the shared control stages read (Alg. 2 l.3-6: agent.core.regulation)


def _leg_lengths(traj: Trajectory, sigma: FloatArray) -> FloatArray:
    """``Trajectory.leg_length`` of every row (the lookup; eq. (4) itself is shared)."""
    lengths = np.array(traj.leg_lengths or (0.0,), dtype=float)
    leg = np.minimum(np.floor(sigma), max(len(traj.waypoints) - 2, 0)).astype(np.int64)
    return np.where((sigma >= traj.final) | (not traj.leg_lengths), 0.0, lengths[leg])


def _neighbours(heard: Heard, outbox: BatchMessages) -> Neighbours:
    """What each robot heard, as the (m, K) rows of ``agent.core.regulation``."""
    idx, theirs = heard.index, outbox.state
    return Neighbours(
        theirs.progress[idx],
        theirs.overspeed_x[idx],
        theirs.overspeed_z[idx],
        theirs.velocity_x[idx],
        theirs.velocity_z[idx],
        metropolis_weights(column(heard.degree), outbox.degree[idx]),
        heard.valid,
    )


# ------------------------------------------------------------------------------------------
# the step


@dataclass(slots=True)
class BatchOutput:
    """``StepOutput`` of every robot: new states, messages, targets, and the reports."""

    state: BatchState
    messages: BatchMessages
    deploy: DeployBatch
    overspeed_local: FloatArray
    v_lim: FloatArray
    truth: TruthMetrics | None = None  #: when asked for (``batch_step(truth=...)``)

    def step_outputs(self) -> list[StepOutput]:
        """The per-robot objects ``agent.core.controller.step`` returns, row by row."""
        d = self.deploy
        out = []
        for i in range(len(self.state.robots)):
            target = (float(d.target_x[i]), float(d.target_y[i]))
            anchor = (float(d.anchor_x[i]), float(d.anchor_y[i]))
            empty = bool(d.cells.empty[i])
            cell = Cell(
                anchor,
                float(d.cells.radius[i]),
                d.cells.poly.vertices(i),
                float(d.cells.area[i]),
                None if empty else (float(d.cells.centroid_x[i]), float(d.cells.centroid_y[i])),
            )
            deploy = DeployResult(
                target, float(d.n_i[i]), float(d.d_i[i]), float(d.e_i[i]), cell, anchor
            )
            report = StepReport(deploy, float(self.overspeed_local[i]), float(self.v_lim[i]))
            out.append(StepOutput(self.state.state(i), self.messages.message(i), target, report))
        return out


def batch_step(
    state: BatchState,
    positions: FloatArray,
    heard: Heard,
    outbox: BatchMessages,
    mission: Mission,
    broadcast: FloatArray | None = None,
    hold: BoolArray | None = None,
    truth: FloatArray | None = None,
    memo: RegionMemo | None = None,
) -> BatchOutput:
    """``agent.core.controller.step`` of every robot of ``state`` at once.

    ``positions`` (m, 2) are the robots' own positions p_{i,k}; robot i heard the messages
    ``outbox`` rows ``heard.index[i]`` (its inbox).  ``broadcast`` (m,) is the true pose the
    operator sends each robot this step, NaN for none (the per-robot ``broadcast=None``);
    ``hold`` (m,) which robots the operator holds (``swarm gs pause``; none when None).

    ``truth``, the vertices of the true region, also computes the simulator's metrics against
    it (:class:`TruthMetrics`), in the same vectorised pass as the robots' cells; ``positions``
    are then the true positions and ``heard`` the radio's r-disk graph on them (the simulator's
    radio, where the messages come from the same robots as the states).  ``memo`` remembers
    region geometry across steps (one per trajectory; a fresh one when None).
    """
    p = mission.params
    traj = mission.trajectory
    m = len(state.robots)
    k = state.step
    px = np.ascontiguousarray(positions[:, 0], dtype=float)
    py = np.ascontiguousarray(positions[:, 1], dtype=float)
    told = np.full(m, np.nan) if broadcast is None else np.asarray(broadcast, dtype=float)
    held = np.zeros(m, dtype=bool) if hold is None else np.asarray(hold, dtype=bool)
    memo = RegionMemo(traj) if memo is None else memo

    if mission.method is Method.PROPOSED:
        estimate = _estimate_proposed(state, memo)
    elif mission.method is Method.LLOYD:
        estimate = _estimate_lloyd(state, memo, told)
    else:
        estimate = _estimate_ff14(state, heard, outbox, mission, told, memo)
    plan = _deploy_plan(state, px, py, heard, outbox, estimate, p)
    if truth is None:
        (cells,) = run_cell_jobs(plan.job)
        metrics = None
    else:
        cells, metrics = _with_truth_metrics(plan.job, positions, heard, truth, p.r)
    deploy = _deploy_finish(plan, cells, px, py, estimate, p.r)

    own = np.stack([deploy.n_i, deploy.d_i, deploy.e_i], axis=1)
    ages, values = _merge_flood(state, heard, outbox, own, p.flood_max_age)  # Alg. 2 l.2
    known = ages < UNKNOWN_AGE
    n_min = np.where(known, values[0], np.inf).min(axis=1)
    e_max = np.where(known, values[2], -np.inf).max(axis=1)
    o_local = overspeed(n_min, e_max, p)  # Alg. 2 l.4, Def. 4
    v_lim = limit_velocity(_leg_lengths(traj, state.progress), p.eta, p.r, held)  # eq. (4)

    if mission.method is Method.PROPOSED:  # Alg. 2 l.3-6, agent.core.controller.step's own
        out = regulate(
            state.progress, state.overspeed_x, state.overspeed_z, state.velocity_x,
            state.velocity_z, o_local, v_lim, _neighbours(heard, outbox), traj, p,
        )  # fmt: skip
        ox, oz, vx, vz = out.overspeed_x, out.overspeed_z, out.velocity_x, out.velocity_z
        next_progress, sigma = out.progress, out.sigma
    else:
        ox, oz = o_local, np.zeros(m)
        vx, vz = state.velocity_x, state.velocity_z
        known_progress = (
            estimate.stamp_progress if mission.method is Method.FF14 else state.progress
        )
        next_progress = np.where(np.isnan(told), known_progress, told)
        sigma = state.progress

    new_state = BatchState(
        state.robots,
        k + 1,
        next_progress,
        sigma,  # the feedforward extrapolates sigma -> sigma + v (agent.core.controller.step)
        vx,
        vz,
        ox,
        oz,
        ages,
        values,
        estimate.stamp,
        estimate.stamp_progress,
        estimate.stamp_prev,
    )
    messages = BatchMessages(new_state, k, deploy.target_x, deploy.target_y, heard.degree)
    return BatchOutput(new_state, messages, deploy, o_local, v_lim, metrics)


# ------------------------------------------------------------------------------------------
# vectorised metrics (netsim.sim.metrics) and initial deployment (netsim.sim.simulator.lloyd_deploy)


@dataclass(frozen=True, slots=True)
class TruthMetrics:
    """The per-step metrics of ``netsim.sim.metrics`` against the true region (same numbers)."""

    coverage_disk: float  #: ``true_coverage(...).ratio``
    residual: float  #: ``true_coverage(...).residual`` (CVT residual / r)
    coverage_cell: float  #: ``cell_coverage(...)`` of the robots' own cells


#: up to this many robots the cells clipped to the true region share the cells' loop
_MERGE_CLIPPED_UP_TO = 80


def _with_truth_metrics(
    job: CellJob, positions: FloatArray, radio: Heard, region: FloatArray, r: float
) -> tuple[Cells, TruthMetrics]:
    """The robots' cells of ``job`` and the metrics: the robots' cells and the Voronoi cells
    of the true positions over the true region are clipped in one loop, the robots' cells
    clipped to the true region too when the swarm is small (a loop step costs about the same
    for 50 rows as for 150), after it from the finished cells when it is large."""
    halfplanes = np.array(polygon_halfplanes(as_points(region)))
    true_cells = voronoi_job(
        np.asarray(positions, dtype=float), radio.index, radio.valid, halfplanes, 0.5 * r
    )
    if len(job.cx) <= _MERGE_CLIPPED_UP_TO:
        cells, voronoi, clipped = run_cell_jobs(job, true_cells, clipped_job(job, halfplanes))
        areas = np.where(cells.empty, 0.0, clipped.moments_area)
    else:
        cells, voronoi = run_cell_jobs(job, true_cells)
        areas = clipped_areas(cells, halfplanes)
    area = polygon_area(region)
    ratio, residual = _coverage_and_residual(voronoi, positions, area, r)
    return cells, TruthMetrics(ratio, residual, min(1.0, sum(areas.tolist()) / area))


def _coverage_and_residual(
    cells: Cells, positions: FloatArray, region_area: float, r: float
) -> tuple[float, float]:
    """``true_coverage``'s two numbers from the Voronoi cells of the true positions."""
    covered = 0.0
    for a in cells.area.tolist():  # the per-robot loop's order
        covered += a
    if cells.empty.any():
        residual = math.inf
    else:
        gaps = np.hypot(cells.centroid_x - positions[:, 0], cells.centroid_y - positions[:, 1])
        residual = max(0.0, float(gaps.max())) if len(gaps) else 0.0
    return min(1.0, covered / region_area), residual / r


def true_coverage(
    positions: FloatArray, neighbours: Heard, region: FloatArray, r: float
) -> tuple[float, float]:
    """``netsim.sim.metrics.true_coverage``: (coverage by disks, CVT residual / r)."""
    halfplanes = np.array(polygon_halfplanes(as_points(region)))
    cells = voronoi_cells(positions, neighbours.index, neighbours.valid, halfplanes, 0.5 * r)
    return _coverage_and_residual(cells, positions, polygon_area(region), r)


def cell_coverage(cells: Cells, region_halfplanes: FloatArray, region_area: float) -> float:
    """``netsim.sim.metrics.cell_coverage`` of the robots' own cells over the true region."""
    return min(1.0, sum(clipped_areas(cells, region_halfplanes).tolist()) / region_area)


def pair_stats(positions: FloatArray, r: float, safety: float) -> tuple[PairStats, Heard]:
    """``netsim.sim.metrics.pair_stats`` (the same numbers) and the r-disk graph as a ``Heard``.

    Only the pairs a k-d tree finds within r (1 + 1e-9) are measured, with the reference's
    own formula (``np.hypot`` of the difference), so the graph, the collisions and, when the
    graph has an edge, the smallest distance are exactly the reference's.  Without an edge
    (or for a safety distance of r or more) the reference runs itself.
    """
    m = len(positions)
    pairs = (
        cKDTree(positions).query_pairs(r * (1.0 + 1e-9), output_type="ndarray")
        if m > 1 and safety < r
        else np.zeros((0, 2), dtype=np.intp)
    )
    i, j = pairs[:, 0], pairs[:, 1]
    dist = np.hypot(positions[i, 0] - positions[j, 0], positions[i, 1] - positions[j, 1])
    edge = dist <= r
    if not edge.any():
        stats = reference_pair_stats(positions, r, safety)
        return stats, Heard.from_lists(stats.neighbours)
    i, j, dist = i[edge], j[edge], dist[edge]
    rows = np.concatenate((i, j))
    cols = np.concatenate((j, i))
    order = np.lexsort((cols, rows))
    rows, cols = rows[order], cols[order]
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(m, m))
    components, _ = connected_components(graph.tocsr(), directed=False)
    counts = np.bincount(rows, minlength=m)
    neighbours = np.split(cols, np.cumsum(counts)[:-1])
    stats = PairStats(
        float(dist.min()), components == 1, int(np.count_nonzero(dist < safety)), neighbours
    )
    width = max(int(counts.max()), 1)
    valid = np.arange(width) < counts[:, None]
    index = np.zeros((m, width), dtype=np.int64)
    index[valid] = cols
    return stats, Heard(index, valid)


def lloyd_deploy(
    region: FloatArray, start: FloatArray, r: float, tolerance: float, max_iterations: int
) -> tuple[FloatArray, int]:
    """``netsim.sim.simulator.lloyd_deploy``, with the cells of all robots computed at once."""
    halfplanes = np.array(polygon_halfplanes(as_points(region)))
    p = np.array(start, dtype=float)
    for it in range(1, max_iterations + 1):
        heard = pair_stats(p, r, 0.0)[1]
        cells = voronoi_cells(p, heard.index, heard.valid, halfplanes, 0.5 * r)
        nxt = np.where(
            cells.empty[:, None], p, np.stack([cells.centroid_x, cells.centroid_y], axis=1)
        )
        moved = float(np.max(np.hypot(*(nxt - p).T)))
        p = nxt
        if moved < tolerance * r:
            return p, it
    return p, max_iterations


_malloc_tuned = False


def keep_freed_memory() -> None:
    """Ask glibc's allocator to keep freed memory for reuse (process-wide, once).

    A vectorised step allocates and frees many arrays of 0.1-1 MB; by default glibc serves
    those with fresh pages (mmap, or a heap it trims back after every step), and the page
    faults cost about a fifth of a step at n = 300.  Elsewhere (not glibc) this does nothing.
    """
    global _malloc_tuned
    if _malloc_tuned:
        return
    _malloc_tuned = True
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3  # <malloc.h>
    libc.mallopt(m_mmap_threshold, 64 << 20)
    libc.mallopt(m_trim_threshold, 256 << 20)
    libc.mallopt(m_top_pad, 64 << 20)


class BatchSwarm:
    """The live robots of a simulation, stepped together (``netsim.sim.simulator.RobotSwarm``'s
    twin).

    Rows are the live robots in ascending id order; a robot's last message is the row of the
    same index in ``outbox`` (the radio delivers it to the robots within r of it).
    """

    def __init__(self, mission: Mission, positions: FloatArray, scale_m: float | None) -> None:
        keep_freed_memory()
        self.mission = mission
        self.scale_m = scale_m
        self.pos = np.array(positions, dtype=float)
        self.state, self.outbox = initial_batch(range(mission.params.n), self.pos, mission)
        self.memo = RegionMemo(mission.trajectory)

    def robots(self) -> list[int]:
        return self.state.robots.tolist()

    def positions(self) -> FloatArray:
        return self.pos.copy()

    def progress(self) -> FloatArray:
        return self.state.progress

    def pair_stats(self, positions: FloatArray, r: float, safety: float) -> tuple[PairStats, Heard]:
        return pair_stats(positions, r, safety)

    def step(
        self,
        positions: FloatArray,
        heard: Heard,
        broadcast: float | None,
        region: FloatArray,
    ) -> StepView:
        """Every live robot's Alg. 2 step, and the step's metrics against the true region."""
        told = np.full(len(self.pos), np.nan)
        if broadcast is not None:
            if self.mission.method is Method.LLOYD:
                told[:] = broadcast
            else:
                told[self.state.robots == self.mission.leader] = broadcast
        out = batch_step(
            self.state, positions, heard, self.outbox, self.mission, told,
            truth=region, memo=self.memo,
        )  # fmt: skip
        d, truth = out.deploy, out.truth
        assert truth is not None
        return StepView(
            d.e_i,
            d.d_i,
            out.state.velocity_x,
            out.state.overspeed_x,
            truth.coverage_disk,
            truth.residual,
            truth.coverage_cell,
            out,
        )

    def advance(self, view: StepView) -> None:
        """Vehicles reach their targets, messages go on air."""
        out: BatchOutput = view.outputs  # type: ignore[assignment]
        tx, ty = out.deploy.target_x, out.deploy.target_y
        if self.scale_m is not None:
            tx, ty = vehicle_roundtrip(tx, ty, self.scale_m)
        self.pos = np.stack([tx, ty], axis=1)
        self.state, self.outbox = out.state, out.messages

    def remove(self, gone: list[int]) -> None:
        keep = ~np.isin(self.state.robots, gone)
        self.state = self.state.take(keep)
        out = self.outbox
        # the messages are the states' (one table of floods for both)
        self.outbox = BatchMessages(
            self.state, out.step, out.position_x[keep], out.position_y[keep], out.degree[keep]
        )
        self.pos = self.pos[keep]


def vehicle_roundtrip(
    x: FloatArray, y: FloatArray, scale_m: float
) -> tuple[FloatArray, FloatArray]:
    """``agent.core.units.vehicle_roundtrip`` of every point: through float32 metres and back."""
    north = (y * scale_m).astype(np.float32).astype(float)
    east = (x * scale_m).astype(np.float32).astype(float)
    return east / scale_m, north / scale_m


__all__ = [
    "BatchMessages",
    "BatchOutput",
    "BatchState",
    "BatchSwarm",
    "DeployBatch",
    "Heard",
    "Polygons",
    "batch_step",
    "cell_coverage",
    "initial_batch",
    "lloyd_deploy",
    "true_coverage",
]
