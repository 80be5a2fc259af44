"""Python heap taken by the per-run state of ``swarm up`` and the recorder, over a simulated run
(tracemalloc; no processes, no network): what grew with the run and what bounds it now.

* the Monitor's latency and step-time statistics: every received message's latency (N - 1 a
  telemetry) and every step's duration, kept as lists (as they were) or as
  :class:`groundstation.record.sketch.QuantileSketch` (as they are);
* the mcap Writer's indexes, kept in memory until the footer, with the recorder's chunking
  (a chunk every ``FLUSH_S``, ``--channels`` channels in each): every index
  (``IndexType.ALL``) or the recorder's :data:`groundstation.record.recorder.INDEXES`;
* the Monitor's per-step record (``SimResult.metrics`` and ``positions``, which the summary
  and the CSV are made of), in memory (as it was; still so for ``swarm gs report``) or in
  ``swarm up``'s :class:`groundstation.record.run_record.FileRecord`; the heap includes the
  Monitor's own state, the same in both.

    python bench/bench_memory_structures.py             # N = 20, 10 minutes at 6.5 steps/s
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import random
import sys
import tempfile
import tracemalloc
from collections.abc import Callable
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer

from agent.codec.mission import MissionSpec, TimeMode
from agent.codec.truth import encode_truth
from agent.core.controller import Method, Mission
from agent.core.units import to_ned_m
from agent.net import topics
from groundstation.record.monitor import Monitor
from groundstation.record.recorder import CHUNK_BYTES, FLUSH_S, INDEXES
from groundstation.record.run_record import FileRecord, RunRecord
from groundstation.record.sketch import QuantileSketch
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.simulator import SimConfig


def heap_mb(build: Callable[[], object]) -> float:
    """The heap ``build()`` leaves allocated (what its result holds)."""
    tracemalloc.start()
    kept = build()
    gc.collect()  # what is still held, not garbage waiting for the cycle collector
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


def monitor_rows(n: int, steps: int, record: RunRecord | None) -> object:
    """A lockstep Monitor fed ``steps`` steps of ``n`` robots (truth and telemetry with a
    hexagonal cell each), all its rows computed, keeping them in ``record`` (None: in
    memory): what it holds at the end."""
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    params = sc.mission_params(n=n)
    mission = Mission(sc.trajectory, params, Method.PROPOSED, 0)
    monitor = Monitor(MissionSpec(mission, "bench", TimeMode.LOCKSTEP, 1.0, 100.0),
                      SimConfig(sc.trajectory, params, max_steps=steps + 1),
                      record=record)  # fmt: skip
    rng = random.Random(1)
    positions = [(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)) for _ in range(n)]
    h = params.r / 3
    hexagon = [(h * math.cos(a * math.pi / 3), h * math.sin(a * math.pi / 3)) for a in range(6)]
    for k in range(steps):
        monitor.on_truth(encode_truth(k, [(i, *to_ned_m(p, 100.0)) for i, p in
                                          enumerate(positions)]))  # fmt: skip
        for i, (x, y) in enumerate(positions):
            cell = {"center": [x, y], "radius": params.r / 3, "area": 0.1, "centroid": [x, y],
                    "vertices": [[x + dx, y + dy] for dx, dy in hexagon]}  # fmt: skip
            report = {"version": 1, "robot": i, "step": k, "progress": 0.0, "v": 0.0,
                      "o": 0.0, "e_i": 0.0, "d_i": 0.0, "step_s": 0.01, "counters": {},
                      "cell": cell}  # fmt: skip
            monitor.on_telemetry(topics.telemetry("bench", i), json.dumps(report).encode(), k)
        monitor.poll(float(k))
    assert monitor.rows_computed == steps
    return monitor


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=20)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--steps-per-s", type=float, default=6.5, help="the soak's at N = 20")
    parser.add_argument("--channels", type=int, default=135, help="the soak's at N = 20")
    parser.add_argument("--rows", type=int, default=3000, help="Monitor rows to measure")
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
    rows = a.rows
    monitor_rows(a.n, 10, None)  # first-use allocations (caches, lazy imports) outside the count
    with tempfile.TemporaryDirectory() as tmp:
        kinds: dict[str, Callable[[], RunRecord | None]] = {
            "in memory (before)": lambda: None,
            "FileRecord (now)": lambda: FileRecord(Path(tmp) / "rows"),
        }
        for label, make in kinds.items():
            half, whole = (heap_mb(lambda k=k, make=make: monitor_rows(a.n, k, make()))
                           for k in (rows // 2, rows))  # fmt: skip
            grows = (whole - half) * 1e6 / (rows - rows // 2)
            print(f"  Monitor per-step record, {label:<20} {rows // 2} -> {rows} rows: "
                  f"{half:6.2f} -> {whole:6.2f} MB, {grows:.0f} bytes a row")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
