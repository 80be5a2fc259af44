"""The built wheel is enough: installed into a fresh venv, away from the checkout, it holds the
shipped scenarios and the Foxglove layout, and `swarm sim corridor` gives the in-process
simulator's summary.

The fresh venv gets only the wheel; the third-party packages it needs are the running
interpreter's (a ``.pth`` line naming its site-packages), so the test installs nothing from a
registry but the build backend pip's isolated build asks for.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

from harness import ROOT

from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.simulator import SimConfig, run

#: what the build reads: the project file, the readme it names, the packages
SOURCES = ("pyproject.toml", "README.md", "agent", "netsim", "groundstation")
N = 12  # robots: the corridor succeeds with them in a couple of seconds


def _run(*cmd: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # nothing of the checkout
    proc = subprocess.run(
        [str(c) for c in cmd], capture_output=True, text=True, timeout=240, cwd=cwd, env=env
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def _install_wheel(tmp_path: Path) -> Path:
    """Build the wheel from a copy of the sources, install it into a fresh venv; its bin/."""
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(ROOT / name, src / name)
    dist = tmp_path / "dist"
    _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", dist, src, cwd=tmp_path)
    (wheel,) = dist.glob("cvt_swarm-*.whl")
    venv = tmp_path / "venv"
    _run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path)
    python = venv / "bin" / "python"
    site = Path(_run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])",
                     cwd=tmp_path).stdout.strip())  # fmt: skip
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "deps.pth").write_text("".join(f"{d}\n" for d in sorted(deps)))
    _run(sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "-q", wheel,
         cwd=tmp_path)  # fmt: skip
    return venv / "bin"


def test_the_installed_wheel_runs_a_shipped_scenario(tmp_path: Path) -> None:
    bin_dir = _install_wheel(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()

    where = _run(bin_dir / "python", "-c",
                 "import json, agent, netsim, groundstation\n"
                 "from netsim.scenario.shipped import SCENARIO_DIR\n"
                 "from groundstation.record.foxglove_layout import LAYOUT_PATH, layout_json\n"
                 "print(json.dumps({'packages': [agent.__file__, netsim.__file__,\n"
                 "  groundstation.__file__], 'scenarios': sorted(p.name for p in\n"
                 "  SCENARIO_DIR.glob('*.toml')), 'layout': LAYOUT_PATH.read_text() ==\n"
                 "  layout_json()}))", cwd=elsewhere)  # fmt: skip
    found = json.loads(where.stdout)
    venv = bin_dir.parent.resolve()
    assert all(Path(f).resolve().is_relative_to(venv) for f in found["packages"]), found
    assert found["scenarios"] == sorted(p.name for p in SCENARIO_DIR.glob("*.toml"))
    assert found["layout"]

    out = tmp_path / "out"
    sim = _run(bin_dir / "swarm", "sim", "corridor", "-n", str(N), "--json", "--no-plot",
               "--out", out, cwd=elsewhere)  # fmt: skip
    summary = json.loads(sim.stdout)

    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    config = SimConfig(
        sc.trajectory,
        sc.mission_params(n=N),
        seed=sc.seed,
        fault=sc.fault,
        max_steps=sc.max_steps,
        cvt_tolerance=sc.cvt_tolerance,
    )
    expected = json.loads(json.dumps(run(config).summary()))
    assert summary.pop("csv") == str(out / f"corridor-proposed-n{N}.csv")
    assert summary["success"] is True
    assert summary == expected  # steps, coverage, faults: the same numbers
