"""Studies: render and measure, return data (compare, sweeps, models, fit, bench)."""
