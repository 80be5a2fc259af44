"""The in-process simulator: per-robot and batch paths, metrics on the true world."""
