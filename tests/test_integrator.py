"""``vl_volpath`` (reference/integrators/vl_volpath.py): the project's path tracer on Dr.Jit.

Agreement tests are per-pixel Z-tests between two renders made with independent seeds,
z = (a − b) / √(se_a² + se_b²), each se = std(ddof=1)/√K over K seeds. With estimated
standard errors z is not normal; it is bounded in law by a Student t with K − 1 degrees of
freedom (Welch's dof lies between K − 1 and 2K − 2), so the multiple-comparison threshold is
Bonferroni on t_{K−1}: the largest |z| over the N (pixel, channel) values must stay below
t_{K−1}.ppf(1 − α / 2N) with a family-wise false-alarm rate α = 1e-3 (≈ 6.3 for K = 32 and
N = 1728). A small global bias hides from that bound, so the mean z of each channel must also
stay within 5/√N (its standard deviation under the null is ≈ 1/√N). Pixels where neither
render saw any spread (rays that miss the medium) carry no noise estimate; there the two
must agree to float precision.
"""

import math
import platform

import numpy as np
import pytest
from closed_forms import hg, homogeneous
from scipy import stats
from test_reference import assert_within_noise

import reference
import scenes
from reference import integrators as vl

ALPHA = 1e-3  # family-wise false-alarm rate of each Z-test
K = 32  # seeds per render (independent estimates per pixel)
SMALL = {"camera.resolution": [24, 24], "volume.resolution": 32}


def z_test(a, b, what="", same_estimator=True):
    """Assert that images ``a`` and ``b`` (independent seeds) agree within their noise.

    ``same_estimator``: a and b come from estimators with the same distribution (exchangeable),
    so z is symmetric and its mean must be ≈ 0. Two different unbiased estimators (e.g. one with
    heavier, rarer weights) make z skewed: a rare large sample raises both a − b and se_a, so
    the mean z drifts below 0 without any bias. For those, the global check is on the means
    instead: |mean(a) − mean(b)| < 5 standard errors of that difference.
    """
    pa, pb = a.pixels.astype(float), b.pixels.astype(float)
    se2 = a.stderr.astype(float) ** 2 + b.stderr.astype(float) ** 2
    silent = se2 == 0
    assert np.allclose(pa[silent], pb[silent], rtol=1e-5, atol=1e-7), (
        f"{what}: noiseless pixels differ"
    )
    z = (pa - pb)[~silent] / np.sqrt(se2[~silent])
    n = z.size
    assert n > 100, f"{what}: only {n} noisy pixels"
    k = min(len(a.meta["seeds"]), len(b.meta["seeds"]))
    bound = stats.t.ppf(1 - ALPHA / (2 * n), k - 1)
    assert np.abs(z).max() < bound, (
        f"{what}: max |z| = {np.abs(z).max():.2f} >= {bound:.2f} (N = {n})"
    )
    for c in range(pa.shape[-1]):
        noisy = se2[..., c] > 0
        d = (pa - pb)[..., c][noisy]
        if same_estimator:
            zc = d / np.sqrt(se2[..., c][noisy])
            assert abs(zc.mean()) < 5 / math.sqrt(zc.size), (
                f"{what}: channel {c} mean z = {zc.mean():+.3f} "
                f"(bound {5 / math.sqrt(zc.size):.3f})"
            )
        se_mean = math.sqrt(se2[..., c][noisy].sum()) / d.size
        assert abs(d.mean()) < 5 * se_mean, (
            f"{what}: channel {c} mean difference {d.mean():+.3g} = {d.mean() / se_mean:+.1f} se"
        )
    return z


def signal_to_noise(image):
    """Mean pixel value over the standard error of that mean: a test with power needs it ≫ 1."""
    return float(
        image.pixels.mean()
        / math.sqrt(np.mean(image.stderr.astype(float) ** 2) / image.stderr.size)
    )


@pytest.mark.parametrize("name", ["sphere-forward-hg", "point-light-outside", "cloud-procedural"])
def test_vl_volpath_agrees_with_volpath(name):
    """HG g = 0.9 back-lit; a point light; a heterogeneous cloud: single and multiple."""
    scene = scenes.load(name).with_(SMALL)
    kw = dict(spp=K * 8, seeds=K, cache=False)
    mine = reference.render_modes(
        scene, ["single", "multiple"], integrator="vl_volpath", seed=1, **kw
    )
    theirs = reference.render_modes(
        scene, ["single", "multiple"], integrator="volpath", seed=0, **kw
    )
    for mode in ("single", "multiple"):
        assert signal_to_noise(theirs[mode]) > 50
        z_test(mine[mode], theirs[mode], f"{name} {mode}")


@pytest.mark.skipif(
    not (platform.system() == "Linux" and platform.machine() == "x86_64"),
    reason="relies on the evaluation order of C++ arguments in the Linux x86-64 wheel",
)
def test_vl_volpath_replays_volpath_sample_for_sample():
    """vl_volpath draws the sampler's numbers in volpath's order (3.9.1, whose compiled
    ``phase->sample(ctx, mei, next_1d(), next_2d())`` evaluates the 2D sample first), so with
    the same seed it traces the same paths: equal up to float rounding (≤ 1e-7 relative seen),
    not merely within noise."""
    for name in ("sphere-forward-hg", "point-light-outside", "cloud-procedural"):
        scene = scenes.load(name).with_(SMALL)
        kw = dict(spp=16, seeds=2, cache=False)
        mine = reference.render_modes(scene, ["single", "multiple"], integrator="vl_volpath", **kw)
        theirs = reference.render_modes(scene, ["single", "multiple"], integrator="volpath", **kw)
        for mode in ("single", "multiple"):
            a, b = mine[mode].pixels, theirs[mode].pixels
            assert np.allclose(a, b, rtol=1e-5, atol=1e-6 * b.max()), (
                f"{name} {mode}: max difference {np.abs(a - b).max():.3g}"
            )
    # max_depth 3 and 4 (orders 2, 3) and Russian roulette from depth 2 (volpath: depth > rr_depth)
    scene = scenes.load("point-light-outside").with_(SMALL)
    for mode, rr in ((2, 64), (3, 2), ("multiple", 1)):
        a, b = (
            reference.render(
                scene, mode, spp=16, seeds=2, cache=False, rr_depth=rr, integrator=i
            ).pixels
            for i in ("vl_volpath", "volpath")
        )
        assert np.allclose(a, b, rtol=1e-5, atol=1e-6 * b.max()), f"mode {mode}, rr_depth {rr}"
    # a constant sky: emitter hits after phase sampling, MIS against NEE
    sky = homogeneous(
        "procedural:sphere",
        density=3.0,
        albedo=0.8,
        resolution=16,
        phase={"type": "hg", "g": 0.5},
        light={"type": "environment", "radiance": 0.7},
    ).with_({"camera.resolution": [16, 16]})
    a, b = (
        reference.render(sky, "multiple", spp=16, seeds=2, cache=False, integrator=i).pixels
        for i in ("vl_volpath", "volpath")
    )
    assert np.allclose(a, b, rtol=1e-5, atol=1e-6 * b.max()), "constant sky"


def test_vl_volpath_transmittance_is_beer_lambert():
    scene = homogeneous(density=0.5)
    image = reference.render(
        scene, "transmittance", spp=2048, seeds=8, cache=False, integrator="vl_volpath"
    )
    exact = np.ones((40, 40))
    exact[4:36, 4:36] = math.exp(-0.5 * 2.0)
    assert_within_noise(image, exact)
    assert image.pixels[4:36, 4:36, 0].mean() == pytest.approx(math.exp(-1.0), rel=0.005)
    assert np.all(image.pixels[:4] == 1.0)


def test_vl_volpath_white_furnace_returns_the_environment():
    radiance = 0.7
    scene = homogeneous(
        "procedural:sphere",
        density=3.0,
        albedo=1.0,
        resolution=16,
        phase={"type": "hg", "g": 0.7},
        light={"type": "environment", "radiance": radiance},
        camera={
            "type": "perspective",
            "origin": [0, 0, 3],
            "target": [0, 0, 0],
            "fov": 45.0,
            "resolution": [24, 24],
        },
    )
    image = reference.render(
        scene, "multiple", spp=256, seeds=8, cache=False, integrator="vl_volpath"
    )
    assert_within_noise(image, np.full((24, 24), radiance))
    mean_se = math.sqrt(np.mean(image.stderr[..., 0] ** 2) / image.stderr[..., 0].size)
    assert float(image.pixels.mean()) == pytest.approx(radiance, abs=4 * mean_se)


def test_eye_isotropic_changes_nothing_when_the_phase_is_isotropic():
    scene = homogeneous(
        "procedural:sphere",
        density=3.0,
        albedo=0.9,
        resolution=16,
        camera={
            "type": "orthographic",
            "origin": [0, 0, 4],
            "target": [0, 0, 0],
            "height": 2.2,
            "resolution": [24, 24],
        },
        light={"type": "directional", "direction": [0.3, -1, 0.2], "irradiance": 3.0},
    )
    kw = dict(spp=K * 8, seeds=K, cache=False, integrator="vl_volpath")
    exact = reference.render_modes(scene, ["multiple", "higher"], seed=0, **kw)
    iso = reference.render_modes(
        scene,
        ["multiple", "higher"],
        seed=1,
        integrator_options={"eye_indirect_phase": "isotropic"},
        **kw,
    )
    assert signal_to_noise(exact["higher"]) > 50
    for mode in ("multiple", "higher"):
        z_test(iso[mode], exact[mode], f"isotropic phase, {mode}")


def test_eye_isotropic_leaves_single_scattering_bit_identical():
    """With a delta light, single scattering (max_depth 2) is NEE at the eye vertex only, which
    keeps p(θ) and is drawn before the continuation; the sampler draws the same numbers in both
    settings, so the same seed gives the same bits. Orders >= 2 do change."""
    scene = scenes.load("sphere-forward-hg").with_(SMALL)
    kw = dict(spp=32, seeds=2, cache=False, integrator="vl_volpath")
    exact = reference.render_modes(scene, ["single", "multiple"], **kw)
    iso = reference.render_modes(
        scene, ["single", "multiple"], integrator_options={"eye_indirect_phase": "isotropic"}, **kw
    )
    assert iso["single"].pixels.tobytes() == exact["single"].pixels.tobytes()
    assert not np.allclose(iso["multiple"].pixels, exact["multiple"].pixels, rtol=0.05)


def test_eye_isotropic_darkens_the_higher_orders_of_a_back_lit_forward_scatterer():
    """HG g = 0.9, light 25° off the view axis from behind: the indirect light is forward-peaked
    along the light and reaches the eye through p(θ) ≫ 1/4π; with the isotropic eye phase the
    orders >= 2 lose most of it."""
    scene = scenes.load("sphere-forward-hg").with_(SMALL)
    kw = dict(spp=K * 4, seeds=K, cache=False, integrator="vl_volpath")
    exact = reference.render(scene, "higher", seed=0, **kw)
    iso = reference.render(
        scene, "higher", seed=1, integrator_options={"eye_indirect_phase": "isotropic"}, **kw
    )
    m_exact, m_iso = exact.pixels.mean(), iso.pixels.mean()
    se = math.sqrt(
        (np.mean(exact.stderr.astype(float) ** 2) + np.mean(iso.stderr.astype(float) ** 2))
        / exact.stderr.size
    )
    assert m_exact - m_iso > 20 * se
    assert m_iso < 0.5 * m_exact, f"isotropic {m_iso:.4f} vs exact {m_exact:.4f}"
    assert m_iso > 0


def _exit_distance(p, d):
    """Distance from points p inside the cube [−1, 1]³ along unit directions d to its boundary."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (1 - p) / d, np.where(d < 0, (-1 - p) / d, np.inf))
    return t.min(axis=-1)


def _sample_hg(g, axis, u):
    """Unit directions w whose cosine to ``axis`` is HG(g)-distributed (pdf = hg(g, w·axis))."""
    if abs(g) < 1e-4:
        c = 1 - 2 * u[:, 0]
    else:
        c = (1 + g * g - ((1 - g * g) / (1 - g + 2 * g * u[:, 0])) ** 2) / (2 * g)
    sn, phi = np.sqrt(np.maximum(0.0, 1 - c * c)), 2 * math.pi * u[:, 1]
    helper = np.where(np.abs(axis[:, :1]) > 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    b1 = np.cross(axis, helper)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(axis, b1)
    return c[:, None] * axis + (sn * np.cos(phi))[:, None] * b1 + (sn * np.sin(phi))[:, None] * b2


def order_image_mean(
    order,
    sigma_t,
    albedo,
    g,
    light_dir,
    irradiance,
    height,
    eye_phase,
    deeper_phase="exact",
    n=1_000_000,
    seed=0,
):
    """An independent oracle (numpy Monte Carlo, no Mitsuba): the image mean of scattering
    order ``order`` (≥ 1) of a homogeneous cube [−1, 1]³ seen by an orthographic camera along
    −z (film height × height), lit by a directional light; the phase at the eye vertex is HG
    (``"exact"``) or 1/4π (``"isotropic"``), at deeper vertices ``deeper_phase``. Returns
    (mean, standard error).

    L_n = ∫ds σs e^{−σt s} ∏_{k<n} [∫dω_k p_k ∫dt_k σs e^{−σt t_k}] p(ω_last·l) E e^{−σt d_l}:
    the eye vertex uniform on the camera chord, each incoming propagation direction ω_k drawn
    from its own phase (uniform for 1/4π) so that p_k/pdf = 1, each next vertex uniform on the
    chord back to the boundary, d_l the distance from the last vertex back toward the light."""
    rng = np.random.default_rng(seed)
    light = np.asarray(light_dir, float) / np.linalg.norm(light_dir)
    xy = (rng.random((n, 2)) - 0.5) * height
    inside = np.all(np.abs(xy) < 1, axis=1)
    sigma_s = albedo * sigma_t
    s = 2 * rng.random(n)
    x = np.column_stack([xy, 1 - s])
    w_out = np.tile([0.0, 0.0, 1.0], (n, 1))  # propagation toward the eye (or next vertex)
    value = 2 * sigma_s * np.exp(-sigma_t * s)
    for k in range(order - 1):
        isotropic = (eye_phase if k == 0 else deeper_phase) == "isotropic"
        w = _sample_hg(0.0 if isotropic else g, w_out, rng.random((n, 2)))
        t_exit = _exit_distance(np.clip(x, -1, 1), -w)
        t = t_exit * rng.random(n)
        value = value * t_exit * sigma_s * np.exp(-sigma_t * t)
        x, w_out = x - w * t[:, None], w
    d_l = _exit_distance(np.clip(x, -1, 1), -light)
    value = value * hg(g, w_out @ light) * irradiance * np.exp(-sigma_t * d_l)
    value = np.where(inside, value, 0.0)
    return value.mean(), value.std() / math.sqrt(n)


def test_orders_2_and_3_with_the_isotropic_eye_phase_match_an_independent_oracle():
    """A back-lit HG g = 0.8 cube (σt = 2): orders 2 and 3 (max_depth n+1 − max_depth n), exact
    and with the isotropic eye phase, against the numpy oracle above (4.5 combined standard
    errors). Order 3 also shows that the vertex behind the eye keeps the true phase: the oracle
    with 1/4π at every vertex lies outside that tolerance."""
    sigma_t, albedo, g, light, E = 2.0, 0.9, 0.8, [0.3, 0.0, 1.0], 2.0
    scene = homogeneous(
        density=sigma_t,
        albedo=albedo,
        phase={"type": "hg", "g": g},
        light={"type": "directional", "direction": light, "irradiance": E},
    ).with_({"camera.resolution": [16, 16]})
    means = {}
    for order, eye_phase, spp in ((2, "exact", 512), (2, "isotropic", 512), (3, "isotropic", 1024)):
        image = reference.render(
            scene,
            order,
            spp=spp,
            seeds=16,
            cache=False,
            integrator="vl_volpath",
            integrator_options={"eye_indirect_phase": eye_phase},
        )
        x = image.pixels[..., 0].astype(float)
        se = math.sqrt(np.sum(image.stderr[..., 0].astype(float) ** 2)) / x.size
        oracle, oracle_se = order_image_mean(order, sigma_t, albedo, g, light, E, 2.5, eye_phase)
        tol = 4.5 * math.hypot(se, oracle_se)
        assert abs(x.mean() - oracle) < tol, (
            f"order {order} {eye_phase}: {x.mean():.5f} ± {se:.5f} "
            f"vs oracle {oracle:.5f} ± {oracle_se:.5f}"
        )
        means[order, eye_phase] = x.mean()
    everywhere, _ = order_image_mean(
        3, sigma_t, albedo, g, light, E, 2.5, "isotropic", "isotropic", seed=1
    )
    assert abs(means[3, "isotropic"] - everywhere) > tol
    assert means[2, "isotropic"] < 0.25 * means[2, "exact"]


def test_eye_isotropic_estimators_agree():
    """Uniform continuation (weight 1) and phase-sampled continuation (weight (1/4π)/p) estimate
    the same isotropic-eye transport; g = 0.6 keeps the phase-sampled weights bounded (≤ 6.4).
    A constant sky exercises the depth-1 emitter hit (p/(1/4π), MIS with the pdf used)."""
    base = dict(
        density=2.0,
        albedo=0.9,
        resolution=16,
        phase={"type": "hg", "g": 0.6},
        camera={
            "type": "orthographic",
            "origin": [0, 0, 4],
            "target": [0, 0, 0],
            "height": 2.2,
            "resolution": [24, 24],
        },
    )
    kw = dict(spp=K * 8, seeds=K, cache=False, integrator="vl_volpath")
    for light in (
        {"type": "directional", "direction": [0.2, 0.3, -1.0], "irradiance": 3.0},
        {"type": "environment", "radiance": 0.5},
    ):
        scene = homogeneous("procedural:sphere", light=light, **base)
        uni = reference.render(
            scene, "multiple", seed=0, integrator_options={"eye_indirect_phase": "isotropic"}, **kw
        )
        phs = reference.render(
            scene,
            "multiple",
            seed=1,
            integrator_options={
                "eye_indirect_phase": "isotropic",
                "eye_indirect_sampling": "phase",
            },
            **kw,
        )
        z_test(uni, phs, f"isotropic estimators, {light['type']}", same_estimator=False)


def test_integrator_choice_is_recorded_and_keys_the_cache():
    scene = homogeneous(albedo=0.7).with_({"camera.resolution": [8, 8]})
    a = reference.render(scene, "single", spp=4, seeds=2, integrator="volpath")
    b = reference.render(scene, "single", spp=4, seeds=2, integrator="vl_volpath")
    c = reference.render(
        scene,
        "single",
        spp=4,
        seeds=2,
        integrator="vl_volpath",
        integrator_options={"eye_indirect_phase": "isotropic"},
    )
    d = reference.render(
        scene,
        "single",
        spp=4,
        seeds=2,
        integrator="vl_volpath",
        integrator_options={"eye_indirect_phase": "exact"},
    )
    assert a.meta["integrator"] == "volpath" and a.meta["integrator_options"] == {}
    assert b.meta["integrator"] == "vl_volpath"
    assert b.meta["integrator_options"] == {
        "eye_indirect_phase": "exact",
        "eye_indirect_sampling": "uniform",
    }
    assert c.meta["integrator_options"]["eye_indirect_phase"] == "isotropic"
    assert len({a.meta["cache_key"], b.meta["cache_key"], c.meta["cache_key"]}) == 3
    assert (
        d.meta["cache"] == "hit" and d.meta["cache_key"] == b.meta["cache_key"]
    )  # defaults filled in
    with pytest.raises(scenes.SettingsError, match="^integrator: "):
        reference.render(scene, "single", integrator="pathtracer", cache=False)
    with pytest.raises(scenes.SettingsError, match="eye_indirect_phase"):
        reference.render(
            scene,
            "single",
            integrator="vl_volpath",
            cache=False,
            integrator_options={"eye_indirect_phase": "blurry"},
        )
    with pytest.raises(scenes.SettingsError, match="vl_volpath"):
        reference.render(
            scene,
            "single",
            cache=False,
            integrator="volpath",
            integrator_options={"eye_indirect_phase": "isotropic"},
        )


def test_the_default_integrator_is_vl_volpath_with_brick_majorants():
    """``auto`` (the default, or the scene's ``[reference] integrator``) resolves by variant;
    what ran is recorded and keys the cache exactly as the explicit request would."""
    scene = homogeneous(albedo=0.7).with_({"camera.resolution": [8, 8]})
    auto = reference.render(scene, "single", spp=4, seeds=2)
    brick = {"majorant_brick": vl.DEFAULT_MAJORANT_BRICK}
    explicit = reference.render(
        scene, "single", spp=4, seeds=2, integrator="vl_volpath", integrator_options=brick
    )
    assert auto.meta["integrator"] == "vl_volpath"
    assert auto.meta["integrator_options"]["majorant_brick"] == 8
    assert auto.meta["integrator_reason"].startswith(
        "auto: vl_volpath with 8³ brick majorants on llvm"
    )
    assert explicit.meta["cache"] == "hit" and explicit.meta["cache_key"] == auto.meta["cache_key"]
    pinned = reference.render(
        scene.with_({"reference.integrator": "volpath"}), "single", spp=4, seeds=2
    )
    assert (
        pinned.meta["integrator"] == "volpath" and pinned.meta["integrator_reason"] == "requested"
    )
    iso = reference.render(
        scene, "single", spp=4, seeds=2, integrator_options={"eye_indirect_phase": "isotropic"}
    )
    assert iso.meta["integrator_options"] == {
        **explicit.meta["integrator_options"],
        "eye_indirect_phase": "isotropic",
    }
    assert vl.resolve("auto", None, "scalar_rgb")[:2] == ("volpath", None)
    assert vl.resolve("auto", {"majorant_brick": 2}, "llvm_ad_rgb")[:2] == (
        "vl_volpath",
        {"majorant_brick": 2},
    )
    with pytest.raises(ValueError, match="JIT variant"):
        vl.resolve("auto", {"eye_indirect_phase": "isotropic"}, "scalar_rgb")
    with pytest.raises(scenes.SettingsError, match="reference.integrator"):
        scene.with_({"reference.integrator": "pathtracer"})
    assert vl.NAME == "vl_volpath"
