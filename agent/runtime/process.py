"""What every long-running process of ours does the same way at start-up."""

from __future__ import annotations

import ctypes
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, MutableMapping
from pathlib import Path
from types import FrameType
from typing import Any

#: set by a supervisor (``swarm up``) in a child's environment: the supervisor's pid, and the
#: child's niceness; :func:`supervised` acts on them in the child's own main
PARENT_PID_ENV = "SWARM_SUPERVISOR_PID"
NICE_ENV = "SWARM_NICE"
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
#: how long a child whose supervisor died has for its own clean shutdown (the SIGTERM's)
#: before it ends itself: a Zenoh close waiting on a router that died with the supervisor
#: must not keep it alive
ORPHAN_GRACE_S = 5.0
ORPHAN_EXIT_CODE = 143  # what a SIGTERM that ended us would have said (128 + 15)


def supervised_env(nice: int = 0) -> dict[str, str]:
    """What a supervisor adds to a child's environment (read by :func:`supervised`)."""
    return {PARENT_PID_ENV: str(os.getpid()), **({NICE_ENV: str(nice)} if nice else {})}


def supervised(environ: MutableMapping[str, str] = os.environ) -> None:
    """The first thing every process entry point does.  Started by a supervisor (its pid in
    ``SWARM_SUPERVISOR_PID``): ask the kernel for SIGTERM when the supervisor dies
    (PR_SET_PDEATHSIG, in this process's own main: no ``preexec_fn`` between fork and exec,
    which Python documents as unsafe once threads exist), then check that it is still our
    parent (it may have died before we asked: then we leave now), then lower our priority
    by ``SWARM_NICE``.  Both variables are removed, so our own children are not bound to it.
    Without them (a process started by hand) nothing changes.  The SIGTERM starts a clean
    shutdown, which a thread bounds: :data:`ORPHAN_GRACE_S` after the supervisor is gone,
    the process ends at once (``os._exit``), whatever its main thread is waiting for."""
    parent = environ.pop(PARENT_PID_ENV, None)
    nice = environ.pop(NICE_ENV, None)
    if parent is not None:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # not Linux: no parent-death signal to ask for
            pass
        if str(os.getppid()) != parent:
            sys.exit(f"{os.path.basename(sys.argv[0])}: its supervisor (pid {parent}) is gone")
        threading.Thread(
            target=_end_when_orphaned, args=(int(parent),), name="orphan-watch", daemon=True
        ).start()
    if nice:
        os.nice(int(nice))


def _end_when_orphaned(parent: int, poll_s: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(poll_s)
    time.sleep(ORPHAN_GRACE_S)
    print(f"{os.path.basename(sys.argv[0])}: still here {ORPHAN_GRACE_S:g} s after its"
          f" supervisor (pid {parent}) died: ending now", file=sys.stderr, flush=True)  # fmt: skip
    os._exit(ORPHAN_EXIT_CODE)


def report_to_supervisor(path: Path, doc: dict[str, Any]) -> None:
    """Tell the supervisor something: ``doc`` as JSON in ``path``, whole or not at all
    (written aside, then renamed).  What this process bound (ports, endpoints), so the one
    who binds a port is the one who chooses it and nobody has to guess a free one; or its
    last counters as it ends, which a message sent just before the session closes does not
    carry for certain (the relay's ``--stats-out``)."""
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(doc))
    os.replace(part, path)


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def sigterm_as_interrupt() -> None:
    """Make SIGTERM end the process the way Ctrl-C does (KeyboardInterrupt), so the same
    ``finally`` blocks close sessions and sockets either way."""
    signal.signal(signal.SIGTERM, _interrupt)


def stderr_log(prefix: str) -> Callable[[str], None]:
    """A log function writing ``prefix [elapsed s]: text`` lines to stderr."""
    t0 = time.monotonic()

    def log(text: str) -> None:
        print(f"{prefix} [{time.monotonic() - t0:7.3f}s]: {text}", file=sys.stderr, flush=True)

    return log
