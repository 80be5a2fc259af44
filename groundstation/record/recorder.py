"""``swarm gs record FILE.mcap``: every topic of a swarm into one MCAP file; ``swarm gs recover``.

Why the ``mcap`` library and not foxglove-sdk's writer: the binary payloads
(``agent/codec/wire.py``, ``agent/codec/truth.py``) must be kept byte for byte under our own
schema names (encoding ``cvt-swarm-wire/1``, ``cvt-swarm-truth/1``), so a report can re-decode
exactly what travelled; ``mcap`` writes any schema, and gives explicit control of chunking and
flushing.  Next to each binary channel a JSON mirror (``.../decoded``) carries the decoded
fields for a viewer.

Channels (MCAP topic = the Zenoh key relative to the swarm, :func:`agent.net.topics.relative`;
the swarm id is file metadata):

* one channel per key, with the schema of its topic in :data:`agent.net.topics.TOPICS`
  (docs/topics.md): ``/agent/<i>/tx``, ``/agent/<i>/rx``, ``/clock``, ``/truth`` raw, the
  JSON reports with a JSON Schema, any other key as ``cvt_swarm.Other`` (JSON) or raw.  Per
  key, not per topic, because the receiver of an rx batch is only in its key.
* decoded mirrors (JSON): ``/agent/<i>/tx/decoded``, ``/agent/<i>/rx/decoded`` (step,
  receiver, senders: the relay's delivery graph), ``/truth/decoded``, ``/clock/decoded``.
* ``/alive``: liveliness changes; ``/derived/metrics``: one row per step (coverage, n_min,
  e_max, v, connectivity, ...) computed by :class:`groundstation.record.monitor.Monitor`, the
  functions ``swarm up`` and ``swarm sim`` use, once the mission has been seen (fed by
  :class:`groundstation.record.derive.Derivation`, as ``swarm gs report`` does offline);
* ``/scene/*``: the step as ``foxglove.SceneUpdate`` s (:mod:`groundstation.record.scene`), which
  ``--live PORT`` also serves on a Foxglove WebSocket server (:mod:`groundstation.record.live`).
* ``/recorder/stats``: the recorder's counters at every flush (messages, dropped, undecodable);
* ``/recorder/gap`` and metadata ``gap`` (``--continues FILE``): this file continues FILE,
  whose recorder died; nothing was recorded from ``since_unix_s`` to ``until_unix_s``;
* metadata ``run``: the ``--meta KEY=VALUE`` pairs (``swarm up`` passes the seed, step budget,
  CVT tolerance and fault: :class:`groundstation.record.derive.RunInfo`).

Log time = receive time (ns since the epoch); publish time = the sender's attachment time
where there is one (tx), else the receive time.  Zenoh callbacks only enqueue; this process's
loop decodes and writes.  Crash safety: the chunk in progress is closed and written every
:data:`FLUSH_S` of the wall clock, checked after every sample (also in the middle of a long
drain), and whenever it reaches :data:`CHUNK_BYTES`, so a SIGKILL loses at most that much; the
queue holds at most :data:`QUEUE_LIMIT` samples, the rest are dropped and counted on
``/recorder/stats`` (written at every flush) and in the metadata ``recorder``.
SIGINT/SIGTERM finish the file (summary, indexes, footer).  :func:`recover` rewrites the
readable part of a truncated file as a complete, indexed one.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import IO, Any, NoReturn

import zenoh
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

from agent.codec.mission import SWARM_ID
from agent.core.consensus import UNKNOWN_AGE
from agent.net import topics
from agent.net.events import WakeQueue, sample_callback
from agent.net.zenoh_config import (
    ZenohSetupError,
    add_zenoh_args,
    open_session,
    options_from_args,
)
from agent.runtime.process import supervised
from groundstation.record.derive import Derivation, RunInfo
from groundstation.record.live import LiveError, LiveView
from groundstation.record.schemas import dumps, schema_bytes
from netsim.sim.evaluation import METRIC_COLUMNS

FLUSH_S = 0.25  #: close and write the chunk in progress at least this often (wall clock)
#: samples waiting for the loop; more are dropped and counted.  A backlog stays in resident
#: memory once drained (about 10 KB a sample, ``bench/bench_burst_memory.py``: 20 000 cost the
#: soak's recorder hundreds of MB), and what is queued is lost on SIGKILL: about 3 s of input
#: at N = 20 (1500 samples/s, docs/failures.md "Soak")
QUEUE_LIMIT = 5_000
CHUNK_BYTES = 1 << 20  #: and whenever it holds this much
#: the summary's chunk, metadata and attachment indexes, not the per-chunk message indexes: the
#: writer keeps every chunk's index until the footer, and a message index makes it one entry
#: per channel in the chunk (9 KB a chunk at N = 20, 4 chunks a second: it grew with the run,
#: docs/failures.md "Soak"); without them a reader filtering by topic opens every chunk
INDEXES = IndexType.CHUNK | IndexType.METADATA | IndexType.ATTACHMENT
READY_ROLE = "recorder"  #: liveliness ``.../alive/recorder/0`` once subscribed


class UsageError(ValueError):
    """Bad input: one line, exit code 2."""


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _message_json(m: Any) -> dict[str, Any]:
    ages = [None if int(a) == UNKNOWN_AGE else int(a) for a in m.flood.ages]
    values = [[_finite(float(v)) for v in row] for row in m.flood.values]
    return {
        "sender": m.sender,
        "step": m.step,
        "position": list(m.position),
        "degree": m.degree,
        "progress": m.progress,
        "overspeed": {"x": m.overspeed.x, "z": m.overspeed.z},
        "velocity": {"x": m.velocity.x, "z": m.velocity.z},
        "region_stamp": m.region_stamp,
        "region_progress": m.region_progress,
        "region_progress_prev": m.region_progress_prev,
        "flood": {"ages": ages, "values": values},
    }


def _sent_ns(attachment: bytes | None, count: int) -> list[int]:
    if attachment is None or len(attachment) != 8 * count:
        return []
    return [int.from_bytes(attachment[8 * j : 8 * j + 8], "little") for j in range(count)]


# ----------------------------------------------------------------------------------------
# the writer side (no Zenoh: testable on its own)


def _decode_tx(key: str, payload: bytes, att: bytes | None) -> tuple[str, Any]:
    return "cvt_swarm.decoded.Message", _message_json(topics.TX.decode(key, payload))


def _decode_rx(key: str, payload: bytes, att: bytes | None) -> tuple[str, Any]:
    batch = topics.RX.decode(key, payload)
    senders = [m.sender for m in batch.messages]
    return "cvt_swarm.decoded.Batch", {
        "step": batch.step,
        "receiver": topics.agent_of(key),
        "senders": senders,
        "sent_ns": _sent_ns(att, len(senders)),
    }


def _decode_tick(key: str, payload: bytes, att: bytes | None) -> tuple[str, Any]:
    tick = topics.CLOCK_TICK.decode(key, payload)
    return "cvt_swarm.decoded.Tick", {"step": tick.step, "broadcast": tick.broadcast}


def _decode_truth(key: str, payload: bytes, att: bytes | None) -> tuple[str, Any]:
    stamp, items = topics.TRUTH.decode(key, payload)
    vehicles = [{"index": i, "north_m": n, "east_m": e} for i, n, e in items]
    return "cvt_swarm.decoded.Truth", {"stamp": stamp, "vehicles": vehicles}


#: the JSON mirror of each binary topic (by its key template)
_DECODERS: dict[str, Callable[[str, bytes, bytes | None], tuple[str, Any]]] = {
    topics.TX.template: _decode_tx,
    topics.RX.template: _decode_rx,
    topics.CLOCK_TICK.template: _decode_tick,
    topics.TRUTH.template: _decode_truth,
}


class Recorder:
    """Turns received samples into MCAP records on ``stream``; call :meth:`finish` at the end."""

    def __init__(
        self,
        stream: IO[bytes],
        swarm: str,
        derived: bool = True,
        run_meta: dict[str, str] | None = None,
    ) -> None:
        self.swarm = swarm
        compression = CompressionType.ZSTD
        self.writer = Writer(
            stream, chunk_size=CHUNK_BYTES, compression=compression, index_types=INDEXES
        )
        self.writer.start(profile="", library="cvt-swarm recorder")
        self.writer.add_metadata("swarm", {"swarm": swarm, "started_ns": str(time.time_ns())})
        if run_meta:  # the run's settings beyond the mission (groundstation.record.derive.RunInfo)
            self.writer.add_metadata("run", dict(run_meta))
        #: the topics the recorder has a schema for (the rest: ``cvt_swarm.Other`` or raw)
        self.known = [(t.pattern(), t.template, t.schema) for t in topics.TOPICS if t.schema]
        self.kinds: dict[str, tuple[str, Any]] = {}  #: key -> (template, schema) of ``known``
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.sequence: Counter[int] = Counter()
        self.counts: Counter[str] = Counter()  #: messages per MCAP topic
        self.malformed: Counter[str] = Counter()  #: payloads the mirror could not decode
        self.bytes_in = 0
        self.messages = 0
        self.dirty = False
        self.last_flush = time.monotonic()
        self.dropped = 0  #: samples the recorder's full queue turned away (as last flushed)
        self.derived = derived
        #: the run's settings (step budget, CVT tolerance) for the metrics; ValueError if bad
        self.run = RunInfo.from_metadata(run_meta or {})
        self.derivation = self._derivation()
        self.derived_error = ""
        self.latest_ns = 0  #: receive time of the newest sample so far
        self.live: LiveView | None = None  #: ``--live``: the derived channels, served
        self.cpu_s = 0.0  #: CPU time this process spent while recording (set at the end)
        #: step -> (receiver, sender) of the messages delivered for it (rx batches of step - 1)
        self.heard: dict[int, set[tuple[int, int]]] = {}

    # -- channels

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self.schemas.get(name)
        if sid is None:
            sid = self.schemas[name] = self.writer.register_schema(name, encoding, data)
        return sid

    def _channel(self, topic: str, schema: str, encoding: str, sch_enc: str, data: bytes) -> int:
        cid = self.channels.get(topic)
        if cid is None:
            sid = self._schema(schema, sch_enc, data)
            cid = self.channels[topic] = self.writer.register_channel(topic, encoding, sid)
        return cid

    def _json_channel(self, topic: str, schema: str) -> int:
        return self._channel(topic, schema, "json", "jsonschema", schema_bytes(schema))

    def _write(self, cid: int, topic: str, data: bytes, log_ns: int, pub_ns: int) -> None:
        seq = self.sequence[cid]
        self.sequence[cid] = seq + 1
        self.writer.add_message(cid, log_ns, data, pub_ns, seq)
        self.counts[topic] += 1
        self.messages += 1
        self.bytes_in += len(data)
        self.dirty = True

    # -- input

    def on_sample(
        self, received_ns: int, key: str, payload: bytes, attachment: bytes | None = None
    ) -> None:
        self.latest_ns = max(self.latest_ns, received_ns)
        rel = topics.relative(self.swarm, key)
        topic = "/" + rel
        pub_ns = received_ns
        if attachment is not None and len(attachment) == 8:
            pub_ns = int.from_bytes(attachment, "little")
        kind = self.kinds.get(rel)
        if kind is None:  # once per key: the registry's patterns are not matched per sample
            kind = self.kinds[rel] = next(
                ((t, s) for pattern, t, s in self.known if pattern.fullmatch(rel)), ("", None)
            )
        template, schema = kind
        if schema is None:  # a topic this recorder does not know: JSON if it parses, else raw
            try:
                json.loads(payload)
                cid = self._json_channel(topic, "cvt_swarm.Other")
            except (ValueError, UnicodeDecodeError):
                cid = self._channel(topic, "cvt_swarm.Raw", "application/octet-stream", "", b"")
            self._write(cid, topic, payload, received_ns, pub_ns)
            return
        cid = self._channel(
            topic, schema.name, schema.message_encoding, schema.encoding, schema.data
        )
        self._write(cid, topic, payload, received_ns, pub_ns)
        decode = _DECODERS.get(template)
        if decode is not None:
            try:
                mirror, obj = decode(key, payload, attachment)
                data = dumps(obj)
            except ValueError:  # WireError, truth errors, a non-finite value
                self.malformed[topic] += 1
            else:
                dtopic = topic + "/decoded"
                self._write(self._json_channel(dtopic, mirror), dtopic, data, received_ns, pub_ns)
                if self.derived and mirror == "cvt_swarm.decoded.Batch":  # heard at step + 1
                    pairs = ((obj["receiver"], j) for j in obj["senders"])
                    self.heard.setdefault(obj["step"] + 1, set()).update(pairs)
        if self.derived:
            try:
                self.derivation.on_sample(topic, payload, received_ns / 1e9)
            except Exception as exc:  # the metrics must never stop the recording
                self._derived_failed(exc)

    def on_alive(self, received_ns: int, key: str, deleted: bool) -> None:
        self.latest_ns = max(self.latest_ns, received_ns)
        parsed = topics.alive_of(key)
        role, index = parsed if parsed is not None else ("", -1)
        obj = {"key": key, "role": role, "id": index, "alive": not deleted}
        self._write(
            self._json_channel("/alive", "cvt_swarm.Alive"),
            "/alive",
            dumps(obj),
            received_ns,
            received_ns,
        )
        if self.derived:
            self.derivation.on_alive(key, not deleted, received_ns / 1e9)

    # -- derived metrics and scenes

    @property
    def monitor(self) -> Any:
        return self.derivation.monitor

    def _derived_failed(self, exc: Exception) -> None:
        self.derived_error = f"{type(exc).__name__}: {exc}"
        self.derived = False
        self.derivation = self._derivation()

    def _derivation(self) -> Derivation:
        """Rows from the samples; each written as it comes, none kept (run_record.NoRecord)."""
        return Derivation(run=self.run, keep_rows=False)

    def poll_derived(self, now_s: float | None = None) -> None:
        """Rows the data so far completes, stamped with the receive time of the latest sample
        (the one that completed them), so the channels' log times never go back.  The clock
        (``now_s``, seconds since the epoch) is by default that receive time: called after
        every sample, as ``swarm gs report`` replays the file, it takes the same rows, also in
        realtime, where a row is due every T, and however far behind this process runs."""
        if not self.derived or self.monitor is None:
            return
        now_ns = self.latest_ns
        try:
            rows = self.derivation.poll(self.latest_ns / 1e9 if now_s is None else now_s)
            for row in rows:
                obj = {c: _jsonable(row.metrics[c]) for c in METRIC_COLUMNS if c in row.metrics}
                obj["live"] = list(row.live)
                self._derived("/derived/metrics", dumps(obj), now_ns)
                self._scene(row, row.positions[list(row.live)], now_ns)
        except Exception as exc:
            self._derived_failed(exc)

    def _scene(self, row: Any, positions: Any, now_ns: int) -> None:
        from groundstation.record.scene import SCHEMA, scene_updates

        spec = self.monitor.spec
        region = spec.mission.trajectory.vertices_at(row.true_sigma)
        heard = self.heard.pop(row.step, set())
        for k in [k for k in self.heard if k < row.step]:  # steps that got no row
            del self.heard[k]
        scenes = scene_updates(
            now_ns,
            row.step,
            row.live,
            positions,
            row.cells,
            region,
            spec.mission.params.r,
            spec.scale_m,
            heard,
        )
        for topic, update in scenes.items():
            cid = self._channel(topic, SCHEMA.name, SCHEMA.encoding, SCHEMA.encoding, SCHEMA.data)
            self._write(cid, topic, update.encode(), now_ns, now_ns)
            if self.live is not None:
                self.live.log(topic, update, now_ns)

    def _derived(self, topic: str, data: bytes, now_ns: int) -> None:
        self._write(self._json_channel(topic, "cvt_swarm.Metrics"), topic, data, now_ns, now_ns)
        if self.live is not None:
            self.live.log(topic, data, now_ns)

    # -- output

    def mark_gap(self, previous: str, since_unix_s: float) -> None:
        """This file continues ``previous``, whose recorder died: nothing was recorded from
        ``since_unix_s`` until now.  A message on ``/recorder/gap`` (what a viewer shows on
        the timeline) and the metadata ``gap`` (what a script reads first)."""
        now_ns = time.time_ns()
        gap = {"previous": previous, "since_unix_s": since_unix_s, "until_unix_s": now_ns / 1e9}
        self.writer.add_metadata("gap", {k: str(v) for k, v in gap.items()})
        cid = self._json_channel("/recorder/gap", "cvt_swarm.RecorderGap")
        self._write(cid, "/recorder/gap", dumps(gap), now_ns, now_ns)

    def maybe_flush(self, now_s: float, dropped: int = 0, queue_limit: int = 0) -> None:
        """Every :data:`FLUSH_S` of the monotonic ``now_s``: the counters on
        ``/recorder/stats`` (``dropped``: samples the full queue turned away), then the chunk
        in progress closed and written out, so a SIGKILL loses at most that much."""
        if now_s - self.last_flush < FLUSH_S:
            return
        if self.dirty or dropped != self.dropped:
            self.dropped = dropped
            stats = {
                "messages": self.messages,
                "dropped": dropped,
                "undecodable": sum(self.malformed.values()),
                "queue_limit": queue_limit,
            }
            now_ns = time.time_ns()
            cid = self._json_channel("/recorder/stats", "cvt_swarm.RecorderStats")
            self._write(cid, "/recorder/stats", dumps(stats), now_ns, now_ns)
            self.writer.flush()
            self.dirty = False
        self.last_flush = now_s

    def finish(self) -> None:
        self.writer.add_metadata(
            "recorder",
            {
                "messages": str(self.messages),
                "dropped": str(self.dropped),
            },
        )
        self.writer.finish()


def _jsonable(value: Any) -> Any:
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return int(value)
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


# ----------------------------------------------------------------------------------------
# the process


class _Stop(Exception):
    pass


def wait_ready(
    session: zenoh.Session,
    swarm: str,
    timeout_s: float,
    still_running: Callable[[], bool] = lambda: True,
) -> bool:
    """Whether a recorder of this swarm has declared it is subscribed, within the timeout
    (and while ``still_running()``)."""
    key = topics.alive(swarm, READY_ROLE, 0)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and still_running():
        replies = session.liveliness().get(key, timeout=0.5)
        if any(r.ok is not None for r in replies):
            return True
        time.sleep(0.05)
    return False


def record(
    path: Path,
    swarm: str,
    session_factory: Callable[[], zenoh.Session],
    stop: threading.Event,
    log: Callable[[str], None],
    derived: bool = True,
    run_meta: dict[str, str] | None = None,
    live: tuple[str, int] | None = None,
    gap: tuple[str, float] | None = None,
) -> Recorder:
    """Record until ``stop`` is set; the file is finished on return (also on errors).
    ``live``: (host, port) of a Foxglove WebSocket server for the derived channels.
    ``gap``: (previous file, since when) when this file continues a dead recorder's."""
    try:
        stream = path.open("wb")
    except OSError as exc:
        raise UsageError(f"{path}: cannot write: {exc.strerror or exc}") from exc
    try:
        rec = Recorder(stream, swarm, derived=derived, run_meta=run_meta)
        rec.derivation.joined = gap is not None
    except ValueError as exc:  # a bad --meta value
        stream.close()
        raise UsageError(f"--meta: {exc}") from None
    q = WakeQueue(QUEUE_LIMIT)
    session = None
    keep: list[Any] = []
    try:
        if live is not None:
            try:
                rec.live = LiveView(*live, f"cvt-swarm {swarm}", schema_bytes("cvt_swarm.Metrics"))
            except LiveError as exc:
                raise UsageError(str(exc)) from None
            log(f"recorder: Foxglove live view on {rec.live.url}")
        session = session_factory()
        keep.append(session.declare_subscriber(topics.everything(swarm), sample_callback(q, "s")))
        keep.append(
            session.liveliness().declare_subscriber(
                topics.alive_any(swarm), sample_callback(q, "alive"), history=True
            )
        )
        got = sample_callback(q, "s")
        session.get(topics.mission(swarm), lambda reply: reply.ok is not None and got(reply.ok))
        keep.append(session.liveliness().declare_token(topics.alive(swarm, READY_ROLE, 0)))
        if gap is not None:  # recording again from here
            rec.mark_gap(*gap)
        log(f"recorder: recording swarm {swarm} to {path}")
        cpu_start_s = time.process_time()

        def take() -> None:
            # the flush is due on the wall clock, also in the middle of a long drain (under
            # load a drain is seconds of input: waiting for its end lost that much on SIGKILL)
            for event in q.drain():
                if event.kind == "alive":
                    rec.on_alive(event.received_ns, event.key, event.deleted)
                else:
                    rec.on_sample(event.received_ns, event.key, event.payload, event.attachment)
                rec.poll_derived()
                rec.maybe_flush(time.monotonic(), q.dropped, QUEUE_LIMIT)
            rec.maybe_flush(time.monotonic(), q.dropped, QUEUE_LIMIT)

        while not stop.is_set():
            q.wait(FLUSH_S / 2)
            take()
        for entity in reversed(keep):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        keep.clear()
        take()
        rec.dropped = q.dropped
        rec.cpu_s = time.process_time() - cpu_start_s
    finally:
        for entity in reversed(keep):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        rec.finish()
        stream.close()
        if rec.live is not None:
            rec.live.stop()
        if session is not None:
            with contextlib.suppress(zenoh.ZError):
                session.close()
        q.close()
    return rec


# ----------------------------------------------------------------------------------------
# recovery


@dataclass(frozen=True)
class Recovered:
    messages: int
    channels: int
    complete: bool  #: the whole data section was read (nothing was lost)
    stopped_by: str  #: why reading stopped early ("" when complete)


def open_mcap(path: Path) -> IO[bytes]:
    """``path`` opened for reading (UsageError if it cannot be)."""
    try:
        return path.open("rb")
    except OSError as exc:
        raise UsageError(f"{path}: cannot read: {exc.strerror or exc}") from exc


def mcap_records(fin: IO[bytes], path: Path) -> Iterator[Any]:
    """The records of an MCAP stream after its header (UsageError if it is not MCAP at all),
    chunks expanded, CRCs checked; a cut or corrupt tail raises when iteration reaches it."""
    size = path.stat().st_size
    records = StreamReader(fin, validate_crcs=True, record_size_limit=max(size, 1)).records
    try:
        next(records)  # the header
    except InvalidMagic:
        raise UsageError(f"{path}: not an MCAP file (bad magic)") from None
    except (McapError, ValueError, EOFError) as exc:
        raise UsageError(f"{path}: not an MCAP file ({str(exc) or 'too short'})") from exc
    except StopIteration:
        raise UsageError(f"{path}: not an MCAP file (no records)") from None
    return records


def recover(src: Path, dst: Path) -> Recovered:
    """Write every readable message of ``src`` (possibly truncated) to ``dst`` as a complete,
    indexed MCAP file.  A chunk cut short is dropped whole.  Raises UsageError when ``src`` is
    not an MCAP file at all."""
    if src.resolve() == dst.resolve():
        raise UsageError(f"{dst}: the output must not be the input")
    fin = open_mcap(src)
    with fin:
        records = mcap_records(fin, src)
        try:
            fout = dst.open("wb")
        except OSError as exc:
            raise UsageError(f"{dst}: cannot write: {exc.strerror or exc}") from exc
        with fout:
            writer = Writer(fout, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD,
                            index_types=INDEXES)  # fmt: skip
            writer.start(profile="", library="cvt-swarm recover")
            schema_ids: dict[int, int] = {}
            channel_ids: dict[int, int] = {}
            messages = 0
            complete = False
            stopped_by = ""
            try:
                for record_ in records:
                    if isinstance(record_, Schema) and record_.id not in schema_ids:
                        schema_ids[record_.id] = writer.register_schema(
                            record_.name, record_.encoding, record_.data
                        )
                    elif isinstance(record_, Channel) and record_.id not in channel_ids:
                        channel_ids[record_.id] = writer.register_channel(
                            record_.topic,
                            record_.message_encoding,
                            schema_ids.get(record_.schema_id, 0),
                            dict(record_.metadata),
                        )
                    elif isinstance(record_, Message) and record_.channel_id in channel_ids:
                        writer.add_message(
                            channel_ids[record_.channel_id],
                            record_.log_time,
                            record_.data,
                            record_.publish_time,
                            record_.sequence,
                        )
                        messages += 1
                    elif isinstance(record_, Metadata):
                        writer.add_metadata(record_.name, dict(record_.metadata))
                    elif isinstance(record_, DataEnd | Footer):
                        complete = True
                        break
            except (McapError, ValueError, EOFError) as exc:  # truncated or corrupt tail
                stopped_by = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            except Exception as exc:  # zstd on a corrupt chunk, struct errors
                stopped_by = f"{type(exc).__name__}: {exc}"
            writer.finish()
    return Recovered(messages, len(channel_ids), complete, stopped_by)


# ----------------------------------------------------------------------------------------
# command line


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="swarm gs", description="ground station: recording")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    rec = sub.add_parser("record", help="record every topic of a swarm into an MCAP file")
    rec.add_argument("file", type=Path, help="the MCAP file to write")
    rec.add_argument("--swarm", default="default", help="swarm id <s> (default 'default')")
    rec.add_argument(
        "--no-derived", action="store_true", help="no /derived/metrics and /scene channels"
    )
    rec.add_argument(
        "--live",
        type=int,
        metavar="PORT",
        help="also serve the scene and metrics channels live (Foxglove WebSocket; 0: any port)",
    )
    rec.add_argument("--live-host", default="127.0.0.1", help="the live server's address")
    rec.add_argument(
        "--meta",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="run settings for the MCAP metadata 'run' (scenario, seed, max_steps, ...)",
    )
    rec.add_argument(
        "--continues",
        metavar="FILE",
        help="this file continues FILE, whose recorder died: mark the gap (/recorder/gap)",
    )
    rec.add_argument(
        "--gap-since",
        type=float,
        metavar="UNIX_S",
        help="with --continues: when FILE's recording ended (default: FILE's last change)",
    )
    add_zenoh_args(rec)
    rcv = sub.add_parser("recover", help="rewrite a truncated MCAP file as a complete one")
    rcv.add_argument("input", type=Path)
    rcv.add_argument("output", type=Path)
    return p


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    supervised()  # first: die with swarm up, at its niceness
    try:
        args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
        if args.command == "recover":
            result = recover(args.input, args.output)
            state = "complete" if result.complete else f"truncated ({result.stopped_by})"
            _log(
                f"recover: {result.messages} messages on {result.channels} channels "
                f"-> {args.output}; input {state}"
            )
            return 0
        if not SWARM_ID.fullmatch(args.swarm):
            raise UsageError(f"--swarm: not a valid swarm id: {args.swarm!r}")
        meta = dict(_key_value(text) for text in args.meta)
        if args.live is not None and not 0 <= args.live <= 65535:
            raise UsageError(f"--live: not a port: {args.live}")
        if args.live is not None and args.no_derived:
            raise UsageError("--live serves the derived channels: not with --no-derived")
        live = None if args.live is None else (args.live_host, args.live)
        gap = _gap(args.continues, args.gap_since)
        options = options_from_args(args)  # after the flags of its own: those are named first
        return _run_record(args.file, args.swarm, options, not args.no_derived, meta, live, gap)
    except (UsageError, ZenohSetupError) as exc:
        print(f"swarm gs: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def _gap(continues: str | None, since: float | None) -> tuple[str, float] | None:
    if continues is None:
        if since is not None:
            raise UsageError("--gap-since: only with --continues FILE")
        return None
    if since is None:
        try:  # the dead recorder's last flush is its file's last change
            since = os.stat(continues).st_mtime
        except OSError as exc:
            raise UsageError(f"--continues: {continues}: {exc.strerror or exc}") from None
    if not math.isfinite(since):
        raise UsageError(f"--gap-since: not a time: {since}")
    return continues, since


def _key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise UsageError(f"--meta: expected KEY=VALUE, got {text!r}")
    return key, value


def _run_record(
    path: Path,
    swarm: str,
    options: Any,
    derived: bool,
    meta: dict[str, str],
    live: tuple[str, int] | None,
    gap: tuple[str, float] | None = None,
) -> int:
    stop = threading.Event()
    opened = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()
        if not opened.is_set():  # still waiting for a router: nothing to drain
            raise _Stop

    def factory() -> zenoh.Session:
        session = open_session(options, _log)
        opened.set()
        return session

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        rec = record(path, swarm, factory, stop, _log, derived, meta, live, gap)
    except _Stop:
        _log(f"recorder: stopped before connecting; {path} finished empty")
        return 0
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    extra = f"; derived metrics off: {rec.derived_error}" if rec.derived_error else ""
    _log(
        f"recorder: {rec.messages} messages, {rec.bytes_in} payload bytes on "
        f"{len(rec.channels)} channels; {rec.dropped} dropped (queue full); "
        f"{sum(rec.malformed.values())} undecodable, "
        f"{sum(rec.derivation.malformed.values())} unusable for the metrics; "
        f"{rec.cpu_s:.2f} s CPU while recording{extra}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
