"""Closed forms and numerical oracles for homogeneous and gridded media (single scattering:
Chandrasekhar, "Radiative Transfer" (1950), ch. 1; the 90° cube: pbrt-v3 issue #69)."""

from __future__ import annotations

import math

import numpy as np

from scenes.sampling import sample_trilinear


def cube_side_lit_rows(sigma_t, albedo, phase_value, irradiance, y_edges):
    """Cube [−1,1]³, light along −y, orthographic view along −z: single scattering averaged
    over each pixel row [y0, y1] (box filter); rows outside the cube count only their overlap.

    L(y) = ϖ p E e^{−σt(1−y)} (1 − e^{−2σt}).
    """
    out = []
    for y0, y1 in y_edges:
        a, b = max(y0, -1.0), min(y1, 1.0)
        if b <= a:
            out.append(0.0)
            continue
        integral = (math.exp(-sigma_t * (1 - b)) - math.exp(-sigma_t * (1 - a))) / sigma_t
        out.append(
            albedo * phase_value * irradiance * (1 - math.exp(-2 * sigma_t)) * integral / (y1 - y0)
        )
    return np.array(out)


def cube_side_lit_point(sigma_t, albedo, phase_value, irradiance, y):
    """The same, point-sampled at height ``y`` (zero outside the cube)."""
    y = np.asarray(y, dtype=float)
    L = (
        albedo
        * phase_value
        * irradiance
        * np.exp(-sigma_t * (1 - y))
        * (1 - math.exp(-2 * sigma_t))
    )
    return np.where(np.abs(y) <= 1.0, L, 0.0)


def pixel_edges(height_world, rows):
    """(y0, y1) of each orthographic pixel row, top row first."""
    top = height_world / 2
    step = height_world / rows
    return [(top - (j + 1) * step, top - j * step) for j in range(rows)]


def optical_depth(sigma_t_grid, extent, x, y, steps=512):
    """τ along +z through the box at world (x, y): midpoint rule on the trilinear field."""
    ext = np.asarray(extent, dtype=float)
    z = (np.arange(steps) + 0.5) / steps  # volume coordinate
    xs = np.broadcast_to(np.asarray(x, float)[..., None], np.shape(x) + (steps,))
    ys = np.broadcast_to(np.asarray(y, float)[..., None], np.shape(y) + (steps,))
    p = np.stack([xs / ext[0] + 0.5, ys / ext[1] + 0.5, np.broadcast_to(z, xs.shape)], -1)
    inside = (np.abs(xs) <= ext[0] / 2) & (np.abs(ys) <= ext[1] / 2)
    sigma = sample_trilinear(sigma_t_grid, p) * inside
    return sigma.sum(-1) * ext[2] / steps


def orthographic_subpixels(height_world, width_px, height_px, n):
    """World (x, y) of n×n sub-pixel samples: arrays (H, W, n*n) for an orthographic camera at
    +z looking down −z, centred on the origin."""
    w_world = height_world * width_px / height_px
    sx = (np.arange(width_px * n) + 0.5) / (width_px * n) * w_world - w_world / 2
    sy = height_world / 2 - (np.arange(height_px * n) + 0.5) / (height_px * n) * height_world
    X, Y = np.meshgrid(sx, sy)
    X = (
        X.reshape(height_px, n, width_px, n)
        .transpose(0, 2, 1, 3)
        .reshape(height_px, width_px, n * n)
    )
    Y = (
        Y.reshape(height_px, n, width_px, n)
        .transpose(0, 2, 1, 3)
        .reshape(height_px, width_px, n * n)
    )
    return X, Y


def hg(g, cos_theta):
    return (1 - g * g) / (4 * math.pi * (1 + g * g - 2 * g * cos_theta) ** 1.5)


def homogeneous(
    source="procedural:constant",
    density=1.0,
    albedo=0.8,
    light=None,
    camera=None,
    phase=None,
    extent=(2.0, 2.0, 2.0),
    **volume,
):
    """A scene with a linear transfer function (σt = density × value, constant albedo): by
    default a homogeneous box lit from above and seen orthographically along −z."""
    import scenes

    return scenes.load(
        {
            "name": "h",
            "volume": {
                "source": source,
                "resolution": volume.pop("resolution", 4),
                "extent": list(extent),
                **volume,
            },
            "transfer": {
                "points": [
                    {"value": 0.0, "extinction": 0.0, "albedo": albedo},
                    {"value": 1.0, "extinction": 1.0, "albedo": albedo},
                ]
            },
            "medium": {"density_scale": density, "phase": phase or {"type": "isotropic"}},
            "light": light or {"type": "directional", "direction": [0, -1, 0], "irradiance": 3.0},
            "camera": camera
            or {
                "type": "orthographic",
                "origin": [0, 0, 4],
                "target": [0, 0, 0],
                "height": 2.5,
                "resolution": [40, 40],
            },
        }
    )


def centre_camera_rays(camera, n):
    """Origins and unit directions (H, W, n*n, 3) of n×n sub-pixel rays of a camera looking
    along −z with +y up (perspective: from its origin, vertical ``fov``; orthographic: from
    its image rectangle, ``height`` tall), pixel (0, 0) top-left, as Mitsuba samples them."""
    width, height = camera.resolution
    sx = (np.arange(width * n) + 0.5) / (width * n) * 2 - 1  # NDC, left to right
    sy = 1 - (np.arange(height * n) + 0.5) / (height * n) * 2  # NDC, top to bottom
    X, Y = np.meshgrid(sx, sy)
    X, Y = (
        a.reshape(height, n, width, n).transpose(0, 2, 1, 3).reshape(height, width, -1)
        for a in (X, Y)
    )
    o = np.broadcast_to(np.asarray(camera.origin, float), X.shape + (3,)).copy()
    if camera.type == "perspective":
        t = math.tan(math.radians(camera.fov) / 2)
        d = np.stack([X * t * width / height, Y * t, -np.ones_like(X)], -1)
        return o, d / np.linalg.norm(d, axis=-1, keepdims=True)
    hh = camera.height / 2
    o[..., 0] += X * hh * width / height
    o[..., 1] += Y * hh
    return o, np.broadcast_to(np.array([0.0, 0.0, -1.0]), o.shape).copy()


def chord_to_boundary(o, d, half):
    """ℓ: the distance from o (inside the box [−half, half]) along unit d to its boundary."""
    half = np.asarray(half, float)
    with np.errstate(divide="ignore"):
        t = np.where(d != 0, (np.sign(d) * half - o) / d, np.inf)
    return t.min(-1)


def inside_transmittance(sigma_t, o, d, half):
    """A camera ray starting inside a homogeneous box of σt: T = e^{−σt ℓ} to the boundary
    (seen against a unit sky)."""
    return np.exp(-sigma_t * chord_to_boundary(o, d, half))


def inside_single(sigma_t, albedo, phase_value, irradiance, o, d, half):
    """Single scattering seen by a ray starting inside a homogeneous box [−half, half] of σt,
    lit by a directional light along −y (irradiance E, entering at the top face y = h):

    L = ∫₀^ℓ ϖ σt p E e^{−σt(h − o_y − t d_y)} e^{−σt t} dt
      = ϖ p E e^{−σt(h − o_y)} (1 − e^{−σt ℓ (1 − d_y)}) / (1 − d_y),

    ℓ the chord to the boundary; → ϖ p E e^{−σt(h − o_y)} σt ℓ as d_y → 1. ``phase_value``
    is p at cos θ = d_y (θ between the light's propagation and the direction to the eye)."""
    ell = chord_to_boundary(o, d, half)
    k = 1.0 - d[..., 1]
    x = sigma_t * ell * k
    factor = np.where(k > 1e-12, -np.expm1(-x) / np.where(k > 1e-12, k, 1.0), sigma_t * ell)
    return albedo * phase_value * irradiance * np.exp(-sigma_t * (half[1] - o[..., 1])) * factor
