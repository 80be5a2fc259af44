"""``swarm gs report`` on bad input: one line naming the file and why, exit code 2.  (Its
numbers against the simulator: tests/e2e/test_report.py.)"""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.codec.truth import encode_truth
from agent.net import topics
from groundstation.gs import main as gs_main
from groundstation.record.recorder import Recorder


def _no_mission(path: Path) -> Path:
    with path.open("wb") as f:
        rec = Recorder(f, "s")
        for k in range(3):
            rec.on_sample(k, topics.truth("s"), encode_truth(k, [(0, 1.0, 2.0)]))
        rec.finish()
    return path


def _file(path: Path, content: bytes | None) -> Path:
    if content is not None:
        path.write_bytes(content)
    return path


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (None, "cannot read"),
        (b"not mcap at all, not at all", "not an MCAP file"),
        (b"", "not an MCAP file"),
        ("no mission", "no valid mission"),
    ],
    ids=["missing", "garbage", "empty", "no-mission"],
)
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes | str | None, why: str
) -> None:
    path = tmp_path / "in.mcap"
    if isinstance(content, str):
        _no_mission(path)
    else:
        _file(path, content)
    assert gs_main(["report", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and why in err[0], err
    assert not (tmp_path / "out").exists()
