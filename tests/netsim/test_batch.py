"""Agreement of the vectorised step (netsim.sim.batch) with the per-robot one
(agent.core.controller.step).

The batched step repeats the per-robot arithmetic operation for operation, so the agreement
asserted here is bit for bit (stronger than the 1e-9 the simulator needs): targets, n_i/d_i/e_i,
cells (vertices, area, centroid), flood ages and values, consensus states, progress, messages.
Inputs are real states captured from per-robot runs (corridor, n = 50, all three methods,
mid-mission), then edited into the awkward cases: robots outside the region (re-entry), an
empty cell, two coincident robots, a robot that hears nobody; hypothesis perturbs them more.
Whole runs (per-robot vs vectorised) must give identical ``SimResult``s, and the vectorised
metrics, geometry kernels and initial deployment equal their per-robot models.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from step_paths import BATCH_ALL, PER_ROBOT

import agent.core.controller as controller
import netsim.sim.simulator as sim
from agent.core import consensus
from agent.core.cell import (
    cell_of,
    clipped_moments,
    contains,
    polygon_halfplanes,
    voronoi_cell,
)
from agent.core.consensus import FloodTable
from agent.core.controller import Method, RobotState, StepOutput
from agent.core.messages import RobotMessage
from agent.core.region import estimate_motion
from netsim.scenario.loader import Fault, load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim import batch
from netsim.sim import batch_geometry as bg
from netsim.sim.metrics import cell_coverage, pair_stats, true_coverage
from netsim.sim.simulator import SimConfig, SimResult, run

ROOT = Path(__file__).resolve().parents[2]
CORRIDOR = load_scenario(SCENARIO_DIR / "corridor.toml")
TWO_ROOMS = load_scenario(SCENARIO_DIR / "two_rooms.toml")

PROPS = settings(
    max_examples=25,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


# ----------------------------------------------------------------------------------------
# exact comparison of per-robot objects


def differences(a: object, b: object, path: str = "") -> list[str]:
    """Paths where ``a`` and ``b`` differ (floats exactly, NaN equal to NaN)."""
    if isinstance(a, FloodTable) and isinstance(b, FloodTable):
        same = np.array_equal(a.ages, b.ages) and np.array_equal(a.values, b.values)
        return [] if same and a.ages.dtype == b.ages.dtype else [path]
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return [f"{path}: {type(a).__name__} vs {type(b).__name__}"]
        out: list[str] = []
        for f in dataclasses.fields(a):
            out += differences(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
        return out
    if isinstance(a, tuple | list):
        if not isinstance(b, tuple | list) or len(a) != len(b):
            return [f"{path}: {a!r} vs {b!r}"]
        out = []
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            out += differences(x, y, f"{path}[{i}]")
        return out
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return []
    return [] if a == b and type(a) is type(b) else [f"{path}: {a!r} vs {b!r}"]


# ----------------------------------------------------------------------------------------
# captured steps


@dataclasses.dataclass
class Captured:
    """Every live robot's inputs to one step of a per-robot run: robot i hears the messages of
    ``outbox`` from the senders ``hears[i]`` (as the simulator's radio delivers them)."""

    states: list[RobotState]
    positions: list[tuple[float, float]]
    outbox: dict[int, RobotMessage]
    hears: list[list[int]]
    broadcasts: list[float | None]
    mission: controller.Mission

    @property
    def inboxes(self) -> list[list[RobotMessage]]:
        return [[self.outbox[s] for s in senders] for senders in self.hears]

    def reference(self) -> list[StepOutput]:
        return [
            controller.step(s, p, inbox, self.mission, b)
            for s, p, inbox, b in zip(
                self.states, self.positions, self.inboxes, self.broadcasts, strict=True
            )
        ]

    def batched(self) -> list[StepOutput]:
        outbox = batch.BatchMessages.from_messages(list(self.outbox.values()))
        state = batch.BatchState.from_states(self.states)
        heard = batch.Heard.from_inboxes(state.robots, self.inboxes, outbox)
        told = np.array([math.nan if b is None else b for b in self.broadcasts])
        out = batch.batch_step(state, np.array(self.positions), heard, outbox, self.mission, told)
        return out.step_outputs()


def capture(config: SimConfig, at_step: int) -> Captured:
    """The inputs of every robot's ``agent.core.controller.step`` at ``at_step`` of
    ``run(config)``."""
    calls: list[tuple] = []
    real = controller.step

    def spy(state, position, inbox, mission, broadcast=None, hold=False, memory=()):
        assert not hold and not memory, "the captured runs are unpaused, with max_age 0"
        if state.step == at_step:
            calls.append((state, position, list(inbox), broadcast, mission))
        return real(state, position, inbox, mission, broadcast, hold, memory)

    sim.step = spy
    try:
        run(dataclasses.replace(config, max_steps=at_step, stop_on_failure=False))
    finally:
        sim.step = real
    assert calls, f"the run ended before step {at_step}"
    outbox = {m.sender: m for c in calls for m in c[2]}
    return Captured(
        [c[0] for c in calls], [c[1] for c in calls], outbox,
        [[m.sender for m in c[2]] for c in calls], [c[3] for c in calls], calls[0][4],
    )  # fmt: skip


def corridor(method: Method, n: int = 50, **changes) -> SimConfig:
    return SimConfig(
        CORRIDOR.trajectory,
        CORRIDOR.mission_params(n=n),
        method,
        seed=1,
        constant_eta=0.3,
        fault=CORRIDOR.fault,
        cvt_tolerance=CORRIDOR.cvt_tolerance,
        **changes,
    )


@pytest.fixture(scope="module", params=list(Method), ids=lambda m: m.value)
def mid_mission(request) -> Captured:
    """Corridor, n = 50, mid-mission (step 30: in the corridor, before the turn)."""
    return capture(corridor(request.param), 30)


def assert_agree(case: Captured) -> list[StepOutput]:
    ref, got = case.reference(), case.batched()
    assert len(ref) == len(got)
    for r, g in zip(ref, got, strict=True):
        diff = differences(r, g)
        assert not diff, f"robot {r.state.robot}: {diff[:5]}"
    return ref


# ----------------------------------------------------------------------------------------
# one step, real and edited states


def test_mid_mission_every_output_equal(mid_mission: Captured):
    assert_agree(mid_mission)
    assert np.mean([len(i) for i in mid_mission.inboxes]) > 8  # a realistic neighbourhood


def edited(case: Captured, **changes) -> Captured:
    return dataclasses.replace(case, **changes)


def region_of(case: Captured, robot: int) -> np.ndarray:
    s = case.states[robot]
    return case.mission.trajectory.vertices_at(s.progress)


def test_robots_outside_their_region_reenter(mid_mission: Captured):
    """Robots moved out of the region (Alg. 1 l.7-10), some beyond r/2 (empty shrunk disk)."""
    pos = list(mid_mission.positions)
    r = mid_mission.mission.params.r
    for i, push in ((0, 0.2), (7, 0.45), (19, 0.8), (33, 1.5)):
        centre = region_of(mid_mission, i).mean(axis=0)
        away = np.subtract(pos[i], centre)
        away /= np.hypot(*away)
        far = np.asarray(pos[i]) + (push * r + 0.4) * away
        pos[i] = (float(far[0]), float(far[1]))
    outs = assert_agree(edited(mid_mission, positions=pos))
    assert sum(o.report.deploy.e_i > 0 for o in outs) >= 3
    assert any(o.report.deploy.cell.centroid is None for o in outs)  # an empty cell


def place(case: Captured, moves: dict[int, tuple[float, float]], pairs=()) -> Captured:
    """``case`` with robots moved (and announcing where they are), and robot pairs that
    hear each other."""
    pos = list(case.positions)
    outbox = dict(case.outbox)
    for i, p in moves.items():
        pos[i] = p
        if i in outbox:
            outbox[i] = dataclasses.replace(outbox[i], position=p)
    hears = [list(h) for h in case.hears]
    for a, b in pairs:
        for x, y in ((a, b), (b, a)):
            if y not in hears[x]:
                hears[x] = sorted([*hears[x], y])
    return edited(case, positions=pos, outbox=outbox, hears=hears)


def test_empty_cell_behind_a_neighbour(mid_mission: Captured):
    """Robot 10 just outside an edge of its region with robot 11 between it and the edge:
    the cell of 10 is empty, and it falls back to agent.core.deploy.toward_within_voronoi.
    (The proposed method's estimate is the trajectory at the robot's progress; the
    baselines' estimates are the operator's or flooded poses, and have empty cells anyway
    when they lag, see the re-entry test.)"""
    case = mid_mission
    if case.mission.method is not Method.PROPOSED:
        pytest.skip("the region estimate is the robot's progress only for the proposed method")
    geo = case.mission.trajectory.geometry(case.states[10].progress)
    (ax, ay), (bx, by) = geo.points[0], geo.points[1]
    nx, ny, _ = geo.halfplanes[0]  # outward normal of the edge from vertex 0 to vertex 1
    r = case.mission.params.r
    mid = np.array([(ax + bx) / 2, (ay + by) / 2])
    far, near = mid + 0.1 * r * np.array([nx, ny]), mid + 0.03 * r * np.array([nx, ny])
    edited_case = place(case, {10: tuple(far.tolist()), 11: tuple(near.tolist())}, [(10, 11)])
    outs = assert_agree(edited_case)
    assert outs[10].report.deploy.e_i > 0 and outs[10].report.deploy.cell.centroid is None


def test_two_coincident_robots(mid_mission: Captured):
    """Robots 3 and 4 at exactly the same point, hearing each other (agent.core.deploy's split
    half-plane), both as they are and as they announced themselves."""
    case = place(mid_mission, {4: mid_mission.positions[3], 3: mid_mission.positions[3]}, [(3, 4)])
    outs = assert_agree(case)
    assert outs[3].report.deploy.n_i == 0.0 == outs[4].report.deploy.n_i


def test_a_robot_that_hears_nobody(mid_mission: Captured):
    hears = [[s for s in h if s != 5] for h in mid_mission.hears]
    hears[5] = []
    outs = assert_agree(edited(mid_mission, hears=hears))
    assert outs[5].report.deploy.n_i == math.inf


@PROPS
@given(data=st.data())
def test_perturbed_states_agree(mid_mission: Captured, data):
    """Random displacements (inside, outside, onto another robot) and dropped links."""
    case = mid_mission
    n = len(case.states)
    r = case.mission.params.r
    pos = list(case.positions)
    moved = data.draw(st.lists(st.integers(0, n - 1), max_size=6, unique=True))
    for i in moved:
        dx = data.draw(st.floats(-1.5, 1.5)) * r
        dy = data.draw(st.floats(-1.5, 1.5)) * r
        pos[i] = (pos[i][0] + dx, pos[i][1] + dy)
    if data.draw(st.booleans()):
        a, b = data.draw(st.lists(st.integers(0, n - 1), min_size=2, max_size=2, unique=True))
        pos[b] = pos[a]
    deaf = set(data.draw(st.lists(st.integers(0, n - 1), max_size=4)))
    hears = [[] if k in deaf else h for k, h in enumerate(case.hears)]
    assert_agree(edited(case, positions=pos, hears=hears))


def test_state_conversion_roundtrip(mid_mission: Captured):
    state = batch.BatchState.from_states(mid_mission.states)
    assert not differences(state.states(), mid_mission.states)
    messages = sorted(mid_mission.outbox.values(), key=lambda m: m.sender)
    rows = batch.BatchMessages.from_messages(messages)
    assert not differences([rows.message(i) for i in range(len(messages))], messages)


# ----------------------------------------------------------------------------------------
# the mirror's contract: the same inputs, and agreement where the captured states agree


#: each input of ``controller.step`` and the ``batch_step`` inputs that carry it for every robot
BATCH_INPUTS = {
    "state": ("state",),
    "position": ("positions",),
    "inbox": ("heard", "outbox"),
    "mission": ("mission",),
    "broadcast": ("broadcast",),
    "hold": ("hold",),
}
#: ``batch_step`` inputs with no per-robot twin: the simulator's metrics and geometry cache
BATCH_ONLY = ("truth", "memo")
#: ``controller.step`` inputs the batch does not carry: the age-aware memory, () at max_age 0,
#: the only case the simulator steps in batch (``SimConfig``'s per-robot rule)
PER_ROBOT_ONLY = ("memory",)


def test_batch_step_takes_every_input_of_the_per_robot_step():
    """A new input of one path (as ``hold`` once was of ``controller.step`` alone) fails here
    until the other has it too and it is mapped above."""
    per_robot = inspect.signature(controller.step).parameters
    batched = inspect.signature(batch.batch_step).parameters
    assert list(per_robot) == list(BATCH_INPUTS) + list(PER_ROBOT_ONLY), (
        "map the new input of controller.step"
    )
    carried = [b for bs in BATCH_INPUTS.values() for b in bs]
    assert list(batched) == carried + list(BATCH_ONLY), "map the new input of batch_step"
    for name, carriers in BATCH_INPUTS.items():  # optional on one path, optional on both
        optional = per_robot[name].default is not inspect.Parameter.empty
        for b in carriers:
            assert (batched[b].default is not inspect.Parameter.empty) == optional, b
    for b in BATCH_ONLY:
        assert batched[b].default is None, b
    for name in PER_ROBOT_ONLY:
        assert per_robot[name].default == (), name


def test_batch_state_holds_every_field_of_robot_state():
    """Every field of ``RobotState`` has its column(s) in ``BatchState`` (consensus states as
    x and z), so a new field of the robot's memory cannot be dropped by the batch."""
    fields = {f.name for f in dataclasses.fields(RobotState)}
    columns = {f.name for f in dataclasses.fields(batch.BatchState)}
    split = {"velocity", "overspeed", "flood"}  # ConsensusState and FloodTable, in columns
    expected = {"robots"} | (fields - split - {"robot"})
    expected |= {f"{name}_{c}" for name in ("velocity", "overspeed") for c in ("x", "z")}
    expected |= {"flood_ages", "flood_values"}
    assert columns == expected


def perturbed(draw, state: RobotState, final: float, max_age: int) -> RobotState:
    """``state`` with its progress (spread across the robots, some arrived, some crossing a
    waypoint), v, o and some flood ages redrawn."""
    progress = draw(
        st.one_of(
            st.floats(max(0.0, state.progress - 0.3), min(final, state.progress + 0.3)),
            st.sampled_from([final, math.floor(state.progress) + 1.0 - 1e-3]),
        )
    )
    ages = state.flood.ages.copy()
    for j, age in draw(
        st.lists(
            st.tuples(
                st.integers(0, len(ages) - 1),
                st.one_of(st.integers(0, max_age), st.just(consensus.UNKNOWN_AGE)),
            ),
            max_size=8,
        )
    ):
        ages[j] = 0 if j == state.robot else age
    speed = st.floats(0.0, 0.2)
    level = st.floats(0.0, 1.0)
    integral = st.floats(-0.5, 0.5)
    return dataclasses.replace(
        state,
        progress=progress,
        progress_prev=draw(st.sampled_from([progress, max(0.0, progress - draw(speed))])),
        velocity=consensus.ConsensusState(draw(speed), draw(integral)),
        overspeed=consensus.ConsensusState(draw(level), draw(integral)),
        flood=FloodTable(ages, state.flood.values),
    )


@PROPS
@given(data=st.data())
def test_perturbed_control_states_agree(mid_mission: Captured, data):
    """Progress, v, o and flood ages redrawn robot by robot, in the robots' states and,
    independently, in the messages they heard; some robots held by the operator.  The
    captured states have one progress for all (pose consensus has converged), so without
    the spread drawn here a batch pose consensus that ignored the neighbours would pass."""
    case = mid_mission
    final = case.mission.trajectory.final
    max_age = case.mission.params.flood_max_age
    n = len(case.states)
    draw = data.draw
    redrawn = set(draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=n, unique=True)))
    states = [
        perturbed(draw, s, final, max_age) if i in redrawn else s
        for i, s in enumerate(case.states)
    ]
    outbox = {
        j: dataclasses.replace(m, **_message_fields(perturbed(draw, _as_state(m), final, max_age)))
        if draw(st.booleans())
        else m
        for j, m in case.outbox.items()
    }
    holds = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    inboxes = [[outbox[s] for s in senders] for senders in case.hears]
    args = (states, case.positions, inboxes, case.mission, case.broadcasts, holds)
    ref, got = PER_ROBOT.many(*args), BATCH_ALL.many(*args)
    for r, g in zip(ref, got, strict=True):
        diff = differences(r, g)
        assert not diff, f"robot {r.state.robot}: {diff[:5]}"


def _as_state(m: RobotMessage) -> RobotState:
    return RobotState(
        m.sender, 0, m.progress, m.progress, m.velocity, m.overspeed, m.flood,
        m.region_stamp, m.region_progress, m.region_progress_prev,
    )  # fmt: skip


def _message_fields(s: RobotState) -> dict:
    return {"progress": s.progress, "velocity": s.velocity, "overspeed": s.overspeed,
            "flood": s.flood}  # fmt: skip


# ----------------------------------------------------------------------------------------
# whole runs: the vectorised simulator gives the same SimResult


def assert_same_result(a: SimResult, b: SimResult) -> None:
    assert a.metrics == b.metrics
    assert len(a.positions) == len(b.positions)
    for k, (x, y) in enumerate(zip(a.positions, b.positions, strict=True)):
        assert np.array_equal(x, y, equal_nan=True), f"positions differ at step {k}"
    for f in ("removed", "removed_at", "success", "steps", "failure", "deploy_iterations"):
        assert getattr(a, f) == getattr(b, f), f


def both_ways(config: SimConfig) -> tuple[SimResult, SimResult]:
    return run(config), run(dataclasses.replace(config, vectorised=True))


@pytest.mark.parametrize("method", list(Method), ids=lambda m: m.value)
def test_two_rooms_runs_are_identical(method: Method):
    """two_rooms, n = 20, 40 steps, with a fault: every position of every step bit-equal."""
    cfg = SimConfig(
        TWO_ROOMS.trajectory,
        TWO_ROOMS.mission_params(n=20),
        method,
        seed=2,
        constant_eta=0.3,
        fault=Fault(0.2, 0.3),
        max_steps=40,
    )
    per_robot, vectorised = both_ways(cfg)
    assert per_robot.removed_at is not None and len(per_robot.metrics["step"]) > 20
    assert_same_result(per_robot, vectorised)


def test_corridor_run_with_float32_vehicles_is_identical():
    cfg = corridor(Method.PROPOSED, n=20, max_steps=60, vehicle_scale_m=417.0)
    assert_same_result(*both_ways(cfg))


def test_corridor_run_to_the_end_is_identical():
    """The proposed method over the whole corridor, fault included, until the final CVT."""
    per_robot, vectorised = both_ways(corridor(Method.PROPOSED, n=20))
    assert per_robot.success and per_robot.removed
    assert_same_result(per_robot, vectorised)


# ----------------------------------------------------------------------------------------
# metrics, deployment and geometry kernels against their per-robot models

points = st.lists(
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)), min_size=1, max_size=40
).map(lambda ps: np.array(ps, dtype=float))


@PROPS
@given(p=points, r=st.floats(0.05, 1.0), safety=st.floats(0.0, 0.1))
def test_pair_stats(p, r, safety):
    if len(p) > 3:
        p[-1] = p[0]  # a coincident pair
    ref = pair_stats(p, r, safety)
    got, heard = batch.pair_stats(p, r, safety)
    assert (got.n_min, got.connected, got.collisions) == (ref.n_min, ref.connected, ref.collisions)
    assert [list(a) for a in got.neighbours] == [list(a) for a in ref.neighbours]
    assert [list(heard.index[i][heard.valid[i]]) for i in range(len(p))] == [
        list(a) for a in ref.neighbours
    ]


REGION = np.array(
    [(0.65 * math.cos(t), 0.49 * math.sin(t)) for t in np.linspace(0, 2 * math.pi, 17)[:-1]]
)


@PROPS
@given(p=points, r=st.floats(0.1, 0.8))
def test_true_coverage(p, r):
    stats = pair_stats(p, r, 0.0)
    ref = true_coverage(p, stats.neighbours, REGION, r)
    got = batch.true_coverage(p, batch.Heard.from_lists(stats.neighbours), REGION, r)
    assert got == (ref.ratio, ref.residual)


def test_cell_coverage_and_lloyd_deploy():
    rng = np.random.default_rng(3)
    start = sim.random_points_in(REGION, 30, rng)
    r = 0.3
    ref_p, ref_it = sim.lloyd_deploy(REGION, start, r, 0.002, 500)
    got_p, got_it = batch.lloyd_deploy(REGION, start, r, 0.002, 500)
    assert ref_it == got_it and np.array_equal(ref_p, got_p)
    hps = polygon_halfplanes([tuple(v) for v in REGION.tolist()])
    shifted = REGION + np.array([0.1, 0.05])
    true_hps = np.array(polygon_halfplanes([tuple(v) for v in shifted.tolist()]))
    centres = start + 0.02
    cells = [cell_of(tuple(c), 0.5 * r, hps) for c in centres.tolist()]
    rows = bg.cells_of(centres[:, 0], centres[:, 1], 0.5 * r, *_padded([hps] * len(start)))
    area = 0.9
    assert batch.cell_coverage(rows, true_hps, area) == cell_coverage(
        cells, list(map(tuple, true_hps)), area
    )


def _padded(lists):
    """Per-row half-plane lists as padded (rows, width, 3) slots and their mask."""
    width = max(1, *(len(h) for h in lists))
    hp = np.zeros((len(lists), width, 3))
    active = np.zeros((len(lists), width), dtype=bool)
    for i, h in enumerate(lists):
        if h:
            hp[i, : len(h)] = h
            active[i, : len(h)] = True
    return hp, active


halfplane = st.tuples(st.floats(0, 2 * math.pi), st.floats(-0.3, 0.6))


@PROPS
@given(
    centres=st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=1, max_size=12),
    cuts=st.lists(st.lists(halfplane, max_size=12), min_size=12, max_size=12),
    # 0 (a degenerate cell) or within agent.core.limits' extents: at r ~ 1e-106, r^2 loses
    # the vertex at the centre to rounding and both paths divide by its distance 0
    radius=st.just(0.0) | st.floats(1e-6, 0.5),
)
def test_cells_and_clipped_areas(centres, cuts, radius):
    """Cells (vertices, area, centroid), and their areas clipped by one more list."""
    lists = []
    for (cx, cy), hs in zip(centres, cuts, strict=False):
        lists.append(
            [(math.cos(a), math.sin(a), math.cos(a) * cx + math.sin(a) * cy + s) for a, s in hs]
        )
    c = np.array(centres)
    hp, active = _padded(lists)
    cells = bg.cells_of(c[:, 0], c[:, 1], radius, hp, active)
    extra = [(1.0, 0.0, 0.3), (0.0, -1.0, 0.2), (-0.6, 0.8, 0.1)]
    clipped = bg.clipped_areas(cells, np.array(extra))
    for i, (centre, hs) in enumerate(zip(centres, lists, strict=False)):
        ref = cell_of(centre, radius, hs)
        assert ref.vertices == cells.poly.vertices(i)
        assert ref.area == cells.area[i] and ref.radius == cells.radius[i]
        got = None if cells.empty[i] else (cells.centroid_x[i], cells.centroid_y[i])
        assert ref.centroid == got
        assert clipped_moments(ref, extra)[0] == clipped[i]


@PROPS
@given(p=points, r=st.floats(0.1, 0.8), margin=st.floats(0.0, 0.05))
def test_voronoi_cells(p, r, margin):
    stats = pair_stats(p, r, 0.0)
    heard = batch.Heard.from_lists(stats.neighbours)
    hps = polygon_halfplanes([tuple(v) for v in REGION.tolist()])
    cells = bg.voronoi_cells(p, heard.index, heard.valid, np.array(hps), 0.5 * r, margin)
    pts = [tuple(q) for q in p.tolist()]
    for i, q in enumerate(pts):
        ref = voronoi_cell(q, [pts[j] for j in stats.neighbours[i]], hps, 0.5 * r, margin)
        assert ref.vertices == cells.poly.vertices(i) and ref.area == cells.area[i]


@pytest.mark.parametrize("scenario", [CORRIDOR, TWO_ROOMS], ids=lambda s: s.name)
def test_region_geometry_and_motion(scenario):
    traj = scenario.trajectory
    rng = np.random.default_rng(7)
    sigma = np.concatenate([rng.uniform(-0.1, traj.final + 0.2, 60), np.arange(traj.final + 1)])
    after = sigma + rng.uniform(0.0, 0.05, len(sigma))
    memo = bg.RegionMemo(traj, capacity=100)  # small: the second call starts it afresh
    now, later = memo.rows(sigma), memo.rows(after)
    assert len(memo.slot) < len(sigma) + len(after)
    tiny = bg.RegionMemo(traj, capacity=10)  # too small to hold them at all
    assert np.array_equal(tiny.rows(sigma).halfplanes, now.halfplanes)
    motions = bg.estimate_motions(now, later, np.ones(len(sigma), dtype=bool))
    for i, (s, t) in enumerate(zip(sigma.tolist(), after.tolist(), strict=True)):
        geo = traj.geometry(s)
        assert geo.points == list(zip(now.x[i].tolist(), now.y[i].tolist(), strict=True))
        assert geo.halfplanes == [tuple(h) for h in now.halfplanes[i][now.active[i]].tolist()]
        ref = estimate_motion(geo.points, traj.geometry(t).points)
        got = (motions.angle[i], (motions.pivot_x[i], motions.pivot_y[i]))
        assert got == (ref.angle, ref.pivot)
        assert (motions.shift_x[i], motions.shift_y[i]) == ref.shift
        q = (float(geo.vertices[:, 0].mean() + 0.3), float(geo.vertices[:, 1].mean()))
        inside = bg.contains_rows(
            now.x[i : i + 1], now.y[i : i + 1], *map(np.array, ([q[0]], [q[1]]))
        )
        assert bool(inside[0]) == contains(geo.points, q)
