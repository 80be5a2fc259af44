"""The test harness's own failure path: a hung process must fail the test with its stacks."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from harness import Procs


def test_a_hung_process_fails_with_its_thread_stacks(tmp_path: Path) -> None:
    procs = Procs(tmp_path)
    code = "import time\ndef stuck_here():\n    time.sleep(60)\nstuck_here()\n"
    p = procs.start("sleeper", [sys.executable, "-c", code])
    nudges: list[int] = []
    try:
        with pytest.raises(pytest.fail.Exception) as failure:
            procs.exit_code(p, 0.5, lambda: nudges.append(1))
    finally:
        procs.cleanup()
    assert "sleeper still running after 0.5 s" in str(failure.value)
    assert "stuck_here" in str(failure.value)  # faulthandler's traceback of the main thread
    assert nudges and p.returncode is not None


def test_exit_code_returns_the_code_of_a_process_that_exits(tmp_path: Path) -> None:
    procs = Procs(tmp_path)
    p = procs.start("quick", [sys.executable, "-c", "raise SystemExit(3)"])
    try:
        assert procs.exit_code(p, 30.0) == 3
    finally:
        procs.cleanup()
