"""A stuck robot: its vehicle alive, armed and in offboard, but not moving toward its setpoints.

The paper's failure model removes robots; a vehicle that reports itself fine but no longer
moves (a jammed motor, a frozen estimator, an emulator told to freeze it) would otherwise stay
in the swarm for ever, a static obstacle its neighbours' cells keep deploying around.
:class:`StuckWatch` is fed, at every step, the vehicle's position, the setpoint it was sent
and the vehicle's own clock (its ``time_boot_ms``: ``k*T`` in lockstep, so a paused or slow
swarm never counts as stuck; wall-clock ms in realtime), and says when the robot has been
asked to move at least ``tolerance`` for ``stuck_s`` seconds of that clock and has moved less
than ``tolerance`` since it was first asked.  A setpoint within ``tolerance`` of the position
(holding, paused, at the final CVT) resets the watch: not moving is what it was asked.

Pure: lengths in whatever unit the caller uses (the runtime uses metres), no clock of its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Point = tuple[float, float]

__all__ = ["StuckWatch"]


@dataclass(slots=True)
class StuckWatch:
    """Watches one robot's vehicle; :meth:`observe` once per step."""

    stuck_s: float  #: asked to move, and not moving, for this long (vehicle clock) is stuck
    tolerance: float  #: a move (or an asked move) shorter than this does not count
    anchor: Point | None = None  #: where the vehicle was when the current wait began
    since_s: float = 0.0  #: when it began (vehicle clock)
    asked: float = 0.0  #: the farthest setpoint from ``anchor`` since then

    def __post_init__(self) -> None:
        if not (self.stuck_s > 0 and math.isfinite(self.stuck_s)):
            raise ValueError(f"stuck_s must be positive, got {self.stuck_s}")
        if not (self.tolerance > 0 and math.isfinite(self.tolerance)):
            raise ValueError(f"tolerance must be positive, got {self.tolerance}")

    def observe(self, position: Point, setpoint: Point | None, t_s: float) -> float | None:
        """The vehicle at ``position`` at its time ``t_s`` (seconds); ``setpoint``: what it was
        last sent (None: nothing yet).  Returns how long it has been stuck (seconds of the
        vehicle's clock, at least ``stuck_s``; ``asked``: how far it was sent), or None."""
        anchor = self.anchor
        moved = anchor is None or _dist(position, anchor) >= self.tolerance
        idle = setpoint is None or _dist(setpoint, position) < self.tolerance  # not asked to
        if moved or idle or t_s < self.since_s:  # (a clock that went back: a rebooted vehicle)
            self._restart(position, t_s)
        if setpoint is None or idle:
            return None
        assert self.anchor is not None
        self.asked = max(self.asked, _dist(setpoint, self.anchor))
        stuck_for = t_s - self.since_s
        return stuck_for if stuck_for >= self.stuck_s else None

    def _restart(self, position: Point, t_s: float) -> None:
        self.anchor = position
        self.since_s = t_s
        self.asked = 0.0


def _dist(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
