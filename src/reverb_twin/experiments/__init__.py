"""Experiments: the Monte Carlo runner, result storage, metrics, figures and the report."""
