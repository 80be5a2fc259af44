"""A robot that starts after step 0: a companion computer that rebooted mid-mission.

Its fresh state (``controller.initial_state``) is the swarm's at step 0: region estimate
sigma = 0, velocity and overspeed 0, knowing nobody.  Stepping from it would deploy it on the
region where the mission began and, through the pose consensus (Alg. 2 l.3), pull its
neighbours' estimates back toward it.  :func:`rejoined_state` gives it its neighbours' word
instead, from the first messages it hears: each message of step k-1 carries the sender's
region estimate for step k, so their mean is where the swarm believes the region is now.  The
consensus estimates ``x`` of v and o take their neighbours' mean too; the integral states
``z`` start at 0, as every robot's did at step 0, which keeps the sum of the z over the swarm
(the invariant of dynamic average consensus) what it was.  For ff14 it takes the most recent
region pose its neighbours know (Alg. 1 l.6 extrapolates from it).  Hearing nobody, it can
only keep its own state, at the swarm's step.  An announcement (step -1) is not a
neighbour's word: it is another robot's state before its first step (``messages.exchanges``).

Pure: messages in, state out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace

from agent.core.consensus import ConsensusState
from agent.core.controller import RobotState
from agent.core.messages import RobotMessage, exchanges, latest_by_sender

__all__ = ["rejoined_state"]


def rejoined_state(state: RobotState, step: int, inbox: Iterable[RobotMessage]) -> RobotState:
    """``state`` (its own, as it started) for step ``step``, from what it heard (module doc)."""
    # sender order: the same sums everywhere; not another late joiner's announcement (its
    # step-0 state: messages.exchanges)
    heard = [m for m in latest_by_sender(inbox, state.robot) if exchanges(m, step)]
    if not heard:
        return replace(state, step=step)
    progress = _mean([m.progress for m in heard])
    v = _mean([m.velocity.x for m in heard])
    o = _mean([m.overspeed.x for m in heard])
    newest = max(heard, key=lambda m: m.region_stamp)
    if newest.region_stamp > state.region_stamp:  # ff14: the most recent pose known
        state = replace(
            state,
            region_stamp=newest.region_stamp,
            region_progress=newest.region_progress,
            region_progress_prev=newest.region_progress_prev,
        )
    return replace(
        state,
        step=step,
        progress=progress,
        progress_prev=progress,  # no motion known yet: no feedforward on its first step
        velocity=ConsensusState(v, 0.0),
        overspeed=ConsensusState(o, 0.0),
    )


def _mean(values: list[float]) -> float:
    """Their mean, within their range: the correctly rounded sum over n can fall an ulp outside
    it (five copies of 6.919721552962034 average to 6.9197215529620335)."""
    return min(max(math.fsum(values) / len(values), min(values)), max(values))
