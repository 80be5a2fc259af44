"""Alg. 2: one step of one robot, ``(state, position, inbox) -> (state, message, target)``.

The same function runs in the in-process simulator and in the robot's own process; it reads no
clock and touches no socket.  Three methods share it, so that they differ only where the paper
says they do (Sec. V, Fig. 3):

* ``proposed``: Alg. 2.  Each robot advances its own region estimate with its own velocity,
  regulated by overspeed feedback and agreed on by average consensus.  The pose itself is
  "computed by each robot i, at each step k, and consensuated with the others" (Sec. IV-E):
  before eq. (2) a robot averages its progress with its neighbours' (Metropolis weights),
  which is first-order dynamic average consensus with v as the input.  Without it the
  robots' progress integrals drift apart for good (1.3 r at n = 300 on the corridor); the
  progress has no exogenous reference, so robots that vanish cannot bias it.
  ``Params.pose_consensus = False`` runs Alg. 2 l.6 literally.
* ``ff14``: the feedforward method of [14].  An operator gives the true region pose, step by
  step, to one leader robot; it floods through the swarm, so robot i knows it h_i steps late
  and extrapolates it (Def. 3).  The region moves at a constant speed the operator chose.
* ``lloyd``: plain distributed Lloyd; the true region pose is broadcast to every robot each step
  and there is no feedforward.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from agent.core.cell import polygon_halfplanes
from agent.core.consensus import ConsensusState, FloodTable, merge_flood, metropolis_weights
from agent.core.deploy import DeployResult, deploy_step, within_r
from agent.core.hearing import (
    aged_flood,
    deploy_gain,
    extrapolated_progress,
    feedforward_mismatch,
    hear,
    held_position,
    neighbourhood,
    news_since,
    pose_spread,
    presumed_motion,
    previous,
    staleness,
    with_alarms,
)
from agent.core.messages import RobotMessage, exchanges, latest_by_sender
from agent.core.params import Params
from agent.core.region import RigidMotion, Trajectory, as_points, extrapolate
from agent.core.regulation import Neighbours, regulate
from agent.core.speed import limit_velocity, overspeed

Point = tuple[float, float]


class Method(StrEnum):
    """How a robot learns where the region is (module docstring)."""

    PROPOSED = "proposed"
    FF14 = "ff14"
    LLOYD = "lloyd"


@dataclass(frozen=True)
class Mission:
    """What every robot of a mission shares: waypoints, parameters, method."""

    trajectory: Trajectory
    params: Params
    method: Method = Method.PROPOSED
    leader: int = 0  #: ff14: the robot the operator gives the region pose to


@dataclass(frozen=True, slots=True)
class RobotState:
    """Robot i's memory between steps (Alg. 2 "Data")."""

    robot: int
    step: int  #: the step k this state is for
    progress: float  #: its region estimate Q^i_k, as progress sigma
    progress_prev: float  #: Q^i_{k-1} (after pose consensus), for the feedforward (Alg. 1 l.4)
    velocity: ConsensusState  #: v, consensus form
    overspeed: ConsensusState  #: o, consensus form
    flood: FloodTable  #: most recent n_j, d_j, e_j of every robot
    region_stamp: int = 0  #: ff14: step of the most recent true pose it knows
    region_progress: float = 0.0  #: ff14: that pose
    region_progress_prev: float = 0.0  #: ff14: the pose one step before it


@dataclass(frozen=True, slots=True)
class StepReport:
    """What happened inside the step: for telemetry and metrics, not needed to run."""

    deploy: DeployResult
    overspeed_local: float  #: o from this robot's own flood table (Def. 4)
    v_lim: float  #: eq. (4) on the robot's current leg
    staleness: float = 0.0  #: u_i of agent.core.hearing (0 without age-aware neighbours)


@dataclass(frozen=True, slots=True)
class StepOutput:
    state: RobotState  #: the state for step k+1
    message: RobotMessage  #: to broadcast now
    target: Point  #: to send to the vehicle: p_{i,k+1}
    report: StepReport
    #: age-aware neighbours (Params.max_age >= 1, agent.core.hearing): the newest message of
    #: each, by sender, to hand to the next step as its ``memory`` (() otherwise)
    memory: tuple[RobotMessage, ...] = ()


def initial_state(robot: int, mission: Mission) -> RobotState:
    """State at step 0: the swarm is deployed on Q_0, velocity zero, knowing nobody."""
    if not 0 <= robot < mission.params.n:
        raise ValueError(f"robot id {robot} outside 0..{mission.params.n - 1}")
    return RobotState(
        robot=robot,
        step=0,
        progress=0.0,
        progress_prev=0.0,
        velocity=ConsensusState(),
        overspeed=ConsensusState(),
        flood=FloodTable.empty(mission.params.n),
    )


def initial_message(state: RobotState, position: Point) -> RobotMessage:
    """The announcement a robot makes before step 0, so neighbours know where it is."""
    return RobotMessage(
        sender=state.robot,
        step=state.step - 1,
        position=position,
        degree=0,
        progress=state.progress,
        overspeed=state.overspeed,
        velocity=state.velocity,
        flood=state.flood,
        region_stamp=state.region_stamp,
        region_progress=state.region_progress,
        region_progress_prev=state.region_progress_prev,
    )


def neighbours(heard: Sequence[RobotMessage]) -> Neighbours:
    """The heard messages as the (K,) arrays of ``agent.core.regulation``, in sender order."""
    rows = np.array(
        [
            (m.progress, m.overspeed.x, m.overspeed.z, m.velocity.x, m.velocity.z, m.degree)
            for m in heard
        ],
        dtype=float,
    ).reshape(len(heard), 6)
    progress, o_x, o_z, v_x, v_z, degree = rows.T  # degrees are small integers: exact
    return Neighbours(
        progress, o_x, o_z, v_x, v_z, metropolis_weights(float(len(heard)), degree), True
    )


def neighbour_feedforwards(
    mission: Mission,
    messages: Sequence[RobotMessage],
    ages: Sequence[int],
    horizon: int | None = None,
) -> dict[int, RigidMotion | None]:
    """By sender, the feedforward A^_j each neighbour applies in this step, as its message
    tells (age-aware neighbours): its own region estimate's motion (proposed,
    ``agent.core.hearing.presumed_motion``), or the motion between the two true poses it
    knows ([14], Def. 3); none for Lloyd, nor for a neighbour silent for ``horizon`` steps
    or more, which holds (agent.core.hearing, "Partitions")."""
    traj = mission.trajectory
    out: dict[int, RigidMotion | None] = {}
    for m, a in zip(messages, ages, strict=True):
        if horizon is not None and a >= horizon:
            out[m.sender] = None
        elif mission.method is Method.PROPOSED:
            out[m.sender] = presumed_motion(traj, m, a)
        elif mission.method is Method.FF14 and m.region_progress != m.region_progress_prev:
            out[m.sender] = traj.motion(m.region_progress_prev, m.region_progress)
        else:
            out[m.sender] = None
    return out


def step(
    state: RobotState,
    position: Point,
    inbox: Iterable[RobotMessage],
    mission: Mission,
    broadcast: float | None = None,
    hold: bool = False,
    memory: Sequence[RobotMessage] = (),
) -> StepOutput:
    """Alg. 2 for robot ``state.robot`` at step k = ``state.step``.

    ``position`` is the robot's own measured position p_{i,k}; ``inbox`` the messages heard
    since the last step.  ``broadcast`` is the true region pose (as progress) that an operator
    sends this step: to every robot for ``lloyd``, to the leader for ``ff14``; unused by
    ``proposed``, whose whole point is that nobody has to.  ``hold`` is the operator's pause
    (``swarm gs pause``): eq. (4)'s speed limit becomes 0, so the region stops advancing while
    the robots keep deploying on it (proposed method; the baselines follow ``broadcast``).
    ``memory`` is the previous step's ``StepOutput.memory`` (age-aware neighbours: what the
    robot remembers of them besides ``state``, so that ``RobotState`` stays the paper's).
    """
    p = mission.params
    traj = mission.trajectory
    k = state.step
    remembered = None  # age-aware (agent.core.hearing): every neighbour known, for the cell
    ages: list[int] | None = None  # of ``heard``: None is Assumption 3 (all fresh)
    earlier: list[RobotMessage | None] = []
    isolated = False  # heard none of its neighbours for more than max_age steps (silent_hold)
    if p.max_age:
        inbox = list(inbox)
        remembered = hear(memory, inbox, state.robot, k, p.max_age + p.silent_hold)
        earlier = previous(memory, inbox, remembered[0])
        kept, kept_ages, fresh = remembered
        heard = [m for m, f in zip(kept, fresh, strict=True) if f]
        ages = [a for a, f in zip(kept_ages, fresh, strict=True) if f]
        # agent.core.hearing, "Partitions": the cut side holds, as the others presume it does
        isolated = p.silent_hold > 0 and bool(kept) and min(kept_ages) >= p.max_age
        hold = hold or isolated
    else:  # Assumption 3: what is heard this step is current
        heard = latest_by_sender(inbox, state.robot)

    # Region estimate Q^i_k and feedforward A^_{k+1} (Alg. 1 l.3-6)
    stamp, stamp_progress, stamp_prev = (
        state.region_stamp,
        state.region_progress,
        state.region_progress_prev,
    )
    if mission.method is Method.PROPOSED:
        geo = traj.geometry(state.progress)  # h_i = 0 (Alg. 2 l.1)
        region_pts, region_hps = geo.points, geo.halfplanes
        motion = (
            traj.motion(state.progress_prev, state.progress)
            if state.progress != state.progress_prev
            else None
        )
    elif mission.method is Method.LLOYD:
        geo = traj.geometry(state.progress if broadcast is None else broadcast)
        region_pts, region_hps = geo.points, geo.halfplanes
        motion = None
    else:  # ff14: most recent pose known to itself, its neighbours, or given by the operator
        if broadcast is not None and state.robot == mission.leader:
            prev = stamp_progress if stamp == k - 1 else broadcast
            stamp, stamp_progress, stamp_prev = k, broadcast, prev
        for m in heard:
            if m.region_stamp > stamp:
                stamp, stamp_progress, stamp_prev = (
                    m.region_stamp,
                    m.region_progress,
                    m.region_progress_prev,
                )
        known = traj.geometry(stamp_progress)
        motion = (
            traj.motion(stamp_prev, stamp_progress)  # l.4
            if stamp_progress != stamp_prev
            else None
        )
        if motion is not None and k > stamp:
            region_pts = as_points(extrapolate(known.vertices, motion, k - stamp))  # l.6, Def. 3
            region_hps = polygon_halfplanes(region_pts)
        else:
            region_pts, region_hps = known.points, known.halfplanes

    travel: list[float] | None = None
    shrink: list[float] | None = None  # of the half-planes, one per neighbour (age-aware)
    gain = 1.0  # Alg. 1 l.15 takes the whole way to the centroid
    if remembered is None:
        near = [(m.sender, m.position) for m in heard]
    else:
        horizon = held = None
        if p.silent_hold:  # agent.core.hearing, "Partitions"
            horizon = p.max_age
            if mission.method is Method.PROPOSED:
                held = [
                    held_position(traj, m, horizon) if a >= horizon else None
                    for m, a in zip(remembered[0], remembered[1], strict=True)
                ]
        news = news_since(state.flood, remembered[0], remembered[1])
        near, travel, near_ages = neighbourhood(
            *remembered, earlier, motion, position, p.r, horizon, held, news
        )
        gain = deploy_gain(position, near, near_ages, p.r)
        shrink = [p.stale_shrink * x for x in travel]  # ref. [19]'s shrunk cells
        if p.mismatch_shrink:  # ... and the two feedforwards' mismatch (agent.core.hearing)
            # only of the neighbours Alg. 1 l.1 uses (within r): the others' shrinks are unused
            used = {j for j, _ in within_r(position, near, near, p.r)}
            inside = [(m, a) for m, a in zip(*remembered[:2], strict=True) if m.sender in used]
            theirs = neighbour_feedforwards(
                mission, [m for m, _ in inside], [a for _, a in inside], horizon
            )
            shrink = [
                x + p.mismatch_shrink * feedforward_mismatch(motion, theirs[j], position, q)
                if j in theirs
                else x
                for (j, q), x in zip(near, shrink, strict=True)
            ]
    deploy = deploy_step(
        state.robot,
        position,
        near,
        region_pts,
        region_hps,
        motion,
        p.r,
        p.cell_margin * p.r,
        shrink,
        gain,
    )
    if isolated:  # held where it is: no travel this step (Alg. 1 l.15-16)
        deploy = replace(deploy, target=position, d_i=0.0)

    # Alg. 2 l.2: flooding of n, d, e
    flood = merge_flood(
        state.flood,
        state.robot,
        (deploy.n_i, deploy.d_i, deploy.e_i),
        [m.flood for m in heard]
        if ages is None
        else [aged_flood(m.flood, a) for m, a in zip(heard, ages, strict=True)],
        p.flood_max_age,
    )
    o_local = overspeed(flood.n_min(), flood.e_max(), p)  # Alg. 2 l.4, Def. 4
    u = psi = 0.0
    presumed: list[float] = []  # the neighbours' poses as of now (agent.core.hearing)
    if ages is not None:  # eq. (1)'s staleness and spread terms (docs/radio.md)
        assert travel is not None
        u = staleness(position, near, travel, p.r)
        if mission.method is Method.PROPOSED:
            presumed = [extrapolated_progress(traj, m, a) for m, a in zip(heard, ages, strict=True)]
            # of the neighbours heard as early as the radio can (age 0; agent.core.hearing)
            now = [x for x, a in zip(presumed, ages, strict=True) if not a]
            psi = pose_spread(traj, state.progress, now)
        o_local = with_alarms(o_local, u, psi, p)
    v_lim = limit_velocity(traj.leg_length(state.progress), p.eta, p.r, hold)  # eq. (4)

    # an announcement after step 0 is no exchange (messages.exchanges); age-aware, hearing.hear
    # kept only announcements young enough to be one.  The degree the robot announces is the
    # number of its exchanges, the one its own Metropolis weights use: counting another
    # (a rejoining robot's announcement) makes the weights asymmetric for that step
    exchanged = [m for m in heard if exchanges(m, k)] if ages is None else heard
    if mission.method is Method.PROPOSED:
        told = neighbours(exchanged)
        if ages is not None:
            told = replace(  # a neighbour's pose as of now (agent.core.hearing)
                told,
                progress=np.array(presumed, dtype=float),
            )
        # Alg. 2 l.3-6, the same function as the simulator's batch of every robot
        out = regulate(
            state.progress, state.overspeed.x, state.overspeed.z, state.velocity.x,
            state.velocity.z, o_local, v_lim, told, traj, p,
        )  # fmt: skip
        o_state = ConsensusState(float(out.overspeed_x), float(out.overspeed_z))
        v_state = ConsensusState(float(out.velocity_x), float(out.velocity_z))
        next_progress = float(out.progress)
        # the feedforward (Alg. 1 l.4) extrapolates the region's motion, sigma -> sigma + v,
        # not the consensus correction: neighbours corrected by different amounts would
        # otherwise extrapolate different motions and drive into each other
        motion_from = float(out.sigma)
    else:
        o_state = ConsensusState(o_local, 0.0)
        v_state = state.velocity
        # what the robot believes the true pose is: the operator's word, or the flooded one
        known_progress = stamp_progress if mission.method is Method.FF14 else state.progress
        next_progress = broadcast if broadcast is not None else known_progress
        motion_from = state.progress

    new_state = RobotState(
        robot=state.robot,
        step=k + 1,
        progress=next_progress,
        progress_prev=motion_from,
        velocity=v_state,
        overspeed=o_state,
        flood=flood,
        region_stamp=stamp,
        region_progress=stamp_progress,
        region_progress_prev=stamp_prev,
    )
    message = RobotMessage(
        sender=state.robot,
        step=k,
        position=deploy.target,
        degree=len(exchanged),
        progress=next_progress,
        overspeed=o_state,
        velocity=v_state,
        flood=flood,
        region_stamp=stamp,
        region_progress=stamp_progress,
        region_progress_prev=stamp_prev,
    )
    memory_out = (
        () if remembered is None else (*remembered[0], *(m for m in earlier if m is not None))
    )
    return StepOutput(
        new_state, message, deploy.target, StepReport(deploy, o_local, v_lim, u), memory_out
    )
