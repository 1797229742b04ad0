"""Orbited cameras (``scenes.model.rotate``, ``Camera.turned``, ``Scene.turned``) against
scipy's rotations, and the real datasets' views (``learn.evaluate.view_scenes``,
``views_table``) that docs/results/learned.md measures every model from."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import scenes
from learn import evaluate
from scenes.model import rotate


@pytest.mark.parametrize("degrees", [-75.0, 30.0, 120.0, 359.0])
def test_rotate_is_scipys_rotation_about_the_axis(degrees):
    rng = np.random.default_rng(3)
    for _ in range(5):
        v, axis = rng.normal(size=3), rng.normal(size=3)
        oracle = Rotation.from_rotvec(np.radians(degrees) * axis / np.linalg.norm(axis))
        np.testing.assert_allclose(rotate(v, axis, degrees), oracle.apply(v), atol=1e-12)


def test_a_turned_camera_keeps_its_target_distance_and_up():
    scene = scenes.load("cube-side-lit")
    cam = scene.camera
    offset = np.subtract(cam.origin, cam.target)
    for degrees in (0.0, 120.0, 240.0, 360.0):
        turned = scene.turned(degrees).camera
        assert turned.target == cam.target and turned.up == cam.up
        new = np.subtract(turned.origin, turned.target)
        assert np.linalg.norm(new) == pytest.approx(np.linalg.norm(offset), rel=1e-12)
        # the component along up is kept; the rest turns by `degrees`
        up = np.asarray(cam.up) / np.linalg.norm(cam.up)
        a, b = offset - (offset @ up) * up, new - (new @ up) * up
        assert new @ up == pytest.approx(offset @ up, abs=1e-12)
        angle = np.degrees(np.arctan2(np.cross(a, b) @ up, a @ b))  # counter-clockwise about up
        assert (angle - degrees + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(scene.turned(360.0).camera.origin, cam.origin, atol=1e-12)


def test_view_scenes_orbit_each_scene_in_equal_steps_from_its_own_view():
    views = evaluate.view_scenes(("cube-side-lit", "no-such-scene"), views=3)
    assert list(views) == ["cube-side-lit@0", "cube-side-lit@120", "cube-side-lit@240"]
    library = scenes.load("cube-side-lit")
    assert views["cube-side-lit@0"].camera == library.camera
    np.testing.assert_allclose(
        views["cube-side-lit@240"].camera.origin, library.turned(240.0).camera.origin
    )
    assert views["cube-side-lit@120"].volume.key == library.volume.key


def test_views_table_means_each_scene_over_its_views():
    def row(learned, paper):
        return {
            "paper": {"relmse": paper, "bias": 0.0, "noise": 0.001},
            "learned": {"relmse": learned, "bias": 0.0, "noise": 0.001},
        }

    results = {"a@0": row(0.01, 0.04), "a@180": row(0.03, 0.02), "b@0": row(0.5, 0.1)}
    lines = evaluate.views_table(results).splitlines()
    assert "| a (2) | 0.0300 | 0.0200 |" in lines  # (0.04 + 0.02)/2, (0.01 + 0.03)/2
    assert "| b (1) | 0.1000 | 0.5000 |" in lines
