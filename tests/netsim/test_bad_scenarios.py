"""The corpus of malformed scenarios and operator commands (tests/bad_inputs.py), each through
the real ``swarm`` command line in its own process: exit code 2 and exactly one stderr line that
names the file and the field, no traceback.  (bench/bad_input_times.py times the same cases.)
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from bad_inputs import CASES, Case, run_case


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_exits_2_with_one_line_naming_file_and_field(case: Case, tmp_path: Path) -> None:
    done, want = run_case(case, tmp_path)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr[-2000:]
    assert len(lines) == 1, done.stderr[-2000:]
    assert re.search(want, lines[0]), (want, lines[0])
    assert "Traceback" not in done.stderr and done.stdout == ""
