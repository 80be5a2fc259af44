"""The ground station's pause for a partition (groundstation.launch.silence): which robots
are silent, and the two changes that pause and resume the region, with exact times."""

from __future__ import annotations

from groundstation.launch.silence import Change, SilenceWatch


def test_a_robot_is_silent_once_its_telemetry_is_max_age_less_half_periods_late() -> None:
    watch = SilenceWatch(period_s=0.25, max_age=2)  # late after 1.5 periods: 0.375 s
    assert watch.late_s == 0.375
    assert watch.update(10.0, {0: 9.75, 1: 9.625}) is None and watch.silent == ()
    assert watch.update(10.0, {0: 9.75, 1: 9.5}) is Change.PAUSE and watch.silent == (1,)


def test_pause_once_resume_once_whoever_is_among_the_silent_meanwhile() -> None:
    watch = SilenceWatch(period_s=0.25, max_age=2)
    heard = {0: 0.0, 1: 0.0, 2: 0.0}
    assert watch.update(0.25, heard) is None
    assert watch.update(0.5, {**heard, 0: 0.5}) is Change.PAUSE  # 1 and 2 silent
    assert watch.silent == (1, 2)
    assert watch.update(0.75, {0: 0.75, 1: 0.75, 2: 0.0}) is None  # 1 back, 2 still silent
    assert watch.silent == (2,)
    assert watch.update(1.0, {0: 1.0, 1: 1.0, 2: 1.0}) is Change.RESUME
    assert watch.update(1.25, {0: 1.25, 1: 1.25, 2: 1.25}) is None and watch.silent == ()


def test_a_robot_taken_out_of_the_live_set_ends_the_silence() -> None:
    """A robot lost for good (the caller leaves it out of ``heard_s``) is no longer waited
    for: the region resumes without it."""
    watch = SilenceWatch(period_s=0.1, max_age=3)
    assert watch.update(5.0, {0: 5.0, 1: 4.0}) is Change.PAUSE
    assert watch.update(5.1, {0: 5.1}) is Change.RESUME
