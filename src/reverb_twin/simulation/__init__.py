"""Monte Carlo runs of the batched engine: chunks of runs, per-episode tallies, backends."""
