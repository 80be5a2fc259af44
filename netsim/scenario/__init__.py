"""Scenarios: the loader and validator, and the shipped scenario files (``data/``)."""
