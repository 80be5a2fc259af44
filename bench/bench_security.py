"""The cost of security: ``swarm up`` with and without TLS + access control + MAVLink signing.

Runs the same missions secure (the default: mutual TLS, the router's access control, a
signing key per vehicle) and ``--insecure-plain-tcp``, alternating the two modes over
``--reps`` repetitions (secure first in odd repetitions, insecure first in even ones, so a
drift of the machine's load falls on both alike), and reports per mode the median over the
repetitions and their spread (min..max) of:

* tx -> rx latency (through the router and the relay: two TLS hops when secure), the
  median and p99 of each realtime run;
* CPU per agent process (cores, mean over agents) and the router's, from the realtime run;
* the realtime deadlines met;
* lockstep steps per second (paced), where every step waits for every message.

It prints the machine's load average (``/proc/loadavg``) before and after, since on a shared
machine the load moves the figures more than the mode does.

    python bench/bench_security.py                  # N = 5, T = 0.1 s, 100 steps, 3 reps
    python bench/bench_security.py -n 20 --steps 200 --reps 5
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench_realtime import lockstep, realtime  # the same runs and measurements

MODES = {"secure": (), "insecure": ("--insecure-plain-tcp",)}

#: (column, unit, format, the figure of one run)
FIGURES: list[tuple[str, str, str, Callable[[dict[str, Any], int], float]]] = [
    ("latency median", "ms", ".2f", lambda r, n: (r["latency_ms"] or {}).get("median", 0.0)),
    ("latency p99", "ms", ".2f", lambda r, n: (r["latency_ms"] or {}).get("p99", 0.0)),
    ("CPU per agent", "cores", ".3f", lambda r, n: r["cpu_cores"].get("agent", 0.0) / n),
    ("router CPU", "cores", ".3f", lambda r, n: r["cpu_cores"].get("router", 0.0)),
    ("deadlines met", "%", ".1f", lambda r, n: 100.0 * r["deadline_met"]),
]


def loadavg() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def order(rep: int) -> list[str]:
    """Secure first in odd repetitions (1, 3, ...), insecure first in even ones."""
    modes = list(MODES)
    return modes if rep % 2 else modes[::-1]


def spread(values: list[float], fmt: str) -> str:
    """``median (min..max)``."""
    med = statistics.median(values)
    return f"{med:{fmt}} ({min(values):{fmt}}..{max(values):{fmt}})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=5, help="robots")
    parser.add_argument("--period-s", type=float, default=0.1)
    parser.add_argument("--steps", type=int, default=100, help="realtime steps per run")
    parser.add_argument("--reps", type=int, default=3, help="repetitions of each mode")
    parser.add_argument("--lockstep-n", type=int, default=5, help="0 to skip")
    args = parser.parse_args(argv)
    if args.reps < 1 or args.n < 1:
        parser.error("-n and --reps must be at least 1")
    print(f"$ python bench/bench_security.py {' '.join(argv or sys.argv[1:])}".rstrip())
    print(f"machine: {os.cpu_count()} cores; N = {args.n}; T = {args.period_s} s; "
          f"{args.steps} realtime steps; {args.reps} repetitions; lockstep N = {args.lockstep_n}")
    print(f"load average before: {loadavg()}", flush=True)
    runs: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    paced: dict[str, list[float]] = {m: [] for m in MODES}
    for rep in range(1, args.reps + 1):
        for mode in order(rep):
            r = realtime(args.n, args.period_s, args.steps, MODES[mode])
            runs[mode].append(r)
            line = ", ".join(f"{name} {get(r, args.n):{fmt}} {unit}"
                             for name, unit, fmt, get in FIGURES)  # fmt: skip
            if args.lockstep_n:
                ls = lockstep(args.lockstep_n, True, MODES[mode])
                paced[mode].append(ls["steps_per_s"])
                line += f", lockstep {ls['steps_per_s']:.1f} steps/s"
            print(f"rep {rep} {mode:8s}: {line} (load {loadavg()})", flush=True)
    print(f"load average after: {loadavg()}")
    print("median (min..max) over the repetitions:")
    header = ["mode", *(f"{name} [{unit}]" for name, unit, _, _ in FIGURES)]
    if args.lockstep_n:
        header.append(f"lockstep N = {args.lockstep_n} [steps/s]")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for mode in MODES:
        cells = [spread([get(r, args.n) for r in runs[mode]], fmt) for _, _, fmt, get in FIGURES]
        if args.lockstep_n:
            cells.append(spread(paced[mode], ".1f"))
        print(f"| {mode} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
