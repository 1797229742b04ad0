"""The HTML report: every scene of a suite compared and decomposed, plus the sweeps.

``volumelight report --suite quick|full -o DIR``. The report is built in a temporary folder
beside DIR and swapped in at the end, so an interrupted run leaves the previous report intact.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import approx
import reference
import scenes
from scenes.image import atomic_path

from . import compare, figures, html, sweeps


@dataclass(frozen=True)
class Suite:
    name: str
    scenes: tuple
    spp: int
    seeds: int
    sweeps: dict = field(default_factory=dict)   # scene -> sweep names
    sweep_spp: int | None = None
    sweep_resolution: tuple | None = None        # sweeps at a smaller image, for time
    approx: dict = field(default_factory=dict)


SUITES = {
    # ≤ 10 minutes on 2 cores with an empty cache, and no dataset needed: four procedural
    # scenes (thin, forward-scattering, a cloud, a back-lit smoke plume), and the phase, blur,
    # slice and light-angle sweeps on a small image. The datasets belong to the full suite.
    "quick": Suite(
        "quick", scenes=("sphere-thin", "sphere-forward-hg", "cloud-procedural", "smoke-procedural"),
        spp=512, seeds=8,
        sweeps={"sphere-thin": ("phase_g", "blur_radius", "slices", "light_angle")},
        sweep_spp=256, sweep_resolution=(64, 64)),
    "full": Suite(
        "full", scenes=tuple(scenes.library()), spp=1024, seeds=8,
        sweeps={"sphere-thin": tuple(sweeps.SWEEPS), "cloud-procedural": tuple(sweeps.SWEEPS)},
        sweep_spp=512, sweep_resolution=(96, 96)),
}


@contextlib.contextmanager
def replace_dir(out: Path):
    """Yield a temporary folder beside ``out``; on success it replaces ``out`` (the previous
    content survives any error or Ctrl-C until then)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    if out.exists():
        os.replace(out, old)
    os.replace(tmp, out)
    shutil.rmtree(old, ignore_errors=True)


def load_suite(suite: Suite) -> dict:
    """Every scene of the suite, validated and its data found, before the first render: a
    missing dataset fails in a second, not after minutes of rendering."""
    loaded = {name: scenes.load(name) for name in suite.scenes}
    for scene in loaded.values():
        scene.volume.verify()
    return loaded


def _headline(summary: dict) -> dict:
    full = summary["rows"]["full"]["metrics"]
    rows = summary["rows"]
    shown = ("relmse", "flip", "ciede2000", "ssim", "bias", "rmse")
    return {
        **{name: full[name]["value"] for name in shown},
        "noisy": {name: bool(full[name].get("noisy")) for name in shown},
        "direct_relmse": rows["direct"]["metrics"]["relmse"]["value"],
        "indirect_relmse": rows["indirect"]["metrics"]["relmse"]["value"],
        "approx_frame_s": rows["full"]["approx_frame_s"],
        "reference_s": rows["full"]["reference_wall_s"],
    }


def build(suite: "str | Suite", out: Path, *, progress: bool | None = None, cache: bool = True,
          spp: int | None = None) -> Path:
    """Build the report of a suite (a name in :data:`SUITES`, or a :class:`Suite`) into ``out``."""
    from tqdm import tqdm

    suite = SUITES[suite] if isinstance(suite, str) else suite
    suite_name = suite.name
    sweep_spp = spp or suite.sweep_spp or suite.spp   # --spp overrides both
    spp = spp or suite.spp
    started = time.perf_counter()
    loaded = load_suite(suite)
    report = {"suite": suite_name, "created": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
              "machine": f"{platform.node()} ({os.cpu_count()} CPUs, {platform.machine()})",
              "reference_settings": {"spp": spp, "seeds": suite.seeds}, "approx_settings": suite.approx,
              "scenes": [], "sweeps": []}
    with replace_dir(out) as tmp:
        for name, scene in tqdm(loaded.items(), desc=f"report {suite_name}", unit="scene",
                                disable=progress is False):
            folder = tmp / "scenes" / name
            folder.mkdir(parents=True)
            try:
                comp = compare.run(scene, suite.approx, spp=spp, seeds=suite.seeds, cache=cache,
                                   progress=progress, budget=True)
            except approx.UnsupportedGeometry as why:
                image = reference.render(scene, "multiple", spp=spp, seeds=suite.seeds, cache=cache,
                                         progress=progress)
                image.write_exr(folder / "reference.exr")
                image.save_png(folder / "reference.png", exposure=compare.preview_exposure(image.pixels))
                html.write_reference_only_page(name, scene.description, str(why), folder, "../../index.html")
                report["scenes"].append({"name": name, "link": f"scenes/{name}/index.html",
                                         "reason": str(why)})
                continue
            scene_sweeps = []
            for sweep_name in suite.sweeps.get(name, ()):
                small = scene.with_({"camera.resolution": list(suite.sweep_resolution)}) \
                    if suite.sweep_resolution else scene
                result = sweeps.run(sweeps.SWEEPS[sweep_name], small, suite.approx,
                                    spp=sweep_spp, seeds=suite.seeds, progress=progress,
                                    out=folder, cache=cache)
                scene_sweeps.append(result)
                report["sweeps"].append({**result, "link": f"scenes/{name}/index.html#sweep-{sweep_name}",
                                         "folder": f"scenes/{name}/"})
            summary = compare.write(comp, folder, sweeps=scene_sweeps, back_link="../../index.html")
            report["scenes"].append({"name": name, "link": f"scenes/{name}/index.html",
                                     "strip": f"scenes/{name}/full_side_by_side.png",
                                     "budget": summary["budget"],
                                     "headline": _headline(summary)})
            report["versions"] = summary["versions"]
        report["wall_s"] = time.perf_counter() - started
        report.setdefault("versions", compare.versions())
        with atomic_path(tmp / "report.json") as t:
            t.write_text(json.dumps(report, indent=1, default=float))
        budgets = {s["name"]: s["budget"] for s in report["scenes"] if s.get("budget")}
        if budgets:
            figures.budget_bars(budgets, tmp / "budget.png", "Error budget per scene")
            report["budget_plot"] = "budget.png"
        html.write_index(report, tmp / "index.html")
    return Path(out) / "index.html"
