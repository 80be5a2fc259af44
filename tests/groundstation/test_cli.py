"""The `swarm` command as a user meets it: real processes, exit codes, one-line errors."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.args import radio_from_args
from groundstation.cli import main

SHORT = """
name = "short"
[swarm]
n = 8
seed = 3
[run]
max_steps = 400
[[waypoint]]
center = [0.0, 0.0]
shape = { kind = "ellipse", a = 0.6, b = 0.5, vertices = 12 }
[[waypoint]]
center = [0.5, 0.0]
angle_deg = 20
shape = { kind = "ellipse", a = 0.55, b = 0.45, vertices = 12 }
"""

JSON_KEYS = {
    "success",
    "steps",
    "coverage_mean",
    "coverage_min",
    "n_min",
    "e_max",
    "disconnected_steps",
    "collisions",
    "robots_start",
    "robots_end",
}


def swarm(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run the real console entry point in its own process."""
    code = "import sys; from groundstation.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


@pytest.fixture
def short(tmp_path: Path) -> Path:
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    return path


def test_sim_json_summary_has_the_promised_keys_and_exit_code_matches(
    short: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    proc = swarm("sim", str(short), "--json", "--no-plot", "--out", str(out), cwd=tmp_path)
    summary = json.loads(proc.stdout)
    assert set(summary) >= JSON_KEYS
    assert summary["robots_start"] == 8 and summary["robots_end"] == 8
    assert summary["success"] is True and proc.returncode == 0
    rows = Path(summary["csv"]).read_text().splitlines()
    assert rows[0].startswith("step,alive,progress")
    assert len(rows) == summary["steps"] + 2  # header + steps 0..steps


def test_sim_failure_exits_1(short: Path, tmp_path: Path) -> None:
    # far too few steps to cross the trajectory: the mission cannot complete
    assert (
        main(["sim", str(short), "--max-steps", "3", "--no-plot", "--json", "--out", str(tmp_path)])
        == 1
    )


TLS_FILES = ["--tls-ca", "a", "--tls-certificate", "b", "--tls-key", "c"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["sim", "no_such_scenario"], "no such scenario"),
        (["sim", "corridor", "--eta", "1.5"], "--eta"),
        (["sim", "corridor", "-n", "0"], "-n"),
        (["sim", "corridor", "--method", "magic"], "--method"),
        (["experiment", "fig3", "--n", "10,x"], "--n"),
        (["bogus"], "invalid choice"),
        (["up", "corridor", "--live", "8765"], "--live"),
        (["gs", "record", "x.mcap", "--live", "70000"], "--live"),
        (["gs", "report", "x.mcap"], "x.mcap"),
        (["gs", "record", "x.mcap", "--meta", "seed=one", "--insecure-plain-tcp"], "seed"),
        (["gs", "record", "x.mcap"], "--tls-ca"),  # secure by default: no identity, no link
        (["gs", "status", "--connect", "tcp/127.0.0.1:1"], "--insecure-plain-tcp"),
        (["agent", "--id", "0", "--tls-ca", "ca.pem"], "go together"),
        (["router", "--listen", "tls/127.0.0.1:1", *TLS_FILES], "no such file"),
        (["router", "--listen", "tls/127.0.0.1:1"], "--tls-ca"),
        (["gs", "record", "x.mcap", "--meta", "seed"], "KEY=VALUE"),
        (["sim", "corridor", "--max-age", "soon"], "--max-age"),
        (["sim", "corridor", "--loss", "1", "--max-age", "auto"], "--loss"),
    ],
)
def test_bad_flags_give_one_line_and_exit_2(args: list[str], needle: str, tmp_path: Path) -> None:
    proc = swarm(*args, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0] and "Traceback" not in proc.stderr


def test_bad_scenario_file_names_file_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SHORT.replace("a = 0.55", "a = -0.55"))
    proc = swarm("sim", str(bad), cwd=tmp_path)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert "bad.toml" in line and "waypoint[1].shape.a" in line and "Traceback" not in proc.stderr


def test_fig3_writes_table_csv_and_png(short: Path, tmp_path: Path) -> None:
    out = tmp_path / "fig3"
    code = main(
        [
            "experiment",
            "fig3",
            "--scenario",
            str(short),
            "--n",
            "8",
            "--methods",
            "proposed",
            "--etas",
            "0.4",
            "--workers",
            "1",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    table = (out / "fig3.md").read_text()
    assert "proposed eta=0.4" in table and "n=8" in table
    assert (out / "fig3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "fig3.csv").read_text().startswith("method,label,eta,n")


def _radio_flags(**flags: object) -> argparse.Namespace:
    given = dict(loss=0.0, latency_steps=0, jitter_steps=0, latency_ms=0.0, jitter_ms=0.0)
    return argparse.Namespace(**{**given, "max_age": "auto", "silent_hold": None, **flags})


def test_max_age_auto_is_the_memory_the_radio_flags_need() -> None:
    # agent.core.hearing.max_age_for: latency in whole steps (jitter included) + 4 at 20% loss
    lockstep = _radio_flags(loss=0.2, latency_steps=1, jitter_steps=1)
    assert radio_from_args(lockstep)[1] == {"max_age": 6}
    realtime = _radio_flags(loss=0.2, latency_ms=150.0, jitter_ms=10.0)
    assert radio_from_args(realtime, period_s=0.1)[1] == {"max_age": 6}  # ceil(160 / 100) = 2
    assert radio_from_args(realtime, period_s=0.05)[1] == {"max_age": 8}  # ceil(160 / 50) = 4
    assert radio_from_args(_radio_flags())[1] == {"max_age": 1}  # a perfect radio
    assert radio_from_args(_radio_flags(max_age=3))[1] == {"max_age": 3}  # a number is kept
