"""Sec. IV: overspeed (Def. 4, eq. 1), PD drag force (eq. 5), virtual-mass velocity (eq. 6)."""

from __future__ import annotations

from agent.core.params import Params


def _sat01(x: float) -> float:
    return 0.0 if x <= 0.0 else (1.0 if x >= 1.0 else x)


def overspeed(n_min: float, e_max: float, p: Params) -> float:
    """eq. (1): overspeed o in [0, 1], the saturated sum of a crowding and a lagging term.

    o = sat(sat((n_warn - n_min)/(n_warn - n_alarm)) + sat((e_max - e_warn)/(e_alarm - e_warn)))

    ``n_min`` and ``e_max`` in normalised length units; the thresholds are fractions of r.
    """
    n_warn, n_alarm = p.n_warning * p.r, p.n_alarm * p.r
    e_warn, e_alarm = p.e_warning * p.r, p.e_alarm * p.r
    crowding = _sat01((n_warn - n_min) / (n_warn - n_alarm))
    lagging = _sat01((e_max - e_warn) / (e_alarm - e_warn))
    return _sat01(crowding + lagging)


def drag_force(o: float, o_prev: float, p: Params) -> float:
    """eq. (5): F_D,k = sat(0 <= K_p (o_k + T_d (o_k - o_{k-1})) <= 1)."""
    return _sat01(p.kp * (o + p.td * (o - o_prev)))


def next_velocity(v_prev: float, drag: float, v_lim: float, p: Params) -> float:
    """eq. (6): v_k = sat(0 <= v_{k-1} + (F_L - F_D,k) / (delta n) <= v_lim)."""
    v = v_prev + (p.lead_force - drag) / (p.density * p.n)
    return 0.0 if v <= 0.0 else (v_lim if v >= v_lim else v)
