"""A run as data: the Monitor (per-step evaluation from truth and telemetry), recording to MCAP,
Foxglove scenes and live view, reports from a recording."""
