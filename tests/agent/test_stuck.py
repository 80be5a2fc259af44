"""agent.core.stuck: a vehicle asked to move that does not is stuck after exactly stuck_s of
its own clock; one that follows, holds or is not asked never is."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent.core.stuck import StuckWatch


def test_a_frozen_vehicle_is_stuck_after_stuck_s_of_its_clock() -> None:
    watch = StuckWatch(stuck_s=5.0, tolerance=1.0)
    frozen = (10.0, 20.0)
    results = [watch.observe(frozen, (10.0 + 3.0 * k, 20.0), float(k)) for k in range(1, 8)]
    # asked to move from t = 1 s on: stuck once 5 s of vehicle time went by without a move
    assert results == [None, None, None, None, None, 5.0, 6.0]
    assert watch.asked == 21.0


def test_a_vehicle_on_its_setpoints_is_never_stuck() -> None:
    watch = StuckWatch(stuck_s=2.0, tolerance=0.5)
    setpoint = None
    for k in range(50):  # lockstep: each step the vehicle sits on the last setpoint
        position = setpoint or (0.0, 0.0)
        assert watch.observe(position, setpoint, float(k)) is None
        setpoint = (position[0] + 2.0, position[1])


def test_a_slow_vehicle_that_keeps_moving_is_not_stuck() -> None:
    watch = StuckWatch(stuck_s=2.0, tolerance=0.5)
    far = (1000.0, 0.0)
    for k in range(100):  # 0.3 m per 0.1 s toward a setpoint far away: moving
        assert watch.observe((0.3 * k, 0.0), far, 0.1 * k) is None


def test_holding_or_a_clock_that_goes_back_restarts_the_wait() -> None:
    watch = StuckWatch(stuck_s=3.0, tolerance=1.0)
    p = (0.0, 0.0)
    assert watch.observe(p, (5.0, 0.0), 0.0) is None
    assert watch.observe(p, (5.0, 0.0), 2.5) is None
    assert watch.observe(p, p, 2.9) is None  # hold: asked to stay where it is
    assert watch.observe(p, (5.0, 0.0), 5.0) is None  # 2.1 s since the hold
    assert watch.observe(p, (5.0, 0.0), 1.0) is None  # rebooted vehicle: its clock restarted
    assert watch.observe(p, (5.0, 0.0), 4.0) == 3.0


@given(
    st.lists(
        st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=1, max_size=60
    )
)
def test_never_stuck_sooner_than_stuck_s(path: list[tuple[float, float]]) -> None:
    """Whatever the positions and setpoints, a verdict needs stuck_s of vehicle time."""
    watch = StuckWatch(stuck_s=4.0, tolerance=1.0)
    for k, setpoint in enumerate(path):
        got = watch.observe((0.0, 0.0), setpoint, float(k))
        assert got is None or (got >= 4.0 and k >= 4)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf"), float("nan")])
def test_bad_limits_are_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="must be positive"):
        StuckWatch(stuck_s=bad, tolerance=1.0)
    with pytest.raises(ValueError, match="must be positive"):
        StuckWatch(stuck_s=1.0, tolerance=bad)
