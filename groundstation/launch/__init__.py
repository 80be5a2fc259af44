"""Launching a swarm on one host (``swarm up``): processes, router, monitor."""
