"""The transfer function and THE classification step: scalar values → optical properties.

Both renderers call this module; neither re-implements it.

- ``pre`` classification: classify every voxel, then the renderer interpolates the
  properties (what Mitsuba's grids do exactly).
- ``post`` classification: interpolate the scalar, then classify (the paper's GPU habit).
  The approximation looks the table from :func:`lookup_table` up per sample; the reference
  gets :func:`classify` of a ``supersample``× finer trilinear resampling of the scalar grid.

The transfer function is piecewise linear in the normalised value ∈ [0, 1], held constant
beyond its first and last points. Units: ``sigma_t = density_scale · extinction(value)`` per
world unit; ``albedo`` RGB in [0, 1]; ``indirect`` RGB is the Kniss indirect attenuation τᵢ as a
fraction of σt; ``surface`` is the surface-shading weight S ∈ [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import Checker
from .sampling import upsample

# Channel layout of lookup_table(): one row per table entry.
TABLE_CHANNELS = (
    "albedo_r",
    "albedo_g",
    "albedo_b",
    "extinction",
    "indirect_r",
    "indirect_g",
    "indirect_b",
    "surface",
)


@dataclass(frozen=True)
class TransferPoint:
    value: float
    extinction: float
    albedo: tuple[float, float, float]
    indirect: tuple[float, float, float]
    surface: float


@dataclass(frozen=True)
class Transfer:
    points: tuple[TransferPoint, ...]
    classification: str = "pre"
    supersample: int = 2

    def evaluate(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """Properties at normalised ``values`` (any shape): extinction, albedo, indirect,
        surface."""
        v = np.asarray(values, dtype=np.float64)
        knots = np.array([p.value for p in self.points])

        def interp(column):
            return np.interp(v, knots, np.asarray(column, dtype=np.float64))

        def interp3(columns):
            cols = np.asarray(columns, dtype=np.float64)
            return np.stack([interp(cols[:, c]) for c in range(3)], axis=-1)

        return {
            "extinction": interp([p.extinction for p in self.points]),
            "albedo": interp3([p.albedo for p in self.points]),
            "indirect": interp3([p.indirect for p in self.points]),
            "surface": interp([p.surface for p in self.points]),
        }


def diffusion_attenuation(albedo: float, mean_cosine: float) -> float:
    """Default τᵢ: σ_tr/σt = √(3 (1 − ϖ)(1 − g ϖ)), the diffusion approximation's effective
    attenuation in units of σt (clamped to 1).

    >>> round(diffusion_attenuation(0.9, 0.0), 4)   # √0.3
    0.5477
    >>> diffusion_attenuation(0.2, 0.0)               # dark media: clamped to σt itself
    1.0
    """
    return min(1.0, math.sqrt(3.0 * (1.0 - albedo) * (1.0 - mean_cosine * albedo)))


def parse(t, check: Checker, mean_cosine: float) -> Transfer:
    """The ``[transfer]`` table → a :class:`Transfer`; a point without ``indirect`` gets the
    diffusion default for its albedo and the phase function's ``mean_cosine``."""
    t = check.table(t, "transfer")
    check.no_unknown(t, ["classification", "points", "supersample"], "transfer")
    cls = check.string(t.get("classification", "pre"), "transfer.classification", ["pre", "post"])
    supersample = check.integer(t.get("supersample", 2), "transfer.supersample", lo=1, hi=8)
    pts = t.get("points")
    if not isinstance(pts, list) or not 1 <= len(pts) <= 4096:
        check.fail("transfer.points", "must be a non-empty list of at most 4096 points")
    points = [_point(p, f"transfer.points[{i}]", check, mean_cosine) for i, p in enumerate(pts)]
    for i in range(1, len(points)):
        if points[i].value <= points[i - 1].value:
            check.fail(f"transfer.points[{i}].value", "values must increase strictly")
    return Transfer(tuple(points), cls, supersample)


def _point(p, key: str, check: Checker, mean_cosine: float) -> TransferPoint:
    p = check.table(p, key)
    check.no_unknown(p, ["value", "extinction", "albedo", "indirect", "surface"], key)
    for required in ("value", "extinction", "albedo"):
        if required not in p:
            check.fail(f"{key}.{required}", "is required")
    albedo = check.vector(p["albedo"], f"{key}.albedo", lo=0.0, hi=1.0, scalar_ok=True)
    if "indirect" in p:
        indirect = check.vector(p["indirect"], f"{key}.indirect", lo=0.0, hi=1e6, scalar_ok=True)
    else:
        red, green, blue = albedo
        indirect = (
            diffusion_attenuation(red, mean_cosine),
            diffusion_attenuation(green, mean_cosine),
            diffusion_attenuation(blue, mean_cosine),
        )
    return TransferPoint(
        value=check.number(p["value"], f"{key}.value", lo=0.0, hi=1.0),
        extinction=check.number(p["extinction"], f"{key}.extinction", lo=0.0, hi=1e6),
        albedo=albedo,
        indirect=indirect,
        surface=check.number(p.get("surface", 0.0), f"{key}.surface", lo=0.0, hi=1.0),
    )


@dataclass(frozen=True)
class OpticalGrids:
    """Classified grids ``[z, y, x(, c)]``, float32: what the reference renders."""

    sigma_t: np.ndarray  # 1/world unit
    albedo: np.ndarray  # RGB in [0, 1]
    indirect: np.ndarray  # RGB, fraction of sigma_t (Kniss only)
    surface: np.ndarray  # S in [0, 1] (Kniss only)
    supersample: int  # 1 for pre classification


def classify_values(values: np.ndarray, transfer: Transfer, density_scale: float) -> OpticalGrids:
    """Classify a grid of normalised scalar values voxel by voxel."""
    props = transfer.evaluate(values)
    return OpticalGrids(
        sigma_t=(density_scale * props["extinction"]).astype(np.float32),
        albedo=props["albedo"].astype(np.float32),
        indirect=props["indirect"].astype(np.float32),
        surface=props["surface"].astype(np.float32),
        supersample=1,
    )


def classify(values: np.ndarray, transfer: Transfer, density_scale: float) -> OpticalGrids:
    """Optical-property grids for a renderer that interpolates properties (the reference).

    ``pre``: the voxels classified as they are. ``post``: the scalar grid resampled
    ``transfer.supersample``× finer (trilinear), then classified, so that interpolating the
    classified grid approaches classifying the interpolated scalar.
    """
    if transfer.classification == "pre":
        return classify_values(values, transfer, density_scale)
    fine = upsample(values, transfer.supersample)
    grids = classify_values(fine, transfer, density_scale)
    return OpticalGrids(
        grids.sigma_t, grids.albedo, grids.indirect, grids.surface, transfer.supersample
    )


def lookup_table(transfer: Transfer, size: int = 4096) -> np.ndarray:
    """The transfer function sampled at ``size`` evenly spaced values on [0, 1].

    Rows follow :data:`TABLE_CHANNELS`; ``extinction`` is unscaled (multiply by
    ``density_scale``). Sampled with linear filtering at texel coordinate
    ``(v (size − 1) + 0.5) / size`` this reproduces :meth:`Transfer.evaluate` exactly between
    table knots, and within ``|Δslope| / (4 (size − 1))`` in the cell holding a TF point.
    """
    props = transfer.evaluate(np.linspace(0.0, 1.0, size))
    return np.concatenate(
        [
            props["albedo"],
            props["extinction"][:, None],
            props["indirect"],
            props["surface"][:, None],
        ],
        axis=1,
    ).astype(np.float32)
