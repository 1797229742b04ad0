"""compare, the report, and the report in a real (headless) browser."""

import json
import math
import re

import numpy as np
import pytest
from browser import Chromium

import scenes
from peers import pathtrace
from reports.measures import budget
from reports.publish import figures, html
from reports.studies import models, orbit, pathpeers
from reports.suites import build as report
from reports.suites.plan import Suite
from volumelight import cli

TINY = {"camera.resolution": [24, 24]}


def test_compare_writes_every_promised_file_with_consistent_numbers(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = cli.main(
        [
            "compare",
            "cube-side-lit",
            "--scene-set",
            "camera.resolution=[24, 24]",
            "--slices",
            "64",
            "--spp",
            "32",
            "--seeds",
            "4",
            "--json",
            "-o",
            str(out),
        ]
    )
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((out / "metrics.json").read_text())
    assert printed == written
    for row in ("transmittance", "direct", "indirect", "full"):
        for name in (
            f"{row}_approx.exr",
            f"{row}_reference.exr",
            f"{row}_approx.png",
            f"{row}_reference.png",
            f"{row}_side_by_side.png",
        ):
            assert (out / name).stat().st_size > 0, name
    for name in ("side_by_side.png", "index.html", "data.js", "viewer.js", "style.css"):
        assert (out / name).is_file(), name
    # the numbers in metrics.json are those of the images written beside them
    a = scenes.read_exr(out / "full_approx.exr")
    r = scenes.read_exr(out / "full_reference.exr")
    rmse = math.sqrt(float(np.mean((a.pixels.astype(float) - r.pixels) ** 2)))
    assert written["rows"]["full"]["metrics"]["rmse"]["value"] == pytest.approx(rmse, rel=1e-6)
    assert written["rows"]["direct"]["reference_mode"] == "single"
    assert written["approx_settings"]["slices"] == 64
    assert written["reference_settings"]["spp"] == 32
    assert a.meta["settings"]["mode"] == "full" and r.meta["mode"] == "multiple"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def tiny_suite():
    return Suite(
        "test",
        scenes=("cube-side-lit", "point-light-inside"),
        spp=16,
        seeds=2,
        sweeps={"cube-side-lit": ("blur_radius",)},
        sweep_spp=16,
        sweep_resolution=(16, 16),
        approx={"slices": 32},
        orbits=("cube-side-lit",),
    )


@pytest.fixture(scope="module")
def built_report(tmp_path_factory, monkeypatch_module):
    out = tmp_path_factory.mktemp("report") / "report"
    small = {
        name: scenes.load(name).with_(TINY) for name in ("cube-side-lit", "point-light-inside")
    }
    load = scenes.load
    monkeypatch_module.setattr(
        scenes, "load", lambda x: small[x] if isinstance(x, str) and x in small else load(x)
    )
    for name, value in {"RESOLUTION": (16, 16), "SPP": 16, "SEEDS": 2, "FRAMES": 3}.items():
        monkeypatch_module.setattr(orbit, name, value)
    monkeypatch_module.setattr(pathtrace, "SPP", (1, 4))
    monkeypatch_module.setattr(pathpeers, "FRAMES", 2)
    index = report.build(tiny_suite(), out, progress=False)
    return out, index


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def test_report_has_an_index_scene_pages_and_sweep_data(built_report):
    out, index = built_report
    data = json.loads((out / "report.json").read_text())
    assert [s["name"] for s in data["scenes"]] == ["cube-side-lit", "point-light-inside"]
    assert "headline" in data["scenes"][0] and "point light" in data["scenes"][1]["reason"]
    # every lighting model on every compared scene; the paper's default is the headline itself
    models = data["models"]["cube-side-lit"]
    assert set(models) == {*report.models.MODELS, *report.models.PEER_LABELS}
    assert models["paper (default)"]["relmse"] == pytest.approx(
        data["scenes"][0]["headline"]["relmse"], rel=1e-12
    )
    assert models["recommended"]["settings"]["indirect_model"] == "octaves"
    assert len({round(m["relmse"], 9) for m in models.values()}) >= 7  # the models differ
    # every row measured alike: as rendered and after its best scale; deterministic models
    # repeat exactly, the path tracer does not; each path-tracing peer has its spp curve
    for label, m in models.items():
        assert m["relmse_scaled"] <= m["relmse"] + 1e-12 and m["scale"] > 0, label
        assert "orbit_flicker" in m, label
    assert all(models[label]["repeatability"] == 0.0 for label in report.models.MODELS)
    raw = models[pathpeers.LABELS["raw"]]
    assert raw["repeatability"] > 0 and [p["spp"] for p in raw["curve"]] == [1, 4]
    assert raw["curve"][1]["relmse"] < raw["curve"][0]["relmse"]  # 4 spp beat 1 spp
    assert [p["slices"] for p in models["paper (default)"]["curve"]] == [32, 64, 128]
    the_orbit = data["orbits"]["cube-side-lit"]
    assert the_orbit["frames"] == 3 and set(the_orbit["flicker"]) == set(models)
    assert "the methods no other beats on both" in index.read_text()
    assert (out / "models.png").is_file()
    sweep = json.loads((out / "scenes/cube-side-lit/sweep_blur_radius.json").read_text())
    assert sweep["values"] == [0.0, 0.1, 0.25, 0.5, 1.0] and len(sweep["points"]) == 5
    assert (out / "scenes/cube-side-lit/sweep_blur_radius.png").is_file()
    assert (out / "scenes/point-light-inside/reference.exr").is_file()
    assert "cube-side-lit" in index.read_text()
    # self-contained: no page, script or style sheet refers to anything on a network
    for path in [p for p in out.rglob("*") if p.suffix in (".html", ".js", ".css")]:
        text = path.read_text()
        assert not re.search(r"(https?:|ftp:|wss?:)?//[a-z0-9.-]+\.[a-z]{2,}", text, re.I), path
        assert not re.search(r"(src|href)\s*=\s*[\"']?(https?:|//)", text, re.I), path


def test_an_interrupted_report_leaves_the_previous_one_intact(built_report, monkeypatch):
    out, index = built_report
    before = index.read_text()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report.compare, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        report.build(tiny_suite(), out, progress=False)
    assert index.read_text() == before
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


def test_report_in_headless_chromium(built_report, tmp_path):
    """No console errors, no broken images, the viewer toggles, and a screenshot is saved."""
    out, index = built_report
    browser = Chromium(tmp_path / "profile")
    try:
        browser.open(index.as_uri())
        assert browser.evaluate("document.querySelectorAll('table tr').length") > 2
        # at a glance: a loaded approx | reference | error strip per compared scene, the budget
        # bars and the sweep plots; nothing wider than a 1280-px window
        strips = browser.evaluate(
            "Array.from(document.querySelectorAll('figure.strip img')).map(i => i.naturalWidth)"
        )
        assert len(strips) == 1 and all(w > 300 for w in strips)
        assert browser.evaluate(
            "Array.from(document.images).filter(i => i.src.endsWith('budget.png'))"
            ".every(i => i.naturalWidth > 0)"
        )
        assert (
            browser.evaluate(
                "Array.from(document.images).filter(i => i.src.includes('sweep_'))"
                ".filter(i => i.naturalWidth > 0).length"
            )
            >= 1
        )
        assert browser.evaluate("document.documentElement.scrollWidth") <= 1280
        browser.screenshot(tmp_path / "index.png")
        assert (tmp_path / "index.png").stat().st_size > 20_000
        page = out / "scenes/cube-side-lit/index.html"
        browser.open(page.as_uri())
        broken = browser.evaluate(
            "Array.from(document.images).filter(i => !i.complete || i.naturalWidth === 0)"
            ".map(i => i.src)"
        )
        assert broken == []
        assert browser.evaluate("document.images.length") >= 5
        assert browser.evaluate("document.getElementById('view').dataset.state") == "full:approx"
        browser.key("r")
        assert browser.evaluate("document.getElementById('view').dataset.state") == "full:reference"
        browser.evaluate("document.querySelector('[data-which=error]').click()")
        browser.key("2")
        assert browser.evaluate("document.getElementById('view').dataset.state") == "direct:error"
        # the canvas shows the data: some non-black pixel in the error view
        assert browser.evaluate(
            "Array.from(document.getElementById('view').getContext('2d')"
            ".getImageData(0, 0, 24, 24).data).some(v => v > 0 && v < 255)"
        )
        shot = tmp_path / "report.png"
        browser.screenshot(shot)
        assert shot.stat().st_size > 10_000
        browser.open((out / "scenes/point-light-inside/index.html").as_uri())
        assert browser.evaluate("Array.from(document.images).every(i => i.naturalWidth > 0)")
        assert browser.errors() == []
    finally:
        browser.close()


def test_the_models_table_marks_lines_that_do_not_apply_and_peers_not_measured(
    tmp_path, monkeypatch
):
    """A peer without VTK says so (no crash, no number); a line that does not apply to a
    model is "—", never a number; the plot leaves out what was not measured."""
    monkeypatch.setattr(
        models.vtk_peer, "available", lambda: "VTK not installed (pip install '.[vtk]')"
    )
    rng = np.random.default_rng(0)
    ref = scenes.Image(rng.uniform(0.1, 1.0, (8, 8, 3)).astype(np.float32), {})
    ref.layers["stderr"] = np.full((8, 8, 3), 0.01, np.float32)
    images = {
        n: scenes.Image(ref.pixels * f, {})
        for n, f in (
            ("approx", 1.1),
            ("approx_1spp", 1.12),
            ("approx_fine", 1.05),
            ("unscattered", 0.3),
        )
    }
    images["reference"] = images["reference_iso"] = ref

    def entry(kind, relmse):
        return {
            "relmse": relmse,
            "flip": 0.1,
            "energy": 0.1,
            "frame_s": relmse,
            "kind": kind,
            "budget": budget.compute(images, budget.APPLIES[kind]),
        }

    table = {
        "s": {
            "paper (default)": entry("paper", 0.02),
            "unlit slicing": entry("unlit", 0.2),
            "VTK scattering": models._vtk(None, ref, None, 1),
        }
    }
    page = html.models_section({"models": table, "models_plot": "models.png"})
    assert page.count("VTK not installed") == 2  # the summary and the scene's row
    rows = re.findall(r"<tr><td>s</td><td>([^<]+)</td>(.*?)</tr>", page)
    dashes = {label.removesuffix(" ★"): cells.count("<td>—</td>") for label, cells in rows}
    # unlit: no phase, unscattered, diffusion line; VTK not measured: one note across its row
    assert dashes == {"paper (default)": 0, "unlit slicing": 3, "VTK scattering": 0}
    # the front: paper (0.02 at 0.02 s) beats unlit (0.2 at 0.2 s); VTK is not measured
    starred = {label for label, _ in rows if label.endswith(" ★")}
    assert starred == {"paper (default) ★"}
    assert set(budget.APPLIES["unlit"]) == {"reconstruction", "slicing", "total"}
    figures.pareto(table, tmp_path / "models.png", peers=("unlit slicing", "VTK scattering"))
    assert (tmp_path / "models.png").stat().st_size > 1000
