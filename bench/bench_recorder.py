"""Recorder throughput and recording size, from a real lockstep run.

1. ``swarm up SCENARIO -n N --record FILE`` (lockstep): the file's size per robot-step, and
   per robot-minute at the lockstep period T = 1 s and at the realtime T = 0.1 s (the same
   topics per step either way; realtime adds 1 Hz status, which is small).
2. Replays every recorded sample of that file into a fresh :class:`Recorder` writing to a
   temporary file, timed: messages/s and MB/s of payload into the writer, with the decoded
   mirrors, the derived metrics and the Foxglove scenes (what ``swarm gs record`` does) and
   without the metrics and scenes (``--no-derived``).

With ``--realtime`` the run is ``swarm up --realtime`` (T = 0.1 s): the size per robot-minute
of wall time and the recorder's CPU while recording (from its log), as a share of one core.

    python bench/bench_recorder.py [-n 10] [--scenario corridor] [--max-steps 200] [--realtime]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from groundstation.record.recorder import Recorder

ROOT = Path(__file__).resolve().parent.parent
#: channels the recorder computes (not received samples)
WRITTEN_BY_RECORDER = ("/derived", "/scene")


def replay(samples: list[tuple[int, str, bytes]], swarm: str, out: Path, derived: bool) -> dict:
    with out.open("wb") as f:
        rec = Recorder(f, swarm, derived=derived)
        t0 = time.perf_counter()
        for log_ns, key, data in samples:
            if key == "alive":  # a liveliness change, as the recorder wrote it
                change = json.loads(data)
                rec.on_alive(log_ns, change["key"], not change["alive"])
            else:
                rec.on_sample(log_ns, key, data)
            rec.poll_derived()  # on the recorded clock, as swarm gs report does
        rec.finish()
        dt = time.perf_counter() - t0
    payload = sum(len(d) for _t, _k, d in samples)
    return {
        "messages_in": len(samples),
        "written": rec.messages,
        "s": dt,
        "msg_per_s": len(samples) / dt,
        "mb_per_s": payload / dt / 1e6,
        "file_mb": out.stat().st_size / 1e6,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-n", type=int, default=10)
    p.add_argument("--scenario", default="corridor")
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--realtime", action="store_true", help="swarm up --realtime (T = 0.1 s)")
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-recorder-"))
    path = tmp / "run.mcap"
    swarm = "benchrec"
    cmd = [sys.executable, "-m", "groundstation.cli", "up", args.scenario, "-n", str(args.n),
           "--no-fault", "--max-steps", str(args.max_steps), "--json", "--swarm", swarm,
           "--record", str(path), "--log-dir", str(tmp / "logs"),
           *(["--realtime"] if args.realtime else [])]  # fmt: skip
    t0 = time.monotonic()
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.monotonic() - t0
    if done.returncode not in (0, 1):
        print(done.stderr, file=sys.stderr)
        return 1
    with path.open("rb") as f:
        reader = make_reader(f)
        try:
            summary = reader.get_summary()
        except McapError as exc:  # swarm up SIGKILLs a recorder that does not finish in 20 s
            print(f"{path}: not finished ({exc}): the recorder fell behind", file=sys.stderr)
            return 1
        assert summary is not None and summary.statistics is not None
        raw_topics = {
            c.id for c in summary.channels.values()
            if not c.topic.endswith("/decoded") and not c.topic.startswith(WRITTEN_BY_RECORDER)
        }  # fmt: skip
        samples = [
            (m.log_time, "alive" if c.topic == "/alive" else f"swarm/{swarm}{c.topic}", m.data)
            for _s, c, m in reader.iter_messages(log_time_order=True)
            if c.id in raw_topics
        ]
        rows_ns = [m.log_time for _s, _c, m in reader.iter_messages(topics=["/derived/metrics"])]
        counts = summary.statistics.channel_message_counts
        steps = max(
            counts[c.id] for c in summary.channels.values() if c.topic == "/derived/metrics"
        )
    size = path.stat().st_size
    per_robot_step = size / (args.n * steps)
    result = json.loads(done.stdout)
    print(
        f"swarm up {args.scenario} -n {args.n}: {steps} recorded steps in {wall:.1f} s wall "
        f"(success {result.get('success')}, {result.get('failure') or 'no failure'})"
    )
    print(
        f"recording: {size / 1e6:.2f} MB, {summary.statistics.message_count} messages on "
        f"{len(summary.channels)} channels ({len(samples)} received, the rest mirrors/derived)"
    )
    print(
        f"size: {per_robot_step / 1e3:.2f} kB per robot-step = "
        f"{per_robot_step * 60 / 1e6:.2f} MB per robot-minute at T = 1 s, "
        f"{per_robot_step * 600 / 1e6:.1f} MB per robot-minute at T = 0.1 s"
    )
    if args.realtime:
        stats = summary.statistics
        recorded_s = (stats.message_end_time - stats.message_start_time) / 1e9
        mission_s = (rows_ns[-1] - rows_ns[0]) / 1e9  # first to last step
        log = (tmp / "logs" / "recorder.log").read_text()
        cpu = re.search(r"([0-9.]+) s CPU while recording", log)
        print(
            f"realtime: {recorded_s:.1f} s recorded, of which the mission {mission_s:.1f} s: "
            f"{size / (args.n * mission_s / 60) / 1e6:.2f} MB per robot-minute of mission; "
            "recorder CPU "
            + (f"{float(cpu.group(1)):.1f} s over the whole recording"
               f" = {float(cpu.group(1)) / mission_s:.2f} of a core over the mission (at most)"
               if cpu else "not in its log")
        )  # fmt: skip
    for derived in (True, False):
        runs = [replay(samples, swarm, tmp / f"replay-{derived}.mcap", derived) for _ in range(3)]
        r = min(runs, key=lambda x: x["s"])  # the best of 3: the least disturbed by other load
        label = "mirrors + metrics + scenes" if derived else "mirrors only"
        print(
            f"writer ({label}): {r['msg_per_s']:,.0f} received messages/s, "
            f"{r['mb_per_s']:.1f} MB/s of payload ({r['written']} records, {r['s']:.2f} s)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
