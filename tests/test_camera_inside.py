"""A camera inside the volume (issue 23, class 1): the reference renders the inside view
against closed forms; the approximation refuses it in one line naming the file and key."""

import math
import warnings

import numpy as np
import pytest
from closed_forms import centre_camera_rays, homogeneous, inside_single, inside_transmittance
from test_cli import run
from test_reference import assert_within_noise

import approx
import reference
import scenes
from scenes.image import read_exr

SIGMA_T, ALBEDO, E = 1.5, 0.8, 3.0
HALF = np.array([1.0, 1.0, 1.0])  # the 2-unit box of closed_forms.homogeneous
CAMERAS = {
    "orthographic": {
        "type": "orthographic",
        "origin": [0, 0, 0],
        "target": [0, 0, -1],
        "height": 1.6,
        "resolution": [16, 16],
    },
    "perspective": {
        "type": "perspective",
        "origin": [0, 0, 0],
        "target": [0, 0, -1],
        "fov": 60.0,
        "resolution": [16, 16],
    },
}


@pytest.mark.parametrize("mode", ["transmittance", "single"])
@pytest.mark.parametrize("camera", list(CAMERAS))
def test_a_camera_at_the_centre_of_a_homogeneous_box_sees_the_closed_form(camera, mode):
    """Camera at the centre of the cube [−1, 1]³ of σt, looking along −z. Transmittance
    (unit sky): T = e^{−σt ℓ}, ℓ the chord to the boundary. Single scattering of a light along
    −y: L = ϖ p E e^{−σt(1 − o_y)} (1 − e^{−σt ℓ (1 − d_y)}) / (1 − d_y) per ray
    (closed_forms.inside_single), box-averaged over 6×6 sub-pixel rays; the tolerance is the
    render's own standard error over 8 seeds. On the starting code every pixel was 1 (the
    rays started in vacuum) in transmittance and 0 in single scattering."""
    scene = homogeneous(density=SIGMA_T, albedo=ALBEDO, camera=CAMERAS[camera])
    image = reference.render(scene, mode, spp=256, seeds=8, cache=False)
    o, d = centre_camera_rays(scene.camera, 6)
    if mode == "transmittance":
        exact = inside_transmittance(SIGMA_T, o, d, HALF).mean(-1)
    else:
        exact = inside_single(SIGMA_T, ALBEDO, 1 / (4 * math.pi), E, o, d, HALF).mean(-1)
    assert_within_noise(image, exact)
    assert image.pixels[..., 0].mean() == pytest.approx(exact.mean(), rel=0.03)


def test_mitsubas_own_volpath_renders_the_inside_view_too():
    scene = homogeneous(density=SIGMA_T, albedo=ALBEDO, camera=CAMERAS["perspective"])
    image = reference.render(
        scene, "transmittance", spp=256, seeds=8, cache=False, integrator="volpath"
    )
    o, d = centre_camera_rays(scene.camera, 6)
    assert_within_noise(image, inside_transmittance(SIGMA_T, o, d, HALF).mean(-1))


def test_an_orthographic_image_rectangle_across_the_boundary_is_refused_by_the_reference():
    """Rays would start both inside and outside the medium (a Mitsuba sensor has one)."""
    scene = homogeneous(camera={**CAMERAS["orthographic"], "height": 3.0})
    with pytest.raises(scenes.SceneError, match=r"<dict>: camera\.origin: .*cuts the volume"):
        reference.render(scene, "transmittance", spp=4, seeds=2, cache=False)


def test_camera_geometry_says_where_rays_start():
    extent = (2.0, 2.0, 2.0)
    ortho = homogeneous(camera=CAMERAS["orthographic"]).camera
    assert ortho.starts_inside(extent) is True
    assert homogeneous().camera.starts_inside(extent) is False  # at z = 4
    wide = homogeneous(camera={**CAMERAS["orthographic"], "height": 3.0}).camera
    assert wide.starts_inside(extent) is None
    beside = {**CAMERAS["orthographic"], "origin": [3, 0, 0], "target": [3, 0, -1]}
    assert homogeneous(camera=beside).camera.starts_inside(extent) is False


INSIDE = {
    "perspective at the centre": CAMERAS["perspective"],
    "perspective off centre": {**CAMERAS["perspective"], "origin": [0.3, -0.2, 0.5]},
    "orthographic at the centre": CAMERAS["orthographic"],
    # outside the box, but the box reaches behind its image plane
    "orthographic beside": {**CAMERAS["orthographic"], "origin": [0, 0, 0.5], "height": 0.2},
}


@pytest.mark.parametrize("camera", list(INSIDE))
def test_the_approximation_refuses_a_camera_inside_naming_the_key(camera):
    """On the starting code the camera at the centre drew black with a numpy RuntimeWarning
    and the orthographic one drew what lies behind it."""
    scene = homogeneous(camera=INSIDE[camera])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(approx.UnsupportedGeometry, match=r"^<dict>: camera\.origin: "):
            approx.check(scene)
        with pytest.raises(approx.UnsupportedGeometry, match=r"^<dict>: camera\.origin: "):
            approx.render(scene, slices=8)


INSIDE_SET = ["--scene-set", "camera.origin=[0,0,0]", "--scene-set", "camera.target=[0,0,-1]"]


@pytest.mark.parametrize("command", ["render", "compare"])
def test_the_cli_refuses_an_approximation_inside_with_one_line(tmp_path, capsys, command):
    """``compare`` used to report relMSE 0 for the black-against-black images."""
    out = tmp_path / ("x.exr" if command == "render" else "cmp")
    code, _, err = run(
        capsys, command, "sphere-thin", *INSIDE_SET, "--spp", "4", "--seeds", "2", "-o", str(out)
    )
    assert code == 2, err
    assert err.count("\n") == 1 and "sphere-thin.toml: camera.origin: the camera is inside" in err
    assert not out.exists()


def test_the_cli_renders_the_reference_inside(tmp_path, capsys):
    """The issue's reproduction: exit 0 with every pixel 0 and a standard error of 0."""
    out = tmp_path / "x.exr"
    args = ["--renderer", "reference", "--mode", "single", "--spp", "4", "--seeds", "2"]
    size = ["--scene-set", "camera.resolution=[8,8]"]
    code, _, err = run(capsys, "render", "sphere-thin", *args, *INSIDE_SET, *size, "-o", str(out))
    assert code == 0, err
    image = read_exr(out)
    assert image.pixels.mean() > 0.01 and image.stderr.mean() > 0
