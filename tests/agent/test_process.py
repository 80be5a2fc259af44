"""agent.runtime.process.supervised: a child of a supervisor sets its own parent-death signal
and niceness in its main, leaves at once if its supervisor is already gone, and ends itself
if its shutdown outlasts the supervisor's death by the grace."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

from harness import alive, wait_for

from agent.runtime.process import NICE_ENV, ORPHAN_GRACE_S, PARENT_PID_ENV, supervised_env

PROBE = """
import ctypes, os
from agent.runtime.process import supervised
supervised()
sig = ctypes.c_int()
ctypes.CDLL(None).prctl(2, ctypes.byref(sig), 0, 0, 0)  # PR_GET_PDEATHSIG
print(sig.value, os.nice(0), os.environ.get("SWARM_SUPERVISOR_PID"), os.environ.get("SWARM_NICE"))
"""


def _probe(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", PROBE], env={**os.environ, **env}, capture_output=True,
        text=True, timeout=60,
    )  # fmt: skip


def test_a_supervised_child_dies_with_its_parent_at_its_niceness() -> None:
    base = os.nice(0)
    done = _probe(supervised_env(nice=3))  # we are the parent
    assert done.returncode == 0, done.stderr
    # SIGTERM = 15 on its parent's death; nice +3; neither variable passed on to its children
    assert done.stdout.split() == ["15", str(min(19, base + 3)), "None", "None"]


def test_a_child_whose_supervisor_is_gone_leaves_at_once() -> None:
    done = _probe({PARENT_PID_ENV: "1"})  # pid 1 is not our parent: it already died
    assert done.returncode == 1 and done.stdout == ""
    assert "its supervisor (pid 1) is gone" in done.stderr


def test_unsupervised_nothing_changes() -> None:
    env = {k: v for k, v in os.environ.items() if k not in (PARENT_PID_ENV, NICE_ENV)}
    done = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and done.stdout.split() == ["0", str(os.nice(0)), "None", "None"]


HUNG = """
import signal, sys, time
from agent.runtime.process import supervised
supervised()
signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a shutdown that never ends
print("ready", flush=True)
time.sleep(3600)
"""

SUPERVISOR = """
import subprocess, sys, time
from agent.runtime.process import supervised_env
child = subprocess.Popen([sys.executable, "-c", sys.argv[1]], env=supervised_env(),
                         stdout=sys.stdout, stderr=open(sys.argv[2], "w"))
print(child.pid, flush=True)
time.sleep(3600)
"""


def test_an_orphan_whose_shutdown_hangs_ends_itself_after_the_grace(tmp_path: Path) -> None:
    """The supervisor is SIGKILLed and its child's SIGTERM shutdown hangs (here: ignored):
    the child's own watch thread ends it ORPHAN_GRACE_S later, saying so."""
    log, out = tmp_path / "child.err", tmp_path / "out"
    with out.open("w") as stdout:  # a file, not a pipe: read with a deadline, never blocked
        supervisor = subprocess.Popen(
            [sys.executable, "-c", SUPERVISOR, HUNG, str(log)],
            env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}, stdout=stdout,
        )  # fmt: skip
    try:
        wait_for(lambda: len(out.read_text().splitlines()) == 2, 60,
                 "the child's pid and its ready line")  # fmt: skip
        pid, ready = out.read_text().splitlines()
        child = int(pid)
        assert ready == "ready"
        supervisor.kill()
        supervisor.wait(timeout=30)
        wait_for(lambda: not alive(child), ORPHAN_GRACE_S + 30, "the orphan to end itself")
    finally:
        supervisor.kill()
        supervisor.wait(timeout=30)
        for line in out.read_text().splitlines()[:1]:
            if line.isdigit() and alive(int(line)):  # a child left by a failure above
                with contextlib.suppress(ProcessLookupError):
                    os.kill(int(line), signal.SIGKILL)
    assert f"supervisor (pid {supervisor.pid}) died: ending now" in log.read_text()
