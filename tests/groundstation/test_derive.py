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
from netsim.sim.evaluation import METRIC_COLUMNS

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



def test_the_report_replays_the_rows_the_recorder_took_live(tmp_path) -> None:
    """``swarm gs report`` replays a realtime recording on the receive times of the samples,
    as the recorder took its rows live; what the recorder wrote itself is no sample.  Its
    ``/recorder/stats``, stamped with the wall clock at each flush, once moved the replay's
    clock ahead of the samples, so rows fell elsewhere (seen on a loaded machine, where a
    flush comes while older samples wait in the queue)."""
    import json

    from mcap.reader import make_reader

    from groundstation.record.recorder import FLUSH_S, Recorder
    from groundstation.record.report import read_recording, replay

    positions = [(-0.2, 0.0), (0.2, 0.05)]
    path = tmp_path / "rt.mcap"
    ns = lambda t: round(t * 1e9)  # noqa: E731
    with path.open("wb") as f:
        rec = Recorder(f, SWARM)
        for i in range(2):
            rec.on_alive(ns(10.0), topics.alive(SWARM, "agent", i), False)
        rec.on_sample(ns(10.5), topics.mission(SWARM), encode_mission(
            small_mission(SWARM, 2, realtime=True)))  # fmt: skip
        for k in range(12):
            t = 11.0 + 0.1 * k
            truth = [(i, *to_ned_m(p, 100.0)) for i, p in enumerate(positions)]
            rec.on_sample(ns(t), topics.truth(SWARM), encode_truth(k, truth))
            rec.poll_derived()
            rec.maybe_flush(rec.last_flush + FLUSH_S)  # a flush between truth and telemetry
            for i, p in enumerate(positions):
                moved = (p[0] + 0.01 * k * (i + 1), p[1])
                rec.on_sample(ns(t + 0.01), topics.telemetry(SWARM, i),
                              fake_telemetry(i, k, moved, 0.5))  # fmt: skip
                rec.poll_derived()
        rec.finish()
    with path.open("rb") as f:
        live = [json.loads(m.data) for _s, _c, m in
                make_reader(f).iter_messages(topics=["/derived/metrics"])]  # fmt: skip
    got = replay(read_recording(path)).result.metrics
    assert len(live) >= 10
    assert got == {c: [row[c] for row in live] for c in METRIC_COLUMNS}
