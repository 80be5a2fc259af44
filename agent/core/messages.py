"""What a robot broadcasts each step (Alg. 2), as a plain frozen value.

Encoding to bytes belongs to the wire edge (the Zenoh link), not here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from agent.core.consensus import ConsensusState, FloodTable

Point = tuple[float, float]

#: region_stamp of a robot that has no region pose to flood (method [14] only)
NO_STAMP = -1


@dataclass(frozen=True, slots=True)
class RobotMessage:
    """Robot ``sender``'s broadcast at the end of its step ``step``. Normalised units."""

    sender: int
    step: int
    position: Point  #: where the sender will be at step+1 (its target, Assumption 5)
    degree: int  #: how many neighbours the sender heard (Metropolis weights)
    progress: float  #: the sender's region estimate for step+1, as progress sigma
    overspeed: ConsensusState
    velocity: ConsensusState
    flood: FloodTable
    #: method [14]: the most recent region pose the sender knows, flooded from the leader:
    #: its step, and the progress at that step and the step before
    region_stamp: int = NO_STAMP
    region_progress: float = 0.0
    region_progress_prev: float = 0.0

    def __post_init__(self) -> None:
        if self.sender < 0 or self.degree < 0:
            raise ValueError("sender and degree must be non-negative")
        if not (math.isfinite(self.position[0]) and math.isfinite(self.position[1])):
            raise ValueError("position must be finite")
        if not math.isfinite(self.progress):
            raise ValueError("progress must be finite")


def latest_by_sender(inbox: Iterable[RobotMessage], robot: int) -> list[RobotMessage]:
    """The newest message of each other robot, ordered by sender (so floats sum the same way
    whatever order the radio delivered them in)."""
    newest: dict[int, RobotMessage] = {}
    for m in inbox:
        if m.sender == robot:
            continue
        seen = newest.get(m.sender)
        if seen is None or m.step > seen.step:
            newest[m.sender] = m
    return [newest[s] for s in sorted(newest)]


def message_age(step: int, message: RobotMessage) -> int:
    """Steps since ``message``'s content, at the receiver's step ``step`` (agent.core.hearing);
    0 for a message heard as early as the radio can deliver it (or from a robot ahead)."""
    return max(0, step - 1 - message.step)


def exchanges(message: RobotMessage, step: int) -> bool:
    """Whether ``message`` takes part in the consensus of a robot's step ``step`` (Alg. 2
    l.2-3).  An announcement (step -1, ``controller.initial_message``) carries the state of a
    robot that has not stepped yet, the swarm's at step 0 (progress 0): an exchange at step 0,
    no exchange later (with age-aware neighbours, ``agent.core.hearing.hear`` keeps only the
    announcements young enough to be one).  Later it comes from a robot (re)started
    mid-mission, and averaged in it pulls every neighbour's region estimate back toward where
    the mission began: in the soak (bench/soak.py) a rejoining robot's announcement took two
    neighbours' progress from 9.69 to 7.28 and 8.09 in one step, their targets jumped r/2 back,
    and the plausibility screens of their own neighbours then dropped them.  Its position
    still counts (the robot is there)."""
    return message.step >= 0 or message_age(step, message) == 0
