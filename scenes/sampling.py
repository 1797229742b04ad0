"""Trilinear sampling of voxel-centred grids, and the bounds it implies.

A grid is indexed ``[z, y, x]`` (x fastest), optionally with trailing channel axes, and its
values sit at voxel centres: a position ``p`` ∈ [0, 1]³ reads ``p·N − 0.5`` with trilinear
interpolation and clamp-to-edge. That is OpenGL's ``GL_LINEAR`` + ``CLAMP_TO_EDGE`` and
Mitsuba's ``gridvolume`` (``filter_type=trilinear``, ``wrap_mode=clamp``) alike (docs/DESIGN.md,
"Units and conventions"); both renderers and the tests' oracles sample through these helpers.
"""

from __future__ import annotations

import numpy as np


def brick_extremum(grid: np.ndarray, brick: int, minimum: bool = False) -> np.ndarray:
    """The maximum (or minimum) of each brick of a grid, dilated by one voxel.

    For each brick of ``brick``³ voxels the extremum is taken over the brick's voxels dilated
    by one voxel on each side, clamped at the grid's edges. A trilinear sample anywhere in the
    brick's region mixes only those voxels, so it lies between the brick's minimum and maximum:
    the reference's majorant grid and the approximation's empty-space skipping both rest on it.

    Parameters
    ----------
    grid : numpy.ndarray
        Values ``[z, y, x]`` at voxel centres (trilinear + clamp), in any unit.
    brick : int
        Edge length of a brick, voxels (≥ 1).
    minimum : bool, optional
        Take the minimum instead of the maximum.

    Returns
    -------
    numpy.ndarray
        float64 ``[z, y, x]`` of shape ``ceil(N / brick)`` per axis, in the unit of ``grid``.

    Examples
    --------
    >>> g = np.zeros((4, 4, 4)); g[0, 0, 2] = 1.0     # in brick x = 1, beside brick x = 0
    >>> brick_extremum(g, 2).ravel().tolist()           # the dilation reaches brick x = 0
    [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    >>> float(brick_extremum(g, 2, minimum=True).max())
    0.0
    """
    d = np.asarray(grid, dtype=np.float64)
    op = np.minimum if minimum else np.maximum
    for axis in range(3):
        n = d.shape[axis]
        p = np.take(d, np.clip(np.arange(-1, n + 1), 0, n - 1), axis=axis)  # clamp-dilate
        d = op(
            op(np.take(p, range(0, n), axis=axis), np.take(p, range(1, n + 1), axis=axis)),
            np.take(p, range(2, n + 2), axis=axis),
        )
        nb = -(-n // brick)
        d = np.take(d, np.minimum(np.arange(nb * brick), n - 1), axis=axis)  # pad with edge
        shape = d.shape[:axis] + (nb, brick) + d.shape[axis + 1 :]
        d = (d.reshape(shape).min if minimum else d.reshape(shape).max)(axis=axis + 1)
    return d


def sample_trilinear(grid: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Sample a voxel-centred grid trilinearly, with clamp-to-edge.

    Texel centres sit at ``(i + 0.5) / N``; outside them the edge value is held.

    Parameters
    ----------
    grid : numpy.ndarray
        Values ``[z, y, x, ...]`` at voxel centres (trailing axes are channels).
    p : numpy.ndarray
        Positions ``[..., 3]`` = (x, y, z) in the box's unit cube [0, 1]³.

    Returns
    -------
    numpy.ndarray
        float64 samples of shape ``p.shape[:-1] + grid.shape[3:]``, in the unit of ``grid``.

    Examples
    --------
    >>> g = np.arange(2.0).reshape(1, 1, 2)           # two voxels along x: 0 and 1
    >>> sample_trilinear(g, np.array([[0.5, 0.5, 0.5], [0.0, 0.5, 0.5]])).tolist()
    [0.5, 0.0]
    """
    p = np.asarray(p, dtype=np.float64)
    shape = grid.shape[:3]
    idx, frac = [], []
    for axis, n in zip((0, 1, 2), (shape[2], shape[1], shape[0]), strict=True):
        c = np.clip(p[..., axis] * n - 0.5, 0.0, n - 1.0)
        i0 = np.minimum(np.floor(c).astype(np.int64), max(n - 2, 0))
        idx.append((i0, np.minimum(i0 + 1, n - 1)))
        frac.append(c - i0)
    (x0, x1), (y0, y1), (z0, z1) = idx
    fx, fy, fz = frac
    extra = (None,) * (grid.ndim - 3)
    fx, fy, fz = fx[(...,) + extra], fy[(...,) + extra], fz[(...,) + extra]
    g = grid.astype(np.float64, copy=False)
    c00 = g[z0, y0, x0] * (1 - fx) + g[z0, y0, x1] * fx
    c01 = g[z0, y1, x0] * (1 - fx) + g[z0, y1, x1] * fx
    c10 = g[z1, y0, x0] * (1 - fx) + g[z1, y0, x1] * fx
    c11 = g[z1, y1, x0] * (1 - fx) + g[z1, y1, x1] * fx
    c0 = c00 * (1 - fy) + c01 * fy
    c1 = c10 * (1 - fy) + c11 * fy
    return c0 * (1 - fz) + c1 * fz


def voxel_centres(resolution: tuple[int, int, int]) -> np.ndarray:
    """Voxel-centre positions of a grid in the unit cube.

    Parameters
    ----------
    resolution : tuple of int
        Voxels along (x, y, z).

    Returns
    -------
    numpy.ndarray
        float64 ``[z, y, x, 3]`` of (x, y, z) positions in [0, 1]³, ``(i + 0.5) / N``.

    Examples
    --------
    >>> voxel_centres((2, 1, 1))[0, 0, :, 0].tolist()
    [0.25, 0.75]
    """
    nx, ny, nz = resolution
    x = (np.arange(nx) + 0.5) / nx
    y = (np.arange(ny) + 0.5) / ny
    z = (np.arange(nz) + 0.5) / nz
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    return np.stack([xx, yy, zz], axis=-1)


def upsample(grid: np.ndarray, factor: int) -> np.ndarray:
    """Resample a grid at ``factor``× finer voxel centres (trilinear, clamp).

    Post-classification hands the reference such a supersampled grid (docs/DESIGN.md, "Units
    and conventions": classification).

    Parameters
    ----------
    grid : numpy.ndarray
        Values ``[z, y, x, ...]`` at voxel centres.
    factor : int
        Voxels per original voxel along each axis (1 returns ``grid`` itself).

    Returns
    -------
    numpy.ndarray
        float32 ``[factor·nz, factor·ny, factor·nx, ...]`` in the unit of ``grid`` (``grid``
        unchanged when ``factor`` is 1).
    """
    if factor == 1:
        return grid
    nz, ny, nx = grid.shape[:3]
    return sample_trilinear(grid, voxel_centres((nx * factor, ny * factor, nz * factor))).astype(
        np.float32
    )
