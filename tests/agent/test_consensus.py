"""Tests of agent.core.consensus: flooding of (n_j, d_j, e_j) with hop ages (Alg. 2 l.2) and the PI
dynamic average consensus (Alg. 2 l.3), including robots that vanish."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components, shortest_path

from agent.core.consensus import (
    UNKNOWN_AGE,
    ConsensusState,
    FloodTable,
    merge_flood,
    metropolis_average,
    metropolis_weights,
    pi_consensus,
)
from agent.core.params import Params

KP = KI = 0.5  # the defaults of Params (consensus_kp, consensus_ki)

Graph = list[list[int]]  # adjacency lists


def path(m: int) -> Graph:
    return [[j for j in (i - 1, i + 1) if 0 <= j < m] for i in range(m)]


def ring(m: int) -> Graph:
    return [sorted({(i - 1) % m, (i + 1) % m}) for i in range(m)]


def hops(adj: Graph) -> np.ndarray:
    m = len(adj)
    a = np.zeros((m, m))
    for i, nb in enumerate(adj):
        a[i, nb] = 1.0
    return shortest_path(a, unweighted=True)


# ----------------------------------------------------------------------------------------
# flooding


def own_values(j: int, t: int) -> tuple[float, float, float]:
    """Robot j's (n_j, d_j, e_j) at step t: distinct per robot and per step."""
    return (1.0 + j + 0.001 * t, 0.5 * j + 0.01 * t, 0.1 * j + 0.0001 * t)


def flood_steps(
    adj: Graph,
    steps: int,
    max_age: int,
    tables: list[FloodTable] | None = None,
    t0: int = 0,
    alive: Sequence[bool] | None = None,
) -> list[FloodTable]:
    """Synchronous flooding: at step t robot i merges its own table with its neighbours'
    tables of step t - 1 (only robots that are alive broadcast, and only they step)."""
    m = len(adj)
    tables = tables or [FloodTable.empty(m) for _ in range(m)]
    alive = alive or [True] * m
    for t in range(t0, t0 + steps):
        tables = [
            merge_flood(
                tables[i], i, own_values(i, t), [tables[j] for j in adj[i] if alive[j]], max_age
            )
            if alive[i]
            else tables[i]
            for i in range(m)
        ]
    return tables


@pytest.mark.parametrize("k", [1, 2, 3, 5, 7, 9])
def test_flooding_on_a_path_reaches_k_hops_with_hop_ages(k):
    """After step k (k merges, step 1 first), robot 0 knows exactly the robots within k - 1
    hops (a robot's own entry enters the air at its first broadcast), each with age = hop
    distance and the values that robot had ``age`` steps ago."""
    m = 8
    tables = flood_steps(path(m), k, max_age=100)
    t0 = tables[0]
    last = k - 1  # the step the tables were computed at
    for j in range(m):
        if j <= k - 1:
            assert t0.ages[j] == j
            assert tuple(t0.values[j]) == own_values(j, last - j)
        else:
            assert t0.ages[j] == UNKNOWN_AGE
    assert t0.count() == min(k, m)
    # robot 4 (in the middle) sees both ways
    t4 = tables[4]
    for j in range(m):
        assert t4.ages[j] == (abs(j - 4) if abs(j - 4) <= k - 1 else UNKNOWN_AGE)


@settings(max_examples=30, database=None, deadline=None)
@given(st.integers(3, 10), st.integers(0, 2**32 - 1))
def test_flooding_ages_are_hop_distances_on_random_graphs(m, seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 1, size=(m, 2))
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    adj = [[j for j in range(m) if j != i and d[i, j] <= 0.45] for i in range(m)]
    h = hops(adj)
    tables = flood_steps(adj, m + 1, max_age=100)
    for i in range(m):
        for j in range(m):
            if math.isinf(h[i, j]):
                assert tables[i].ages[j] == UNKNOWN_AGE
            else:
                assert tables[i].ages[j] == int(h[i, j])


def test_n_min_e_max_d_max_of_the_table():
    m = 6
    tables = flood_steps(path(m), m + 2, max_age=100)
    last = m + 1
    for tab in tables:
        vals = [own_values(j, last - int(tab.ages[j])) for j in range(m)]
        assert tab.n_min() == min(v[0] for v in vals)
        assert tab.d_max() == max(v[1] for v in vals)
        assert tab.e_max() == max(v[2] for v in vals)
    # robot 0 after step m + 1 at hop age 0: n_0 = 1 + 0.001 (m + 1) is the smallest
    assert tables[0].n_min() == own_values(0, last)[0]
    empty = FloodTable.empty(4)
    assert empty.n_min() == math.inf and empty.e_max() == 0.0 and empty.count() == 0


def test_table_ignores_unknown_entries():
    tab = merge_flood(FloodTable.empty(3), 1, (0.5, 0.1, 0.2), [], max_age=10)
    assert tab.count() == 1
    assert (tab.n_min(), tab.d_max(), tab.e_max()) == (0.5, 0.1, 0.2)  # zeros of others unused


def test_silent_robot_ages_out_after_flood_max_age_everywhere():
    """Robot 5 (an end of the path, with an e_5 that dominates e_max) stops broadcasting; its
    entry ages one hop per step and is dropped everywhere after flood_max_age silent steps."""
    m = 6
    adj = path(m)
    max_age = Params(n=m, r=1.0).flood_max_age
    assert max_age == 10  # auto: max(8, ceil(4 sqrt(6)))
    tables = flood_steps(adj, 2 * m, max_age)
    assert all(t.count() == m for t in tables)
    dead = m - 1
    alive = [True] * m
    alive[dead] = False
    t0 = 2 * m
    e_living = max(own_values(j, 0)[2] for j in range(m - 1))
    for silent in range(1, max_age + 1):
        tables = flood_steps(adj, 1, max_age, tables, t0 + silent - 1, alive)
        living = [tables[i] for i in range(m) if alive[i]]
        if silent < max_age:
            # its former neighbour still knows it, one hop older per silent step ...
            assert tables[dead - 1].ages[dead] == silent + 1
            # ... and nobody has a younger entry
            assert all(t.ages[dead] >= silent + 1 for t in living)
        else:
            assert all(t.ages[dead] == UNKNOWN_AGE for t in living)
            assert all(t.count() == m - 1 for t in living)
            # its e no longer counts
            assert all(t.e_max() < own_values(dead, 0)[2] for t in living)
            assert all(t.e_max() >= e_living for t in living)
    # and it never comes back
    tables = flood_steps(adj, 3 * max_age, max_age, tables, t0 + max_age, alive)
    assert all(tables[i].ages[dead] == UNKNOWN_AGE for i in range(m) if alive[i])


def test_merge_is_deterministic_and_ignores_foreign_sized_tables():
    a = merge_flood(FloodTable.empty(4), 0, (1.0, 0.0, 0.0), [], 10)
    b = merge_flood(FloodTable.empty(4), 1, (2.0, 0.0, 0.0), [], 10)
    foreign = merge_flood(FloodTable.empty(7), 2, (0.0, 0.0, 9.0), [], 10)
    m1 = merge_flood(a, 0, (1.0, 0.0, 0.0), [b, foreign], 10)
    m2 = merge_flood(a, 0, (1.0, 0.0, 0.0), [b], 10)
    assert m1 == m2
    assert m1.ages.tolist() == [0, 1, UNKNOWN_AGE, UNKNOWN_AGE]


# ----------------------------------------------------------------------------------------
# PI average consensus


def metropolis(adj: Graph) -> list[list[tuple[int, float]]]:
    deg = [len(nb) for nb in adj]
    return [
        [(j, float(metropolis_weights(deg[i], deg[j]))) for j in nb] for i, nb in enumerate(adj)
    ]


def pi_step(
    own: ConsensusState, reference: float, neighbours: list[tuple[ConsensusState, float]]
) -> ConsensusState:
    """One robot's ``pi_consensus`` (its neighbours as (K,) arrays), as the controller calls it."""
    x, z = pi_consensus(
        own.x,
        own.z,
        reference,
        np.array([s.x for s, _ in neighbours]),
        np.array([s.z for s, _ in neighbours]),
        np.array([a for _, a in neighbours]),
        True,
        KP,
        KI,
    )
    return ConsensusState(float(x), float(z))


def pi_run(
    adj: Graph,
    refs: Callable[[int], np.ndarray],
    steps: int,
    states: list[ConsensusState] | None = None,
    k0: int = 0,
) -> tuple[list[ConsensusState], list[tuple[np.ndarray, np.ndarray]]]:
    """Synchronous PI consensus with Metropolis weights; history of (x after step k, u(k))."""
    m = len(adj)
    w = metropolis(adj)
    states = states or [ConsensusState() for _ in range(m)]
    history = []
    for k in range(k0, k0 + steps):
        u = refs(k)
        states = [
            pi_step(states[i], float(u[i]), [(states[j], a) for j, a in w[i]]) for i in range(m)
        ]
        history.append((np.array([s.x for s in states]), u))
    return states, history


def first_order_run(adj: Graph, refs: Callable[[int], np.ndarray], steps: int, x, k0: int = 0):
    """The counterexample: the plain first-order dynamic consensus
    x_i(k+1) = x_i(k) + sum_j a_ij (x_j(k) - x_i(k)) + u_i(k+1) - u_i(k),
    started at x(0) = u(0).  It conserves sum(x) - sum(u), which is why it converges to the
    mean, and why it cannot once robots with x_i != u_i leave."""
    w = metropolis(adj)
    x = np.array(x, dtype=float)
    for k in range(k0, k0 + steps):
        du = refs(k + 1) - refs(k)
        x = np.array(
            [x[i] + sum(a * (x[j] - x[i]) for j, a in w[i]) + du[i] for i in range(len(adj))]
        )
    return x


def pi_rate(adj: Graph) -> float:
    """Spectral radius of the PI iteration (x, z) -> (x', z') without its invariant mode
    (the sum of z, eigenvalue 1): the rate the disagreement decays at."""
    m = len(adj)
    a = np.zeros((m, m))
    for i, nb in enumerate(metropolis(adj)):
        for j, w in nb:
            a[i, j] = w
    lap = np.diag(a.sum(axis=1)) - a
    it = np.block([[-KP * lap, KI * lap], [-KI * lap, np.eye(m)]])
    ev = sorted(np.abs(np.linalg.eigvals(it)), reverse=True)
    assert ev[0] == pytest.approx(1.0, abs=1e-9)
    return float(ev[1])


def steps_for(rate: float, factor: float = 1e-10) -> int:
    return math.ceil(math.log(factor) / math.log(rate))


REFS = np.array([0.1, 0.7, 0.3, 0.9, 0.2, 0.5, 0.8, 0.05])


@pytest.mark.parametrize(
    ("name", "adj"), [("path5", path(5)), ("ring6", ring(6)), ("ring8", ring(8))]
)
def test_pi_consensus_converges_to_the_mean(name, adj):
    m = len(adj)
    u = REFS[:m]
    n_steps = steps_for(pi_rate(adj))
    assert n_steps < 20000, name
    _, hist = pi_run(adj, lambda k: u, n_steps)
    x, _ = hist[-1]
    np.testing.assert_allclose(x, np.full(m, u.mean()), atol=1e-8)
    # not there from the start: the test would see a broken update
    assert np.max(np.abs(hist[0][0] - u.mean())) > 0.1


def test_pi_consensus_preserves_the_mean_at_every_step():
    """With symmetric weights, sum_i x_i(k+1) = sum_i u_i(k) exactly (up to round-off)."""
    adj = ring(7)
    rng = np.random.default_rng(0)
    refs = rng.uniform(-1, 1, size=(50, 7))
    _, hist = pi_run(adj, lambda k: refs[k], 50)
    for x, u in hist:
        assert x.sum() == pytest.approx(u.sum(), abs=1e-12)


@st.composite
def geometric_graphs(draw):
    m = draw(st.integers(3, 8))
    radius = draw(st.floats(0.5, 1.2))
    pts = np.array(
        draw(st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=m, max_size=m))
    )
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    adj = [[j for j in range(m) if j != i and d[i, j] <= radius] for i in range(m)]
    a = (d <= radius).astype(float)
    assume(connected_components(a, directed=False)[0] == 1)
    refs = np.array(draw(st.lists(st.floats(-1, 1), min_size=m, max_size=m)))
    return adj, refs


@settings(
    max_examples=25,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)
@given(geometric_graphs())
def test_pi_consensus_converges_on_random_geometric_graphs(case):
    adj, u = case
    rate = pi_rate(adj)
    assume(rate < 0.997)  # keeps the run short (a few thousand steps at most)
    _, hist = pi_run(adj, lambda k: u, steps_for(rate))
    np.testing.assert_allclose(hist[-1][0], np.full(len(u), u.mean()), atol=1e-7)


# The removal case: a ring of 8 with chords i ~ i + 2; robots 1 and 3 vanish; the other six
# stay connected.
RING8C = [sorted({(i - 1) % 8, (i + 1) % 8, (i - 2) % 8, (i + 2) % 8}) for i in range(8)]
REMOVED = (1, 3)
KEPT = [i for i in range(8) if i not in REMOVED]


def without(adj: Graph, removed: Sequence[int]) -> Graph:
    index = {old: new for new, old in enumerate(i for i in range(len(adj)) if i not in removed)}
    return [[index[j] for j in adj[i] if j in index] for i in range(len(adj)) if i in index]


def test_pi_consensus_has_no_bias_after_removal_but_first_order_rule_does():
    u = REFS[:8]
    before = steps_for(pi_rate(RING8C))
    states, hist = pi_run(RING8C, lambda k: u, before)
    np.testing.assert_allclose(hist[-1][0], np.full(8, u.mean()), atol=1e-8)
    # the vanishing robots leave with nonzero x and z, x far from their own references
    for r in REMOVED:
        assert abs(states[r].x - u[r]) > 0.1
        assert abs(states[r].z) > 0.01
    rest = without(RING8C, REMOVED)
    assert (
        connected_components(
            np.array([[1.0 if j in nb else 0.0 for j in range(6)] for nb in rest]), directed=False
        )[0]
        == 1
    )
    u_rest = u[KEPT]
    after = steps_for(pi_rate(rest))
    _, hist2 = pi_run(rest, lambda k: u_rest, after, [states[i] for i in KEPT], before)
    np.testing.assert_allclose(hist2[-1][0], np.full(6, u_rest.mean()), atol=1e-8)

    # the counterexample, same graph, same removal
    def const(k):
        return u

    x = first_order_run(RING8C, const, 400, u.copy())
    np.testing.assert_allclose(x, np.full(8, u.mean()), atol=1e-10)  # fine before removal
    lost = sum(x[r] - u[r] for r in REMOVED)  # what the invariant loses with them
    x_rest = first_order_run(rest, lambda k: u_rest, 400, x[KEPT])
    biased = u_rest.mean() - lost / 6
    np.testing.assert_allclose(x_rest, np.full(6, biased), atol=1e-10)
    assert abs(biased - u_rest.mean()) > 0.05  # a bias that never goes away


def test_pi_consensus_recovers_from_arbitrary_states():
    """Robust to initialisation: whatever x and z are, constant references give the mean."""
    adj = ring(6)
    rng = np.random.default_rng(5)
    init = [ConsensusState(float(a), float(b)) for a, b in rng.uniform(-10, 10, size=(6, 2))]
    u = REFS[:6]
    _, hist = pi_run(adj, lambda k: u, steps_for(pi_rate(adj), 1e-12), init)
    np.testing.assert_allclose(hist[-1][0], np.full(6, u.mean()), atol=1e-8)


def tracking_error(omega: float) -> float:
    adj = ring(6)
    base = REFS[:6]
    phase = np.arange(6, dtype=float)

    def refs(k: int) -> np.ndarray:
        return base + 0.3 * np.sin(omega * k + phase)

    _, hist = pi_run(adj, refs, 6000)
    return max(float(np.max(np.abs(x - u.mean()))) for x, u in hist[3000:])


def test_pi_consensus_tracks_slowly_varying_references():
    """References base_i + 0.3 sin(omega k + i): after the transient every x_i stays near the
    current mean of the references, and closer the slower they vary."""
    slow, slower = tracking_error(2 * math.pi / 2000), tracking_error(2 * math.pi / 8000)
    spread = float(np.ptp(REFS[:6])) + 0.6
    assert slower < 0.02 * spread
    assert slower < 0.5 * slow


def test_metropolis_average_is_exact_and_preserves_the_sum_on_a_symmetric_pair():
    w = metropolis_weights(1, np.array([1]))  # two robots hearing only each other: a_ij = 1/2
    a, b = 0.2, 1.0
    a2 = metropolis_average(a, np.array([b]), w, True)
    b2 = metropolis_average(b, np.array([a]), w, True)
    assert a2 == pytest.approx(0.6, abs=1e-15) and b2 == pytest.approx(0.6, abs=1e-15)
    assert a2 + b2 == pytest.approx(a + b, abs=1e-15)
    assert metropolis_average(0.7, np.zeros(0), np.zeros(0), True) == 0.7
