"""Alg. 2 behind one call, "step these robots", by each of its three paths.

* ``per-robot``: ``agent.core.controller.step`` on each robot (what a robot's process runs);
* ``batch-row``: ``netsim.sim.batch.batch_step`` on each robot alone, a batch of one row;
* ``batch-all``: ``batch_step`` on all the robots at once (what the simulator runs).

A test written against :class:`StepPath` and parametrised with :data:`ALL_PATHS` checks the
behaviour on every path, so a batch mirror that drifts fails the same test as the per-robot
code would (docs/batch.md).  The batch paths take each robot's newest message of each other
sender (``latest_by_sender``, as the per-robot step does); ``batch-all`` needs every robot
that heard a sender to have heard the same message of it, as on one radio.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pytest

from agent.core import controller
from agent.core.controller import Mission, RobotState, StepOutput
from agent.core.messages import RobotMessage, latest_by_sender
from netsim.sim import batch

Point = tuple[float, float]
Many = Callable[..., list[StepOutput]]


def one_at_a_time(step_one: Callable[..., StepOutput]) -> Many:
    """A path that steps each robot alone, with ``controller.step``'s arguments."""

    def run(
        states, positions, inboxes, mission, broadcasts, holds
    ) -> list[StepOutput]:  # batch_all's arguments
        rows = zip(states, positions, inboxes, broadcasts, holds, strict=True)
        return [step_one(s, p, inbox, mission, b, h) for s, p, inbox, b, h in rows]

    return run


def batch_all(
    states: Sequence[RobotState],
    positions: Sequence[Point],
    inboxes: Sequence[Sequence[RobotMessage]],
    mission: Mission,
    broadcasts: Sequence[float | None],
    holds: Sequence[bool],
) -> list[StepOutput]:
    """``controller.step`` of every robot, as one batch."""
    heard = [latest_by_sender(inbox, s.robot) for s, inbox in zip(states, inboxes, strict=True)]
    sent: dict[int, RobotMessage] = {}
    for messages in heard:
        for m in messages:
            seen = sent.setdefault(m.sender, m)
            if seen is not m and seen != m:
                raise ValueError(f"robots heard different messages of robot {m.sender}")
    # an outbox has a row whatever was heard (the simulator's holds every live robot's): the
    # first robot's announcement, which it does not hear itself
    outbox = list(sent.values()) or [controller.initial_message(states[0], positions[0])]
    rows = batch.BatchMessages.from_messages(outbox)
    state = batch.BatchState.from_states(states)
    out = batch.batch_step(
        state,
        np.array(positions, dtype=float).reshape(len(states), 2),
        batch.Heard.from_inboxes(state.robots, heard, rows),
        rows,
        mission,
        np.array([math.nan if b is None else b for b in broadcasts]),
        np.array(holds, dtype=bool),
    )
    return out.step_outputs()


def batch_row(
    state: RobotState,
    position: Point,
    inbox: Sequence[RobotMessage],
    mission: Mission,
    broadcast: float | None,
    hold: bool,
) -> StepOutput:
    """``controller.step`` as a batch of one row."""
    return batch_all([state], [position], [inbox], mission, [broadcast], [hold])[0]


@dataclass(frozen=True)
class StepPath:
    """One way of running Alg. 2 on robots (module docstring)."""

    name: str
    run: Many

    def many(
        self,
        states: Sequence[RobotState],
        positions: Sequence[Point],
        inboxes: Sequence[Sequence[RobotMessage]],
        mission: Mission,
        broadcasts: Sequence[float | None] | None = None,
        holds: Sequence[bool] | None = None,
    ) -> list[StepOutput]:
        """Every robot's step k (all at the same k) from its state, position and inbox."""
        m = len(states)
        return self.run(
            states,
            positions,
            inboxes,
            mission,
            [None] * m if broadcasts is None else broadcasts,
            [False] * m if holds is None else holds,
        )

    def one(
        self,
        state: RobotState,
        position: Point,
        inbox: Sequence[RobotMessage],
        mission: Mission,
        broadcast: float | None = None,
        hold: bool = False,
    ) -> StepOutput:
        """``agent.core.controller.step``'s call, on this path."""
        return self.run([state], [position], [inbox], mission, [broadcast], [hold])[0]


PER_ROBOT = StepPath("per-robot", one_at_a_time(controller.step))
BATCH_ROW = StepPath("batch-row", one_at_a_time(batch_row))
BATCH_ALL = StepPath("batch-all", batch_all)
PATHS = (PER_ROBOT, BATCH_ROW, BATCH_ALL)

#: parametrise a test over every path (its argument ``path``)
ALL_PATHS = pytest.mark.parametrize("path", PATHS, ids=[p.name for p in PATHS])
