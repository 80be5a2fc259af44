"""Helpers for tests that run the swarm as real processes on loopback.

Every process a test starts gets its own process group and is SIGKILLed (group-wide) when the
test ends, whatever happened.  Readiness is waited for on a signal (a log line, a liveliness
token, a first message), never by a fixed sleep; :func:`wait_for` polls a condition with a
timeout.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from agent.net.zenoh_config import TlsFiles, ZenohOptions, open_session
from netsim.scenario.shipped import SCENARIO_DIR

PY = sys.executable
ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"

__all__ = [
    "PY",
    "ROOT",
    "Procs",
    "alive",
    "children_of",
    "emulator_thread",
    "free_tcp_port",
    "free_udp_ports",
    "wait_for",
]


def free_tcp_port() -> int:
    """A port free now, for a router a test starts by hand (``swarm up`` itself lets its
    router choose; a test that starts its own processes probes, and may rarely lose it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_ports(count: int) -> list[int]:
    """``count`` distinct UDP ports free now (for vehicles a test starts by hand)."""
    socks = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()


class Ticks:
    """The steps a swarm's lockstep clock ticked, as heard by a subscriber on ``session``
    (:meth:`close` undeclares it)."""

    def __init__(self, session: Any, s: str) -> None:
        from agent.net import topics

        self.steps: list[int] = []
        self.lock = threading.Lock()

        def on_tick(sample: Any) -> None:
            tick = topics.CLOCK_TICK.decode(str(sample.key_expr), sample.payload.to_bytes())
            with self.lock:
                self.steps.append(tick.step)

        self.sub = session.declare_subscriber(topics.clock(s), on_tick)

    def seen(self) -> list[int]:
        with self.lock:
            return list(self.steps)

    def close(self) -> None:
        self.sub.undeclare()


def wait_for(
    condition: Callable[[], Any],
    timeout_s: float = 3.0,
    what: str = "the condition",
    poll_s: float = 0.02,
    on_timeout: Callable[[], str] | None = None,
) -> Any:
    """Poll ``condition`` until it returns something truthy; fail the test after the timeout
    (with what ``on_timeout`` says then: the state that a failure in CI must show)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            said = f"\n{on_timeout()}" if on_timeout is not None else ""
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}{said}")
        time.sleep(poll_s)


def drive(link: Any, until: Callable[[], object], timeout_s: float = 10.0) -> None:
    """Run an ``agent.mavlink.link.VehicleLink``'s loop duties (what agent.runtime.loop does
    each round) until ``until()``."""

    def step() -> object:
        now = time.monotonic()
        link.poll()
        link.heartbeat_if_due(now)
        link.service(now)
        return until()

    wait_for(step, timeout_s, "the link", poll_s=0.01)


@contextlib.contextmanager
def emulator_thread(config: Any, **kwargs: Any) -> Iterator[Any]:
    """A ``netsim.vehicle.emulator.VehicleEmulator`` serving on its own thread; stopped, joined and
    closed afterwards."""
    from netsim.vehicle.emulator import VehicleEmulator

    emulator = VehicleEmulator(config, **kwargs)
    thread = threading.Thread(target=emulator.run, daemon=True)
    thread.start()
    try:
        yield emulator
    finally:
        emulator.stop()
        thread.join(5.0)
        emulator.close()
        assert not thread.is_alive()


def children_of(pid: int) -> list[int]:
    """Direct children of ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid:
            out.append(int(entry))
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def process_states(pids: list[int]) -> str:
    """Each process's command line and each of its threads' name, state and kernel wait
    channel: where a process that should have ended is stuck."""
    lines = []
    for pid in pids:
        lines.append(f"pid {pid}: {' '.join(cmdline(pid)[:4])}")
        try:
            for task in sorted(Path(f"/proc/{pid}/task").iterdir()):
                state = (task / "stat").read_text().rsplit(")", 1)[1].split()[0]
                name, wchan = (task / "comm").read_text().strip(), (task / "wchan").read_text()
                lines.append(f"  thread {task.name} {name}: {state} {wchan}")
        except OSError:
            lines.append("  (gone)")
    return "\n".join(lines)


def log_tails(log_dir: Path, chars: int = 1500) -> str:
    """The end of each ``*.log`` in ``log_dir``."""
    return "\n".join(
        f"== {f.name}\n{f.read_text(errors='replace')[-chars:]}"
        for f in sorted(log_dir.glob("*.log"))
    )


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


class Procs:
    """Processes of one test, each in its own process group, all killed at the end."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.started: list[subprocess.Popen[bytes]] = []
        self.names: dict[int, str] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        log = (self.log_dir / f"{name}.log").open("wb")
        # faulthandler: a SIGABRT (see exit_code) writes every thread's stack to the log
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1"}
        popen = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            cwd=ROOT,
            env=env,
        )
        log.close()
        self.started.append(popen)
        self.names[popen.pid] = name
        return popen

    def exit_code(
        self,
        p: subprocess.Popen[bytes],
        timeout_s: float,
        nudge: Callable[[], None] | None = None,
    ) -> int:
        """``p``'s exit code once it exits, calling ``nudge`` (e.g. repeat an idempotent stop)
        every 5 s meanwhile.  A process still running after ``timeout_s`` is aborted with
        SIGABRT, so that faulthandler writes its threads' stacks to its log, and the test fails
        showing the end of that log: a hang then says where it hangs."""
        deadline = time.monotonic() + timeout_s
        while p.poll() is None and time.monotonic() < deadline:
            if nudge is not None:
                nudge()
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=min(5.0, max(0.0, deadline - time.monotonic())))
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGABRT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=10)
            name = self.names.get(p.pid, str(p.pid))
            tail = "\n".join(self.log(name).splitlines()[-80:])
            pytest.fail(f"{name} still running after {timeout_s} s; its log ends:\n{tail}")
        return p.returncode

    def log(self, name: str) -> str:
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def cleanup(self) -> None:
        for p in self.started:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
        for p in self.started:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=10)


@contextlib.contextmanager
def client(endpoint: str, tls: TlsFiles | None = None) -> Iterator[Any]:
    """A Zenoh client session of the test itself: with the identity ``tls`` (a tls/
    endpoint), or over plain TCP (a tcp/ endpoint, the router started --insecure-plain-tcp)."""
    options = ZenohOptions("client", (endpoint,), tls=tls, insecure_plain_tcp=tls is None)
    session = open_session(options, lambda _t: None, give_up_s=30.0)
    try:
        yield session
    finally:
        session.close()


def last_summary(output: str | bytes) -> Any:
    """The summary a ``--json`` run (``swarm up``, ``swarm sim``) printed: its last line."""
    text = output.decode() if isinstance(output, bytes) else output
    return json.loads(text.strip().splitlines()[-1])


def swarm(*args: str) -> list[str]:
    """The argv of ``swarm ARGS`` (the console script's module, with this interpreter)."""
    return [PY, "-m", "groundstation.cli", *args]


CORRIDOR = SCENARIO_DIR / "corridor.toml"


def gs(swarm_id: str, endpoint: str, *args: str, timeout_s: float = 120.0) -> Any:
    """``swarm gs ARGS`` against ``endpoint`` over plain TCP (the tests' swarms): the
    CompletedProcess."""
    return subprocess.run(
        swarm("gs", *args, "--swarm", swarm_id, "--connect", endpoint, "--insecure-plain-tcp"),
        capture_output=True, text=True, timeout=timeout_s, cwd=ROOT,
    )  # fmt: skip


def up_corridor(
    tmp_path: Path, *args: str, timeout_s: float = 120.0
) -> tuple[int, dict, dict, Path]:
    """``swarm up corridor ARGS --json``: exit code, summary, report, the positions file."""
    positions = tmp_path / "positions.npy"
    report = tmp_path / "report.json"
    proc = subprocess.run(
        swarm("up", str(CORRIDOR), "--json", "--positions-out", str(positions),
              "--report", str(report), "--log-dir", str(tmp_path / "logs"), *args),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
        start_new_session=True,
    )  # fmt: skip
    assert proc.stdout.strip(), proc.stderr
    return proc.returncode, json.loads(proc.stdout), json.loads(report.read_text()), positions


def simulate_corridor(n: int, fault: bool, scale_m: float) -> Any:
    """The in-process simulator's run (a SimResult) of the corridor with ``n`` robots."""
    from netsim.scenario.loader import load_scenario
    from netsim.sim.simulator import SimConfig, run

    sc = load_scenario(CORRIDOR)
    config = SimConfig(
        sc.trajectory,
        sc.mission_params(n=n),
        seed=sc.seed,
        fault=sc.fault if fault else None,
        max_steps=sc.max_steps,
        cvt_tolerance=sc.cvt_tolerance,
        vehicle_scale_m=scale_m,
    )
    return run(config)


def small_mission(swarm: str, n: int, realtime: bool = False, scale_m: float = 100.0) -> Any:
    """A MissionSpec of the corridor scenario with ``n`` robots (leader 0), T = 1 s or 0.1 s."""
    from agent.codec.mission import MissionSpec, TimeMode
    from agent.core.controller import Method, Mission
    from netsim.scenario.loader import load_scenario

    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    mission = Mission(sc.trajectory, sc.mission_params(n=n), Method.PROPOSED, leader=0)
    mode = TimeMode.REALTIME if realtime else TimeMode.LOCKSTEP
    return MissionSpec(mission, swarm, mode, 0.1 if realtime else 1.0, scale_m)


def robot_message(n: int = 4, sender: int = 1) -> Any:
    """A RobotMessage of a swarm of ``n`` with one flood entry known (and one value inf)."""
    from agent.core.consensus import ConsensusState, FloodTable
    from agent.core.messages import RobotMessage

    flood = FloodTable.empty(n)
    flood.ages[1] = 3
    flood.values[1] = (0.1, 0.2, float("inf"))
    return RobotMessage(
        sender=sender,
        step=7,
        position=(0.25, -0.5),
        degree=2,
        progress=1.5,
        overspeed=ConsensusState(0.1, 0.2),
        velocity=ConsensusState(0.3, 0.4),
        flood=flood,
    )


def fake_telemetry(robot: int, step: int, position: tuple[float, float], r: float) -> bytes:
    """An agent's telemetry payload with what the ground station's metrics read: at
    ``position``, a square cell of half side r/2, nothing moving."""
    x, y = position
    h = r / 2
    square = [[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]]
    cell = {"center": [x, y], "radius": h, "vertices": square, "area": 0.1, "centroid": [x, y]}
    return json.dumps(
        {"version": 1, "robot": robot, "step": step, "progress": 0.0, "v": 0.0, "o": 0.0,
         "e_i": 0.0, "d_i": 0.0, "step_s": 0.001, "counters": {}, "cell": cell}
    ).encode()  # fmt: skip
