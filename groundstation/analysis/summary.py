"""The human-readable summary of one mission (``swarm sim`` and ``swarm up`` print it)."""

from __future__ import annotations


def format_summary(summary: dict[str, object]) -> str:
    """The human-readable summary table of one mission."""
    pct = lambda key: f"{100 * float(summary[key]):.1f}%"  # noqa: E731
    lines = [
        f"success            {'yes' if summary['success'] else 'NO: ' + str(summary['failure'])}",
        f"steps              {summary['steps']}",
        f"coverage (cells)   mean {pct('coverage_mean')}, min {pct('coverage_min')}",
        f"coverage (disks)   mean {pct('coverage_disk_mean')}, min {pct('coverage_disk_min')}",
        f"n_min / r          {float(summary['n_min']):.3f}",  # type: ignore[arg-type]
        f"e_max / r          {float(summary['e_max']):.3f}",  # type: ignore[arg-type]
        f"disconnected steps {summary['disconnected_steps']}",
        f"collisions         {summary['collisions']}",
        f"robots             {summary['robots_start']} -> {summary['robots_end']}",
    ]
    for key in ("csv", "png"):
        if key in summary:
            lines.append(f"{key:<18} {summary[key]}")
    return "\n".join(lines)
