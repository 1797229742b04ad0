"""Suites on a Dask cluster (reports/distributed.py): the same report, bit for bit, as the
serial build — with a worker that dies mid-task on the way."""

import dataclasses
import json
import os
import sys
from pathlib import Path

import pytest

pytest.importorskip("distributed")

import cloudpickle  # noqa: E402

import scenes  # noqa: E402
from reference import cache as cache_mod  # noqa: E402
from reference import rendering as render_mod  # noqa: E402
from reports.studies import sweeps  # noqa: E402
from reports.suites import build as report  # noqa: E402
from reports.suites import cluster as dist  # noqa: E402
from reports.suites.plan import Suite  # noqa: E402
from reports.suites.plan import plan as suite_plan
from volumelight import cli  # noqa: E402

SMALL = {"cube-side-lit": [24, 24], "point-light-inside": [16, 16]}
SUITE = Suite(
    "dist",
    scenes=tuple(SMALL),
    spp=16,
    seeds=2,
    sweeps={"cube-side-lit": ("light_angle",)},
    sweep_spp=16,
    sweep_resolution=(16, 16),
    approx={"slices": 32},
)


def dies_once(task, root, threads, host_workers):
    """The first task with two seeds stores one and kills its worker process."""
    try:
        fd = os.open(Path(root) / "killed-once", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return dist.render_task(task, root, threads, host_workers)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    dist.render_task(
        dataclasses.replace(task, seeds=task.seeds[:1], keys=task.keys[:1]),
        root,
        threads,
        host_workers,
    )
    os._exit(13)


cloudpickle.register_pickle_by_value(sys.modules[__name__])


def _untimed(data):
    """JSON without what differs run to run: times, dates, the machine."""
    if isinstance(data, dict):
        return {
            k: _untimed(v)
            for k, v in data.items()
            if not (k.endswith("_s") or k in ("timings", "created", "machine"))
        }
    if isinstance(data, list):
        return [_untimed(v) for v in data]
    return data


@pytest.fixture()
def small_scenes(monkeypatch):
    # a scene-parameter sweep (a reference per point) at two points, for time
    monkeypatch.setitem(
        sweeps.SWEEPS,
        "light_angle",
        dataclasses.replace(sweeps.SWEEPS["light_angle"], values=(45, 135)),
    )
    small = {
        name: scenes.load(name).with_({"camera.resolution": res}) for name, res in SMALL.items()
    }
    load = scenes.load
    monkeypatch.setattr(
        scenes, "load", lambda x: small[x] if isinstance(x, str) and x in small else load(x)
    )
    return small


def test_two_workers_give_the_serial_report_bit_for_bit_despite_a_dead_worker(
    small_scenes, tmp_path, monkeypatch
):
    monkeypatch.setenv(cache_mod.CACHE_ENV, str(tmp_path / "cache-serial"))
    report.build(SUITE, tmp_path / "serial", progress=False)

    monkeypatch.setenv(cache_mod.CACHE_ENV, str(tmp_path / "cache-dist"))
    requests = suite_plan(SUITE).references()
    todo = dist.tasks(requests, seeds_per_task=2)
    assert {r.scene.name for r in requests} == set(SMALL)
    assert len(todo) == 9  # cube 4 passes, its sweep 2 × 2 points, the point light 1
    before, omp = render_mod.STATS["local_renders"], os.environ.get("OMP_NUM_THREADS")
    dist.build(
        SUITE, tmp_path / "dist", workers=2, seeds_per_task=2, progress=False, func=dies_once
    )
    assert render_mod.STATS["local_renders"] == before  # every pass came from the workers
    assert (tmp_path / "cache-dist" / "killed-once").is_file()  # a worker did die
    assert os.environ.get("OMP_NUM_THREADS") == omp  # the nannies' settings undone

    serial, par = tmp_path / "serial", tmp_path / "dist"
    names = sorted(
        p.relative_to(serial) for p in serial.rglob("*") if p.suffix in (".json", ".exr")
    )
    assert names == sorted(
        p.relative_to(par) for p in par.rglob("*") if p.suffix in (".json", ".exr")
    )
    assert any(n.name == "full_reference.exr" for n in names) and any(
        n.name == "reference.exr" for n in names
    )
    for name in names:
        if name.suffix == ".json":
            assert _untimed(json.loads((serial / name).read_text())) == _untimed(
                json.loads((par / name).read_text())
            ), name
        else:
            a, b = scenes.read_exr(serial / name), scenes.read_exr(par / name)
            assert a.pixels.tobytes() == b.pixels.tobytes(), name
            assert sorted(a.layers) == sorted(b.layers), name
            for layer in a.layers:
                assert a.layers[layer].tobytes() == b.layers[layer].tobytes(), (name, layer)

    # every entry in the cache is whole and verified; nothing half-written is left
    folder = tmp_path / "cache-dist" / "reference"
    entries = list(folder.iterdir())
    assert entries and all(p.suffix == ".exr" and not p.name.startswith(".") for p in entries)
    assert all(cache_mod.get(p.stem) is not None for p in entries)

    # a per-seed entry is exactly the serial one-seed render of that seed
    cube = small_scenes["cube-side-lit"]
    plan = render_mod.prepare(cube, ["single"], 16, 2)
    stored = render_mod.get_seed(plan, 2, False, 1)
    monkeypatch.setenv(cache_mod.CACHE_ENV, str(tmp_path / "cache-serial"))
    alone = render_mod.render(cube, "single", spp=8, seeds=1, seed=1, progress=False)
    assert stored.pixels.tobytes() == alone.pixels.tobytes()


def test_settings_come_from_flags_else_the_environment(monkeypatch):
    monkeypatch.setattr(dist, "max_workers", lambda: 16)  # the cap: tests/test_bounded_work.py
    monkeypatch.setenv("VOLUMELIGHT_WORKERS", "3")
    monkeypatch.setenv("VOLUMELIGHT_WORKER_THREADS", "4")
    s = dist.settings()
    assert (s["workers"], s["threads"], s["scheduler"], s["seeds_per_task"]) == (3, 4, None, 1)
    assert dist.settings(workers=2)["workers"] == 2
    monkeypatch.setenv("VOLUMELIGHT_WORKERS", "two")
    with pytest.raises(scenes.SettingsError):
        dist.settings()
    with pytest.raises(scenes.SettingsError):
        dist.settings(workers=0)
    assert dist.default_threads(16, 4) == 4 and dist.default_threads(2, 2) == 2


def test_distributed_needs_the_cache(tmp_path):
    with pytest.raises(scenes.SettingsError):
        dist.build(SUITE, tmp_path / "r", workers=2, cache=False)


def test_cli_refuses_bad_distributed_settings(tmp_path, capsys):
    assert cli.main(["report", "--workers", "0", "-o", str(tmp_path / "r")]) == 2
    assert "workers" in capsys.readouterr().err
    assert cli.main(["report", "--workers", "2", "--no-cache", "-o", str(tmp_path / "r")]) == 2
    assert "--no-cache" in capsys.readouterr().err
    assert (
        cli.main(
            ["report", "--workers", "2", "--scheduler", "tcp://h:8786", "-o", str(tmp_path / "r")]
        )
        == 2
    )
    assert "not both" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_cli_passes_the_distributed_settings_through(tmp_path, monkeypatch, capsys):
    seen = {}

    def fake_build(suite, out, **kw):
        seen.update(kw, suite=suite)
        return Path(out) / "index.html"

    monkeypatch.setattr(dist, "build", fake_build)
    assert (
        cli.main(
            [
                "report",
                "--suite",
                "quick",
                "--workers",
                "2",
                "--worker-threads",
                "3",
                "--seeds-per-task",
                "4",
                "-o",
                str(tmp_path / "r"),
            ]
        )
        == 0
    )
    assert (
        seen["suite"],
        seen["workers"],
        seen["threads"],
        seen["seeds_per_task"],
        seen["scheduler"],
    ) == ("quick", 2, 3, 4, None)
    assert cli.main(["report", "--scheduler", "tcp://h:8786", "-o", str(tmp_path / "r")]) == 0
    assert seen["scheduler"] == "tcp://h:8786"
