"""The MCAP recorder against a real Zenoh router on loopback: channels and counts, SIGTERM
finishes the file, SIGKILL loses at most about a second and ``recover`` repairs the rest, and
``swarm up --record`` records a small lockstep run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from harness import Procs, free_tcp_port, wait_for
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from agent.codec import wire
from agent.codec.truth import encode_truth
from agent.core.consensus import ConsensusState, FloodTable
from agent.core.messages import RobotMessage
from agent.net import topics
from agent.net.topics import WIRE_ENCODING
from agent.net.zenoh_config import ZenohOptions, open_session
from groundstation.record.recorder import QUEUE_LIMIT, wait_ready
from netsim.scenario.shipped import SCENARIO_DIR

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
SWARM = "rec"


@pytest.fixture
def swarm_net(tmp_path: Path) -> Iterator[tuple[Procs, str, zenoh.Session]]:
    procs = Procs(tmp_path)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = None
    try:
        procs.start(
            "router",
            [PY, "-m", "groundstation.launch.router", "--listen", ep, "--insecure-plain-tcp"],
        )
        options = ZenohOptions("client", (ep,), insecure_plain_tcp=True)
        session = open_session(options, lambda _t: None, give_up_s=30.0)
        yield procs, ep, session
    finally:
        if session is not None:
            session.close()
        procs.cleanup()


def _start_recorder(procs: Procs, ep: str, session: zenoh.Session, path: Path) -> Any:
    p = procs.start(
        "recorder",
        [
            PY,
            "-m",
            "groundstation.record.recorder",
            "record",
            str(path),
            "--swarm",
            SWARM,
            "--connect",
            ep,
            "--insecure-plain-tcp",
        ],
    )
    assert wait_ready(session, SWARM, 30.0), procs.log("recorder")
    return p


def _readable(path: Path) -> Counter[str]:
    """Messages per topic in the readable part of a (possibly unfinished) file."""
    counts: Counter[str] = Counter()
    try:
        with path.open("rb") as f:
            for _s, channel, _m in NonSeekingReader(f).iter_messages(log_time_order=False):
                counts[channel.topic] += 1
    except (McapError, EOFError, ValueError):
        pass
    return counts


def _summary_counts(path: Path) -> dict[str, int]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.chunk_indexes, "indexed"
    topic = {c.id: c.topic for c in summary.channels.values()}
    return {topic[i]: n for i, n in summary.statistics.channel_message_counts.items()}


def _recover(path: Path, fixed: Path) -> str:
    """``swarm gs recover path fixed`` (it must succeed); its stderr."""
    done = subprocess.run(
        [PY, "-m", "groundstation.cli", "gs", "recover", str(path), str(fixed)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return done.stderr


def _message(sender: int, step: int) -> bytes:
    return wire.encode_message(
        RobotMessage(
            sender,
            step,
            (0.1 * step, 0.2),
            1,
            0.01 * step,
            ConsensusState(0.5, 0.1),
            ConsensusState(),
            FloodTable.empty(3),
        )
    )


def test_channels_and_counts_and_sigterm_finishes(
    swarm_net: tuple[Procs, str, zenoh.Session], tmp_path: Path
) -> None:
    procs, ep, session = swarm_net
    path = tmp_path / "run.mcap"
    rec = _start_recorder(procs, ep, session, path)
    block = {"congestion_control": zenoh.CongestionControl.BLOCK}
    for k in range(5):
        stamp = time.time_ns().to_bytes(8, "little")
        session.put(topics.tx(SWARM, 1), _message(1, k), attachment=stamp, **block)
    session.put(topics.tx(SWARM, 2), b"not a wire message", **block)
    for k in range(3):
        session.put(topics.truth(SWARM), encode_truth(k, [(0, 1.0, 2.0), (1, 3.0, 4.0)]), **block)
    for k in range(4):
        session.put(topics.telemetry(SWARM, 0), json.dumps({"step": k}).encode(), **block)
    for _ in range(2):
        session.put(topics.cmd(SWARM, "stop"), b'{"cmd":"stop","reason":"test"}', **block)
    batch = wire.encode_batch(4, [_message(1, 4), _message(2, 4)])
    session.put(topics.rx(SWARM, 0), batch, **block)
    expected = {
        "/agent/1/tx": 5,
        "/agent/1/tx/decoded": 5,
        "/agent/2/tx": 1,
        "/truth": 3,
        "/truth/decoded": 3,
        "/agent/0/telemetry": 4,
        "/cmd/stop": 2,
        "/agent/0/rx": 1,
        "/agent/0/rx/decoded": 1,
    }

    def arrived() -> bool:
        got = _readable(path)
        return all(got[t] >= n for t, n in expected.items())

    wait_for(arrived, 15.0, "the messages in the file (flushed while recording)")
    rec.send_signal(signal.SIGTERM)
    assert rec.wait(timeout=15) == 0, procs.log("recorder")
    counts = _summary_counts(path)
    for t, n in expected.items():
        assert counts.get(t) == n, (t, counts)
    assert "/agent/2/tx/decoded" not in counts  # undecodable: raw only
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        by_topic = {c.topic: c for c in summary.channels.values()}
        tx = by_topic["/agent/1/tx"]
        assert tx.message_encoding == WIRE_ENCODING
        assert summary.schemas[tx.schema_id].name == "cvt_swarm.wire.Message"
        assert by_topic["/agent/0/telemetry"].message_encoding == "json"
        assert summary.schemas[by_topic["/agent/0/telemetry"].schema_id].encoding == "jsonschema"
        decoded = [
            json.loads(m.data) for _s, _c, m in reader.iter_messages(topics=["/agent/0/rx/decoded"])
        ]
    assert decoded == [{"step": 4, "receiver": 0, "senders": [1, 2], "sent_ns": []}]


def test_sigkill_loses_at_most_a_second_and_recover_repairs(
    swarm_net: tuple[Procs, str, zenoh.Session], tmp_path: Path
) -> None:
    procs, ep, session = swarm_net
    path = tmp_path / "killed.mcap"
    rec = _start_recorder(procs, ep, session, path)
    pub = session.declare_publisher(
        topics.relay_stats(SWARM), congestion_control=zenoh.CongestionControl.BLOCK
    )
    sent: list[float] = []
    start = time.monotonic()
    seq = 0
    while time.monotonic() - start < 2.5:  # about 400 messages/s for 2.5 s
        pub.put(json.dumps({"seq": seq, "delivered": seq}).encode())
        sent.append(time.monotonic())
        seq += 1
        time.sleep(0.0025)
    os.killpg(rec.pid, signal.SIGKILL)
    killed_at = time.monotonic()
    rec.wait(timeout=10)
    readable = _readable(path)["/relay/stats"]
    must_have = sum(1 for t in sent if t < killed_at - 1.0)
    assert must_have > 100
    assert readable >= must_have, (readable, must_have, len(sent))
    with path.open("rb") as f, pytest.raises(McapError):
        make_reader(f).get_summary()  # no footer: not a finished file
    fixed = tmp_path / "fixed.mcap"
    said = _recover(path, fixed)
    assert "truncated" in said or "complete" in said
    assert _summary_counts(fixed)["/relay/stats"] == readable
    with fixed.open("rb") as f:
        seqs = [
            json.loads(m.data)["seq"]
            for _s, _c, m in make_reader(f).iter_messages(
                topics=["/relay/stats"], log_time_order=False
            )
        ]
    assert seqs == list(range(readable))


#: a third party that publishes tx messages (binary, decoded by the recorder) flat out
_FLOOD = """
import sys, time
import zenoh
from agent.codec import wire
from agent.core.consensus import ConsensusState, FloodTable
from agent.core.messages import RobotMessage
from agent.net import topics
from agent.net.zenoh_config import ZenohOptions, open_session
swarm, ep = sys.argv[1], sys.argv[2]
session = open_session(
    ZenohOptions("client", (ep,), insecure_plain_tcp=True), lambda _t: None, give_up_s=30.0
)
pubs = [session.declare_publisher(topics.tx(swarm, i)) for i in range(10)]
step = 0
while True:
    for i, pub in enumerate(pubs):
        m = RobotMessage(i, step, (0.01 * i, 0.2), 1, 0.001 * step, ConsensusState(0.5, 0.1),
                         ConsensusState(), FloodTable.empty(10))
        pub.put(wire.encode_message(m), attachment=time.time_ns().to_bytes(8, "little"))
    step += 1
"""


def _log_times(path: Path) -> list[int]:
    with path.open("rb") as f:
        return [m.log_time for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)]


def test_sigkill_under_load_loses_at_most_half_a_second(
    swarm_net: tuple[Procs, str, zenoh.Session], tmp_path: Path
) -> None:
    """Two CPU-bound processes and a flood of tx messages: SIGKILL the recorder; what
    ``swarm gs recover`` gives back ends at most 0.5 s (by the recorded log times) before the
    kill, and the recorder's counters (dropped samples) are in it."""
    procs, ep, session = swarm_net
    path = tmp_path / "loaded.mcap"
    rec = _start_recorder(procs, ep, session, path)
    for k in range(2):
        procs.start(f"burner-{k}", [PY, "-c", "while True: pass"])
    procs.start("flood", [PY, "-c", _FLOOD, SWARM, ep])
    wait_for(lambda: _readable(path)["/agent/9/tx/decoded"] > 200, 120.0, "a loaded recording", 0.5)
    time.sleep(3.0)  # a few seconds of recording under load (not a readiness wait)
    killed_ns = time.time_ns()
    os.killpg(rec.pid, signal.SIGKILL)
    rec.wait(timeout=10)
    fixed = tmp_path / "fixed.mcap"
    _recover(path, fixed)
    lost_s = (killed_ns - max(_log_times(fixed))) / 1e9
    assert lost_s <= 0.5, (lost_s, procs.log("recorder"))
    with fixed.open("rb") as f:
        stats = [
            json.loads(m.data)
            for _s, _c, m in make_reader(f).iter_messages(topics=["/recorder/stats"])
        ]
    assert stats and all(s["queue_limit"] == QUEUE_LIMIT for s in stats)
    drops = [s["dropped"] for s in stats]
    assert drops == sorted(drops)  # a running count, never reset within a recording
    assert stats[-1]["messages"] > 2000, stats[-1]


def test_recover_rejects_bad_input(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not mcap at all")
    for src in (garbage, tmp_path / "missing.mcap"):
        done = subprocess.run(
            [PY, "-m", "groundstation.cli", "gs", "recover", str(src), str(tmp_path / "o.mcap")],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=60,
        )
        assert done.returncode == 2
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr


@pytest.mark.parametrize(
    ("flags", "why"),
    [
        (["--gap-since", "5"], "--gap-since: only with --continues FILE"),
        (["--continues", "/nonexistent/run.mcap"], "--continues: /nonexistent/run.mcap: No such"),
        (["--continues", "x.mcap", "--gap-since", "nan"], "--gap-since: not a time: nan"),
    ],
)
def test_a_bad_gap_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str],
                               why: str) -> None:  # fmt: skip
    from groundstation.record.recorder import main

    assert main(["record", str(tmp_path / "o.mcap"), *flags, "--insecure-plain-tcp"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and why in err, err
    assert not (tmp_path / "o.mcap").exists()


def test_swarm_up_records_truth_and_telemetry(tmp_path: Path) -> None:
    path = tmp_path / "up.mcap"
    done = subprocess.run(
        [
            PY,
            "-m",
            "groundstation.cli",
            "up",
            str(SCENARIO_DIR / "corridor.toml"),
            "-n",
            "3",
            "--kill-at",
            "3",
            "--kill-fraction",
            "0.34",
            "--max-steps",
            "6",
            "--json",
            "--record",
            str(path),
            "--log-dir",
            str(tmp_path / "logs"),
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        start_new_session=True,
    )
    assert done.returncode in (0, 1), done.stderr
    assert json.loads(done.stdout)["steps"] >= 1
    counts = _summary_counts(path)  # finished: summary and indexes present
    assert counts["/truth"] >= 7
    assert counts["/truth/decoded"] == counts["/truth"]
    # one robot is SIGKILLed at step 3 (after its telemetry 3), the others go on
    tele = sorted(counts[f"/agent/{i}/telemetry"] for i in range(3))
    assert tele[0] >= 4 and tele[1] >= 7
    for i in range(3):
        assert counts[f"/agent/{i}/tx/decoded"] >= 4
        assert counts[f"/agent/{i}/rx/decoded"] >= 3
    assert counts["/mission"] >= 1
    assert counts["/clock/decoded"] >= 6
    assert counts["/cmd/stop"] == 1
    with path.open("rb") as f:
        rows = [
            json.loads(m.data)
            for _s, _c, m in make_reader(f).iter_messages(topics=["/derived/metrics"])
        ]
    # steps 0..6 at least (the swarm may take one more step before the stop lands)
    assert [r["step"] for r in rows] == list(range(len(rows))) and len(rows) >= 7
    assert all(0 < r["coverage_disk"] <= 1 for r in rows)
    assert [r["alive"] for r in rows[:7]] == [3, 3, 3, 3, 2, 2, 2]
    # the same numbers as swarm up's own monitor (its CSV, %.6g)
    (csv,) = (tmp_path / "out").glob("*.csv")
    lines = csv.read_text().splitlines()
    header = lines[0].split(",")
    assert len(rows) >= len(lines) - 1
    for line, row in zip(lines[1:], rows, strict=False):
        values = dict(zip(header, line.split(","), strict=True))
        for column in ("alive", "coverage_disk", "n_min", "e_max", "v", "residual", "connected"):
            assert float(values[column]) == pytest.approx(float(row[column]), rel=1e-5, abs=1e-9), (
                column,
                values,
                row,
            )


def test_recover_any_cut_gives_a_prefix(tmp_path: Path) -> None:
    """Cut a recording anywhere: ``recover`` writes an indexed file holding a prefix of the
    messages (whole chunks), and of a complete file, everything."""
    from groundstation.record.recorder import FLUSH_S, Recorder, recover

    path = tmp_path / "full.mcap"
    with path.open("wb") as f:
        rec = Recorder(f, SWARM)
        for k in range(60):
            rec.on_sample(k * 10**8, topics.tx(SWARM, k % 3), _message(k % 3, k))
            rec.on_sample(k * 10**8, topics.truth(SWARM), encode_truth(k, [(0, 1.0, 2.0)]))
            rec.maybe_flush(rec.last_flush + FLUSH_S if k % 5 == 4 else rec.last_flush)
        rec.finish()
    counts = _summary_counts(path)
    assert counts.pop("/recorder/stats") == 12  # one at each of the 12 flushes
    total = sum(counts.values()) + 12
    assert total == 252  # raw + decoded, twice, and the stats
    full = recover(path, tmp_path / "same.mcap")
    assert full.complete and full.messages == total
    data = path.read_bytes()
    previous = -1
    for cut in range(100, len(data), max(1, len(data) // 37)):  # past header + metadata
        cut_path = tmp_path / "cut.mcap"
        cut_path.write_bytes(data[:cut])
        result = recover(cut_path, tmp_path / "fixed.mcap")
        assert not result.complete or result.messages == total  # cut in the summary: all data
        counts = _summary_counts(tmp_path / "fixed.mcap") if result.messages else {}
        assert sum(counts.values()) == result.messages >= previous
        previous = result.messages
    assert previous > 0
    with pytest.raises(ValueError, match="must not be the input"):
        recover(path, path)
