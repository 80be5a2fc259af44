"""``swarm gs report`` of a recorded ``swarm up`` (N = 10, lockstep, real processes) gives the
in-process simulator's metrics for the same scenario and seed: every step, every column, bit
for bit, and the same summary; a recording cut short is still reported, with a note."""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from harness import CORRIDOR, ROOT, simulate_corridor, swarm
from mcap.reader import make_reader
from mcap.records import Schema

from groundstation.record.foxglove_layout import LAYOUT_PATH, layout_json
from groundstation.record.report import read_recording, replay
from groundstation.record.scene import FRAME, LINKS, ROBOTS, SCENE_TOPICS
from netsim.sim.metrics import pair_stats
from netsim.sim.simulator import METRIC_COLUMNS, SimResult

N, SCALE_M = 10, 211.5
#: what ``swarm gs report --json`` adds to the simulator's summary
OUTPUT_KEYS = {"csv", "png", "md", "note"}


def _run(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        swarm(*args), capture_output=True, text=True, timeout=timeout_s, cwd=ROOT,
        start_new_session=True,
    )  # fmt: skip


@dataclass(frozen=True)
class Recorded:
    mcap: Path
    up_summary: dict
    want: SimResult  #: the in-process simulator's run of the same scenario and seed
    fault: bool


@pytest.fixture(scope="module", params=[False, True], ids=["no-fault", "scenario-fault"])
def recorded(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    """``swarm up`` N = 10 in lockstep, recorded (one run per case, shared by the tests)."""
    fault = bool(request.param)
    tmp = tmp_path_factory.mktemp("fault" if fault else "nofault")
    mcap = tmp / "run.mcap"
    up = _run(
        "up", str(CORRIDOR), "-n", str(N), "--scale-m", repr(SCALE_M), "--json",
        "--record", str(mcap), "--log-dir", str(tmp / "logs"),
        *(("--live", "0") if fault else ("--no-fault",)),
    )  # fmt: skip
    assert up.returncode == 0, up.stderr
    if fault:  # the recorder also served the live view (what it serves: tests/groundstation)
        assert (
            "Foxglove live view on ws://127.0.0.1:" in (tmp / "logs" / "recorder.log").read_text()
        )
    return Recorded(mcap, json.loads(up.stdout), simulate_corridor(N, fault, SCALE_M), fault)


def test_report_of_a_recorded_run_equals_the_simulator(recorded: Recorded, tmp_path: Path) -> None:
    mcap, want, fault = recorded.mcap, recorded.want, recorded.fault
    got = replay(read_recording(mcap))  # from the recording alone
    assert got.note == ""
    for column in METRIC_COLUMNS:
        assert got.result.metrics[column] == want.metrics[column], column
    assert np.array_equal(np.array(got.result.positions), np.array(want.positions), equal_nan=True)
    assert got.result.removed == want.removed and got.result.removed_at == want.removed_at
    assert bool(want.removed) == fault
    assert _live_rows(mcap) == want.metrics  # what the recorder computed live: the same

    out = tmp_path / "report"
    done = _run("gs", "report", str(mcap), "--out", str(out), "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert {k: v for k, v in summary.items() if k not in OUTPUT_KEYS} == want.summary()
    assert summary == {**recorded.up_summary, **{k: summary[k] for k in ("csv", "png", "md")}}
    csv = (out / "run.csv").read_text().splitlines()
    assert csv[0].split(",") == list(METRIC_COLUMNS) and len(csv) == len(want.metrics["step"]) + 1
    assert (out / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "run.md").read_text()
    assert "](run.png)" in md and "](run.csv)" in md and f"| steps | {want.steps} |" in md
    if fault:
        assert f"removed after step {want.removed_at}" in md

    # cut the file in its data section (as a SIGKILL would): still reported, with a note
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    short = _run("gs", "report", str(cut), "--out", str(out), "--json", "--no-plot")
    assert short.returncode == 1, short.stderr
    partial = json.loads(short.stdout)
    assert "cut short" in partial["note"] and not partial["success"]
    steps = replay(read_recording(cut)).result.metrics["step"]
    assert 0 < len(steps) < len(want.metrics["step"])
    assert steps == want.metrics["step"][: len(steps)]


def test_realtime_report_equals_the_recorders_live_rows(tmp_path: Path) -> None:
    """Realtime (T = 0.1 s): a row every T of the receive clock, the same offline as live."""
    mcap = tmp_path / "rt.mcap"
    up = _run(
        "up", str(CORRIDOR), "-n", "4", "--realtime", "--max-steps", "15", "--json",
        "--record", str(mcap), "--log-dir", str(tmp_path / "logs"),
    )  # fmt: skip
    assert up.returncode in (0, 1), up.stderr
    live = _live_rows(mcap)
    assert len(live["step"]) >= 10
    got = replay(read_recording(mcap)).result.metrics
    assert got == live


def _live_rows(mcap: Path) -> dict[str, list]:
    """The recording's /derived/metrics, as columns."""
    rows = [json.loads(data) for _s, data in _messages(mcap, "/derived/metrics")]
    return {c: [row[c] for row in rows] for c in METRIC_COLUMNS}


def _messages(mcap: Path, topic: str) -> list[tuple[Schema, bytes]]:
    with mcap.open("rb") as f:
        return [(s, m.data) for s, _c, m in make_reader(f).iter_messages(topics=[topic])]


def _protobuf_class(schema: Schema) -> type:
    """The message class of a protobuf schema record (its FileDescriptorSet)."""
    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def test_scene_channels_decode_and_show_the_truth(recorded: Recorded) -> None:
    want = recorded.want
    truth: dict[int, dict[int, tuple[float, float]]] = {}  #: stamp -> robot -> (east, north)
    for _s, data in _messages(recorded.mcap, "/truth/decoded"):
        d = json.loads(data)
        truth.setdefault(d["stamp"], {}).update(
            {v["index"]: (v["east_m"], v["north_m"]) for v in d["vehicles"]}
        )
    for topic in SCENE_TOPICS:
        messages = _messages(recorded.mcap, topic)
        assert len(messages) >= len(want.metrics["step"]), topic  # one per step
        for schema, data in messages:
            assert (schema.name, schema.encoding) == ("foxglove.SceneUpdate", "protobuf")
            update = _protobuf_class(schema).FromString(data)
            assert update.SerializeToString() == data  # nothing the schema does not know
            assert all(e.frame_id == FRAME for e in update.entities)
    robots = _messages(recorded.mcap, ROBOTS)
    cls = _protobuf_class(robots[0][0])
    for k, (_schema, data) in enumerate(robots[: len(want.metrics["step"])]):
        update = cls.FromString(data)
        ids = [int(e.id.removeprefix("robot/")) for e in update.entities]
        pos = want.positions[k]
        assert ids == [i for i in range(N) if np.isfinite(pos[i]).all()]  # the live robots
        assert {m.key: m.value for m in update.entities[0].metadata}["step"] == str(k)
        for i, e in zip(ids, update.entities, strict=True):
            (sphere,) = e.spheres
            xy = (sphere.pose.position.x, sphere.pose.position.y)
            assert xy == (pos[i][0] * SCALE_M, pos[i][1] * SCALE_M)
            assert xy == pytest.approx(truth[k][i], rel=1e-12)  # the vehicle's truth, in metres
            assert e.texts[0].text == str(i)


def test_scene_links_are_the_radio_graph(recorded: Recorded) -> None:
    """The relay delivered exactly along the simulator's radio: the r-disk graph of the true
    positions (lockstep, no loss)."""
    want = recorded.want
    links = _messages(recorded.mcap, LINKS)
    cls = _protobuf_class(links[0][0])
    r = want.config.params.r
    for k, (_schema, data) in enumerate(links[: len(want.metrics["step"])]):
        pos = want.positions[k]
        live = [i for i in range(N) if np.isfinite(pos[i]).all()]
        stats = pair_stats(pos[live], r, 0.0)
        radio = {(live[a], live[b]) for a in range(len(live)) for b in stats.neighbours[a]}
        who = {(pos[i][0] * SCALE_M, pos[i][1] * SCALE_M): i for i in live}
        (line,) = cls.FromString(data).entities[0].lines
        ends = [who[(p.x, p.y)] for p in line.points]
        drawn = {tuple(sorted(ends[j : j + 2])) for j in range(0, len(ends), 2)}
        assert len(drawn) == len(ends) // 2  # each pair once
        assert drawn == {(a, b) for a, b in radio if a < b}, k


def test_the_layout_is_current_and_names_recorded_topics(recorded: Recorded) -> None:
    # python -m groundstation.record.foxglove_layout
    assert LAYOUT_PATH.read_text() == layout_json()
    nodes = _iter_dicts(json.loads(LAYOUT_PATH.read_text()))
    scene = {t for d in nodes if d.get("panelType") == "ThreeDee" for t in d["config"]["topics"]}
    paths = [d["value"] for d in nodes if isinstance(d.get("value"), str)]  # topic.field
    assert scene == set(SCENE_TOPICS) and paths
    with recorded.mcap.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert scene | {p.split(".")[0] for p in paths} <= {c.topic for c in summary.channels.values()}
    row = json.loads(_messages(recorded.mcap, "/derived/metrics")[0][1])
    for path in paths:  # every plotted field is a number in the recorded rows
        topic, field = path.split(".", 1)
        assert topic == "/derived/metrics" and isinstance(row[field], int | float), path


def _iter_dicts(node: object) -> list[dict]:
    if isinstance(node, dict):
        return [node, *(d for v in node.values() for d in _iter_dicts(v))]
    if isinstance(node, list):
        return [d for v in node for d in _iter_dicts(v)]
    return []
