"""Hand-off from Zenoh's threads to a process's own loop.

Zenoh runs callbacks on its own threads; a callback that blocks or calls back into Zenoh
stalls the session.  So every callback here does one thing: copy the sample into an
:class:`Event` and put it on a :class:`WakeQueue`.  The queue also writes one byte to a
self-pipe, so the owning loop can ``select`` on the pipe together with other descriptors (the
MAVLink socket) and wake at once for either.
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import zenoh

#: events a long-running process's loop lets queue before it drops the newest (counted, see
#: :class:`WakeQueue`): a loop that falls this far behind loses input, not its memory (a
#: backlog stays resident after it is drained, about 10 KB a sample,
#: ``bench/bench_burst_memory.py``; docs/failures.md "Memory").  Each loop keeps the kinds that
#: nothing sends again.
EVENT_LIMIT = 5_000


class Declared(Protocol):
    """A declared Zenoh entity (subscriber, liveliness token or subscriber, queryable) that a
    process keeps alive until it undeclares it on the way out."""

    def undeclare(self) -> None: ...


@dataclass(frozen=True, slots=True)
class Event:
    """One sample (or liveliness change, or query reply) taken off a Zenoh thread."""

    kind: str  #: what the loop subscribed it as ("rx", "clock", "mission", ...)
    key: str
    payload: bytes
    attachment: bytes | None = None
    deleted: bool = False  #: a DELETE sample (a liveliness token that went away)
    received_ns: int = 0  #: time.time_ns() when the callback ran


class WakeQueue:
    """A SimpleQueue whose ``put`` also wakes a ``select`` on :meth:`fileno`.  With a ``limit``,
    an event that finds that many queued is dropped and counted in :attr:`dropped` (a loop
    that falls behind loses the newest input, not its memory: a backlog costs about 10 KB of
    resident memory per sample, kept after it is drained, ``bench/bench_burst_memory.py``),
    except the events of the kinds in ``kept`` (rare, and each one a change of state that
    no later sample repeats: liveliness)."""

    def __init__(self, limit: int | None = None, kept: frozenset[str] = frozenset()) -> None:
        self._queue: queue.SimpleQueue[Event] = queue.SimpleQueue()
        self.limit = limit
        self.kept = kept
        self.dropped = 0
        self._dropped_lock = threading.Lock()  # put runs on several Zenoh threads
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._read_fd, False)
        os.set_blocking(self._write_fd, False)

    def fileno(self) -> int:
        return self._read_fd

    def put(self, event: Event) -> None:
        full = self.limit is not None and self._queue.qsize() >= self.limit
        if full and event.kind not in self.kept:
            with self._dropped_lock:
                self.dropped += 1
            return
        self._queue.put(event)
        with contextlib.suppress(OSError):  # pipe full: the loop is already due to wake
            os.write(self._write_fd, b"\0")

    def drain(self) -> list[Event]:
        """Every queued event, oldest first, without blocking."""
        try:
            while os.read(self._read_fd, 4096):
                pass
        except (BlockingIOError, OSError):
            pass
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def wait(self, timeout_s: float, others: Sequence[Any] = ()) -> None:
        """Block until an event is queued, one of ``others`` is readable, or the timeout."""
        if not self._queue.empty():
            return
        select.select([self._read_fd, *others], [], [], max(0.0, timeout_s))

    def close(self) -> None:
        for fd in (self._read_fd, self._write_fd):
            with contextlib.suppress(OSError):
                os.close(fd)


def sample_callback(q: WakeQueue, kind: str) -> Callable[[zenoh.Sample], None]:
    """A Zenoh subscriber callback that only enqueues."""

    def callback(sample: zenoh.Sample) -> None:
        attachment = sample.attachment
        q.put(
            Event(
                kind,
                str(sample.key_expr),
                sample.payload.to_bytes(),
                attachment.to_bytes() if attachment is not None else None,
                sample.kind == zenoh.SampleKind.DELETE,
                time.time_ns(),
            )
        )

    return callback


def reply_callback(q: WakeQueue, kind: str) -> Callable[[zenoh.Reply], None]:
    """A Zenoh ``get`` callback that enqueues the OK replies (errors are ignored)."""
    on_sample = sample_callback(q, kind)

    def callback(reply: zenoh.Reply) -> None:
        ok = reply.ok
        if ok is not None:
            on_sample(ok)

    return callback
