"""How long each malformed input of the corpus (tests/bad_inputs.py) takes to be refused by the
real ``swarm`` command line (a process each, interpreter start included), the slowest case, and
the same cases' validation alone, in-process; then the validation of the largest *valid*
missions the bounds allow (agent.core.limits).

    PYTHONPATH=. python bench/bad_input_times.py [--repeat 3]

Prints one line per case (the best of ``--repeat`` runs) and the slowest; docs/bounds.md
quotes its figures.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from bad_inputs import CASES, _ellipse, run_case, scenario  # noqa: E402

from agent.codec.mission import MissionSpec, TimeMode, decode_mission, encode_mission  # noqa: E402
from agent.core import limits  # noqa: E402
from agent.core.controller import Method, Mission  # noqa: E402
from netsim.scenario.loader import ScenarioError, load_scenario, parse_scenario  # noqa: E402


def _best(fn, repeat: int) -> float:
    return min(_timed(fn)[0] for _ in range(repeat))


def _timed(fn) -> tuple[float, float]:
    """Wall seconds, and the CPU seconds (user + system) of the child processes fn ran: the
    figure a loaded machine inflates least."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    fn()
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _refuse(path: Path) -> None:
    try:
        load_scenario(path)
    except ScenarioError:
        return
    raise AssertionError("accepted")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    startup = min(
        (
            _timed(
                lambda: subprocess.run(
                    [sys.executable, "-c", "import groundstation.cli, netsim.scenario.loader"],
                    check=True,
                    cwd=ROOT,
                )
            )
            for _ in range(args.repeat)
        ),
    )
    print(
        f"interpreter + imports of groundstation.cli and the loader: "
        f"{startup[0]:.3f} s wall, {startup[1]:.3f} s CPU"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in CASES:

            def once(case=case) -> None:
                done, _want = run_case(case, Path(tmp))
                assert done.returncode == 2, (case.name, done.stderr)

            wall, cpu = min(_timed(once) for _ in range(args.repeat))
            path = Path(tmp) / f"{case.name}.toml"  # as run_case wrote it
            inproc = _best(lambda p=path: _refuse(p), args.repeat) if case.text else None
            rows.append((wall, cpu, inproc, case.name))
            shown = "-" if inproc is None else f"{inproc * 1000:7.1f} ms"
            print(f"{case.name:40s} cli {wall:6.3f} s wall {cpu:6.3f} s CPU  validation {shown}")
    slowest = max(rows)
    print(f"slowest through the CLI (wall): {slowest[3]} {slowest[0]:.3f} s (of {len(rows)})")
    by_cpu = max(rows, key=lambda r: r[1])
    print(f"slowest through the CLI (CPU): {by_cpu[3]} {by_cpu[1]:.3f} s")
    worst = max((r for r in rows if r[2] is not None), key=lambda r: r[2])
    print(f"slowest validation in-process: {worst[3]} {worst[2] * 1000:.1f} ms")

    print("largest valid missions (load = parse_scenario, codec = encode + decode):")
    for waypoints, vertices, turn in (
        (limits.MAX_POINTS // limits.MAX_VERTICES, limits.MAX_VERTICES, 0),
        (1000, 32, 0),
        (1000, 32, 10),
        (limits.MAX_WAYPOINTS, 3, 0),
    ):
        wps = tuple(
            f"center = [{w % 2}.0, 0.0]\nangle_deg = {w * turn}\n{_ellipse(vertices)}"
            for w in range(waypoints)
        )
        text = scenario(waypoints=wps)
        t = time.perf_counter()
        sc = parse_scenario(text)
        load_s = time.perf_counter() - t
        mission = Mission(sc.trajectory, sc.mission_params(), Method.PROPOSED, 0)
        spec = MissionSpec(mission, "s", TimeMode.LOCKSTEP, 1.0, 100.0)
        t = time.perf_counter()
        payload = encode_mission(spec)
        decode_mission(payload)
        codec_s = time.perf_counter() - t
        print(
            f"  {waypoints:5d} waypoints x {vertices:4d} vertices, {turn:2d} deg a leg: "
            f"load {load_s:6.2f} s, codec {codec_s:6.2f} s, {len(payload)} bytes"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
