"""The learned field's input: a hierarchical density stencil oriented to the light.

After Kallweit, Müller, McWilliams, Gross, Novák, "Deep Scattering: Rendering Atmospheric
Clouds with Radiance-Predicting Neural Networks", ACM TOG 36(6), 2017: the network that
predicts multiply scattered light at a point x sees the density around x at several scales,
on a stencil turned toward the light. Here (``scenes/field.py`` names the features):

- **Mip levels** l = 0..L−1 (:data:`LEVELS`) of the extinction σt (world units⁻¹): level l
  has ``max(1, R >> l)`` cells per side of the volume's box (R the field's resolution), each
  the *exact box filter* (the mean over the cell) of the trilinear, clamp-to-edge σt field of
  the voxels (docs/DESIGN.md, "Units and conventions"), made separably from 1D box matrices
  (:func:`box_matrix`). Each level is padded with one cell of zeros on every side, so that it
  reads 0 one cell beyond the box and fades to it trilinearly (:func:`sample_level`).
- **The stencil**: at level l, offset s_l = c·2^l with c = max(extent)/R (world units), the
  level is sampled at x and at x + s_l·d for d ∈ (+l, −l, +t₁, −t₁, +t₂, −t₂) (:data:`STENCIL`),
  l the light's direction of propagation at x and (t₁, t₂) the orthonormal frame of
  :func:`light_frame` around it; each sample enters as log1p(σt·s_l), the optical depth of one
  cell of that level (dimensionless).
- **The optical depth toward the light**: τ from x to where the ray toward the light leaves
  the box (or reaches a point light), the midpoint rule with :data:`MARCH_STEPS` steps on level
  :data:`MARCH_LEVEL`; it enters as log1p(τ).
- **Absorption, per colour channel** (:data:`CHANNEL_FEATURES`, with the albedo at x): the same
  mip levels of the absorption coefficient σa = σt(1 − ϖ) of each channel, read at x
  (log1p(σa_l(x)·s_l), l = 0..L−1), and its optical depth toward the light on the same march
  (log1p(τa)). σt alone cannot say that the light reaching x crossed a layer that absorbs red:
  without these the network saw only the albedo at x (validation loss 0.222 → 0.202 with them,
  the same 300 volumes and 8000 steps; docs/indirect-models.md).

GLSL (``approx/shaders/field.comp``) evaluates the same stencil on the same padded levels,
uploaded from :func:`pyramid`; the two agree to float32 rounding (``tests/test_learned_field.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sampling import sample_trilinear

#: Mip levels of the stencil (cell sides c, 2c, 4c, 8c).
LEVELS = 4
#: The stencil's directions per level, in feature order ("c": x itself).
STENCIL = ("c", "+l", "-l", "+t1", "-t1", "+t2", "-t2")
#: Midpoint steps of the optical depth toward the light, and the level they read.
MARCH_STEPS = 16
MARCH_LEVEL = 2
#: The features that differ between colour channels, contiguous in :data:`DESCRIPTOR`:
#: ``albedo`` = the channel's box-filtered albedo at x, ``absorb{l}`` = log1p(σa_l(x)·s_l) of
#: the channel's absorption at level l, ``tau_absorb`` = log1p(τa toward the light).
CHANNEL_FEATURES: tuple[str, ...] = (
    "albedo",
    *(f"absorb{level}" for level in range(LEVELS)),
    "tau_absorb",
)
#: The input features, in order: ``sigma{l}_{d}`` = log1p(σt_l(x + s_l·d)·s_l) for level l and
#: stencil direction d (``scenes.STENCIL``), ``tau_light`` = log1p(τ to the light), the
#: :data:`CHANNEL_FEATURES`, ``g`` = the phase's mean cosine ḡ.
DESCRIPTOR: tuple[str, ...] = (
    *(f"sigma{level}_{d}" for level in range(LEVELS) for d in STENCIL),
    "tau_light",
    *CHANNEL_FEATURES,
    "g",
)


@dataclass(frozen=True)
class Pyramid:
    """The box-filtered grids a descriptor reads.

    Attributes
    ----------
    sigma : tuple of numpy.ndarray
        Level l: float32 ``[z, y, x]`` of ``max(1, R >> l) + 2`` cells per side, σt in world
        units⁻¹, one cell of zeros around the box's ``max(1, R >> l)`` box-filtered cells.
    albedo : numpy.ndarray
        float32 ``[z, y, x, 3]``, R per side: the box-filtered single-scattering albedo.
    absorb : tuple of numpy.ndarray
        Level l: float32 ``[z, y, x, 3]``, padded as ``sigma``: the box-filtered absorption
        coefficient σa = σt(1 − ϖ) per colour channel, world units⁻¹.
    extent : numpy.ndarray
        The box's size (x, y, z), world units.
    cell : float
        c = max(extent) / R, world units: level l's stencil offset is c·2^l.
    """

    sigma: tuple[np.ndarray, ...]
    albedo: np.ndarray
    absorb: tuple[np.ndarray, ...]
    extent: np.ndarray
    cell: float


def _interp_weights(u: np.ndarray, n: int) -> np.ndarray:
    """(len(u), n): the 1D linear, clamp-to-edge interpolation weights of n voxel-centred
    samples at coordinates u ∈ [0, 1]."""
    out = np.zeros((len(u), n))
    if n == 1:
        out[:, 0] = 1.0
        return out
    c = np.clip(u * n - 0.5, 0.0, n - 1.0)
    i0 = np.minimum(np.floor(c).astype(np.int64), n - 2)
    f = c - i0
    rows = np.arange(len(u))
    out[rows, i0] += 1.0 - f
    out[rows, i0 + 1] += f
    return out


def box_matrix(n_in: int, n_out: int) -> np.ndarray:
    """The exact box filter of a 1D voxel-centred, linearly interpolated (clamp-to-edge) signal
    of ``n_in`` samples over ``n_out`` equal cells of [0, 1].

    The interpolant is linear between voxel centres (and constant beyond the outer ones), so
    the trapezoid rule over the cell's ends and the centres inside it is exact.

    Returns
    -------
    numpy.ndarray
        float64 (n_out, n_in); each row sums to 1.

    Examples
    --------
    >>> box_matrix(2, 1).round(6).tolist()      # centres at 1/4, 3/4: the mean of both
    [[0.5, 0.5]]
    >>> box_matrix(2, 2).round(6).tolist()      # [0, 1/2]: 1/2 constant, then 1/4 linear
    [[0.875, 0.125], [0.125, 0.875]]
    """
    centres = (np.arange(n_in) + 0.5) / n_in
    out = np.zeros((n_out, n_in))
    for i in range(n_out):
        a, b = i / n_out, (i + 1) / n_out
        u = np.concatenate([[a], centres[(centres > a) & (centres < b)], [b]])
        w = _interp_weights(u, n_in)
        out[i] = (0.5 * (w[1:] + w[:-1]) * np.diff(u)[:, None]).sum(0) / (b - a)
    return out


def box_filter(grid: np.ndarray, cells: int) -> np.ndarray:
    """``grid`` ``[z, y, x, ...]`` box-filtered onto ``cells`` per side (float64)."""
    out = np.asarray(grid, dtype=np.float64)
    for axis in range(3):
        m = box_matrix(out.shape[axis], cells)
        out = np.moveaxis(np.tensordot(m, out, axes=([1], [axis])), 0, axis)
    return out


def pyramid(sigma_t: np.ndarray, albedo, extent, resolution: int) -> Pyramid:
    """The padded σt levels and the albedo grid for a field of ``resolution`` cells per side.

    Parameters
    ----------
    sigma_t : numpy.ndarray
        Extinction ``[z, y, x]`` at voxel centres, world units⁻¹ (achromatic).
    albedo : numpy.ndarray
        RGB albedo ``[z, y, x, 3]`` per voxel, or (3,) for the whole volume.
    extent : sequence of float
        The box's size (x, y, z), world units.
    resolution : int
        R, the field's cells per side.
    """
    sigma = np.asarray(sigma_t, dtype=np.float64)
    albedo = np.asarray(albedo, dtype=np.float64)
    absorption = sigma[..., None] * (1.0 - albedo)  # (3,) or [z, y, x, 3] albedo
    levels, absorb = [], []
    pad = ((1, 1),) * 3 + ((0, 0),)
    for level in range(LEVELS):
        cells = max(1, resolution >> level)
        levels.append(np.pad(box_filter(sigma, cells), 1).astype(np.float32))
        absorb.append(np.pad(box_filter(absorption, cells), pad).astype(np.float32))
    if albedo.ndim == 1:
        grid = np.broadcast_to(albedo.astype(np.float32), (resolution,) * 3 + (3,)).copy()
    else:
        grid = box_filter(albedo, resolution).astype(np.float32)
    ext = np.asarray(extent, dtype=np.float64)
    return Pyramid(tuple(levels), grid, tuple(absorb), ext, float(ext.max()) / resolution)


def sample_level(level: np.ndarray, world: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """A padded level (n + 2 cells per side; ``[z, y, x]`` or ``[z, y, x, channel]``) at world
    points (…, 3): volume coordinate tc = world/extent + 1/2 maps to (tc·n + 1)/(n + 2) in the
    padded grid (trilinear, clamp)."""
    n = np.array(level.shape[:3][::-1], dtype=np.float64) - 2.0
    tc = world / extent + 0.5
    return sample_trilinear(level, (tc * n + 1.0) / (n + 2.0))


def light_frame(l: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The orthonormal frame (t₁, t₂) around unit vectors ``l`` (…, 3) such that (t₁, t₂, l)
    is right-handed: Duff et al., "Building an Orthonormal Basis, Revisited", JCGT 6(1), 2017,
    with sign(l_z) taken as +1 at l_z = 0 (``approx/shaders/common.glsl:light_frame`` is the
    same formula).

    >>> t1, t2 = light_frame(np.array([0.0, -1.0, 0.0]))
    >>> (t1 + 0.0).tolist(), (t2 + 0.0).tolist()
    ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    """
    l = np.asarray(l, dtype=np.float64)
    x, y, z = l[..., 0], l[..., 1], l[..., 2]
    s = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (s + z)
    b = x * y * a
    t1 = np.stack([1.0 + s * x * x * a, s * b, -s * x], -1)
    t2 = np.stack([b, s + y * y * a, -y], -1)
    return t1, t2


def propagation(light, points: np.ndarray) -> np.ndarray:
    """The light's unit direction of propagation at world points (…, 3): a directional light's
    direction, or from a point light's position toward the point."""
    points = np.asarray(points, dtype=np.float64)
    if light.type == "point":
        r = points - np.asarray(light.position, dtype=np.float64)
        return r / np.linalg.norm(r, axis=-1, keepdims=True)
    d = np.asarray(light.direction, dtype=np.float64)
    return np.broadcast_to(d / np.linalg.norm(d), points.shape)


def exit_distance(light, points: np.ndarray, l: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """World distance from ``points`` toward the light (along −l) to the box's boundary, or to
    a point light if it is nearer."""
    half = 0.5 * np.asarray(extent, dtype=np.float64)
    u = -l
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(u > 0, (half - points) / u, np.where(u < 0, (-half - points) / u, np.inf))
    out = np.maximum(t.min(-1), 0.0)
    if light.type == "point":
        out = np.minimum(out, np.linalg.norm(points - np.asarray(light.position), axis=-1))
    return out


def features(pyr: Pyramid, light, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The descriptor's features at world points (n, 3) but ḡ, with one march toward the light
    for both optical depths (``field.comp``'s ``stencil_features`` is the same).

    Returns
    -------
    achromatic : numpy.ndarray
        float64 (n, L·7 + 1): the L·7 stencil samples log1p(σt·s_l), then log1p(τ toward the
        light).
    per_channel : numpy.ndarray
        float64 (n, 3 channels, len(:data:`CHANNEL_FEATURES`)): the albedo at x,
        log1p(σa_l(x)·s_l) per level, log1p(τa toward the light).
    """
    x = np.asarray(points, dtype=np.float64)
    l = propagation(light, x)
    t1, t2 = light_frame(l)
    directions = (np.zeros_like(x), l, -l, t1, -t1, t2, -t2)
    columns = []
    chromatic = [sample_trilinear(pyr.albedo, x / pyr.extent + 0.5)]
    for level in range(LEVELS):
        s = pyr.cell * 2.0**level
        for d in directions:
            columns.append(np.log1p(sample_level(pyr.sigma[level], x + s * d, pyr.extent) * s))
        chromatic.append(np.log1p(sample_level(pyr.absorb[level], x, pyr.extent) * s))
    tau, tau_a = _march(pyr, light, x, l)
    columns.append(np.log1p(tau))
    chromatic.append(np.log1p(tau_a))
    return np.stack(columns, -1), np.stack(chromatic, -1)


def _march(pyr: Pyramid, light, x: np.ndarray, l: np.ndarray):
    """The optical depths from x toward the light to the box's boundary (or a point light):
    τ (n,) of σt and τa (n, 3) of the channels' absorption, the midpoint rule with
    :data:`MARCH_STEPS` steps on level :data:`MARCH_LEVEL`."""
    t_exit = exit_distance(light, x, l, pyr.extent)
    tau, tau_a = np.zeros(len(x)), np.zeros((len(x), 3))
    for k in range(MARCH_STEPS):
        q = x - ((k + 0.5) / MARCH_STEPS * t_exit)[:, None] * l
        tau += sample_level(pyr.sigma[MARCH_LEVEL], q, pyr.extent)
        tau_a += sample_level(pyr.absorb[MARCH_LEVEL], q, pyr.extent)
    step = t_exit / MARCH_STEPS
    return tau * step, tau_a * step[:, None]


def cell_centres(extent, resolution: int) -> np.ndarray:
    """World positions ``[z, y, x, 3]`` (x, y, z) of the field's R³ cell centres over the box."""
    u = (np.arange(resolution) + 0.5) / resolution - 0.5
    zz, yy, xx = np.meshgrid(u, u, u, indexing="ij")
    return np.stack([xx, yy, zz], -1) * np.asarray(extent, dtype=np.float64)
