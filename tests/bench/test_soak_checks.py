"""bench/soak.py's check on a recording's silences: a stretch with no received sample is
accounted for only by the drops the recorder counted across it (its ``/recorder/stats``), read
from a file the real recorder wrote."""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))  # soak.py imports bench_realtime beside it

import soak  # noqa: E402

from groundstation.record.recorder import FLUSH_S, Recorder  # noqa: E402
from groundstation.record.report import read_recording  # noqa: E402


def test_a_silence_is_accounted_for_by_the_drops_counted_across_it() -> None:
    times = [0.0, 0.1, 0.2, 10.2, 10.3, 20.3]
    # stats (log time, dropped): nothing dropped before 10 s, 40 turned away in the first
    # stretch, none more in the second
    stats = [(0.15, 0), (5.0, 25), (10.25, 40), (15.0, 40), (20.4, 40)]
    got = soak.silences(times, stats, 2.0)
    assert got == [soak.Silence(0.2, 10.0, 40), soak.Silence(10.3, 10.0, 0)]
    name, ok, text = soak.silence_row("run.mcap", got, stats, len(times))
    assert (name, ok) == ("silences run.mcap", False)
    assert "1 not accounted for" in text and "40 samples" in text
    assert soak.silence_row("run.mcap", got[:1], stats, len(times))[1]


def test_silences_at_the_edges_of_the_stats() -> None:
    # no stats before the stretch (counted from 0), none after it (the last one)
    assert soak.silences([0.0, 9.0], [(4.0, 7)], 2.0) == [soak.Silence(0.0, 9.0, 7)]
    assert soak.silences([0.0, 9.0], [], 2.0) == [soak.Silence(0.0, 9.0, 0)]
    assert soak.silences([0.0, 1.0, 2.0], [(0.5, 3)], 2.0) == []


def test_a_recorded_silence_with_counted_drops_is_accounted_for(tmp_path: Path) -> None:
    """The real recorder's file: samples, a stretch in which its stats say the queue turned
    samples away (as at every 20000 samples of the soak of 17 December), then samples."""
    path = tmp_path / "run.mcap"
    now_ns = time.time_ns()
    with path.open("wb") as f:
        rec = Recorder(f, "s1", derived=False)
        rec.on_sample(now_ns - 30_000_000_000, "swarm/s1/ground/ack", b'{"step": 0}')
        rec.on_sample(now_ns - 20_000_000_000, "swarm/s1/ground/ack", b'{"step": 1}')
        clock = time.monotonic()
        rec.maybe_flush(clock + FLUSH_S, dropped=0)  # stats stamped now: in the stretch
        rec.on_sample(now_ns - 19_000_000_000, "swarm/s1/ground/ack", b'{"step": 2}')
        rec.maybe_flush(clock + 2 * FLUSH_S, dropped=120)
        rec.on_sample(now_ns + 20_000_000_000, "swarm/s1/ground/ack", b'{"step": 3}')
        rec.maybe_flush(clock + 3 * FLUSH_S, dropped=120)
        rec.finish()
    stats = soak.recorder_stats(path)
    assert [d for _, d in stats] == [0, 120, 120]
    times = [t / 1e9 for _, t, _ in read_recording(path).messages]
    quiet = soak.silences(times, stats, 2.0)
    # 30 -> 20 s before now: before the first stats, nothing counted; 19 s before -> 20 s
    # after: the 120 counted meanwhile
    assert [(round(q.length_s), q.dropped) for q in quiet] == [(10, 0), (39, 120)]
