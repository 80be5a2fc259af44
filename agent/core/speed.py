"""Sec. IV: overspeed (Def. 4, eq. 1), speed limit (eq. 4), PD drag force (eq. 5),
virtual-mass velocity (eq. 6).

Written once for one robot and for a swarm (``agent.core.rows``): every function takes floats
(a robot's own step, ``agent.core.controller.step``) or arrays with one row per robot
(``netsim.sim.batch``), and does the same float operations in the same order either way.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

from agent.core.params import Params
from agent.core.rows import select

#: a float (one robot) or a float array (one row per robot)
Value = TypeVar("Value", float, np.ndarray)


def sat01(x: Value) -> Value:
    """0 if x <= 0, 1 if x >= 1, else x (NaN stays NaN)."""
    return select(x <= 0.0, 0.0, select(x >= 1.0, 1.0, x))


def overspeed(n_min: Value, e_max: Value, p: Params) -> Value:
    """eq. (1): overspeed o in [0, 1], the saturated sum of a crowding and a lagging term.

    o = sat(sat((n_warn - n_min)/(n_warn - n_alarm)) + sat((e_max - e_warn)/(e_alarm - e_warn)))

    ``n_min`` and ``e_max`` in normalised length units; the thresholds are fractions of r.
    """
    n_warn, n_alarm = p.n_warning * p.r, p.n_alarm * p.r
    e_warn, e_alarm = p.e_warning * p.r, p.e_alarm * p.r
    crowding = sat01((n_warn - n_min) / (n_warn - n_alarm))
    lagging = sat01((e_max - e_warn) / (e_alarm - e_warn))
    return sat01(crowding + lagging)


def limit_velocity(
    leg_length: Value, eta: float, r: float, hold: bool | np.ndarray = False
) -> Value:
    """eq. (4): v_lim = min(1, eta r / ||Q_{w+1} - Q_w||) from the current leg's length; 0 past
    the last waypoint (length 0) and while the operator holds the region (``hold``, a bool
    or one per row)."""
    ended = leg_length <= 0.0
    v = eta * r / select(ended, 1.0, leg_length)  # the rows divided by 1.0 are not picked
    return select(hold, 0.0, select(ended, 0.0, select(v < 1.0, v, 1.0)))


def drag_force(o: Value, o_prev: Value, p: Params) -> Value:
    """eq. (5): F_D,k = sat(0 <= K_p (o_k + T_d (o_k - o_{k-1})) <= 1)."""
    return sat01(p.kp * (o + p.td * (o - o_prev)))


def next_velocity(v_prev: Value, drag: Value, v_lim: Value, p: Params) -> Value:
    """eq. (6): v_k = sat(0 <= v_{k-1} + (F_L - F_D,k) / (delta n) <= v_lim)."""
    v = v_prev + (p.lead_force - drag) / (p.density * p.n)
    return select(v <= 0.0, 0.0, select(v >= v_lim, v_lim, v))


def clamp_velocity(v: Value, v_lim: Value) -> Value:
    """eq. (6)'s saturation once more, after the consensus: ``min(max(v, 0.0), v_lim)`` with
    Python's ties (``max`` keeps its first argument unless the second is larger)."""
    v = select(v < 0.0, 0.0, v)
    return select(v_lim < v, v_lim, v)
