"""Tests of groundstation.analysis.plots: the snapshot choice, and both PNGs from a tiny real
run."""

from __future__ import annotations

import math
import struct
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

from agent.core.controller import Method
from agent.core.params import Params
from agent.core.region import Pose, Trajectory
from groundstation.analysis import plots
from groundstation.analysis.plots import fig3_figure, mission_figure, series_colour, snapshot_steps
from netsim.sim.simulator import SimConfig, SimResult, run

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class _Fault:
    fraction: float
    at_progress: float


def _ellipse(a: float, b: float, v: int = 16) -> np.ndarray:
    t = np.arange(v) * 2 * np.pi / v
    return np.column_stack([a * np.cos(t), b * np.sin(t)])


def _tiny_config(fault: _Fault | None) -> SimConfig:
    """Ten robots, two waypoints: the region shifts, turns 30 degrees and shrinks a bit."""
    traj = Trajectory(
        (
            Pose((0.0, 0.0), 0.0, _ellipse(0.6, 0.4)),
            Pose((0.8, 0.2), math.radians(30), _ellipse(0.5, 0.4)),
        )
    )
    params = Params.for_swarm(10, traj.max_area(), eta=0.4)
    return SimConfig(traj, params, Method.PROPOSED, seed=0, fault=fault, max_steps=400)


@pytest.fixture(scope="module")
def faulty() -> SimResult:
    result = run(_tiny_config(_Fault(fraction=0.2, at_progress=0.5)))
    assert result.removed_at is not None and result.removed  # the fixture is what we think
    return result


@pytest.fixture(scope="module")
def clean() -> SimResult:
    return run(_tiny_config(None))


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def _fake(last: int, removed_at: int | None) -> SimpleNamespace:
    """Just what snapshot_steps reads."""
    return SimpleNamespace(metrics={"step": list(range(last + 1))}, removed_at=removed_at)


# --------------------------------------------------------------------------- snapshot_steps


def test_snapshot_steps_of_a_real_run_include_first_last_and_removal(faulty: SimResult) -> None:
    last = len(faulty.metrics["step"]) - 1
    steps = snapshot_steps(faulty, 4)
    assert steps[0] == 0
    assert steps[-1] == last
    assert faulty.removed_at in steps
    assert steps == sorted(set(steps))
    assert 4 <= len(steps) <= 5
    assert all(0 <= s <= last for s in steps)


def test_snapshot_steps_without_fault_are_evenly_spread(clean: SimResult) -> None:
    last = len(clean.metrics["step"]) - 1
    steps = snapshot_steps(clean, 3)
    assert steps == [0, round(last / 2), last]


def test_snapshot_steps_even_spread_exactly() -> None:
    assert snapshot_steps(_fake(90, None), 4) == [0, 30, 60, 90]
    assert snapshot_steps(_fake(90, None), 2) == [0, 90]


def test_snapshot_steps_removal_far_from_others_is_added() -> None:
    assert snapshot_steps(_fake(90, 45), 4) == [0, 30, 45, 60, 90]


def test_snapshot_steps_removal_close_to_an_interior_step_replaces_it() -> None:
    # 33 is within a third of the spacing (30) of 30: it takes its place
    assert snapshot_steps(_fake(90, 33), 4) == [0, 33, 60, 90]


def test_snapshot_steps_removal_at_an_end_or_an_existing_step_is_not_doubled() -> None:
    assert snapshot_steps(_fake(90, 0), 4) == [0, 30, 60, 90]
    assert snapshot_steps(_fake(90, 90), 4) == [0, 30, 60, 90]
    assert snapshot_steps(_fake(90, 60), 4) == [0, 30, 60, 90]
    # two snapshots: no interior step to replace, the removal is added
    assert snapshot_steps(_fake(90, 2), 2) == [0, 2, 90]


def test_snapshot_steps_short_runs_and_bad_counts() -> None:
    assert snapshot_steps(_fake(2, None), 6) == [0, 1, 2]
    assert snapshot_steps(_fake(0, None), 4) == [0]
    with pytest.raises(ValueError):
        snapshot_steps(_fake(10, None), 1)
    with pytest.raises(ValueError):
        snapshot_steps(SimpleNamespace(metrics={"step": []}, removed_at=None), 4)


# --------------------------------------------------------------------------- mission_figure


def test_mission_figure_writes_a_1600x1000_png(faulty: SimResult, tmp_path: Path) -> None:
    backend = matplotlib.get_backend()
    out = mission_figure(faulty, tmp_path / "sub" / "mission.png")
    assert out == tmp_path / "sub" / "mission.png"
    assert out.is_file()
    assert _png_size(out) == (1600, 1000)
    assert out.stat().st_size > 20_000  # something was drawn
    assert matplotlib.get_backend() == backend  # no global backend switch
    if "matplotlib.pyplot" in sys.modules:  # and no figure left in pyplot's registry
        assert sys.modules["matplotlib.pyplot"].get_fignums() == []


def test_mission_figure_with_title_and_other_counts(clean: SimResult, tmp_path: Path) -> None:
    out = mission_figure(clean, str(tmp_path / "m.png"), title="tiny run", snapshots=2)
    assert isinstance(out, Path)
    assert _png_size(out) == (1600, 1000)
    out = mission_figure(clean, tmp_path / "m6.png", snapshots=6)
    assert _png_size(out) == (1600, 1000)


def test_mission_figure_copes_with_non_finite_metrics(clean: SimResult, tmp_path: Path) -> None:
    metrics = {k: list(v) for k, v in clean.metrics.items()}
    metrics["n_min"][0] = math.inf  # e.g. a lone robot: no neighbour
    broken = replace(clean, metrics=metrics, success=False, failure="disconnected at step 0")
    out = mission_figure(broken, tmp_path / "broken.png")
    assert _png_size(out) == (1600, 1000)


def test_module_does_not_use_pyplot() -> None:
    assert not hasattr(plots, "plt")
    source = Path(plots.__file__).read_text()
    assert "import matplotlib.pyplot" not in source
    assert "from matplotlib import pyplot" not in source
    assert "matplotlib.use(" not in source


# --------------------------------------------------------------------------- fig3_figure


def _rows() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for n in (10, 20, 50, 100):
        for method, eta, cov, steps in (
            ("lloyd", 0.02, 0.84, 500),
            ("ff14", 0.1, 0.83, 80),
            ("proposed", 0.2, 0.97, 140),
            ("proposed", 0.4, 0.95, 90),
            ("proposed", 0.6, 0.93, 70),
            ("proposed", 0.3, 0.96, 110),  # an eta without a paper colour
        ):
            if method == "lloyd" and n == 100:
                continue
            rows.append(
                {
                    "method": method,
                    "eta": eta,
                    "n": n,
                    "coverage_mean": cov,
                    "coverage_sd": 0.02,
                    "steps": round(steps * math.sqrt(n / 10)),
                    "success": True,
                }
            )
    # failures: none succeeded (no step count), some succeeded (a count), no coverage at all
    rows.append(
        {
            "method": "lloyd",
            "eta": 0.05,
            "n": 100,
            "coverage_mean": 0.6,
            "coverage_sd": 0.1,
            "steps": None,
            "success": False,
        }
    )
    rows.append(
        {
            "method": "ff14",
            "eta": 0.2,
            "n": 200,
            "coverage_mean": 0.75,
            "coverage_sd": 0.05,
            "steps": 310.5,
            "success": False,
        }
    )
    rows.append(
        {
            "method": "proposed",
            "eta": 0.6,
            "n": 200,
            "coverage_mean": math.nan,
            "coverage_sd": math.nan,
            "steps": None,
            "success": False,
        }
    )
    # a faster baseline trial at the same n that failed: the successful one is shown
    rows.append(
        {
            "method": "ff14",
            "eta": 0.3,
            "n": 50,
            "coverage_mean": 0.7,
            "coverage_sd": 0.1,
            "steps": 40,
            "success": False,
        }
    )
    return rows


def test_fig3_figure_writes_a_1600x1000_png(tmp_path: Path) -> None:
    out = fig3_figure(_rows(), tmp_path / "fig3.png")
    assert out.is_file()
    assert _png_size(out) == (1600, 1000)
    assert out.stat().st_size > 20_000


def test_fig3_figure_single_n_and_only_failures(tmp_path: Path) -> None:
    rows = [
        {
            "method": "proposed",
            "eta": 0.4,
            "n": 50,
            "coverage_mean": 0.9,
            "coverage_sd": 0.01,
            "steps": None,
            "success": False,
        },
    ]
    out = fig3_figure(rows, tmp_path / "one.png")
    assert _png_size(out) == (1600, 1000)


def test_fig3_figure_needs_rows(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        fig3_figure([], tmp_path / "none.png")


def test_series_colours_follow_the_paper() -> None:
    assert series_colour("lloyd", 0.05) == series_colour("lloyd", None)
    paper = {
        series_colour("lloyd", None),
        series_colour("ff14", None),
        series_colour("proposed", 0.2),
        series_colour("proposed", 0.4),
        series_colour("proposed", 0.6),
    }
    assert len(paper) == 5
    assert series_colour("proposed", 0.3) not in paper
