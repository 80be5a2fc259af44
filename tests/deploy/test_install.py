"""The agent's install (`pip install .`, no extras) needs nothing simulation-only, and the agent
runs with the simulation packages absent; commands that need them say so in one line."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib

from harness import ROOT

from groundstation.cli import SIM_MODULES

AGENT_DEPENDENCIES = {"numpy", "eclipse-zenoh", "pymavlink", "pyserial", "cryptography"}
#: distributions whose import name differs
MODULE_OF = {"foxglove-sdk": "foxglove"}


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[<>=!~\[; ]", r, maxsplit=1)[0].lower() for r in requirements}


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_base_dependencies_are_the_agents_only() -> None:
    project = _project()
    base = _names(project["dependencies"])
    sim = _names(project["optional-dependencies"]["sim"])
    assert base == AGENT_DEPENDENCIES
    assert not base & sim
    # the module names the CLI recognises as "needs the sim extra"
    assert {MODULE_OF.get(name, name) for name in sim} == SIM_MODULES


_BLOCKER = f"""
import sys
BLOCKED = {sorted(SIM_MODULES)!r}
class Block:  # as if `pip install .` had been run without the sim extra
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, Block())
"""


def _run_blocked(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _BLOCKER + code],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip


def test_the_agent_runs_without_the_simulation_packages() -> None:
    proc = _run_blocked(
        "import importlib, pkgutil, agent\n"
        "names = sorted(m.name for m in pkgutil.walk_packages(agent.__path__, 'agent.'))\n"
        "for n in names: importlib.import_module(n)\n"
        "print(len(names))\n"
        "from groundstation.cli import main\n"
        "sys.exit(main(['agent', '--id', '0', '--vehicle', 'serial:relative/path',\n"
        "               '--insecure-plain-tcp']))\n"
    )
    assert proc.returncode == 2, proc.stderr  # got as far as checking the endpoint
    assert int(proc.stdout) >= 20  # every module of agent/ imported
    assert "absolute path" in proc.stderr and "Traceback" not in proc.stderr


def test_a_simulation_command_without_the_extra_says_so_in_one_line() -> None:
    proc = _run_blocked("from groundstation.cli import main\nsys.exit(main(['sim', 'corridor']))")
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    prefix = "error: this command needs the simulation extra (pip install 'cvt-swarm[sim]'): "
    assert line.startswith(prefix)
    assert line.removeprefix(prefix).removeprefix("no module ").strip("'") in SIM_MODULES
