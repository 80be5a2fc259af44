"""agent.runtime.process.supervised: a child of a supervisor sets its own parent-death signal
and niceness in its main, and leaves at once if its supervisor is already gone."""

from __future__ import annotations

import os
import subprocess
import sys

from agent.runtime.process import NICE_ENV, PARENT_PID_ENV, supervised_env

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
