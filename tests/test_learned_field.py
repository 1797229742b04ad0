"""indirect_model = learned: the descriptor, the network and the field in GLSL against their numpy
definitions (scenes/field.py), the image against the slicing oracle, the P1 eye term against a
closed form, the field's reuse across camera-only frames, and a bad weights file's one line."""

import dataclasses
import math

import kniss_numpy
import numpy as np
import pytest
from cli_run import one_line_exit_2, run
from closed_forms import homogeneous
from test_approx import LEARNED_TEST, TINY, VARIANTS

import approx
import scenes
from approx import field as gpu_field
from approx import mlp
from approx.resources import TABLE_SIZE
from scenes import SettingsError, field, stencil
from scenes.transfer import classify_values

SMALL = dict(slices=9, light_resolution=16, blur_taps=5, blur_radius=0.3, field_resolution=8)


@pytest.fixture(scope="module")
def weights():
    """Seeded random weights (small: llvmpipe compiles the unrolled MLP per shape)."""
    want = field.initial_network(seed=7, width=8, blocks=1).packed()
    assert np.array_equal(field.load_network(LEARNED_TEST).packed(), want)
    return LEARNED_TEST


def _inputs(scene, resolution):
    grids = classify_values(scene.values, scene.transfer, scene.medium.density_scale)
    g = scene.medium.phase.mean_cosine()
    return grids, g, stencil.pyramid(grids.sigma_t, grids.albedo, scene.volume.extent, resolution)


@pytest.mark.parametrize("variant", ["perspective", "point-light"])
def test_glsl_descriptor_and_field_match_numpy(weights, variant):
    """field.comp's descriptor and field at every cell centre are scenes/field.py's, to 1e-4
    of the peak (float32 rounding, trilinear lookups and a reordered input layer)."""
    scene = scenes.load(TINY).with_(VARIANTS[variant])
    net = field.load_network(weights)
    R = 8
    grids, g, pyr = _inputs(scene, R)
    extent, light = scene.volume.extent, scene.light
    points = stencil.cell_centres(extent, R).reshape(-1, 3)
    want_x = field.descriptors(grids.sigma_t, grids.albedo, g, extent, light, points, R)
    want_phi, want_e = field.field_grid(grids.sigma_t, grids.albedo, g, extent, light, net, R)
    with approx.Renderer(scene) as r:
        gpu_field.upload_inputs(r, pyr)
        got_x = gpu_field.compute(r, light, extent, g, net, pyr, descriptor=True)
        got_phi, got_e = gpu_field.read_field(r)
    assert np.abs(got_x - want_x).max() <= 1e-4 * np.abs(want_x).max()
    peak = np.abs(want_phi).max()
    assert peak > 0.1 and np.abs(want_e).max() > 0.05 * peak  # a field with structure
    assert np.abs(got_phi - want_phi).max() <= 1e-4 * peak
    assert np.abs(got_e - want_e).max() <= 1e-4 * peak


@pytest.mark.parametrize("variant", ["perspective", "point-light", "back-lit"])
@pytest.mark.parametrize("mode", ["full", "indirect"])
def test_learned_image_matches_its_oracle(weights, variant, mode):
    """The observer pass's eye term over the field, composited like every model's indirect
    term: the numpy slicing oracle's image, to the oracle tests' float32 tolerance."""
    scene = scenes.load(TINY).with_(VARIANTS[variant])
    kw = dict(SMALL, mode=mode, indirect_model="learned", learned_weights=weights)
    glsl = approx.render(scene, **kw).pixels
    oracle = kniss_numpy.render(scene, **kw)
    assert oracle.max() > 0.01
    assert np.abs(glsl - oracle).max() <= 2e-5 * np.abs(oracle).max()


def test_the_learned_light_buffer_carries_no_blur(weights):
    """light_blur = False: the light pass samples no taps and the buffer needs no margin or
    texels for their reach, so the blur settings change nothing in a learned frame — neither
    its pixels nor its auto light buffer — while they change the paper model's."""
    scene = scenes.load(TINY)
    blurs = (dict(blur_radius=0.3, blur_taps=5), dict(blur_radius=0.01, blur_taps=16))
    frames = {}
    for model, extra in (("learned", {"learned_weights": weights}), ("paper", {})):
        kw = dict(SMALL, indirect_model=model, light_resolution="auto", **extra)
        frames[model] = [approx.render(scene, **{**kw, **blur}) for blur in blurs]
    sides = {m: [f.meta["settings"]["light_resolution"] for f in fs] for m, fs in frames.items()}
    assert sides["learned"][0] == sides["learned"][1] < sides["paper"][1]
    assert np.array_equal(frames["learned"][0].pixels, frames["learned"][1].pixels)
    assert frames["learned"][0].pixels.max() > 0.01
    paper = [f.pixels for f in frames["paper"]]
    assert np.abs(paper[0] - paper[1]).max() > 1e-3 * paper[0].max()


def test_eye_term_of_a_constant_field_is_closed_form(tmp_path):
    """φ̃ = 1, Ẽ = 0.2 t₂ everywhere on a homogeneous box (light along −y, so t₂ = +z, the
    direction toward the orthographic eye): the HG-lobe closure with A = 0.2 seen along its
    axis, indirect = ϖ E₀/(4π) (1 − k²)/(1 − k)³ (1 − T_eye), k = ḡA, T_eye the renderer's own
    transmittance (exact for the slices), ≈ e^{−2σt} (closed form); P1 would give 1 + 3ḡA."""
    path = str(field.constant_network(1.0, (0.0, 0.0, 0.2)).save(tmp_path / "c.npz"))
    sigma, albedo, g, irradiance = 0.7, 0.8, 0.5, 3.0
    scene = homogeneous(density=sigma, albedo=albedo, phase={"type": "hg", "g": g})
    scene = scene.with_({"camera.resolution": [12, 12]})
    kw = dict(slices=64, light_resolution=16, field_resolution=4)
    with approx.Renderer(scene) as r:
        indirect = r.render(mode="indirect", indirect_model="learned", learned_weights=path, **kw)
        T = r.render(mode="transmittance", **kw).pixels
    inside = T[..., 0] < 0.999
    k = g * 0.2
    lobe = (1 - k * k) / (1 - k) ** 3  # 1.358; P1: 1.3
    expected = albedo * irradiance / (4 * math.pi) * lobe * (1 - T)
    got = indirect.pixels
    assert inside.sum() > 30
    assert np.abs(got - expected).max() <= 1e-5 * expected.max()
    closed = albedo * irradiance / (4 * math.pi) * lobe * (1 - math.exp(-2 * sigma))
    assert np.abs(got[inside] / closed - 1).max() < 0.02


def test_the_field_is_reused_on_camera_only_frames(weights):
    """A new camera or light power reuses the field; a new light direction recomputes it."""
    scene = scenes.load(TINY)
    kw = dict(SMALL, indirect_model="learned", learned_weights=weights)
    with approx.Renderer(scene) as r:
        assert r.render(**kw).meta["field"]["computed"]
        moved = scene.with_({"camera.origin": [0.9, 0.7, 3.0]})
        assert not r.render(moved, **kw).meta["field"]["computed"]
        brighter = moved.with_({"light.irradiance": [4, 5, 6]})
        assert not r.render(brighter, **kw).meta["field"]["computed"]
        turned = brighter.with_({"light.direction": [-0.2, -1.0, -0.5]})
        assert r.render(turned, **kw).meta["field"]["computed"]
        assert not r.render(turned, **kw).meta["field"]["computed"]
        assert "field" not in r.render(turned, **dict(kw, mode="direct")).meta


def test_bad_weights_file_is_one_line_naming_it(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_text("not an npz")
    with pytest.raises(SettingsError, match=r"bad\.npz: learned_weights: not a readable \.npz"):
        approx.render(TINY, indirect_model="learned", learned_weights=str(bad), **SMALL)
    arrays = field.initial_network(width=8, blocks=1).arrays()
    np.savez(tmp_path / "short.npz", **{k: v for k, v in arrays.items() if k != "w_out"})
    with pytest.raises(SettingsError, match="short.npz: learned_weights: missing keys format"):
        field.load_network(tmp_path / "short.npz")
    with pytest.raises(SettingsError, match="no such weights file"):
        field.load_network(tmp_path / "absent.npz")
    code, _, err = run(
        capsys,
        *("render", "sphere-thin", "--slices", "8", "--scene-set", "camera.resolution=[16, 16]"),
        *("--set", "indirect_model=learned", "--set", f"learned_weights={bad}"),
        *("-o", tmp_path / "x.exr"),
    )
    one_line_exit_2(code, err, "bad.npz", "learned_weights")


# A volume empty (σt = 0) over its low-x part, grey where dense enough to be lit weakly and
# coloured at its high values: the field skips cells, and runs both programs (CHANNELS 1 and 3).
RAMP = np.linspace(0.0, 1.0, 12)[None, None, :] * (
    0.75 + 0.25 * np.random.default_rng(5).random((6, 7, 12))
)
SPARSE = dict(
    TINY,
    name="sparse",
    volume={"source": RAMP.astype(np.float32), "extent": [1.6, 1.2, 1.4], "normalize": "none"},
    transfer={
        "points": [
            {"value": 0.0, "extinction": 0.0, "albedo": [0.4, 0.9, 0.6]},
            {"value": 0.45, "extinction": 0.0, "albedo": [0.8, 0.8, 0.8]},
            {"value": 0.7, "extinction": 2.0, "albedo": [0.8, 0.8, 0.8]},
            {"value": 1.0, "extinction": 1.5, "albedo": [0.8, 0.8, 0.8]},
        ]
    },
)  # coloured only where nothing absorbs: the absorption is grey, the albedo grid is not
GREY = dict(SPARSE, name="grey", transfer={"points": SPARSE["transfer"]["points"][1:3]})
#: Coloured where it absorbs: no cell is grey (the march toward the light reads far from it).
COLOURED = dict(
    SPARSE,
    name="coloured",
    transfer={
        "points": [
            *SPARSE["transfer"]["points"][1:3],
            {"value": 1.0, "extinction": 1.5, "albedo": [0.4, 0.9, 0.6]},
        ]
    },
)

_AXIS = np.linspace(-1.0, 1.0, 12)
#: A solid ball, exact zeros around it, and a table 0 only at 0 (the library's spheres): the
#: empty space is a window of zeros, which needed_cells skips with no margin.
BALL = dict(
    TINY,
    name="ball",
    volume={
        "source": (np.add.outer(np.add.outer(_AXIS**2, _AXIS**2), _AXIS**2) < 0.4).astype(
            np.float32
        ),
        "extent": [1.2, 1.2, 1.2],
        "normalize": "none",
    },
    transfer={
        "points": [
            {"value": 0.0, "extinction": 0.0, "albedo": [0.9, 0.9, 0.9]},
            {"value": 1.0, "extinction": 3.0, "albedo": [0.9, 0.9, 0.9]},
        ]
    },
)


def test_field_on_the_needed_cells_matches_numpy(weights):
    """The field on the cells needed_cells keeps — grey ones by the one-channel program, the
    others by the three-channel one — is numpy's there, and 0 on the cells it skips."""
    scene = scenes.load(SPARSE)
    net = field.load_network(weights)
    R = 12
    grids, g, pyr = _inputs(scene, R)
    extent, light = scene.volume.extent, scene.light
    cells = gpu_field.needed_cells(scene.values, scene.table(TABLE_SIZE), R)
    grey = gpu_field.grey_cells(pyr).ravel()[cells]
    assert 0 < len(cells) < 0.8 * R**3 and 0 < grey.sum() < len(grey)  # both programs, skips
    assert not gpu_field.grey_cells(_inputs(scenes.load(COLOURED), R)[2]).any()
    want_phi, want_e = field.field_grid(grids.sigma_t, grids.albedo, g, extent, light, net, R)
    with approx.Renderer(scene) as r:
        gpu_field.upload_inputs(r, pyr)
        gpu_field.compute(r, light, extent, g, net, pyr, cells=cells)
        got_phi, got_e = gpu_field.read_field(r)
        raw = gpu_field.read_field(r, raw=True)
    kept = np.zeros(R**3, bool)
    kept[cells] = True
    kept = kept.reshape((R,) * 3)
    peak = np.abs(want_phi).max()
    assert np.abs(got_phi - want_phi)[kept].max() <= 1e-4 * peak
    assert np.abs(got_e - want_e)[kept].max() <= 1e-4 * peak
    assert not raw[0][~kept].any() and not raw[1][~kept].any()  # the textures' zeros
    assert np.abs(want_phi[~kept]).min() > 0  # what was skipped is not 0 in numpy's field


@pytest.mark.parametrize(
    "extra",
    [
        dict(mode="full"),
        dict(mode="indirect", classification="post"),
        dict(mode="full", perturb=0.05, perturb_frequency=3.0, perturb_seed=2),
    ],
    ids=["full", "indirect-post", "perturbed"],
)
@pytest.mark.parametrize("scene", [SPARSE, BALL], ids=["ramp", "ball"])
def test_skipped_cells_change_nothing_in_the_image(weights, monkeypatch, extra, scene):
    """The cells needed_cells skips contribute nothing: the image is the same, exactly, as with
    every cell evaluated (pre- and post-classified, perturbed lookups), where the table is 0
    over a range of values (ramp) and where the empty space is exact zeros (ball)."""
    kw = dict(
        SMALL, field_resolution=12, indirect_model="learned", learned_weights=weights, **extra
    )
    with approx.Renderer(scene) as r:
        skipping = r.render(**kw)
    every = lambda values, table, R: np.arange(R**3, dtype=np.uint32)  # noqa: E731
    monkeypatch.setattr(gpu_field, "needed_cells", every)
    with approx.Renderer(scene) as r:
        full = r.render(**kw)
    assert skipping.meta["field"]["cells"] < 0.8 * full.meta["field"]["cells"] == 0.8 * 12**3
    assert skipping.pixels.max() > 0.01
    assert np.array_equal(skipping.pixels, full.pixels)


def test_a_light_change_keeps_the_skipped_cells_zero(weights):
    """A light change on the same renderer reuses the field's textures (same cells, their
    zeros kept): its image is, bit for bit, the one a fresh renderer draws."""
    kw = dict(SMALL, field_resolution=12, indirect_model="learned", learned_weights=weights)
    turned = scenes.load(SPARSE).with_({"light.direction": [-0.3, -1.0, 0.4]})
    with approx.Renderer(SPARSE) as r:
        first = r.render(**kw)
        textures = [r.gl[name] for name in gpu_field.FIELD_TEXTURES]
        again = r.render(turned, **kw)
        assert again.meta["field"]["computed"] and first.meta["field"]["cells"] < 12**3
        assert [r.gl[name] for name in gpu_field.FIELD_TEXTURES] == textures  # kept
    fresh = approx.render(turned, **kw)
    assert not np.array_equal(first.pixels, again.pixels)
    assert np.array_equal(again.pixels, fresh.pixels)


def test_grey_field_image_matches_its_oracle(weights):
    """A grey medium's field (one evaluation per cell, one texture read per eye sample:
    FIELD_GREY) gives the numpy oracle's image."""
    kw = dict(SMALL, mode="full", indirect_model="learned", learned_weights=weights)
    with approx.Renderer(GREY) as r:
        image = r.render(**kw)
    assert image.meta["field"]["grey"]
    oracle = kniss_numpy.render(scenes.load(GREY), **kw)
    assert oracle.max() > 0.01
    assert np.abs(image.pixels - oracle).max() <= 2e-5 * np.abs(oracle).max()


@pytest.mark.parametrize("shape", [(6, 2), (12, 0)], ids=["padded-2-blocks", "no-block"])
def test_any_network_shape_is_compiled_in(shape):
    """approx/mlp.py writes the network out with its weights as constants: a width that is no
    multiple of 4 (zero-padded), two residual blocks or none, and a real input normalisation
    (folded into the first layer) give numpy's field, on a coloured medium (the three-channel
    program) to 1e-4 of the peak; the literals parse back to the same float32s."""
    width, blocks = shape
    rng = np.random.default_rng(3)
    net = dataclasses.replace(
        field.initial_network(seed=11, width=width, blocks=blocks),
        mean=rng.normal(0.0, 0.5, len(field.DESCRIPTOR)).astype(np.float32),
        std=rng.uniform(0.5, 2.0, len(field.DESCRIPTOR)).astype(np.float32),
    )
    values = np.concatenate([net.w_in.ravel(), net.b_out, net.mean]).astype(np.float32)
    assert all(np.float32(mlp._float(v)) == v for v in values)
    scene = scenes.load(COLOURED)
    R = 6
    grids, g, pyr = _inputs(scene, R)
    extent, light = scene.volume.extent, scene.light
    assert not gpu_field.grey_cells(pyr).any()
    want_phi, want_e = field.field_grid(grids.sigma_t, grids.albedo, g, extent, light, net, R)
    with approx.Renderer(scene) as r:
        gpu_field.upload_inputs(r, pyr)
        gpu_field.compute(r, light, extent, g, net, pyr)
        got_phi, got_e = gpu_field.read_field(r)
    peak = np.abs(want_phi).max()
    assert peak > 0.1 and np.abs(np.diff(want_phi, axis=-1)).max() > 0.01 * peak  # coloured
    assert np.abs(got_phi - want_phi).max() <= 1e-4 * peak
    assert np.abs(got_e - want_e).max() <= 1e-4 * peak


def test_the_field_is_interpolated_as_log_fluence_and_mean_direction():
    """Between cells the field reads as log φ̃ and Ẽ/φ̃ interpolated (scenes.field.stored): a
    fluence falling as e^{−κx} — as it does into a thick medium — is read exactly halfway
    between cells, where interpolating φ̃ itself lies above it by cosh(κΔ/2) − 1; the mean
    direction Ẽ/φ̃ is interpolated linearly."""
    R, kappa = 8, 3.0
    x = (np.arange(R) + 0.5) / R  # cell centres, volume coordinates
    phi = np.broadcast_to(np.exp(-kappa * x)[None, None, :, None], (R, R, R, 3)).copy()
    mean_dir = np.broadcast_to((0.2 + 0.5 * x)[None, None, :, None, None], (R, R, R, 3, 3))
    E = mean_dir * phi[..., None]
    mid = (np.arange(R - 1) + 1.0) / R  # halfway between centres
    tc = np.stack([mid, np.full_like(mid, 0.5), np.full_like(mid, 0.5)], -1)
    got_phi, got_e = field.sample_field(phi, E, tc)
    exact = np.exp(-kappa * mid)
    np.testing.assert_allclose(got_phi[:, 0], exact, rtol=1e-12)
    np.testing.assert_allclose(got_e[:, 0, 0] / got_phi[:, 0], 0.2 + 0.5 * mid, rtol=1e-12)
    linear = 0.5 * (np.exp(-kappa * (mid - 0.5 / R)) + np.exp(-kappa * (mid + 0.5 / R)))
    np.testing.assert_allclose(linear / exact, np.cosh(kappa / (2 * R)), rtol=1e-12)
    assert np.cosh(kappa / (2 * R)) - 1 > 0.017  # what φ̃'s own interpolation would add here
