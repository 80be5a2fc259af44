"""The whole test suite while two CPU-bound processes run (issue 11's stress target).

``make stress`` (or ``python bench/stress.py [--runs 3] [pytest args...]``): starts two busy
loops (each a Python process spinning on one core), runs ``python -m pytest`` with whatever
arguments follow, stops the loops (by their pids) and prints one line per run: its exit code
and wall time.  Exit code: 0 when every run passed, else the first failing run's.  On a
two-core machine the suite then gets what the two loops leave it: every test must stay green
with no slack (no timed assertion, no tight timeout).  It takes about 15 minutes a run.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUSY = "while True:\n    pass\n"  #: one core, flat out, until killed


def run_once(pytest_args: list[str]) -> tuple[int, float]:
    """One suite run beside two busy loops: (pytest's exit code, wall seconds)."""
    loops = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(2)]
    t0 = time.monotonic()
    try:
        code = subprocess.call([sys.executable, "-m", "pytest", *pytest_args], cwd=ROOT)
    finally:
        for loop in loops:
            os.kill(loop.pid, signal.SIGKILL)
            loop.wait()
    return code, time.monotonic() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1, help="runs in a row (issue 11: 3)")
    args, pytest_args = parser.parse_known_args(argv)
    if args.runs < 1:
        print("stress: --runs must be >= 1", file=sys.stderr)
        return 2
    first_failure = 0
    for k in range(1, args.runs + 1):
        code, wall_s = run_once(pytest_args)
        print(f"stress: run {k}/{args.runs}: pytest exit {code}, {wall_s:.0f} s beside 2 busy "
              f"loops", flush=True)  # fmt: skip
        first_failure = first_failure or code
    return first_failure


if __name__ == "__main__":
    sys.exit(main())
