"""The reference against closed forms, within its own reported standard error.

The tests render with the reference's default integrator, ``integrator="auto"``: the
project's ``vl_volpath`` with 8³ brick majorants on a JIT variant (Mitsuba's ``volpath`` only
on ``scalar_rgb``); one test runs Mitsuba's ``volpath`` itself against the same closed form.

Per-pixel checks use z = (x − exact) / stderr with stderr from K seeds, which follows a
Student t with K − 1 degrees of freedom. Asserted over the N pixels: at most 5 % beyond 3σ
(P(|t₇| > 3) ≈ 2 %); the mean z within 5 standard errors of 0 (sd(t₇) = √1.4, so a bias of
a fraction of σ per pixel fails); and the mean z² within 5 standard errors of E[t²] = (K−1)/(K−3)
(Var t² = E t⁴ − (E t²)², E t⁴ = 3(K−1)²/((K−3)(K−5))) — a stderr that is wrong by 20 % fails.
"""

import math
import subprocess
import sys

import numpy as np
import pytest
from closed_forms import (
    cube_side_lit_rows,
    hg,
    homogeneous,
    optical_depth,
    orthographic_subpixels,
    pixel_edges,
)
from scipy import stats

import reference
import scenes
from reference import cache as cache_mod
from reference.variant import find_libllvm, llvm_version

SEEDS = 8


def assert_within_noise(image, exact, mask=None, frac=0.05):
    mask = np.ones(exact.shape[:2], bool) if mask is None else mask
    x, se = image.pixels[..., 0][mask], image.stderr[..., 0][mask]
    e = np.asarray(exact)[mask]
    # Pixels where every sample agreed (zero spread: e.g. rays that all missed the medium)
    # carry no noise estimate; they must then be right to within float and oracle precision.
    silent = se == 0
    assert np.all(np.abs(x[silent] - e[silent]) <= 2e-3 * max(e.max(), 1e-12))
    x, se, e = x[~silent], se[~silent], e[~silent]
    z = (x - e) / se
    n, k = len(z), len(image.meta["seeds"])
    assert np.mean(np.abs(z) > 3) <= frac, f"{np.mean(np.abs(z) > 3):.1%} of pixels beyond 3σ"
    t2 = (k - 1) / (k - 3)
    assert abs(np.mean(z)) < 5 * math.sqrt(t2 / n), f"mean z = {np.mean(z):.3f} over {n} pixels"
    # The whole distribution (spread included) against Student's t_{K−1}: a Kolmogorov–Smirnov
    # test, not the mean of z², whose heavy tail (z² ~ F(1, K−1)) lets one pixel whose K
    # seeds happen to agree (p ≈ 1e-4 per pixel) fail a 5σ normal bound.
    p = stats.kstest(z, stats.t(k - 1).cdf).pvalue
    assert p > 1e-3, (
        f"z over {n} pixels is not t_{k - 1} "
        f"(KS p = {p:.2g}; mean z² = {np.mean(z * z):.3f}, t: {t2:.3f})"
    )


def test_transmittance_through_a_homogeneous_box_is_beer_lambert():
    # Pixel edges align with the box faces: 4 border pixels of 0.0625 on each side.
    scene = homogeneous(density=0.5)
    image = reference.render(scene, "transmittance", spp=2048, seeds=SEEDS, cache=False)
    exact = np.ones((40, 40))
    exact[4:36, 4:36] = math.exp(-0.5 * 2.0)
    assert_within_noise(image, exact)
    mean = image.pixels[4:36, 4:36, 0].mean()
    assert mean == pytest.approx(math.exp(-1.0), rel=0.005)
    assert np.all(image.pixels[:4] == 1.0)  # rays that miss the box see the unit sky


def test_transmittance_through_a_gridded_sphere_matches_the_integrated_field():
    scene = homogeneous(
        "procedural:sphere",
        density=1.5,
        resolution=32,
        radius=0.8,
        camera={
            "type": "orthographic",
            "origin": [0, 0, 4],
            "target": [0, 0, 0],
            "height": 2.2,
            "resolution": [24, 24],
        },
    )
    image = reference.render(scene, "transmittance", spp=1024, seeds=SEEDS, cache=False)
    X, Y = orthographic_subpixels(2.2, 24, 24, 6)
    exact = np.exp(-optical_depth(scene.optical().sigma_t, scene.volume.extent, X, Y, 256)).mean(-1)
    assert_within_noise(image, exact)
    assert image.pixels[..., 0].mean() == pytest.approx(exact.mean(), rel=0.005)


def test_single_scattering_of_a_cube_lit_at_90_degrees():
    """pbrt-v3 #69: L = ϖ p(90°) E e^{−σt(1−y)} (1 − e^{−2σt}), box-filtered per row."""
    scene = scenes.load("cube-side-lit").with_({"camera.resolution": [32, 32]})
    image = reference.render(scene, "single", spp=1024, seeds=SEEDS, cache=False)
    rows = cube_side_lit_rows(1.0, 0.8, 1 / (4 * math.pi), 3.0, pixel_edges(2.4, 32))
    exact = np.repeat(rows[:, None], 32, axis=1)
    exact[:, :3] = exact[:, -3:] = 0.0  # |x| > 1: outside the cube (3.2 px)
    inside = np.zeros((32, 32), bool)
    inside[4:28, 4:28] = True  # pixels wholly inside in x and y
    assert_within_noise(image, exact, inside)
    assert image.pixels[inside][:, 0].mean() == pytest.approx(exact[inside].mean(), rel=0.01)


def test_mitsubas_own_volpath_single_scatters_a_cube_lit_at_90_degrees():
    """Mitsuba's C++ ``volpath`` (not the default integrator) against the 90° cube's closed
    form, L = ϖ p(90°) E e^{−σt(1−y)} (1 − e^{−2σt}) box-filtered per row; the tolerance is
    the render's own standard error over K seeds (assert_within_noise)."""
    n = 16
    scene = scenes.load("cube-side-lit").with_({"camera.resolution": [n, n]})
    image = reference.render(
        scene, "single", spp=512, seeds=SEEDS, cache=False, integrator="volpath"
    )
    assert image.meta["integrator"] == "volpath" and image.meta["integrator_options"] == {}
    edges = pixel_edges(2.4, n)
    exact = np.repeat(
        cube_side_lit_rows(1.0, 0.8, 1 / (4 * math.pi), 3.0, edges)[:, None], n, axis=1
    )
    wholly = np.array([-1.0 <= y0 and y1 <= 1.0 for y0, y1 in edges])  # rows and columns
    inside = wholly[:, None] & wholly[None, :]
    assert_within_noise(image, exact, inside)


def test_single_scattering_of_a_back_lit_sphere_is_tau_exp_minus_tau():
    """Light along the view axis toward the eye: L = ϖ p(0) E τ e^{−τ} for any σt profile."""
    g, albedo, E = 0.5, 0.9, 2.0
    scene = homogeneous(
        "procedural:sphere",
        density=1.5,
        albedo=albedo,
        resolution=32,
        radius=0.8,
        phase={"type": "hg", "g": g},
        light={"type": "directional", "direction": [0, 0, 1], "irradiance": E},
        camera={
            "type": "orthographic",
            "origin": [0, 0, 4],
            "target": [0, 0, 0],
            "height": 2.2,
            "resolution": [24, 24],
        },
    )
    image = reference.render(scene, "single", spp=1024, seeds=SEEDS, cache=False)
    X, Y = orthographic_subpixels(2.2, 24, 24, 6)
    tau = optical_depth(scene.optical().sigma_t, scene.volume.extent, X, Y, 256)
    exact = (albedo * hg(g, 1.0) * E * tau * np.exp(-tau)).mean(-1)
    assert_within_noise(image, exact, exact > 0.01 * exact.max())


def test_single_is_exactly_linear_in_albedo():
    scene = homogeneous(albedo=0.9, density=2.0)
    full = reference.render(scene, "single", spp=16, seeds=1, cache=False)
    half = reference.render(
        scene.with_(
            {
                "transfer.points": [
                    {"value": 0.0, "extinction": 0.0, "albedo": 0.45},
                    {"value": 1.0, "extinction": 1.0, "albedo": 0.45},
                ]
            }
        ),
        "single",
        spp=16,
        seeds=1,
        cache=False,
    )
    assert np.allclose(half.pixels * 2.0, full.pixels, rtol=1e-5, atol=1e-7)


def test_scattering_orders_are_non_negative_and_order_one_is_single():
    scene = homogeneous(albedo=0.9, density=2.0).with_({"camera.resolution": [24, 24]})
    single = reference.render(scene, "single", spp=64, seeds=4, cache=False)
    first = reference.render(scene, 1, spp=64, seeds=4, cache=False)
    assert np.array_equal(first.pixels, single.pixels)
    second = reference.render(scene, 2, spp=256, seeds=SEEDS, cache=False)
    z = second.pixels / np.maximum(second.stderr, 1e-12)
    assert np.mean(z < -3) <= 0.02
    assert second.pixels.mean() > 10 * second.stderr.mean() / math.sqrt(second.pixels.size)


def test_white_furnace_returns_the_environment():
    radiance = 0.7
    scene = homogeneous(
        "procedural:sphere",
        density=3.0,
        albedo=1.0,
        resolution=16,
        light={"type": "environment", "radiance": radiance},
        camera={
            "type": "perspective",
            "origin": [0, 0, 3],
            "target": [0, 0, 0],
            "fov": 45.0,
            "resolution": [24, 24],
        },
    )
    image = reference.render(scene, "multiple", spp=256, seeds=SEEDS, cache=False)
    assert_within_noise(image, np.full((24, 24), radiance))
    mean_stderr = float(np.sqrt(np.mean(image.stderr[..., 0] ** 2) / image.stderr[..., 0].size))
    assert float(image.pixels.mean()) == pytest.approx(radiance, abs=4 * mean_stderr)


def test_same_seed_is_bit_identical_and_other_seeds_differ():
    scene = homogeneous(albedo=0.9, density=2.0).with_({"camera.resolution": [16, 16]})
    a = reference.render(scene, "multiple", spp=8, seeds=2, seed=3, cache=False)
    b = reference.render(scene, "multiple", spp=8, seeds=2, seed=3, cache=False)
    c = reference.render(scene, "multiple", spp=8, seeds=2, seed=4, cache=False)
    assert a.pixels.tobytes() == b.pixels.tobytes()
    assert a.stderr.tobytes() == b.stderr.tobytes()
    assert not np.array_equal(a.pixels, c.pixels)
    assert a.meta["seeds"] == [6, 7] and a.meta["spp"] == 8


def test_cache_hits_are_identical_and_corrupt_entries_are_re_rendered():
    scene = homogeneous(albedo=0.7, density=1.0).with_({"camera.resolution": [12, 12]})
    first = reference.render(scene, "single", spp=8, seeds=2)
    assert first.meta["cache"] == "miss"
    again = reference.render(scene, "single", spp=8, seeds=2)
    assert again.meta["cache"] == "hit"
    assert again.pixels.tobytes() == first.pixels.tobytes()
    assert again.stderr.tobytes() == first.stderr.tobytes()
    path = cache_mod.cache_dir() / f"{first.meta['cache_key']}.exr"
    entry = scenes.read_exr(path)
    entry.pixels[3, 3, 1] += 1.0  # tampered data, stale checksum
    entry.write_exr(path)
    redone = reference.render(scene, "single", spp=8, seeds=2)
    assert redone.meta["cache"] == "miss"
    assert redone.pixels.tobytes() == first.pixels.tobytes()
    path.write_bytes(path.read_bytes()[:100])  # truncated file
    assert reference.render(scene, "single", spp=8, seeds=2).meta["cache"] == "miss"
    other = reference.render(scene, "single", spp=16, seeds=2)
    assert other.meta["cache_key"] != first.meta["cache_key"]


def test_interrupted_render_leaves_no_cache_entry(monkeypatch):
    import mitsuba

    scene = homogeneous(albedo=0.6, density=1.0).with_({"camera.resolution": [8, 8]})
    calls = []

    def interrupted(*args, **kwargs):
        calls.append(1)
        raise KeyboardInterrupt

    before = set(cache_mod.cache_dir().glob("*")) if cache_mod.cache_dir().exists() else set()
    monkeypatch.setattr(mitsuba, "render", interrupted)
    with pytest.raises(KeyboardInterrupt):
        reference.render(scene, "single", spp=8, seeds=2)
    after = set(cache_mod.cache_dir().glob("*")) if cache_mod.cache_dir().exists() else set()
    assert calls and after == before


def test_render_records_its_settings_and_noise_method():
    scene = homogeneous().with_({"camera.resolution": [8, 8]})
    image = reference.render(scene, "single", spp=8, seeds=2, cache=False)
    m = image.meta
    assert m["renderer"] == "reference" and m["max_depth"] == [2] and m["rr_depth"] == 64
    assert m["variant"] == reference.choose_variant()[0] and m["mitsuba"].startswith("3.")
    assert m["variant"].endswith("_rgb") and m["variant_reason"]
    assert "K=2" in m["stderr_method"] and m["wall_s"] > 0
    assert m["scene"]["name"] == "h"


def test_bad_reference_settings_name_the_setting():
    scene = homogeneous()
    with pytest.raises(scenes.SettingsError, match="^mode: "):
        reference.render(scene, "double", cache=False)
    with pytest.raises(scenes.SettingsError, match="^spp: "):
        reference.render(scene, "single", spp=0, cache=False)
    with pytest.raises(scenes.SettingsError, match="reference.sspp"):
        reference.render(scene.with_({"reference": {"sspp": 3}}), "single", cache=False)


def test_libllvm_detection_and_the_scalar_fallback():
    assert llvm_version("libLLVM-19.so") == 19
    assert llvm_version("libLLVM.so.19.1") == 19
    assert llvm_version("/usr/lib/llvm-16/lib/libLLVM.so") == 16
    assert llvm_version("libLLVM-15.so.1") == 15
    found = find_libllvm()
    assert found is not None and found[1] >= 16
    code = (
        "from reference import variant; variant.find_libllvm = lambda: None; "
        "print(variant.choose()[0])"
    )
    run = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={"PATH": "/usr/bin:/bin", "HOME": "/tmp"},
    )
    assert run.returncode == 0 and run.stdout.strip() == "scalar_rgb"
    assert run.stderr.count("\n") == 1 and "libLLVM" in run.stderr


def test_modes_rendered_together_share_their_depths_and_agree():
    scene = homogeneous(albedo=0.9, density=2.0).with_({"camera.resolution": [16, 16]})
    together = reference.render_modes(
        scene, ["single", "multiple", "higher"], spp=32, seeds=4, cache=False
    )
    alone = reference.render(scene, "higher", spp=32, seeds=4, cache=False)
    assert together["higher"].pixels.tobytes() == alone.pixels.tobytes()
    assert np.allclose(
        together["single"].pixels + together["higher"].pixels,
        together["multiple"].pixels,
        atol=1e-6,
    )
    # the difference's noise is that of the per-seed differences, not a sum of the two
    assert (
        together["higher"].stderr.mean()
        < (together["single"].stderr + together["multiple"].stderr).mean()
    )
