"""The Foxglove layout of a mission (``groundstation/record/foxglove/layout.json``), built with
foxglove-sdk's layout types so the file is what the app imports.

A 3D panel on the scene channels (:mod:`groundstation.record.scene`) and, against the step as in the
paper's Fig. 1, plots of the coverage ratios, n_min and e_max (with d_max), and v, from
``/derived/metrics``.  Regenerate the file with ``python -m groundstation.record.foxglove_layout``
(a test checks it is up to date and that a recording has every topic it names).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from groundstation.record.scene import FRAME, SCENE_TOPICS

LAYOUT_PATH = Path(__file__).resolve().parent / "foxglove" / "layout.json"
METRICS = "/derived/metrics"


def _plot(title: str, fields: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f"{METRICS}.{name}", label=label) for name, label in fields],
            x_axis_val="custom",
            x_axis_path=fl.PlotXAxisPath(value=f"{METRICS}.step"),
            x_axis_label="step",
            show_legend=True,
        ),
    )


def layout() -> fl.Layout:
    scene = fl.ThreeDeePanel(
        title="swarm",
        config=fl.ThreeDeeConfig(
            follow_tf=FRAME,
            topics={
                topic: fl.BaseRendererSceneUpdateTopicSettings(visible=True)
                for topic in SCENE_TOPICS
            },
        ),
    )
    plots = [
        _plot("coverage", [("coverage_cell", "coverage (cells)"), ("coverage_disk", "(disks)")]),
        _plot("distances / r", [("n_min", "n_min"), ("e_max", "e_max"), ("d_max", "max d")]),
        _plot("region velocity", [("v", "v (leg / step)")]),
    ]
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=2, content=scene),
                fl.SplitItem(
                    proportion=1,
                    content=fl.SplitContainer(
                        direction="column", items=[fl.SplitItem(content=p) for p in plots]
                    ),
                ),
            ],
        )
    )


def layout_json() -> str:
    """The layout file's text (indented, so that it diffs well)."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    LAYOUT_PATH.parent.mkdir(exist_ok=True)
    LAYOUT_PATH.write_text(layout_json())
    print(f"wrote {LAYOUT_PATH}", file=sys.stderr)
