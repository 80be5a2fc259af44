"""How fast a teleoperated waypoint crosses the swarm through its own radio links.

``swarm up corridor -n N --wait-start`` (lockstep), paused at the start; the new waypoint is
given (``swarm gs waypoint add --to T``) to the robot T farthest in hops from the others
(range r on the deployment positions); every agent logs the step at which it adopted the
revision.  Prints, per hop distance from T, how many robots and how many steps after T they
had it, and the operator's wall time for the acknowledged command; then aborts the run.

    python bench/bench_flood.py [-n 30]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from groundstation.launch.up import DEFAULT_RANGE_M
from netsim.sim.metrics import hop_counts

ROOT = Path(__file__).resolve().parent.parent


def swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "groundstation.cli", *args]


def gs(s: str, endpoint: str, *args: str) -> subprocess.CompletedProcess:
    argv = swarm(
        "gs", *args, "--swarm", s, "--connect", endpoint, "--insecure-plain-tcp", "--timeout", "60"
    )
    return subprocess.run(argv, capture_output=True, text=True, cwd=ROOT)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-n", type=int, default=30)
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-flood-"))
    s = "benchflood"
    up = subprocess.Popen(
        swarm("up", "corridor", "-n", str(args.n), "--no-fault", "--wait-start", "--swarm", s,
              "--insecure-plain-tcp", "--log-dir", str(tmp / "logs")),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )  # fmt: skip
    try:
        ready = tmp / "logs" / "router-ready.json"  # the port the router chose
        while not ready.exists():
            time.sleep(0.2)
        endpoint = json.loads(ready.read_text())["listen"][0]
        while gs(s, endpoint, "waypoint", "list").returncode != 0:
            time.sleep(0.5)
        while json.loads(gs(s, endpoint, "status", "--once", "--json").stdout)["alive"] < args.n:
            time.sleep(0.5)
        gs(s, endpoint, "pause")
        gs(s, endpoint, "start")
        positions = np.array(json.loads((tmp / "logs" / "positions.json").read_text()))
        hops = hop_counts(positions, DEFAULT_RANGE_M).tolist()
        target = int(np.argmax([max(h) for h in hops]))
        t0 = time.monotonic()
        done = gs(s, endpoint, "waypoint", "add", "2.9", "4.2", "--to", str(target))
        wall = time.monotonic() - t0
        print(done.stdout.strip())
        adopted = {}
        for i in range(args.n):
            log = (tmp / "logs" / f"agent-{i}.log").read_text()
            m = re.search(r"waypoints: revision 1 .* at step (\d+)", log)
            if m:
                adopted[i] = int(m.group(1))
        by_hop: dict[int, list[int]] = defaultdict(list)
        for i, k in adopted.items():
            by_hop[hops[target][i]].append(k - adopted[target])
        print(f"n = {args.n}, lockstep, paused on waypoint 0; target robot {target}, "
              f"{max(hops[target])} hops to the farthest; acknowledged by all in {wall:.1f} s "
              "(CLI start included)")  # fmt: skip
        print("hops from target | robots | steps after the target had it (min..max)")
        for h in sorted(by_hop):
            ks = by_hop[h]
            print(f"{h:16d} | {len(ks):6d} | {min(ks)}..{max(ks)}")
        print(f"robots without it: {sorted(set(range(args.n)) - set(adopted))}")
        gs(s, endpoint, "abort")
        up.wait(timeout=120)
    finally:
        if up.poll() is None:
            up.terminate()
            up.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
