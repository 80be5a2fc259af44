"""``swarm up --record FILE``: the recorder child, kept going.  A recorder that dies costs the
recording a gap, never the mission: the run goes on, and a new recorder writes the next
segment (``FILE`` -> ``STEM.1.mcap``, ``STEM.2.mcap`` ...) whose ``/recorder/gap`` message and
``gap`` metadata say which file it continues and since when nothing was recorded (the dead
recorder's last flush: at most ``groundstation.record.recorder.FLUSH_S`` before its death).
The dead segment is readable as it is (``swarm gs report``, or ``swarm gs recover`` to index
it).  After :data:`MAX_RESTARTS` the run goes on without a recorder."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from groundstation.launch.supervisor import Child, Supervisor

MAX_RESTARTS = 5  #: a recorder that keeps dying (a full disk) is given up, not the mission
READY_S = 30.0  #: the first recorder: how long ``swarm up`` waits for its subscription
STALL_S = 10.0  #: at the end: a recorder that writes nothing this long is not waited for


def segment_path(first: Path, index: int) -> Path:
    """The ``index``-th file of a recording (0: the file asked for)."""
    return first if index == 0 else first.with_name(f"{first.stem}.{index}{first.suffix}")


@dataclass
class Recording:
    """The recorder child of a run and the files it wrote."""

    first: Path
    argv: list[str]  #: the recorder's command line without the file and the gap
    sup: Supervisor
    session: zenoh.Session
    swarm: str
    log: Callable[[str], None]
    child: Child | None = None
    segments: list[Path] = field(default_factory=list)
    gaps: list[dict[str, Any]] = field(default_factory=list)

    @staticmethod
    def start(
        first: Path, argv: list[str], sup: Supervisor, session: zenoh.Session, swarm: str,
        log: Callable[[str], None],
    ) -> Recording:  # fmt: skip
        """The first recorder, subscribed before anything else starts (so the file has the
        whole run)."""
        rec = Recording(first, argv, sup, session, swarm, log)
        rec._spawn([])
        rec._wait_ready()
        return rec

    def _wait_ready(self) -> None:
        from groundstation.record.recorder import wait_ready  # mcap: only with --record

        child = self.child
        assert child is not None
        if not wait_ready(self.session, self.swarm, READY_S, lambda: child.popen.poll() is None):
            self.log(f"up: the recorder is not subscribed (see {child.log_path})")

    def _spawn(self, extra: list[str]) -> Child:
        index = len(self.segments)
        path = segment_path(self.first, index)
        self.segments.append(path)  # its log: recorder.log, then recorder-1.log ...
        argv = [*self.argv, str(path), *extra]
        self.child = self.sup.start("recorder", index or None, argv)
        return self.child

    def keep_going(self) -> None:
        """A dead recorder: the next segment, marked as continuing the last (not waited for:
        the supervision loop, and with it the paced lockstep, must not stop)."""
        child = self.child
        if child is None or child.killed or child.popen.poll() is None:
            return
        child.killed = True  # seen: not a crash of the run
        code = child.popen.returncode
        previous = self.segments[-1]
        try:  # its last flush is the file's last change
            since = os.stat(previous).st_mtime
        except OSError:
            since = time.time()
        self.gaps.append({"previous": str(previous), "exit_code": code, "since_unix_s": since})
        if len(self.gaps) > MAX_RESTARTS:
            self.child = None
            self.log(f"up: the recorder died (exit code {code}) {len(self.gaps)} times; "
                     "the run goes on without a recording")  # fmt: skip
            return
        self._spawn(["--continues", str(previous), "--gap-since", repr(since)])
        self.log(f"up: the recorder died (exit code {code}); recording again into "
                 f"{self.segments[-1]} (the gap is marked there)")  # fmt: skip

    def finish(self) -> None:
        """SIGINT: the recorder finishes its file (summary, index, footer) and exits; one
        restarted moments ago is let subscribe first (a SIGINT while it starts would leave
        no file)."""
        child = self.child
        if child is None or child.popen.poll() is not None:
            return
        self._wait_ready()
        self.sup.kill(child, signal.SIGINT)
        # it drains what it has queued, then writes the summary: on a loaded machine a long
        # backlog takes longer than any fixed wait, so it is waited for while its file grows
        path, size = self.segments[-1], -1
        while self.sup.wait([child], STALL_S):
            grown = path.stat().st_size if path.exists() else 0
            if grown == size:
                self.log(f"up: the recorder did not finish its file ({STALL_S} s without "
                         "writing)")  # fmt: skip
                return
            size = grown

    def report(self) -> dict[str, Any]:
        return {"segments": [str(p) for p in self.segments], "gaps": self.gaps}


def recorder_argv(
    swarm: str, meta: dict[str, str], live: int | None, zargs: list[str]
) -> list[str]:
    """The recorder's command line, the file and the gap left out."""
    return [
        sys.executable, "-m", "groundstation.record.recorder", "record", "--swarm", swarm,
        *(f"--meta={k}={v}" for k, v in meta.items()),
        *([] if live is None else ["--live", str(live)]), *zargs,
    ]  # fmt: skip
