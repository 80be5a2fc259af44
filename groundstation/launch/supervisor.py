"""The process supervisor of ``swarm up``: children in their own process groups, their logs, their
crashes, and a stop that leaves none behind.  Our own death is covered by each child: it asks
the kernel for SIGTERM when we die, and takes its niceness, itself, first thing in its main
(``agent.runtime.process.supervised``, told our pid through its environment)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from agent.runtime.process import supervised_env

__all__ = ["Child", "Supervisor"]


@dataclass
class Child:
    role: str
    index: int | None
    popen: subprocess.Popen[bytes]
    log_path: Path
    killed: bool = False  #: we SIGKILLed it on purpose (fault injection)
    argv: list[str] = field(default_factory=list)  #: as given to :meth:`Supervisor.start`
    nice: int = 0
    restarts: int = 0  #: how many times it was started again (:meth:`Supervisor.restart`)

    @property
    def name(self) -> str:
        return self.role if self.index is None else f"{self.role} {self.index}"


@dataclass
class Supervisor:
    """Starts children in their own process groups and makes sure none outlives us."""

    log_dir: Path
    log: Any
    children: list[Child] = field(default_factory=list)
    #: the host a child runs on: its argv wrapped (groundstation.launch.hosts)
    place: Callable[[str, int | None, list[str]], list[str]] = lambda role, index, argv: argv

    def start(
        self, role: str, index: int | None, argv: list[str], nice: int = 0, append: bool = False
    ) -> Child:
        name = role if index is None else f"{role}-{index}"
        log_path = self.log_dir / f"{name}.log"
        out: IO[bytes] = log_path.open("ab" if append else "wb")
        try:
            popen = subprocess.Popen(
                self.place(role, index, argv),
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group: Ctrl-C reaches only us
                env={**os.environ, **supervised_env(nice)},  # it dies with us, at this nice
            )
        finally:
            out.close()
        child = Child(role, index, popen, log_path, argv=argv, nice=nice)
        self.children.append(child)
        return child

    def restart(self, child: Child) -> Child:
        """``child`` (exited) started again with the same command line; its log is kept
        (appended to)."""
        child.killed = True  # handled: no longer a crash
        with child.log_path.open("ab") as out:
            out.write(f"--- restarted (exit code {child.popen.returncode}) ---\n".encode())
        again = self.start(child.role, child.index, child.argv, child.nice, append=True)
        again.restarts = child.restarts + 1
        return again

    def wait_ready(self, child: Child, path: Path, timeout_s: float) -> dict[str, Any] | None:
        """What ``child`` reported in ``path`` (agent.runtime.process.report_to_supervisor)
        once it did; None when it exited first or the timeout passed."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and child.popen.poll() is None:
            with contextlib.suppress(FileNotFoundError):
                doc: dict[str, Any] = json.loads(path.read_text())
                return doc
            time.sleep(0.02)
        return None

    def crashed(self) -> list[Child]:
        """Children that exited without being told to."""
        return [c for c in self.children if not c.killed and c.popen.poll() is not None]

    def kill(self, child: Child, sig: int = signal.SIGKILL) -> None:
        child.killed = True
        self._signal(child, sig)

    @staticmethod
    def _signal(child: Child, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(child.popen.pid, sig)

    def wait(self, children: Sequence[Child], timeout_s: float) -> list[Child]:
        """Wait until these have exited; returns those still running after the timeout."""
        deadline = time.monotonic() + timeout_s
        for c in children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
        return [c for c in children if c.popen.poll() is None]

    def stop_all(self, grace_s: float = 5.0) -> None:
        """SIGTERM every group (the routers last: the lab's routers per group too), then
        SIGKILL what is left; reap everything."""
        routers = [c for c in self.children if c.role == "router"]
        rest = [c for c in self.children if c.role != "router"]
        for group in (rest, routers):
            running = [c for c in group if c.popen.poll() is None]
            for c in running:
                c.killed = True
                self._signal(c, signal.SIGTERM)
            for c in self.wait(running, grace_s):
                self._signal(c, signal.SIGKILL)
        for c in self.children:  # also kill any grandchildren left in the groups
            self._signal(c, signal.SIGKILL)
            try:
                c.popen.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.log(f"{c.name} (pid {c.popen.pid}) would not die")
