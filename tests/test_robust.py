"""Issue 10, "nothing lost, nothing crashes": outputs never delete what we did not write, bad
input and unwritable paths are one line and exit code 2, no temporary file survives any exit
(SIGTERM included), the reference cache trusts nothing it cannot verify, and outputs respect
the umask."""

import json
import os
import signal
import stat
from pathlib import Path

import numpy as np
import pytest
from cli_run import one_line_exit_2, run

import scenes

LIBRARY = Path(scenes.library()["sphere-thin"][0])


def _ok_text(resolution=32, name="ok", irradiance=None):
    text = LIBRARY.read_text().replace(
        "resolution = [128, 128]", f"resolution = [{resolution}, {resolution}]"
    )
    text = text.replace('name = "sphere-thin"', f'name = "{name}"')
    if irradiance is not None:
        text = text.replace("irradiance = [4.0, 4.0, 4.0]", f"irradiance = {irradiance}")
    return text + "\n[approx]\nslices = 32\n\n[reference]\nspp = 16\nseeds = 2\n"


@pytest.fixture
def ok(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(_ok_text())
    return path


@pytest.fixture
def black(tmp_path):
    path = tmp_path / "black.toml"
    path.write_text(_ok_text(name="black", irradiance="[0.0, 0.0, 0.0]"))
    return path


def hidden(folder: Path):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# --------------------------------------------------------------------------------------------
# 1. -o never deletes what we did not write


@pytest.mark.parametrize("command", ["compare", "report"])
def test_output_onto_a_foreign_folder_is_refused_and_kept(tmp_path, capsys, ok, command):
    d = tmp_path / "d"
    d.mkdir()
    (d / "notes.txt").write_text("x")
    argv = [command, ok, "-o", d] if command == "compare" else [command, "-o", d]
    code, _, err = run(capsys, *argv)
    one_line_exit_2(code, err, str(d), "not a volumelight output")
    assert (d / "notes.txt").read_text() == "x" and sorted(os.listdir(d)) == ["notes.txt"]
    assert hidden(tmp_path) == []


@pytest.mark.parametrize("command", ["compare", "report", "bench"])
def test_output_folder_onto_a_file_is_refused_and_kept(tmp_path, capsys, ok, command):
    f = tmp_path / "f"
    f.write_text("keep")
    argv = {
        "compare": ["compare", ok, "-o", f],
        "report": ["report", "-o", f],
        "bench": ["bench", "--quick", "-o", f],
    }[command]
    code, _, err = run(capsys, *argv)
    one_line_exit_2(code, err, str(f), "not a folder")
    assert f.read_text() == "keep"
    assert hidden(tmp_path) == []


def test_replace_dir_marks_its_output_and_replaces_only_its_own(tmp_path):
    from reports.publish.output import MARKER, OutputError, replace_dir

    out = tmp_path / "out"
    out.mkdir()  # an empty folder may be used
    with replace_dir(out, "test") as tmp:
        (tmp / "a.txt").write_text("1")
    marker = json.loads((out / MARKER).read_text())
    assert marker["tool"] == "volumelight" and marker["command"] == "test"
    with replace_dir(out, "test") as tmp:  # our own output: replaced whole
        (tmp / "b.txt").write_text("2")
    assert sorted(os.listdir(out)) == sorted([MARKER, "b.txt"])
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "x").write_text("x")
    with pytest.raises(OutputError, match="not a volumelight output"):
        with replace_dir(tmp_path / "foreign", "test"):
            pass
    (out / MARKER).write_text("not json")  # a damaged marker is not ours
    with pytest.raises(OutputError):
        with replace_dir(out, "test"):
            pass
    assert (out / "b.txt").exists()
    assert hidden(tmp_path) == []


def test_replace_dir_error_inside_keeps_the_previous_output(tmp_path):
    from reports.publish.output import replace_dir

    out = tmp_path / "out"
    with replace_dir(out, "test") as tmp:
        (tmp / "a.txt").write_text("1")
    with pytest.raises(RuntimeError):
        with replace_dir(out, "test") as tmp:
            (tmp / "half.txt").write_text("half")
            raise RuntimeError("boom")
    assert (out / "a.txt").read_text() == "1" and not (out / "half.txt").exists()
    assert hidden(tmp_path) == []


def test_compare_writes_a_marked_folder_and_rewrites_it(tmp_path, capsys, ok, monkeypatch):
    from reports.publish.output import MARKER

    monkeypatch.chdir(tmp_path)
    d = tmp_path / "cmp"
    code, out, err = run(capsys, "compare", ok, "-o", d)
    assert code == 0, err
    assert (d / MARKER).is_file() and (d / "metrics.json").is_file()
    code, out, err = run(capsys, "compare", ok, "-o", d)  # our own output: replaced
    assert code == 0, err
    assert (d / "index.html").is_file()
    # "-o ." is the working folder: refused, and no "..tmp-PID" left behind
    code, _, err = run(capsys, "compare", ok, "-o", ".")
    one_line_exit_2(code, err)
    assert hidden(tmp_path) == []


# --------------------------------------------------------------------------------------------
# 2. FLIP on a black or NaN reference: a reason, never an abort


def test_flip_of_a_black_reference_is_none_with_a_reason():
    from reports.measures import metrics

    rng = np.random.default_rng(0)
    test = rng.random((12, 12, 3)).astype(np.float32)
    black = np.zeros_like(test)
    assert metrics.flip_exposure(black) is None
    m = metrics.compare(test, black, stderr=np.zeros_like(test))
    assert m["flip"]["value"] is None and "black" in m["flip"]["reason"]
    assert m["_context"]["flip_exposure"] == [] and "black" in m["_context"]["reference_problem"]
    # a sweep fixes the first point's range for the rest: an empty one means "find your own"
    later = metrics.compare(test, test + 0.5, flip_range=tuple(m["_context"]["flip_exposure"]))
    assert later["flip"]["value"] > 0 and len(later["_context"]["flip_exposure"]) == 2
    assert np.isfinite(m["relmse"]["value"]) and m["rmse"]["value"] > 0
    tiny = np.full_like(test, 1e-9)  # below FLIP's luminance floor: also black
    assert metrics.compare(test, tiny)["flip"]["value"] is None
    nan = test.copy()
    nan[2, 2, 1] = np.nan
    m = metrics.compare(test, nan)
    assert m["flip"]["value"] is None and "not finite" in m["flip"]["reason"]
    # a fixed exposure range (a sweep's) still measures FLIP against a black reference
    fixed = metrics.compare(test, black, flip_range=(-2.0, 3.0))
    assert fixed["flip"]["value"] > 0


def test_compare_of_a_black_scene_says_so(tmp_path, capsys, black):
    d = tmp_path / "cmp"
    code, out, err = run(capsys, "compare", black, "-o", d)
    assert code == 0, err
    assert "FLIP n/a" in out and "black" in out
    summary = json.loads((d / "metrics.json").read_text())
    assert summary["rows"]["full"]["metrics"]["flip"]["value"] is None
    assert "black" in summary["rows"]["full"]["metrics"]["flip"]["reason"]


def test_report_with_a_black_scene_is_built(tmp_path, black):
    from reports.suites.build import build
    from reports.suites.plan import Suite

    index = build(
        Suite("t", scenes=(str(black),), spp=16, seeds=2, approx={"slices": 32}),
        tmp_path / "rep",
        progress=False,
    )
    assert index.is_file() and "black" in index.read_text()


# --------------------------------------------------------------------------------------------
# 3. render -o must be an .exr; the preview goes beside it


@pytest.mark.parametrize("name", ["a.png", "a.txt", "a", "a.EXR.png"])
def test_render_output_must_end_in_exr(tmp_path, capsys, ok, name):
    code, out, err = run(capsys, "render", ok, "-o", tmp_path / name)
    one_line_exit_2(code, err, str(tmp_path / name), ".exr")
    assert os.listdir(tmp_path) == ["ok.toml"]


def test_render_writes_the_exr_and_a_png_beside_it_once(tmp_path, capsys, ok):
    code, out, err = run(capsys, "render", ok, "-o", tmp_path / "a.exr")
    assert code == 0, err
    assert scenes.read_exr(tmp_path / "a.exr").pixels.shape == (32, 32, 3)
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    assert out.count("wrote") == 2 and f"wrote {tmp_path / 'a.png'}" in out


# --------------------------------------------------------------------------------------------
# 5. one line and exit code 2 where a traceback used to be


@pytest.mark.parametrize(
    "argv, needle",
    [
        (
            [
                "render",
                "{ok}",
                "--renderer",
                "reference",
                "--seed",
                "5000000000",
                "-o",
                "{tmp}/a.exr",
            ],
            "seed",
        ),
        (["compare", "{ok}", "--seed", "-1", "-o", "{tmp}/c"], "seed"),
        (["render", "{ok}", "-o", "{tmp}/file/a.exr"], "{tmp}/file"),
        (["render", "{ok}", "-o", "{tmp}/dir.exr"], "{tmp}/dir.exr"),
        (["compare", "{ok}", "-o", "{tmp}/file/c"], "{tmp}/file"),
        (["render", "{ok}", "-o", ""], "empty"),
        (["render", "{ok}", "--spp", "x", "-o", "{tmp}/a.exr"], "--spp"),  # argparse, one line too
    ],
)
def test_bad_paths_and_values_are_one_line(tmp_path, capsys, ok, argv, needle, monkeypatch):
    monkeypatch.chdir(tmp_path)  # "-o ''" used to leave "..XXXX" temp files here
    (tmp_path / "file").write_text("keep")
    (tmp_path / "dir.exr").mkdir()
    argv = [a.format(ok=ok, tmp=tmp_path) for a in argv]
    code, _, err = run(capsys, *argv)
    one_line_exit_2(code, err, needle.format(tmp=tmp_path))
    assert (tmp_path / "file").read_text() == "keep" and os.listdir(tmp_path / "dir.exr") == []
    assert hidden(tmp_path) == []


def test_cache_pointing_at_a_file_is_one_line(tmp_path, capsys, ok, monkeypatch):
    (tmp_path / "cachefile").write_text("x")
    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path / "cachefile"))
    code, _, err = run(
        capsys,
        "render",
        ok,
        "--renderer",
        "reference",
        "--mode",
        "single",
        "-o",
        tmp_path / "a.exr",
    )
    one_line_exit_2(code, err, "VOLUMELIGHT_CACHE", str(tmp_path / "cachefile"))
    assert not (tmp_path / "a.exr").exists()


def test_an_unwritable_output_says_which_path_and_why(tmp_path, capsys, ok, monkeypatch):
    import tempfile

    def refuse(*a, **k):  # root ignores file modes, so make the OS say no
        raise PermissionError(13, "Permission denied", k.get("dir"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    code, _, err = run(capsys, "render", ok, "-o", tmp_path / "ro" / "a.exr")
    one_line_exit_2(code, err, "Permission denied", str(tmp_path / "ro"))


# --------------------------------------------------------------------------------------------
# 6. no temporary file survives


def test_render_onto_a_folder_leaves_no_temp_file(tmp_path, capsys, ok):
    (tmp_path / "x.exr").mkdir()
    code, _, err = run(capsys, "render", ok, "-o", tmp_path / "x.exr")
    one_line_exit_2(code, err, "folder")
    assert hidden(tmp_path) == []


def test_atomic_path_cleans_up_when_the_rename_fails(tmp_path):
    from scenes.image import atomic_path

    (tmp_path / "d").mkdir()
    with pytest.raises(OSError):
        with atomic_path(tmp_path / "d") as tmp:
            tmp.write_text("x")
    assert hidden(tmp_path) == []


def test_sigterm_unwinds_and_cleans_up(tmp_path, capsys, ok, monkeypatch):
    from reports.publish import pages
    from reports.studies import compare

    def write(comp, folder, **kw):
        (Path(folder) / "half.json").write_text("{")
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not interrupt")

    monkeypatch.setattr(compare, "run", lambda *a, **k: None)
    monkeypatch.setattr(pages, "write_comparison", write)
    before = signal.getsignal(signal.SIGTERM)
    code, _, err = run(capsys, "compare", ok, "-o", tmp_path / "cmp")
    assert code == 143 and err.count("\n") == 1 and "terminated" in err
    assert not (tmp_path / "cmp").exists() and hidden(tmp_path) == []
    assert signal.getsignal(signal.SIGTERM) == before


# --------------------------------------------------------------------------------------------
# 7. the cache verifies its key and metadata, and keys on validated objects


def _entry(name="first", spp=16):
    img = scenes.Image(
        np.arange(12, dtype=np.float32).reshape(2, 2, 3),
        {"mode": "single", "spp": spp, "scene": {"name": name}, "scene_hash": name},
        {"stderr": np.ones((2, 2, 3), np.float32)},
    )
    return img


def test_cache_checksum_covers_header_and_key(tmp_path, monkeypatch):
    from reference import cache

    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path))
    cache.put("a" * 64, _entry())
    assert cache.get("a" * 64) is not None
    path = cache.cache_dir() / f"{'a' * 64}.exr"
    entry = scenes.read_exr(path)
    entry.meta["spp"] = 96  # an edited header, checksum kept
    entry.write_exr(path)
    assert cache.get("a" * 64) is None
    cache.put("b" * 64, _entry())
    (cache.cache_dir() / f"{'c' * 64}.exr").write_bytes(
        (cache.cache_dir() / f"{'b' * 64}.exr").read_bytes()
    )
    assert cache.get("c" * 64) is None  # an entry copied over another key
    assert cache.get("b" * 64, {"spp": 32}) is None  # says it is something else than asked


def test_cache_hit_metadata_is_the_requests(tmp_path, monkeypatch):
    from reference import cache

    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path))
    cache.put("a" * 64, _entry("first"))
    hit = cache.get("a" * 64, {"spp": 16, "scene": {"name": "second"}, "scene_hash": "second"})
    assert hit.meta["scene"] == {"name": "second"} and hit.meta["scene_hash"] == "second"
    assert hit.meta["cache"] == "hit" and hit.meta["spp"] == 16


def test_corrupt_cache_entry_says_so_in_one_line(tmp_path, monkeypatch, capfd):
    from reference import cache

    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path))
    cache.put("a" * 64, _entry())
    path = cache.cache_dir() / f"{'a' * 64}.exr"
    path.write_bytes(path.read_bytes()[:-25])  # damaged pixel data: OpenEXR itself prints
    capfd.readouterr()
    assert cache.get("a" * 64) is None
    err = capfd.readouterr().err
    assert "corrupt cache entry" in err and "re-rendering" in err and err.count("\n") == 1, err
    assert not path.exists()


def _no_medium_spec():
    spec = scenes.load(str(LIBRARY)).to_dict()
    del spec["medium"]
    spec["camera"]["resolution"] = [8, 8]
    return spec


def test_cache_key_of_a_scene_without_medium():
    from reference import cache

    scene = scenes.load(_no_medium_spec())
    k = cache.key(scene.optical(), scene, {"mode": "single"})
    assert len(k) == 64
    other = scene.with_({"medium.phase": {"type": "hg", "g": 0.5}})
    assert cache.key(other.optical(), other, {"mode": "single"}) != k


def test_reference_render_with_cache_of_a_scene_without_medium(tmp_path, monkeypatch):
    import reference

    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path))
    image = reference.render(
        scenes.load(_no_medium_spec()), "single", spp=2, seeds=1, progress=False
    )
    assert image.meta["cache"] == "miss" and image.pixels.shape == (8, 8, 3)


def test_reference_cache_hit_names_the_requesting_scene(tmp_path, monkeypatch):
    import reference

    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path))
    a = scenes.load(_no_medium_spec())
    b = a.with_({"name": "second"})
    reference.render(a, "single", spp=2, seeds=1, progress=False)
    hit = reference.render(b, "single", spp=2, seeds=1, progress=False)
    assert hit.meta["cache"] == "hit"
    assert hit.meta["scene"]["name"] == "second" and hit.meta["scene_hash"] == b.hash()


# --------------------------------------------------------------------------------------------
# 8. outputs respect the umask


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_outputs_respect_the_umask(tmp_path, umask_022):
    from reports.publish.output import replace_dir
    from scenes.image import atomic_path

    with atomic_path(tmp_path / "f.txt") as tmp:
        tmp.write_text("x")
    assert stat.S_IMODE((tmp_path / "f.txt").stat().st_mode) == 0o644
    with replace_dir(tmp_path / "out", "test") as tmp:
        with atomic_path(tmp / "g.txt") as t:
            t.write_text("y")
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "out" / "g.txt").stat().st_mode) == 0o644


# --------------------------------------------------------------------------------------------
# 9. no silent substitution of reference settings


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["report", "--spp", "0", "-o", "{tmp}/r"], "spp"),
        (["report", "--spp", "3", "-o", "{tmp}/r"], "multiple of seeds (8)"),
        (
            ["compare", "{ok}", "--spp", "3", "--seeds", "2", "-o", "{tmp}/c"],
            "multiple of seeds (2)",
        ),
        (
            [
                "render",
                "{ok}",
                "--renderer",
                "reference",
                "--spp",
                "3",
                "--seeds",
                "2",
                "-o",
                "{tmp}/a.exr",
            ],
            "multiple of seeds (2)",
        ),
        (["compare", "{ok}", "--spp", "0", "-o", "{tmp}/c"], "spp"),
        (["compare", "{ok}", "--seeds", "0", "-o", "{tmp}/c"], "seeds"),
    ],
)
def test_reference_settings_are_never_substituted(tmp_path, capsys, ok, argv, needle):
    argv = [a.format(ok=ok, tmp=tmp_path) for a in argv]
    code, _, err = run(capsys, *argv)
    one_line_exit_2(code, err, needle)
    assert sorted(os.listdir(tmp_path)) == ["ok.toml"]


def test_a_sweep_over_a_black_scene_is_measured(tmp_path, black):
    from reports.publish import pages
    from reports.studies import sweeps

    scene = scenes.load(str(black)).with_({"camera.resolution": [16, 16]})
    result = pages.write_sweep(
        sweeps.run(
            sweeps.SWEEPS["blur_radius"], scene, {"slices": 16}, spp=4, seeds=2, progress=False
        ),
        tmp_path,
    )
    assert all(p["rows"]["full"]["flip"]["value"] is None for p in result["points"])
    assert (tmp_path / "sweep_blur_radius.png").is_file()


def test_replace_dir_without_an_atomic_exchange_still_replaces_cleanly(tmp_path, monkeypatch):
    from reports.publish import output as report

    out = tmp_path / "out"
    with report.replace_dir(out, "test") as tmp:
        (tmp / "a.txt").write_text("1")
    monkeypatch.setattr(report, "_exchange", lambda a, b: False)  # e.g. not Linux: two renames
    with report.replace_dir(out, "test") as tmp:
        (tmp / "b.txt").write_text("2")
    assert sorted(os.listdir(out)) == sorted([report.MARKER, "b.txt"])
    assert hidden(tmp_path) == []


@pytest.mark.parametrize("command", ["render", "compare"])
def test_an_unwritable_place_is_refused_before_any_work(tmp_path, capsys, ok, monkeypatch, command):
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode, **k: False if Path(p) == ro else real(p, mode, **k)
    )
    target = ro / ("a.exr" if command == "render" else "c")
    code, _, err = run(capsys, command, ok, "-o", target)
    one_line_exit_2(code, err, f"{ro} is not writable")
