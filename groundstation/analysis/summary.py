"""The human-readable summary of one mission (``swarm sim`` and ``swarm up`` print it)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for the annotation only: at run time the CLI must not need scipy
    from netsim.sim.evaluation import Summary


def format_summary(summary: Summary) -> str:
    """The human-readable summary table of one mission."""

    def pct(fraction: float) -> str:
        return f"{100 * fraction:.1f}%"

    lines = [
        f"success            {'yes' if summary['success'] else 'NO: ' + str(summary['failure'])}",
        f"steps              {summary['steps']}",
        f"coverage (cells)   mean {pct(summary['coverage_mean'])}, "
        f"min {pct(summary['coverage_min'])}",
        f"coverage (disks)   mean {pct(summary['coverage_disk_mean'])}, "
        f"min {pct(summary['coverage_disk_min'])}",
        f"n_min / r          {float(summary['n_min']):.3f}",
        f"e_max / r          {float(summary['e_max']):.3f}",
        f"disconnected steps {summary['disconnected_steps']}",
        f"collisions         {summary['collisions']}",
        f"robots             {summary['robots_start']} -> {summary['robots_end']}",
        f"admissible         {'yes' if summary['admissible'] else 'NO: a move beyond r'}",
    ]
    for robot, why in summary.get("lost", {}).items():
        lines.append(f"{'lost robot ' + robot:<18} {why}")
    for robot, step in summary.get("rejoined", {}).items():
        lines.append(f"{'rejoined robot ' + robot:<18} at step {step}")
    if not summary["success"]:
        lines.append(f"figures up to step {summary['until_step']}")
    if "csv" in summary:
        lines.append(f"{'csv':<18} {summary['csv']}")
    if "png" in summary:
        lines.append(f"{'png':<18} {summary['png']}")
    return "\n".join(lines)
