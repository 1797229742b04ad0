"""The transfer function and THE classification step: scalar values → optical properties.

Both renderers call this module; neither re-implements it (DESIGN.md, "Classification").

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

from dataclasses import dataclass

import numpy as np

from .volumes import upsample

# Channel layout of lookup_table(): one row per table entry.
TABLE_CHANNELS = ("albedo_r", "albedo_g", "albedo_b", "extinction",
                  "indirect_r", "indirect_g", "indirect_b", "surface")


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
        """Properties at normalised ``values`` (any shape): extinction, albedo, indirect, surface."""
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


@dataclass(frozen=True)
class OpticalGrids:
    """Classified grids ``[z, y, x(, c)]``, float32: what the reference renders."""

    sigma_t: np.ndarray   # 1/world unit
    albedo: np.ndarray    # RGB in [0, 1]
    indirect: np.ndarray  # RGB, fraction of sigma_t (Kniss only)
    surface: np.ndarray   # S in [0, 1] (Kniss only)
    supersample: int      # 1 for pre classification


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
    return OpticalGrids(grids.sigma_t, grids.albedo, grids.indirect, grids.surface,
                        transfer.supersample)


def lookup_table(transfer: Transfer, size: int = 4096) -> np.ndarray:
    """The transfer function sampled at ``size`` evenly spaced values on [0, 1].

    Rows follow :data:`TABLE_CHANNELS`; ``extinction`` is unscaled (multiply by
    ``density_scale``). Sampled with linear filtering at texel coordinate
    ``(v (size − 1) + 0.5) / size`` this reproduces :meth:`Transfer.evaluate` exactly between
    table knots, and within ``|Δslope| / (4 (size − 1))`` in the cell holding a TF point.
    """
    props = transfer.evaluate(np.linspace(0.0, 1.0, size))
    return np.concatenate([props["albedo"], props["extinction"][:, None], props["indirect"],
                           props["surface"][:, None]], axis=1).astype(np.float32)
