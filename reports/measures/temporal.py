"""Temporal stability: how much a method's frames change when nothing (or little) does.

Both measures are in relMSE units (the same ε = 1e-2 and the reference's radiance in the
denominator), so they read beside a method's relMSE.

- :func:`repeatability`: the per-pixel variance across K independent frames of one view,
  mean over pixels of var_k(x_k) / (r² + ε). Exactly 0 for a deterministic renderer.
- :func:`orbit_flicker`: over N frames of a small camera orbit, the method's frame-to-frame
  change against the reference's on the same orbit, mean over steps of
  mean((Δxₜ − Δrₜ)² / (r̄ₜ² + ε)), Δxₜ = xₜ₊₁ − xₜ, r̄ₜ the mean of rₜ and rₜ₊₁. A method that
  changes as the truth does scores 0; the reference's own noise enters as
  :func:`orbit_noise_floor`.
"""

from __future__ import annotations

import numpy as np

from reports.measures.metrics import EPS


def repeatability(frames, reference: np.ndarray) -> float:
    """Mean per-pixel variance (ddof 1) of ``frames`` (K ≥ 2 images of one view), divided by
    ``reference² + ε``.

    >>> r = np.ones((4, 4, 3))
    >>> repeatability([r, r, r], r)
    0.0
    """
    stack = np.stack([np.asarray(f, np.float64) for f in frames])
    if len(stack) < 2:
        raise ValueError("repeatability needs at least two frames")
    ref = np.asarray(reference, np.float64)
    d = stack - stack[0]  # shifted: identical frames give exactly 0
    n = len(stack)
    variance = np.maximum((d * d).sum(axis=0) - d.sum(axis=0) ** 2 / n, 0.0) / (n - 1)
    return float((variance / (ref * ref + EPS)).mean())


def orbit_flicker(frames, references) -> float:
    """Mean over the N − 1 steps of the relMSE of the method's change against the reference's
    change (``frames`` and ``references``: N images each, the same orbit).

    >>> r = [np.full((2, 2, 3), v) for v in (1.0, 2.0, 3.0)]
    >>> orbit_flicker(r, r)
    0.0
    >>> round(orbit_flicker([x + 0.5 for x in r], r), 12)     # a constant offset: no flicker
    0.0
    """
    x = [np.asarray(f, np.float64) for f in frames]
    r = [np.asarray(f, np.float64) for f in references]
    if len(x) != len(r) or len(x) < 2:
        raise ValueError("orbit_flicker needs N ≥ 2 frames and as many references")
    steps = []
    for t in range(len(x) - 1):
        change = (x[t + 1] - x[t]) - (r[t + 1] - r[t])
        mid = 0.5 * (r[t] + r[t + 1])
        steps.append(float((change * change / (mid * mid + EPS)).mean()))
    return float(np.mean(steps))


def orbit_noise_floor(references, stderrs) -> float:
    """What :func:`orbit_flicker` scores for a perfect method against references with
    per-pixel standard errors ``stderrs``, if their noise is independent: the expected
    (Δrₜ noise)² = σₜ² + σₜ₊₁², in the same units. References of adjacent orbit frames that
    share their seeds have correlated noise, whose difference is smaller: then this is an
    upper bound."""
    r = [np.asarray(f, np.float64) for f in references]
    s = [np.asarray(e, np.float64) for e in stderrs]
    steps = []
    for t in range(len(r) - 1):
        mid = 0.5 * (r[t] + r[t + 1])
        steps.append(float(((s[t] ** 2 + s[t + 1] ** 2) / (mid * mid + EPS)).mean()))
    return float(np.mean(steps))


def best_scale(test: np.ndarray, reference: np.ndarray, mask: np.ndarray | None = None) -> float:
    """The single factor s minimising relMSE(s·test, reference): Σ w x r / Σ w x² with the
    relMSE weights w = 1/(r² + ε), over ``mask`` (H, W) where given; 1 for a black test.

    >>> r = np.full((2, 2, 3), 0.5)
    >>> best_scale(r / 4, r)
    4.0
    """
    x, r = np.asarray(test, np.float64), np.asarray(reference, np.float64)
    if mask is not None and mask.any():
        x, r = x[mask], r[mask]
    w = 1.0 / (r * r + EPS)
    denominator = float((w * x * x).sum())
    return float((w * x * r).sum() / denominator) if denominator > 0 else 1.0
