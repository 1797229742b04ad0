"""Probes: the already-scattered radiance arriving at world points, as fluence and first moment.

A probe at a world point x estimates the radiance L(x, ω) arriving at x that has scattered
at least once (everything but the light's unscattered beam), ω the direction in which that
light *propagates*, and reduces it per colour channel to its fluence and first moment

    φ(x) = ∫ L(x, ω) dω,        E(x) = ∫ ω L(x, ω) dω,

both in W m⁻² (the images' radiance × sr): E points the way the scattered light flows. Paths
start at x in directions −ω drawn uniformly on the sphere (pdf 1/4π) and are traced by
``vl_volpath``'s own estimator (:meth:`reference.integrators.vl_volpath.VolumePathTracer.probe`:
free flights, next-event estimation at every real scattering vertex, phase sampling, Russian
roulette), with emitters seen directly from x hidden; so φ = mean(4π L), E = mean(4π ω L).

This is what a learned field of the approximation's indirect term consumes (DESIGN.md,
"Probes and learned fields"): the radiance a point x scatters toward ω_o from light that has
already scattered — orders ≥ 2 of the image — is

    σs(x) S(x, ω_o),    S(x, ω_o) = ∫ p(ω·ω_o) L(x, ω) dω ≈ (φ(x) + 3 g E(x)·ω_o) / (4π),

the approximation exact for the isotropic phase (g = 0) and the P1 (first-order spherical
harmonics) truncation for Henyey–Greenstein's mean cosine g otherwise
(:meth:`ProbeResult.in_scattered`). Given the directions ω_o (``toward``), a probe also
estimates S itself, exactly for any phase function: ``spp`` further paths per point start in
directions −ω with ω drawn from p(ω·ω_o) about ω_o (``sample_cosine`` of
:mod:`scenes.phase`: HG's closed-form inversion, else a numeric inverse CDF with its weight
p/pdf), and S = mean(w L) (:attr:`ProbeResult.inscattered`).

References
----------
Kallweit, S., Müller, T., McWilliams, B., Gross, M. and Novák, J. 2017. Deep Scattering:
rendering atmospheric clouds with radiance-predicting neural networks. ACM TOG 36(6).
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass

import numpy as np

import scenes
from scenes import SettingsError
from scenes.stencil import light_frame

from . import variant as variant_mod
from .passes import Pass
from .request import resolve_integrator, settings_for

FOUR_PI = 4.0 * math.pi
#: The most rays one batch launches (``batch_rays``' default): bounds the JIT's memory.
MAX_BATCH = 2**20
#: The ``vl_volpath`` switches a probe accepts (the ``eye_*`` ones speak of a camera).
PROBE_OPTIONS = ("majorant_brick", "majorant_transmittance")
#: How ``toward``'s directions are drawn: from the phase function about ω_o (the estimator),
#: or uniformly on the sphere weighted 4π p (a second estimator of the same S, for checks).
TOWARD_SAMPLING = ("phase", "uniform")
#: ``toward``'s directions must have |ω_o| within this of 1 (they are then renormalised).
UNIT_TOLERANCE = 1e-4
#: A point closer than this to the box's boundary (relative to its largest side) is refused:
#: whether its rays start in the medium or in vacuum would be a matter of rounding.
BOUNDARY_TOLERANCE = 1e-5


@dataclass
class ProbeResult:
    """Fluence and first moment of the already-scattered radiance at each probe point.

    Attributes
    ----------
    points : numpy.ndarray
        (n, 3) world points, as given (float64).
    inside : numpy.ndarray
        (n,) bool: the point lies inside the volume's box (its rays start in the medium);
        else they start in vacuum and may enter the box.
    phi, phi_se : numpy.ndarray
        (n, 3) fluence φ per RGB channel in W m⁻², and its standard error.
    E, E_se : numpy.ndarray
        (n, 3, 3) first moment, laid out ``[point, channel, xyz]``, in W m⁻², and its
        standard error; ω is the light's direction of propagation.
    spp : int
        Directions per point (of each estimator: with ``toward``, 2 × spp paths per point).
    seed, max_depth, rr_depth : int
        As requested (``max_depth`` −1: all orders).
    integrator_options : dict
        The ``vl_volpath`` switches that ran (filled in).
    variant : str
        The Mitsuba variant.
    wall_s : float
        Tracing time in seconds (the scene load and the first batch's JIT compile included).
    rays_per_s : float
        Paths traced (n × spp, twice that with ``toward``) / ``wall_s``.
    inscattered, inscattered_se : numpy.ndarray or None
        (n, 3) S(x, ω_o) = ∫ p(ω·ω_o) L(x, ω) dω per RGB channel toward each point's
        ``toward`` direction ω_o, in W m⁻² sr⁻¹ (the in-scattered radiance per unit σs), and
        its standard error std(ddof=1)/√spp; None when no ``toward`` was given.
    """

    points: np.ndarray
    inside: np.ndarray
    phi: np.ndarray
    E: np.ndarray
    phi_se: np.ndarray
    E_se: np.ndarray
    spp: int
    seed: int
    max_depth: int
    rr_depth: int
    integrator_options: dict
    variant: str
    wall_s: float
    rays_per_s: float
    inscattered: np.ndarray | None = None
    inscattered_se: np.ndarray | None = None

    def in_scattered(self, omega_o, g: float, sigma_s=1.0) -> np.ndarray:
        """σs/(4π) (φ + 3 g E·ω_o): the P1 estimate of the already-scattered radiance each
        point scatters toward ω_o (per unit length, W m⁻² sr⁻¹ per world unit); the exact
        σs S is ``sigma_s * inscattered`` (a probe given ``toward``).

        Parameters
        ----------
        omega_o : array_like
            (3,) or (n, 3) unit direction from the point toward the eye (propagation of the
            scattered light).
        g : float
            The phase function's mean cosine (0: isotropic, where this is exact).
        sigma_s : float or array_like
            Scattering coefficient σs = ϖ σt in 1/world-unit: scalar, (n,) or (n, 3).

        Returns
        -------
        numpy.ndarray
            (n, 3) per point and channel.
        """
        w = np.broadcast_to(np.asarray(omega_o, dtype=float), self.points.shape)
        s = np.asarray(sigma_s, dtype=float)
        s = s[:, None] if s.ndim == 1 else s
        return s * p1_in_scattered(self.phi, self.E, w, g)[0]


def p1_in_scattered(phi, E, omega_o, g: float, phi_se=None, E_se=None):
    """The P1 closure (φ + 3g E·ω_o)/4π (n, 3) of φ (n, 3) and E (n, 3, 3) ``[point, channel,
    xyz]`` toward unit ω_o (n, 3), g the phase's mean cosine; and its standard error from
    ``phi_se``, ``E_se`` (taken as independent), or None without them."""
    value = (phi + 3.0 * g * np.einsum("ncx,nx->nc", E, omega_o)) / FOUR_PI
    if phi_se is None or E_se is None:
        return value, None
    e_se = np.sqrt(np.einsum("ncx,nx->nc", E_se**2, omega_o**2))
    return value, np.sqrt(phi_se**2 + (3.0 * g * e_se) ** 2) / FOUR_PI


def _float_array(value, what: str, name: str) -> np.ndarray:
    """``value`` as a float64 array; SettingsError naming ``name`` where it is not numbers."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SettingsError(
            f"must be an (n, 3) array of {what}, got {type(value).__name__}", name
        ) from None


def _check_points(points) -> np.ndarray:
    """The points as a float64 (n, 3) array; SettingsError naming ``points`` otherwise."""
    p = _float_array(points, "world points", "points")
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise SettingsError(
            f"must be an (n, 3) array of world points with n >= 1, got shape {p.shape}", "points"
        )
    if not np.isfinite(p).all():
        raise SettingsError("must be finite (no NaN or inf)", "points")
    return p


def _check_toward(toward, n: int) -> np.ndarray | None:
    """``toward`` as float64 (n, 3) unit rows (renormalised), or None; SettingsError naming
    ``toward`` otherwise."""
    if toward is None:
        return None
    w = _float_array(toward, "unit directions", "toward")
    if w.shape != (n, 3):
        raise SettingsError(
            f"must be an ({n}, 3) array of unit directions, one per point, got shape {w.shape}",
            "toward",
        )
    norm = np.linalg.norm(w, axis=1)
    bad = np.flatnonzero(~np.isfinite(norm) | (np.abs(norm - 1.0) > UNIT_TOLERANCE))
    if bad.size:
        raise SettingsError(
            f"toward[{bad[0]}] = {w[bad[0]].tolist()} is not a unit direction", "toward"
        )
    return w / norm[:, None]


def toward_directions(phase, omega_o, u, sampling: str = "phase"):
    """The directions ω of a ``toward`` probe and their weights: S(x, ω_o) = E[w L(x, ω)].

    Parameters
    ----------
    phase : scenes.phase.PhaseFunction
        The scene's phase function p(cos θ) in 1/sr, cos θ = ω·ω_o (1: forward).
    omega_o : numpy.ndarray
        (m, 3) unit directions toward the eye (propagation of the scattered light).
    u : numpy.ndarray
        (m, 2) uniform numbers in [0, 1).
    sampling : {"phase", "uniform"}
        ``"phase"``: cos θ from ``phase.sample_cosine`` (weight p/pdf, 1 for HG), the azimuth
        about ω_o uniform; ``"uniform"``: ω uniform on the sphere, weight 4π p(ω·ω_o).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ω (m, 3), the propagation direction of the arriving light (the probe's path leaves
        toward −ω), and the dimensionless weight w (m,).
    """
    if sampling == "uniform":
        mu = 2.0 * u[:, 0] - 1.0
        weight = FOUR_PI * np.asarray(phase(mu), dtype=np.float64)
    else:
        mu, weight = phase.sample_cosine(u[:, 0])
    sin_theta = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
    azimuth = 2.0 * math.pi * u[:, 1]
    t, b = light_frame(omega_o)  # the orthonormal frame about ω_o (Duff et al. 2017)
    across = np.cos(azimuth)[:, None] * t + np.sin(azimuth)[:, None] * b
    return mu[:, None] * omega_o + sin_theta[:, None] * across, weight


def _inside(points: np.ndarray, extent) -> np.ndarray:
    """Which points lie inside the box [−extent/2, extent/2]; refuses points on its boundary."""
    half = 0.5 * np.asarray(extent, dtype=np.float64)
    gap = np.abs(points) - half  # < 0 inside along an axis
    tol = BOUNDARY_TOLERANCE * float(half.max() * 2)
    on_face = (np.abs(gap) <= tol) & np.all(gap <= tol, axis=1)[:, None]
    bad = np.flatnonzero(on_face.any(axis=1))
    if bad.size:
        raise SettingsError(
            f"points[{bad[0]}] = {points[bad[0]].tolist()} lies on the volume box's boundary "
            f"(within {tol:.2g}); move it inside or outside",
            "points",
        )
    return np.all(gap < 0, axis=1)


def _check_ints(spp, seed, max_depth, batch_rays) -> None:
    """SettingsError naming the first of the integer arguments out of its range."""
    for name, value, ok, want in (
        ("spp", spp, lambda v: v >= 2, ">= 2"),
        ("seed", seed, lambda v: 0 <= v < 2**63, ">= 0"),
        ("max_depth", max_depth, lambda v: v == -1 or v >= 1, "-1 (all orders) or >= 1"),
        ("batch_rays", batch_rays, lambda v: v >= 1, ">= 1"),
    ):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or not ok(value):
            raise SettingsError(f"must be an integer {want}, got {value!r}", name)


def _load(scene, max_depth, rr_depth, integrator_options, variant):
    """The probes' pass (``vl_volpath`` hiding emitters seen from the origin), its variant,
    filled-in options and rr_depth."""
    for name in integrator_options or {}:
        if name not in PROBE_OPTIONS:
            raise SettingsError(
                f"a probe takes only {', '.join(PROBE_OPTIONS)}, got {name!r}", "integrator_options"
            )
    opts = settings_for(scene, None, None, None, rr_depth, None)
    variant_name, _ = variant_mod.choose_setting(variant)
    name, options, _ = resolve_integrator(scene, "auto", integrator_options, variant_name)
    if name != "vl_volpath":
        raise SettingsError(
            f"probes need vl_volpath, which needs a JIT variant (not {variant_name})", "variant"
        )
    loaded = Pass(
        scene, scene.optical(), max_depth, False, 1, opts["rr_depth"], name, options, True
    )
    return loaded, variant_name, options, opts["rr_depth"]


def _batch_seed(seed: int, batch: int, stream: str = "vl-probe") -> int:
    """The 32-bit seed of one batch: independent streams per (stream, seed, batch)."""
    digest = hashlib.blake2b(f"{stream}:{seed}:{batch}".encode(), digest_size=4).digest()
    return int.from_bytes(digest, "little")


def _rays(loaded: Pass, points, inside, point: np.ndarray, seed: int):
    """The Mitsuba scene, a sampler seeded by ``seed`` (32 bits) for len(point) lanes, and the
    lanes' origins and starting media (the volume's medium where the point is inside)."""
    import drjit as dr
    import mitsuba as mi

    scene = loaded.mi_scene
    media = [s.interior_medium() for s in scene.shapes() if s.interior_medium() is not None]
    sampler = scene.sensors()[0].sampler().clone()
    sampler.seed(dr.opaque(mi.UInt32, seed), len(point))
    o = points[point].astype(np.float32)
    origins = mi.Point3f(*(mi.Float(o[:, k]) for k in range(3)))
    medium = dr.select(
        mi.Bool(inside[point]), mi.MediumPtr(media[0]), dr.zeros(mi.MediumPtr, len(point))
    )
    return scene, sampler, origins, medium


def _sums(point: np.ndarray, samples: np.ndarray):
    """Per point of a batch (``point``: each ray's, ascending): the first point, the sums of
    the samples' columns and of their squares."""
    first, width = int(point[0]), samples.shape[1]
    local, count = point - first, int(point[-1]) - first + 1
    sums = np.stack([np.bincount(local, samples[:, j], count) for j in range(width)], 1)
    squares = np.stack([np.bincount(local, samples[:, j] ** 2, count) for j in range(width)], 1)
    return first, sums, squares


def _trace(loaded: Pass, points, inside, spp: int, seed: int, lo: int, hi: int):
    """Rays lo … hi − 1 (ray i: point i // spp), ω uniform from the sampler seeded by
    ``seed``: per point of the batch, the sums of the 12 samples 4π (L, ω_x L, ω_y L, ω_z L)
    per channel, and of their squares."""
    import drjit as dr
    import mitsuba as mi

    point = np.arange(lo, hi, dtype=np.int64) // spp
    scene, sampler, origins, medium = _rays(loaded, points, inside, point, seed)
    omega = mi.warp.square_to_uniform_sphere(sampler.next_2d())
    L = scene.integrator().probe(scene, sampler, origins, omega, medium)
    dr.eval(L, omega)
    rgb = np.array(L, dtype=np.float64).T * FOUR_PI  # (m, 3)
    w = np.array(omega, dtype=np.float64).T  # (m, 3)
    return _sums(point, np.concatenate([rgb, (rgb[:, :, None] * w[:, None, :]).reshape(-1, 9)], 1))


def _trace_toward(loaded: Pass, points, inside, spp: int, seed: int, lo: int, hi: int, how):
    """Rays lo … hi − 1 of the ``toward`` estimator (``how``: (phase, ω_o (n, 3), sampling)),
    ω from :func:`toward_directions` fed by numpy's PCG64 seeded by ``seed``: per point of
    the batch, the sums of the 3 samples w L per channel, and of their squares."""
    import drjit as dr
    import mitsuba as mi

    phase, toward, sampling = how
    point = np.arange(lo, hi, dtype=np.int64) // spp
    u = np.random.default_rng(seed).random((hi - lo, 2))
    omega, weight = toward_directions(phase, toward[point], u, sampling)
    scene, sampler, origins, medium = _rays(loaded, points, inside, point, seed)
    w32 = omega.astype(np.float32)
    directions = mi.Vector3f(*(mi.Float(w32[:, k]) for k in range(3)))
    L = scene.integrator().probe(scene, sampler, origins, directions, medium)
    dr.eval(L)
    return _sums(point, np.array(L, dtype=np.float64).T * weight[:, None])


def _estimate(trace, width: int, n: int, spp: int, seed: int, batch_rays: int, stream: str):
    """Mean and standard error std(ddof=1)/√spp per point, (n, width), of ``trace``'s samples
    over every batch (seeded per (stream, seed, batch))."""
    sums, squares = np.zeros((n, width)), np.zeros((n, width))
    for b, lo in enumerate(range(0, n * spp, batch_rays)):
        hi = min(lo + batch_rays, n * spp)
        first, s, q = trace(spp, _batch_seed(seed, b, stream), lo, hi)
        sums[first : first + len(s)] += s
        squares[first : first + len(q)] += q
    mean = sums / spp
    return mean, np.sqrt(np.maximum(squares - spp * mean**2, 0.0) / (spp - 1) / spp)


def probe(
    scene,
    points,
    spp: int = 1024,
    seed: int = 0,
    *,
    max_depth: int = -1,
    rr_depth: int | None = None,
    integrator_options: dict | None = None,
    variant: str | None = None,
    batch_rays: int = MAX_BATCH,
    toward=None,
    toward_sampling: str = "phase",
) -> ProbeResult:
    """Fluence φ and first moment E of the already-scattered radiance at world points, and
    optionally the exact in-scattering S toward given directions.

    At each point x, ``spp`` directions −ω uniform on the sphere (pdf 1/4π) start paths
    traced by ``vl_volpath``'s estimator (free flights, next-event estimation at every real
    scattering vertex, phase sampling, Russian roulette past ``rr_depth``) with no
    contribution from an emitter seen directly from x: with a directional or point light the
    unscattered beam (a delta) never enters; with an ``environment`` light the directly seen
    sky is excluded too. φ(x) = ∫ L dω = mean(4π L), E(x) = ∫ ω L dω = mean(4π ω L), per RGB
    channel, ω the direction of propagation (for light from a directional source after one
    forward scatter, E·l > 0). The radiance that x then scatters toward ω_o (orders ≥ 2 of an
    image) is σs S with S(x, ω_o) = ∫ p(ω·ω_o) L dω ≈ (φ + 3 g E·ω_o)/(4π) to first order
    (P1; exact for g = 0): :meth:`ProbeResult.in_scattered`.

    With ``toward`` (ω_o per point), S itself is estimated too, by ``spp`` further paths per
    point started the same way in directions −ω, ω drawn about ω_o from the scene's phase
    function (cos θ = ω·ω_o, 1 forward: :func:`toward_directions`) with weight w = p/pdf,
    S = mean(w L), in W m⁻² sr⁻¹; those paths use their own random streams, so φ and E are
    bit-identical with and without ``toward``.

    Parameters
    ----------
    scene : str, dict or scenes.Scene
        Anything :func:`scenes.load` takes (its camera is not used).
    points : array_like
        (n, 3) world points. Inside the volume's box the rays start in its medium; outside
        they start in vacuum and enter the box where they meet it. Points on the box's
        boundary (within :data:`BOUNDARY_TOLERANCE` of its largest side) are refused.
    spp : int
        Directions per point (≥ 2).
    seed : int
        The same points, spp, seed and ``batch_rays`` give bit-identical results.
    max_depth : int
        Counted as ``vl_volpath`` counts a camera ray's (the origin x is no scattering
        vertex): 2 keeps light scattered exactly once before reaching x, n + 1 at most n
        times, −1 (default) every order; 1 gives zero.
    rr_depth : int, optional
        Depth at which Russian roulette starts (default: the scene's ``[reference]`` table,
        else 64, as the reference's renders).
    integrator_options : dict, optional
        ``majorant_brick`` / ``majorant_transmittance`` (default: the reference's 8³ brick
        majorants, :func:`reference.integrators.resolve`).
    variant : str, optional
        A JIT Mitsuba variant (default: :func:`reference.variant.choose`'s choice).
    batch_rays : int
        Rays per launch (default 2²⁰; a point's directions may span launches).
    toward : array_like, optional
        (n, 3) unit directions ω_o, one per point: the direction the scattered light leaves
        toward the eye (its propagation), for :attr:`ProbeResult.inscattered`.
    toward_sampling : {"phase", "uniform"}
        How S's directions are drawn (:data:`TOWARD_SAMPLING`): from the phase function
        (default), or uniformly on the sphere with weight 4π p(ω·ω_o) — a second, noisier
        estimator of the same S, for checks.

    Returns
    -------
    ProbeResult
        φ (n, 3) and E (n, 3, 3) ``[point, channel, xyz]`` in W m⁻², with standard errors
        std(ddof=1)/√spp over the point's independent directions (the reference's per-seed
        standard error with one direction per seed), S (n, 3) and its standard error with
        ``toward`` (else None), and what ran.

    Raises
    ------
    scenes.SettingsError
        (a ValueError) naming the argument: ``points`` not (n, 3) finite or on the box's
        boundary, ``spp`` < 2, a bad ``max_depth``, a switch a probe does not take, a
        scalar variant, ``toward`` not (n, 3) unit directions, or an unknown
        ``toward_sampling``.
    """
    p = _check_points(points)
    _check_ints(spp, seed, max_depth, batch_rays)
    toward = _check_toward(toward, p.shape[0])
    if toward_sampling not in TOWARD_SAMPLING:
        raise SettingsError(
            f"must be one of {', '.join(TOWARD_SAMPLING)}, got {toward_sampling!r}",
            "toward_sampling",
        )
    start = time.perf_counter()
    scene = scenes.load(scene)
    inside = _inside(p, scene.volume.extent)
    loaded, variant_name, options, rr = _load(
        scene, max_depth, rr_depth, integrator_options, variant
    )
    n = p.shape[0]
    mean, se = _estimate(
        lambda *a: _trace(loaded, p, inside, *a), 12, n, spp, seed, batch_rays, "vl-probe"
    )
    s_mean = s_se = None
    if toward is not None:
        how = (scene.medium.phase, toward, toward_sampling)
        s_mean, s_se = _estimate(
            lambda *a: _trace_toward(loaded, p, inside, *a, how),
            *(3, n, spp, seed, batch_rays, "vl-probe-toward"),
        )
    wall = time.perf_counter() - start
    return ProbeResult(
        p,
        inside,
        mean[:, :3],
        mean[:, 3:].reshape(n, 3, 3),
        se[:, :3],
        se[:, 3:].reshape(n, 3, 3),
        spp,
        seed,
        max_depth,
        rr,
        options,
        variant_name,
        wall,
        n * spp * (1 if toward is None else 2) / wall,
        s_mean,
        s_se,
    )
