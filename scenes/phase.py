"""Phase functions, normalised over the sphere (∫ p dΩ = 1, units 1/sr).

Angle convention (DESIGN.md, "Units and conventions"): θ is the angle between the light's
direction of propagation and the direction from the scattering point toward the eye, so
cos θ = 1 is forward scattering and HG with g > 0 scatters forward. This is also the
"physics convention" of Mitsuba's ``tabphase``.

Phase functions sit in a registry (:data:`PHASE_FUNCTIONS`) behind :func:`from_spec`.

>>> round(float(HenyeyGreenstein(0.0)(0.3)), 6) == round(1 / (4 * 3.141592653589793), 6)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import Checker

INV_4PI = 1.0 / (4.0 * math.pi)


@dataclass(frozen=True)
class Isotropic:
    """p = 1/4π."""

    type = "isotropic"

    def __call__(self, cos_theta):
        return np.full_like(np.asarray(cos_theta, dtype=np.float64), INV_4PI)

    def mean_cosine(self) -> float:
        return 0.0

    def spec(self) -> dict:
        return {"type": self.type}


@dataclass(frozen=True)
class HenyeyGreenstein:
    """Henyey & Greenstein (1941): p = (1 − g²) / (4π (1 + g² − 2g cos θ)^{3/2}); mean cosine g."""

    g: float
    type = "hg"

    def __call__(self, cos_theta):
        mu = np.asarray(cos_theta, dtype=np.float64)
        g = self.g
        return INV_4PI * (1.0 - g * g) / (1.0 + g * g - 2.0 * g * mu) ** 1.5

    def mean_cosine(self) -> float:
        return self.g

    def spec(self) -> dict:
        return {"type": self.type, "g": self.g}


@dataclass(frozen=True)
class Rayleigh:
    """Rayleigh scattering: p = 3 (1 + cos² θ) / (16π); mean cosine 0."""

    type = "rayleigh"

    def __call__(self, cos_theta):
        mu = np.asarray(cos_theta, dtype=np.float64)
        return 3.0 * (1.0 + mu * mu) / (16.0 * math.pi)

    def mean_cosine(self) -> float:
        return 0.0

    def spec(self) -> dict:
        return {"type": self.type}


@dataclass(frozen=True)
class Tabulated:
    """Piecewise-linear table over cos θ, knots evenly spaced on [−1, 1] (Mitsuba ``tabphase``).

    ``values`` are relative; they are normalised here so that 2π ∫ p dμ = 1.
    """

    values: tuple[float, ...]
    type = "tabulated"

    @property
    def knots(self) -> np.ndarray:
        return np.linspace(-1.0, 1.0, len(self.values))

    @property
    def normalised(self) -> np.ndarray:
        v = np.asarray(self.values, dtype=np.float64)
        integral = 2.0 * math.pi * np.trapezoid(v, self.knots)
        return v / integral

    def __call__(self, cos_theta):
        mu = np.clip(np.asarray(cos_theta, dtype=np.float64), -1.0, 1.0)
        return np.interp(mu, self.knots, self.normalised)

    def mean_cosine(self) -> float:
        # ∫ μ p(μ) 2π dμ with p piecewise linear: exact on each segment by Simpson's rule.
        mu, p = self.knots, self.normalised
        a, b, pa, pb = mu[:-1], mu[1:], p[:-1], p[1:]
        mid = 0.5 * (a + b) * 0.5 * (pa + pb)
        seg = (b - a) / 6.0 * (a * pa + 4.0 * mid + b * pb)
        return float(2.0 * math.pi * seg.sum())

    def spec(self) -> dict:
        return {"type": self.type, "values": list(self.values)}


PHASE_FUNCTIONS = {
    "isotropic": Isotropic,
    "hg": HenyeyGreenstein,
    "rayleigh": Rayleigh,
    "tabulated": Tabulated,
}


def from_spec(spec: dict | None, check: Checker | None = None, key: str = "medium.phase"):
    """Build a phase function from ``{type = "hg", g = 0.6}`` and friends (validated)."""
    check = check or Checker(None)
    if spec is None:
        return Isotropic()
    spec = check.table(spec, key)
    kind = check.string(spec.get("type", "isotropic"), f"{key}.type", list(PHASE_FUNCTIONS))
    if kind == "hg":
        check.no_unknown(spec, ["type", "g"], key)
        if "g" not in spec:
            check.fail(f"{key}.g", "is required for the hg phase function")
        g = check.number(spec["g"], f"{key}.g", lo=-1.0, hi=1.0, lo_open=True, hi_open=True)
        return HenyeyGreenstein(g)
    if kind == "tabulated":
        check.no_unknown(spec, ["type", "values"], key)
        values = spec.get("values")
        if not isinstance(values, (list, tuple)) or len(values) < 2:
            check.fail(f"{key}.values", "must be a list of at least 2 numbers over cos θ in [-1, 1]")
        vals = tuple(check.number(v, f"{key}.values[{i}]", lo=0.0) for i, v in enumerate(values))
        if sum(vals) <= 0.0:
            check.fail(f"{key}.values", "must not be all zero")
        return Tabulated(vals)
    check.no_unknown(spec, ["type"], key)
    return PHASE_FUNCTIONS[kind]()
