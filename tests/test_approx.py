"""The GLSL renderer: against an independent numpy oracle, and against closed forms."""

import math
from pathlib import Path

import kniss_numpy
import numpy as np
import pytest
from closed_forms import (
    cube_side_lit_point,
    cube_side_lit_rows,
    hg,
    homogeneous,
    optical_depth,
    pixel_edges,
)

import approx
import scenes
from approx.renderer import brick_ranges
from scenes import SettingsError
from scenes.errors import Field
from scenes.indirect import IndirectModel, register, unregister
from scenes.perturb import bake
from scenes.phase import INV_4PI

#: Seeded random weights of the learned field (scenes.field.initial_network(7, 8, 1)), for tests.
LEARNED_TEST = str(Path(__file__).with_name("learned_random.npz"))
RNG_VOLUME = np.random.default_rng(3).random((5, 6, 7)).astype(np.float32)
TINY = {
    "name": "tiny",
    "volume": {"source": RNG_VOLUME, "extent": [1.6, 1.2, 1.4], "normalize": "none"},
    "transfer": {
        "points": [
            {
                "value": 0.0,
                "extinction": 0.2,
                "albedo": [0.9, 0.6, 0.3],
                "indirect": [0.2, 0.4, 0.6],
            },
            {
                "value": 0.6,
                "extinction": 2.5,
                "albedo": [0.3, 0.9, 0.5],
                "indirect": [0.1, 0.2, 0.3],
            },
            {
                "value": 1.0,
                "extinction": 1.0,
                "albedo": [0.5, 0.8, 0.9],
                "indirect": [0.5, 0.3, 0.1],
            },
        ]
    },
    "medium": {"density_scale": 1.5, "phase": {"type": "hg", "g": 0.4}},
    "light": {"type": "directional", "direction": [-0.4, -1.0, -0.3], "irradiance": [2, 3, 4]},
    "camera": {
        "type": "perspective",
        "origin": [0.7, 0.9, 3.1],
        "target": [0.05, -0.02, 0],
        "fov": 38.0,
        "resolution": [13, 11],
    },
}
VARIANTS = {
    "perspective": {},
    "orthographic": {
        "camera": {
            "type": "orthographic",
            "origin": [0.7, 0.9, 3.1],
            "target": [0.05, -0.02, 0],
            "height": 2.3,
            "resolution": [13, 11],
        }
    },
    "point-light": {
        "light": {"type": "point", "position": [-1.5, 2.5, 1.8], "intensity": [20, 30, 40]}
    },
    "back-lit": {
        "light": {"type": "directional", "direction": [-1.0, 0.2, 0.3], "irradiance": [2, 3, 4]}
    },
    "rayleigh": {"medium": {"density_scale": 1.5, "phase": {"type": "rayleigh"}}},
    "tabulated": {
        "medium": {
            "density_scale": 1.5,
            "phase": {"type": "tabulated", "values": [0.2, 0.5, 1, 3, 9]},
        }
    },
}
SETTINGS = {
    "full": dict(mode="full"),
    "direct": dict(mode="direct"),
    "indirect-post": dict(mode="indirect", classification="post"),
    "transmittance": dict(mode="transmittance"),
    "unlit": dict(mode="unlit"),
    "gradient": dict(mode="gradient", blinn_phong=(0.05, 0.8, 0.5, 12.0)),
    "paper-opacity": dict(mode="full", opacity="paper", indirect_scale=2.0, phase=False),
    "perturbed": dict(mode="full", perturb=0.05, perturb_frequency=3.0, perturb_seed=2),
    "scattered": dict(mode="full", indirect_model="scattered", indirect_scale=1.5),
    "scattered-indirect-post": dict(
        mode="indirect", indirect_model="scattered", classification="post"
    ),
    "octaves": dict(
        mode="full", indirect_model="octaves", octaves=4, octave_a=0.6, octave_b=0.4, octave_c=0.7
    ),
    "forward": dict(mode="full", indirect_model="forward", octave_c=0.6, indirect_scale=1.3),
    "octaves-indirect": dict(
        mode="indirect", indirect_model="octaves", octaves=3, phase=False, octave_albedo=True
    ),
    "learned": dict(
        mode="full", indirect_model="learned", field_resolution=8, learned_weights=LEARNED_TEST
    ),
}
SURFACE_TF = {
    "transfer": {
        "points": [
            {"value": 0.0, "extinction": 0.2, "albedo": [0.9, 0.6, 0.3], "surface": 0.0},
            {"value": 0.6, "extinction": 2.5, "albedo": [0.3, 0.9, 0.5], "surface": 1.0},
            {"value": 1.0, "extinction": 1.0, "albedo": [0.5, 0.8, 0.9], "surface": 0.4},
        ]
    }
}


@pytest.mark.parametrize("classification", ["pre", "post"])
@pytest.mark.parametrize("mode", ["direct", "full"])
def test_surface_shading_matches_the_oracle(classification, mode):
    """Blinn-Phong on the scalar gradient, blended by the transfer function's S."""
    scene = scenes.load(TINY).with_(SURFACE_TF)
    kw = dict(
        mode=mode,
        classification=classification,
        slices=9,
        light_resolution=16,
        blinn_phong=(0.05, 0.8, 0.5, 12.0),
    )
    glsl = approx.render(scene, **kw).pixels
    oracle = kniss_numpy.render(scene, **kw)
    plain = kniss_numpy.render(scene, **kw, surface=False)
    assert np.abs(oracle - plain).max() > 0.05 * np.abs(plain).max()  # shading matters here
    assert np.abs(glsl - oracle).max() <= 2e-5 * np.abs(oracle).max()


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("setting", SETTINGS)
def test_glsl_matches_the_numpy_slicing_oracle(variant, setting):
    """The shader does what the paper says: the same discrete algorithm, to float32 precision."""
    scene = scenes.load(TINY).with_(VARIANTS[variant])
    kw = dict(SETTINGS[setting], slices=9, light_resolution=16, blur_taps=5, blur_radius=0.3)
    glsl = approx.render(scene, **kw).pixels
    oracle = kniss_numpy.render(scene, **kw)
    assert oracle.max() > 0.01
    # float32 arithmetic over 9 slices and a few exp() calls: ~1e-6 of the largest value.
    assert np.abs(glsl - oracle).max() <= 2e-5 * np.abs(oracle).max()


def test_post_classification_differs_from_pre_as_the_oracle_says():
    """Interpolate-then-classify and classify-then-interpolate give different images; the
    shader's difference is the oracle's difference, to float32 rounding."""
    scene = scenes.load(TINY)
    kw = dict(mode="direct", slices=9, light_resolution=16)
    pre = approx.render(scene, **kw)
    post = approx.render(scene, **kw, classification="post")
    oracle = {c: kniss_numpy.render(scene, **kw, classification=c) for c in ("pre", "post")}
    expected = oracle["post"] - oracle["pre"]
    assert np.abs(expected).max() > 0.05 * np.abs(oracle["pre"]).max()  # a real difference
    assert np.abs((post.pixels - pre.pixels) - expected).max() <= 4e-5 * np.abs(oracle["pre"]).max()
    assert post.meta["classification"] == "post" and pre.meta["classification"] == "pre"


@pytest.mark.parametrize("mode", ["direct", "full"])
def test_empty_space_skipping_is_exact_when_the_sides_are_not_multiples_of_the_brick(
    mode, monkeypatch
):
    """A 21 × 13 × 27 grid ([z, y, x]; bricks of 8 voxels do not tile it) with a blob near one
    corner: the occupancy texture's ceil(N/8) texels must be read where brick k really lies,
    voxels 8k … 8k + 7 — skipping changes nothing against a frame that skips nothing. (Read
    without the per-axis scale, brick k was looked up up to ~5 voxels away on the cumulus.)"""
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in (21, 13, 27)), indexing="ij")
    values = np.clip(1.0 - ((x - 0.38) ** 2 + y**2 + z**2) / 0.08, 0.0, None)  # x voxels 14–22
    points = [dict(p) for p in TINY["transfer"]["points"]]
    points[0]["extinction"] = 0.0  # empty where the value is 0
    scene = scenes.load(TINY).with_(
        {
            "volume": {"source": values.astype(np.float32), "extent": [1.35, 0.65, 1.05]},
            "transfer": {"points": points},
        }
    )
    kw = dict(mode=mode, slices=40, light_resolution=48)
    with approx.Renderer(scene) as r:
        skipping = r.render(scene, **kw).pixels
    monkeypatch.setattr(
        approx.resources, "occupied_blocks", lambda lo, hi, table: np.full(lo.shape, 255, np.uint8)
    )
    with approx.Renderer(scene) as r:
        everything = r.render(scene, **kw).pixels
    assert everything.max() > 0.0
    assert np.abs(skipping - everything).max() <= 1e-6 * everything.max()


@pytest.mark.parametrize("classification", ["pre", "post"])
def test_empty_space_skipping_keeps_what_interpolation_reaches_across_brick_faces(classification):
    """A step from 0 to 1 on a brick face (x voxel 15 | 16 of 24, 8³ bricks) under a transfer
    function that is zero at both values and peaks at 0.5: no brick's own voxels give σt > 0,
    yet post-classification interpolates through the peak along the face; the skipping must
    keep those samples (brick ranges over one voxel more on each side). The oracle skips
    nothing."""
    values = np.zeros((24, 24, 24), np.float32)
    values[:, :, 16:] = 1.0
    scene = scenes.load(TINY).with_(
        {
            "volume": {"source": values, "extent": [1.2, 1.2, 1.2], "normalize": "none"},
            "transfer": {
                "points": [
                    {"value": 0.0, "extinction": 0.0, "albedo": 0.9},
                    {"value": 0.5, "extinction": 6.0, "albedo": 0.9},
                    {"value": 1.0, "extinction": 0.0, "albedo": 0.9},
                ]
            },
        }
    )
    kw = dict(mode="direct", classification=classification, slices=24, light_resolution=32)
    glsl = approx.render(scene, **kw).pixels
    oracle = kniss_numpy.render(scene, **kw)
    if classification == "post":
        assert oracle.max() > 0.01  # the face glows
    else:
        assert oracle.max() == 0.0  # classified voxels are all empty
    assert np.abs(glsl - oracle).max() <= 2e-5 * max(np.abs(oracle).max(), 1e-6)
    lo, hi = brick_ranges(values)
    assert lo[0, 0, 1] == 0.0 and hi[0, 0, 1] == 1.0  # brick x 8..15 reaches voxel 16
    assert lo[0, 0, 0] == hi[0, 0, 0] == 0.0  # brick x 0..7 reaches voxel 8 only


def _depth_ramp_box(sigma_t, albedo, g, direction, n=8):
    """Cube [−1,1]³ of constant σt and albedo whose scalar grows with depth along −z (its
    gradient points away from an eye on +z: the normal n = −∇v/|∇v| = +z), HG phase g,
    irradiance 3, seen orthographically along −z."""
    ramp = 1.0 - (np.arange(n) + 0.5) / n  # v[z]: z index 0 at world z = −1
    values = np.broadcast_to(ramp[:, None, None], (n, n, n)).astype(np.float32)
    point = {"extinction": sigma_t, "albedo": [albedo] * 3, "surface": 0.0}
    return scenes.load(
        {
            "name": "ramp",
            "volume": {"source": values, "extent": [2.0, 2.0, 2.0], "normalize": "none"},
            "transfer": {"points": [{"value": 0.0, **point}, {"value": 1.0, **point}]},
            "medium": {"density_scale": 1.0, "phase": {"type": "hg", "g": g}},
            "light": {"type": "directional", "direction": list(direction), "irradiance": [3.0] * 3},
            "camera": {
                "type": "orthographic",
                "origin": [0, 0, 4],
                "target": [0, 0, 0],
                "height": 2.4,
                "resolution": [12, 12],
            },
        }
    )


def test_unlit_and_gradient_modes_are_the_closed_form_of_a_shaded_emitting_slab():
    """Without shadows every sample emits ϖ E p(θ): along a chord ℓ = 2 the slices sum to
    ϖ p E (1 − e^{−σt ℓ}) exactly (each slice's α = 1 − e^{−σt d}); gradient-only shading
    multiplies it by Blinn-Phong with the ramp's normal n = +z, light l, half vector h:
    k_a + k_d (n·l) + k_s (n·h)^m."""
    sigma_t, albedo, g, E = 0.7, 0.8, 0.3, 3.0
    to_light = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    scene = _depth_ramp_box(sigma_t, albedo, g, -to_light)
    ka, kd, ks, m = 0.05, 0.8, 0.5, 12.0
    normal, to_eye = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])
    half = (to_light + to_eye) / np.linalg.norm(to_light + to_eye)
    shading = ka + kd * normal @ to_light + ks * (normal @ half) ** m
    unlit = albedo * hg(g, -to_light @ to_eye) * E * (1 - math.exp(-2 * sigma_t))
    inside = (slice(2, 10), slice(2, 10))
    got = {
        mode: approx.render(scene, mode=mode, slices=16, blinn_phong=(ka, kd, ks, m)).pixels
        for mode in ("unlit", "gradient")
    }
    assert shading == pytest.approx(0.05 + 0.8 / math.sqrt(2) + 0.5 * math.cos(math.pi / 8) ** 12)
    # float32 over 16 slices: a few ulps of the sum
    assert np.allclose(got["unlit"][inside], unlit, rtol=1e-5)
    assert np.allclose(got["gradient"][inside], shading * unlit, rtol=1e-5)
    assert np.all(got["gradient"][0] == 0.0)  # rays that miss the box


def test_transmittance_of_a_homogeneous_box_is_beer_lambert():
    scene = homogeneous(density=0.8)
    image = approx.render(scene, mode="transmittance", slices=64)
    inside = image.pixels[4:36, 4:36]
    assert np.allclose(inside, math.exp(-0.8 * 2.0), rtol=0.002)
    assert np.all(image.pixels[:3] == 1.0)


def _errors_over_slices(
    scene, exact, mask, slices=(32, 64, 128, 256, 512), mode="direct", channel=0, **kw
):
    errors = []
    for n in slices:
        img = approx.render(scene, mode=mode, slices=n, **kw).pixels[..., channel]
        errors.append(float(np.mean(np.abs(img[mask] - exact[mask])) / np.mean(exact[mask])))
    return errors


def assert_converges(errors, finest=0.01):
    # Each doubling of the slices must cut the error (first-order scheme: about in half).
    assert all(b < 0.8 * a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] <= finest, errors


def assert_slab_is_more_accurate(exact, front, within, slices, counts=(32, 64, 128, 256, 512)):
    # slab = "exact" integrates the light across each slice's own slab: no first-order term
    # (a homogeneous slab is exact; what is left is the light buffer's and the volume's
    # interpolation, a floor near 0.2 % that 512 slices reach), at least 3× below the
    # light-side plane's error at 32–256 slices
    assert all(e <= f / 3 for e, f in zip(exact[:4], front[:4])), (exact, front)
    assert exact[counts.index(slices)] <= within, exact


def test_direct_mode_converges_to_the_cube_lit_at_90_degrees():
    scene = scenes.load("cube-side-lit").with_({"camera.resolution": [48, 48]})
    y = 1.2 - (np.arange(48) + 0.5) * 2.4 / 48  # pixel-centre heights
    exact = np.repeat(cube_side_lit_point(1.0, 0.8, 1 / (4 * math.pi), 3.0, y)[:, None], 48, 1)
    mask = np.zeros((48, 48), bool)
    mask[6:42, 6:42] = True
    front = _errors_over_slices(scene, exact, mask, slab="front")
    assert_converges(front)
    assert_slab_is_more_accurate(_errors_over_slices(scene, exact, mask), front, 0.01, 128)


def test_supersampling_integrates_the_pixel_footprint_like_the_reference():
    """k×k samples per pixel, box-averaged, converge to the closed form averaged over each
    pixel row (Mitsuba's box filter); one sample per pixel misses the rows that straddle the
    cube's top face by their whole partial coverage."""
    rows = 32
    scene = scenes.load("cube-side-lit").with_({"camera.resolution": [rows, rows]})
    exact = cube_side_lit_rows(1.0, 0.8, 1 / (4 * math.pi), 3.0, pixel_edges(2.4, rows))
    columns = slice(8, 24)  # wholly inside the cube in x
    edge = [j for j, (y0, y1) in enumerate(pixel_edges(2.4, rows)) if y0 < 1.0 < y1]
    errors = {}
    for k in (1, 2, 8):
        image = approx.render(scene, mode="direct", slices=256, supersample=k).pixels[:, columns, 0]
        errors[k] = float(np.abs(image[edge].mean(axis=1) - exact[edge]).max() / exact.max())
    assert errors[1] > 0.1  # the straddling row is badly wrong
    # the partial row's coverage is resolved to 1/k of a pixel: error ≈ errors[1] / k
    assert all(errors[k] <= 1.5 * errors[1] / k for k in (2, 8)), errors


def _sphere(light_direction, g=0.5):
    return homogeneous(
        "procedural:sphere",
        density=1.5,
        albedo=0.9,
        resolution=32,
        radius=0.8,
        phase={"type": "hg", "g": g},
        light={"type": "directional", "direction": light_direction, "irradiance": 2.0},
        camera={
            "type": "orthographic",
            "origin": [0, 0, 4],
            "target": [0, 0, 0],
            "height": 2.2,
            "resolution": [32, 32],
        },
    )


def _tau_at_pixel_centres(scene, n=32, height=2.2):
    c = (np.arange(n) + 0.5) / n * height - height / 2
    X, Y = np.meshgrid(c, -c)
    return optical_depth(scene.optical().sigma_t, scene.volume.extent, X, Y, 1024)


def test_direct_mode_converges_for_the_back_lit_sphere():
    """L = ϖ p(0) E τ e^{−τ} (light along the view axis, toward the eye)."""
    scene = _sphere([0, 0, 1])
    tau = _tau_at_pixel_centres(scene)
    exact = 0.9 * hg(0.5, 1.0) * 2.0 * tau * np.exp(-tau)
    front = _errors_over_slices(scene, exact, tau > 0.3, slab="front")
    assert_converges(front)
    assert_slab_is_more_accurate(_errors_over_slices(scene, exact, tau > 0.3), front, 0.003, 32)


def test_direct_mode_converges_for_the_front_lit_sphere():
    """L = ϖ p(π) E (1 − e^{−2τ}) / 2 (light along the view axis, away from the eye)."""
    scene = _sphere([0, 0, -1])
    tau = _tau_at_pixel_centres(scene)
    exact = 0.9 * hg(0.5, -1.0) * 2.0 * (1 - np.exp(-2 * tau)) / 2
    front = _errors_over_slices(scene, exact, tau > 0.3, slab="front")
    assert_converges(front)
    assert_slab_is_more_accurate(_errors_over_slices(scene, exact, tau > 0.3), front, 0.003, 32)


@pytest.mark.parametrize("channel", [0, 2])
def test_the_papers_unblurred_indirect_term_converges_to_its_closed_form(channel):
    """Without the blur, the paper's Tᵢ is the transmittance of an extinction cσt (c its
    indirect colour per channel), seen isotropically: for the back-lit sphere (light along the
    view axis, toward the eye), L_i = ϖE/(4π) · e^{−τ}(e^{(1−c)τ} − 1)/(1 − c). Like the direct
    light, ``slab = "exact"`` integrates it across each slice's own slab."""
    colour = [0.5, 1.0, 2.5]
    scene = _sphere([0, 0, 1])
    points = [{**p, "indirect": colour} for p in scene.to_dict()["transfer"]["points"]]
    scene = scene.with_({"transfer.points": points})
    tau = _tau_at_pixel_centres(scene)
    c = colour[channel]
    exact = 0.9 * INV_4PI * 2.0 * np.exp(-tau) * np.expm1((1 - c) * tau) / (1 - c)
    kw = {"mode": "indirect", "channel": channel, "blur_radius": 0.0}
    front = _errors_over_slices(scene, exact, tau > 0.3, slab="front", **kw)
    assert_converges(front)
    exact_slab = _errors_over_slices(scene, exact, tau > 0.3, **kw)
    assert_slab_is_more_accurate(exact_slab, front, 0.003, 32)


def test_front_and_back_lit_paths_agree_on_a_flip_symmetric_configuration():
    """A thin slab (each eye ray meets one slice), mirror-symmetric in z, light ⊥ view: the
    'under' path (h = v + l) and the 'over' path (h = l − v) sample mirrored points with the
    same light, so the images agree to float32 rounding. With the light-side plane's light
    (``slab = "front"``): ``exact`` integrates each path's own slab — the eye entering it on
    the light's side or the other — which differ where the medium does not fill the slab."""
    pattern = np.random.default_rng(5).random((1, 24, 24)).astype(np.float32)
    volume = np.repeat(pattern, 4, axis=0)  # constant along z
    scene = scenes.load(
        {
            **TINY,
            "volume": {"source": volume, "extent": [2.0, 2.0, 0.02]},
            "light": {"type": "directional", "direction": [0, -1, 0], "irradiance": 3.0},
            "camera": {
                "type": "orthographic",
                "origin": [0, 0, 4],
                "target": [0, 0, 0],
                "height": 2.2,
                "resolution": [32, 32],
            },
        }
    )
    front = approx.render(scene, mode="direct", slices=48, half_angle="front", slab="front")
    back = approx.render(scene, mode="direct", slices=48, half_angle="back", slab="front")
    assert front.meta["compositing"].startswith("under") and back.meta["compositing"].startswith(
        "over"
    )
    assert front.pixels.max() > 0.01
    # float32 rounding of mirrored light-buffer coordinates: ~1e-5 of the peak (slicing
    # differences would be ~1e-2)
    assert np.abs(front.pixels - back.pixels).max() <= 5e-5 * front.pixels.max()


def test_point_light_irradiance_falls_as_one_over_r_squared():
    """A thin front-lit slab: the centre pixel's radiance × r² is the same at r = 1.5 and 3."""
    values = []
    for r in (1.5, 3.0):
        scene = homogeneous(
            density=2.0,
            extent=(2.0, 2.0, 0.02),
            light={"type": "point", "position": [0, 0, r], "intensity": 10.0},
            camera={
                "type": "orthographic",
                "origin": [0, 0, 5],
                "target": [0, 0, 0],
                "height": 2.2,
                "resolution": [33, 33],
            },
        )
        image = approx.render(scene, mode="direct", slices=64)
        values.append(float(image.pixels[16, 16, 0]) * r * r)
    # the slab's half-thickness 0.01 changes 1/r² by < 1.4 % at r = 1.5
    assert values[0] == pytest.approx(values[1], rel=0.015)
    assert values[0] > 0


def test_renderer_reuses_the_uploaded_volume_across_frames():
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [24, 24]})
    with approx.Renderer(scene, slices=32) as r:
        first = r.render()
        texture = r.gl["values"]
        moved = scene.with_(
            {"light.direction": [1.0, -0.2, 0.0], "medium.phase": {"type": "hg", "g": 0.3}}
        )
        second = r.render(moved, mode="direct")
        assert r.gl["values"] is texture
        recoloured = moved.with_(
            {
                "transfer.points": [
                    {"value": 0.0, "extinction": 0.0, "albedo": 0.5},
                    {"value": 1.0, "extinction": 2.0, "albedo": 0.5},
                ]
            }
        )
        third = r.render(recoloured)
        assert r.gl["values"] is texture
    assert np.array_equal(second.pixels, approx.render(moved, slices=32, mode="direct").pixels)
    assert np.array_equal(third.pixels, approx.render(recoloured, slices=32).pixels)
    assert not np.array_equal(first.pixels, second.pixels)


def test_same_settings_give_bit_identical_images():
    scene = scenes.load("cloud-procedural").with_(
        {"camera.resolution": [32, 32], "volume.resolution": 32}
    )
    a = approx.render(scene, slices=64)
    b = approx.render(scene, slices=64)
    assert a.pixels.tobytes() == b.pixels.tobytes()
    assert a.meta["settings"]["slices"] == 64 and a.meta["gl"]["renderer"]


def test_float16_buffers_stay_close_to_float32():
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [32, 32]})
    f32 = approx.render(scene, slices=128).pixels
    f16 = approx.render(scene, slices=128, precision="f16").pixels
    assert np.abs(f16 - f32).mean() <= 0.03 * f32.mean()
    assert not np.array_equal(f16, f32)


def test_perturbation_converges_to_its_baked_grid():
    """The reference renders the perturbed field through bake(); the baked grid, finer and
    finer, approaches what the shader displaces on the fly."""
    scene = scenes.load("sphere-thin").with_(
        {"camera.resolution": [32, 32], "volume.resolution": 32}
    )
    live = approx.render(
        scene, mode="transmittance", slices=128, perturb=0.04, perturb_frequency=1.0
    )
    plain = approx.render(scene, mode="transmittance", slices=128)
    moved = np.abs(live.pixels - plain.pixels).mean()
    assert moved > 0.005
    gaps = [
        np.abs(
            live.pixels
            - approx.render(
                bake(scene, 0.04, 1.0, 0, supersample=ss), mode="transmittance", slices=128
            ).pixels
        ).mean()
        for ss in (2, 4)
    ]
    assert gaps[0] <= 0.15 * moved and gaps[1] <= 0.05 * moved


@pytest.mark.parametrize(
    "settings, name",
    [
        (dict(slices=0), "slices"),
        (dict(slices=-3), "slices"),
        (dict(blur_taps=0), "blur_taps"),
        (dict(blur_taps=65), "blur_taps"),
        (dict(mode="shiny"), "mode"),
        (dict(opacity="alpha"), "opacity"),
        (dict(precision="f8"), "precision"),
        (dict(blur_radius=-1.0), "blur_radius"),
        (dict(colour=1), "colour"),
        (dict(light_resolution="big"), "light_resolution"),
        (dict(light_resolution=1), "light_resolution"),
        (dict(light_resolution=True), "light_resolution"),
    ],
)
def test_bad_settings_give_one_clear_error(settings, name):
    with pytest.raises(SettingsError) as err:
        approx.render(scenes.load("sphere-thin"), **settings)
    assert str(err.value).startswith(f"{name}: ")
    assert "\n" not in str(err.value)


def test_a_typo_in_the_scene_approx_table_fails_at_load_naming_file_and_key(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text(scenes.library()["sphere-thin"][0].read_text() + "\n[approx]\nslicez = 12\n")
    with pytest.raises(SettingsError) as err:
        scenes.load(path)
    assert f"{path}: approx.slicez: unknown setting" in str(err.value)
    with pytest.raises(SettingsError, match="sphere-thin.toml: approx.slices: must be an integer"):
        scenes.load("sphere-thin").with_({"approx": {"slices": 0}})


def test_unsupported_configurations_say_why():
    with pytest.raises(approx.UnsupportedGeometry, match="point light is inside"):
        approx.render(scenes.load("point-light-inside"), slices=8)
    env = homogeneous(light={"type": "environment", "radiance": 1.0})
    with pytest.raises(approx.UnsupportedGeometry, match="environment"):
        approx.render(env, slices=8)
    inside = homogeneous(
        camera={
            "type": "perspective",
            "origin": [0, 0, 0.5],
            "target": [0, 0, -1],
            "fov": 40.0,
            "resolution": [8, 8],
        }
    )
    with pytest.raises(approx.UnsupportedGeometry, match="camera is inside"):
        approx.render(inside, slices=8)


def test_gl_limits_are_named():
    too_long = scenes.load({**TINY, "volume": {"source": np.ones((1, 1, 2049), np.float32)}})
    with pytest.raises(approx.GLUnavailable, match="GL_MAX_3D_TEXTURE_SIZE"):
        approx.render(too_long, slices=4)


def test_missing_egl_is_one_clear_line(monkeypatch):
    import moderngl

    import approx.context as context

    def no_egl(*args, **kwargs):
        raise Exception("eglGetDisplay failed\nmore detail")

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    with pytest.raises(approx.GLUnavailable) as err:
        context.create_context()
    assert "EGL" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("scene_name", ["cloud-procedural", "sphere-forward-hg"])
def test_chunked_schedule_is_the_interleaved_algorithm(scene_name):
    """Light passes for a chunk of slices before its observer passes: the same light buffers
    reach every slice, so the image is the paper's slice-by-slice order to float32 rounding
    (the light pass's proxy polygon grows with the chunk, which moves interpolated positions
    in their last bit)."""
    scene = scenes.load(scene_name).with_({"camera.resolution": [32, 32], "volume.resolution": 32})
    interleaved = approx.render(scene, slices=40, chunk=1).pixels
    for chunk in (3, 32, 40):
        chunked = approx.render(scene, slices=40, chunk=chunk).pixels
        assert np.abs(chunked - interleaved).max() <= 2e-6 * interleaved.max()


#: An isolated blob that pokes through the box's top face, seen from above: σt > 0 on the face
#: (the case where an interpolated sample position decided box coverage by its last bit).
BLOB = {
    "name": "blob-at-the-top",
    "volume": {
        "source": "procedural:gaussian",
        "resolution": 40,
        "sigma": 0.15,
        "center": [0.35, 0.9, 0.2],
        "extent": [2.0, 2.0, 2.0],
    },
    "transfer": {
        "points": [
            {"value": 0.0, "extinction": 0.0, "albedo": 0.9},
            {"value": 0.3, "extinction": 0.0, "albedo": 0.9},
            {"value": 1.0, "extinction": 1.0, "albedo": [0.9, 0.7, 0.5]},
        ]
    },
    "medium": {"density_scale": 30.0, "phase": {"type": "hg", "g": 0.3}},
    "light": {"type": "directional", "direction": [0.5, -0.6, -0.55], "irradiance": 5.0},
    "camera": {
        "type": "perspective",
        "origin": [0.3, 2.6, 4.0],
        "target": [0, 0, 0],
        "fov": 32.0,
        "resolution": [64, 64],
    },
}


@pytest.mark.parametrize(
    "scene_name", ["cloud-procedural", "smoke-procedural", "sphere-thin", "blob"]
)
def test_tight_proxy_geometry_leaves_the_image_unchanged(scene_name):
    """Observer passes clipped to the hull of the non-empty bricks, or drawn as the slices'
    pieces in the occupied bricks: outside them σt = 0, and each sample is the pixel's eye ray
    on the slice plane whichever polygon covers the pixel, so the image is the whole-box image
    bit for bit (a gap or a doubly covered pixel between two bricks' pieces would show: the
    eye pass blends), while the hull covers less than the box."""
    scene = scenes.load(BLOB if scene_name == "blob" else scene_name).with_(
        {"camera.resolution": [48, 48]}
    )
    with approx.Renderer(scene) as r:
        box = r.frame(slices=64, tight_geometry="off")
        tight = r.frame(slices=64, tight_geometry="hull")
        bricks = r.frame(slices=64, tight_geometry="bricks")
        hull = r.occupied_hull
    assert box["pixels"].max() > 0.01
    assert np.array_equal(tight["pixels"], box["pixels"])
    assert np.array_equal(bricks["pixels"], box["pixels"])
    half = 0.5 * np.asarray(scene.volume.extent)
    assert np.all(np.abs(hull.vertices) <= half + 1e-9)  # inside the box
    if scene_name in ("smoke-procedural", "blob"):  # less than the box
        from scipy.spatial import ConvexHull

        assert ConvexHull(hull.vertices).volume < 0.9 * np.prod(2 * half)


def _indirect_over_direct(scene, **kw):
    kw = dict(kw, slices=9, light_resolution=16)
    indirect = approx.render(scene, mode="indirect", **kw).pixels
    direct = approx.render(scene, mode="direct", **kw).pixels
    return float(indirect.sum() / direct.sum()), indirect


def _scaled_albedo(factor):
    points = [dict(p, albedo=[factor * a for a in p["albedo"]]) for p in TINY["transfer"]["points"]]
    return scenes.load(TINY).with_({"transfer.points": points})


def test_scattered_indirect_light_vanishes_with_the_albedo():
    """indirect_model = scattered carries only light that has scattered (source ∝ ϖ): the
    indirect image is ∝ ϖ² (source and eye) while the direct one is ∝ ϖ, so indirect/direct
    halves with ϖ, exactly but for float32 rounding (1e-5). The paper's unscattered
    transmittance keeps the ratio fixed (the check can fail). At ϖ = 0: exactly 0."""
    for model, expected in (("scattered", 2.0), ("paper", 1.0)):
        full, _ = _indirect_over_direct(_scaled_albedo(1.0), indirect_model=model)
        half, _ = _indirect_over_direct(_scaled_albedo(0.5), indirect_model=model)
        assert full / half == pytest.approx(expected, rel=1e-5), model
    zero = approx.render(
        _scaled_albedo(0.0),
        mode="indirect",
        indirect_model="scattered",
        slices=9,
        light_resolution=16,
    ).pixels
    assert np.all(zero == 0.0)


def test_scattered_indirect_light_is_first_order_in_the_optical_depth():
    """As τ → 0 the scattered light is O(τ) against the direct term, so indirect/direct halves
    with the density: ratio(ρ)/ratio(ρ/2) = 2 (1 + O(τ)). At ρ = 0.02 × TINY's the largest
    optical depth across the box is ≈ 0.06 (σt ≤ 2.5 · 1.5 · 0.02 per unit over ≤ 2.5 units), so
    the second-order terms move the ratio by ≲ τ ≈ 6 %: tolerance 8 %. The paper's model,
    whose T_i ≈ 1 does not vanish, gives ≈ 1 (the check can fail)."""
    ratios = {}
    for model in ("scattered", "paper"):
        r = [
            _indirect_over_direct(
                scenes.load(TINY).with_({"medium.density_scale": 1.5 * f}), indirect_model=model
            )[0]
            for f in (0.02, 0.01)
        ]
        ratios[model] = r[0] / r[1]
    assert ratios["scattered"] == pytest.approx(2.0, rel=0.08)
    assert ratios["paper"] == pytest.approx(1.0, rel=0.08)


def test_octave_zero_is_the_direct_term():
    """octaves = 1 leaves only octave 0, which is exactly the direct term (same channel, same
    arithmetic; the compiler may order the sum differently: 1e-6 of the peak, ~10 float32
    ulps); more octaves add light (a > 0)."""
    scene = scenes.load(TINY)
    kw = dict(slices=9, light_resolution=16, indirect_model="octaves")
    one = approx.render(scene, octaves=1, **kw).pixels
    direct = approx.render(scene, mode="direct", **kw).pixels
    assert np.abs(one - direct).max() <= 1e-6 * direct.max()
    four = approx.render(scene, octaves=4, **kw).pixels
    assert (four - one).min() >= 0 and (four - one).sum() > 0.05 * one.sum()


def test_a_preset_fills_in_what_no_layer_sets():
    """preset = NAME: the preset's settings sit between the defaults and every explicit table
    (scene, renderer, call); an explicit setting wins; an unknown name is one clear error."""
    from scenes.settings import PRESET_NAMES, preset
    from scenes.settings import approx as merge

    assert "recommended" in PRESET_NAMES
    values = preset("recommended")
    assert values and "preset" not in values
    merged = merge({}, {"preset": "recommended"})
    assert (
        all(getattr(merged, k) == v for k, v in values.items()) and merged.preset == "recommended"
    )
    key = next(iter(values))
    mine = {"indirect_model": "paper", "indirect_scale": 7.0, "octave_a": 0.11, "blur_radius": 0.9}
    explicit = merge({key: mine.get(key, values[key])}, {"preset": "recommended"})
    assert getattr(explicit, key) == mine.get(key, values[key])
    scene = scenes.load(TINY).with_({"approx": {"preset": "recommended", "slices": 7}})
    with approx.Renderer(scene) as r:
        opts = r.settings_for(scene, {})
    assert opts.slices == 7 and all(getattr(opts, k) == v for k, v in values.items())
    with pytest.raises(SettingsError, match="preset"):
        approx.render(scene, preset="no-such-preset")


def test_brick_pieces_are_watertight_at_every_brick_size(monkeypatch):
    """The cloud (64³) drawn as its slices' pieces in 8³-voxel bricks — hundreds of shared
    edges per slice — gives the whole-box image bit for bit: no pixel is covered twice or
    missed on a brick boundary."""
    from approx import geometry

    scene = scenes.load("cloud-procedural").with_({"camera.resolution": [64, 64]})
    with approx.Renderer(scene) as r:
        box = r.frame(slices=48, tight_geometry="off")["pixels"]
        monkeypatch.setattr(geometry, "MACRO_BRICK", 8)
        bricks = r.frame(slices=48, tight_geometry="bricks")
    assert bricks["pixels"].max() > 0.01
    assert np.array_equal(bricks["pixels"], box)


class Constant(IndirectModel):
    """A toy indirect model: the light buffer's indirect channels hold a fixed fraction f of
    the direct transmittance that reached the previous slice; the eye sees them isotropically."""

    name = "constant"
    summary = "a toy: constant_fraction × the direct light, seen isotropically"
    params = {"constant_fraction": Field("number", 0.3, "the toy's fraction f", lo=0.0, hi=1.0)}
    fit = (("constant_fraction", 0.3, 1e-3, 1.0),)
    budget = ("reconstruction", "slicing", "total")
    glsl = Path(__file__).with_name("indirect_constant.glsl")

    @classmethod
    def gl_uniforms(cls, settings, phase):
        return {"u_constant_fraction": float(settings.constant_fraction)}


CONSTANT_ORACLE = kniss_numpy.Oracle(
    light=lambda blurred, prev, sigma_t, dl, albedo, indirect, m: np.repeat(
        m.constant_fraction * prev[..., 3:4], 3, axis=-1
    ),
    eye=lambda channels, albedo, cos_theta, m: channels * INV_4PI,
)


@pytest.fixture
def constant_model():
    """The toy registered from outside the package (class, GLSL file, oracle), then removed."""
    register(Constant)
    kniss_numpy.ORACLES["constant"] = CONSTANT_ORACLE
    try:
        yield Constant
    finally:
        unregister("constant")
        del kniss_numpy.ORACLES["constant"]


def test_an_indirect_model_registered_from_outside_renders_as_its_oracle(constant_model):
    """One class, one GLSL file and one oracle function make a model: a scene's [approx] table
    names it and its own setting at load, the fit and the budget see it, and the shader does
    what its oracle says, to the oracle tests' float32 tolerance."""
    from reports.measures import budget
    from reports.studies import fit

    scene = scenes.load(
        {**TINY, "approx": {"indirect_model": "constant", "constant_fraction": 0.4}}
    )
    assert (
        fit.PARAMETERS["constant"] == Constant.fit and budget.APPLIES["constant"] == Constant.budget
    )
    kw = dict(slices=9, light_resolution=16, blur_taps=5, blur_radius=0.3)
    glsl = approx.render(scene, **kw).pixels
    assert approx.render(scene, **kw).meta["settings"]["constant_fraction"] == 0.4
    oracle = kniss_numpy.render(scene, indirect_model="constant", constant_fraction=0.4, **kw)
    direct = kniss_numpy.render(scene, mode="direct", **kw)
    assert (oracle - direct).min() >= 0 and (oracle - direct).sum() > 0.05 * direct.sum()
    assert np.abs(glsl - oracle).max() <= 2e-5 * np.abs(oracle).max()


def test_an_unregistered_indirect_model_is_refused_at_load(constant_model):
    unregister("constant")
    try:
        with pytest.raises(SettingsError, match="indirect_model: must be one of"):
            scenes.load({**TINY, "approx": {"indirect_model": "constant"}})
        with pytest.raises(SettingsError, match="constant_fraction: unknown setting"):
            approx.render(TINY, constant_fraction=0.4)
    finally:
        register(Constant)


def test_check_refuses_what_the_renderer_refuses_without_gl():
    """approx.check runs the frame's refusals on the CPU: the same errors, the same words."""
    approx.check(scenes.load(TINY), {"slices": 9})
    env = homogeneous(light={"type": "environment", "radiance": 1.0})
    approx.check(env, {"mode": "transmittance"})
    for scene, match in (
        (scenes.load("point-light-inside"), "point light is inside"),
        (env, "environment"),
    ):
        with pytest.raises(approx.UnsupportedGeometry, match=match):
            approx.check(scene, {"slices": 8})
