"""Realtime vehicle motion: speed- and acceleration-limited steps toward a target."""

from __future__ import annotations

import numpy as np

__all__ = ["kinematic_step"]


def kinematic_step(
    position: np.ndarray,
    velocity: np.ndarray,
    target: np.ndarray,
    dt_s: float,
    max_speed_mps: float,
    max_accel_mps2: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One explicit step of speed- and acceleration-limited motion toward ``target``.

    Arrays are (N, 3) [m, m/s].  The desired velocity points at the target with speed
    ``min(v_max, sqrt(2 a_max d), d / dt)`` (cruise, brake in time, do not jump past it); the
    velocity moves toward it by at most ``a_max dt``.  The new velocity lies between the old one
    and the desired one, so ``|v| <= v_max`` and ``|dv| <= a_max dt`` hold exactly, every step.
    Returns (new position, new velocity).
    """
    error = target - position
    dist = np.linalg.norm(error, axis=1, keepdims=True)
    speed = np.minimum(np.minimum(max_speed_mps, np.sqrt(2.0 * max_accel_mps2 * dist)), dist / dt_s)
    with np.errstate(invalid="ignore", divide="ignore"):
        desired = np.where(dist > 0.0, error / dist * speed, 0.0)
    dv = desired - velocity
    dv_norm = np.linalg.norm(dv, axis=1, keepdims=True)
    max_dv = max_accel_mps2 * dt_s
    with np.errstate(invalid="ignore", divide="ignore"):
        dv = np.where(dv_norm > max_dv, dv / dv_norm * max_dv, dv)
    new_velocity = velocity + dv
    return position + new_velocity * dt_s, new_velocity
