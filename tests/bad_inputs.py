"""A corpus of malformed scenarios and operator commands (agent.core.limits, docs/bounds.md).

Each case is a scenario text (or none), the ``swarm`` arguments that read it (``{file}`` is
replaced by its path) and a regex the one stderr line must match: the file's path and the
field.  Used by tests/netsim/test_bad_scenarios.py and bench/bad_input_times.py (next to harness.py,
on the tests' path).
"""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from agent.core import limits


def scenario(
    *,
    n: int | str = 5,
    swarm_extra: str = "",
    run: str = "",
    waypoints: tuple[str, ...] = (),
    top: str = "",
) -> str:
    """A small valid scenario (two ellipse waypoints) with the given parts replaced."""
    shape = 'shape = { kind = "ellipse", a = 0.6, b = 0.4, vertices = 8 }'
    wps = waypoints or (
        f"center = [0.0, 0.0]\n{shape}",
        f"center = [1.0, 0.0]\n{shape}",
    )
    body = "".join(f"[[waypoint]]\n{w}\n" for w in wps)
    return f'name = "bad"\n{top}\n[swarm]\nn = {n}\nseed = 1\n{swarm_extra}\n[run]\n{run}\n{body}'


def _ellipse(vertices: int, a: float = 0.6, b: float = 0.4) -> str:
    return f'shape = {{ kind = "ellipse", a = {a!r}, b = {b!r}, vertices = {vertices} }}'


def _polygon(count: int) -> str:
    import math

    pts = ", ".join(
        f"[{0.5 * math.cos(2 * math.pi * i / count):.6f}, "
        f"{0.5 * math.sin(2 * math.pi * i / count):.6f}]"
        for i in range(count)
    )
    return f'shape = {{ kind = "polygon", points = [{pts}] }}'


DEEP = "[" * 5000 + "]" * 5000
DEEP_TABLE = "{a = " * 3000 + "1" + "}" * 3000


@dataclass(frozen=True)
class Case:
    name: str
    text: str | None  #: the scenario file's content, or None (no file)
    argv: tuple[str, ...]  #: swarm arguments; "{file}" is the file's path
    field: str  #: regex the stderr line must match after the file's path


SIM = ("sim", "{file}", "--no-plot", "--max-steps", "1")


def _one_waypoint(name: str, shape: str, field: str) -> Case:
    """A scenario of one waypoint at the origin with this shape, through ``swarm sim``."""
    return Case(name, scenario(waypoints=(f"center = [0.0, 0.0]\n{shape}",)), SIM, field)


MANY_VERTICES = limits.MAX_VERTICES + 1

FILE_CASES: tuple[Case, ...] = (
    Case("n-1e5", scenario(n=100_000), SIM, r"swarm\.n: must be 1\.\.1000 robots"),
    Case("n-2^63-1", scenario(n=2**63 - 1), SIM, r"swarm\.n: must be 1\.\.1000 robots"),
    Case("n-2^70", scenario(n=2**70), SIM, r"swarm\.n: must be 1\.\.1000 robots"),
    Case(
        "deep-array",
        scenario(waypoints=(f"center = {DEEP}\n{_ellipse(8)}",)),
        SIM,
        r"waypoint\[0\]\.center: arrays or tables nested too deep",
    ),
    Case(
        "deep-inline-table",
        scenario(top=f"junk = {DEEP_TABLE}"),
        SIM,
        r"junk: arrays or tables nested too deep",
    ),
    _one_waypoint(
        "vertices-1e6",
        _ellipse(1_000_000),
        r"waypoint\[0\]\.shape\.vertices: must be 3\.\.4096 vertices",
    ),
    _one_waypoint(
        "vertices-codec-limit+1",
        _ellipse(MANY_VERTICES),
        r"waypoint\[0\]\.shape\.vertices: must be 3\.\.4096 vertices",
    ),
    Case(
        "rectangle-vertices",
        scenario(
            waypoints=(
                'center = [0, 0]\nshape = { kind = "rectangle", width = 1, height = 1, '
                "vertices = 8000 }",
            )
        ),
        SIM,
        r"waypoint\[0\]\.shape\.vertices: must be 3\.\.4096 vertices",
    ),
    _one_waypoint(
        "polygon-points",
        _polygon(5000),
        r"waypoint\[0\]\.shape\.points: must be 3\.\.4096 vertices",
    ),
    Case(
        "waypoints-x-vertices",
        scenario(waypoints=tuple(f"center = [{w}.0, 0.0]\n{_ellipse(400)}" for w in range(100))),
        SIM,
        r"waypoint: 100 waypoints of 400 vertices are 40000 points, more than 32768",
    ),
    Case(
        "radius-1e308",
        scenario(swarm_extra="radius = 1e308"),
        SIM,
        r"swarm\.radius: r = 1e\+308 is outside",
    ),
    Case(
        "radius-1e-300",
        scenario(swarm_extra="radius = 1e-300"),
        SIM,
        r"swarm\.radius: r = 1e-300 is outside",
    ),
    Case(
        "center-1e308",
        scenario(
            waypoints=(f"center = [0, 0]\n{_ellipse(8)}", f"center = [1e308, 0]\n{_ellipse(8)}")
        ),
        SIM,
        r"waypoint\[1\]\.center\[0\]: must be within \+-1e\+09",
    ),
    Case(
        "center-beyond-extent",
        scenario(
            waypoints=(f"center = [0, 0]\n{_ellipse(8)}", f"center = [5000, 0]\n{_ellipse(8)}")
        ),
        SIM,
        r"waypoint\[1\]\.center: coordinate 5000 is beyond 1000 sqrt\(A\)",
    ),
    _one_waypoint(
        "semi-axis-1e200",
        _ellipse(8, a=1e200),
        r"waypoint\[0\]\.shape\.a: must be within \+-1e\+09",
    ),
    _one_waypoint(
        "region-too-small",
        _ellipse(8, a=1e-9, b=1e-9),
        r"waypoint\[0\]\.shape: the largest region's size sqrt\(A\) = .* is outside",
    ),
    Case(
        "angle-1e300",
        scenario(
            waypoints=(
                f"center = [0, 0]\n{_ellipse(8)}",
                f"center = [1, 0]\nangle_deg = 1e300\n{_ellipse(8)}",
            )
        ),
        SIM,
        r"waypoint\[1\]\.angle_deg: must be within \+-1e\+06 degrees",
    ),
    Case(
        "leg-of-many-turns",
        scenario(
            waypoints=(
                f"center = [0, 0]\n{_ellipse(8)}",
                f"center = [1, 0]\nangle_deg = 999999\n{_ellipse(8)}",
            )
        ),
        SIM,
        r"waypoint\[0\]->waypoint\[1\]: the leg is .* long, beyond 10000 sqrt\(A\)",
    ),
    Case(
        "max-steps-1e12",
        scenario(run="max_steps = 1000000000000"),
        SIM,
        r"run\.max_steps: must be 1\.\.1000000 steps",
    ),
    Case(
        "file-too-big",
        scenario() + "#" * (limits.MAX_MISSION_BYTES + 1),
        SIM,
        r"is \d+ bytes, more than 4194304",
    ),
)

#: the other commands that read a scenario file, each given some of the files above
READERS = {
    "up": ("up", "{file}"),
    "fig3": ("experiment", "fig3", "--scenario", "{file}"),
    "gs-mission-load": ("gs", "mission", "load", "{file}"),
    "gs-serve": ("gs", "serve", "{file}"),
}
_SOME = ("n-2^63-1", "deep-array", "vertices-codec-limit+1", "radius-1e308")

CASES: tuple[Case, ...] = (
    *FILE_CASES,
    *(
        Case(f"{reader}-{c.name}", c.text, argv, c.field)
        for reader, argv in READERS.items()
        for c in FILE_CASES
        if c.name in _SOME
    ),
    # flags (no file: the flag is the field)
    Case("sim-n", None, ("sim", "corridor", "-n", "100000"), r"argument -n: must be 1\.\.1000"),
    Case("up-n", None, ("up", "corridor", "-n", "5000"), r"argument -n: must be 1\.\.1000"),
    Case(
        "fig3-n",
        None,
        ("experiment", "fig3", "--n", "10,100000"),
        r"argument --n: must be 1\.\.1000 robots",
    ),
    Case(
        "gs-mission-load-n",
        None,
        ("gs", "mission", "load", "corridor", "-n", "100000"),
        r"argument -n: must be 1\.\.1000 robots",
    ),
    Case(
        "up-scale-m",
        None,
        ("up", "corridor", "--scale-m", "1e300"),
        r"--scale-m: the mission reaches .* beyond 1e\+06 m",
    ),
    Case(
        "sim-max-steps",
        None,
        ("sim", "corridor", "--max-steps", "100000000000"),
        r"argument --max-steps: must be 1\.\.1000000 steps",
    ),
    Case(
        "gs-waypoint-add-1e308",
        None,
        ("gs", "waypoint", "add", "1e308", "1e308"),
        r"argument x: must be within \+-1e\+09",
    ),
    Case(
        "gs-waypoint-add-angle",
        None,
        ("gs", "waypoint", "add", "1", "2", "1e300"),
        r"argument theta: must be within \+-1e\+06 degrees",
    ),
    Case(
        "gs-waypoint-add-nan",
        None,
        ("gs", "waypoint", "add", "nan", "0"),
        r"argument x: must be finite",
    ),
)


ROOT = Path(__file__).resolve().parents[1]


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
