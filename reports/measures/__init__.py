"""Measures: images → numbers (metrics, the error budget)."""
