"""The volumetric check (approx/capture.py, reports/studies/volumetric.py): a model's indirect
term captured from its own observer pass at 3D points, against probes at the same points.

The capture is checked against what the observer pass composites (every slice captured and
composited in numpy gives the renderer's ``indirect`` image) and against the paper model's
closed form in a homogeneous cube; the study's numbers against a hand computation; the
check on an optically thin isotropic sphere against what the physics fixes: the paper's term
carries the unscattered light, so it is far too bright, and the probes' P1 closure is exact
there (its truncation error is noise); and on a forward HG sphere (g = 0.9), where P1 is not:
the exact in-scattering the check now compares with is far above it.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import approx
import reference
import scenes
from approx import capture as capture_mod
from reports.publish.volumetric_page import volumetric_section
from reports.studies import volumetric
from reports.suites import build
from reports.suites.plan import SUITES
from scenes import SettingsError
from scenes.transfer import classify_values

CUBE = scenes.load("cube-side-lit")  # homogeneous σt = 1, ϖ = 0.8, lit from +y, seen along −z


def cube(resolution=24):
    return CUBE.with_({"camera.resolution": [resolution, resolution]})


def composite_under(layers, alphas):
    """Front-to-back "under" compositing (eye.frag's blend, ONE_MINUS_DST_ALPHA, ONE) of
    premultiplied (S, H, W, 3) colours with (S, H, W) alphas."""
    colour, acc = np.zeros(layers.shape[1:]), np.zeros(alphas.shape[1:])
    for c, a in zip(layers, alphas, strict=True):
        colour += (1.0 - acc)[..., None] * c
        acc += (1.0 - acc) * a
    return colour


def test_the_capture_composited_is_the_indirect_image():
    # Every slice captured: α_k ϖ (E L_indirect)_k composited front to back must be the
    # indirect-mode image the renderer draws (float32 GPU sums against float64: 1e-4) — with
    # the light-side plane's value for each slab (slab = front): the capture records the
    # model's radiance at the sample, which slab = exact then integrates across the slab.
    scene, slices = cube(), 24
    grids = classify_values(scene.values, scene.transfer, scene.medium.density_scale)
    sigma_t, albedo = float(grids.sigma_t.max()), grids.albedo.reshape(-1, 3)[0]
    with approx.Renderer(scene) as r:
        frame = r.frame(scene, mode="indirect", slices=slices, slab="front")
        cap = r.capture(scene, mode="indirect", slices=slices, indices=range(slices), slab="front")
        exact = r.frame(scene, mode="indirect", slices=slices)
        same = r.capture(scene, mode="indirect", slices=slices, indices=range(slices))
    assert np.array_equal(same.values, cap.values)  # the capture is the point value either way
    assert np.abs(exact["pixels"] - frame["pixels"]).max() > 1e-3 * frame["pixels"].max()
    assert frame["compositing"] == "under (front to back)"
    assert cap.slices == tuple(range(slices)) and cap.mask.any(axis=(1, 2)).sum() > slices // 2
    h, ray = np.asarray(frame["slice_axis"]), np.asarray(scene.camera.forward)
    alpha = 1.0 - math.exp(-sigma_t * frame["slice_spacing"] / abs(h @ ray))  # physical
    alphas = np.where(cap.mask, alpha, 0.0)
    ours = composite_under(alphas[..., None] * albedo * cap.values, alphas)
    peak = float(frame["pixels"].max())
    assert peak > 0
    np.testing.assert_allclose(ours, frame["pixels"], rtol=0, atol=1e-4 * peak)


def test_the_paper_model_captured_in_a_homogeneous_cube_is_its_closed_form():
    # paper: T_i = blur(T_i) e^{−τσt Δl} per slice from 1, seen as E T_i / 4π. Across the
    # interior (away from the side faces, where the blur reaches outside the box) T_i depends
    # only on the depth s = 1 − y below the lit face: e^{−τσt (s − Δl/2)}, the light buffer
    # at slice k being attenuated by the slices before it (half a slice behind the sample, on
    # average); within half a slice's attenuation — reading a neighbouring slice's buffer is
    # off by a whole one.
    scene, slices = cube(32), 64
    grids = classify_values(scene.values, scene.transfer, scene.medium.density_scale)
    tau, sigma_t = grids.indirect.reshape(-1, 3)[0], float(grids.sigma_t.max())
    with approx.Renderer(scene) as r:
        cap = r.capture(scene, slices=slices, indirect_model="paper")
        frame = r.frame(scene, slices=slices)
    assert len(cap.slices) == 3
    x, m = cap.world[cap.mask].astype(np.float64), cap.values[cap.mask]
    interior = (np.abs(x[:, 0]) < 0.6) & (np.abs(x[:, 2]) < 0.6)
    x, m = x[interior], m[interior]
    assert len(x) > 100
    h = np.asarray(frame["slice_axis"])
    dl = frame["slice_spacing"] / abs(h @ np.array([0.0, -1.0, 0.0]))  # the light ray's path
    irradiance = np.asarray(CUBE.light.irradiance)
    closed = irradiance * np.exp(-tau * sigma_t * ((1.0 - x[:, 1:2]) - dl / 2)) / (4 * math.pi)
    tolerance = float(tau.max()) * sigma_t * dl / 2
    assert np.abs(m / closed - 1.0).max() < tolerance


def test_capture_refuses_a_mode_without_an_indirect_term_and_bad_indices():
    with approx.Renderer(cube(8)) as r:
        with pytest.raises(SettingsError, match="mode"):
            r.capture(mode="direct", slices=8)
        with pytest.raises(SettingsError, match="indices"):
            r.capture(slices=8, indices=[8])


def test_relative_error_numbers_are_the_hand_computation():
    # p = (1, 3), m = (2, 3): p̄ = 2, ε p̄² = 0.04; r = (1/√1.04, 0); relMSE = (1/1.04)/2;
    # bias = (2.5 − 2)/2; floor with s = (0.1, 0.3): (0.01/1.04 + 0.09/9.04)/2.
    out = volumetric.relative(np.array([2.0, 3.0]), np.array([1.0, 3.0]), np.array([0.1, 0.3]))
    assert out["relmse"] == pytest.approx(0.5 / 1.04)
    assert out["bias"] == pytest.approx(0.25)
    assert out["noise_floor"] == pytest.approx((0.01 / 1.04 + 0.09 / 9.04) / 2)
    assert out["bias_noise"] == pytest.approx(math.sqrt(0.1) / 2 / 2)
    np.testing.assert_allclose(out["r"], [1 / math.sqrt(1.04), 0.0])


def test_the_study_in_scattering_is_the_probe_results():
    rng = np.random.default_rng(3)
    n = 5
    probed = {
        "phi": rng.random((n, 3)),
        "E": rng.normal(size=(n, 3, 3)),
        "phi_se": np.zeros((n, 3)),
        "E_se": np.zeros((n, 3, 3)),
    }
    result = reference.ProbeResult(
        rng.random((n, 3)), np.ones(n, bool), probed["phi"], probed["E"],
        probed["phi_se"], probed["E_se"], 2, 0, -1, 64, {}, "", 1.0, 1.0,
    )  # fmt: skip
    omega = rng.normal(size=(n, 3))
    omega /= np.linalg.norm(omega, axis=1, keepdims=True)
    p, _ = volumetric.in_scattered(probed, omega, 0.7)
    np.testing.assert_allclose(p, result.in_scattered(omega, 0.7, 1.0))


@pytest.fixture(scope="module")
def thin_check(tmp_path_factory):
    """The report's volumetric check (every model) on a small sphere-thin: isotropic, so the
    probe's P1 in-scattering is exact (its row against the exact S is noise)."""
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [40, 40]})
    entry = SimpleNamespace(name="sphere-thin", scene=scene)
    suite = SimpleNamespace(approx={}, volumetric_spp=128)
    folder = tmp_path_factory.mktemp("vol") / "scenes" / "sphere-thin"
    folder.mkdir(parents=True)
    return build._volumetric(entry, suite, folder, False), folder


def test_the_paper_term_is_far_too_bright_in_a_thin_isotropic_medium(thin_check):
    # Optically thin: the light already scattered at a point is a small fraction of the
    # unscattered beam, which the paper's T_i ≈ 1 carries; "scattered" starts at 0 and
    # carries only what the beam lost to scattering.
    check, _ = thin_check
    assert check["g"] == 0.0 and check["probe"]["points"] > 100
    paper, scattered = check["models"]["paper (default)"], check["models"]["scattered"]
    assert paper["bias"] > 0.5 + 5 * paper["bias_noise"]
    assert paper["relmse"] > 10 * paper["noise_floor"]
    assert scattered["relmse"] < paper["relmse"] / 3
    p1 = check["probe"]["p1"]  # P1 exact at g = 0: its truncation error is the probes' noise
    assert abs(p1["bias"]) < 4.5 * p1["bias_noise"]
    assert p1["relmse"] < 2 * p1["noise_floor"]


def test_the_check_compares_with_the_exact_in_scattering_where_p1_falls_short():
    # sphere-forward-hg (g = 0.9, back-lit 25° off the view axis): the exact S against the
    # probes' own P1 closure (φ + 3gE·ω_o)/4π at the same points. P1 misses much of the
    # forward peak: its bias against S is far below zero, many of its noise units (≈ −0.38
    # at 128 directions, ± 0.016).
    scene = scenes.load("sphere-forward-hg").with_({"camera.resolution": [40, 40]})
    check = volumetric.of_scene(scene, {}, spp=128, labels=["scattered"], cache=False)
    p1 = check.probe["p1"]
    assert check.g == 0.9 and check.probe["points"] > 100
    assert p1["bias"] < -0.2 and p1["bias"] < -10 * p1["bias_noise"], p1
    assert set(check.models) == {"scattered"}


def test_the_report_section_has_every_model_with_finite_numbers(thin_check):
    check, folder = thin_check
    assert (folder / "volumetric.png").stat().st_size > 1000
    assert set(check["models"]) == set(volumetric.checked())
    for m in check["models"].values():
        assert all(math.isfinite(m[k]) for k in ("relmse", "bias", "noise_floor", "bias_noise"))
    html = volumetric_section({"volumetric": {"sphere-thin": check}})
    assert "Volumetric check" in html and html.count("<tr>") == 2 + len(check["models"])
    assert "P1 truncation" in html
    assert SUITES["quick"].volumetric_spp


def test_slices_by_sample_count():
    assert capture_mod.by_samples({1: 0, 2: 0}, (0.5,)) == ()
    assert capture_mod.by_samples({3: 4, 9: 4}, (0.25, 0.5, 0.75)) == (3, 9)
