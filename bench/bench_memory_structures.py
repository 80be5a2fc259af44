"""Python heap taken by the per-run state of ``swarm up`` and the recorder, over a simulated run
(tracemalloc; no processes, no network): what grew with the run and what bounds it now.

* the Monitor's latency and step-time statistics: every received message's latency (N - 1 a
  telemetry) and every step's duration, kept as lists (as they were) or as
  :class:`groundstation.record.sketch.QuantileSketch` (as they are);
* the mcap Writer's indexes, kept in memory until the footer, with the recorder's chunking
  (a chunk every ``FLUSH_S``, ``--channels`` channels in each): every index
  (``IndexType.ALL``) or the recorder's :data:`groundstation.record.recorder.INDEXES`.

    python bench/bench_memory_structures.py             # N = 20, 10 minutes at 6.5 steps/s
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import tracemalloc
from collections.abc import Callable
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer

from groundstation.record.recorder import CHUNK_BYTES, FLUSH_S, INDEXES
from groundstation.record.sketch import QuantileSketch


def heap_mb(build: Callable[[], object]) -> float:
    """The heap ``build()`` leaves allocated (what its result holds)."""
    tracemalloc.start()
    kept = build()
    current, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del kept
    return current / 1e6


def statistics(n: int, steps: int, as_list: bool) -> object:
    rng = random.Random(1)
    lat: list[float] | QuantileSketch = [] if as_list else QuantileSketch()
    dur: list[float] | QuantileSketch = [] if as_list else QuantileSketch()
    for _ in range(steps * n):  # one telemetry per robot per step, as the agents send
        # the agents round latencies to 1 us (agent.runtime.loop); a float object each
        latencies = [round(rng.uniform(0.5, 50.0), 3) for _ in range(n - 1)]
        if isinstance(lat, list) and isinstance(dur, list):
            lat.extend(latencies)
            dur.append(rng.uniform(1e-3, 5e-2))
        elif isinstance(lat, QuantileSketch) and isinstance(dur, QuantileSketch):
            lat.extend(latencies)
            dur.add(rng.uniform(1e-3, 5e-2))
    return lat, dur


def mcap_indexes(chunks: int, channels: int, indexes: IndexType) -> object:
    out = Path(tempfile.mkdtemp(prefix="mcap-index-")) / "bench.mcap"
    with out.open("wb") as f:
        w = Writer(f, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD,
                   index_types=indexes)  # fmt: skip
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        ids = [w.register_channel(f"/agent/{i}/t", "json", sid) for i in range(channels)]
        t = 0
        for _ in range(chunks):
            for c in ids:
                t += 1000
                w.add_message(c, t, b"x" * 100, t, 0)
            w.flush()
        held = w  # its indexes, as the recorder's writer holds them until finish()
    out.unlink()
    out.parent.rmdir()
    return held


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=20)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--steps-per-s", type=float, default=6.5, help="the soak's at N = 20")
    parser.add_argument("--channels", type=int, default=135, help="the soak's at N = 20")
    a = parser.parse_args(argv)
    seconds = a.minutes * 60.0
    steps = round(seconds * a.steps_per_s)
    chunks = round(seconds / FLUSH_S)
    print(f"memory: N = {a.n}, {a.minutes:g} min ({steps} steps, {chunks} chunks)")
    for label, as_list in (("lists (before)", True), ("sketches (now)", False)):
        mb = heap_mb(lambda as_list=as_list: statistics(a.n, steps, as_list))
        print(f"  Monitor latency + step time, {label:<22} {mb:8.2f} MB")
    for label, kinds in (("IndexType.ALL (before)", IndexType.ALL), ("INDEXES (now)", INDEXES)):
        mb = heap_mb(lambda kinds=kinds: mcap_indexes(chunks, a.channels, kinds))
        print(f"  mcap Writer indexes, {label:<29} {mb:8.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
