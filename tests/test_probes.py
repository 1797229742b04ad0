"""Probes (reference/probes.py): fluence φ and first moment E of the already-scattered
radiance at world points, against closed forms and against the reference's own images.

A probe's value at x is L(x, ω) integrated over the propagation directions ω of the light
that reaches x after scattering at least once. Oracles here integrate the same L without
Monte Carlo: single scattering in a homogeneous box by nested Gauss–Legendre quadrature
(over the sphere of ω, then along the ray back from x), the white furnace in closed form,
and the ``higher`` image as the eye-ray integral of σs φ / 4π (exact for an isotropic phase).
The exact in-scattering S(x, ω_o) = ∫ p(ω·ω_o) L dω (``toward``) is checked against the same
single-scattering quadrature, against φ/4π (isotropic), and against a second estimator of the
same integral (uniform directions weighted 4π p); its phase sampling against the phase
functions' own moments.
"""

import math

import numpy as np
import pytest
from closed_forms import centre_camera_rays, chord_to_boundary, homogeneous

import reference
import scenes
from reference.probes import toward_directions
from scenes.phase import HenyeyGreenstein, Isotropic, Rayleigh, Tabulated

HALF = np.array([1.0, 1.0, 1.0])  # the 2-unit box of closed_forms.homogeneous
INSIDE = [[0.0, 0.0, 0.0], [0.5, 0.6, -0.3], [-0.7, -0.8, 0.4], [0.9, 0.2, 0.85]]
OUTSIDE = [[0.0, 0.0, 1.5], [1.6, 1.2, 0.0]]


def sphere_grid(n_mu=96, n_az=192, pole=(0.0, 1.0, 0.0)):
    """Unit directions (N, 3) and quadrature weights (N,) over the sphere: Gauss–Legendre in
    cos θ about ``pole`` (a unit vector; default +y), the periodic trapezoid rule in azimuth."""
    mu, w_mu = np.polynomial.legendre.leggauss(n_mu)
    az = (np.arange(n_az) + 0.5) * 2 * math.pi / n_az
    M, A = np.meshgrid(mu, az, indexing="ij")
    s = np.sqrt(1 - M**2)
    local = np.stack([s * np.cos(A), M, s * np.sin(A)], -1).reshape(-1, 3)
    y = np.asarray(pole, float)
    x = np.cross(y, [0.0, 0.0, 1.0] if abs(y[2]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    omega = local @ np.stack([x, y, np.cross(x, y)])
    return omega, (w_mu[:, None] * np.full(n_az, 2 * math.pi / n_az)).reshape(-1)


def box_span(x, d, half):
    """(t0, t1): where the rays x + t d (t ≥ 0) are inside the box; t1 ≤ t0 where they miss."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (-half - x) / d, (half - x) / d
    lo = np.where(d != 0, np.minimum(a, b), -np.inf)
    hi = np.where(d != 0, np.maximum(a, b), np.where(np.abs(x) < half, np.inf, -np.inf))
    return np.maximum(lo.max(-1), 0.0), hi.min(-1)


def single_scattered_radiance(x, omega, sigma_t, phase, light, n_s=64):
    """L1(x, ω) per unit albedo, (N,) for the directions ``omega`` (N, 3) (propagation), of
    the light scattered exactly once in the homogeneous box [−1, 1]³:
    L1(x, ω) = ∫ σs p(l(y)·ω) E(y) T(y ← light) T(x ← y) ds over the ray back from x,
    y = x − s ω, by Gauss–Legendre in s on the part of the ray inside the box. ``light``:
    ("directional", propagation l, irradiance) or ("point", position, intensity)."""
    d = -omega  # the probe's ray direction
    t0, t1 = box_span(np.broadcast_to(x, d.shape), d, HALF)
    u, wu = np.polynomial.legendre.leggauss(n_s)
    length = np.maximum(t1 - t0, 0.0)
    s = t0[:, None] + 0.5 * (u + 1)[None, :] * length[:, None]  # (N, n_s)
    y = x + s[..., None] * d[:, None, :]
    kind, where, power = light
    if kind == "directional":
        l_dir = np.broadcast_to(np.asarray(where, float) / np.linalg.norm(where), y.shape)
        e_light = power
        to_light = chord_to_boundary(np.clip(y, -1, 1), -l_dir, HALF)
    else:
        r = y - np.asarray(where, float)
        dist = np.linalg.norm(r, axis=-1)
        l_dir = r / dist[..., None]
        e_light = power / dist**2
        to_light = np.minimum(chord_to_boundary(np.clip(y, -1, 1), -l_dir, HALF), dist)
    cos = np.einsum("nsk,nk->ns", l_dir, omega)
    f = phase(cos) * e_light * np.exp(-sigma_t * (to_light + s - t0[:, None]))
    return sigma_t * (f * wu).sum(-1) * 0.5 * length


def single_scattered_moments(x, sigma_t, albedo, phase, light):
    """φ1 and E1 (per RGB channel) at x: :func:`single_scattered_radiance` over the sphere."""
    omega, w = sphere_grid()
    L = single_scattered_radiance(x, omega, sigma_t, phase, light)
    phi = (w * L).sum()
    E = (w[:, None] * omega * L[:, None]).sum(0)
    a = np.asarray(albedo, float)
    return a * phi, a[:, None] * E[None, :]


def z_scores(result, phi, E):
    """(n, 4) z of channel 0's φ and E_xyz against the oracle values."""
    est = np.concatenate([result.phi[:, :1], result.E[:, 0]], 1)
    se = np.concatenate([result.phi_se[:, :1], result.E_se[:, 0]], 1)
    exact = np.concatenate([phi[:, :1], E[:, 0]], 1)
    return (est - exact) / se


CASES = {
    # HG g = 0.5 under an oblique directional light; RGB albedo
    "directional-hg": (
        {"type": "hg", "g": 0.5},
        {"type": "directional", "direction": [0.3, -1.0, 0.2], "irradiance": 3.0},
    ),
    # a tabulated phase lit by a point light above the box
    "point-tabulated": (
        {"type": "tabulated", "values": [0.5, 0.4, 0.6, 1.2, 3.0]},
        {"type": "point", "position": [0.2, 2.0, 0.5], "intensity": 6.0},
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_single_scattered_probes_match_quadrature(case):
    """max_depth 2 keeps exactly the light scattered once before it reaches x (the probe's
    origin is no scattering vertex: next-event estimation at the first vertex, depth 1, and
    nothing deeper). φ and E at inside and outside points against quadrature within 4.5
    standard errors; the standard errors are honest: the mean z² over all values (two seeds)
    lies in [0.3, 2] (≈ 1 ± 0.3 under the null), and the two seeds agree within their noise."""
    phase, light = CASES[case]
    sigma_t, albedo = 1.0, (0.9, 0.6, 0.3)
    scene = homogeneous(density=sigma_t, albedo=list(albedo), phase=phase, light=light)
    points = np.array(INSIDE + OUTSIDE)
    spec = scene.light
    if spec.type == "directional":
        oracle_light = ("directional", spec.direction, spec.irradiance[0])
    else:
        oracle_light = ("point", spec.position, spec.intensity[0])
    exact = [
        single_scattered_moments(x, sigma_t, albedo, scene.medium.phase, oracle_light)
        for x in points
    ]
    phi = np.array([e[0] for e in exact])
    E = np.array([e[1] for e in exact])
    runs = [reference.probe(scene, points, spp=8192, seed=s, max_depth=2) for s in (1, 2)]
    z = np.array([z_scores(r, phi, E) for r in runs])
    assert np.abs(z).max() < 4.5, f"{case}: z =\n{np.round(z, 2)}"
    assert 0.3 < np.mean(z**2) < 2.0, f"{case}: mean z² = {np.mean(z**2):.2f}"
    between = (runs[0].phi - runs[1].phi) / np.hypot(runs[0].phi_se, runs[1].phi_se)
    assert np.abs(between).max() < 4.5
    assert np.all(runs[0].phi_se > 0) and np.all(runs[0].phi_se < 0.1 * runs[0].phi)
    assert np.allclose(runs[0].phi / runs[0].phi[:, :1], np.array(albedo) / albedo[0])
    assert list(runs[0].inside) == [True] * len(INSIDE) + [False] * len(OUTSIDE)
    if spec.type == "directional":  # after one forward scatter the light flows along l
        l_dir = np.asarray(spec.direction) / np.linalg.norm(spec.direction)
        assert np.all(runs[0].E[: len(INSIDE), 0] @ l_dir > 0)
    # nothing has scattered before the first vertex: max_depth 1 is zero
    assert not reference.probe(scene, points[:2], spp=64, max_depth=1).phi.any()


def test_probes_in_a_white_furnace_see_everything_but_the_unscattered_sky():
    """Albedo 1 under a uniform sky Le: the radiance is Le in every direction everywhere, and
    the part that never scattered is Le e^{−σt ℓ}, ℓ the chord through the box behind x. The
    probe (all orders, the directly seen sky excluded) must give φ = Le ∫ (1 − e^{−σt ℓ}) dω
    and E = −Le ∫ ω e^{−σt ℓ} dω (zero at the centre), here with HG g = 0.7."""
    le, sigma_t = 0.7, 2.0
    scene = homogeneous(
        density=sigma_t,
        albedo=1.0,
        phase={"type": "hg", "g": 0.7},
        light={"type": "environment", "radiance": le},
    )
    points = np.array([[0.0, 0.0, 0.0], [0.4, -0.5, 0.7], [0.0, 0.0, 1.5]])
    omega, w = sphere_grid()
    result = reference.probe(scene, points, spp=4096, seed=3)
    for i, x in enumerate(points):
        t0, t1 = box_span(np.broadcast_to(x, omega.shape), -omega, HALF)
        hit = t1 > t0
        scattered = np.where(hit, le * -np.expm1(-sigma_t * np.maximum(t1 - t0, 0)), 0.0)
        phi = (w * scattered).sum()
        E = (w[:, None] * omega * scattered[:, None]).sum(0)
        z_phi = (result.phi[i] - phi) / result.phi_se[i]
        z_E = (result.E[i] - E[None, :]) / result.E_se[i]
        assert np.abs(z_phi).max() < 4.5 and np.abs(z_E).max() < 4.5, (
            f"point {x}: φ {result.phi[i, 0]:.4f} ± {result.phi_se[i, 0]:.4f} vs {phi:.4f}; "
            f"z_E {np.round(z_E[0], 2)}"
        )


def test_higher_orders_of_an_image_are_the_eye_ray_integral_of_probes():
    """Isotropic phase: the radiance a point scatters toward the eye from light that has
    already scattered is exactly σs φ / 4π (ProbeResult.in_scattered with g = 0), so each
    pixel of the ``higher`` image (orders ≥ 2) is ∫ T_eye(s) σs φ(x(s)) / 4π ds along its eye
    rays: Gauss–Legendre in s, 2×2 sub-pixel rays for the box filter. z-test per pixel and
    channel against the render's and the probes' combined standard error, and of the sum
    over the pixels (its relative standard error ≈ 1 %: a 5 % disagreement fails)."""
    sigma_t, albedo = 1.5, (0.9, 0.75, 0.6)
    scene = homogeneous(
        density=sigma_t,
        albedo=list(albedo),
        light={"type": "directional", "direction": [0.3, -1.0, 0.2], "irradiance": 3.0},
    ).with_({"camera.resolution": [16, 16]})
    image = reference.render(scene, "higher", spp=8192, seeds=16, cache=False)
    pixels = [(3, 4), (4, 11), (8, 8), (11, 5), (12, 12), (7, 2)]
    o, d = centre_camera_rays(scene.camera, 2)  # (H, W, 4, 3); the box spans z ∈ [−1, 1]
    u, wu = np.polynomial.legendre.leggauss(16)
    s = 1.0 + u  # distance from the entry face z = 1, on [0, 2]
    rows = np.array([r for r, _ in pixels])
    cols = np.array([c for _, c in pixels])
    entry = o[rows, cols].copy()  # (P, 4, 3)
    entry[..., 2] = 1.0
    points = entry[:, :, None, :] + s[None, None, :, None] * d[rows, cols][:, :, None, :]
    result = reference.probe(scene, points.reshape(-1, 3), spp=1024, seed=5)
    sigma_s = sigma_t * np.array(albedo)
    weight = (wu * np.exp(-sigma_t * s)).reshape(1, 1, -1, 1) / 4  # GL on [0, 2]: dt = ds
    scattered = result.in_scattered(
        [0.0, 0.0, 1.0], 0.0, np.broadcast_to(sigma_s, (len(s) * 4 * len(pixels), 3))
    )
    shape = (len(pixels), 4, len(s), 3)
    predicted = (weight * scattered.reshape(shape)).sum((1, 2))
    predicted_se = np.sqrt(
        (weight**2 * (sigma_s / (4 * math.pi) * result.phi_se.reshape(shape)) ** 2).sum((1, 2))
    )
    rendered = image.pixels[rows, cols].astype(float)
    rendered_se = image.stderr[rows, cols].astype(float)
    z = (rendered - predicted) / np.hypot(rendered_se, predicted_se)
    assert np.abs(z).max() < 4.0, f"z =\n{np.round(z, 2)}"
    assert np.all(predicted_se < 0.05 * predicted) and np.all(rendered_se < 0.08 * rendered)
    total_z = (rendered - predicted).sum(0) / np.sqrt((rendered_se**2 + predicted_se**2).sum(0))
    assert np.abs(total_z).max() < 4.0, f"summed over pixels: z = {np.round(total_z, 2)}"


def test_probes_are_deterministic_per_seed_and_span_batches():
    scene = homogeneous(density=1.0, albedo=0.8, phase={"type": "hg", "g": 0.3})
    points = np.array(INSIDE)
    a = reference.probe(scene, points, spp=300, seed=7, batch_rays=1000)  # points span batches
    b = reference.probe(scene, points, spp=300, seed=7, batch_rays=1000)
    c = reference.probe(scene, points, spp=300, seed=8, batch_rays=1000)
    whole = reference.probe(scene, points, spp=300, seed=7)
    for x, y in ((a.phi, b.phi), (a.E, b.E), (a.phi_se, b.phi_se), (a.E_se, b.E_se)):
        assert x.tobytes() == y.tobytes()
    assert not np.array_equal(a.phi, c.phi) and not np.array_equal(a.phi, whole.phi)
    z = (a.phi - whole.phi) / np.hypot(a.phi_se, whole.phi_se)
    assert np.abs(z).max() < 4.5
    assert a.phi.shape == (4, 3) and a.E.shape == (4, 3, 3) and a.spp == 300 and a.seed == 7
    assert a.rays_per_s > 0 and a.max_depth == -1 and a.rr_depth == 64


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"points": [0.0, 0.0, 0.0]}, "points"),
        ({"points": np.zeros((4, 2))}, "points"),
        ({"points": np.zeros((0, 3))}, "points"),
        ({"points": [[0.0, float("nan"), 0.0]]}, "points"),
        ({"points": "centre"}, "points"),
        ({"points": [[1.0, 0.2, 0.3]]}, "points"),  # on the box's face x = 1
        ({"spp": 1}, "spp"),
        ({"max_depth": 0}, "max_depth"),
        ({"integrator_options": {"eye_indirect_phase": "isotropic"}}, "integrator_options"),
        ({"toward": [0.0, 0.0, 1.0]}, "toward"),  # one direction, not one per point
        ({"toward": np.zeros((2, 3))}, "toward"),
        ({"toward": [[0.0, 0.0, 2.0]]}, "toward"),  # not unit
        ({"toward": [[0.0, float("nan"), 1.0]]}, "toward"),
        ({"toward": [[0.0, 0.0, 1.0]], "toward_sampling": "cosine"}, "toward_sampling"),
    ],
)
def test_bad_probe_arguments_are_refused_naming_them(kwargs, name):
    scene = homogeneous()
    args = {"points": [[0.0, 0.0, 0.0]], **kwargs}
    with pytest.raises(ValueError, match=f"^{name}: "):
        reference.probe(scene, args.pop("points"), **args)
    assert issubclass(scenes.SettingsError, ValueError)


def rotated(v, axis, degrees):
    """``v`` turned by ``degrees`` about ``axis`` (Rodrigues)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    t = math.radians(degrees)
    return v * math.cos(t) + np.cross(k, v) * math.sin(t) + k * (k @ v) * (1 - math.cos(t))


LIGHT = np.array([0.3, -1.0, 0.2]) / np.linalg.norm([0.3, -1.0, 0.2])
#: ω_o per INSIDE point: along the light (forward), 20° and 45° off it, and across it.
TOWARD = np.array(
    [
        LIGHT,
        rotated(LIGHT, [1, 0, 0], 20),
        rotated(LIGHT, [0, 0, 1], 45),
        rotated(LIGHT, [1, 0, 1], 90),
    ]
)


def forward_box(g, albedo=0.8):
    return homogeneous(
        density=1.0,
        albedo=albedo,
        phase={"type": "hg", "g": g},
        light={"type": "directional", "direction": LIGHT.tolist(), "irradiance": 3.0},
    )


@pytest.mark.parametrize("phase", [Isotropic(), HenyeyGreenstein(0.9), HenyeyGreenstein(-0.6),
                                   Rayleigh(), Tabulated((0.5, 0.4, 0.6, 1.2, 3.0))],
                         ids=lambda p: p.type)  # fmt: skip
def test_phase_sampling_reproduces_the_phase_functions_moments(phase):
    # E[w f(μ)] = 2π ∫ f p dμ for f = 1, μ, μ², to 5 standard errors of
    # 400 000 draws; HG's closed-form draws carry weight 1 and follow its CDF
    # (1 − g²)/(2g) (1/(1 + g² − 2gμ)^½ − 1/(1 + g)) (Kolmogorov distance < 1.95/√n, p ≈ 0.001).
    n = 400_000
    u = np.random.default_rng(11).random(n)
    mu, w = phase.sample_cosine(u)
    assert np.all((-1 <= mu) & (mu <= 1)) and np.all(w >= 0)
    # composite Gauss–Legendre on the sampler's knots: exact for a piecewise-linear table
    knots, (t, wt) = phase.sampling_knots(), np.polynomial.legendre.leggauss(4)
    half = 0.5 * np.diff(knots)[:, None]
    x = ((knots[:-1, None] + knots[1:, None]) / 2 + half * t).ravel()
    wx = (half * wt).ravel()
    for k in range(3):
        exact = 2 * math.pi * np.sum(wx * x**k * phase(x))
        draws = w * mu**k
        assert abs(draws.mean() - exact) < 5 * draws.std() / math.sqrt(n) + 1e-9, k
    if isinstance(phase, HenyeyGreenstein):
        g = phase.g
        assert np.all(w == 1.0)
        cdf = (1 - g * g) / (2 * g) * (1 / np.sqrt(1 + g * g - 2 * g * np.sort(mu)) - 1 / (1 + g))
        assert np.abs(cdf - (np.arange(n) + 0.5) / n).max() < 1.95 / math.sqrt(n)
    # the directions about ω_o: unit, mean cosine g about the axis, no sideways drift
    axis = np.broadcast_to(TOWARD[2], (n, 3))
    omega, w2 = toward_directions(phase, axis, np.random.default_rng(12).random((n, 2)))
    np.testing.assert_allclose(np.linalg.norm(omega, axis=1), 1.0, atol=1e-12)
    side = omega - (omega @ TOWARD[2])[:, None] * TOWARD[2]
    assert abs((w2 * (omega @ TOWARD[2])).mean() - phase.mean_cosine()) < 5 / math.sqrt(n)
    assert np.abs((w2[:, None] * side).mean(0)).max() < 5 / math.sqrt(n)


def test_inscattering_toward_matches_single_scatter_quadrature_forward_hg():
    """max_depth 2 with HG g = 0.8: S(x, ω_o) = ϖ Σ w p(ω·ω_o) L1(ω) on a Gauss–Legendre grid
    about ω_o (192 × 256, so the lobe about ω_o is resolved), at the inside points with
    ω_o from along the light to across it. Each within 4.5 standard errors, the mean z² in
    [0.2, 2.5]; and far from P1 along the light (the lobes of p and L1 overlap there:
    S ≈ 8 × the P1 value), so a fallback to (φ + 3gE·ω_o)/4π fails. 32 768 directions: across
    the light the estimate is heavy-tailed (L1's lobe sits where p is small, rarely drawn),
    and at 8 192 its sample standard error still undercounts that tail (z ≈ −4)."""
    g, albedo = 0.8, 0.8
    scene = forward_box(g, albedo)
    light = ("directional", LIGHT, 3.0)
    exact = []
    for x, w_o in zip(np.array(INSIDE), TOWARD, strict=True):
        omega, w = sphere_grid(192, 256, pole=w_o)
        L = single_scattered_radiance(x, omega, 1.0, scene.medium.phase, light)
        exact.append(albedo * np.sum(w * scene.medium.phase(omega @ w_o) * L))
    r = reference.probe(scene, INSIDE, spp=32768, seed=4, max_depth=2, toward=TOWARD)
    z = (r.inscattered[:, 0] - exact) / r.inscattered_se[:, 0]
    assert np.abs(z).max() < 4.5 and 0.2 < np.mean(z**2) < 2.5, f"z = {np.round(z, 2)}"
    p1 = r.in_scattered(TOWARD, g)[:, 0]
    assert r.inscattered[0, 0] > 4 * p1[0] and exact[0] > 4 * p1[0]


def test_isotropic_inscattering_toward_is_the_fluence_over_four_pi():
    # all orders, isotropic: S = φ/4π in every direction; the two estimates use independent
    # paths, so their difference is within 4.5 combined standard errors.
    scene = homogeneous(density=1.5, albedo=(0.9, 0.7, 0.5), light={
        "type": "directional", "direction": LIGHT.tolist(), "irradiance": 3.0})  # fmt: skip
    points = np.array(INSIDE + OUTSIDE)
    toward = np.random.default_rng(5).normal(size=points.shape)
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    r = reference.probe(scene, points, spp=2048, seed=6, toward=toward)
    z = (r.inscattered - r.phi / (4 * math.pi)) / np.hypot(
        r.inscattered_se, r.phi_se / (4 * math.pi)
    )
    assert np.abs(z).max() < 4.5, f"z =\n{np.round(z, 2)}"
    assert np.all(r.inscattered_se < 0.1 * r.inscattered)


def test_forward_hg_inscattering_agrees_with_uniform_directions_and_not_with_p1():
    """All orders, HG g = 0.9, ω_o along the light and 20° and 45° off it: the phase-sampled
    S against the brute-force estimator of the same integral — uniform directions weighted
    4π p(ω·ω_o), ``toward_sampling="uniform"``, independent paths — within 4.5 combined
    standard errors; P1 is many standard errors away (along the light, S ≈ 12 × P1)."""
    scene = forward_box(0.9)
    points, toward = np.array(INSIDE[:3]), TOWARD[:3]
    phase = reference.probe(scene, points, spp=8192, seed=1, toward=toward)
    uniform = reference.probe(
        scene, points, spp=32768, seed=2, toward=toward, toward_sampling="uniform"
    )
    se = np.hypot(phase.inscattered_se, uniform.inscattered_se)
    z = (phase.inscattered - uniform.inscattered) / se
    assert np.abs(z).max() < 4.5, f"z =\n{np.round(z, 2)}"
    p1 = phase.in_scattered(toward, 0.9)
    off = (phase.inscattered - p1)[:2] / phase.inscattered_se[:2]
    assert np.all(off > 10), f"S − P1 in standard errors:\n{np.round(off, 1)}"


def test_toward_probes_are_deterministic_and_leave_phi_and_E_alone():
    scene = forward_box(0.6)
    points = np.array(INSIDE)
    a = reference.probe(scene, points, spp=300, seed=7, batch_rays=1000, toward=TOWARD)
    b = reference.probe(scene, points, spp=300, seed=7, batch_rays=1000, toward=TOWARD)
    plain = reference.probe(scene, points, spp=300, seed=7, batch_rays=1000)
    assert a.inscattered.tobytes() == b.inscattered.tobytes()
    assert a.inscattered_se.tobytes() == b.inscattered_se.tobytes()
    for k in ("phi", "E", "phi_se", "E_se"):
        assert getattr(a, k).tobytes() == getattr(plain, k).tobytes(), k
    assert plain.inscattered is None and plain.inscattered_se is None
    assert a.inscattered.shape == (4, 3) and np.all(a.inscattered_se > 0)
