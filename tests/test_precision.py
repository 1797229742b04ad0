"""Validated in the precision that renders (issue 23, class 3): float32 HG, f16 buffers."""

import numpy as np
import pytest
from test_cli import run

import approx
import scenes
from scenes import RenderError, SceneError, SettingsError

BASE = {"camera.resolution": [16, 16]}


def small(**overrides):
    return scenes.load("sphere-thin").with_({**BASE, **overrides})


@pytest.mark.parametrize("g", [0.99999999, -0.99999999, 0.999])
def test_an_hg_g_that_float32_cannot_evaluate_is_refused_naming_the_key(g):
    """On the starting code 0.99999999 passed validation: a Mitsuba RuntimeError traceback
    and an all-zero approximation."""
    with pytest.raises(SceneError, match=r"sphere-thin\.toml: medium\.phase\.g: must be within"):
        small(**{"medium.phase": {"type": "hg", "g": g}})
    assert small(**{"medium.phase": {"type": "hg", "g": 0.996}}).medium.phase.g == 0.996


def test_the_cli_refuses_g_rounding_to_one_with_one_line(tmp_path, capsys):
    code, _, err = run(
        capsys,
        *["render", "sphere-forward-hg", "--renderer", "reference", "--mode", "single"],
        *["--spp", "4", "--seeds", "2", "--scene-set", "medium.phase.g=0.99999999"],
        *["-o", str(tmp_path / "x.exr")],
    )
    assert code == 2 and err.count("\n") == 1 and "medium.phase.g: must be within" in err


def test_f16_renders_a_large_extinction_with_a_small_scale_as_f32_does():
    """σt = 1e5 × 0.75e-5: the f16 property textures used to hold 1e5 (beyond f16's range)
    and the image was 15 % darker; now they hold σt, formed in float32."""
    scene = small(
        **{
            "transfer.points": [
                {"value": 0.0, "extinction": 0.0, "albedo": 0.9},
                {"value": 1.0, "extinction": 1e5, "albedo": 0.9},
            ],
            "medium.density_scale": 0.75e-5,
        }
    )
    f32 = approx.render(scene, mode="direct", slices=32, precision="f32").pixels
    f16 = approx.render(scene, mode="direct", slices=32, precision="f16").pixels
    assert f16.mean() == pytest.approx(f32.mean(), rel=0.01)


def test_f16_saturation_is_refused_naming_the_light(tmp_path, capsys):
    """light.irradiance = 1e6 under f16 used to exit 0 with pixels capped at 65504."""
    scene = small(**{"light.irradiance": 1e6})
    with pytest.raises(RenderError, match=r"light\.irradiance: .*65504"):
        approx.render(scene, mode="full", slices=32, precision="f16")
    assert np.isfinite(approx.render(scene, mode="full", slices=32, precision="f32").pixels).all()
    code, _, err = run(
        capsys,
        *["render", "sphere-thin", "--precision", "f16", "--slices", "32"],
        *["--scene-set", "light.irradiance=1e6", "--scene-set", "camera.resolution=[16,16]"],
        *["-o", str(tmp_path / "x.exr")],
    )
    assert code == 2 and err.count("\n") == 1 and "light.irradiance" in err and "65504" in err
    assert not (tmp_path / "x.exr").exists()


def test_f16_out_of_range_or_resolution_is_refused_naming_the_key():
    with pytest.raises(SettingsError, match=r"transfer\.points\[1\]\.extinction: .*65504"):
        approx.check(
            small(**{"medium.density_scale": 1e5, "volume.extent": [0.05] * 3}),
            {"precision": "f16"},
        )
    far = {"volume.extent": [1e4] * 3, "camera.origin": [0, 0, 5e4]}
    tiny = small(**{"medium.density_scale": 1e-6, **far})  # σt·side = 0.01, σt subnormal
    with pytest.raises(SettingsError, match=r"extinction: .*below float16's normal range"):
        approx.check(tiny, {"precision": "f16"})
    approx.check(tiny, {"precision": "f32"})
