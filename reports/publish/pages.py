"""The files of a comparison and of a sweep: EXRs, previews, plots, JSON and pages."""

from __future__ import annotations

from pathlib import Path

from reports.publish import figures, html
from reports.publish.output import dumps
from scenes.image import atomic_path


def write_comparison(
    comp, out: Path, *, sweeps: list | None = None, back_link: str | None = None
) -> dict:
    """EXRs, previews, side-by-side PNGs, metrics.json, the viewer's data and index.html;
    returns the summary it wrote."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, row in comp.rows.items():
        row.approx.write_exr(out / f"{name}_approx.exr")
        row.reference.write_exr(out / f"{name}_reference.exr")
        row.approx.save_png(out / f"{name}_approx.png", exposure=row.exposure)
        row.reference.save_png(out / f"{name}_reference.png", exposure=row.exposure)
        figures.side_by_side(
            row.approx.pixels,
            row.reference.pixels,
            out / f"{name}_side_by_side.png",
            exposure=row.exposure,
            title=f"{comp.scene.name}: {row.title}",
            limit=row.error_scale,
        )
    if "full" in comp.rows:
        (out / "side_by_side.png").write_bytes((out / "full_side_by_side.png").read_bytes())
    summary = comp.summary()
    if comp.budget:
        figures.budget_bars({comp.scene.name: comp.budget}, out / "budget.png", "Error budget")
        summary["budget_plot"] = "budget.png"
    with atomic_path(out / "metrics.json") as tmp:
        tmp.write_text(dumps(summary))
    html.write_viewer_data(comp, out / "data.js")
    html.write_scene_page(summary, out / "index.html", sweeps or [], back_link)
    return summary


def write_sweep(result: dict, out: Path) -> dict:
    """``sweep_<name>.png`` (and its budget plot) and ``.json`` of a sweep's ``result`` into
    ``out``; returns the result with the plots it drew."""
    sweep_budget = any(p.get("budget") for p in result["points"])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures.sweep_plot(result, out / result["plot"])
    if sweep_budget:
        result["budget_plot"] = f"sweep_{result['name']}_budget.png"
        figures.budget_sweep_plot(result, out / result["budget_plot"])
    with atomic_path(out / result["json"]) as tmp:
        tmp.write_text(dumps(result))
    return result
