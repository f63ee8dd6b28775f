"""Studies built on simulate: comparisons, future work, sweeps."""
