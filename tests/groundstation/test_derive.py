"""groundstation.record.derive: the feeding of the Monitor from samples, on the caller's clock."""

from __future__ import annotations

from harness import fake_telemetry, small_mission

from agent.codec.mission import encode_mission, with_plan
from agent.codec.truth import encode_truth
from agent.core.plan import Plan, append
from agent.core.region import Pose
from agent.core.units import to_ned_m
from agent.net import topics
from groundstation.record.derive import Derivation

SWARM = "d"


def _feed_step(d: Derivation, positions: list[tuple[float, float]], t: float) -> None:
    truth = [(i, *to_ned_m(p, 100.0)) for i, p in enumerate(positions)]
    d.on_sample("/truth", encode_truth(0, truth), t)
    for i, p in enumerate(positions):
        d.on_sample(f"/agent/{i}/telemetry", fake_telemetry(i, 0, p, 0.5), t)


def test_realtime_rows_count_robots_whose_liveliness_came_before_the_mission() -> None:
    """Agents declare their liveliness as they start, which may be before the mission is
    seen: realtime rows need them alive."""
    d = Derivation()
    positions = [(-0.2, 0.0), (0.2, 0.05)]
    for i in range(2):
        d.on_alive(topics.alive(SWARM, "agent", i), True, 10.0)
    d.on_sample("/mission", encode_mission(small_mission(SWARM, 2, realtime=True)), 10.5)
    _feed_step(d, positions, 11.0)
    (row,) = d.poll(11.0)
    assert row.live == (0, 1)
    assert d.poll(11.05) == []  # the next row is due T = 0.1 s later
    assert [r.live for r in d.poll(11.1)] == [(0, 1)]


def test_a_liveliness_end_counts_after_the_grace_and_acks_after_their_step() -> None:
    d = Derivation(dead_grace_s=1.0)
    d.on_sample("/mission", encode_mission(small_mission(SWARM, 3, realtime=True)), 0.0)
    for i in range(3):
        d.on_alive(topics.alive(SWARM, "agent", i), True, 0.0)
    _feed_step(d, [(-0.2, 0.0), (0.2, 0.05), (0.0, 0.2)], 1.0)
    assert [r.live for r in d.poll(1.0)] == [(0, 1, 2)]
    d.on_alive(topics.alive(SWARM, "agent", 2), False, 1.05)
    assert [r.live for r in d.poll(1.5)] == [(0, 1, 2)]  # within the grace: still in
    assert [r.live for r in d.poll(2.1)] == [(0, 1)]
    d.on_sample("/ground/ack", b'{"step": 2, "removed": [1]}', 2.2)
    assert d.removed == [1] and d.removed_at == 2
    assert [r.live for r in d.poll(2.3)] == [(0,)]  # row 3: after step 2


def test_later_waypoint_revisions_reach_the_monitor_the_first_mission_starts() -> None:
    d = Derivation()
    first = small_mission(SWARM, 2)
    d.on_sample("/mission", encode_mission(first), 0.0)
    last = first.mission.trajectory.waypoints[-1]
    longer = append(Plan(0, first.mission.trajectory), Pose((5.0, 0.0), 0.0, last.shape))
    revised = with_plan(first, 1, longer.trajectory)
    d.on_sample("/agent/1/mission", encode_mission(revised), 1.0)  # teleoperated: one robot
    assert d.monitor is not None and d.monitor.spec.revision == 1
    assert len(d.monitor.config.trajectory.waypoints) == len(longer.trajectory.waypoints)
    assert d.monitor.config.trajectory.waypoints[-1].center == (5.0, 0.0)
    d.on_sample("/mission", encode_mission(first), 2.0)  # an older revision changes nothing
    assert d.monitor.spec.revision == 1
    d.on_sample("/agent/0/mission", b"{not json", 3.0)
    assert d.malformed == {"/agent/0/mission": 1} and d.monitor.spec.revision == 1
