"""Recording to MCAP, Foxglove scenes and live view, reports from a recording."""
