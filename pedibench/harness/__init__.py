"""Experiments, scenes, the episode loop, metrics, sweeps, executors and the results table."""
