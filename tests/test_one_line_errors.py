"""Issue 23, classes 4 and 5: what raised a traceback (exit 1), or wrote a wrong file with
exit 0, is one line naming the flag or key and exit 2 (the CLI), or the project's own error
(the API) — checked before any work."""

import copy
import json
import pickle

import pytest
from cli_run import run

import reference
import scenes
from reports.studies import bench
from scenes import SettingsError
from volumelight import viewer

TINY = ["--slices", "8", "--scene-set", "camera.resolution=[16, 16]"]


def one_line(err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("volumelight: "), err
    for needle in needles:
        assert needle in lines[0], err


def test_set_mode_is_the_mode_flag_and_a_contradiction_is_refused(tmp_path, capsys):
    """--set NAME=VALUE for a setting with a flag of its own (--mode, --slices …) means the
    flag; given both ways with different values, it is refused (it was a TypeError)."""
    out = tmp_path / "a.exr"
    code, _, err = run(capsys, "render", "sphere-thin", *TINY, "--set", "mode=direct", "-o", out)
    assert code == 0, err
    assert scenes.read_exr(out).meta["settings"]["mode"] == "direct"
    code, _, err = run(
        capsys,
        *("render", "sphere-thin", *TINY, "--mode", "full", "--set", "mode=direct"),
        *("-o", tmp_path / "b.exr"),
    )
    assert code == 2
    one_line(err, "--set mode='direct'", "--mode 'full'")
    assert not (tmp_path / "b.exr").exists()


@pytest.mark.parametrize("exposure", ["1100", "nan", "inf", "-65"])
def test_exposure_is_checked_before_any_work(tmp_path, capsys, exposure):
    code, _, err = run(
        capsys, "render", "sphere-thin", *TINY, "--exposure", exposure, "-o", tmp_path / "x.exr"
    )
    assert code == 2
    one_line(err, "--exposure", "[-64, 64]")
    assert list(tmp_path.iterdir()) == []  # not even the EXR


def test_the_preview_refuses_a_non_finite_exposure():
    with pytest.raises(SettingsError, match="exposure"):
        scenes.image.preview(scenes.image.np.ones((2, 2, 3)), float("nan"))


class _FullDisk:
    """OpenEXR.File whose write() leaves a partial file and fails as on a full disk (OpenEXR
    raises RuntimeError), for paths under ``full`` only."""

    real = None
    full = ""

    def __new__(cls, *args):
        if len(args) == 1:  # File(path): reading
            return cls.real(*args)
        return super().__new__(cls)

    def __init__(self, *args):
        self.args = args

    def write(self, path):
        if str(path).startswith(self.full):
            with open(path, "wb") as f:
                f.write(b"v/1\x01partial")
            raise RuntimeError(f"Cannot write image file {path}. No space left on device")
        return _FullDisk.real(*self.args).write(path)


@pytest.fixture
def full_disk(monkeypatch):
    import OpenEXR

    monkeypatch.setattr(_FullDisk, "real", OpenEXR.File)
    monkeypatch.setattr(OpenEXR, "File", _FullDisk)

    def at(folder):
        monkeypatch.setattr(_FullDisk, "full", str(folder))

    return at


def test_a_full_disk_is_one_line_and_leaves_no_partial_file(tmp_path, capsys, full_disk):
    full_disk(tmp_path / "tiny")
    code, _, err = run(capsys, "render", "sphere-thin", *TINY, "-o", tmp_path / "tiny" / "x.exr")
    assert code == 2
    one_line(err, "x.exr", "No space left on device")
    assert list((tmp_path / "tiny").iterdir()) == []


def test_a_full_cache_disk_keeps_the_render(tmp_path, capsys, full_disk, monkeypatch):
    """The reference cache on a full disk costs the cache entry, not the finished render."""
    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path / "cache"))
    full_disk(tmp_path / "cache")
    out = tmp_path / "out" / "r.exr"
    code, stdout, err = run(
        capsys,
        *("render", "sphere-thin", "--renderer", "reference", "--mode", "transmittance"),
        *("--spp", "2", "--seeds", "1", "--scene-set", "camera.resolution=[8, 8]", "-o", out),
    )
    assert code == 0, err
    assert scenes.read_exr(out).pixels.shape == (8, 8, 3)
    one_line(err, "No space left on device", "the render is kept, not cached")
    assert [p.name for p in (tmp_path / "cache" / "reference").iterdir()] == []


def test_bench_volume_is_bounded_before_allocating(tmp_path, capsys):
    with pytest.raises(SettingsError, match="--config volume"):
        bench.select(bench.FULL_GRID, {"volume": 100000})
    code, _, err = run(capsys, "bench", "--config", "volume=100000", "-o", tmp_path / "b")
    assert code == 2
    one_line(err, "--config volume", "at most")
    assert not (tmp_path / "b").exists()


def test_fit_with_a_test_scene_among_the_training_scenes_is_one_line(tmp_path, capsys):
    toml = scenes.library()["sphere-thin"][0]
    code, _, err = run(capsys, "fit", "paper", "--train", toml, "--test", toml)
    assert code == 2
    one_line(err, "--test", "train and test share")


def test_a_scenes_settings_tables_are_read_only_but_still_dicts():
    scene = scenes.load("sphere-thin").with_({"approx.slices": 16, "reference.seeds": 2})
    for table, key, bad in ((scene.approx, "slices", -5), (scene.reference, "seeds", 0)):
        with pytest.raises(TypeError, match="read-only"):
            table[key] = bad
        with pytest.raises(TypeError):
            table.update({key: bad})
        with pytest.raises(TypeError):
            del table[key]
    assert scene.approx == {"slices": 16} and {**scene.reference} == {"seeds": 2}
    assert json.loads(json.dumps(scene.approx)) == {"slices": 16}
    assert copy.deepcopy(scene).approx == scene.approx
    assert pickle.loads(pickle.dumps(scene)).reference == scene.reference
    assert hash(scene.approx) == hash(
        scenes.load("sphere-thin").with_({"approx.slices": 16}).approx
    )
    changed = scene.with_({"approx.slices": 8})
    assert changed.approx["slices"] == 8 and scene.approx["slices"] == 16
    assert scenes.load(scene.to_dict()).approx == scene.approx


@pytest.mark.parametrize(
    "kw, key",
    [({"variant": "nope"}, "variant"), ({"integrator_options": "x"}, "integrator_options")],
)
def test_reference_render_arguments_raise_the_projects_error(kw, key):
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [4, 4]})
    with pytest.raises(SettingsError) as err:
        reference.render(scene, mode="transmittance", spp=1, seeds=1, cache=False, **kw)
    assert err.value.key == key


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--scale", "-3"], "at least 1"),
        (["--scale", "0"], "at least 1"),
        (["--scale", "100000"], "more than 8192 pixels per side"),
        (["--exposure", "nan"], "--exposure"),
    ],
)
def test_the_viewers_scale_is_checked_before_a_window_opens(capsys, monkeypatch, argv, needle):
    def no_window(*args, **kwargs):
        raise AssertionError("a window was opened")

    monkeypatch.setattr(viewer, "run", no_window)
    code, _, err = run(capsys, "view", "sphere-thin", *argv)
    assert code == 2
    one_line(err, argv[0], needle)


def test_window_scale():
    from volumelight.viewer.model import window_scale

    assert window_scale(None, (128, 128)) == 4 and window_scale(63, (128, 128)) == 63
    with pytest.raises(SettingsError, match="at most 63 here"):
        window_scale(64, (128, 128))
    with pytest.raises(SettingsError, match="scale"):
        window_scale(2.5, (16, 16))
