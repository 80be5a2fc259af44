"""The import contract (pyproject.toml `[tool.importlinter]`, docs/layout.md): `lint-imports` keeps
every contract on the checkout, and breaks the right one when a violation is put into a copy.

The violations are function-level imports, the kind that hid three import cycles before the
restructure: import-linter's graph (grimp) reads every import statement, not only the top ones.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from harness import ROOT

PACKAGES = ("agent", "netsim", "groundstation")
#: contract id -> its name, as lint-imports prints it
CONTRACTS = {
    c["id"]: c["name"]
    for c in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"][
        "contracts"
    ]
}


def _lint_imports(root: Path, *contracts: str) -> subprocess.CompletedProcess[str]:
    """Run `lint-imports` (the real tool) on the packages under ``root``: the given contracts, or
    all of them."""
    env = {**os.environ, "PYTHONPATH": str(root)}  # the copy's packages, not the installed ones
    only = [arg for contract in contracts for arg in ("--contract", contract)]
    return subprocess.run(
        [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
         "sys.exit(lint_imports_command())", "--no-cache", "--no-logo", *only],
        capture_output=True, text=True, timeout=60, cwd=root, env=env,
    )  # fmt: skip


@pytest.fixture(scope="module")
def checkout() -> subprocess.CompletedProcess[str]:
    return _lint_imports(ROOT)


@pytest.mark.parametrize("contract", sorted(CONTRACTS))
def test_the_checkout_keeps_the_contract(
    contract: str, checkout: subprocess.CompletedProcess[str]
) -> None:
    assert f"\n{CONTRACTS[contract]} KEPT\n" in checkout.stdout, checkout.stdout + checkout.stderr


#: contract id -> (module file, code appended to it, the line lint-imports must report)
VIOLATIONS = {
    "layers": (
        "netsim/sim/metrics.py",
        "def _hidden():\n    from groundstation import cli\n",
        "netsim.sim.metrics -> groundstation.cli",
    ),
    "agent-layers": (
        "agent/mavlink/link.py",
        "def _hidden():\n    from agent.net import topics\n",
        "agent.mavlink.link -> agent.net.topics",
    ),
    "pure-core": (
        "agent/core/units.py",
        "def _hidden():\n    import time\n",
        "agent.core.units -> time",
    ),
    "pure-codec": (
        "agent/codec/wire.py",
        "def _hidden():\n    import socket\n",
        "agent.codec.wire -> socket",
    ),
    "offline-sim": (
        "netsim/scenario/loader.py",
        "def _hidden():\n    import zenoh\n",
        "netsim.scenario.loader -> zenoh",
    ),
    # agent.core.controller imports agent.core.speed; the way back closes a cycle
    "acyclic": (
        "agent/core/speed.py",
        "def _hidden():\n    from agent.core import controller\n",
        "No cycles are allowed in agent.core.",
    ),
}


def test_every_contract_has_a_violation_test() -> None:
    assert sorted(VIOLATIONS) == sorted(CONTRACTS)


@pytest.mark.parametrize("contract", sorted(VIOLATIONS))
def test_a_violation_breaks_its_contract(contract: str, tmp_path: Path) -> None:
    for package in PACKAGES:
        shutil.copytree(
            ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    path, code, reported = VIOLATIONS[contract]
    with (tmp_path / path).open("a") as module:
        module.write("\n\n" + code)
    proc = _lint_imports(tmp_path, contract)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "0 kept, 1 broken" in proc.stdout
    assert reported in proc.stdout
