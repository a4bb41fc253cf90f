"""Benchmarks behind ``swarm bench``: each prints our figure beside its peer's, same run."""
