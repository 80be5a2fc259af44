"""The waypoint plan of a running mission, its revisions and the one rule that merges them.

A mission's waypoints change while it runs (``swarm gs waypoint add`` / ``clear-after``):
every change makes a new *revision*.  A revision reaches a robot either from the ground
station (the mission topic, or the robot's own mission key for a teleoperated waypoint) or
from a neighbour's broadcast (flooded through the swarm's own radio links, paper Sec. V:
"it suffices that the following waypoint is sent to one or some of the robots well before
the swarm reaches the next waypoint, so it can be communicated to the others in time").

The merge rule (:func:`merge`), the same wherever a revision comes from, so that the order in
which a robot hears them does not matter:

* the newest revision wins: an older or equal one changes nothing;
* append-only beyond the current waypoint: a revision may change only waypoints after the
  one the robot is heading to (:func:`current_waypoint`), never one it has passed or is
  approaching; a revision that would is refused and the robot keeps its own.

Pure functions over plain values; no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.core.region import Pose, Trajectory


@dataclass(frozen=True)
class Plan:
    """A revision of the waypoint list."""

    revision: int
    trajectory: Trajectory
    #: the mission server's signature of this revision (agent.codec.plan_seal), which lets a
    #: robot tell a revision the server published from one a neighbour made up; b"": none
    seal: bytes = b""


class EditError(ValueError):
    """An edit of the plan that is not allowed (the message says why)."""


def same_pose(a: Pose, b: Pose) -> bool:
    """Bit-for-bit equal waypoints (revisions travel losslessly, so equal means identical)."""
    return (
        a.center == b.center
        and a.angle == b.angle
        and a.shape.shape == b.shape.shape
        and bool(np.array_equal(a.shape, b.shape))
    )


def current_waypoint(trajectory: Trajectory, sigma: float) -> int:
    """Index of the waypoint a region at progress ``sigma`` is heading to (the last one once
    there): waypoints below it are passed, and it is being approached."""
    last = len(trajectory.waypoints) - 1
    return min(math.floor(sigma) + 1, last) if sigma < last else last


def keeps_prefix(own: Trajectory, new: Trajectory, upto: int) -> int | None:
    """The first index in 0..upto where ``new`` differs from ``own`` (or lacks it), or None."""
    for w in range(upto + 1):
        if w >= len(new.waypoints) or not same_pose(own.waypoints[w], new.waypoints[w]):
            return w
    return None


@dataclass(frozen=True)
class Merge:
    """What :func:`merge` decided: the plan to use and why."""

    plan: Plan
    adopted: bool  #: the incoming revision replaced the robot's own
    reason: str = ""  #: why it did not, when it did not


def merge(own: Plan, incoming: Plan, sigma: float) -> Merge:
    """The plan a robot at progress ``sigma`` keeps after hearing ``incoming`` (module doc)."""
    if incoming.revision <= own.revision:
        return Merge(own, False, f"revision {incoming.revision} is not newer than {own.revision}")
    upto = current_waypoint(own.trajectory, sigma)
    differs = keeps_prefix(own.trajectory, incoming.trajectory, upto)
    if differs is not None:
        return Merge(own, False, f"revision {incoming.revision} changes waypoint {differs}, "
                                 f"passed or approached (current waypoint {upto})")  # fmt: skip
    return Merge(incoming, True)


def append(plan: Plan, pose: Pose) -> Plan:
    """A new revision with ``pose`` added at the end (raises EditError)."""
    if len(pose.shape) != len(plan.trajectory.waypoints[0].shape):
        raise EditError(
            f"the waypoint has {len(pose.shape)} vertices, the mission's have "
            f"{len(plan.trajectory.waypoints[0].shape)}"
        )
    return Plan(plan.revision + 1, Trajectory((*plan.trajectory.waypoints, pose)))


def clear_after(plan: Plan, index: int, current: int) -> Plan:
    """A new revision without the waypoints after ``index``; ``current`` is the waypoint the
    swarm is heading to, which cannot be removed, nor any before it (raises EditError)."""
    last = len(plan.trajectory.waypoints) - 1
    if not 0 <= index <= last:
        raise EditError(f"waypoint {index} does not exist (the mission has 0..{last})")
    if index < current:
        raise EditError(
            f"cannot remove waypoint {index + 1}: the swarm has passed or is approaching "
            f"waypoint {current}"
        )
    if index == last:
        raise EditError(f"nothing after waypoint {index} (it is the last one)")
    return Plan(plan.revision + 1, Trajectory(plan.trajectory.waypoints[: index + 1]))


def replace_after(plan: Plan, new: Trajectory, current: int) -> Plan:
    """A new revision with the waypoints of ``new``, which must keep 0..``current`` (a mission
    file loaded while the swarm runs; raises EditError)."""
    differs = keeps_prefix(plan.trajectory, new, current)
    if differs is not None:
        raise EditError(
            f"waypoint {differs} differs from the running mission's, and the swarm has passed "
            f"or is approaching waypoint {current}"
        )
    return Plan(plan.revision + 1, new)
