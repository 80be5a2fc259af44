"""Experiments (Fig. 3), plots and mission summaries."""
