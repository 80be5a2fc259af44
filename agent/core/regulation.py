"""Alg. 2 l.3-6 of the proposed method, written once for one robot and for a swarm.

Given a robot's own state, its Def. 4 overspeed and its eq. (4) limit, and what its
neighbours broadcast: the average consensus of o (l.3), the drag force (eq. 5), the velocity
(eq. 6) and its consensus, the pose consensus and the region advance (l.6, eq. 2).
``agent.core.controller.step`` calls it with floats (its neighbours as (K,) arrays) and
``netsim.sim.batch.batch_step`` with one row per robot (neighbours (m, K)); the operations
and their order are the same (``agent.core.rows``), so the two paths agree to the last bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.core.consensus import metropolis_average, pi_consensus
from agent.core.params import Params
from agent.core.region import Trajectory
from agent.core.rows import select
from agent.core.speed import clamp_velocity, drag_force, next_velocity


@dataclass(frozen=True, slots=True)
class Neighbours:
    """What a robot's neighbours broadcast, one slot per neighbour in sender order:
    (K,) arrays for one robot, (m, K) for a swarm."""

    progress: np.ndarray
    overspeed_x: np.ndarray
    overspeed_z: np.ndarray
    velocity_x: np.ndarray
    velocity_z: np.ndarray
    weights: np.ndarray  #: Metropolis a_ij (``agent.core.consensus.metropolis_weights``)
    valid: Any  #: which slots hold a neighbour: a bool array, or ``True`` for all


@dataclass(frozen=True, slots=True)
class Regulated:
    """The robot's new o and v (consensus form), the pose it advanced from and to."""

    overspeed_x: Any
    overspeed_z: Any
    velocity_x: Any
    velocity_z: Any
    sigma: Any  #: the pose after the pose consensus, for the feedforward (controller)
    progress: Any  #: eq. (2) from sigma


def regulate(
    progress: Any,
    overspeed_x: Any,
    overspeed_z: Any,
    velocity_x: Any,
    velocity_z: Any,
    o_local: Any,
    v_lim: Any,
    heard: Neighbours,
    trajectory: Trajectory,
    p: Params,
) -> Regulated:
    """Alg. 2 l.3-6 (module docstring) from the robot's state at step k (floats or rows)."""
    w, valid = heard.weights, heard.valid
    # Alg. 2 l.3: average consensus of o (reference: this robot's Def. 4 overspeed)
    ox, oz = pi_consensus(
        overspeed_x, overspeed_z, o_local, heard.overspeed_x, heard.overspeed_z, w, valid,
        p.consensus_kp, p.consensus_ki,
    )  # fmt: skip
    drag = drag_force(ox, overspeed_x, p)  # eq. (5)
    v_local = next_velocity(velocity_x, drag, v_lim, p)  # eq. (6)
    # ... and of v (reference: this robot's eq. (6) update of its consensus velocity)
    vx, vz = pi_consensus(
        velocity_x, velocity_z, v_local, heard.velocity_x, heard.velocity_z, w, valid,
        p.consensus_kp, p.consensus_ki,
    )  # fmt: skip
    vx = clamp_velocity(vx, v_lim)  # eq. (6) saturation, after averaging
    arrived = progress >= trajectory.final
    # Alg. 2 l.6, eq. (2), from the pose averaged with the neighbours' (controller docstring)
    sigma = progress
    if p.pose_consensus:
        sigma = select(arrived, progress, metropolis_average(progress, heard.progress, w, valid))
    next_progress = trajectory.advance(sigma, vx)
    # The final pose is absorbing: nothing moves any more, so v means nothing here, and
    # eq. (4)'s v_lim = 0 would drag the neighbours' consensus v to 0 and leave them creeping
    # up to the end.  An arrived robot holds its pose and its v.
    vx = select(arrived, velocity_x, vx)
    vz = select(arrived, velocity_z, vz)
    return Regulated(ox, oz, vx, vz, sigma, next_progress)
