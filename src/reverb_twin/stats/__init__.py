"""Statistics of episodes: metric definitions, means and confidence intervals. No I/O."""
