"""What the simulated radio does to a message on one link: loss, latency, jitter (and so
reordering), with seeded draws.

One module for both radios, so that they draw the same numbers in the same order: the relay
(:mod:`netsim.radio.relay`, the multi-process one) and the in-process simulator
(:mod:`netsim.sim.simulator`).  Lockstep: for the messages of step s, gated by range on the
positions of step s+1, :meth:`LinkDraws.lockstep` draws, over the (receivers x senders) matrix of
live robots in ascending id order, first whether each link loses its message (when
``loss > 0``), then each link's jitter in whole steps, uniform in ``0..jitter_steps`` (when
``jitter_steps > 0``).  A message that is not lost is delivered with the batch of step
``s + latency_steps + jitter``: robot i hears it at step ``s + 1 + latency_steps + jitter``.
Jitter makes a later message overtake an earlier one on the same link (reordering).
Realtime: the same loss draw, then a jitter uniform in ``[0, jitter_ms)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Impairment:
    """The radio's impairments, the same on every link."""

    loss: float = 0.0  #: probability that one message is lost on one link
    latency_steps: int = 0  #: lockstep: extra steps every message takes
    jitter_steps: int = 0  #: lockstep: up to this many more, uniform per message and link
    latency_ms: float = 0.0  #: realtime: delay of every delivery
    jitter_ms: float = 0.0  #: realtime: up to this much more, uniform per message and link

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss must be in [0, 1], got {self.loss}")
        if self.latency_steps < 0 or self.jitter_steps < 0:
            raise ValueError("latency and jitter steps must be >= 0")
        for name in ("latency_ms", "jitter_ms"):
            value = getattr(self, name)
            if not (value >= 0.0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a number >= 0, got {value}")

    @property
    def lockstep_active(self) -> bool:
        """Whether a lockstep radio does anything but gate by range."""
        return self.loss > 0.0 or self.latency_steps > 0 or self.jitter_steps > 0


class LinkDraws:
    """The seeded generator of one radio and the order its draws are made in (module
    docstring).  ``seed`` is the run's seed: ``swarm up`` passes the simulator's."""

    def __init__(self, impairment: Impairment, seed: int) -> None:
        self.impairment = impairment
        self.rng = np.random.default_rng([seed, 7])

    def lost(self, ok: np.ndarray) -> np.ndarray:
        """Which of the links ``ok`` (bool, receivers x senders) lose their message."""
        if self.impairment.loss <= 0.0:
            return np.zeros_like(ok)
        return ok & (self.rng.random(ok.shape) < self.impairment.loss)

    def lockstep(self, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lost, delay): which links lose their message, and every link's delay in steps
        (latency + jitter) for those that do not."""
        lost = self.lost(ok)
        delay = np.full(ok.shape, self.impairment.latency_steps, dtype=np.int64)
        if self.impairment.jitter_steps > 0:
            delay += self.rng.integers(0, self.impairment.jitter_steps + 1, size=ok.shape)
        return lost, delay

    def realtime(self, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lost, delay_s) for realtime delivery: loss, then latency + jitter in seconds."""
        lost = self.lost(ok)
        delay_ms = np.full(ok.shape, self.impairment.latency_ms)
        if self.impairment.jitter_ms > 0.0:
            delay_ms += self.rng.uniform(0.0, self.impairment.jitter_ms, size=ok.shape)
        return lost, delay_ms / 1000.0
