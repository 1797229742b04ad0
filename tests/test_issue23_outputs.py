"""Issue 23 (classes 8–11, 13): fit holds fixed parameters and writes user presets only;
bench -o swapped in whole; no silent substitutions; stale temporaries of killed processes swept
at the next start; compare gives the error budget."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from cli_run import one_line_exit_2, run

import scenes

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = Path(scenes.library()["sphere-thin"][0])


def _tiny(tmp_path, name="tiny") -> Path:
    text = LIBRARY.read_text().replace("resolution = [128, 128]", "resolution = [16, 16]")
    text = text.replace('name = "sphere-thin"', f'name = "{name}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(text + "\n[approx]\nslices = 8\n\n[reference]\nspp = 4\nseeds = 2\n")
    return path


# --------------------------------------------------------------------------------------------
# 13. compare gives the error budget (fails on the starting code: "budget": null)


def test_compare_gives_the_budget_by_default_and_no_budget_skips_it(tmp_path, capsys):
    scene = _tiny(tmp_path)
    code, out, err = run(capsys, "compare", scene, "--json", "-o", tmp_path / "c")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["budget"] is not None
    assert {"slicing", "phase", "unscattered", "diffusion", "total"} <= set(summary["budget"])
    saved = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert saved["budget"] == summary["budget"]
    code, out, err = run(capsys, "compare", scene, "-o", tmp_path / "c")
    assert code == 0, err
    assert "budget total" in out and "budget diffusion" in out
    code, out, err = run(capsys, "compare", scene, "--no-budget", "--json", "-o", tmp_path / "c")
    assert code == 0, err
    assert json.loads(out)["budget"] is None


# --------------------------------------------------------------------------------------------
# 8. fit: fixed parameters stay fixed, a conflicting model is refused, --save writes a user
# preset (fails on the starting code: indirect_scale is optimised, octaves is accepted, and
# --save recommended / --save /abs/path write into the package / anywhere)


class _FakeRenderer:
    def release(self):
        pass


def _fake_fit(monkeypatch):
    """fit.fit without renders: the 'relMSE' of a settings dict is a smooth bowl with its
    minimum at indirect_scale = 2, blur_radius = 0.5."""
    from reports.studies import fit

    seen = []

    def score(c, settings, frames=1):
        seen.append(dict(settings))
        s, r = settings["indirect_scale"], settings["blur_radius"]
        return {"relmse": np.log(s / 2) ** 2 + np.log(r / 0.5) ** 2 + 0.01}

    monkeypatch.setattr(fit, "case", lambda n, **kw: fit.Case(n, None, None, _FakeRenderer()))
    monkeypatch.setattr(fit, "score", score)
    return fit, seen


def test_fit_holds_a_fixed_parameter_fixed_and_reports_it(monkeypatch):
    fit, seen = _fake_fit(monkeypatch)
    result = fit.fit("paper", ("a",), ("b",), fixed={"indirect_scale": 5}, max_evaluations=30)
    assert seen and all(s["indirect_scale"] == 5 for s in seen)
    summary = result.summary()
    assert summary["params"]["indirect_scale"] == 5 and summary["fixed"] == {"indirect_scale": 5}
    assert summary["params"]["blur_radius"] == pytest.approx(0.5, rel=0.1)  # the free one moved
    assert "held fixed: indirect_scale=5" in fit.fit_text(summary)


def test_fit_refuses_a_conflicting_model_and_nothing_to_fit(monkeypatch, tmp_path, capsys):
    fit, _ = _fake_fit(monkeypatch)
    with pytest.raises(scenes.SettingsError, match="conflicts with the model being fitted"):
        fit.fit("paper", ("a",), ("b",), fixed={"indirect_model": "octaves"})
    with pytest.raises(scenes.SettingsError, match="nothing to fit"):
        fit.fit("paper", ("a",), ("b",), fixed={"indirect_scale": 2, "blur_radius": 0.3})
    code, _, err = run(capsys, "fit", "paper", "--set", "indirect_model=octaves")
    one_line_exit_2(code, err, "--set indirect_model", "octaves")


def test_fit_save_writes_a_user_preset_never_the_package(monkeypatch, tmp_path, capsys):
    from scenes import settings

    users = tmp_path / "presets"
    monkeypatch.setenv("VOLUMELIGHT_PRESETS", str(users))
    fit, _ = _fake_fit(monkeypatch)
    shipped = {p.name: p.read_bytes() for p in settings.PRESET_DIR.glob("*.toml")}
    for name, needle in [
        ("recommended", "shipped preset"),
        (str(tmp_path / "elsewhere"), "not a preset name"),
        ("../up", "not a preset name"),
        (".hidden", "not a preset name"),
    ]:
        code, _, err = run(capsys, "fit", "paper", "--save", name)
        one_line_exit_2(code, err, "--save", needle)
    assert not (tmp_path / "elsewhere.toml").exists()
    code, out, err = run(capsys, "fit", "paper", "--set", "indirect_scale=5", "--save", "mine")
    assert code == 0, err
    assert (users / "mine.toml").is_file() and f"wrote {users / 'mine.toml'}" in out
    # resolved user first, then shipped; the choice check sees it now
    assert "mine" in settings.PRESET_NAMES and "mine" in settings.APPROX["preset"].choices
    assert settings.preset("mine")["indirect_scale"] == 5
    assert settings.validate(settings.APPROX, {"preset": "mine"}) == {"preset": "mine"}
    assert settings.approx({"preset": "mine"}).indirect_scale == 5
    # --force: a user preset shadowing a shipped one, read first; the package untouched
    code, _, err = run(capsys, "fit", "paper", "--save", "recommended", "--force")
    assert code == 0, err
    assert settings.preset_path("recommended") == users / "recommended.toml"
    assert {p.name: p.read_bytes() for p in settings.PRESET_DIR.glob("*.toml")} == shipped
    monkeypatch.setenv("VOLUMELIGHT_PRESETS", str(tmp_path / "none"))
    assert settings.preset_path("recommended") == settings.PRESET_DIR / "recommended.toml"
    with pytest.raises(scenes.SettingsError, match="unknown preset 'mine'"):
        settings.preset("mine")


# --------------------------------------------------------------------------------------------
# 9. bench -o is built in a temporary folder and swapped in whole (fails on the starting code:
# the failed bench leaves its folder, and a stale file survives a rewrite)


def _bench_result():
    return {
        "created": "now",
        "machine": "test",
        "scene": "s",
        "gl_renderer": "none",
        "threads": 1,
        "frames_per_median": 1,
        "approx": [],
        "reference": [],
    }


def test_bench_output_is_swapped_in_whole_and_a_full_disk_leaves_the_previous(
    tmp_path, capsys, monkeypatch
):
    import errno

    from reports.publish.output import MARKER
    from reports.studies import bench

    calls = []

    def fake_run(quick=False, save=None, config=None, equal_error_suite=None, progress=None):
        result = _bench_result()
        save(result)
        calls.append(1)
        if len(calls) == 2:  # the second bench: the disk fills up after a first measurement
            raise OSError(errno.ENOSPC, "No space left on device", "bench.json")
        return result

    monkeypatch.setattr(bench, "run", fake_run)
    out = tmp_path / "b"
    code, _, err = run(capsys, "bench", "--quick", "--json", "-o", out)
    assert code == 0, err
    (out / "stale.txt").write_text("from an older bench")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    code, _, err = run(capsys, "bench", "--quick", "--json", "-o", out)
    one_line_exit_2(code, err, "No space left on device")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the previous, intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]  # no temporary folder
    code, _, err = run(capsys, "bench", "--quick", "--json", "-o", out)  # not refused
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "bench.json", "bench.md"])
    assert json.loads((out / MARKER).read_text())["command"] == "bench"


def test_a_full_disk_never_leaves_an_empty_marker(tmp_path, monkeypatch):
    """What a full disk does: the file is created, the write fails (ENOSPC). The marker of a
    bench folder is written under a temporary name, so no 0-byte marker is ever left (which
    would make every later ``bench -o`` there refused)."""
    import errno

    from reports.publish import bench as bench_files

    def full(self, *a, **kw):
        self.open("w").close()
        raise OSError(errno.ENOSPC, "No space left on device", str(self))

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(OSError, match="No space"):
        bench_files.write(_bench_result(), tmp_path / "b")
    monkeypatch.undo()
    assert [p.name for p in (tmp_path / "b").iterdir()] == []


# --------------------------------------------------------------------------------------------
# 11. temporaries of a SIGKILLed process are swept at the next start, never a live one's
# (fails on the starting code: the temporaries carry no pid and nothing sweeps them)

_HOLD = """
import sys, time
from pathlib import Path
from reports.publish.output import replace_dir
with replace_dir(Path(sys.argv[1]), "test") as tmp:
    (tmp / "half.txt").write_text("half-written")
    print("ready", flush=True)
    time.sleep(120)
"""


def _child(code: str, *args, env=None):
    proc = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code), *map(str, args)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})},
    )
    return proc


def _kill(proc):
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def test_a_killed_output_folder_is_swept_by_the_next_run_not_a_live_one(tmp_path):
    from reports.publish.output import replace_dir

    out = tmp_path / "report"
    dead = _child(_HOLD, out)
    assert dead.stdout.readline().strip() == "ready"
    _kill(dead)
    left = [p.name for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].startswith(".report.tmp-"), left  # what SIGKILL leaves
    live = _child(_HOLD, out)
    try:
        assert live.stdout.readline().strip() == "ready"
        mine = {p.name for p in tmp_path.iterdir()} - set(left)
        with replace_dir(out, "test") as tmp:  # the next run
            (tmp / "new.txt").write_text("new")
        names = {p.name for p in tmp_path.iterdir()}
        assert names == {"report", *mine}  # the dead one's gone, the live one's kept
        assert (out / "new.txt").is_file()
    finally:
        _kill(live)


_FETCH = """
from scenes import data
data.fetch("bonsai", progressbar=False)
"""


def test_a_killed_download_is_swept_by_the_next_fetch(tmp_path, monkeypatch):
    import socket
    import threading
    import time

    from scenes import data

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    conns = []

    def serve():  # sends the headers and a first piece, then hangs
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            conns.append(conn)
            conn.recv(65536)
            conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 10000000\r\n\r\n" + b"x" * 65536)

    threading.Thread(target=serve, daemon=True).start()
    cache = tmp_path / "cache"
    env = {
        data.CACHE_ENV: str(cache),
        data.URL_ENV: f"http://127.0.0.1:{server.getsockname()[1]}/",
        "VOLUMELIGHT_DATA": "",
    }
    proc = _child(_FETCH, env=env)
    try:
        deadline = time.monotonic() + 60
        while not [p for p in cache.rglob("*") if p.is_file()]:
            assert time.monotonic() < deadline and proc.poll() is None, "no download started"
            time.sleep(0.05)
    finally:
        _kill(proc)
        server.close()
        for conn in conns:
            conn.close()
    assert [p for p in cache.rglob("*") if p.is_file()]  # what SIGKILL leaves
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()[1]
    for key, value in {**env, data.URL_ENV: f"http://127.0.0.1:{closed}/"}.items():
        monkeypatch.setenv(key, value)
    monkeypatch.delenv("VOLUMELIGHT_DATA")
    with pytest.raises(data.DataError, match="cannot download"):
        data.fetch("bonsai", progressbar=False, log=lambda s: None)
    assert list(cache.rglob("*")) == []


# --------------------------------------------------------------------------------------------
# 10. no silent substitutions (each fails on the starting code: it ran, or read, in silence)


def _file_scene(folder: Path, source: str, extra: str = "") -> Path:
    text = LIBRARY.read_text().replace("resolution = [128, 128]", "resolution = [16, 16]")
    text = text.replace(
        'source = "procedural:sphere"\nresolution = 64\nradius = 0.9\n',
        f'source = "{source}"\n{extra}',
    )
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "file.toml"
    path.write_text(text + "\n[approx]\nslices = 8\n")
    return path


def test_report_refuses_an_empty_scheduler_address(tmp_path, capsys, monkeypatch):
    from reports.suites import cluster

    monkeypatch.setattr(cluster, "build", lambda *a, **k: pytest.fail("ran without a word"))
    code, _, err = run(capsys, "report", "--scheduler", "", "-o", tmp_path / "r")
    one_line_exit_2(code, err, "--scheduler", "empty")
    monkeypatch.undo()
    with pytest.raises(scenes.SettingsError, match="empty"):
        cluster.settings(scheduler=" ")


def test_a_raw_file_must_match_its_shape_exactly(tmp_path, capsys):
    from scenes import sources

    grid = np.arange(64, dtype=np.float32).reshape(4, 4, 4) / 64
    (tmp_path / "ok.raw").write_bytes(grid.tobytes())
    (tmp_path / "big.raw").write_bytes(grid.tobytes() + b"\0" * 16)
    opts = {"shape": [4, 4, 4], "dtype": "float32"}
    assert np.array_equal(sources.read(str(tmp_path / "ok.raw"), opts), grid)
    with pytest.raises(scenes.SceneError, match="file is 272 bytes.*must match exactly"):
        sources.read(str(tmp_path / "big.raw"), opts)
    with pytest.raises(scenes.SceneError, match="must match exactly"):
        sources.read(str(tmp_path / "ok.raw"), {**opts, "offset": 4})
    scene = _file_scene(tmp_path, "big.raw", 'shape = [4, 4, 4]\ndtype = "float32"\n')
    code, _, err = run(capsys, "render", scene, "-o", tmp_path / "x.exr")
    one_line_exit_2(code, err, "volume.shape", "272 bytes")
    assert not (tmp_path / "x.exr").exists()


@pytest.mark.parametrize(
    "flags", [["--slices", "16"], ["--set", "blur_radius=0.5"], ["--preset", "recommended"]]
)
def test_render_reference_refuses_approx_only_flags(tmp_path, capsys, flags):
    scene = _tiny(tmp_path)
    argv = ["render", scene, "--renderer", "reference", *flags, "-o", tmp_path / "x.exr"]
    code, _, err = run(capsys, *argv)
    one_line_exit_2(code, err, flags[0], "--renderer reference")
    assert not (tmp_path / "x.exr").exists()


def test_compare_refuses_set_mode(tmp_path, capsys):
    code, _, err = run(
        capsys, "compare", _tiny(tmp_path), "--set", "mode=direct", "-o", tmp_path / "c"
    )
    one_line_exit_2(code, err, "mode=direct", "compare renders every mode")


def test_a_relative_source_on_the_command_line_is_the_working_folders(tmp_path, monkeypatch):
    import argparse

    from volumelight import commands

    grid = np.random.default_rng(0).random((4, 4, 4)).astype(np.float32)
    scene = _file_scene(tmp_path / "scenes", "a.npy")
    np.save(tmp_path / "scenes" / "a.npy", grid)
    (tmp_path / "work").mkdir()
    np.save(tmp_path / "work" / "b.npy", grid)
    monkeypatch.chdir(tmp_path / "work")
    args = argparse.Namespace(scene=str(scene), scene_set=None)
    assert commands._load_scene(args).volume.source.path == tmp_path / "scenes" / "a.npy"
    for given in ("volume.source=b.npy", 'volume={source = "b.npy", extent = [2, 2, 2]}'):
        args.scene_set = [given]
        assert commands._load_scene(args).volume.source.path == tmp_path / "work" / "b.npy"
    args.scene_set = [f"volume.source={tmp_path / 'scenes' / 'a.npy'}"]  # absolute: as given
    assert commands._load_scene(args).volume.source.path == tmp_path / "scenes" / "a.npy"
