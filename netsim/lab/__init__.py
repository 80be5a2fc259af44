"""The network lab: robot hosts as Linux network namespaces on one machine (docs/lab.md)."""
