"""``swarm up``'s naming of lost robots (groundstation.launch.up._losses), on real exited
processes: who is lost and why, each once."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from groundstation.launch.supervisor import Child
from groundstation.launch.up import _losses


def _exited(role: str, index: int | None, code: int, tmp_path: Path) -> Child:
    popen = subprocess.Popen([sys.executable, "-c", f"raise SystemExit({code})"])
    popen.wait(timeout=30)
    return Child(role, index, popen, tmp_path / "x.log")


def test_exits_and_refusals_are_named_once(tmp_path: Path) -> None:
    agent_3 = _exited("agent", 3, 3, tmp_path)
    agent_4 = _exited("agent", 4, 1, tmp_path)
    relay = _exited("netsim", None, 1, tmp_path)
    statuses = {
        "3": {"phase": "lost", "lost": "vehicle released: disarmed"},
        "5": {"phase": "refused", "autopilot": {"refusal": "arming refused: DENIED"}},
        "6": {"phase": "running", "autopilot": {"refusal": None}},
    }
    assert _losses([agent_3, agent_4, relay], statuses, {}, 8) == {
        3: "vehicle released: disarmed (exit code 3)",
        4: "agent process ended (exit code 1)",
        5: "vehicle refused: arming refused: DENIED",
    }
    already = {3: "x", 4: "y", 5: "z"}
    assert _losses([agent_3, agent_4, relay], statuses, already, 8) == {}
