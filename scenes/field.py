"""The learned multiple-scattering field (``indirect_model = "learned"``): its inputs, its
network and the field itself, in numpy.

What the network predicts, at a point x of the field's grid and per colour channel, is the
fluence φ(x) = ∫ L dω and first moment E(x) = ∫ ω L dω (ω the direction of propagation) of the
radiance arriving at x that has already scattered at least once — what a probe estimates
(docs/DESIGN.md, "Probes and learned fields") — divided by E₀(x), the light's *unattenuated*
irradiance at x (directional: its irradiance; point: I/r²). E is expressed in the light's frame
at x, (E·l, E·t₁, E·t₂) (:data:`OUTPUTS`; ``scenes.stencil.light_frame``). The observer pass
adds, per channel, the in-scattered indirect radiance of the HG-lobe closure
(:func:`in_scattered`: the arriving light taken as the HG lobe with that fluence and first
moment, seen through the phase's HG of mean cosine ḡ):

    L_s(x, ω_o) = σs(x) · E₀(x) · φ̃ · HG(ê·ω_o; ḡA),   A = |Ẽ|/φ̃,  ê = Ẽ/|Ẽ|,

ω_o the direction toward the eye, ḡ the phase function's mean cosine (0 with ``phase = false``:
φ̃/4π), φ̃ = φ/E₀ and Ẽ = E/E₀ (dimensionless). Its first two Legendre terms are the P1
truncation σs/(4π)·E₀·(φ̃ + 3ḡẼ·ω_o), which the first network was seen through. Kallweit et
al. 2017 ("Deep Scattering", ACM TOG 36(6)) predict radiance from a hierarchical density
stencil the same way; here the network runs once per grid point (``approx/shaders/field.comp``)
instead of once per shading point.

The input (:data:`DESCRIPTOR`, :func:`descriptors`) is ``scenes/stencil.py``'s stencil, then
the channel's albedo and absorption features, and ḡ. The network (:class:`Network`, saved as
``.npz``) is a residual MLP; :func:`forward` is its numpy definition — what training builds
inputs and outputs with, and the oracle of the GLSL.
"""

from __future__ import annotations

import numpy as np

from . import stencil
from .network import (
    FORMAT,
    KEYS,
    OUTPUTS,
    WEIGHTS,
    Network,
    constant_network,
    forward,
    initial_network,
    load_network,
    outputs,
    raw_outputs,
)
from .stencil import DESCRIPTOR

__all__ = [
    "DESCRIPTOR",
    "FIELD_RESOLUTION",
    "FORMAT",
    "KEYS",
    "OUTPUTS",
    "WEIGHTS",
    "Network",
    "constant_network",
    "descriptors",
    "field_grid",
    "forward",
    "in_scattered",
    "initial_network",
    "load_network",
    "outputs",
    "raw_outputs",
    "sample_field",
    "stored",
    "unstored",
]

#: The smallest φ̃ the field's textures take the logarithm of (:func:`stored`; ``field.comp``
#: uses the same).
PHI_FLOOR = 1e-30
#: The HG-lobe closure's largest mean cosine A = |Ẽ|/φ̃ (:func:`in_scattered`): HG(·; k) peaks
#: as (1 + k)/(1 − k)², kept finite in float32 (``indirect/learned.glsl`` uses the same).
LOBE_MAX_A = 0.999
#: The numpy functions' default cells per side R (the renderer's ``field_resolution`` is
#: "auto": ``approx.auto.field_resolution_for``).
FIELD_RESOLUTION = 64
#: Points per chunk of :func:`field_grid` (bounds its memory: ~200 MB at the default net).
CHUNK = 1 << 16


def descriptors(
    sigma_t, albedo, g: float, extent, light, points, resolution: int = FIELD_RESOLUTION
) -> np.ndarray:
    """The network's inputs at world points, per colour channel.

    Parameters
    ----------
    sigma_t : numpy.ndarray
        Extinction ``[z, y, x]`` at voxel centres, world units⁻¹ (achromatic).
    albedo : numpy.ndarray
        Single-scattering albedo, RGB ``[z, y, x, 3]`` per voxel or (3,) for the volume.
    g : float
        The phase function's mean cosine ḡ.
    extent : sequence of float
        The box's size (x, y, z), world units (the box is centred at the origin).
    light : scenes.Light
        ``directional`` (``direction`` of propagation) or ``point`` (``position``).
    points : numpy.ndarray
        World positions (n, 3).
    resolution : int, optional
        The field's cells per side R (sets the stencil's cell c = max(extent)/R).

    Returns
    -------
    numpy.ndarray
        float32 (n, 3, len(:data:`DESCRIPTOR`)): channel c's features at each point
        (dimensionless; only ``scenes.stencil.CHANNEL_FEATURES`` differ between channels).

    References
    ----------
    Kallweit et al., "Deep Scattering", ACM TOG 36(6), 2017, §4 (the hierarchical stencil).
    """
    pyr = stencil.pyramid(sigma_t, albedo, extent, resolution)
    return _descriptors(pyr, g, light, np.asarray(points, dtype=np.float64).reshape(-1, 3))


def _descriptors(pyr: stencil.Pyramid, g: float, light, points: np.ndarray) -> np.ndarray:
    achromatic, per_channel = stencil.features(pyr, light, points)
    first = DESCRIPTOR.index(stencil.CHANNEL_FEATURES[0])
    out = np.empty((len(points), 3, len(DESCRIPTOR)), dtype=np.float32)
    out[..., : achromatic.shape[1]] = achromatic[:, None, :]
    out[..., first : first + len(stencil.CHANNEL_FEATURES)] = per_channel
    out[..., DESCRIPTOR.index("g")] = g
    return out


def field_grid(
    sigma_t, albedo, g: float, extent, light, net: Network, resolution: int = FIELD_RESOLUTION
) -> tuple[np.ndarray, np.ndarray]:
    """The field at its grid's cell centres: the numpy oracle of ``approx/shaders/field.comp``.

    Parameters
    ----------
    sigma_t, albedo, g, extent, light
        As :func:`descriptors`.
    net : Network
        The network.
    resolution : int, optional
        R, cells per side over the box.

    Returns
    -------
    phi : numpy.ndarray
        float32 ``[z, y, x, 3]``: φ̃ per channel (φ / E₀, dimensionless, ≥ 0).
    E : numpy.ndarray
        float32 ``[z, y, x, 3, 3]``: Ẽ per channel (axis −2) in the light's frame (axis −1:
        l, t₁, t₂), E / E₀.
    """
    pyr = stencil.pyramid(sigma_t, albedo, extent, resolution)
    points = stencil.cell_centres(extent, resolution).reshape(-1, 3)
    out = np.empty((len(points), 3, len(OUTPUTS)), dtype=np.float32)
    for start in range(0, len(points), CHUNK):
        chunk = points[start : start + CHUNK]
        out[start : start + CHUNK] = forward(net, _descriptors(pyr, g, light, chunk))
    grid = out.reshape((resolution,) * 3 + (3, len(OUTPUTS)))
    return np.ascontiguousarray(grid[..., 0]), np.ascontiguousarray(grid[..., 1:])


def stored(phi, E) -> tuple[np.ndarray, np.ndarray]:
    """The field as its textures hold it and the observer pass interpolates it: log φ̃ and
    Ẽ/φ̃ (φ̃ floored at :data:`PHI_FLOOR`), from φ̃ ``[..., 3]`` and Ẽ ``[..., 3, 3]``.

    Fluence falls exponentially into a thick or absorbing medium, and trilinear interpolation
    of φ̃ itself lies above such a profile between the cells (by 3–9 % at the surface of the
    optically thick held-out draw layered-20004, whose learned term was 1.28× the reference's);
    interpolated as log φ̃ it is exact for an exponential, and the first moment, as the
    bounded mean direction Ẽ/φ̃ (|Ẽ/φ̃| < 1), is smooth where φ̃ is not."""
    phi = np.maximum(np.asarray(phi, dtype=np.float64), PHI_FLOOR)
    return np.log(phi), np.asarray(E, dtype=np.float64) / phi[..., None]


def unstored(log_phi, ratio) -> tuple[np.ndarray, np.ndarray]:
    """φ̃ and Ẽ from :func:`stored`'s (log φ̃, Ẽ/φ̃)."""
    phi = np.exp(np.asarray(log_phi, dtype=np.float64))
    return phi, np.asarray(ratio, dtype=np.float64) * phi[..., None]


def sample_field(phi_grid, e_grid, tc) -> tuple[np.ndarray, np.ndarray]:
    """φ̃ and Ẽ at volume coordinates ``tc`` (…, 3) from the grids ``field_grid`` returns, as the
    observer pass reads them: :func:`stored`'s form sampled trilinearly, then
    :func:`unstored`."""
    from .sampling import sample_trilinear

    log_phi, ratio = stored(phi_grid, e_grid)
    return unstored(sample_trilinear(log_phi, tc), sample_trilinear(ratio, tc))


def in_scattered(phi, e_dot, e_len, g: float) -> np.ndarray:
    """The eye term of the learned field per unit σs and E₀: the HG-lobe closure
    φ̃·HG(ê·ω_o; ḡA), A = |Ẽ|/φ̃ (``indirect/learned.glsl`` computes the same in float32).

    The arriving already-scattered light is taken as an HG lobe of mean cosine A about
    ê = Ẽ/|Ẽ| — the one radiance of that shape with the predicted fluence and first moment; its
    convolution with the phase's HG of mean cosine ḡ is HG of ḡA (Funk–Hecke: both are
    Legendre series, with coefficients A^l and ḡ^l). Against the probes' exact phase-weighted
    in-scattering (``reference.probe(..., toward=...)``) it beat the P1 truncation
    (φ̃ + 3ḡẼ·ω_o)/4π on both the forward sphere (g = 0.9: relMSE 0.054 against 0.20) and the
    procedural cloud (g = 0.6: 0.018 against 0.053), from the probes' own φ and E
    (docs/indirect-models.md).

    Parameters
    ----------
    phi : array_like
        φ̃ (≥ 0).
    e_dot, e_len : array_like
        Ẽ·ω_o and |Ẽ| (|Ẽ| < φ̃), ω_o the unit direction toward the eye.
    g : float
        The phase's mean cosine ḡ (0: isotropic, φ̃/4π).

    Returns
    -------
    numpy.ndarray
        φ̃·HG(cos; k)/…: radiance per unit σs and E₀, sr⁻¹.
    """
    phi, e_dot, e_len = (np.asarray(a, dtype=np.float64) for a in (phi, e_dot, e_len))
    k = g * np.minimum(e_len / np.maximum(phi, 1e-30), LOBE_MAX_A)
    cos_e = np.clip(e_dot / np.maximum(e_len, 1e-30), -1.0, 1.0)
    d = 1.0 + k * k - 2.0 * k * cos_e
    return phi * (1.0 - k * k) / (d * np.sqrt(d)) / (4.0 * np.pi)
