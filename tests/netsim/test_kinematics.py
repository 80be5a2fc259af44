"""Exact answers of netsim.vehicle.kinematics.kinematic_step (the limits as properties are in
tests/netsim/test_vehicles.py).  dt = 0.5 s and a_max = 2 m/s^2 make a_max*dt = 1 m/s, so every
number below is exact in binary floating point."""

from __future__ import annotations

import numpy as np

from netsim.vehicle.kinematics import kinematic_step

DT_S, V_MAX, A_MAX = 0.5, 4.0, 2.0


def step(
    position: list[list[float]], velocity: list[list[float]], target: list[list[float]]
) -> tuple[np.ndarray, np.ndarray]:
    return kinematic_step(
        np.array(position), np.array(velocity), np.array(target), DT_S, V_MAX, A_MAX
    )


def test_each_row_is_its_own_vehicle_accelerating_cruising_braking_or_landing_on_target() -> None:
    position, velocity = step(
        [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
        [[10.0, 0.0, 0.0], [100.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.25, 0.0, 0.0]],
    )
    # from rest, far: desired speed v_max = 4, the velocity gains a_max*dt = 1
    # cruising at v_max, far: nothing changes
    # 2 m ahead at 4 m/s: desired sqrt(2*a_max*d) = 2.83 < 4, so it brakes by the whole 1
    # 0.25 m ahead at 1 m/s: desired d/dt = 0.5 (not past the target), within a_max*dt: on it
    assert velocity.tolist() == [[1.0, 0, 0], [4.0, 0, 0], [3.0, 0, 0], [0.5, 0, 0]]
    assert position.tolist() == [[0.5, 0, 0], [2.0, 0, 0], [1.5, 0, 0], [0.25, 0, 0]]


def test_at_rest_on_the_target_it_stays_without_nan() -> None:
    position, velocity = step([[1.0, -2.0, 3.0]], [[0.0, 0.0, 0.0]], [[1.0, -2.0, 3.0]])
    assert position.tolist() == [[1.0, -2.0, 3.0]] and velocity.tolist() == [[0.0, 0.0, 0.0]]


def test_the_velocity_turns_toward_the_target_by_at_most_a_max_dt() -> None:
    # moving east at 4 m/s, the target far north: desired (4, 0, 0) north, dv = (4, -4, 0),
    # clipped to length 1 along it: (1, -1, 0) / sqrt(2)
    position, velocity = step([[0.0, 0.0, 0.0]], [[0.0, 4.0, 0.0]], [[100.0, 0.0, 0.0]])
    h = 1.0 / np.sqrt(2.0)
    np.testing.assert_allclose(velocity, [[h, 4.0 - h, 0.0]], rtol=1e-15)
    np.testing.assert_allclose(position, [[h * DT_S, (4.0 - h) * DT_S, 0.0]], rtol=1e-15)
