"""Tests of netsim.sim.simulator and netsim.sim.metrics: determinism, fault injection, exact
metrics, the
float32 vehicle model, and the paper's Sec. V comparison end to end on the corridor scenario."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agent.core.cell import cell_of, polygon_halfplanes
from agent.core.controller import Method
from agent.core.params import Params
from agent.core.region import Pose, Trajectory
from netsim.scenario.loader import Fault, load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.metrics import cell_coverage, pair_stats, true_coverage
from netsim.sim.simulator import SimConfig, SimResult, run

ROOT = Path(__file__).resolve().parents[2]
CORRIDOR = SCENARIO_DIR / "corridor.toml"


def square(side: float) -> np.ndarray:
    h = side / 2
    return np.array([[h, -h], [h, h], [-h, h], [-h, -h]])


def sliding_square(n: int, **param_overrides: float) -> tuple[Trajectory, Params]:
    """A unit square translating by 1.5 along x: a short, cheap mission."""
    traj = Trajectory((Pose((0.0, 0.0), 0.0, square(1.0)), Pose((1.5, 0.0), 0.0, square(1.0))))
    return traj, Params.for_swarm(n, **param_overrides)


def positions_equal(a: SimResult, b: SimResult) -> bool:
    return len(a.positions) == len(b.positions) and all(
        np.array_equal(x, y, equal_nan=True) for x, y in zip(a.positions, b.positions, strict=True)
    )


# ----------------------------------------------------------------------------------------
# determinism


def test_same_seed_same_run_different_seed_different_run():
    traj, params = sliding_square(10)
    fault = Fault(0.2, 0.5)
    cfg = SimConfig(traj, params, Method.PROPOSED, seed=4, fault=fault, max_steps=80)
    a, b = run(cfg), run(cfg)
    assert positions_equal(a, b)
    assert a.metrics == b.metrics
    assert a.removed == b.removed and a.removed_at == b.removed_at
    c = run(SimConfig(traj, params, Method.PROPOSED, seed=5, fault=fault, max_steps=80))
    assert not np.array_equal(a.positions[0], c.positions[0])  # another initial deployment
    assert not positions_equal(a, c)


def test_baselines_are_deterministic_too():
    traj, params = sliding_square(8)
    for method in (Method.FF14, Method.LLOYD):
        cfg = SimConfig(traj, params, method, seed=2, constant_eta=0.2, max_steps=30)
        assert positions_equal(run(cfg), run(cfg))


# ----------------------------------------------------------------------------------------
# fault injection


@pytest.mark.parametrize("n", [10, 15, 20])
def test_fault_removes_a_tenth_once_when_true_progress_passes(n):
    traj, params = sliding_square(n)
    at = 0.4
    res = run(SimConfig(traj, params, Method.PROPOSED, seed=1, fault=Fault(0.1, at)))
    gone = round(0.1 * n)
    assert len(res.removed) == gone == len(set(res.removed))
    k = res.removed_at
    assert k is not None
    progress = res.metrics["progress"]
    # the first step whose true progress has passed at_progress
    assert progress[k] >= at and all(s < at for s in progress[:k])
    alive = res.metrics["alive"]
    assert alive[: k + 1] == [n] * (k + 1)
    assert alive[k + 1 :] == [n - gone] * (len(alive) - k - 1)  # once, and never again
    for step, pos in enumerate(res.positions):
        nan_rows = np.flatnonzero(np.isnan(pos[:, 0])).tolist()
        assert nan_rows == (res.removed if step > k else [])
    assert res.summary()["robots_end"] == n - gone


def test_fault_never_removes_the_ff14_leader():
    traj, params = sliding_square(10)
    res = run(
        SimConfig(
            traj,
            params,
            Method.FF14,
            seed=3,
            constant_eta=0.2,
            fault=Fault(0.9, 0.0),
            max_steps=3,
        )
    )
    assert res.removed_at == 0
    assert len(res.removed) == 8  # 9 candidates (the leader is not one), one always kept
    alive_after = set(range(10)) - set(res.removed)
    leader_pos = res.positions[0]
    centre = traj.vertices_at(0.0).mean(axis=0)
    leader = int(np.argmin(np.hypot(*(leader_pos - centre).T)))
    assert leader in alive_after


# ----------------------------------------------------------------------------------------
# metrics on hand-built cases


def test_one_robot_in_a_big_square_exact_metrics():
    r = 0.4
    traj = Trajectory((Pose((0.0, 0.0), 0.0, square(2.0)),))
    params = Params(n=1, r=r)
    res = run(SimConfig(traj, params, Method.PROPOSED, max_steps=5), start_positions=[[0.1, 0.2]])
    m = res.metrics
    expected = math.pi * (r / 2) ** 2 / 4.0
    assert m["coverage_disk"][0] == pytest.approx(expected, rel=1e-12)
    assert m["coverage_cell"][0] == pytest.approx(expected, rel=1e-12)
    assert m["residual"][0] == pytest.approx(0.0, abs=1e-12)  # a full disk: centroid = robot
    assert m["n_min"][0] == math.inf
    assert m["connected"][0] is True
    assert (m["collisions"][0], m["e_max"][0], m["region_d"][0], m["v"][0]) == (0, 0.0, 0.0, 0.0)
    assert m["d_max"][0] == pytest.approx(0.0, abs=1e-12)
    # at a CVT over the final (only) region at once; but 3% coverage is not a success
    assert res.steps == 0
    assert not res.success and "mean coverage" in res.failure


def test_true_coverage_robot_on_an_edge_half_disk():
    r = 0.3
    region = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    pos = np.array([[1.0, 0.0]])
    cov = true_coverage(pos, [np.array([], dtype=int)], region, r)
    big_r = r / 2
    assert cov.ratio == pytest.approx(0.5 * math.pi * big_r**2 / 4.0, rel=1e-12)
    # the half-disk's centroid is 4 R / (3 pi) from the robot
    assert cov.residual == pytest.approx(4 * big_r / (3 * math.pi) / r, rel=1e-12)


def test_true_coverage_two_overlapping_disks_is_the_union():
    r = 0.4
    big_r = r / 2
    d = 0.25
    region = np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])
    pos = np.array([[0.0, 0.0], [d, 0.0]])
    stats = pair_stats(pos, r, 0.0)
    cov = true_coverage(pos, stats.neighbours, region, r)
    lens = 2 * big_r**2 * math.acos(d / (2 * big_r)) - 0.5 * d * math.sqrt(4 * big_r**2 - d**2)
    assert cov.ratio == pytest.approx((2 * math.pi * big_r**2 - lens) / 16.0, rel=1e-12)
    # symmetric: both centroids equally far from their robots, pushed outwards
    assert cov.residual > 0.0


def test_cvt_residual_two_robots_in_unit_square():
    region = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    r = 5.0  # disks cover the square: the cells are the two halves
    stats_at = pair_stats(np.array([[0.25, 0.5], [0.75, 0.5]]), r, 0.0)
    at = true_coverage(np.array([[0.25, 0.5], [0.75, 0.5]]), stats_at.neighbours, region, r)
    assert at.residual == pytest.approx(0.0, abs=1e-12) and at.ratio == pytest.approx(1.0)
    off = np.array([[0.2, 0.5], [0.8, 0.5]])
    cov = true_coverage(off, pair_stats(off, r, 0.0).neighbours, region, r)
    assert cov.residual == pytest.approx(0.05 / r, rel=1e-9)


def test_pair_stats_exact():
    pos = np.array([[0.0, 0.0], [0.3, 0.0], [1.0, 0.0], [1.001, 0.0]])
    s = pair_stats(pos, 0.5, 0.01)
    assert s.n_min == pytest.approx(0.001, rel=1e-9)
    assert s.connected is False  # 0.3 -> 1.0 is 0.7 > r
    assert s.collisions == 1
    assert [nb.tolist() for nb in s.neighbours] == [[1], [0], [3], [2]]
    assert pair_stats(pos, 0.7, 0.0001).connected is True
    assert pair_stats(pos, 0.7, 0.0001).collisions == 0


def test_cell_coverage_counts_only_the_part_in_the_true_region():
    """A robot's cell computed on a stale estimate: only what overlaps the true region counts."""
    big_r = 0.2
    cell = cell_of((0.0, 0.0), big_r, [])  # the whole disk
    true_region = [(-1.0, -1.0), (0.0, -1.0), (0.0, 1.0), (-1.0, 1.0)]  # x <= 0
    cov = cell_coverage([cell], polygon_halfplanes(true_region), 2.0)
    assert cov == pytest.approx(0.5 * math.pi * big_r**2 / 2.0, rel=1e-12)


def test_region_d_is_the_constant_speed_of_the_baselines():
    """Lloyd at constant eta on a pure translation: the region moves eta r per step (Def. 6)."""
    traj, params = sliding_square(6)
    eta = 0.15
    steps = 12  # the leg (1.5 long) takes 1.5 / (eta r) = 14.5 steps
    assert steps < 1.5 / (eta * params.r)
    res = run(SimConfig(traj, params, Method.LLOYD, seed=0, constant_eta=eta, max_steps=steps))
    region_d = res.metrics["region_d"][1:]
    assert len(region_d) == steps
    np.testing.assert_allclose(region_d, eta, rtol=1e-9)
    np.testing.assert_allclose(res.metrics["v"], eta * params.r / 1.5, rtol=1e-12)


# ----------------------------------------------------------------------------------------
# the float32 vehicle model


def is_float32_metres(x: np.ndarray, scale: float) -> bool:
    """Every value is m / scale for a float32 m (what a MAVLink vehicle can be told)."""
    flat = x[~np.isnan(x)]
    return all(v == float(np.float32(v * scale)) / scale for v in flat.tolist())


def test_vehicle_scale_makes_every_position_a_float32_metres_value():
    traj, params = sliding_square(8)
    scale = 417.0
    res = run(SimConfig(traj, params, Method.PROPOSED, seed=0, max_steps=40, vehicle_scale_m=scale))
    assert len(res.positions) > 10
    assert all(is_float32_metres(p, scale) for p in res.positions)
    plain = run(SimConfig(traj, params, Method.PROPOSED, seed=0, max_steps=40))
    assert not all(is_float32_metres(p, scale) for p in plain.positions)  # the check bites
    # the rounding is below a millimetre of a 417 m unit: the runs stay close
    np.testing.assert_allclose(res.positions[5], plain.positions[5], atol=1e-4)


# ----------------------------------------------------------------------------------------
# end to end: the paper's Sec. V comparison on the corridor, n = 20


N_E2E = 20


def corridor_run(method: Method, eta: float = 0.4, constant_eta: float = 0.1) -> SimResult:
    sc = load_scenario(CORRIDOR)
    params = sc.mission_params(n=N_E2E, eta=eta)
    return run(
        SimConfig(
            trajectory=sc.trajectory,
            params=params,
            method=method,
            seed=sc.seed,
            constant_eta=constant_eta,
            fault=sc.fault,
            max_steps=sc.max_steps,
            cvt_tolerance=sc.cvt_tolerance,
            stop_on_failure=True,
        )
    )


def fastest_success(method: Method, speeds: list[float]) -> tuple[float, SimResult]:
    """The paper's "fastest trial that succeeded" over a descending list of constant speeds."""
    tried = []
    for eta in speeds:
        res = corridor_run(method, constant_eta=eta)
        tried.append((eta, res.failure))
        if res.success:
            return eta, res
    raise AssertionError(f"{method.value}: no constant speed succeeded: {tried}")


@pytest.fixture(scope="module")
def proposed() -> SimResult:
    return corridor_run(Method.PROPOSED, eta=0.4)


def test_proposed_succeeds_on_the_corridor(proposed):
    res = proposed
    assert res.success, res.failure
    m = res.metrics
    assert all(m["connected"])
    assert sum(m["collisions"]) == 0
    assert min(m["n_min"]) >= 0.005  # never closer than the safety distance (in r)
    assert m["residual"][-1] < 0.05  # a CVT over the final region ...
    assert m["progress"][-1] == pytest.approx(5.0)  # ... which is the last waypoint
    assert len(res.removed) == 2 and res.summary()["robots_end"] == 18
    assert res.summary()["coverage_mean"] >= 0.9


def test_proposed_needs_several_times_fewer_steps_than_lloyd(proposed):
    eta, lloyd = fastest_success(Method.LLOYD, [0.1, 0.08, 0.06, 0.05, 0.04, 0.03, 0.02])
    assert proposed.steps * 3 < lloyd.steps, (proposed.steps, eta, lloyd.steps)


def test_proposed_is_faster_than_ff14_with_equal_or_better_coverage(proposed):
    eta, ff14 = fastest_success(Method.FF14, [0.4, 0.35, 0.3, 0.25, 0.2, 0.15, 0.1])
    assert proposed.steps < ff14.steps, (proposed.steps, eta, ff14.steps)
    assert proposed.summary()["coverage_mean"] >= ff14.summary()["coverage_mean"]


def test_hop_counts_over_the_r_disk_graph() -> None:
    from netsim.sim.metrics import hop_counts

    chain_and_loner = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [9.0, 9.0]])
    hops = hop_counts(chain_and_loner, 1.0)
    assert hops[:4, :4].tolist() == [[abs(i - j) for j in range(4)] for i in range(4)]
    assert hops[4].tolist() == [-1, -1, -1, -1, 0] and hops[:, 4].tolist() == hops[4].tolist()
