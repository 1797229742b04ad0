"""How the pages write a number: one format for every table."""

from __future__ import annotations

import numpy as np


def fmt(x) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    if x == float("inf"):
        return "∞"
    if x != x:
        return "nan"
    if x == 0:
        return "0"
    if abs(x) >= 100 or abs(x) < 1e-3:
        return f"{x:.3g}" if abs(x) >= 100 else f"{x:.2e}"
    return f"{x:.4f}" if abs(x) < 1 else f"{x:.3f}"
