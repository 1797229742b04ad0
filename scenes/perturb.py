"""The paper's volume perturbation (Kniss et al. 2003, "Volume Perturbation"), defined once.

A seeded, periodic RGB noise texture N (8³ texels, values in [0, 1], trilinear with repeat
wrap; ``frequency`` periods across the box) displaces every volume lookup: the field is read at

    p' = p + amplitude · (2 N(frequency · p) − 1),    p ∈ [0, 1]³ volume coordinates,

so ``amplitude`` is a fraction of the box. The approximation uploads :func:`noise_texture` and
displaces lookups in GLSL; :func:`bake` gives the reference the same perturbed field as a grid.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .sampling import sample_trilinear, voxel_centres

NOISE_SIZE = 8


def noise_texture(seed: int, size: int = NOISE_SIZE) -> np.ndarray:
    """Uniform random RGB texels ``[z, y, x, 3]`` in [0, 1], float32, deterministic per seed."""
    return np.random.default_rng(seed).random((size, size, size, 3)).astype(np.float32)


def sample_periodic(grid: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Trilinear sampling with GL_REPEAT of ``grid[z, y, x, c]`` at ``p[..., 3]`` (x, y, z)."""
    n = grid.shape[0]
    c = np.asarray(p, dtype=np.float64) * n - 0.5
    i0 = np.floor(c).astype(np.int64)
    f = c - i0
    out: Any = 0.0  # an array from the first corner on
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                w = (
                    (f[..., 0] if dx else 1 - f[..., 0])
                    * (f[..., 1] if dy else 1 - f[..., 1])
                    * (f[..., 2] if dz else 1 - f[..., 2])
                )
                out = (
                    out
                    + w[..., None]
                    * grid[(i0[..., 2] + dz) % n, (i0[..., 1] + dy) % n, (i0[..., 0] + dx) % n]
                )
    return out


def displace(p: np.ndarray, amplitude: float, frequency: float, seed: int) -> np.ndarray:
    """Perturbed lookup positions p' for positions ``p[..., 3]`` in volume coordinates."""
    noise = sample_periodic(noise_texture(seed), np.asarray(p) * frequency)
    return p + amplitude * (2.0 * noise - 1.0)


def bake(scene, amplitude: float, frequency: float = 1.0, seed: int = 0, supersample: int = 2):
    """The scene with its scalar field replaced by the perturbed field, sampled at
    ``supersample``× finer voxel centres (so the reference renders what the approximation
    displaces on the fly)."""
    values = scene.values
    nz, ny, nx = values.shape
    p = voxel_centres((nx * supersample, ny * supersample, nz * supersample))
    baked = np.clip(sample_trilinear(values, displace(p, amplitude, frequency, seed)), 0.0, 1.0)
    baked = baked.astype(np.float32)
    volume = {"source": baked, "extent": list(scene.volume.extent), "normalize": "none"}
    return scene.with_({"volume": volume})
