"""Partitions: a group of robots cut off the radio for a while, then healed.

A partition is written ``GROUP@START+DURATION``: ``GROUP`` robot indices (``0-3,7``), ``START``
and ``DURATION`` seconds from the mission's first step; e.g. ``0-6@20+5`` cuts robots 0..6 off
20 s after the start and heals them 5 s later.  A cut sets the robot's port on the ground
bridge down: the carrier goes on both ends, so nothing passes either way (the robot's own
loopback, where its vehicle's MAVLink runs, is untouched).  Healing sets it up again; TCP and
Zenoh sessions that outlived the cut go on (a cut shorter than Zenoh's lease, 10 s by
default, closes no session).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field

SPEC = re.compile(r"^([0-9,\-\s]+)@(\d+(?:\.\d+)?)\+(\d+(?:\.\d+)?)$")


@dataclass(frozen=True, slots=True)
class Partition:
    robots: tuple[int, ...]
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        if not self.robots:
            raise ValueError("a partition needs at least one robot")
        if self.duration_s <= 0:
            raise ValueError(f"a partition must last > 0 s, got {self.duration_s}")

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


def parse_robots(text: str) -> tuple[int, ...]:
    """``"0-3,7"`` -> (0, 1, 2, 3, 7)."""
    out: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        lo, _, hi = part.partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise ValueError(f"robots must look like 0-3,7; got {text!r}")
        first, last = int(lo), int(hi or lo)
        if last < first:
            raise ValueError(f"empty robot range {part!r}")
        out.update(range(first, last + 1))
    return tuple(sorted(out))


def parse_partition(text: str, n: int) -> Partition:
    """``GROUP@START+DURATION`` (module docstring).  Raises ValueError naming what is wrong."""
    m = SPEC.match(text.strip())
    if not m:
        raise ValueError(f"--partition must look like 0-6@20+5 (robots@start_s+duration_s), "
                         f"got {text!r}")  # fmt: skip
    robots = parse_robots(m.group(1))
    if robots and robots[-1] >= n:
        raise ValueError(f"--partition names robot {robots[-1]}, but there are {n} robots")
    if len(robots) == n:
        raise ValueError("--partition cuts every robot off: leave at least one connected")
    return Partition(robots, float(m.group(2)), float(m.group(3)))


@dataclass
class Schedule:
    """Cuts and heals at their times; ``set_link(robot, up)`` does it."""

    partitions: tuple[Partition, ...]
    set_link: Callable[[int, bool], None]
    cut: set[int] = field(default_factory=set)

    def poll(self, elapsed_s: float) -> list[str]:
        """Apply what is due ``elapsed_s`` after the start; one line per change."""
        want = {i for p in self.partitions if p.start_s <= elapsed_s < p.end_s for i in p.robots}
        events = []
        for i in sorted(want - self.cut):
            self.set_link(i, False)
        for i in sorted(self.cut - want):
            self.set_link(i, True)
        if want - self.cut:
            events.append(f"partition: robots {sorted(want - self.cut)} cut off")
        if self.cut - want:
            events.append(f"partition: robots {sorted(self.cut - want)} healed")
        self.cut = want
        return events

