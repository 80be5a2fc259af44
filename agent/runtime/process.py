"""What every long-running process of ours does the same way at start-up."""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from types import FrameType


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
