"""The cost of security: ``swarm up`` with and without TLS + access control + MAVLink signing.

Runs the same missions twice, secure (the default: mutual TLS, the router's access control,
a signing key per vehicle) and ``--insecure-plain-tcp``, and reports per agent:

* tx -> rx latency (through the router and the relay: two TLS hops when secure), median
  and p99, from the realtime run;
* CPU per agent process (cores, mean over agents) and the router's, from the realtime run;
* lockstep steps per second (paced), where every step waits for every message.

    python bench/bench_security.py                  # N = 5, T = 0.1 s, 100 steps
    python bench/bench_security.py -n 20 --steps 200
"""

from __future__ import annotations

import argparse
import os
import sys

from bench_realtime import lockstep, realtime  # the same runs and measurements

MODES = {"secure": (), "insecure": ("--insecure-plain-tcp",)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=5, help="robots")
    parser.add_argument("--period-s", type=float, default=0.1)
    parser.add_argument("--steps", type=int, default=100, help="realtime steps per run")
    parser.add_argument("--lockstep-n", type=int, default=10, help="0 to skip")
    args = parser.parse_args(argv)
    print(f"machine: {os.cpu_count()} cores; N = {args.n}; T = {args.period_s} s")
    for mode, extra in MODES.items():
        r = realtime(args.n, args.period_s, args.steps, extra)
        lat = r["latency_ms"] or {}
        cores = r["cpu_cores"]
        print(
            f"{mode:8s} realtime: tx->rx latency median {lat.get('median', float('nan')):.2f} "
            f"ms p99 {lat.get('p99', float('nan')):.2f} ms | CPU per agent "
            f"{cores.get('agent', 0.0) / args.n:.3f} cores, router "
            f"{cores.get('router', 0.0):.3f} | deadline met {100 * r['deadline_met']:.1f}% | "
            f"RSS/agent {r['rss_mb_per_agent']:.0f} MB | mission {r['mission']}",
            flush=True,
        )
    if args.lockstep_n:
        for mode, extra in MODES.items():
            r = lockstep(args.lockstep_n, True, extra)
            print(
                f"{mode:8s} lockstep N={args.lockstep_n}: {r['steps_per_s']:.1f} steps/s "
                f"({r['steps']} steps; success {r['success']})",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
