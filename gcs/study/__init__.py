"""Studies and records of runs: Monte Carlo comparisons, figures, run-directory outputs, metrics from tlogs."""
