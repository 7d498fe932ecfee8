"""Benchmarking PbRL algorithms on the same noise models (statistics so far; the runner is to come)."""
