"""How far a robot's broadcast may move from the same sender's last one, and the screen that
drops those that move farther (a faulty or compromised robot: authentication says who spoke,
not whether what it says is possible).

Per control period T, the bounds of the mission's own rules (normalised units):

* **position** (``RobotMessage.position``, the sender's target p_{i,k+1}, Assumption 5):
  Alg. 1 puts the target at the centroid of a cell inside a disk of radius r/2 around the
  robot (l.11-14; an empty cell: at most r/2 toward the region, ``toward_within_voronoi``),
  moved by the feedforward (l.15), the region's motion of one step, which eq. (4) limits to
  eta r along the trajectory.  So a target is at most ``(1/2 + eta) r`` from where the robot
  is, and a robot moving toward its setpoint ends between where it was and its target:
  two targets g steps apart are at most ``(g + 1) (1/2 + eta) r`` apart.
* **progress** (the proposed method's region estimate): eq. (2) advances it by v, which
  eq. (6) saturates at v_lim = min(1, eta r / ||Q_{w+1} - Q_w||) (eq. 4), at most
  ``min(1, eta r / shortest leg)`` per step; the pose consensus before it (Alg. 2 l.6,
  ``agent.core.controller``) moves it within the spread of the neighbours' estimates, which
  the consensus keeps below one step's advance (docs/security.md, the measured spreads).
  Two messages g steps apart: at most ``(g + 1) v_max`` apart.  The baselines' progress is
  the operator's word (a broadcast or its flood), not the robot's: not bounded here.

g counts the steps between the two messages (``|step_new - step_last|``), so steps skipped in
between (lost messages, a stalled sender) widen the bound as they should; the extra step
covers the consensus correction and a target reached only in part.  Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from agent.core.controller import Method, Mission
from agent.core.messages import RobotMessage
from agent.core.params import Params
from agent.core.region import Trajectory
from agent.core.speed import limit_velocity


@dataclass(frozen=True, slots=True)
class Reach:
    """The farthest a robot's announcements move in one control period."""

    position: float  #: normalised length
    progress: float | None  #: progress sigma; None: not bounded (the baselines)

    def allows(self, last: RobotMessage, new: RobotMessage) -> bool:
        """Whether ``new`` is physically possible given the same sender's ``last``."""
        periods = abs(new.step - last.step) + 1
        dx = new.position[0] - last.position[0]
        dy = new.position[1] - last.position[1]
        if math.hypot(dx, dy) > periods * self.position:
            return False
        return self.progress is None or abs(new.progress - last.progress) <= (
            periods * self.progress
        )


def reach(params: Params, trajectory: Trajectory, own_progress: bool) -> Reach:
    """The module's bounds for a mission; ``own_progress``: the proposed method, whose robots
    advance their own progress (the baselines are told theirs)."""
    position = (0.5 + params.eta) * params.r  # Alg. 1 l.11-15, eq. (4)
    if not own_progress:
        return Reach(position, None)
    legs = [length for length in trajectory.leg_lengths if length > 0.0]
    shortest = min(legs, default=0.0)
    v_max = float(limit_velocity(shortest, params.eta, params.r)) if legs else 0.0  # eq. (4)
    return Reach(position, v_max)


@dataclass
class Screen:
    """The newest plausible message of each sender, against which the next ones are judged.

    A sender's first message is taken as it is (nothing to compare it with).  A message that
    is not newer than the reference is judged against it too (a late or repeated one) but
    does not replace it; a dropped message never does, so a forged one cannot move the
    reference for the genuine ones that follow."""

    reach: Reach
    last: dict[int, RobotMessage] = field(default_factory=dict)

    @classmethod
    def for_mission(cls, mission: Mission) -> Screen:
        """An empty screen with the bounds of ``mission``."""
        return cls(reach(mission.params, mission.trajectory, mission.method is Method.PROPOSED))

    def widen(self, mission: Mission) -> None:
        """Also allow what ``mission`` (a waypoint revision) allows: a new, shorter leg lets
        the region advance faster (eq. 4), and neighbours adopt a revision at different
        steps, so the bounds only ever grow."""
        new = Screen.for_mission(mission).reach
        old = self.reach
        progress = None if new.progress is None or old.progress is None else max(
            old.progress, new.progress
        )
        self.reach = Reach(max(old.position, new.position), progress)

    def admits(self, message: RobotMessage) -> bool:
        """Whether ``message`` is plausible; remembers it when it is the sender's newest."""
        seen = self.last.get(message.sender)
        if seen is not None and not self.reach.allows(seen, message):
            return False
        if seen is None or message.step > seen.step:
            self.last[message.sender] = message
        return True
