"""The swarm across network hosts (``swarm up --hosts netns``, docs/lab.md) beside loopback.

For each N, three realtime runs of ``bench/patrol.toml`` at period T, figures as in
``bench/bench_realtime.py`` (deadlines met, tx -> rx latency through router and relay, CPU
per role, the mission's outcome):

* ``loopback``: every process on this host's loopback (``swarm up`` as usual);
* ``netns``: every robot its own namespace and address, the ground processes in another,
  no impairment;
* ``netns lossy``: the same with ``--link-loss 0.05 --link-delay-ms 20 --link-jitter-ms 5``
  on every robot link (each way: a round trip is about 40 ms);
* ``netns loss``, ``netns delay``: the loss alone, the delay and jitter alone (not by default).

Needs root.  Topology: robots as clients of one router in the ground host (the only one the
lab runs; docs/deploy-hosts.md).

    sudo python bench/bench_lab.py                 # N = 20, T = 0.1 s, 150 steps
    sudo python bench/bench_lab.py --scan 10,20 --steps 100
"""

from __future__ import annotations

import argparse
import os
import sys

from bench_realtime import SCENARIO, print_realtime, realtime  # beside this file

LOSSY = ("--link-loss", "0.05", "--link-delay-ms", "20", "--link-jitter-ms", "5")
LAB = ("--hosts", "netns", "--insecure-plain-tcp")  # no TLS in the lab yet (docs/lab.md)
CASES = {
    "loopback": (),
    "netns": LAB,
    "netns lossy": (*LAB, *LOSSY),
    "netns loss": (*LAB, *LOSSY[:2]),  # which of the two costs the latency
    "netns delay": (*LAB, *LOSSY[2:]),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scan", default="20", help="comma list of N")
    parser.add_argument("--period-s", type=float, default=0.1)
    parser.add_argument("--steps", type=int, default=150, help="realtime steps per run")
    parser.add_argument(
        "--cases", default="loopback,netns,netns lossy", help=f"of {', '.join(CASES)}"
    )
    args = parser.parse_args(argv)
    if os.geteuid() != 0:
        print("bench_lab: the network lab needs root", file=sys.stderr)
        return 2
    print(f"machine: {os.cpu_count()} cores; scenario {SCENARIO.name}; T = {args.period_s} s")
    for n in [int(x) for x in args.scan.split(",") if x]:
        for case in [c.strip() for c in args.cases.split(",") if c.strip()]:
            extra = CASES[case]
            print_realtime(
                f"N={n:3d} {case:12s}",
                lambda n=n, extra=extra: realtime(n, args.period_s, args.steps, extra),
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
