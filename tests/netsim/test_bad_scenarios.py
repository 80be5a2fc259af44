"""The corpus of malformed scenarios and operator commands (tests/bad_inputs.py), each through
the real ``swarm`` command line in its own process: exit code 2 and exactly one stderr line that
names the file and the field, no traceback.  (bench/bad_input_times.py times the same cases.)
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from bad_inputs import CASES, Case

ROOT = Path(__file__).resolve().parents[2]


def run_case(case: Case, folder: Path) -> tuple[subprocess.CompletedProcess[str], str]:
    """Run one case (its scenario written into ``folder``); returns the process and the regex
    its stderr line must match."""
    path = folder / f"{case.name}.toml"
    if case.text is not None:
        path.write_text(case.text, encoding="utf-8")
    argv = [a.replace("{file}", str(path)) for a in case.argv]
    done = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", *argv, *_offline(argv)],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    want = case.field if case.text is None else re.escape(str(path)) + ": " + case.field
    return done, want


def _offline(argv: list[str]) -> list[str]:
    """Operator commands: a router nobody listens on, so a case that got through would fail
    in --timeout instead of finding some server."""
    return ["--connect", "tcp/127.0.0.1:9", "--timeout", "1"] if argv[0] == "gs" else []


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_exits_2_with_one_line_naming_file_and_field(case: Case, tmp_path: Path) -> None:
    done, want = run_case(case, tmp_path)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr[-2000:]
    assert len(lines) == 1, done.stderr[-2000:]
    assert re.search(want, lines[0]), (want, lines[0])
    assert "Traceback" not in done.stderr and done.stdout == ""
