"""The auto settings (``slices``, ``light_resolution``, ``field_resolution`` = "auto",
approx/auto.py): what they
resolve to, that outputs record it, and that the opacity correction keeps an image independent
of the count where the medium is piecewise constant."""

import math

import numpy as np
import pytest

import approx
import scenes
from approx import auto


def _settings(scene, settings=None):
    table = scenes.settings.validate(scenes.settings.APPROX, settings or {})
    return approx.support.settings_for(scene, table)


def _view(scene, direction, light=None):
    """``scene`` seen orthographically along ``direction`` with the light along it too (so the
    half vector is ``direction``)."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    return scene.with_(
        {
            "camera": {
                "type": "orthographic",
                "origin": list(-4.0 * d),
                "target": [0.0, 0.0, 0.0],
                "up": [0.0, 1.0, 0.0] if abs(d[1]) < 0.9 else [1.0, 0.0, 0.0],
                "height": 4.0,
                "resolution": [16, 16],
            },
            "light": {"type": "directional", "direction": list(light if light else d)},
        }
    )


@pytest.mark.parametrize(
    "direction, crossed",
    [((0, 0, 1), 64), ((1, 0, 0), 64), ((1, 1, 1), 3 * 64), ((1, 1, 0), 2 * 64)],
)
def test_auto_slices_count_the_voxel_layers_along_the_slice_axis(direction, crossed):
    """A 64³ grid over a 2-unit cube: along an axis the slice axis crosses 64 voxel layers,
    along a face diagonal 2 × 64 (span 2√2, rate √2 · 32 per unit), along the body diagonal
    3 × 64; "auto" takes SLICES_PER_VOXEL of them, and meta records the count."""
    scene = _view(scenes.load("sphere-thin"), direction)
    expected = max(auto.SLICES_AUTO_RANGE[0], math.ceil(auto.SLICES_PER_VOXEL * crossed))
    settings = _settings(scene)
    assert settings.slices == expected
    assert auto.voxels_along(
        np.asarray(direction) / np.linalg.norm(direction), (64,) * 3, (2,) * 3
    ) == (pytest.approx(crossed))
    image = approx.render(scene, mode="transmittance")
    assert image.meta["settings"]["slices"] == expected
    assert approx.render(scene, mode="transmittance", slices=37).meta["settings"]["slices"] == 37


def test_auto_slices_follow_the_grid_not_the_box():
    """The same box and view at 8× the voxels per side take 8× the slices, up to the cap."""
    low = _view(scenes.load("cube-front-lit").with_({"volume.resolution": 32}), (0, 0, 1))
    high = _view(scenes.load("cube-front-lit").with_({"volume.resolution": 256}), (0, 0, 1))
    assert _settings(low).slices == auto.SLICES_AUTO_RANGE[0]  # 16 → floor
    assert _settings(high).slices == math.ceil(auto.SLICES_PER_VOXEL * 256)
    assert (
        auto.slices_for("auto", np.ones(3) / math.sqrt(3), (1024,) * 3, (2.0,) * 3)
        == (auto.SLICES_AUTO_RANGE[1])
    )


def _rays(scene) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel-centre eye ray's length inside the box (world units, a ray–slab test) and
    its cosine to the view axis."""
    cam = scene.camera
    r, u, f = cam.basis()
    w, h = cam.resolution
    t = math.tan(math.radians(cam.fov) / 2.0)
    x = ((np.arange(w) + 0.5) / w * 2.0 - 1.0) * t * w / h
    y = (1.0 - (np.arange(h) + 0.5) / h * 2.0) * t
    d = f + x[None, :, None] * r + y[:, None, None] * u
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.asarray(cam.origin, dtype=float)
    half = 0.5 * np.asarray(scene.volume.extent)
    with np.errstate(divide="ignore"):
        t0, t1 = (-half - o) / d, (half - o) / d
    near = np.minimum(t0, t1).max(axis=-1)
    far = np.maximum(t0, t1).min(axis=-1)
    return np.clip(far - near, 0.0, None), d @ f


@pytest.mark.parametrize("slices", ["auto", 37, 96, 256])
def test_opacity_correction_keeps_transmittance_exact_at_every_count(slices):
    """Kniss et al. 2003's opacity correction (physical α = 1 − exp(−σt Δs), Δs = d / cos the
    distance an eye ray travels between slices d apart): through the homogeneous cube seen
    with a 90° field of view, T = exp(−σt × chord) at every slice count — up to where the box's
    faces cut a slab, which moves each end of the chord by at most Δs / 2 — and without bias.
    The paper's one α per slice, 1 − exp(−σt d), makes T = exp(−σt chord cos) instead: wrong
    off the axis, whatever the count."""
    scene = scenes.load("cube-front-lit").with_(
        {"camera.resolution": [48, 48], "camera.fov": 90.0, "camera.origin": [0.3, 0.2, 1.5]}
    )
    sigma = 1.5  # density_scale × extinction
    chord, cos = _rays(scene)
    image = approx.render(scene, mode="transmittance", slices=slices)
    n = image.meta["settings"]["slices"]
    spacing = float(np.ptp(approx.geometry.box_corners((2.0,) * 3) @ scene.camera.forward)) / n
    inside = chord > 0.5
    exact = np.exp(-sigma * chord)
    t = image.pixels[..., 0].astype(np.float64)
    bound = sigma * spacing / cos * np.maximum(t, exact) + 2e-3
    assert (np.abs(t - exact) <= bound)[inside].mean() > 0.99, slices
    assert abs(float((t - exact)[inside].mean())) < 2e-3, slices
    assert image.meta["settings"]["opacity"] == "physical"
    paper = approx.render(scene, mode="transmittance", slices=slices, opacity="paper")
    t_paper = paper.pixels[..., 0].astype(np.float64)
    oblique = inside & (cos < 0.85)
    predicted = np.exp(-sigma * chord * cos)
    assert np.mean(np.abs(t_paper - predicted)[oblique]) < 0.5 * np.mean(
        np.abs(t_paper - exact)[oblique]
    )
    assert float((t_paper - exact)[oblique].mean()) > 0.02


def test_auto_light_resolution_resolves_voxels_slices_and_the_blur():
    """The light buffer's auto side is the largest of one texel per voxel across the light's
    view of the box, one per slice spacing, and one per blur radius of one slice; the 128 floor;
    an int fixes it; outputs record it."""
    scene = _view(scenes.load("sphere-thin"), (0, 0, 1))  # 64³, light along z: footprint 2
    settings = _settings(scene, {"slices": 256, "blur_radius": 0.0})
    assert settings.light_resolution == 16 * math.ceil(2.0 / (2.0 / 256) / 16)  # per slice: 256
    settings = _settings(scene, {"slices": 64, "blur_radius": 0.0})
    assert settings.light_resolution == 128  # 64 per voxel, 64 per slice → the floor
    blurred = _settings(scene, {"slices": 64, "blur_radius": 0.01})
    assert 16 * math.ceil(2.0 / (0.01 / 8) / 16) > auto.LIGHT_AUTO_RANGE[1]  # 1600 texels …
    assert blurred.light_resolution == auto.LIGHT_AUTO_RANGE[1]  # … capped at 1024
    direct = _settings(scene, {"slices": 64, "blur_radius": 0.01, "mode": "direct"})
    assert direct.light_resolution == 128  # no blur in the direct term
    fixed = _settings(scene, {"light_resolution": 96})
    assert fixed.light_resolution == 96
    image = approx.render(scene, slices=64, blur_radius=0.0)
    assert image.meta["settings"]["light_resolution"] == 128


def test_auto_field_resolution_follows_the_longest_side():
    """The learned field's auto side: half a cell per voxel of the volume's longest side, up to
    a multiple of 16, within 32–128, whatever the box; an int fixes it; outputs record it."""
    rng = np.random.default_rng(3)
    for shape, expected in [((32, 32, 32), 32), ((200, 40, 40), 112), ((130, 256, 9), 128)]:
        values = rng.random(shape).astype(np.float32)
        scene = scenes.load("cloud-procedural").with_(
            {"volume": {"source": values, "extent": [2.0, 1.0, 0.5]}}
        )
        assert _settings(scene).field_resolution == expected
        assert _settings(scene, {"field_resolution": 12}).field_resolution == 12
    scene = scenes.load("cloud-procedural").with_({"camera.resolution": [16, 16]})
    image = approx.render(scene, slices=8, indirect_model="learned")
    assert image.meta["settings"]["field_resolution"] == 32  # 64³ voxels: half is 32
    assert image.meta["field"]["resolution"] == 32


def test_a_frames_recorded_settings_reproduce_it_bit_for_bit():
    """``meta["settings"]`` holds every setting resolved (the auto slice count and light
    buffer included; settings left unset, such as ``learned_weights``, as None): handed back,
    they validate and draw the same image."""
    scene = scenes.load("cloud-procedural").with_({"camera.resolution": [32, 32]})
    with approx.Renderer(scene) as r:
        first = r.render(scene)
        settings = dict(first.meta["settings"])
        assert isinstance(settings["slices"], int) and settings["learned_weights"] is None
        again = r.render(scene, **settings)
    assert np.array_equal(first.pixels, again.pixels)
