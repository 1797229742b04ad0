"""The serial executor: a suite's plan built into the report folder.

``volumelight report --suite quick|full -o DIR``. The report is built in a temporary folder
beside DIR and swapped in at the end (:func:`reports.publish.output.replace_dir`), so an
interrupted run leaves the previous report intact. Each :class:`~reports.suites.plan.Entry`
becomes a scene page (the comparison and its budget, the sweeps, the models table), or a
reference-only page where the approximation refuses the scene.
"""

from __future__ import annotations

import os
import platform
import time
from datetime import UTC, datetime
from pathlib import Path

from reports.publish import figures, html, pages
from reports.publish.output import dumps, replace_dir
from reports.studies import compare, fit, models, orbit, sweeps, volumetric
from reports.suites.plan import Plan, Suite
from reports.suites.plan import plan as make_plan
from scenes.image import atomic_path, auto_exposure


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


def _reference_only(entry, the_plan: Plan, folder: Path, cache, progress) -> dict:
    request = entry.references(the_plan.spp, the_plan.sweep_spp, the_plan.suite.seeds)[0]
    image = request.render(cache=cache, progress=progress)["multiple"]
    image.write_exr(folder / "reference.exr")
    image.save_png(folder / "reference.png", exposure=auto_exposure(image.pixels))
    html.write_reference_only_page(
        entry.name, entry.scene.description, entry.refused, folder, "../../index.html"
    )
    return {"name": entry.name, "link": f"scenes/{entry.name}/index.html", "reason": entry.refused}


def _scene(entry, the_plan: Plan, folder: Path, report: dict, cache, progress) -> dict:
    """One scene page: the comparison, its sweeps and the models table; returns its summary."""
    suite, seeds = the_plan.suite, the_plan.suite.seeds
    comp = compare.run(
        entry.scene,
        suite.approx,
        spp=the_plan.spp,
        seeds=seeds,
        cache=cache,
        progress=progress,
        budget=True,
    )
    scene_sweeps = []
    for sweep, small in entry.sweeps:
        result = pages.write_sweep(
            sweeps.run(
                sweep,
                small,
                suite.approx,
                spp=the_plan.sweep_spp,
                seeds=seeds,
                progress=progress,
                cache=cache,
            ),
            folder,
        )
        scene_sweeps.append(result)
        report["sweeps"].append(
            {
                **result,
                "link": f"scenes/{entry.name}/index.html#sweep-{sweep.name}",
                "folder": f"scenes/{entry.name}/",
            }
        )
    summary = pages.write_comparison(
        comp, folder, sweeps=scene_sweeps, back_link="../../index.html"
    )
    table = models.of_scene(
        entry.scene, suite.approx, the_plan.spp, seeds, cache, progress, baseline=comp
    )
    if entry.orbit:
        report.setdefault("orbits", {})[entry.name] = _orbit(
            entry, suite, comp, table, cache, progress
        )
    report.setdefault("models", {})[entry.name] = table
    if suite.volumetric_spp:
        report.setdefault("volumetric", {})[entry.name] = _volumetric(entry, suite, folder, cache)
    report["versions"] = summary["versions"]
    return {
        "name": entry.name,
        "link": f"scenes/{entry.name}/index.html",
        "strip": f"scenes/{entry.name}/full_side_by_side.png",
        "budget": summary["budget"],
        "headline": _headline(summary),
    }


def _volumetric(entry, suite, folder: Path, cache) -> dict:
    """The volumetric check of ``entry`` (:mod:`reports.studies.volumetric`) and its error
    slice's figure in the scene's folder."""
    check = volumetric.of_scene(
        entry.scene, suite.approx, spp=suite.volumetric_spp, cache=bool(cache)
    )
    if check.grid.get("slice") is None:
        return check.summary()
    figures.volumetric_slice(
        check.grid,
        folder / "volumetric.png",
        f"{entry.name}: relative error of each model's indirect term at slice "
        f"{check.grid['slice']}",
    )
    return {
        **check.summary(),
        "figure": f"scenes/{entry.name}/volumetric.png",
        "figure_slice": check.grid["slice"],
    }


def _orbit(entry, suite, comp, table: dict, cache, progress) -> dict:
    """The orbit-flicker study of ``entry``; each method's flicker also goes into its row."""
    result = orbit.of_scene(
        entry.scene,
        {label: {**suite.approx, **m} for label, m in models.MODELS.items()},
        {label: None if p is None else {**suite.approx, **p} for label, p in models.PEERS.items()},
        comp.settings["supersample"],
        cache,
        progress,
    )
    for label, value in result["flicker"].items():
        if label in table:
            table[label]["orbit_flicker"] = value
    return result


def _finish(report: dict, tmp: Path) -> None:
    """The suite's plots, report.json and the index page."""
    report.setdefault("versions", compare.versions())
    if report.get("models"):
        figures.pareto(report["models"], tmp / "models.png", peers=models.PEER_LABELS)
        report["models_plot"] = "models.png"
    budgets = {s["name"]: s["budget"] for s in report["scenes"] if s.get("budget")}
    if budgets:
        figures.budget_bars(budgets, tmp / "budget.png", "Error budget per scene")
        report["budget_plot"] = "budget.png"
    with atomic_path(tmp / "report.json") as t:
        t.write_text(dumps(report))
    html.write_index(report, tmp / "index.html")


def build(
    suite: str | Suite | Plan,
    out: Path,
    *,
    progress: bool | None = None,
    cache: bool = True,
    spp: int | None = None,
    integrator: str | None = None,
) -> Path:
    """Build the report of ``suite`` (a name in :data:`~reports.suites.plan.SUITES`, a
    :class:`~reports.suites.plan.Suite`, or its :class:`~reports.suites.plan.Plan`) into ``out``;
    returns the index page's path."""
    from tqdm import tqdm

    started = time.perf_counter()
    the_plan = suite if isinstance(suite, Plan) else make_plan(suite, spp, integrator)
    suite = the_plan.suite
    report = {
        "suite": suite.name,
        "created": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.node()} ({os.cpu_count()} CPUs, {platform.machine()})",
        "reference_settings": {"spp": the_plan.spp, "seeds": suite.seeds, **suite.reference},
        "approx_settings": suite.approx,
        "fit_train": list(fit.TRAIN),
        "scenes": [],
        "sweeps": [],
    }
    with replace_dir(out, f"report --suite {suite.name}") as tmp:
        for entry in tqdm(
            the_plan.entries, desc=f"report {suite.name}", unit="scene", disable=progress is False
        ):
            folder = tmp / "scenes" / entry.name
            folder.mkdir(parents=True)
            if entry.refused is not None:
                report["scenes"].append(_reference_only(entry, the_plan, folder, cache, progress))
            else:
                report["scenes"].append(_scene(entry, the_plan, folder, report, cache, progress))
        report["wall_s"] = time.perf_counter() - started
        _finish(report, tmp)
    return Path(out) / "index.html"
