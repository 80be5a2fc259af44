"""`swarm agent --config FILE` (agent.runtime.config_file) and the deploy/ examples."""

from __future__ import annotations

import configparser
import shlex
import subprocess
from pathlib import Path

import pytest
from harness import ROOT, swarm

from agent.main import config_from_args, parse_args
from agent.net.inbox import InboxMode

EXAMPLE = ROOT / "deploy" / "agent.toml"
UNIT = ROOT / "deploy" / "cvt-swarm-agent.service"


def _identity(tmp_path: Path) -> list[str]:
    """Flags naming identity files that exist (the example's are on a companion computer)."""
    flags = []
    for flag in ("--tls-ca", "--tls-certificate", "--tls-key"):
        path = tmp_path / flag[2:]
        path.write_text("PEM")
        path.chmod(0o600)
        flags += [flag, str(path)]
    return flags


def test_the_example_config_names_its_identity() -> None:
    args = parse_args(["--config", str(EXAMPLE)])
    assert args.tls_ca == "/etc/cvt-swarm/ca.pem"
    assert (args.tls_certificate, args.tls_key) == (
        "/etc/cvt-swarm/robot3.pem", "/etc/cvt-swarm/robot3.key",
    )  # fmt: skip
    assert not args.insecure_plain_tcp


def test_the_example_config_parses_to_its_settings(tmp_path: Path) -> None:
    config = config_from_args(parse_args(["--config", str(EXAMPLE), *_identity(tmp_path)]))
    assert (config.robot, config.swarm, config.system_id) == (3, "field", 1)
    assert config.vehicle_url == "serial:/dev/ttyACM0:921600"
    assert config.inbox is InboxMode.DIRECT
    assert config.signing_key == "/etc/cvt-swarm/signing.key"
    assert config.signing_state == "/var/lib/cvt-swarm/signing.timestamp"
    assert (config.geofence_margin_m, config.max_step_m) == (20.0, 15.0)
    assert (config.zenoh_timeout_s, config.vehicle_timeout_s) == (5.0, 3.0)
    assert config.zenoh.mode == "client"
    assert config.zenoh.connect == ("tls/192.168.1.10:7448",)
    assert config.zenoh.tls is not None and not config.zenoh.insecure_plain_tcp


def test_flags_win_over_the_file(tmp_path: Path) -> None:
    ids = _identity(tmp_path)
    config = config_from_args(
        parse_args(["--config", str(EXAMPLE), "--id", "7", "--sysid", "8", *ids])
    )
    assert (config.robot, config.system_id, config.swarm) == (7, 8, "field")
    more = config_from_args(parse_args(["--config", str(EXAMPLE), "--connect", "tls/h:1", *ids]))
    assert more.zenoh.connect == ("tls/192.168.1.10:7448", "tls/h:1")  # a list grows


def test_the_unit_starts_the_agent_on_the_example_config_path() -> None:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str  # type: ignore[assignment,method-assign]  # systemd keys: case
    unit.read(UNIT)
    argv = shlex.split(unit["Service"]["ExecStart"])
    assert argv[1:] == ["agent", "--config", "/etc/cvt-swarm/agent.toml"]
    assert argv[0].endswith("/bin/swarm")
    assert unit["Service"]["RestartPreventExitStatus"] == "2"  # a bad config: no restart loop
    assert unit["Service"]["StateDirectory"] == "cvt-swarm"  # the signing timestamp's home
    assert unit["Service"]["KillSignal"] == "SIGTERM"


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ('id = 1\ncolour = "red"\n', "unknown key 'colour' (known: access_control, arm, connect, "),
        ('id = "3"\n', "id must be an integer, got str '3'"),
        ("id = 1\ndirect = 1\n", "direct must be true or false, got int 1"),
        ('id = 1\nconnect = "tcp/h:7447"\n', "connect must be a list of strings"),
        ('id = 1\nzenoh_mode = "mesh"\n', "zenoh_mode must be one of client, peer, router"),
        ("id = 1\nmax_step_m = true\n", "max_step_m must be a number, got bool True"),
        ("id = \n", "not TOML: "),
    ],
)
def test_bad_config_files_give_one_line_and_exit_2(
    tmp_path: Path, content: str, message: str
) -> None:
    path = tmp_path / "agent.toml"
    path.write_text(content)
    proc = subprocess.run(
        swarm("agent", "--config", str(path)), capture_output=True, text=True, timeout=60,
        cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(f"swarm agent: config {path}: {message}"), line


def test_a_missing_config_file_and_a_missing_id(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="No such file"):
        parse_args(["--config", str(tmp_path / "nope.toml")])
    (tmp_path / "a.toml").write_text('swarm = "s"\n')
    with pytest.raises(ValueError, match="--id"):
        parse_args(["--config", str(tmp_path / "a.toml")])
