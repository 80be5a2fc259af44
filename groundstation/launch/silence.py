"""The ground station's pause for a partition (``Params.silent_hold``; docs/lab.md,
"Partitions").

A robot cut off from the swarm hears nobody, and holds once it has heard none of its
neighbours for ``max_age`` periods (agent.core.hearing, "Partitions").  The others do not
know that it is cut: they would fly on with the region and leave it behind, out of range
when the cut heals.  The ground station hears every robot (each one's telemetry, every
period; robots as clients of its router, the default topology), so it tells them: once a
live robot's telemetry is ``max_age - 1/2`` periods late, it pauses the region (``cmd/pause``,
as ``swarm gs pause``), which reaches the others about when the cut robot holds; once every
live robot is heard again, it resumes it.  Pure: the caller gives the times and sends the
commands.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum


class Change(StrEnum):
    PAUSE = "pause"  #: a robot fell silent, none was: pause the region
    RESUME = "resume"  #: every robot is heard again: resume it


@dataclass
class SilenceWatch:
    """Which live robots are silent, and when that changes."""

    period_s: float
    max_age: int
    silent: tuple[int, ...] = ()  #: the robots silent at the last update, in order

    @property
    def late_s(self) -> float:
        """How late a robot's telemetry is when it counts as silent."""
        return (self.max_age - 0.5) * self.period_s

    def update(self, now_s: float, heard_s: Mapping[int, float]) -> Change | None:
        """``heard_s``: each live robot heard so far, and when its latest telemetry came.
        PAUSE when some robot is silent and none was, RESUME when none is and some was,
        else None (a robot more or less among the silent changes nothing)."""
        was = bool(self.silent)
        self.silent = tuple(sorted(i for i, t in heard_s.items() if now_s - t > self.late_s))
        if self.silent and not was:
            return Change.PAUSE
        if was and not self.silent:
            return Change.RESUME
        return None
