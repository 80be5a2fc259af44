"""Tests of agent.core.speed (Def. 4 eq. 1, eqs. 5 and 6) and agent.core.params (the paper's
values)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.core.params import Params, auto_flood_max_age, default_radius
from agent.core.speed import drag_force, next_velocity, overspeed

R1 = Params(n=25, r=1.0)  # r = 1: thresholds read directly; n = 25: T_d = 1


# ----------------------------------------------------------------------------------------
# overspeed (Def. 4, eq. 1) at the table's values: n 0.2 r warning / 0.1 r alarm,
# e 0.1 r warning / 0.2 r alarm


@pytest.mark.parametrize("r", [1.0, 0.236, 0.05])
def test_crowding_term_at_table_values(r):
    p = Params(n=50, r=r)
    e_ok = 0.0
    assert overspeed(0.2 * r, e_ok, p) == 0.0  # at the warning value
    assert overspeed(0.5 * r, e_ok, p) == 0.0  # above it
    assert overspeed(math.inf, e_ok, p) == 0.0  # nobody near
    assert overspeed(0.1 * r, e_ok, p) == pytest.approx(1.0, abs=1e-12)  # the alarm value
    assert overspeed(0.0, e_ok, p) == 1.0  # below it: saturated
    assert overspeed(0.15 * r, e_ok, p) == pytest.approx(0.5, abs=1e-12)  # linear between
    assert overspeed(0.175 * r, e_ok, p) == pytest.approx(0.25, abs=1e-12)


@pytest.mark.parametrize("r", [1.0, 0.236, 0.05])
def test_lagging_term_at_table_values(r):
    p = Params(n=50, r=r)
    n_ok = r
    assert overspeed(n_ok, 0.0, p) == 0.0
    assert overspeed(n_ok, 0.1 * r, p) == 0.0  # at the warning value
    assert overspeed(n_ok, 0.2 * r, p) == pytest.approx(1.0, abs=1e-12)  # the alarm value
    assert overspeed(n_ok, 5.0 * r, p) == 1.0  # beyond: saturated
    assert overspeed(n_ok, 0.15 * r, p) == pytest.approx(0.5, abs=1e-12)
    assert overspeed(n_ok, 0.125 * r, p) == pytest.approx(0.25, abs=1e-12)


def test_overspeed_is_a_saturated_sum():
    p = R1
    # 0.25 + 0.5
    assert overspeed(0.175, 0.15, p) == pytest.approx(0.75, abs=1e-12)
    # 0.5 + 0.75 -> 1
    assert overspeed(0.15, 0.175, p) == 1.0
    # both alarming -> still 1
    assert overspeed(0.0, 1.0, p) == 1.0


@settings(max_examples=200, database=None, deadline=None)
@given(st.floats(0.0, 2.0), st.floats(0.0, 2.0), st.floats(0.0, 2.0), st.floats(0.0, 2.0))
def test_overspeed_in_unit_interval_and_monotone(n1, n2, e1, e2):
    p = R1
    o = overspeed(n1, e1, p)
    assert 0.0 <= o <= 1.0
    # less room to neighbours or more effort to stay in: never less overspeed
    assert overspeed(min(n1, n2), max(e1, e2), p) >= o


def test_custom_thresholds():
    p = Params(n=10, r=2.0, n_warning=0.4, n_alarm=0.2, e_warning=0.3, e_alarm=0.5)
    assert overspeed(0.6, 0.0, p) == pytest.approx(0.5, abs=1e-12)  # (0.8 - 0.6) / 0.4
    assert overspeed(2.0, 0.8, p) == pytest.approx(0.5, abs=1e-12)  # (0.8 - 0.6) / 0.4


# ----------------------------------------------------------------------------------------
# drag force (eq. 5): F_D = sat(0 <= Kp (o_k + Td (o_k - o_{k-1})) <= 1)


def test_drag_force_proportional_and_derivative_terms():
    p = R1  # Kp = 0.3, Td = 1
    assert p.kp == pytest.approx(0.3) and p.td == 1.0
    assert drag_force(0.5, 0.5, p) == pytest.approx(0.15, abs=1e-15)  # no change: P only
    assert drag_force(0.5, 0.25, p) == pytest.approx(0.3 * (0.5 + 0.25), abs=1e-15)
    assert drag_force(0.5, 0.75, p) == pytest.approx(0.3 * (0.5 - 0.25), abs=1e-15)
    p4 = Params(n=100, r=1.0)  # Td = sqrt(100) / 5 = 2
    assert drag_force(0.25, 0.0, p4) == pytest.approx(0.3 * (0.25 + 2 * 0.25), abs=1e-15)


def test_drag_force_saturates_at_zero_and_one():
    p = R1
    assert drag_force(0.0, 0.0, p) == 0.0
    assert drag_force(0.0, 1.0, p) == 0.0  # falling overspeed: negative -> 0
    assert drag_force(0.2, 0.9, p) == 0.0  # 0.3 (0.2 - 0.7) < 0
    p400 = Params(n=400, r=1.0)  # Td = 4: 0.3 (1 + 4) = 1.5 -> 1
    assert drag_force(1.0, 0.0, p400) == 1.0
    strong = Params(n=25, r=1.0, kp=2.0)
    assert drag_force(0.6, 0.6, strong) == 1.0  # 1.2 -> 1
    assert drag_force(0.5, 0.5, strong) == pytest.approx(1.0)  # exactly at the bound


# ----------------------------------------------------------------------------------------
# velocity (eq. 6): v_k = sat(0 <= v_{k-1} + (F_L - F_D) / (delta n) <= v_lim)


def test_next_velocity_increment():
    p = Params(n=10, r=1.0)  # F_L = 0.25, delta = 1
    assert next_velocity(0.1, 0.05, 1.0, p) == pytest.approx(0.1 + 0.2 / 10, abs=1e-15)
    assert next_velocity(0.1, 0.0, 1.0, p) == pytest.approx(0.1 + 0.025, abs=1e-15)
    # braking: F_L - F_D < 0
    assert next_velocity(0.5, 1.0, 1.0, p) == pytest.approx(0.5 - 0.075, abs=1e-15)
    heavy = Params(n=10, r=1.0, density=2.0)
    assert next_velocity(0.1, 0.05, 1.0, heavy) == pytest.approx(0.1 + 0.2 / 20, abs=1e-15)
    light = Params(n=10, r=1.0, lead_force=0.5)
    assert next_velocity(0.0, 0.1, 1.0, light) == pytest.approx(0.4 / 10, abs=1e-15)


def test_next_velocity_saturates_at_zero_and_v_lim():
    p = Params(n=10, r=1.0)
    assert next_velocity(0.01, 1.0, 1.0, p) == 0.0  # 0.01 - 0.075
    assert next_velocity(0.5, 0.0, 0.51, p) == 0.51  # 0.525 -> v_lim
    assert next_velocity(0.9, 1.0, 0.2, p) == 0.2  # above v_lim after a change of leg
    assert next_velocity(0.0, 0.0, 0.0, p) == 0.0  # at the end: v_lim = 0


@settings(max_examples=200, database=None, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.integers(1, 300))
def test_next_velocity_within_bounds_and_step_limited(v_prev, drag, v_lim, n):
    p = Params(n=n, r=1.0)
    v = next_velocity(v_prev, drag, v_lim, p)
    assert 0.0 <= v <= v_lim
    # one step changes v by at most max |F_L - F_D| / (delta n) (when v_prev is admissible)
    if v_prev <= v_lim:
        assert abs(v - v_prev) <= max(p.lead_force, 1.0 - p.lead_force) / n + 1e-15


# ----------------------------------------------------------------------------------------
# Params: the paper's values


def test_params_defaults_are_the_papers():
    p = Params.for_swarm(50)
    assert p.r == pytest.approx(3.0 * math.sqrt(1.0 / (50 * math.pi)), rel=1e-15)
    assert p.r == pytest.approx(0.2394, abs=1e-4)  # "r = 0.24 for n = 50"
    assert p.eta == 0.4
    assert p.lead_force == 0.25
    assert p.density == 1.0
    assert p.kp == pytest.approx(1.2 * 0.25, rel=1e-15)
    assert p.td == pytest.approx(math.sqrt(50) / 5.0, rel=1e-15)
    assert (p.n_warning, p.n_alarm, p.e_warning, p.e_alarm) == (0.2, 0.1, 0.1, 0.2)
    assert p.flood_max_age == auto_flood_max_age(50)
    assert Params.for_swarm(150).r == pytest.approx(0.138, abs=1e-3)  # "(0.14) for n = 150"


def test_for_swarm_radius_uses_area():
    p = Params.for_swarm(20, area=0.975)
    assert p.r == pytest.approx(3.0 * math.sqrt(0.975 / (20 * math.pi)), rel=1e-15)
    assert default_radius(20, 0.975) == p.r
    assert Params.for_swarm(20, r=0.5).r == 0.5


def test_for_swarm_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown parameter"):
        Params.for_swarm(10, lead_forse=0.3)
    with pytest.raises(ValueError, match="bogus"):
        Params.for_swarm(10, eta=0.3, bogus=1.0)


def test_lead_force_override_updates_kp():
    p = Params.for_swarm(10, lead_force=0.5)
    assert p.lead_force == 0.5
    assert p.kp == pytest.approx(0.6, rel=1e-15)
    # an explicit kp wins
    q = Params.for_swarm(10, lead_force=0.5, kp=0.1)
    assert q.kp == 0.1
    # an explicit td is kept
    assert Params.for_swarm(16, td=3.0).td == 3.0
    assert Params.for_swarm(16).td == pytest.approx(0.8, rel=1e-15)


@pytest.mark.parametrize(
    "bad",
    [
        {"n": 0, "r": 1.0},
        {"n": 5, "r": 0.0},
        {"n": 5, "r": math.nan},
        {"n": 5, "r": 1.0, "eta": 0.0},
        {"n": 5, "r": 1.0, "eta": 1.5},
        {"n": 5, "r": 1.0, "n_alarm": 0.3},
        {"n": 5, "r": 1.0, "e_alarm": 0.05},
        {"n": 5, "r": 1.0, "lead_force": -0.1},
        {"n": 5, "r": 1.0, "cell_margin": 0.5},
    ],
)
def test_params_validation(bad):
    with pytest.raises(ValueError):
        Params(**bad)
