"""The clock a process reads, injected so that tests can drive it (the ``time`` module is one).

The pure core never reads the time; the pacers, the runtime loop and the mission server read it
through this protocol, so a test steps a fake clock instead of sleeping.
"""

from __future__ import annotations

from typing import Protocol


class Clock(Protocol):
    """``time.monotonic``, ``time.time`` and ``time.time_ns``: the ``time`` module satisfies it."""

    def monotonic(self) -> float: ...
    def time(self) -> float: ...
    def time_ns(self) -> int: ...
