"""The VTK peer (the optional extra, in the test extra too): the scene mapped onto VTK's GPU
ray caster with volumetric scattering, rendered offscreen through EGL."""

import numpy as np
import pytest

pytest.importorskip("vtk")

import approx
import reference
import scenes
from peers import vtk as vtk_peer
from reports.measures import metrics

OFF_CENTRE = {"camera.resolution": [40, 30], "camera.target": [0.5, -0.3, 0.0]}


def test_vtk_renders_headless_beside_our_gl_context():
    """VTK's EGL window (in its child process) leaves this process's moderngl context working."""
    assert vtk_peer.available() is None
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [8, 8]})
    before = approx.render(scene, slices=16).pixels
    image = vtk_peer.render(scene)
    assert image.meta["window"] == "vtkEGLRenderWindow" and image.pixels.shape == (8, 8, 3)
    # its repeatability: the frame before the last, of the same view, in the same process
    assert image.layers["previous_frame"].shape == (8, 8, 3) and len(image.meta["frames_s"]) == 3
    # in one process, VTK's window terminates the shared EGL display: "cannot create texture"
    assert np.array_equal(approx.render(scene, slices=16).pixels, before)


def test_an_empty_volume_is_the_black_background():
    scene = scenes.load("sphere-thin").with_(
        {
            **OFF_CENTRE,
            "transfer.points": [
                {"value": 0.0, "extinction": 0.0, "albedo": 0.9},
                {"value": 1.0, "extinction": 0.0, "albedo": 0.9},
            ],
        }
    )
    assert np.all(vtk_peer.render(scene).pixels == 0.0)


def test_the_vtk_camera_covers_the_pixels_ours_covers():
    """Position, target, up, vertical fov, resolution and row order mapped: an off-centre,
    non-square view of the sphere lights exactly the pixels whose eye ray our slicing
    attenuates, but for the silhouette's partly covered pixels (VTK's volume ends half a
    voxel inside the box; pixel centres near the edge differ)."""
    scene = scenes.load("sphere-thin").with_(OFF_CENTRE)
    ours = metrics.coverage_mask(approx.render(scene, mode="transmittance", slices=128).pixels)
    theirs = vtk_peer.render(scene).pixels.max(axis=2) > 0
    assert ours.sum() > 300 and not ours[:, 0].any()  # off centre: the left column is empty
    silhouette = (
        ours ^ np.roll(ours, 1, 0)
        | ours ^ np.roll(ours, 1, 1)
        | ours ^ np.roll(ours, -1, 0)
        | ours ^ np.roll(ours, -1, 1)
    )
    assert np.all((theirs == ours) | silhouette)
    assert (theirs != ours).sum() <= 0.25 * silhouette.sum()


def test_the_scale_fit_recovers_a_known_factor_exactly():
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [24, 24]})
    image = vtk_peer.render(scene).pixels
    mask = image.max(axis=2) > 0
    assert mask.sum() > 100
    # float32 image, float64 sums: the least-squares factor of an exact multiple is exact
    assert vtk_peer.fit_scale(image, 0.37 * image.astype(np.float64), mask) == pytest.approx(
        0.37, rel=1e-12
    )
    assert vtk_peer.fit_scale(np.zeros_like(image), image, mask) == 0.0


def test_scaled_vtk_matches_the_thin_sphere_and_its_light_direction():
    """sphere-thin (τ ≈ 1.3, ϖ 0.9, isotropic): after its one fitted scale, VTK's volumetric
    scattering is within 0.01 relMSE of all orders beyond the reference's own noise floor
    (measured 0.0100 at 48², 64 spp, floor 0.0082); lit from the opposite side it is ≥ 4×
    worse (measured 0.087): the light's direction is mapped, not only its brightness."""
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [48, 48]})
    ref = reference.render(scene, "multiple", spp=64, seeds=4, progress=False)
    mask = metrics.coverage_mask(approx.render(scene, mode="transmittance", supersample=2).pixels)
    scores = {}
    for name, direction in (("as lit", [-1.0, -1.0, 0.0]), ("opposite", [1.0, 1.0, 0.0])):
        image = vtk_peer.render(scene.with_({"light.direction": direction}), supersample=2).pixels
        scale = vtk_peer.fit_scale(image, ref.pixels, mask)
        scores[name] = metrics.compare(scale * image, ref.pixels, ref.stderr, mask)["relmse"]
    assert scores["as lit"]["value"] <= scores["as lit"]["noise_floor"] + 0.01
    assert scores["opposite"]["value"] >= 4 * scores["as lit"]["value"]
