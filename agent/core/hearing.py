"""Age-aware neighbours: what a robot knows of each neighbour, and how old it is.

The paper assumes that what a robot hears is current (Assumption 3).  A real radio delays,
drops and reorders; this module lets Alg. 1 and 2 use a neighbour's message knowing its age
(docs/radio.md).  It is active when ``Params.max_age >= 1``; with ``max_age == 0`` the
controller uses only what it heard this step, as if it were fresh (the paper, bit for bit).

Age.  Robot j's message of step m carries its target p_{j,m+1} (``RobotMessage.position``),
which a fresh radio delivers for robot i's step m+1.  At i's step k it is therefore
``age = k - 1 - m`` steps old: j has made ``age`` more steps since.

Memory.  Each robot keeps the newest message of every neighbour (by the message's own step,
so a reordered older one never replaces a newer one), and drops it once older than
``max_age`` or once the neighbour cannot be within r any more (below).  The cell (Alg. 1)
uses every remembered neighbour; the exchanges of Alg. 2 (flooding, the average consensus of
o, v and the pose, the Metropolis degree) use only the robots heard in this step, each with
its newest message: a consensus step is an exchange, and counting a robot that did not
exchange makes the weights asymmetric, which biases the averages (the progress drifts).

Where the neighbour is now.  Its announced position q_j is moved ``age`` times by the robot's
feedforward estimate A^_{k+1} (Alg. 1 l.6): Def. 3 presumes the region's movements since
similar, and a robot keeping the near-CVT formation moves with the region.  What the
feedforward does not predict is the neighbour's rearrangement: s_j, its last step's travel d_j
(flooded in its own message) less the feedforward displacement at q_j.  The neighbour is taken
to be within ``rho_j = age * s_j`` of the presumed position.  In the spirit of ref. [19]'s
shrunk cells, Alg. 1's Voronoi half-plane against it is shrunk by ``Params.stale_shrink *
rho_j``: a share only, because shrinking by the whole bound leaves gaps between the cells that
cost coverage and cohesion more than they buy safety once the positions are predicted
(docs/radio.md has the measurements).  Alg. 1 l.1 (within r) applies to the presumed position.

Staleness alarm (Def. 4, eq. 1, a third term).  ``u_i``, the mean rho_j over the neighbours
within r, is the distance by which robot i's picture of its neighbourhood may be wrong; the
term is ``sat((u_i - u_warn) / (u_alarm - u_warn))`` with the thresholds ``Params.stale_*``
(fractions of r).  Because s_j shrinks with the region's speed, the swarm slows until
``age * s`` is back at the warning value, and speeds up again when the ages fall.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from agent.core.consensus import UNKNOWN_AGE, FloodTable
from agent.core.messages import RobotMessage
from agent.core.params import Params
from agent.core.region import RigidMotion, Trajectory

Point = tuple[float, float]


def message_age(step: int, message: RobotMessage) -> int:
    """Steps since ``message``'s content, at the receiver's step ``step`` (module docstring);
    0 for a message heard as early as the radio can deliver it (or from a robot ahead)."""
    return max(0, step - 1 - message.step)


def hear(
    memory: Sequence[RobotMessage],
    inbox: Iterable[RobotMessage],
    robot: int,
    step: int,
    max_age: int,
) -> tuple[list[RobotMessage], list[int], list[bool]]:
    """The newest message of each other robot from ``memory`` (the previous step's) and
    ``inbox``, by sender, with their ages at ``step`` and whether the sender was heard in
    this ``inbox``; those older than ``max_age`` dropped.

    A message replaces a remembered one only when it is newer (its ``step`` is larger), so
    a late message overtaken by a newer one changes nothing.
    """
    newest: dict[int, RobotMessage] = {m.sender: m for m in memory}
    now: set[int] = set()
    for m in inbox:
        if m.sender == robot:
            continue
        now.add(m.sender)
        seen = newest.get(m.sender)
        if seen is None or m.step > seen.step:
            newest[m.sender] = m
    heard: list[RobotMessage] = []
    ages: list[int] = []
    fresh: list[bool] = []
    for sender in sorted(newest):
        m = newest[sender]
        age = message_age(step, m)
        if age <= max_age:
            heard.append(m)
            ages.append(age)
            fresh.append(sender in now)
    return heard, ages, fresh


def predicted(message: RobotMessage, age: int, motion: RigidMotion | None) -> Point:
    """Where a neighbour is presumed to be now: its announced position moved ``age`` times by
    the feedforward A^_{k+1} (Alg. 1 l.6, Def. 3: the movements since are presumed similar),
    which a neighbour keeping the near-CVT formation follows; as announced without motion."""
    q = message.position
    if motion is None:
        return q
    for _ in range(age):
        q = motion.apply(q)
    return q


def rearrangement(message: RobotMessage, motion: RigidMotion | None) -> float:
    """s_j: how far the neighbour moved in its last step besides following the region: its
    own d_j (Alg. 1 l.16, the entry it floods for itself) less the feedforward displacement
    at its position, in absolute value (all of d_j without motion); 0 when unknown."""
    values = message.flood.values
    if not 0 <= message.sender < values.shape[0]:
        return 0.0
    d = float(values[message.sender, 1])
    if not (math.isfinite(d) and d > 0.0):
        return 0.0
    if motion is None:
        return d
    q = message.position
    moved = motion.apply(q)
    return abs(d - math.hypot(moved[0] - q[0], moved[1] - q[1]))


def neighbourhood(
    heard: Sequence[RobotMessage],
    ages: Sequence[int],
    fresh: Sequence[bool],
    motion: RigidMotion | None,
    position: Point,
    r: float,
) -> tuple[list[tuple[int, Point]], list[float]]:
    """Alg. 1's neighbours, age-aware: (id, presumed position) and rho_j = age_j * s_j, how
    far each may be from there (module docstring).  A remembered neighbour (not heard this
    step) is kept only while it cannot have left the range (``||q^_j - p_i|| + rho_j <= r``):
    then its silence is the radio's, and forgetting it would let the cell grow into it.  One
    that may have left is forgotten, as the paper does: its silence may be the range's, and
    the swarm's cohesion depends on cells growing toward robots that move away."""
    out: list[tuple[int, Point]] = []
    rho: list[float] = []
    for m, a, f in zip(heard, ages, fresh, strict=True):
        q = predicted(m, a, motion)
        x = a * rearrangement(m, motion) if a else 0.0
        if f or math.hypot(q[0] - position[0], q[1] - position[1]) + x <= r:
            out.append((m.sender, q))
            rho.append(x)
    return out, rho


def aged_flood(table: FloodTable, age: int) -> FloodTable:
    """A neighbour's flood table as of now: every known entry ``age`` hops older (a hop that
    took 1 + age steps), so a remembered table never looks as fresh as a new one."""
    if age == 0:
        return table
    known = table.ages < UNKNOWN_AGE
    ages = np.where(known, table.ages + age, UNKNOWN_AGE).astype(np.int32)
    return FloodTable(ages, table.values)


def extrapolated_progress(trajectory: Trajectory, message: RobotMessage, age: int) -> float:
    """A neighbour's region estimate (progress sigma) now: its announced one advanced ``age``
    more steps at its announced velocity (eq. 2), as it would have done itself."""
    sigma = message.progress
    v = message.velocity.x
    for _ in range(age):
        sigma = trajectory.advance(sigma, v)
    return sigma


def staleness(
    position: Point, neighbours: Sequence[tuple[int, Point]], rho: Sequence[float], r: float
) -> float:
    """u_i: the mean rho_j over the neighbours Alg. 1 l.1 uses (within r; 0 with none)."""
    near = [
        x
        for (_, q), x in zip(neighbours, rho, strict=True)
        if (q[0] - position[0]) ** 2 + (q[1] - position[1]) ** 2 <= r * r
    ]
    return sum(near) / len(near) if near else 0.0


def stale_term(u: float, p: Params) -> float:
    """eq. (1)'s third term: sat((u - u_warn) / (u_alarm - u_warn)), thresholds times r."""
    warn, alarm = p.stale_warning * p.r, p.stale_alarm * p.r
    x = (u - warn) / (alarm - warn)
    return 0.0 if x <= 0.0 else (1.0 if x >= 1.0 else x)


def with_staleness(o: float, u: float, p: Params) -> float:
    """eq. (1) with the staleness term: sat(crowding + lagging + stale).  ``o`` is the paper's
    saturated sum; adding a non-negative term to it and saturating again is the same as
    adding it inside (all terms are >= 0), and with a zero term it is ``o`` itself."""
    x = o + stale_term(u, p)
    return 1.0 if x >= 1.0 else x
