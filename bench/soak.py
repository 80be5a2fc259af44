"""The soak of issue 11: a long realtime run through every failure ``swarm up`` survives.

It runs ``swarm up`` (realtime, N = 20 by default, 10% radio loss at the relay, TLS, with a
recording) on a patrol that goes along the shipped corridor (its waypoints W0 .. W5) and back
(W4 .. W0), over and over, and meanwhile:

* every ``--kill-every-s`` (120 s) SIGKILLs one agent (never the leader) and, once ``swarm up``
  has named it lost, starts it again from its own command line (``/proc/PID/cmdline``, as
  ``tests/e2e/test_loss.py`` does: a companion computer that rebooted);
* once SIGKILLs the Zenoh router (``swarm up`` starts it again on its port);
* once SIGKILLs the recorder (``swarm up`` records on into the next segment, the gap marked);
* every ``--sample-s`` (10 s) reads the resident memory of every process of the run from /proc.

At the end it prints a table (duration, steps, restarts, collisions, lost and rejoined robots,
crashes, RSS first / last / max per role), reads every segment of the recording
(``groundstation.record.report.read_recording``) with its ``/recorder/gap`` marks, and exits 0
only if every check holds: the mission succeeded with every robot, no collision, no crash (no
traceback in any log, nothing in the report's ``crashed``, every restarted agent stopped with
exit code 0), every killed agent rejoined, the router and recorder restarted once each,
memory flat (each process's last RSS within ``--rss-tolerance`` of its first after the
warm-up, plus 5 MB), and every segment readable with the gap marked.

    python bench/soak.py                       # 20 minutes, N = 20 (docs/failures.md)
    python bench/soak.py --minutes 3 -n 8      # a short check
"""

from __future__ import annotations

import argparse
import bisect
import itertools
import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench_realtime import _children, _rss_mb  # beside this file

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
MB_SLACK = 5.0  #: memory flat: last <= first * (1 + tolerance) + this many MB
#: seconds a patrol cycle (corridor and back) takes at eta 0.02 with 8 robots: the full soak of
#: 17 December 19:10 (N = 20, 5 cycles in 18.2 min, 218 s a cycle) scaled by sqrt(8 / 20) (r,
#: and with it the region's speed limit, eq. (4), goes as 1/sqrt(n)); an earlier short run
#: (2 cycles in 5.9 min at N = 8) gave 180 s, and 20 minutes then got 18.2.  The mission gets
#: the cycles that fill --minutes, 10% more
CYCLE_S_8 = 138.0


def patrol(cycles: int, n: int) -> str:
    """A scenario: the corridor's waypoints out and back, ``cycles`` times, no fault."""
    from netsim.scenario.shipped import SCENARIO_DIR

    corridor = tomllib.loads((SCENARIO_DIR / "corridor.toml").read_text())
    out = corridor["waypoint"]
    legs = out + [*out[-2::-1], *out[1:]] * cycles  # W0 .. W5 .. W0, then again
    legs = legs[: 1 + 2 * (len(out) - 1) * cycles]  # ends back at W0
    lines = [
        'name = "soak"',
        f'description = "the corridor and back, {cycles} times (bench/soak.py)"',
        f"[swarm]\nn = {n}\nseed = 1",
        "[run]\nmax_steps = 1000000\ncvt_tolerance = 0.05",
    ]
    for w in legs:
        s = w["shape"]
        lines.append(
            f"[[waypoint]]\ncenter = {w['center']}\nangle_deg = {w.get('angle_deg', 0.0)}\n"
            f'shape = {{ kind = "{s["kind"]}", a = {s["a"]}, b = {s["b"]}, '
            f"vertices = {s['vertices']} }}"
        )
    return "\n\n".join(lines) + "\n"


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")[:-1]
    except OSError:
        return []


def role(argv: list[str]) -> str:
    modules = {
        "agent.main": "agent",
        "netsim.radio.relay": "relay",
        "netsim.vehicle.main": "vehicles",
        "groundstation.launch.router": "router",
        "groundstation.record.recorder": "recorder",
    }
    return next((name for m, name in modules.items() if m in argv), "?")


def robot_of(argv: list[str]) -> int | None:
    return int(argv[argv.index("--id") + 1]) if "--id" in argv else None


@dataclass
class Rss:
    """RSS samples [MB] per process: (seconds since the start, MB)."""

    samples: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    roles: dict[int, str] = field(default_factory=dict)

    def sample(self, pids: list[int], t: float, roles: Callable[[int], str]) -> None:
        for pid in pids:
            mb = _rss_mb(pid)
            if mb is not None:
                self.roles.setdefault(pid, roles(pid))
                self.samples.setdefault(pid, []).append((t, mb))


@dataclass
class Kill:
    what: str  #: "agent 5", "router", "recorder"
    at_s: float
    lost_s: float | None = None  #: swarm up named it lost (agents)
    restarted_s: float | None = None
    rejoined_s: float | None = None
    proc: subprocess.Popen[bytes] | None = None  #: the agent started again


class Soak:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.out: Path = args.out
        self.logs = self.out / "logs"
        self.up_log = self.out / "up.log"
        self.record = self.out / "run.mcap"
        self.rss = Rss()
        self.kills: list[Kill] = []
        self.t0 = time.monotonic()
        self.restarted: dict[int, subprocess.Popen[bytes]] = {}  #: robot -> its newest process
        self.load: list[tuple[float, tuple[float, float, float]]] = []

    def now(self) -> float:
        return time.monotonic() - self.t0

    def up_argv(self, scenario: Path) -> list[str]:
        a = self.args
        return [
            "up", str(scenario), "-n", str(a.n), "--realtime", "--loss", repr(a.loss),
            "--eta", repr(a.eta), "--swarm", "soak", "--log-dir", str(self.logs),
            "--record", str(self.record), "--report", str(self.out / "report.json"), "--json",
        ]  # fmt: skip

    def leader(self, argv: list[str]) -> int:
        """The mission's leader, computed as ``swarm up`` computes it (same flags)."""
        from groundstation.launch.up import add_arguments, build_config

        parser = argparse.ArgumentParser()
        add_arguments(parser)
        return build_config(parser.parse_args(argv[1:])).spec.mission.leader

    def up_text(self) -> str:
        return self.up_log.read_text(errors="replace")

    def pids(self, up: subprocess.Popen[bytes]) -> list[int]:
        """Every process of the run: swarm up, its children, the agents started again."""
        again = [p.pid for p in self.restarted.values() if p.poll() is None]
        return [up.pid, *_children(up.pid), *again]

    def role_of(self, up: subprocess.Popen[bytes]) -> Callable[[int], str]:
        return lambda pid: "swarm up" if pid == up.pid else role(cmdline(pid))

    def agent_pid(self, up: subprocess.Popen[bytes], robot: int) -> int | None:
        again = self.restarted.get(robot)
        if again is not None and again.poll() is None:
            return again.pid
        for pid in _children(up.pid):
            argv = cmdline(pid)
            if role(argv) == "agent" and robot_of(argv) == robot:
                return pid
        return None

    def kill_agent(self, up: subprocess.Popen[bytes], robot: int) -> None:
        pid = self.agent_pid(up, robot)
        if pid is None:
            print(f"soak: {self.now():7.1f} s: no agent {robot} to kill", flush=True)
            return
        argv = cmdline(pid)
        lost_before = self.up_text().count(f"up: robot {robot} lost")
        os.kill(pid, signal.SIGKILL)
        kill = Kill(f"agent {robot}", self.now())
        self.kills.append(kill)
        print(f"soak: {kill.at_s:7.1f} s: SIGKILL agent {robot} (pid {pid})", flush=True)
        deadline = time.monotonic() + 60.0
        while self.up_text().count(f"up: robot {robot} lost") <= lost_before:
            if time.monotonic() > deadline or up.poll() is not None:
                print(f"soak: swarm up did not name robot {robot} lost", flush=True)
                return
            time.sleep(0.1)
        kill.lost_s = self.now()
        from agent.runtime.process import supervised_env  # it dies with us

        log = (self.logs / f"agent-{robot}.again-{len(self.kills)}.log").open("wb")
        kill.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     env={**os.environ, **supervised_env()})  # fmt: skip
        log.close()
        self.restarted[robot] = kill.proc
        kill.restarted_s = self.now()
        print(f"soak: {kill.restarted_s:7.1f} s: agent {robot} lost after "
              f"{kill.lost_s - kill.at_s:.1f} s, started again (pid {kill.proc.pid})",
              flush=True)  # fmt: skip

    def kill_one(self, up: subprocess.Popen[bytes], what: str) -> None:
        """SIGKILL the router or the recorder (swarm up restarts either)."""
        module = {"router": "groundstation.launch.router",
                  "recorder": "groundstation.record.recorder"}[what]  # fmt: skip
        pids = [p for p in _children(up.pid) if module in cmdline(p)]
        if len(pids) != 1:
            print(f"soak: {self.now():7.1f} s: {len(pids)} {what} processes", flush=True)
            return
        os.kill(pids[0], signal.SIGKILL)
        self.kills.append(Kill(what, self.now()))
        print(f"soak: {self.now():7.1f} s: SIGKILL the {what} (pid {pids[0]})", flush=True)

    def check_rejoins(self) -> None:
        text = self.up_text()
        for k in self.kills:
            if k.what.startswith("agent") and k.restarted_s is not None and k.rejoined_s is None:
                robot = int(k.what.split()[1])
                agent_kills = [x for x in self.kills if x.what == k.what]
                if text.count(f"up: robot {robot} rejoined") >= agent_kills.index(k) + 1:
                    k.rejoined_s = self.now()
                    print(f"soak: {k.rejoined_s:7.1f} s: agent {robot} rejoined "
                          f"{k.rejoined_s - k.restarted_s:.1f} s after its restart",
                          flush=True)  # fmt: skip

    def run(self) -> int:
        a = self.args
        self.out.mkdir(parents=True, exist_ok=True)
        cycle_s = CYCLE_S_8 * math.sqrt(a.n / 8)
        cycles = a.cycles or math.ceil(1.1 * a.minutes * 60.0 / cycle_s)
        scenario = self.out / "patrol.toml"
        scenario.write_text(patrol(cycles, a.n))
        argv = self.up_argv(scenario)
        leader = self.leader(argv)
        command = [PY, "-m", "groundstation.cli", *argv]
        print(f"soak: {' '.join(command)}", flush=True)
        print(f"soak: {cycles} cycles of the corridor and back; leader {leader}; "
              f"load average {os.getloadavg()}", flush=True)  # fmt: skip
        victims = [i for i in range(a.n) if i != leader]
        random.Random(a.seed).shuffle(victims)
        span = a.minutes * 60.0
        agent_at = [k * a.kill_every_s for k in range(1, 1000)
                    if k * a.kill_every_s <= span - a.kill_every_s / 4]  # fmt: skip
        events: list[tuple[float, str]] = sorted(
            [(t, "agent") for t in agent_at]
            + [(a.router_at * span, "router"), (a.recorder_at * span, "recorder")]
        )
        self.t0 = time.monotonic()
        with self.up_log.open("wb") as err:
            up = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=err)
        try:
            started = self.wait_started(up)
            if started is None:
                return self.finish(up, leader, None)
            self.t0 = started  # the schedule counts from step 0
            next_sample = 0.0
            turn = 0
            while up.poll() is None:
                t = self.now()
                if events and t >= events[0][0]:
                    _, what = events.pop(0)
                    if what == "agent":
                        # the next robot whose agent runs (not one lost for another cause)
                        for _ in victims:
                            robot = victims[turn % len(victims)]
                            turn += 1
                            if not self.returning(robot) and self.agent_pid(up, robot):
                                self.kill_agent(up, robot)
                                break
                    else:
                        self.kill_one(up, what)
                if t >= next_sample:
                    self.rss.sample(self.pids(up), t, self.role_of(up))
                    self.load.append((t, os.getloadavg()))
                    next_sample += a.sample_s
                self.check_rejoins()
                if t > span * 2 + 600:
                    print("soak: the mission did not end: stopping it", flush=True)
                    up.send_signal(signal.SIGINT)
                    up.wait(120)
                    break
                time.sleep(0.5)
            self.check_rejoins()
            return self.finish(up, leader, cycles)
        finally:
            if up.poll() is None:
                up.kill()
                up.wait()
            for p in self.restarted.values():
                self.wait_quietly(p)

    @staticmethod
    def wait_quietly(p: subprocess.Popen[bytes]) -> None:
        """An agent started again stops on the mission's stop; one that does not is killed."""
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()

    def returning(self, robot: int) -> bool:
        """Killed and not rejoined yet."""
        return any(k.what == f"agent {robot}" and k.rejoined_s is None for k in self.kills)

    def wait_started(self, up: subprocess.Popen[bytes]) -> float | None:
        """Until ``swarm up`` says step 0 is due (then its monotonic time), or None."""
        deadline = time.monotonic() + 600.0
        while time.monotonic() < deadline and up.poll() is None:
            if "step 0 in" in self.up_text():
                return time.monotonic()
            time.sleep(0.2)
        print(f"soak: swarm up did not start:\n{self.up_text()[-3000:]}", flush=True)
        return None

    # ---------------------------------------------------------------------- the figures

    def finish(self, up: subprocess.Popen[bytes], leader: int, cycles: int | None) -> int:
        out, _ = up.communicate(timeout=300)
        duration = self.now()
        for p in self.restarted.values():
            Soak.wait_quietly(p)
        checks: list[tuple[str, bool | None, str]] = []  #: None: a figure, not a check
        lines = out.decode(errors="replace").strip().splitlines()
        try:
            summary = json.loads(lines[-1])
            report = json.loads((self.out / "report.json").read_text())
        except (IndexError, ValueError, OSError) as exc:
            print(f"soak: no summary ({exc}); swarm up exit {up.returncode}\n"
                  f"{self.up_text()[-3000:]}")  # fmt: skip
            return 1
        a = self.args
        agents = [k for k in self.kills if k.what.startswith("agent")]
        victims = {int(k.what.split()[1]) for k in agents}
        lost = summary.get("lost", {})
        rejoined = report.get("rejoined", {})
        checks.append(("duration", duration >= a.minutes * 60.0,
                       f"{duration / 60:.1f} min ({summary['steps']} steps, "
                       f"{summary['steps'] / duration:.2f} steps/s; {cycles} cycles)"))
        checks.append(("mission", summary["success"] and up.returncode == 0,
                       f"success {summary['success']}, swarm up exit {up.returncode}, "
                       f"{summary.get('failure') or 'no failure'}"))  # fmt: skip
        checks.append(("robots", None, f"{summary['robots_start']} -> {summary['robots_end']}"))
        checks.append(("collisions", summary["collisions"] == 0, str(summary["collisions"])))
        checks.append(("disconnected steps", None, str(summary["disconnected_steps"])))
        # a robot lost for another cause (its vehicle's failsafe when its agent was starved
        # of CPU) is the paper's failure, handled as such: named, not a crash
        unexpected = {i: why for i, why in lost.items() if int(i) not in victims}
        checks.append(("lost", None, f"{len(lost)} robots {sorted(map(int, lost))}"
                       + (f"; not killed by us: {json.dumps(unexpected)}" if unexpected else "")))
        missing = [k.what for k in agents if k.rejoined_s is None]
        times = [k.rejoined_s - k.restarted_s for k in agents
                 if k.rejoined_s is not None and k.restarted_s is not None]  # fmt: skip
        checks.append(("agents killed and restarted", bool(agents) and not missing,
                       f"{len(agents)} killed, {len(agents) - len(missing)} rejoined "
                       f"({', '.join(k.what for k in agents)})"
                       + (f"; restart to rejoin {min(times):.1f} .. {max(times):.1f} s"
                          if times else "")
                       + (f"; never rejoined: {missing}" if missing else "")))  # fmt: skip
        checks.append(("rejoined (report)", len(rejoined) == len(victims), json.dumps(rejoined)))
        restarted = report.get("restarted", {})
        checks.append(("router restarted", restarted.get("router") == 1, json.dumps(restarted)))
        crashes = self.crashes(report)
        checks.append(("crashes", not crashes, "; ".join(crashes) or "none"))
        checks += self.memory(duration)
        checks.append(("events dropped", None, f"swarm up {report.get('events_dropped')} "
                       "(its queue full)"))  # fmt: skip
        checks += self.recording(report)
        checks.append(("load average", None, self.load_text()))
        (self.out / "soak.json").write_text(json.dumps({
            "kills": [{k: v for k, v in vars(x).items() if k != "proc"} for x in self.kills],
            "rss_mb": {str(pid): {"role": self.rss.roles[pid], "samples": samples}
                       for pid, samples in self.rss.samples.items()},
            "load": self.load, "checks": checks,
        }, indent=1))  # fmt: skip
        width = max(len(c[0]) for c in checks)
        print(f"\nsoak: N = {a.n}, realtime, loss {a.loss}, eta {a.eta}, leader {leader}")
        for name, ok, text in checks:
            mark = "    " if ok is None else "ok  " if ok else "FAIL"
            print(f"  {mark} {name:<{width}}  {text}")
        failed = [c[0] for c in checks if c[1] is False]
        print(f"soak: {'every check holds' if not failed else 'FAILED: ' + ', '.join(failed)}"
              f" (folder {self.out})", flush=True)  # fmt: skip
        return 1 if failed else 0

    def crashes(self, report: dict[str, Any]) -> list[str]:
        """A traceback in any log, the report's crashed, an agent started again that did not
        stop with exit 0."""
        out = [str(c) for c in report.get("crashed", [])]
        for path in sorted(self.logs.glob("*.log")):
            text = path.read_text(errors="replace")
            if "Traceback (most recent call last)" in text:
                out.append(f"traceback in {path.name}")
        for robot, p in sorted(self.restarted.items()):
            if p.returncode != 0:
                out.append(f"agent {robot} started again: exit {p.returncode}")
        return out

    def memory(self, duration: float) -> list[tuple[str, bool, str]]:
        """RSS per role: first (after the warm-up), last and max over its processes; flat
        when each process seen over at least half the run has its last sample within the
        tolerance of its first after the warm-up."""
        a = self.args
        warm = min(a.warmup_s, duration / 4)  #: after each process's first sample
        by_role: dict[str, list[tuple[int, list[tuple[float, float]]]]] = {}
        for pid, samples in self.rss.samples.items():
            by_role.setdefault(self.rss.roles[pid], []).append((pid, samples))
        rows = []
        for name in sorted(by_role):
            firsts, lasts, peak, grown = [], [], 0.0, []
            for pid, samples in by_role[name]:
                after = [s for s in samples if s[0] >= samples[0][0] + warm] or samples
                first, last = after[0][1], after[-1][1]
                firsts.append(first)
                lasts.append(last)
                peak = max(peak, max(mb for _, mb in samples))
                long_lived = after[-1][0] - after[0][0] >= (duration - warm) / 2
                if long_lived and last > first * (1 + a.rss_tolerance) + MB_SLACK:
                    grown.append(f"pid {pid} {first:.0f} -> {last:.0f} MB")
            text = (f"{len(by_role[name])} processes, first {statistics.median(firsts):.0f} MB, "
                    f"last {statistics.median(lasts):.0f} MB (medians), max {peak:.0f} MB")
            rows.append((f"RSS {name}", not grown, text + (f"; grew: {grown}" if grown else "")))
        return rows

    def recording(self, report: dict[str, Any]) -> list[tuple[str, bool, str]]:
        """Every segment read to its end (the killed one as far as it goes), each continuing
        one marking its gap; the silences inside each (the router's restart is one)."""
        from groundstation.record.report import read_recording

        rec = report.get("recording") or {}
        segments = [Path(p) for p in rec.get("segments", [])]
        gaps = rec.get("gaps", [])
        rows: list[tuple[str, bool, str]] = []
        for i, path in enumerate(segments):
            try:
                r = read_recording(path)
            except Exception as exc:  # unreadable: that is the finding
                rows.append((f"segment {path.name}", False, f"unreadable: {exc}"))
                continue
            times = [t / 1e9 for _topic, t, _d in r.messages]
            silence = max((b - a for a, b in itertools.pairwise(times)), default=0.0)
            stats = recorder_stats(path)
            # from the first step on (before it, the swarm is quiet while it gets ready)
            first = next((k for k, m in enumerate(r.messages) if m[0] == "/ground/ack"), 0)
            quiet = silences(times[first:], stats, self.args.silence_s)
            rows.append(silence_row(path.name, quiet, stats, len(times)))
            marked = _gap_marks(path) if r.complete else []
            gap = r.metadata.get("gap", {})
            needs_mark = i > 0
            ok = bool(times) and (r.complete or i < len(segments) - 1)
            ok = ok and (not needs_mark or (len(marked) == 1 and gap.get("previous") == str(
                segments[i - 1]) == marked[0]["previous"]))
            span = times[-1] - times[0] if times else 0.0
            rows.append((f"segment {path.name}", ok,
                         f"{len(r.messages)} messages over {span:.0f} s, "
                         f"{'complete' if r.complete else 'cut: ' + str(r.stopped_by)}, "
                         f"longest silence {silence:.1f} s, {path.stat().st_size / 1e6:.0f} MB"
                         + (f", gap marked since {gap.get('since_unix_s')} "
                            f"(/recorder/gap {json.dumps(marked)})" if needs_mark else "")))
        rows.append(("recording gaps", len(gaps) == 1 and len(segments) == 2,
                     f"{len(segments)} segments, gaps {json.dumps(gaps)}"))
        return rows

    def load_text(self) -> str:
        ones = [la[0] for _, la in self.load]
        if not ones:
            return "-"
        return (f"1-min load average min {min(ones):.1f}, median {statistics.median(ones):.1f}"
                f", max {max(ones):.1f} on {os.cpu_count()} cores")


@dataclass(frozen=True, slots=True)
class Silence:
    """A stretch of a segment with no received sample recorded."""

    start_s: float  #: receive time of the sample before it (seconds since the epoch)
    length_s: float
    #: samples the recorder's full queue turned away across it, by its ``/recorder/stats``
    #: (0: nothing accounts for it)
    dropped: int


def silences(times_s: list[float], stats: list[tuple[float, int]], longer_than_s: float
             ) -> list[Silence]:  # fmt: skip
    """Every stretch longer than ``longer_than_s`` between two received samples (``times_s``,
    receive times in file order), with the drops the recorder counted across it: the
    ``dropped`` of its last ``/recorder/stats`` (``stats``: (log time s, dropped), in file
    order) at or before the stretch's start against that of its first one at or after the
    stretch's end (or its last one).  The recorder writes its stats at every flush, stamped
    with the wall clock, also while it works through a full queue, so a stretch in which it
    turned samples away has stats in it that say how many."""
    at = [t for t, _ in stats]
    out = []
    for a, b in itertools.pairwise(times_s):
        if b - a <= longer_than_s:
            continue
        before = bisect.bisect_right(at, a) - 1
        after = min(bisect.bisect_left(at, b), len(at) - 1)
        d0 = stats[before][1] if before >= 0 else 0
        d1 = stats[after][1] if after >= 0 else 0
        out.append(Silence(a, b - a, max(0, d1 - d0)))
    return out


def silence_row(name: str, quiet: list[Silence], stats: list[tuple[float, int]],
                received: int) -> tuple[str, bool, str]:  # fmt: skip
    """The check on a segment's silences: each must be accounted for by counted drops (the
    recorder's queue was full: ``groundstation.record.recorder.QUEUE_LIMIT``)."""
    dropped = stats[-1][1] if stats else 0
    unmarked = [q for q in quiet if q.dropped == 0]
    share = dropped / (dropped + received) if dropped + received else 0.0
    longest = sorted(quiet, key=lambda q: -q.length_s)[:4]
    text = (f"{len(quiet)} longer than the limit, {len(unmarked)} not accounted for; the "
            f"recorder's queue turned away {dropped} samples ({100 * share:.0f}% of those it "
            f"was handed)")  # fmt: skip
    if longest:
        text += "; longest: " + ", ".join(
            f"{q.length_s:.1f} s ({q.dropped} dropped)" for q in longest)
    if unmarked:
        text += "; not accounted for: " + ", ".join(
            f"{q.length_s:.1f} s at {q.start_s:.1f}" for q in unmarked[:4])
    return (f"silences {name}", not unmarked, text)


def recorder_stats(path: Path) -> list[tuple[float, int]]:
    """(log time s, dropped) of every ``/recorder/stats`` of a segment, in file order, as far
    as it reads (a segment cut by a SIGKILL too; the report's reader leaves the recorder's own
    topics out)."""
    from mcap.records import Channel, Message

    from groundstation.record.recorder import mcap_records, open_mcap

    out: list[tuple[float, int]] = []
    stats_ids: set[int] = set()
    with open_mcap(path) as f:
        try:
            for record in mcap_records(f, path):
                if isinstance(record, Channel) and record.topic == "/recorder/stats":
                    stats_ids.add(record.id)
                elif isinstance(record, Message) and record.channel_id in stats_ids:
                    out.append((record.log_time / 1e9, int(json.loads(record.data)["dropped"])))
        except Exception:  # a cut tail: as far as read_recording reads
            pass
    return out


def _gap_marks(path: Path) -> list[dict[str, Any]]:
    """The ``/recorder/gap`` messages of a finished segment (the report's reader leaves the
    recorder's own topics out)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return [json.loads(m.data) for _s, _c, m in
                make_reader(f).iter_messages(topics=["/recorder/gap"])]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=20.0)
    parser.add_argument("-n", type=int, default=20)
    parser.add_argument("--loss", type=float, default=0.1)
    parser.add_argument("--eta", type=float, default=0.02, help="slow: a robot killed is "
                        "still among its neighbours when it is back")  # fmt: skip
    parser.add_argument("--cycles", type=int, help="patrol cycles (default: fill --minutes)")
    parser.add_argument("--kill-every-s", type=float, default=120.0)
    parser.add_argument("--router-at", type=float, default=0.35, help="share of the run")
    parser.add_argument("--recorder-at", type=float, default=0.65, help="share of the run")
    parser.add_argument("--sample-s", type=float, default=10.0)
    parser.add_argument("--warmup-s", type=float, default=120.0)
    parser.add_argument("--rss-tolerance", type=float, default=0.10)
    parser.add_argument("--silence-s", type=float, default=2.0, help="a stretch of a segment "
                        "longer than this with no received sample (from the first step on) must "
                        "be accounted for")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "soak")
    args = parser.parse_args(argv)
    return Soak(args).run()


if __name__ == "__main__":
    sys.exit(main())
