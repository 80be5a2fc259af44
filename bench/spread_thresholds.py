"""The spread alarm's thresholds (eq. 1's fourth term, docs/radio.md): the runs they were chosen on.

``python bench/spread_thresholds.py WARNING ALARM [--workers 2]``: the proposed method at 30%
and 50% loss, latency 0 (where the term acts: with latency it is 0), ``max_age`` 8, both
shipped scenarios, n = 20 and 50, three seeds each (the radio sweep's: corridor 1, 2, 3,
two_rooms 2, 3, 4), with ``spread_warning`` and ``spread_alarm`` set in a copy of each
scenario's ``[params]``.  Prints one line per run (scenario, n, seed, loss, success, steps,
n_min / r, failure) and a last line: failures, the smallest n_min, how many below 0.05 r,
and the steps of all runs together.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "netsim" / "scenario" / "data"
SEEDS = {"corridor": (1, 2, 3), "two_rooms": (2, 3, 4)}


class Row(NamedTuple):
    scenario: str
    n: int
    seed: int
    loss: float
    success: bool
    steps: int
    n_min: float
    failure: str


def with_thresholds(scenario: str, warning: float, alarm: float, folder: Path) -> Path:
    """A copy of the shipped ``scenario`` with the two thresholds in its [params]."""
    text = (DATA / f"{scenario}.toml").read_text()
    extra = f"spread_warning = {warning}\nspread_alarm = {alarm}\n"
    if "\n[params]\n" in text:
        text = text.replace("\n[params]\n", "\n[params]\n" + extra, 1)
    else:
        text += "\n[params]\n" + extra
    path = folder / f"{scenario}.toml"
    path.write_text(text)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("warning", type=float)
    parser.add_argument("alarm", type=float)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="spread-") as tmp:
        folder = Path(tmp)
        files = {s: with_thresholds(s, args.warning, args.alarm, folder) for s in SEEDS}
        jobs = [
            (s, n, seed, loss)
            for n in (20, 50)
            for s in SEEDS
            for loss in (0.3, 0.5)
            for seed in SEEDS[s]
        ]

        def run(job: tuple[str, int, int, float]) -> Row:
            s, n, seed, loss = job
            out = folder / f"{s}-{n}-{seed}-{loss}"
            proc = subprocess.run(
                [sys.executable, "-m", "groundstation.cli", "sim", str(files[s]), "-n", str(n),
                 "--seed", str(seed), "--loss", str(loss), "--max-age", "8", "--no-plot",
                 "--json", "--out", str(out)],
                capture_output=True, text=True, check=False, cwd=ROOT,
            )  # fmt: skip
            if proc.returncode not in (0, 1):  # 1: the run failed, which is a result
                raise SystemExit(f"swarm sim exited {proc.returncode}: {proc.stderr[-2000:]}")
            d = json.loads(proc.stdout.strip().splitlines()[-1])
            n_min = round(d["n_min"], 4)
            return Row(s, n, seed, loss, d["success"], d["steps"], n_min, d["failure"])

        with ThreadPoolExecutor(args.workers) as pool:
            rows = list(pool.map(run, jobs))
    for row in rows:
        print(*row)
    print(
        f"warning {args.warning} r, alarm {args.alarm} r: "
        f"failures {sum(1 for r in rows if not r.success)} of {len(rows)}, "
        f"smallest n_min {min(r.n_min for r in rows)}, "
        f"below 0.05 r: {sum(1 for r in rows if r.n_min < 0.05)}, "
        f"steps {sum(r.steps for r in rows)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
