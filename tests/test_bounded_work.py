"""Unbounded work from accepted input (issue 23, class 7), and refusals that name no key
(class 12): each is one line naming the file and key, or the flag."""

import pytest
from test_cli import run

import scenes
from reports.suites import cluster
from scenes import SceneError, SettingsError
from scenes.model import MAX_OPTICAL_DEPTH

DENSE = {
    "transfer.points": [
        {"value": 0.0, "extinction": 0.0, "albedo": 0.5},
        {"value": 1.0, "extinction": 1e6, "albedo": 0.5},
    ],
    "medium.density_scale": 1e6,
}


def test_the_optical_depth_across_the_box_is_bounded_naming_the_keys():
    """Extinction 1e6 × density_scale 1e6 took a 32², 4-spp single reference past 150 s."""
    with pytest.raises(SceneError, match=r"sphere-thin\.toml: medium\.density_scale: .*10000"):
        scenes.load("sphere-thin").with_(DENSE)


def test_every_library_scene_is_far_within_the_work_bound():
    for name in scenes.library():
        scene = scenes.load(name)
        sigma = max(p.extinction for p in scene.transfer.points) * scene.medium.density_scale
        assert sigma * max(scene.volume.extent) < MAX_OPTICAL_DEPTH / 50, name


def test_the_cli_refuses_the_dense_scene_with_one_line(tmp_path, capsys):
    path = tmp_path / "dense.toml"
    text = scenes.library()["sphere-thin"][0].read_text()
    path.write_text(text.replace("density_scale = 0.75", "density_scale = 1e6"))
    code, _, err = run(
        capsys,
        "render",
        str(path),
        "--renderer",
        "reference",
        "--mode",
        "single",
        "--spp",
        "4",
        "--seeds",
        "2",
        "-o",
        str(tmp_path / "x.exr"),
    )
    assert code == 2 and err.count("\n") == 1
    assert f"{path}: medium.density_scale:" in err


def test_local_workers_are_capped_at_the_cores_naming_the_flag(tmp_path, capsys, monkeypatch):
    """``report --workers 1000`` used to start 104 processes on 2 cores."""
    cap = cluster.max_workers()
    assert cluster.settings(workers=cap)["workers"] == cap
    with pytest.raises(SettingsError, match=rf"^--workers: must be at most {cap} .*got 1000"):
        cluster.settings(workers=1000)
    monkeypatch.setenv(cluster.ENV["workers"], "1000")
    with pytest.raises(SettingsError, match=rf"^{cluster.ENV['workers']}: must be at most"):
        cluster.settings()
    monkeypatch.delenv(cluster.ENV["workers"])
    code, _, err = run(capsys, "report", "--workers", "1000", "-o", str(tmp_path / "r"))
    assert code == 2 and err.count("\n") == 1 and "--workers: must be at most" in err
    assert "1000" in err and not (tmp_path / "r").exists()


# -- class 12: every refusal names the file and key (or the flag, or the variable) ----------


def test_approximation_refusals_name_the_file_and_key():
    """On the starting code these messages named neither the scene file nor a key."""
    from closed_forms import homogeneous

    import approx

    path = scenes.library()["point-light-inside"][0]
    with pytest.raises(approx.UnsupportedGeometry, match=rf"^{path}: light\.position: the point"):
        approx.check("point-light-inside")
    env = homogeneous(light={"type": "environment", "radiance": 1.0})
    with pytest.raises(approx.UnsupportedGeometry, match=r"^<dict>: light\.type: .*environment"):
        approx.check(env)


def test_the_gl_texture_limit_names_the_file_and_key():
    import numpy as np

    import approx

    too_long = scenes.load("sphere-thin").with_(
        {"volume": {"source": np.ones((1, 1, 2049), np.float32)}, "camera.resolution": [8, 8]}
    )
    path = scenes.library()["sphere-thin"][0]
    with pytest.raises(approx.GLUnavailable, match=rf"^{path}: volume\.source: .*GL_MAX_3D"):
        approx.render(too_long, slices=4)


@pytest.mark.parametrize("url", ["notaurl", "ftp://host/x", "http://[bad", "http://h:port/"])
def test_a_bad_mirror_url_names_the_variable(url, capsys, monkeypatch, tmp_path):
    from scenes import data

    monkeypatch.setenv(data.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setenv(data.URL_ENV, url)
    code, _, err = run(capsys, "data", "fetch", "bonsai", "--no-progress")
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("volumelight: $VOLUMELIGHT_DATA_URL: must be the http")


def test_bench_config_image_beyond_the_limit_names_the_flag(capsys):
    """Reported as "<dict>: camera.resolution[0]" on the starting code."""
    code, _, err = run(capsys, "bench", "--config", "image=20000")
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("volumelight: --config image: must be at most 16384")
