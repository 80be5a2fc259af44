"""The multi-process swarm on this machine: realtime deadlines, latency, memory, throughput.

For each N it runs ``swarm up bench/patrol.toml -n N --realtime --period-s T`` (router,
vehicles, relay, N agent processes and the ground-station monitor, all on this machine) for
a fixed number of steps and reports:

* the share of agent steps that met their deadline (a step meets it when it is computed and
  published within its period; periods an agent overran entirely count as missed);
* tx -> rx latency, from the sender's publication to the receiver's Zenoh callback, median
  and p99 (through the router and the relay: two hops);
* resident memory per agent process (median over agents of each one's peak seen);
* messages per second through the relay (tx in, messages forwarded, rx batches out);
* CPU per process role over the run (where the machine's two cores go).

Then lockstep throughput: steps per second of ``swarm up ... --lockstep`` for some N, paced
(the relay waits for the monitor's ack each step: what ``swarm up`` does by default) and
unpaced (agents + relay + clock only).

    python bench/bench_realtime.py                   # N = 50 realtime, lockstep N = 10, 50
    python bench/bench_realtime.py --scan 10,20,30,40,50 --steps 150
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "bench" / "patrol.toml"
HZ = os.sysconf("SC_CLK_TCK")


def _children_by_parent() -> dict[int, list[int]]:
    """Every process's direct children, by parent pid, from one pass over /proc."""
    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parents.setdefault(int(stat.rsplit(")", 1)[1].split()[1]), []).append(int(entry))
    return parents


def _children(pid: int) -> list[int]:
    return _children_by_parent().get(pid, [])


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (children, grandchildren), by /proc."""
    parents = _children_by_parent()
    out, todo = [], [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _role(pid: int) -> str:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return "?"
    return {
        "agent.main": "agent",
        "netsim.radio.relay": "netsim",
        "netsim.vehicle.main": "vehicles",
        "groundstation.launch.router": "router",
        "netsim.lab.netem": "netem",
    }.get(argv[2] if len(argv) > 2 else "", "?")


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / HZ


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


class Sampler(threading.Thread):
    """Samples the children of ``swarm up``: peak RSS and CPU time per process."""

    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.pid = pid
        self.stop = threading.Event()
        self.peak_rss: dict[int, float] = {}
        self.cpu_first: dict[int, tuple[float, float]] = {}
        self.cpu_last: dict[int, tuple[float, float]] = {}
        self.roles: dict[int, str] = {}

    def run(self) -> None:
        while not self.stop.wait(0.5):
            now = time.monotonic()
            for pid in [*_children(self.pid), self.pid]:
                if self.roles.get(pid, "?") == "?":  # "?" also before `ip netns exec` execs
                    self.roles[pid] = "monitor (swarm up)" if pid == self.pid else _role(pid)
                rss, cpu = _rss_mb(pid), _cpu_s(pid)
                if rss is not None:
                    self.peak_rss[pid] = max(rss, self.peak_rss.get(pid, 0.0))
                if cpu is not None:
                    self.cpu_first.setdefault(pid, (now, cpu))
                    self.cpu_last[pid] = (now, cpu)

    def cpu_by_role(self) -> dict[str, float]:
        """Cores used by each role, summed over its processes, over the sampled window."""
        out: dict[str, float] = {}
        for pid, (t1, c1) in self.cpu_last.items():
            t0, c0 = self.cpu_first[pid]
            if t1 > t0:
                role = self.roles[pid]
                out[role] = out.get(role, 0.0) + (c1 - c0) / (t1 - t0)
        return out


def run_up(args: list[str], timeout_s: float) -> tuple[dict[str, Any], dict[str, Any], Sampler]:
    with tempfile.TemporaryDirectory(prefix="bench-rt-") as tmp:
        report = Path(tmp) / "report.json"
        cmd = [sys.executable, "-m", "groundstation.cli", "up", str(SCENARIO), "--json",
               "--report", str(report), "--log-dir", str(Path(tmp) / "logs"), *args]  # fmt: skip
        proc = subprocess.Popen(
            cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        sampler = Sampler(proc.pid)
        sampler.start()
        try:
            out, _ = proc.communicate(timeout=timeout_s)
        finally:
            sampler.stop.set()
            if proc.poll() is None:
                proc.terminate()
                proc.wait()
        return json.loads(out), json.loads(report.read_text()), sampler


def realtime(n: int, period_s: float, steps: int, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """One realtime run; ``extra``: more ``swarm up`` flags (bench/bench_lab.py: the lab)."""
    summary, report, sampler = run_up(
        ["-n", str(n), "--realtime", "--period-s", repr(period_s), "--max-steps", str(steps),
         *extra],
        timeout_s=120 + 3 * steps * period_s + n,
    )  # fmt: skip
    totals: dict[str, int] = {}
    for status in report["agent_status"].values():
        for key, value in status["counters"].items():
            totals[key] = totals.get(key, 0) + value
    scheduled = totals["steps"] + totals["skipped_steps"]
    met = totals["steps"] - totals["deadline_missed"]
    relay = report["relay"]
    elapsed = relay.get("elapsed_s") or 1.0
    agents_rss = [r for pid, r in sampler.peak_rss.items() if sampler.roles.get(pid) == "agent"]
    return {
        "n": n,
        "period_s": period_s,
        "agent_steps": totals["steps"],
        "deadline_met": met / scheduled if scheduled else 0.0,
        "latency_ms": report["rx_latency_ms"],
        "rss_mb_per_agent": statistics.median(agents_rss) if agents_rss else None,
        "relay_msgs_per_s": {
            "tx_in": relay["tx_in"] / elapsed,
            "forwarded": relay["forwarded"] / elapsed,
            "rx_batches_out": relay["rx_out"] / elapsed,
        } if relay else None,  # --direct: no relay
        "cpu_cores": sampler.cpu_by_role(),
        "mission": {k: summary[k] for k in ("success", "failure", "coverage_mean", "collisions")},
    }


def lockstep(n: int, paced: bool, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    summary, report, _ = run_up(
        ["-n", str(n), "--lockstep", *([] if paced else ["--unpaced"]), *extra], timeout_s=600
    )
    relay = report["relay"]
    return {
        "n": n,
        "paced": paced,
        "steps": summary["steps"],
        "steps_per_s": relay["step"] / relay["elapsed_s"] if relay.get("elapsed_s") else 0.0,
        "monitor_rows_per_s": report["rows_per_s"],
        "success": summary["success"],
    }


def print_realtime(label: str, measure: Any) -> None:
    """One line of figures of ``measure()`` (a :func:`realtime` run), or why there are none."""
    try:
        r = measure()
    except subprocess.TimeoutExpired as exc:  # far slower than real time: say so, go on
        print(f"{label}: did not finish within {exc.timeout:.0f} s", flush=True)
        return
    lat = r["latency_ms"] or {}
    cpu = ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["cpu_cores"].items()))
    rates = r["relay_msgs_per_s"]
    relay = "no relay" if rates is None else (
        f"relay {rates['tx_in']:.0f} tx/s in, {rates['forwarded']:.0f} msgs/s forwarded in "
        f"{rates['rx_batches_out']:.0f} batches/s"
    )  # fmt: skip
    print(
        f"{label}: deadline met {100 * r['deadline_met']:6.2f}% of "
        f"{r['agent_steps']} agent steps | tx->rx latency median "
        f"{lat.get('median', float('nan')):.2f} ms p99 {lat.get('p99', float('nan')):.2f} ms"
        f" | RSS/agent {r['rss_mb_per_agent']:.0f} MB | {relay} | cores: {cpu} | "
        f"mission {r['mission']}",
        flush=True,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scan", default="50", help="comma list of N for realtime")
    parser.add_argument("--period-s", type=float, default=0.1)
    parser.add_argument("--steps", type=int, default=150, help="realtime steps per run")
    parser.add_argument("--lockstep", default="10,50", help="comma list of N ('' to skip)")
    args = parser.parse_args(argv)
    print(f"machine: {os.cpu_count()} cores; scenario {SCENARIO.name}; T = {args.period_s} s")
    for n in [int(x) for x in args.scan.split(",") if x]:
        print_realtime(f"realtime N={n:3d}", lambda n=n: realtime(n, args.period_s, args.steps))
    for n in [int(x) for x in args.lockstep.split(",") if x]:
        for paced in (True, False):
            r = lockstep(n, paced)
            print(
                f"lockstep N={n:3d} {'paced  ' if paced else 'unpaced'}: "
                f"{r['steps_per_s']:.1f} steps/s ({r['steps']} steps; monitor "
                f"{r['monitor_rows_per_s']:.1f} rows/s; success {r['success']})",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
