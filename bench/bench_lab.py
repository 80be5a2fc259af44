"""The swarm across network hosts (``swarm up --hosts netns``, docs/lab.md) beside loopback,
and the three Zenoh topologies of the lab side by side.

For each N, realtime runs of ``bench/patrol.toml`` at period T, figures as in
``bench/bench_realtime.py`` (deadlines met, tx -> rx latency, CPU per role, the mission's
outcome) and, in the lab, what went on the radio: frames and bytes transmitted per step,
summed over every host's ``radio`` interface (each robot's, each router host's, and the
ground host's bridge: on a shared radio every transmission is one frame on the air).  They
are the rate over the middle half of the run (the start's TLS handshakes and declarations
left out) times T.

Cases (``--cases``):

* ``loopback``: every process on this host's loopback (``swarm up`` as usual);
* ``netns``: every robot its own namespace and address, the ground processes in another,
  no impairment;
* ``netns lossy``: the same with ``--link-loss 0.05 --link-delay-ms 20 --link-jitter-ms 5``
  on every robot link (each way: a round trip is about 40 ms);
* ``netns loss``, ``netns delay``: the loss alone, the delay and jitter alone;
* ``client``, ``peer``, ``routers``: the topologies (``--topology``; ``routers`` with two
  groups), with ``--direct`` (every robot hears every tx: the robot-to-robot traffic the
  topology routes; through the relay every message goes to the ground whatever the topology).

Needs root.

    sudo python bench/bench_lab.py                 # N = 20, T = 0.1 s, 150 steps
    sudo python bench/bench_lab.py --scan 10,20 --steps 100
    sudo python bench/bench_lab.py --scan 10 --cases client,peer,routers
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from bench_realtime import SCENARIO, descendants, print_realtime, realtime  # beside this file

LOSSY = ("--link-loss", "0.05", "--link-delay-ms", "20", "--link-jitter-ms", "5")
LAB = ("--hosts", "netns")
DIRECT = (*LAB, "--direct")
CASES = {
    "loopback": (),
    "netns": LAB,
    "netns lossy": (*LAB, *LOSSY),
    "netns loss": (*LAB, *LOSSY[:2]),  # which of the two costs the latency
    "netns delay": (*LAB, *LOSSY[2:]),
    "client": (*DIRECT, "--topology", "client"),
    "peer": (*DIRECT, "--topology", "peer"),
    "routers": (*DIRECT, "--topology", "routers", "--groups", "2"),
}


def _radio_tx(pid: int) -> tuple[int, int, int] | None:
    """(namespace inode, frames, bytes) transmitted on the ``radio`` interface of ``pid``'s
    network namespace, or None (gone, or no radio there)."""
    try:
        ino = os.stat(f"/proc/{pid}/ns/net").st_ino
        lines = Path(f"/proc/{pid}/net/dev").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        name, _, counters = line.partition(":")
        if name.strip() == "radio":
            fields = counters.split()
            return ino, int(fields[9]), int(fields[8])  # transmit packets, transmit bytes
    return None


class WireSampler(threading.Thread):
    """Every 0.5 s: the frames and bytes every lab host has transmitted on its radio so far,
    found through the processes under ``swarm up`` (a process's /proc/PID/net is its
    namespace's)."""

    def __init__(self, children: Any) -> None:
        super().__init__(daemon=True)
        self.children = children  #: () -> pids under the run
        self.stop = threading.Event()
        self.last: dict[int, tuple[int, int]] = {}  #: namespace -> (frames, bytes)
        self.series: list[tuple[float, int, int]] = []  #: (time, frames, bytes) summed

    def run(self) -> None:
        while not self.stop.wait(0.5):
            for pid in self.children():
                seen = _radio_tx(pid)
                if seen is not None:
                    self.last[seen[0]] = seen[1:]
            if self.last:
                frames = sum(f for f, _ in self.last.values())
                nbytes = sum(b for _, b in self.last.values())
                self.series.append((time.monotonic(), frames, nbytes))

    def per_step(self, period_s: float) -> tuple[float, float] | None:
        """(frames, bytes) per step over the middle half of the samples."""
        if len(self.series) < 8:
            return None
        quarter = len(self.series) // 4
        t0, f0, b0 = self.series[quarter]
        t1, f1, b1 = self.series[-1 - quarter]
        return (f1 - f0) / (t1 - t0) * period_s, (b1 - b0) / (t1 - t0) * period_s


def measured(n: int, period_s: float, steps: int, extra: tuple[str, ...]) -> dict[str, Any]:
    """One :func:`bench_realtime.realtime` run and what went on the lab's radio meanwhile."""
    me = os.getpid()
    wire = WireSampler(lambda: descendants(me))
    wire.start()
    try:
        result = realtime(n, period_s, steps, extra)
    finally:
        wire.stop.set()
    per_step = wire.per_step(period_s)
    if per_step is not None:
        frames, nbytes = per_step
        print(f"    radio: {frames:.0f} frames, {nbytes / 1000:.1f} kB per step "
              f"({frames / n:.1f} frames, {nbytes / n / 1000:.2f} kB per robot)", flush=True)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scan", default="20", help="comma list of N")
    parser.add_argument("--period-s", type=float, default=0.1)
    parser.add_argument("--steps", type=int, default=150, help="realtime steps per run")
    parser.add_argument(
        "--cases", default="loopback,netns,netns lossy", help=f"of {', '.join(CASES)}"
    )
    parser.add_argument(
        "--insecure-plain-tcp",
        action="store_true",
        help="every case without TLS, access control and signing (the figures of before TLS)",
    )
    args = parser.parse_args(argv)
    plain = ("--insecure-plain-tcp",) if args.insecure_plain_tcp else ()
    if os.geteuid() != 0:
        print("bench_lab: the network lab needs root", file=sys.stderr)
        return 2
    print(f"machine: {os.cpu_count()} cores; scenario {SCENARIO.name}; T = {args.period_s} s")
    for n in [int(x) for x in args.scan.split(",") if x]:
        for case in [c.strip() for c in args.cases.split(",") if c.strip()]:
            extra = (*CASES[case], *plain)
            print_realtime(
                f"N={n:3d} {case:12s}",
                lambda n=n, extra=extra: measured(n, args.period_s, args.steps, extra),
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
