"""Launching a swarm on one host (``swarm up``): processes, the embedded router, supervision."""
