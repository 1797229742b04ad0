"""Phase functions, normalised over the sphere (∫ p dΩ = 1, units 1/sr).

Angle convention: θ is the angle between the light's direction of propagation and the
direction from the scattering point toward the eye, so cos θ = 1 is forward scattering and HG
with g > 0 scatters forward. This is also the "physics convention" of Mitsuba's ``tabphase``.

Every phase function is one class in the registry :data:`PHASE_FUNCTIONS` (behind
:func:`from_spec`, in the manner of colour-science's method registries): its parameters'
schema, its values, its mean cosine, the Mitsuba plugin that renders it (``mitsuba()``), and
its GLSL (``approx/shaders/phase/<type>.glsl``, fed by ``gl_params()`` and ``gl_table()``).
A new phase function is one class here plus its GLSL file. Each also draws cos θ from itself
(``sample_cosine``: a numeric inverse CDF from its own values by default, weighted so that it
stays unbiased; closed forms where they exist), for the probes' in-scattering estimator.

>>> round(float(HenyeyGreenstein(0.0)(0.3)), 6) == round(1 / (4 * 3.141592653589793), 6)
True
>>> round(Tabulated((1.0, 3.0)).mean_cosine(), 6)   # p ∝ 2 + μ: mean cosine 1/6
0.166667
>>> HenyeyGreenstein(0.5).sample_cosine([0.0, 0.5, 1.0])[0].tolist()   # u = 1: forward
[-1.0, 0.6875, 1.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from .errors import Checker, Field

INV_4PI = 1.0 / (4.0 * math.pi)
PHASE_FUNCTIONS: dict[str, type[PhaseFunction]] = {}
FLOAT32_TINY = float(np.finfo(np.float32).tiny)
#: The largest |g| of an HG phase: up to it float32 evaluates p(θ) at its peak,
#: (1 − g²) / (4π (1 + g² − 2|g|)^{3/2}), within 1 % (scanned over float32 g).
HG_G_MAX = 0.996
#: Segments of the generic sampler's piecewise-linear fit of p over cos θ ∈ [−1, 1].
SAMPLING_SEGMENTS = 2048


def register(cls):
    PHASE_FUNCTIONS[cls.type] = cls
    return cls


class PhaseFunction:
    """Base of the registry: subclasses are frozen dataclasses whose fields are the
    parameters named in ``params``."""

    type: ClassVar[str]
    params: ClassVar[dict[str, Field]] = {}

    def __call__(self, cos_theta):
        raise NotImplementedError

    def mean_cosine(self) -> float:
        return 0.0

    def sampling_knots(self) -> np.ndarray:
        """The cos θ knots of :meth:`sample_cosine`'s piecewise-linear fit (evenly spaced)."""
        return np.linspace(-1.0, 1.0, SAMPLING_SEGMENTS + 1)

    def sample_cosine(self, u) -> tuple[np.ndarray, np.ndarray]:
        """cos θ drawn from (about) this phase function by inverting a CDF, with its weight.

        The generic sampler: q, the piecewise-linear interpolant of p between
        :meth:`sampling_knots`, normalised, is inverted exactly (a quadratic per segment), and
        each draw is weighted w = p(μ) / q(μ), so that E[w f(μ)] = 2π ∫ f(μ) p(μ) dμ for any f
        (unbiased wherever p > 0 implies q > 0: p never positive strictly between two knots
        where it is zero). Where p is itself piecewise linear on the knots, w = 1 to rounding.

        Parameters
        ----------
        u : array_like
            Uniform numbers in [0, 1), any shape.

        Returns
        -------
        (numpy.ndarray, numpy.ndarray)
            cos θ ∈ [−1, 1] (forward scattering at 1) and the dimensionless weight
            p / pdf (pdf in 1/sr about the axis), both float64 of ``u``'s shape.
        """
        u = np.asarray(u, dtype=np.float64)
        x = self.sampling_knots()
        q = np.maximum(np.asarray(self(x), dtype=np.float64), 0.0)
        cdf = np.concatenate([[0.0], np.cumsum(0.5 * (q[:-1] + q[1:]) * np.diff(x))])
        t = u * cdf[-1]
        k = np.clip(np.searchsorted(cdf, t, side="right") - 1, 0, len(x) - 2)
        a, slope = q[k], (q[k + 1] - q[k]) / (x[k + 1] - x[k])
        r = t - cdf[k]  # a s + slope s² / 2 = r, solved stably for s ≥ 0
        root = a + np.sqrt(np.maximum(a * a + 2.0 * slope * r, 0.0))
        s = np.divide(2.0 * r, root, out=np.zeros_like(r), where=root > 0)
        mu = np.clip(x[k] + s, x[k], x[k + 1])
        pdf = (a + slope * (mu - x[k])) / (2.0 * math.pi * cdf[-1])  # per sr
        p = np.asarray(self(mu), dtype=np.float64)
        return mu, np.divide(p, pdf, out=np.zeros_like(p), where=pdf > 0)

    def spec(self) -> dict:
        # fields(): every registered subclass is a dataclass (the base is not one).
        return {"type": self.type, **{f.name: _plain(getattr(self, f.name)) for f in fields(self)}}  # type: ignore[arg-type]

    def mitsuba(self) -> dict:
        """The Mitsuba 3 phase plugin dict that renders this function."""
        return {"type": self.type}

    def gl_params(self) -> tuple[float, float, float, float]:
        """The four floats of the GLSL uniform ``u_phase_params``."""
        return (0.0, 0.0, 0.0, 0.0)

    def gl_table(self, max_size: int | None = None) -> np.ndarray | None:
        """Normalised values on evenly spaced cos θ ∈ [−1, 1] for ``u_phase_table`` (at most
        ``max_size`` of them), or None."""
        return None

    @classmethod
    def check(cls, values: dict, check: Checker, key: str) -> dict:
        """Cross-parameter checks beyond the schema (override where needed)."""
        return values


@register
@dataclass(frozen=True)
class Isotropic(PhaseFunction):
    """p = 1/4π."""

    type: ClassVar[str] = "isotropic"

    def __call__(self, cos_theta):
        return np.full_like(np.asarray(cos_theta, dtype=np.float64), INV_4PI)

    def sample_cosine(self, u):
        """cos θ = 2u − 1 (uniform on the sphere), weight 1."""
        u = np.asarray(u, dtype=np.float64)
        return 2.0 * u - 1.0, np.ones_like(u)

    def gl_params(self):
        return (INV_4PI, 0.0, 0.0, 0.0)


@register
@dataclass(frozen=True)
class HenyeyGreenstein(PhaseFunction):
    """Henyey & Greenstein (1941): p = (1 − g²) / (4π (1 + g² − 2g cos θ)^{3/2}); mean cosine g."""

    g: float
    type: ClassVar[str] = "hg"
    params: ClassVar[dict] = {"g": Field("number", None, "asymmetry, mean cosine")}

    def __call__(self, cos_theta):
        mu = np.asarray(cos_theta, dtype=np.float64)
        g = self.g
        return INV_4PI * (1.0 - g * g) / (1.0 + g * g - 2.0 * g * mu) ** 1.5

    def mean_cosine(self) -> float:
        return self.g

    def sample_cosine(self, u):
        """The closed-form inversion of HG's CDF over cos θ (weight 1): cos θ =
        (1 + g² − ((1 − g²) / (1 − g + 2gu))²) / (2g), u = 1 forward; uniform at g = 0."""
        u, g = np.asarray(u, dtype=np.float64), float(self.g)
        if g == 0.0:
            return 2.0 * u - 1.0, np.ones_like(u)
        ratio = (1.0 - g * g) / (1.0 - g + 2.0 * g * u)
        return np.clip((1.0 + g * g - ratio * ratio) / (2.0 * g), -1.0, 1.0), np.ones_like(u)

    def mitsuba(self) -> dict:
        return {"type": "hg", "g": float(self.g)}

    def gl_params(self):
        return (float(self.g), 0.0, 0.0, 0.0)

    @classmethod
    def check(cls, values, check, key):
        g = values["g"]
        if not -1.0 < g < 1.0:
            check.fail(f"{key}.g", f"must be {'< 1' if g > 0 else '> -1'}, got {g!r}")
        if abs(g) > HG_G_MAX:  # validated in the precision that renders: float32
            check.fail(
                f"{key}.g",
                f"must be within ±{HG_G_MAX:g}: both renderers evaluate HG in float32, where "
                f"1 + g² − 2g cancels beyond it (the peak 1 % off at 0.997, 10 % at 0.999, "
                f"infinite at 0.9999), got {g!r}",
            )
        return values


@register
@dataclass(frozen=True)
class Rayleigh(PhaseFunction):
    """Rayleigh scattering: p = 3 (1 + cos² θ) / (16π); mean cosine 0."""

    type: ClassVar[str] = "rayleigh"

    def __call__(self, cos_theta):
        mu = np.asarray(cos_theta, dtype=np.float64)
        return 3.0 * (1.0 + mu * mu) / (16.0 * math.pi)


@register
@dataclass(frozen=True)
class Tabulated(PhaseFunction):
    """Piecewise-linear table over cos θ, knots evenly spaced on [−1, 1] (Mitsuba ``tabphase``).

    ``values`` are relative; they are normalised here so that 2π ∫ p dμ = 1.
    """

    values: tuple[float, ...]
    type: ClassVar[str] = "tabulated"
    params: ClassVar[dict] = {"values": Field("list", None, "relative values over cos θ ∈ [−1, 1]")}
    MAX_VALUES: ClassVar[int] = 4096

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

    def sampling_knots(self) -> np.ndarray:
        """The evenly spaced knots and the table's own (where p is piecewise linear: w = 1)."""
        return np.union1d(super().sampling_knots(), self.knots)

    def spec(self) -> dict:
        return {"type": self.type, "values": list(self.values)}

    def mitsuba(self) -> dict:
        return {"type": "tabphase", "values": ", ".join(f"{v:.9g}" for v in self.values)}

    def gl_params(self):
        return (float(len(self.values)), 0.0, 0.0, 0.0)

    def gl_table(self, max_size: int | None = None):
        """The table at its own knots, one texel each: the shader's linear interpolation
        between texel centres is then exactly this piecewise-linear p, so 2π ∫ p dμ = 1.

        Where the GL's texture is smaller than the table (``max_size``; every GL the project
        knows holds 4096), the table is resampled onto ``max_size`` knots and renormalised
        by the trapezoid rule, the integral of what the shader interpolates."""
        n = len(self.values) if max_size is None else min(len(self.values), max_size)
        if n == len(self.values):
            return self.normalised.astype(np.float32)
        knots = np.linspace(-1.0, 1.0, n)
        table = self(knots)
        return (table / (2.0 * math.pi * np.trapezoid(table, knots))).astype(np.float32)

    @classmethod
    def check(cls, values, check, key):
        raw = values["values"]
        if not isinstance(raw, (list, tuple)) or not 2 <= len(raw) <= cls.MAX_VALUES:
            check.fail(
                f"{key}.values",
                f"must be a list of 2 to {cls.MAX_VALUES} numbers over cos θ in [-1, 1]",
            )
        vals = tuple(check.number(v, f"{key}.values[{i}]", lo=0.0) for i, v in enumerate(raw))
        for i, v in enumerate(vals):
            if 0.0 < v < FLOAT32_TINY:
                check.fail(
                    f"{key}.values[{i}]",
                    f"must be 0 or at least {FLOAT32_TINY:.3g} "
                    f"(float32 has no normal number below it), got {v!r}",
                )
        if max(vals) <= 0.0:
            check.fail(f"{key}.values", "must not be all zero")
        return {"values": vals}


def from_spec(spec: dict | None, check: Checker | None = None, key: str = "medium.phase"):
    """Build a phase function from ``{type = "hg", g = 0.6}`` and friends (validated)."""
    check = check or Checker(None)
    if spec is None:
        return Isotropic()
    spec = check.table(spec, key)
    kind = check.string(spec.get("type", "isotropic"), f"{key}.type", list(PHASE_FUNCTIONS))
    cls = PHASE_FUNCTIONS[kind]
    check.no_unknown(spec, ["type", *cls.params], key)
    values = {}
    for name, field in cls.params.items():
        if name not in spec:
            check.fail(f"{key}.{name}", f"is required for the {kind} phase function")
        values[name] = (
            spec[name] if field.kind == "list" else field.read(check, spec[name], f"{key}.{name}")
        )
    return cls(**cls.check(values, check, key))


def _plain(value):
    return list(value) if isinstance(value, tuple) else value
