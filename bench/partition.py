"""What a partition does to the swarm: the lab's partition mission, run and measured.

``python bench/partition.py [--runs 4] [--bare] [-- extra swarm up flags]`` (root, the lab's
namespaces): runs ``swarm up corridor -n 9 --realtime --period-s 0.3 --hosts netns
--partition 0-2@2+5 --no-fault --max-steps 200 --max-age 2 --silent-hold 40``
(tests/e2e/test_lab.py's partition test; ``--bare`` leaves out the last two flags, the
method without its partition rule) ``--runs`` times with the extra flags (e.g. ``--max-age
8``) and prints one line per run from its summary, report and per-step CSV (docs/lab.md,
"What a partition does to the swarm, measured"):

* ``cut`` / ``heal``: the steps of the cut and the heal (the report's lab events);
* ``n_min cut``: the smallest distance between two robots (the CSV's n_min, in r) from the
  cut to 3 s after the heal; ``n_min run``: over the whole run, and the step and the two
  robots of the closest pair (the true positions, ``--positions-out``);
* ``collided``: steps with a pair closer than the safety distance (the CSV's collisions);
* ``spread``: the largest spread of the region estimates (progress) during the cut;
* ``back``: steps after the heal until the spread is below 0.3 with 90% coverage (disks);
* ``steps``, ``success`` and ``failure`` from the summary.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

PERIOD_S = 0.3
MISSION = [
    "corridor", "-n", "9", "--realtime", "--period-s", str(PERIOD_S), "--hosts", "netns",
    "--partition", "0-2@2+5", "--no-fault", "--max-steps", "200",
]  # fmt: skip
#: the partition rule (agent.core.hearing, "Partitions"; groundstation.launch.silence)
SILENT_HOLD = ["--max-age", "2", "--silent-hold", "40"]


def closest_pair(positions: np.ndarray) -> tuple[int, int, int]:
    """(step, robot, robot) of the two robots closest over a run's per-step positions
    (steps x robots x 2, NaN for a robot gone)."""
    d = np.linalg.norm(positions[:, :, None, :] - positions[:, None, :, :], axis=-1)
    n = positions.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    k, a, b = np.unravel_index(np.nanargmin(np.where(np.isnan(d), np.inf, d)), d.shape)
    return int(k), int(min(a, b)), int(max(a, b))


def measured(
    summary: dict, report: dict, rows: list[dict[str, float]], positions: np.ndarray
) -> dict[str, object]:
    """One run's line (module docstring) from its summary, report, CSV rows and positions."""
    events = report["lab"]["events"]
    cut_s, heal_s = events[0]["t_s"], events[1]["t_s"]
    during = [x for x in rows if cut_s <= x["step"] * PERIOD_S < heal_s]
    window = [x for x in rows if cut_s <= x["step"] * PERIOD_S < heal_s + 3.0]
    back = next(
        (
            x["step"] - heal_s / PERIOD_S
            for x in rows
            if x["step"] * PERIOD_S >= heal_s
            and x["progress_spread"] < 0.3
            and x["coverage_disk"] >= 0.9
        ),
        None,
    )
    return {
        "cut": round(cut_s / PERIOD_S, 1),
        "heal": round(heal_s / PERIOD_S, 1),
        "n_min cut": round(min(x["n_min"] for x in window), 4) if window else None,
        "n_min run": round(min(x["n_min"] for x in rows), 4),
        "closest (step, robots)": closest_pair(positions),
        "collided": sum(1 for x in rows if x["collisions"] > 0),
        "spread": round(max(x["progress_spread"] for x in during), 2) if during else None,
        "back": None if back is None else round(back, 1),
        "steps": summary["steps"],
        "success": summary["success"],
        "failure": summary.get("failure", ""),
    }


def run_once(extra: list[str]) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="partition-") as tmp:
        out, report = Path(tmp) / "out", Path(tmp) / "report.json"
        positions = Path(tmp) / "positions.npy"
        proc = subprocess.run(
            [sys.executable, "-m", "groundstation.cli", "up", *MISSION, "--out", str(out),
             "--report", str(report), "--positions-out", str(positions), "--json", *extra],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        if proc.returncode not in (0, 1):
            raise SystemExit(f"swarm up exited {proc.returncode}: {proc.stderr[-2000:]}")
        summary = json.loads(proc.stdout.strip().splitlines()[-1])
        with open(summary["csv"], newline="") as f:
            rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
        return measured(summary, json.loads(report.read_text()), rows, np.load(positions))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--bare", action="store_true", help="without " + " ".join(SILENT_HOLD))
    parser.add_argument("extra", nargs="*", help="more swarm up flags (after --)")
    args = parser.parse_args(argv)
    extra = [*([] if args.bare else SILENT_HOLD), *args.extra]
    print("swarm up", *MISSION, *extra)
    for i in range(args.runs):
        print(i, json.dumps(run_once(extra)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
