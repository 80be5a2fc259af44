"""Age-aware neighbours: what a robot knows of each neighbour, and how old it is.

The paper assumes that what a robot hears is current (Assumption 3).  A real radio delays,
drops and reorders; this module lets Alg. 1 and 2 use a neighbour's message knowing its age
(docs/radio.md).  It is active when ``Params.max_age >= 1``; with ``max_age == 0`` the
controller uses only what it heard this step, as if it were fresh (the paper, bit for bit).

Age.  Robot j's message of step m carries its target p_{j,m+1} (``RobotMessage.position``),
which a fresh radio delivers for robot i's step m+1.  At i's step k it is therefore
``age = k - 1 - m`` steps old: j has made ``age`` more steps since.

Memory.  Each robot keeps the newest message of every neighbour (by the message's own step,
so a reordered older one never replaces a newer one) and the one before it, and drops them
once the newest is older than ``max_age`` or once the neighbour cannot be within r any more
(below).  ``max_age_for`` gives the memory a radio needs: its latency, plus the longest
silence its loss explains (the fewest losses in a row whose probability is at most
``SILENCE_PROBABILITY``): a longer memory only keeps a dead robot's ghost longer.  The
cell (Alg. 1) uses every remembered neighbour; the exchanges of Alg. 2 (flooding, the
average consensus of o, v and the pose, the Metropolis degree) use only the robots heard in
this step, each with its newest message: a consensus step is an exchange, and counting a
robot that did not exchange makes the weights asymmetric, which biases the averages (the
progress drifts).

Where the neighbour is now: two predictions.  (a) Its announced position q_j moved ``age``
times by the robot's feedforward estimate A^_{k+1} (Alg. 1 l.6): Def. 3 presumes the
region's movements since similar, and a robot keeping the near-CVT formation moves with the
region.  (b) With the message before the newest, q_j extrapolated ``age`` steps at the
neighbour's own last velocity (the issue's "positions extrapolated from the neighbour's last
velocity"): a robot that lags its cell, or catches up with it, keeps doing so for a while,
which (a) misses (docs/radio.md: a lagging neighbour presumed by (a) alone was run into, to
0.027 r).  The neighbour is presumed at the midpoint of the two, within half their distance
of it; and within ``age * s_j`` of it, s_j being its rearrangement, its last step's travel
d_j (flooded in its own message) less the feedforward displacement at q_j: rho_j is the
larger of the two (only (a) and age * s_j without an earlier message).  In the spirit of
ref. [19]'s shrunk cells, Alg. 1's Voronoi half-plane against it is shrunk by
``Params.stale_shrink * rho_j``: a share only, because shrinking by the whole bound leaves
gaps between the cells that cost coverage and cohesion more than they buy safety once the
positions are predicted (docs/radio.md has the measurements).  Alg. 1 l.1 (within r)
applies to the presumed position.

Two feedforwards (ref. [19]'s shrunk cells, a second share).  Alg. 1's cells are disjoint
and one rigid motion A^ keeps them so.  But each robot moves its cell by its own A^_i, the
motion of its own region estimate, and two estimates on either side of a waypoint move by
two different motions: on the corridor's turn, a robot whose estimate was past waypoint 3
stepped 0.387 r, 0.22 r of it the next leg's translation, while its neighbour, whose last
step was still mostly the turn's, stepped 0.117 r, and the two came within 0.039 r
(docs/radio.md, "A turn's feedforward").  The neighbour's A^_j is known
from its message (``presumed_motion``: its region estimate's last step of eq. (2)); delta_ij,
the distance between the two images of the pair's midpoint (``feedforward_mismatch``), is how
much the two motions can close the gap between the cells, and each shrinks its half-plane by
``Params.mismatch_shrink * delta_ij`` more (half: the pair's shares add to delta).  Exact
for motions that translate; zero when the estimates agree.

A damped step (Alg. 1 l.15).  Lloyd's step toward a centroid computed from neighbours
``a`` steps old is a delayed feedback, which the whole step excites (``deploy_gain``): the
robot takes ``1 / (1 + a/2)`` of the way, a the mean age of its neighbours within r.

Staleness alarm (Def. 4, eq. 1, a third term).  ``u_i``, the mean rho_j over the neighbours
within r, is the distance by which robot i's picture of its neighbourhood may be wrong; the
term is ``sat((u_i - u_warn) / (u_alarm - u_warn))`` with the thresholds ``Params.stale_*``
(fractions of r).  Because s_j shrinks with the region's speed, the swarm slows until
``age * s`` is back at the warning value, and speeds up again when the ages fall.

Spread alarm (eq. 1, a fourth term; proposed method).  ``psi_i``, the largest distance
between a vertex of the robot's region estimate (at its progress sigma_i) and the same vertex
of a neighbour's, over the neighbours heard as early as the radio can deliver (age 0: an
older one's pose is a prediction, whose error the staleness term answers), is how far apart
their region estimates are (a turn or a morph counts as much as a translation); the term is
``sat((psi_i - psi_warn) / (psi_alarm - psi_warn))`` with ``Params.spread_*`` (fractions of
r).  Lost exchanges leave the average consensus of the pose (Alg. 2) behind the robots' own
integration of v (eq. 2), which each does at its own v: the estimates drift apart at a rate
that grows with v, while the consensus pulls them together at a rate per exchange that does
not.  Slowing the region lets the consensus win; without it, corridor n = 50 at 50% loss had
estimates 0.6 to 1.3 legs apart and disconnected in 2 of 3 seeds (docs/radio.md).

Partitions (``Params.silent_hold`` >= 1; docs/lab.md).  A robot cut off from the swarm
hears nobody, and nobody hears it.  Both sides keep to one rule, so that each knows where
the other is without hearing it: a robot that has heard none of its neighbours for
``max_age`` steps (every one it remembers is that old or older) holds where it is, and
pauses its region estimate (eq. 4's v_lim = 0, as the operator's pause); and a neighbour
silent for ``max_age`` steps that cannot have left the range is remembered for
``silent_hold`` steps more, held where its own region estimate took it in those steps
(``held_position``).  Until then, both sides presume each other moving as before (the
predictions above).  Without the rule
(``silent_hold = 0``) a silent neighbour is forgotten at ``max_age``: its neighbours' cells
grow into its place, where a cut robot still is, and the cut robots, each deploying alone on
its whole disc, converge on one another.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from agent.core.consensus import UNKNOWN_AGE, FloodTable
from agent.core.deploy import within_r
from agent.core.messages import RobotMessage, latest_by_sender, message_age
from agent.core.params import Params
from agent.core.region import RigidMotion, Trajectory
from agent.core.speed import sat01

Point = tuple[float, float]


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
    inbox = list(inbox)
    now = {m.sender for m in inbox if m.sender != robot}
    heard: list[RobotMessage] = []
    ages: list[int] = []
    fresh: list[bool] = []
    for m in latest_by_sender([*memory, *inbox], robot):  # memory first: it wins a tie
        age = message_age(step, m)
        if age <= max_age:
            heard.append(m)
            ages.append(age)
            fresh.append(m.sender in now)
    return heard, ages, fresh


def previous(
    memory: Sequence[RobotMessage], inbox: Iterable[RobotMessage], newest: Sequence[RobotMessage]
) -> list[RobotMessage | None]:
    """For each of ``newest`` (``hear``'s), the newest earlier message of its sender in
    ``memory`` and ``inbox`` (None without one): the two give the neighbour's last velocity."""
    before: dict[int, RobotMessage] = {}
    last = {m.sender: m.step for m in newest}
    for m in [*memory, *inbox]:
        if m.sender in last and m.step < last[m.sender]:
            seen = before.get(m.sender)
            if seen is None or m.step > seen.step:
                before[m.sender] = m
    return [before.get(m.sender) for m in newest]


def followed(message: RobotMessage, age: int, motion: RigidMotion | None) -> Point:
    """The neighbour's announced position moved ``age`` times by the feedforward A^_{k+1}
    (Alg. 1 l.6, Def. 3: the movements since are presumed similar), which a neighbour keeping
    the near-CVT formation follows; as announced without motion."""
    q = message.position
    if motion is None:
        return q
    for _ in range(age):
        q = motion.apply(q)
    return q


def extrapolated(message: RobotMessage, age: int, earlier: RobotMessage) -> Point:
    """The neighbour's announced position extrapolated ``age`` steps at its last velocity:
    the two announced positions over the steps between them."""
    (x, y), (px, py) = message.position, earlier.position
    dt = message.step - earlier.step
    return (x + age * (x - px) / dt, y + age * (y - py) / dt)


def predicted(
    message: RobotMessage,
    age: int,
    motion: RigidMotion | None,
    earlier: RobotMessage | None = None,
) -> tuple[Point, float]:
    """Where a neighbour is presumed to be now, and how far from there it may be by the
    disagreement of the two predictions (module docstring): with an ``earlier`` message,
    the midpoint of the feedforward's prediction and its own velocity's, and half their
    distance; without, the feedforward's and 0."""
    q = followed(message, age, motion)
    if earlier is None or age == 0:
        return q, 0.0
    e = extrapolated(message, age, earlier)
    mid = (0.5 * (q[0] + e[0]), 0.5 * (q[1] + e[1]))
    return mid, 0.5 * math.hypot(q[0] - e[0], q[1] - e[1])


def last_travel(message: RobotMessage) -> float:
    """d_j: how far the neighbour moved in its last step (Alg. 1 l.16, the entry it floods
    for itself); 0 when unknown."""
    values = message.flood.values
    if not 0 <= message.sender < values.shape[0]:
        return 0.0
    d = float(values[message.sender, 1])
    return d if math.isfinite(d) and d > 0.0 else 0.0


def rearrangement(message: RobotMessage, motion: RigidMotion | None) -> float:
    """s_j: how far the neighbour moved in its last step besides following the region: its
    own d_j less the feedforward displacement at its position, in absolute value (all of d_j
    without motion); 0 when unknown."""
    d = last_travel(message)
    if d == 0.0 or motion is None:
        return d
    q = message.position
    moved = motion.apply(q)
    return abs(d - math.hypot(moved[0] - q[0], moved[1] - q[1]))


#: The longest silence of a neighbour that the flood cannot tell from a lost robot's: news of
#: it comes through a robot that heard it, two hops, so at latency 0 the robot's flood table
#: can hold news newer than the neighbour's last message only from age 3 (``news_since``)
UNTOLD_SILENCE = 2


def news_since(
    flood: FloodTable, messages: Sequence[RobotMessage], ages: Sequence[int]
) -> list[bool]:
    """For each remembered message of ``age``, whether the robot's flood table (its previous
    step's, Alg. 2 l.2) holds its sender's entry younger than the message: the sender was
    alive after it, heard by others, and its silence is this link's.  A dead robot's entry
    is never younger than its last message."""
    n = flood.ages.shape[0]
    return [
        0 <= m.sender < n and int(flood.ages[m.sender]) < a
        for m, a in zip(messages, ages, strict=True)
    ]


def neighbourhood(
    heard: Sequence[RobotMessage],
    ages: Sequence[int],
    fresh: Sequence[bool],
    earlier: Sequence[RobotMessage | None],
    motion: RigidMotion | None,
    position: Point,
    r: float,
    horizon: int | None = None,
    held: Sequence[Point | None] | None = None,
    news: Sequence[bool] | None = None,
) -> tuple[list[tuple[int, Point]], list[float], list[int]]:
    """Alg. 1's neighbours, age-aware: (id, presumed position), rho_j, how far each may be
    from there, and age_j (module docstring).  A remembered neighbour (not heard this
    step) is kept only while it cannot have left the range, ``||q^_j - p_i|| + reach <= r``:
    then its silence is the radio's, and forgetting it would let the cell grow into it.
    One that may have left is forgotten, as the paper does: its silence may be the range's,
    and the swarm's cohesion depends on cells growing toward robots that move away.

    Its reach is where it may be relative to the formation, rho_j, when it is known alive:
    silent ``UNTOLD_SILENCE`` steps or fewer, or with ``news`` of it since its message
    (``news_since``); the formation moves with the region, this robot too.  Otherwise it
    may be dead, and its ghost, presumed to follow the region, would hold its neighbours off
    the hole (with rho_j alone, corridor n = 20 at 30% loss disconnected 4 steps after the
    fault): it may have gone ``age`` steps as far as its last one (d_j) in any direction,
    ``max(rho_j, age * d_j)``.  (With that reach for all, a live neighbour silent two steps
    at full speed, 0.43 r a step, was forgotten beyond 0.14 r, and two such robots closed
    to 0.035 r; docs/radio.md, "Loss at full speed".)

    ``horizon`` (``Params.max_age`` with ``Params.silent_hold``): a neighbour that old or
    older is a silent one (module docstring, "Partitions"), presumed held where it was at
    that age: its rho_j and reach stop growing there, and so does the age returned for it;
    ``held`` gives that place (:func:`held_position`, None to predict it as above)."""
    out: list[tuple[int, Point]] = []
    rho: list[float] = []
    kept: list[int] = []
    places = [None] * len(heard) if held is None else held
    told = [False] * len(heard) if news is None else news
    for m, a, f, e, h, alive in zip(heard, ages, fresh, earlier, places, told, strict=True):
        alive = alive or a <= UNTOLD_SILENCE
        if horizon is not None:
            a = min(a, horizon)
        q, spread = predicted(m, a, motion, e)
        if h is not None:
            q = h
        x = max(spread, a * rearrangement(m, motion)) if a else 0.0
        reach = x if alive else max(x, a * last_travel(m))  # a ghost: anywhere its steps take it
        if f or math.hypot(q[0] - position[0], q[1] - position[1]) + reach <= r:
            out.append((m.sender, q))
            rho.append(x)
            kept.append(a)
    return out, rho, kept


def held_position(trajectory: Trajectory, message: RobotMessage, horizon: int) -> Point:
    """Where a silent neighbour holds (module docstring, "Partitions"): its announced position
    moved by its own region estimate's motion over ``horizon`` steps at its announced
    velocity, the steps it took before it found itself alone.  Its own motion, not this
    robot's: a robot paused meanwhile (the ground station's pause) would otherwise presume
    it back where it announced."""
    after = extrapolated_progress(trajectory, message, horizon)
    if after == message.progress:
        return message.position
    return trajectory.motion(message.progress, after).apply(message.position)


def deploy_gain(
    position: Point, neighbours: Sequence[tuple[int, Point]], ages: Sequence[int], r: float
) -> float:
    """The share of the way to its cell's centroid a robot takes (Alg. 1 l.15 takes all of
    it): ``1 / (1 + a/2)``, a the mean age of the neighbours within r (1 with none, or all
    fresh: the paper's).  Lloyd's step on neighbours a steps old is a delayed feedback; in a
    chain, the alternating mode (crowding and spreading in turn) decays per step by the
    spectral radius of x_{k+1} = (1 - g/2) x_k - (g/2) x_{k-a}: at a = 2, 0.87 with the
    whole step, 0.74 with this one (docs/radio.md).  Without it the mode that stale
    neighbours excite kept the staleness alarm saturated: the region stalled and pairs came
    within 0.006 r."""
    near = within_r(position, neighbours, ages, r)
    if not near or not any(near):
        return 1.0
    return 1.0 / (1.0 + 0.5 * sum(near) / len(near))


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


def presumed_motion(
    trajectory: Trajectory, message: RobotMessage, age: int
) -> RigidMotion | None:
    """The feedforward A^_j the neighbour applies in this step (Alg. 1 l.4-6, proposed
    method), as far as its message tells: the region's motion over its last step of eq. (2),
    from its progress one step ago to its progress now (``extrapolated_progress``; the step
    before a fresh message's by ``Trajectory.retreat``).  None when it does not move."""
    v = message.velocity.x
    if age:
        before = extrapolated_progress(trajectory, message, age - 1)
        after = trajectory.advance(before, v)
    else:
        after = message.progress
        before = trajectory.retreat(after, v)
    if before == after:
        return None
    return trajectory.motion(before, after)


def feedforward_mismatch(
    own: RigidMotion | None, theirs: RigidMotion | None, position: Point, neighbour: Point
) -> float:
    """delta_ij: how far apart the robot's feedforward A^_i and the neighbour's A^_j take the
    midpoint of the two robots (where their cells meet), 0 when both are the same.

    Alg. 1's cells are disjoint, and one rigid motion keeps them so; two robots whose region
    estimates lie on either side of a waypoint move their cells by two motions, which can
    close the gap between them by up to delta (docs/radio.md, "A turn's feedforward").  Each
    shrinking its half-plane by delta / 2 keeps the moved cells apart."""
    if own is theirs or own == theirs:
        return 0.0
    x = (0.5 * (position[0] + neighbour[0]), 0.5 * (position[1] + neighbour[1]))
    a = own.apply(x) if own is not None else x
    b = theirs.apply(x) if theirs is not None else x
    return math.hypot(a[0] - b[0], a[1] - b[1])


#: The probability of a silence that ``max_age_for`` still puts down to the radio: 8 losses in
#: a row at 50% loss (0.4%), the margin that held at 50% (docs/radio.md, "max_age")
SILENCE_PROBABILITY = 0.5**8


def max_age_for(latency: int, loss: float) -> int:
    """``Params.max_age`` for a radio of ``latency`` steps (whole, jitter included) and
    ``loss``: the latency plus the fewest losses in a row, at least 1, as likely as
    ``SILENCE_PROBABILITY`` or less (1 without loss, 4 at 20%, 8 at 50%, 16 at 70%).  A
    neighbour silent longer is forgotten: the radio does not explain its silence, and
    remembering a dead robot holds its neighbours off its place (docs/radio.md, "max_age")."""
    if latency < 0 or not 0.0 <= loss < 1.0:
        raise ValueError(f"latency must be >= 0 and loss in [0, 1), got {latency}, {loss}")
    margin = 1
    while loss**margin > SILENCE_PROBABILITY:
        margin += 1
    return latency + margin


def staleness(
    position: Point, neighbours: Sequence[tuple[int, Point]], rho: Sequence[float], r: float
) -> float:
    """u_i: the mean rho_j over the neighbours Alg. 1 l.1 uses (within r; 0 with none)."""
    near = within_r(position, neighbours, rho, r)
    return sum(near) / len(near) if near else 0.0


def stale_term(u: float, p: Params) -> float:
    """eq. (1)'s third term: sat((u - u_warn) / (u_alarm - u_warn)), thresholds times r."""
    warn, alarm = p.stale_warning * p.r, p.stale_alarm * p.r
    return float(sat01((u - warn) / (alarm - warn)))


def pose_spread(trajectory: Trajectory, progress: float, presumed: Iterable[float]) -> float:
    """psi_i: how far apart the robot's region estimate (at ``progress``) and its neighbours'
    (at their ``presumed`` progress) are: the largest distance between a vertex of one and
    the same vertex of the other (normalised length; 0 with none).  The memoised geometry:
    a neighbour's progress is mostly one that every robot of a simulation asked for."""
    own = trajectory.geometry(progress).vertices
    farthest = 0.0
    for x in presumed:
        if x != progress:
            d = trajectory.geometry(x).vertices - own
            farthest = max(farthest, float(np.sqrt((d * d).sum(axis=1)).max()))
    return farthest


def spread_term(psi: float, p: Params) -> float:
    """eq. (1)'s fourth term: sat((psi - psi_warn) / (psi_alarm - psi_warn)), thresholds
    times r."""
    warn, alarm = p.spread_warning * p.r, p.spread_alarm * p.r
    return float(sat01((psi - warn) / (alarm - warn)))


def with_alarms(o: float, u: float, psi: float, p: Params) -> float:
    """eq. (1) with the staleness and spread terms: sat(crowding + lagging + stale +
    spread).  ``o`` is the paper's saturated sum; adding non-negative terms to it and
    saturating again is the same as adding them inside (all terms are >= 0), and with zero
    terms it is ``o`` itself."""
    return float(sat01(o + stale_term(u, p) + spread_term(psi, p)))
