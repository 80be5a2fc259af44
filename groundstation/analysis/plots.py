"""PNG figures in the style of the paper's Sec. V: a mission (Figs. 1, 2) and the summary (Fig. 3).

* :func:`mission_figure`: snapshots of the region and the swarm on top (the disk of radius r/2
  around each robot drawn faintly, removed robots as a red x at the step they disappeared),
  and below, against the step, the coverage ratio, the per-step distances d_max and region_d,
  the overspeed inputs n_min and e_max with the Def. 4 warning / alarm levels, and the
  region velocity v.
* :func:`fig3_figure`: mean coverage against the number of robots, one thick line per method
  (and eta for the proposed one), dotted at +-1 sd, boxed step counts, failures marked.

Only the object-oriented matplotlib API is used, on an explicit Agg canvas: no pyplot, no
``matplotlib.use``, so importing this module changes nothing for anybody else.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon
from matplotlib.ticker import FixedLocator, MaxNLocator, NullLocator

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from netsim.sim.simulator import SimResult

__all__ = ["METHOD_COLOURS", "fig3_figure", "mission_figure", "series_colour", "snapshot_steps"]

#: inches at DPI: 1600 x 1000 px
_SIZE = (16.0, 10.0)
_DPI = 100

#: Fig. 3 colours (Sec. V): Lloyd red, [14] magenta, proposed by eta green / cyan / blue
METHOD_COLOURS: dict[str, str] = {"lloyd": "#d62728", "ff14": "#c800c8"}
_ETA_COLOURS: dict[float, str] = {0.2: "#2ca02c", 0.4: "#17becf", 0.6: "#1f3fd6"}
_SPARE_COLOURS = ("#ff7f0e", "#8c564b", "#7f7f7f", "#bcbd22", "#9467bd", "#e377c2")

_BLUE = "#1f3fd6"
_RED = "#d62728"
_MAGENTA = "#c800c8"


# --------------------------------------------------------------------------- helpers


def _new_figure(size: tuple[float, float] = _SIZE) -> Figure:
    fig = Figure(figsize=size, dpi=_DPI)
    FigureCanvasAgg(fig)  # the explicit Agg canvas; nothing global is touched
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, dpi=_DPI, format="png")
    finally:
        fig.clear()  # drop the artists at once (there is no pyplot registry to close it in)
    return out


def _finite(values: Iterable[float]) -> np.ndarray:
    """As a float array with inf replaced by NaN (matplotlib leaves gaps at NaN)."""
    a = np.asarray(list(values), dtype=float)
    a[~np.isfinite(a)] = np.nan
    return a


# --------------------------------------------------------------------------- mission figure


def snapshot_steps(result: SimResult, count: int = 4) -> list[int]:
    """The steps :func:`mission_figure` shows: ``count`` evenly spread over the run (the first and
    the last included), plus the step robots were removed at, if any.

    When the removal step falls close to (within a third of the spacing of) one of the
    interior evenly spread steps, it replaces that step instead of crowding next to it, so the
    result has ``count`` or ``count + 1`` steps, sorted and distinct (fewer when the run is
    shorter than ``count`` steps).
    """
    if count < 2:
        raise ValueError(f"count must be at least 2 (the first and the last step), got {count}")
    last = len(result.metrics["step"]) - 1
    if last < 0:
        raise ValueError("the result has no steps")
    steps = sorted({round(x) for x in np.linspace(0, last, count)})
    removed_at = result.removed_at
    if removed_at is not None and 0 <= removed_at <= last and removed_at not in steps:
        spacing = last / (count - 1)
        interior = steps[1:-1]
        nearest = min(interior, key=lambda s: abs(s - removed_at), default=None)
        if nearest is not None and abs(nearest - removed_at) < spacing / 3:
            steps.remove(nearest)
        steps = sorted({*steps, removed_at})
    return steps


def mission_figure(
    result: SimResult,
    path: str | Path,
    title: str | None = None,
    snapshots: int = 4,
) -> Path:
    """A Fig. 1 / Fig. 2 style PNG (1600 x 1000 px) of one simulated mission; returns ``path``.

    Top: the region (outline) and the robots (dots, faint disk of radius r/2) at
    :func:`snapshot_steps`, all panels at one scale; the robots removed by a fault are a red x
    in the snapshot of the step they were removed at.  Bottom, against the step: coverage
    (cells black, disks r/2 grey), distances / r (d_max blue, region_d dotted blue, n_min red,
    e_max magenta, the Def. 4 warning / alarm levels faint), and the region velocity v.
    """
    steps = snapshot_steps(result, snapshots)
    summary = result.summary()
    default = (
        f"{summary['method']}   n = {summary['robots_start']}"
        + (f" → {summary['robots_end']}" if result.removed else "")
        + f"   η = {summary['eta']:g}   r = {summary['r']:.3f}   "
        + (
            f"success in {summary['steps']} steps"
            if result.success
            else f"FAILED: {result.failure}"
        )
        + f"   mean coverage {summary['coverage_mean']:.1%}"
    )
    fig = _new_figure()
    top_edge = 0.92 if title is None else 0.895
    if title is None:
        fig.suptitle(default, fontsize=14, y=0.975)
    else:
        fig.suptitle(title, fontsize=15, y=0.985)
        fig.text(0.5, 0.935, default, ha="center", va="bottom", fontsize=11, color="0.3")

    views = _snapshot_views(result, steps)
    left, right, bottom_edge, hspace, wspace = 0.05, 0.835, 0.06, 0.12, 0.16
    # the snapshot row as tall as its panels, at one common scale, fill the width (within
    # 30 % .. 50 % of the height): what is left goes to the time series
    width_in = (right - left) * _SIZE[0] / (1 + wspace * (len(steps) - 1) / len(steps))
    scale = width_in / sum(2 * half[0] for _, half in views)
    avail_in = (top_edge - bottom_edge) * _SIZE[1] / (1 + hspace / 2)
    top_in = min(max(scale * 2 * views[0][1][1], 0.3 * avail_in), 0.5 * avail_in)
    outer = fig.add_gridspec(
        2,
        1,
        height_ratios=(top_in, avail_in - top_in),
        left=left,
        right=right,
        top=top_edge,
        bottom=bottom_edge,
        hspace=hspace,
    )
    top = outer[0].subgridspec(
        1, len(steps), width_ratios=[half[0] for _, half in views], wspace=wspace
    )
    snap_axes = [fig.add_subplot(top[0, i]) for i in range(len(steps))]
    _draw_snapshots(snap_axes, result, steps, views)
    handles = [
        Line2D([], [], color="black", lw=1.4, label="region"),
        Line2D([], [], marker="o", ls="", color=_BLUE, ms=5, label="robot"),
        Line2D(
            [],
            [],
            marker="o",
            ls="",
            ms=14,
            mfc=_BLUE,
            mec=_BLUE,
            alpha=0.2,
            label="disk of radius r/2",
        ),
        Line2D([], [], color="0.75", ls="--", label="path of the region"),
    ]
    if result.removed:
        handles.insert(
            3, Line2D([], [], marker="x", ls="", color=_RED, ms=8, mew=2, label="removed robot")
        )
    fig.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(right + 0.007, top_edge),
        fontsize=10,
        frameon=False,
    )

    bottom = outer[1].subgridspec(3, 1, height_ratios=(0.8, 1.35, 0.6), hspace=0.1)
    ax_cov = fig.add_subplot(bottom[0])
    ax_dist = fig.add_subplot(bottom[1], sharex=ax_cov)
    ax_v = fig.add_subplot(bottom[2], sharex=ax_cov)
    _draw_series(ax_cov, ax_dist, ax_v, result, steps)
    return _save(fig, path)


def _region_at(result: SimResult, k: int) -> np.ndarray:
    return np.asarray(result.config.trajectory.vertices_at(result.metrics["progress"][k]))


def _snapshot_views(result: SimResult, steps: Sequence[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(centre, half extent) of each snapshot panel: one common height (the tallest snapshot),
    each panel as wide as its snapshot needs but at least roughly square-ish, so that the
    panels, laid out with these widths, all show the same scale."""
    r = result.config.params.r
    boxes = []
    for k in steps:
        stacked = np.vstack([_region_at(result, k), result.positions[k]])
        stacked = stacked[np.all(np.isfinite(stacked), axis=1)]
        lo, hi = stacked.min(axis=0) - 0.6 * r, stacked.max(axis=0) + 0.6 * r
        boxes.append(((lo + hi) / 2, (hi - lo) / 2))
    tallest = max(half[1] for _, half in boxes)
    return [(centre, np.array([max(half[0], 0.7 * tallest), tallest])) for centre, half in boxes]


def _draw_snapshots(
    axes: Sequence[Axes],
    result: SimResult,
    steps: Sequence[int],
    views: Sequence[tuple[np.ndarray, np.ndarray]],
) -> None:
    r = result.config.params.r
    removed = list(result.removed)
    # the region centre's path over the whole run, for context
    path = np.array([_region_at(result, k).mean(axis=0) for k in range(len(result.positions))])

    for ax, k, (centre, half) in zip(axes, steps, views, strict=True):
        ax.plot(path[:, 0], path[:, 1], color="0.75", lw=1.0, ls="--", zorder=0)
        ax.add_patch(
            Polygon(_region_at(result, k), closed=True, fill=False, ec="black", lw=1.5, zorder=2)
        )
        pos = result.positions[k]
        alive = np.all(np.isfinite(pos), axis=1)
        gone_here = np.zeros(len(pos), dtype=bool)
        if k == result.removed_at and removed:
            gone_here[removed] = True
        shown = alive & ~gone_here
        disks = PatchCollection(
            [Circle((x, y), r / 2) for x, y in pos[shown]],
            facecolor=_BLUE,
            edgecolor=_BLUE,
            alpha=0.07,
            lw=0.6,
            zorder=1,
        )
        ax.add_collection(disks)
        ax.plot(pos[shown, 0], pos[shown, 1], "o", color=_BLUE, ms=3.5, zorder=3)
        if gone_here.any():
            ax.plot(pos[gone_here, 0], pos[gone_here, 1], "x", color=_RED, ms=8, mew=2, zorder=4)
            ax.text(
                0.03,
                0.97,
                f"{int(gone_here.sum())} removed",
                transform=ax.transAxes,
                ha="left",
                va="top",
                color=_RED,
                fontsize=10,
            )
        cov = result.metrics["coverage_cell"][k]
        ax.set_title(f"step {k}  ·  coverage {cov:.0%}", fontsize=11)
        ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
        ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(labelsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(6))


def _draw_series(
    ax_cov: Axes, ax_dist: Axes, ax_v: Axes, result: SimResult, snaps: Sequence[int]
) -> None:
    m = result.metrics
    p = result.config.params
    k = np.asarray(m["step"], dtype=float)

    cell, disk = _finite(m["coverage_cell"]), _finite(m["coverage_disk"])
    ax_cov.plot(k, disk, color="0.65", lw=3.0, label="coverage (disks r/2)")
    ax_cov.plot(k, cell, color="black", lw=1.3, label="coverage (cells)")
    lowest = np.nanmin(np.concatenate([cell, disk, [1.0]]))
    ax_cov.set_ylim(max(0.0, lowest - 0.08 * (1.0 - lowest) - 0.01), 1.005)
    ax_cov.set_ylabel("coverage ratio")

    ax_dist.plot(k, _finite(m["d_max"]), color=_BLUE, lw=1.4, label="max d / r (robots)")
    ax_dist.plot(k, _finite(m["region_d"]), color=_BLUE, lw=1.8, ls=":", label="region d / r")
    ax_dist.plot(k, _finite(m["n_min"]), color=_RED, lw=1.4, label="n_min / r")
    ax_dist.plot(k, _finite(m["e_max"]), color=_MAGENTA, lw=1.4, label="e_max / r")
    # Def. 4 levels: the n and e levels coincide (0.1, 0.2), so their dashes interleave
    for levels, colour, offset, name in (
        ((p.n_warning, p.n_alarm), _RED, 0, "n_min"),
        ((p.e_warning, p.e_alarm), _MAGENTA, 5, "e_max"),
    ):
        for i, y in enumerate(levels):
            ax_dist.axhline(
                y,
                color=colour,
                alpha=0.4,
                lw=1.1,
                ls=(offset, (5, 5)),
                zorder=0,
                label=f"{name} warning {levels[0]:g}, alarm {levels[1]:g}" if i == 0 else None,
            )
    ax_dist.set_ylim(bottom=0.0)
    ax_dist.set_ylabel("distance / r")

    ax_v.plot(k, _finite(m["v"]), color=_BLUE, lw=1.8, ls=":", label="v (region velocity)")
    ax_v.set_ylim(bottom=0.0)
    ax_v.set_ylabel("v  (leg / step)")
    ax_v.set_xlabel("step")

    for ax in (ax_cov, ax_dist, ax_v):
        for s in snaps:
            ax.axvline(s, color="0.85", lw=0.8, zorder=0)
        if result.removed_at is not None:
            ax.axvline(
                result.removed_at,
                color=_RED,
                lw=1.0,
                ls="--",
                alpha=0.6,
                zorder=0,
                label=f"{len(result.removed)} robots removed" if ax is ax_cov else None,
            )
        ax.grid(axis="y", color="0.93", lw=0.6)
        ax.set_xlim(0, max(k[-1], 1) if len(k) else 1)
        ax.legend(
            loc="upper left",
            bbox_to_anchor=(1.005, 1.0),
            fontsize=9.5,
            frameon=False,
            handlelength=1.8,
        )
    for ax in (ax_cov, ax_dist):
        ax.tick_params(labelbottom=False)


# --------------------------------------------------------------------------- Fig. 3


def series_colour(method: str, eta: float | None) -> str:
    """The Fig. 3 colour of a method (and eta, for the proposed method)."""
    if method in METHOD_COLOURS:
        return METHOD_COLOURS[method]
    if eta is not None:
        for known, colour in _ETA_COLOURS.items():
            if math.isclose(eta, known, abs_tol=1e-9):
                return colour
        return _SPARE_COLOURS[round(eta * 1000) % len(_SPARE_COLOURS)]
    return _SPARE_COLOURS[0]


def _series_key(row: Mapping[str, Any]) -> tuple[int, str, float]:
    """Baselines are one series per method (their constant speed is a per-n guess, Sec. V);
    the proposed method is one series per eta."""
    method = str(row["method"])
    order = {"lloyd": 0, "ff14": 1, "proposed": 2}.get(method, 3)
    if method in METHOD_COLOURS:
        return order, method, math.nan
    eta = row.get("eta")
    return order, method, float(eta) if eta is not None else math.nan


def _series_label(method: str, eta: float) -> str:
    names = {"lloyd": "Lloyd", "ff14": "[14] (ff14)", "proposed": "proposed"}
    name = names.get(method, method)
    return name if math.isnan(eta) else f"{name}, η = {eta:g}"


def _pick(rows: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
    """Of several rows for one series and n: the fastest success (Sec. V shows the fastest
    trials that succeeded), else the first row."""
    ok = [r for r in rows if r.get("success")]
    if ok:
        return min(ok, key=lambda r: r["steps"] if r.get("steps") is not None else math.inf)
    return rows[0]


def _steps_text(row: Mapping[str, Any]) -> str:
    steps = row.get("steps")
    if steps is None or not math.isfinite(float(steps)):
        return "fail"
    return f"{round(float(steps))}"


def fig3_figure(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """A Fig. 3 style PNG (1600 x 1000 px) of a sweep: mean coverage against n; returns ``path``.

    ``rows``: dicts with ``method``, ``eta``, ``n``, ``coverage_mean``, ``coverage_sd``,
    ``steps`` (mean steps, None when no run succeeded) and ``success``.  Thick lines join the
    successful points of a series, dotted lines are +-1 sd; the boxed numbers are the steps to
    complete the mission; failed points are an x with a dashed box (``fail`` when there is no
    step count).  Series sharing an n are spread slightly sideways so their boxes stay legible.
    """
    if not rows:
        raise ValueError("fig3_figure needs at least one row")
    groups: dict[tuple[int, str, float], dict[int, list[Mapping[str, Any]]]] = {}
    for row in rows:
        groups.setdefault(_series_key(row), {}).setdefault(int(row["n"]), []).append(row)
    keys = sorted(groups, key=lambda t: (t[0], t[1], -math.inf if math.isnan(t[2]) else t[2]))

    fig = _new_figure()
    ax = fig.add_axes((0.07, 0.09, 0.74, 0.83))
    ns = sorted({n for g in groups.values() for n in g})
    # sideways spread between neighbouring series, in log10 units (all within ~0.16 decade)
    spread = min(0.035, 0.16 / max(len(keys) - 1, 1)) if len(ns) > 1 else 0.0
    legend: list[Line2D] = []
    failed_points: list[tuple[float, Mapping[str, Any], str]] = []
    all_y: list[float] = []

    for idx, key in enumerate(keys):
        _, method, eta = key
        colour = series_colour(method, None if math.isnan(eta) else eta)
        shift = 10 ** ((idx - (len(keys) - 1) / 2) * spread)
        chosen = [(n, _pick(groups[key][n])) for n in sorted(groups[key])]
        x = np.array([n * shift for n, _ in chosen], dtype=float)
        mean = np.array([_num(r.get("coverage_mean")) for _, r in chosen])
        sd = np.array([_num(r.get("coverage_sd"), 0.0) for _, r in chosen])
        ok = np.array([bool(r.get("success")) for _, r in chosen])
        good = np.where(ok, mean, np.nan)
        ax.plot(x, good, color=colour, lw=3.0, solid_capstyle="round", zorder=3)
        ax.plot(x, good + sd, color=colour, lw=1.2, ls=":", zorder=2)
        ax.plot(x, good - sd, color=colour, lw=1.2, ls=":", zorder=2)
        all_y.extend(v for v in np.concatenate([good + sd, good - sd, mean]) if math.isfinite(v))
        for xi, (_, r), mi, oki in zip(x, chosen, mean, ok, strict=True):
            if oki:
                _box(ax, xi, mi, _steps_text(r), colour, failed=False)
            else:
                failed_points.append((xi, r, colour))
        legend.append(Line2D([], [], color=colour, lw=3.0, label=_series_label(method, eta)))

    lo = min(all_y, default=0.5)
    hi = max(all_y, default=1.0)
    pad = max(0.02, 0.06 * (hi - lo))
    ax.set_ylim(max(0.0, lo - 2 * pad), min(1.02, hi + 2 * pad))
    for xi, r, colour in failed_points:
        y = _num(r.get("coverage_mean"))
        if math.isfinite(y):
            ax.plot([xi], [y], marker="X", ms=11, color=colour, mec="black", mew=0.8, zorder=5)
            _box(ax, xi, y, _steps_text(r), colour, failed=True)
        else:  # no coverage to place it by: at the foot of the axes
            ax.plot(
                [xi],
                [0.07],
                marker="X",
                ms=11,
                color=colour,
                mec="black",
                mew=0.8,
                zorder=5,
                transform=ax.get_xaxis_transform(),
            )
            _box(ax, xi, 0.07, _steps_text(r), colour, failed=True, on_axes_y=True)

    ax.set_xscale("log")
    ax.xaxis.set_major_locator(FixedLocator(ns))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xticklabels([str(n) for n in ns])
    if len(ns) > 1:
        ax.set_xlim(
            ns[0] / 10 ** (3 * spread * len(keys) / 2), ns[-1] * 10 ** (3 * spread * len(keys) / 2)
        )
    else:
        ax.set_xlim(ns[0] / 1.5, ns[0] * 1.5)
    ax.set_xlabel("number of robots n", fontsize=12)
    ax.set_ylabel("mean coverage ratio", fontsize=12)
    ax.grid(color="0.92", lw=0.7)
    ax.set_axisbelow(True)
    ax.set_title("Coverage and steps to complete the mission", fontsize=14)
    legend += [
        Line2D([], [], color="0.3", lw=1.2, ls=":", label="± 1 sd"),
        Line2D(
            [],
            [],
            ls="",
            marker="s",
            ms=12,
            mfc="white",
            mec="0.3",
            label="steps to complete (boxed)",
        ),
        Line2D([], [], ls="", marker="X", ms=11, color="0.6", mec="black", label="failed"),
    ]
    ax.legend(
        handles=legend, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=11, frameon=False
    )
    return _save(fig, path)


def _num(value: Any, default: float = math.nan) -> float:
    if value is None:
        return default
    try:
        out = float(value)
    except (TypeError, ValueError):
        return default
    return out if math.isfinite(out) else default


def _box(
    ax: Axes, x: float, y: float, text: str, colour: str, failed: bool, on_axes_y: bool = False
) -> None:
    """The boxed step count: on the point itself for a success (the box is the marker), just
    below the x marker, dashed, for a failure.  ``on_axes_y``: y is a fraction of the axes."""
    ax.annotate(
        text,
        xy=(x, y),
        xycoords=("data", "axes fraction") if on_axes_y else "data",
        xytext=(0, -12 if failed else 0),
        textcoords="offset points",
        ha="center",
        va="top" if failed else "center",
        fontsize=9,
        zorder=6,
        color="0.25" if failed else "black",
        bbox={
            "boxstyle": "square,pad=0.25",
            "fc": "white",
            "ec": colour,
            "lw": 1.2 if failed else 1.6,
            "ls": "--" if failed else "-",
        },
    )
