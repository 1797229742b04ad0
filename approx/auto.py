"""What ``slices = "auto"`` and ``light_resolution = "auto"`` resolve to, in numpy: no GL here.

Both follow the sampling the frame actually needs rather than one fixed size:

- **Slices** (:func:`slices_for`): the number of voxel layers the slice axis crosses. A
  trilinearly reconstructed grid of n_i voxels over e_i world units along axis i is band-limited
  to n_i / (2 e_i) cycles per unit along that axis, so along the unit slice axis h it varies at
  up to Σ|h_i| n_i / (2 e_i); sampled at the Nyquist rate across the box's span Σ|h_i| e_i along
  h, that is ``voxels_along(h) = (Σ|h_i| e_i)(Σ|h_i| n_i / e_i)`` planes (n for a cube seen along
  an axis, 3n along its diagonal). ``slices = ceil(SLICES_PER_VOXEL × voxels_along)`` within
  :data:`SLICES_AUTO_RANGE`. The paper's opacity correction (physical α per slice, the distance
  travelled between slices) keeps the image independent of the count for piecewise-constant
  media, so only the density's variation between planes is at stake; the blur per slice scales
  with 1/√slices so the total spread is the same at every count.
- **Light buffer** (:func:`light_resolution_for`): the texels the light's view of the box needs
  — :data:`TEXELS_PER_VOXEL` texels per voxel across the box as the light sees it (shadows as
  sharp as the data, but no sharper than the eye resolves: at most
  :data:`TEXELS_PER_EYE_PIXEL` per eye-buffer pixel across the box's image),
  :data:`TEXELS_PER_SLICE` texels per slice spacing (each slab's attenuation is written where
  the slab lies in the buffer: coarser texels alias the slab pattern, and the direct term
  stops converging with the slice count), and
  :data:`TEXELS_PER_BLUR` texels per blur radius of one slice (each
  slice resamples the buffer at the blur taps' sub-texel offsets; the bilinear resampling's own
  diffusion, about a texel² per slice, must stay below the blur it models, whose variance per
  slice is radius² / slices) — rounded up to a multiple of 16 within :data:`LIGHT_AUTO_RANGE`.

References
----------
Kniss, Premože, Hansen, Shirley, McPherson, "A Model for Volume Lighting and Modeling", IEEE
TVCG 9(2), 2003, §4 (half-angle slicing, opacity correction) and §5 (the blurred light buffer).
"""

from __future__ import annotations

import math

import numpy as np

#: slices = "auto": slices per voxel layer crossed along the slice axis (Nyquist = 1), and the
#: range the count is kept in. Measured on every library scene against its reference
#: (docs/results/auto-settings.md, ``tools/auto_settings.py``), with ``slab = "exact"``: at
#: 0.35 slices per voxel layer relMSE stays within +2 % of its 256-slice value on the scenes
#: whose voxels set the count (the datasets: 0.5 gave −1.5…+1.4 %, 0.25 up to +7.2 % on the
#: bonsai's ``recommended``); the floor of 80 is set by the scenes they don't (the 8³ cubes,
#: the spheres, the smoke): at 80 slices the largest rise is sphere-low-albedo's ``recommended``,
#: +4.8 %, at 64 its paper model's +11.4 %. Before the exact slab integral these had to be 0.5
#: and 96 (the back-lit cube's ``recommended`` +13 % at 64 slices).
SLICES_PER_VOXEL = 0.35
SLICES_AUTO_RANGE = (80, 512)

#: light_resolution = "auto": texels per voxel across the light's view of the box, per slice
#: spacing, per blur radius of one slice, and the range (texels per side, rounded up to 16).
#: Half a texel per voxel: on the bonsai (256³, 4×4 samples per pixel) ``recommended``'s relMSE
#: is 0.0056 at 432 texels (one per voxel), 0.0058 at 256 and 0.0064 at 128; the paper's model
#: does not change (0.125–0.128).
#: The floor is bounded by the side-lit cube's closed form (tests/test_approx.py::test_direct_
#: mode_converges_to_the_cube_lit_at_90_degrees): at 32 slices its direct term's error is 0.066
#: at 128 texels and 0.087 at 64 (the light's slice pattern aliases).
TEXELS_PER_VOXEL = 0.5
TEXELS_PER_EYE_PIXEL = 1.0
TEXELS_PER_SLICE = 1.0
TEXELS_PER_BLUR = 1.0
LIGHT_AUTO_RANGE = (128, 1024)

#: field_resolution = "auto" (indirect_model = learned): field cells per voxel of the volume's
#: longest side, and the range (cells per side, rounded up to 16). The training descriptors are
#: computed at this same resolution (``learn.dataset.descriptors``): the stencil's cell is the
#: field's. Measured (``full``, 4×4 samples per pixel, relMSE against all orders;
#: docs/results/learned.md, docs/indirect-models.md): with the first network, the bonsai (256³)
#: 0.021 at 64 cells, 0.016 at 96, 0.013 at 128, 0.0116 at 192, 0.0114 at 256, the engine
#: 0.0096 / 0.0050 / 0.0041 at 64 / 96 / 128 — past half a cell per voxel the error stops
#: falling while the field pass's cells grow as R³; with the floor at 32 instead of 64 (and the
#: network trained so) the 25 evaluation scenes' mean fell 0.0125 → 0.0094, the coarser
#: stencil reaching further across thick media, and a 64³ volume's field pass is 8× cheaper.
FIELD_CELLS_PER_VOXEL = 0.5
FIELD_AUTO_RANGE = (32, 128)


def voxels_along(h, shape_zyx, extent) -> float:
    """Voxel layers crossed along the unit axis ``h`` across the box: the span
    Σ|h_i| e_i (world units) times the grid's sampling rate along h, Σ|h_i| n_i / e_i (planes
    per world unit); ``shape_zyx`` the grid's shape ``[z, y, x]``, ``extent`` (x, y, z)."""
    h = np.abs(np.asarray(h, dtype=np.float64))
    n = np.asarray(shape_zyx[:3][::-1], dtype=np.float64)
    e = np.asarray(extent, dtype=np.float64)
    return float((h @ e) * (h @ (n / e)))


def slices_for(setting, h, shape_zyx, extent) -> int:
    """The slice count: ``setting`` itself when it is a number; for "auto",
    ceil(:data:`SLICES_PER_VOXEL` × :func:`voxels_along`) within :data:`SLICES_AUTO_RANGE`.

    Examples
    --------
    >>> slices_for("auto", [0.0, 0.0, 1.0], (64, 64, 64), (2.0, 2.0, 2.0))
    80
    >>> slices_for("auto", [0.0, 0.0, 1.0], (256, 256, 256), (2.0, 2.0, 2.0))
    90
    >>> slices_for("auto", np.ones(3) / math.sqrt(3), (256, 256, 256), (2.0, 2.0, 2.0))
    269
    >>> slices_for(100, [0.0, 0.0, 1.0], (64, 64, 64), (2.0, 2.0, 2.0))
    100
    """
    if setting != "auto":
        return int(setting)
    count = math.ceil(SLICES_PER_VOXEL * voxels_along(h, shape_zyx, extent) - 1e-9)
    return int(np.clip(count, *SLICES_AUTO_RANGE))


def light_resolution_for(
    setting,
    footprint_world: float,
    voxel_world: float,
    spacing_world: float,
    blur_world: float,
    eye_pixels: float = math.inf,
) -> int:
    """The light buffer's texels per side: ``setting`` itself when it is a number; for "auto",
    the largest of :data:`TEXELS_PER_VOXEL` × footprint / voxel (at most
    :data:`TEXELS_PER_EYE_PIXEL` × ``eye_pixels``), :data:`TEXELS_PER_SLICE` ×
    footprint / spacing and :data:`TEXELS_PER_BLUR` × footprint / blur, rounded up to a
    multiple of 16 within :data:`LIGHT_AUTO_RANGE`.

    Parameters
    ----------
    setting : int or "auto"
    footprint_world : float
        The side of the box as the light sees it (world units; for a point light, on the
        plane through the box's nearest point, normal to the light's axis).
    voxel_world : float
        The grid's smallest voxel side, world units.
    spacing_world : float
        The distance between slices, world units.
    blur_world : float
        The indirect blur's radius per slice, world units (0: no blur term).
    eye_pixels : float
        The larger side of the box's image in eye-buffer pixels (supersamples), the
        detail the eye resolves (:func:`approx.projection.eye_footprint`).

    Examples
    --------
    >>> light_resolution_for("auto", 3.0, 2.0 / 256, 3.46 / 384, 0.25 / math.sqrt(384))
    336
    >>> light_resolution_for("auto", 3.0, 2.0 / 512, 3.46 / 128, 0.0, eye_pixels=200)
    208
    >>> light_resolution_for("auto", 3.0, 2.0 / 8, 3.46 / 96, 0.0)
    128
    >>> light_resolution_for(96, 3.0, 0.01, 0.01, 0.01)
    96
    """
    if setting != "auto":
        return int(setting)
    voxels = min(
        TEXELS_PER_VOXEL * footprint_world / voxel_world, TEXELS_PER_EYE_PIXEL * eye_pixels
    )
    side = max(voxels, TEXELS_PER_SLICE * footprint_world / spacing_world)
    if blur_world > 0.0:
        side = max(side, TEXELS_PER_BLUR * footprint_world / blur_world)
    return int(np.clip(16 * math.ceil(side / 16 - 1e-9), *LIGHT_AUTO_RANGE))


def field_resolution_for(setting, shape_zyx) -> int:
    """The learned field's cells per side: ``setting`` itself when it is a number; for "auto",
    :data:`FIELD_CELLS_PER_VOXEL` × the grid's longest side in voxels, rounded up to a multiple
    of 16 within :data:`FIELD_AUTO_RANGE`.

    Examples
    --------
    >>> field_resolution_for("auto", (256, 256, 256)), field_resolution_for("auto", (64, 64, 64))
    (128, 32)
    >>> field_resolution_for("auto", (113, 180, 200)), field_resolution_for(12, (256, 256, 256))
    (112, 12)
    """
    if setting != "auto":
        return int(setting)
    cells = 16 * math.ceil(FIELD_CELLS_PER_VOXEL * max(shape_zyx[:3]) / 16 - 1e-9)
    return int(np.clip(cells, *FIELD_AUTO_RANGE))
