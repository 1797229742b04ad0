"""``vl_volpath`` with local majorants (``majorant_brick``): delta tracking and ratio
tracking over a grid of per-brick maximum σt, walked with a 3D DDA.

The grid must bound the trilinear field (checked against an independent numpy trilinear
sampler), and the images must agree with Mitsuba's ``volpath`` (global majorant) within noise:
per-pixel Z-tests as in tests/test_integrator.py (independent seeds, Bonferroni on t_{K−1}
with α = 1e-3, |mean z| < 5/√N), on the procedural cloud and, where the datasets are present,
on the two dense CT scenes.
"""

import math

import numpy as np
import pytest
from closed_forms import homogeneous
from test_integrator import SMALL, K, signal_to_noise, z_test
from test_reference import assert_within_noise

import reference
import scenes
from reference import integrators as vl
from scenes.sampling import sample_trilinear


def test_brick_majorants_bound_the_trilinear_field():
    rng = np.random.default_rng(3)
    grid = rng.random((13, 9, 20)) ** 4 * (rng.random((13, 9, 20)) < 0.3)
    grid[:, :, :4] = 0.0  # empty bricks
    p = rng.random((200_000, 3))
    field = sample_trilinear(grid, p)
    n = np.array([20, 9, 13])  # x, y, z
    for brick in (1, 2, 4, 5, 16, 64):
        hi = vl.brick_majorants(grid, brick)
        lo = vl.brick_majorants(grid, brick, minimum=True)
        assert hi.shape == tuple(-(-np.array([13, 9, 20]) // brick))
        b = np.minimum((p * n // brick).astype(int), np.array(hi.shape[::-1]) - 1)
        at_hi, at_lo = hi[b[:, 2], b[:, 1], b[:, 0]], lo[b[:, 2], b[:, 1], b[:, 0]]
        assert np.all(field <= at_hi * (1 + 1e-12))
        assert np.all(field >= at_lo * (1 - 1e-12))
        if brick <= 2:  # tight enough to see the empty bricks
            assert np.any(hi == 0.0)
    assert vl.brick_majorants(grid, 64).item() == grid.max()
    assert np.allclose(
        vl.brick_majorants(grid, 1, scale=2.0)[1:-1, 1:-1, 1:-1],
        2
        * np.max(
            [
                grid[1 + dz : 12 + dz, 1 + dy : 8 + dy, 1 + dx : 19 + dx]
                for dz in (-1, 0, 1)
                for dy in (-1, 0, 1)
                for dx in (-1, 0, 1)
            ],
            axis=0,
        ),
    )


def test_majorant_brick_option():
    assert vl.check_options({"majorant_brick": 8})["majorant_brick"] == 8
    assert "majorant_brick" not in vl.check_options({"majorant_brick": 0})  # = absent
    for bad in (-1, 2.5, True, "8", 10_000):
        with pytest.raises(ValueError, match="majorant_brick"):
            vl.check_options({"majorant_brick": bad})
    assert "majorant_transmittance" not in vl.check_options({"majorant_transmittance": "ratio"})
    assert (
        vl.check_options({"majorant_transmittance": "residual"})["majorant_transmittance"]
        == "residual"
    )
    with pytest.raises(ValueError, match="majorant_transmittance"):
        vl.check_options({"majorant_transmittance": "delta"})
    scene = homogeneous(albedo=0.7).with_({"camera.resolution": [8, 8]})
    a = reference.render(scene, "single", spp=4, seeds=2, integrator="vl_volpath")
    b = reference.render(
        scene,
        "single",
        spp=4,
        seeds=2,
        integrator="vl_volpath",
        integrator_options={"majorant_brick": 4},
    )
    assert b.meta["integrator_options"]["majorant_brick"] == 4
    assert "majorant_brick" not in a.meta["integrator_options"]
    assert a.meta["cache_key"] != b.meta["cache_key"]


@pytest.mark.parametrize("brick", [1, 64])
def test_majorant_transmittance_is_beer_lambert(brick):
    """A homogeneous cube: one brick per voxel (many DDA steps) and one brick for all."""
    scene = homogeneous(density=0.5)
    image = reference.render(
        scene,
        "transmittance",
        spp=512,
        seeds=8,
        cache=False,
        integrator="vl_volpath",
        integrator_options={"majorant_brick": brick},
    )
    exact = np.ones((40, 40))
    exact[4:36, 4:36] = math.exp(-0.5 * 2.0)
    assert_within_noise(image, exact)
    assert np.all(image.pixels[:4] == 1.0)


@pytest.mark.parametrize("tracking", ["ratio", "residual"])
def test_majorant_single_scattering_matches_the_closed_form(tracking):
    """Cube side-lit along −y, seen along −z (90°): next-event transmittance through a
    homogeneous medium, where the residual tracker's control is exact (no look-ups at all)."""
    from closed_forms import cube_side_lit_rows, pixel_edges

    sigma_t, albedo, E = 1.5, 0.8, 2.0
    scene = homogeneous(
        density=sigma_t,
        albedo=albedo,
        light={"type": "directional", "direction": [0, -1, 0], "irradiance": E},
    )
    image = reference.render(
        scene,
        "single",
        spp=512,
        seeds=8,
        cache=False,
        integrator="vl_volpath",
        integrator_options={"majorant_brick": 4, "majorant_transmittance": tracking},
    )
    rows = cube_side_lit_rows(sigma_t, albedo, 1 / (4 * math.pi), E, pixel_edges(2.5, 40))
    exact = np.repeat(rows[:, None], 40, axis=1)
    mask = np.zeros((40, 40), bool)
    mask[4:36, 4:36] = True
    assert_within_noise(image, exact, mask)


@pytest.mark.parametrize("brick,tracking", [(2, "ratio"), (8, "ratio"), (8, "residual")])
def test_majorants_agree_with_volpath_on_the_cloud(brick, tracking):
    scene = scenes.load("cloud-procedural").with_(SMALL)
    kw = dict(spp=K * 8, seeds=K, cache=False)
    options = {"majorant_brick": brick, "majorant_transmittance": tracking}
    mine = reference.render_modes(
        scene,
        ["transmittance", "single", "multiple"],
        integrator="vl_volpath",
        integrator_options=options,
        seed=1,
        **kw,
    )
    theirs = reference.render_modes(
        scene, ["transmittance", "single", "multiple"], integrator="volpath", seed=0, **kw
    )
    for mode in ("transmittance", "single", "multiple"):
        if mode != "transmittance":
            assert signal_to_noise(theirs[mode]) > 50
        z_test(mine[mode], theirs[mode], f"cloud brick {brick} {tracking} {mode}")


@pytest.mark.parametrize("name", ["point-light-inside", "sphere-forward-hg", "smoke-procedural"])
def test_the_default_integrator_agrees_with_volpath(name):
    """The default (``auto``: 8³ brick majorants) where the cloud does not reach: a point light
    inside the medium, HG g = 0.9 back-lit, the plume; transmittance, single and multiple."""
    scene = scenes.load(name).with_(SMALL)
    kw = dict(spp=K * 8, seeds=K, cache=False)
    modes = (
        ["transmittance", "single", "multiple"]
        if scene.light.type != "point"
        else ["single", "multiple"]
    )
    mine = reference.render_modes(scene, modes, seed=1, **kw)
    theirs = reference.render_modes(scene, modes, integrator="volpath", seed=0, **kw)
    for mode in modes:
        assert mine[mode].meta["integrator_options"]["majorant_brick"] == vl.DEFAULT_MAJORANT_BRICK
        if mode != "transmittance":
            assert signal_to_noise(theirs[mode]) > 50
        z_test(mine[mode], theirs[mode], f"{name} default {mode}")


def _dataset_scene(name):
    try:
        scene = scenes.load(name)
        scene.optical()
    except Exception as err:  # noqa: BLE001 - a missing dataset, however it is reported
        pytest.skip(f"{name}: dataset not available ({type(err).__name__}: {err})")
    return scene


@pytest.mark.parametrize("name", ["bonsai", "chest-ct"])
def test_majorants_agree_with_volpath_on_dense_ct(name):
    """The dense CT scenes at 24² (their full-resolution grids): single and multiple."""
    scene = _dataset_scene(name).with_({"camera.resolution": [24, 24]})
    kw = dict(spp=16 * 16, seeds=16, cache=False)
    mine = reference.render_modes(
        scene,
        ["single", "multiple"],
        integrator="vl_volpath",
        integrator_options={"majorant_brick": 16},
        seed=1,
        **kw,
    )
    theirs = reference.render_modes(
        scene, ["single", "multiple"], integrator="volpath", seed=0, **kw
    )
    for mode in ("single", "multiple"):
        assert signal_to_noise(theirs[mode]) > 50
        z_test(mine[mode], theirs[mode], f"{name} {mode}")


def test_majorants_compose_with_the_isotropic_eye_phase():
    """The paper's isotropic-eye switch and local majorants are independent: same expectation
    with and without the bricks."""
    scene = scenes.load("cloud-procedural").with_(SMALL)
    kw = dict(spp=16 * 8, seeds=16, cache=False, integrator="vl_volpath")
    iso = {"eye_indirect_phase": "isotropic"}
    mine = reference.render(
        scene, "multiple", seed=1, integrator_options={**iso, "majorant_brick": 4}, **kw
    )
    theirs = reference.render(scene, "multiple", seed=0, integrator_options=iso, **kw)
    assert mine.meta["integrator_options"] == {**vl.check_options(iso), "majorant_brick": 4}
    z_test(mine, theirs, "isotropic eye with majorants")
