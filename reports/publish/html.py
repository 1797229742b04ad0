"""Static, self-contained HTML: a page per scene (viewer, metrics, decomposition, sweeps,
timings, versions, settings) and the report's index. No network, no server: the viewer's
linear float data travels in a ``data.js`` beside the page (``file://`` allows scripts).
"""

from __future__ import annotations

import base64
import json
import shutil
from html import escape
from pathlib import Path

import numpy as np

from reports.measures.budget import PARTS, TITLES
from reports.publish.models_page import models_section
from reports.publish.text import fmt
from reports.publish.volumetric_page import volumetric_section
from scenes.image import atomic_path

TEMPLATES = Path(__file__).with_name("templates")
SHOWN = ("relmse", "rmse", "smape", "bias", "psnr", "ssim", "ciede2000", "flip")
ROW_ORDER = ("transmittance", "direct", "indirect", "full")


def _copy_assets(folder: Path):
    for name in ("style.css", "viewer.js"):
        shutil.copyfile(TEMPLATES / name, folder / name)


def _write(path: Path, text: str):
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _page(title: str, body: str, scripts: tuple = ()) -> str:
    tags = "".join(f'<script src="{escape(s)}"></script>' for s in scripts)
    return (
        f'<!doctype html><html lang="en"><head><meta charset="utf-8">'
        f'<title>{escape(title)}</title><link rel="stylesheet" href="style.css">'
        f'<link rel="icon" href="data:,"></head><body>{body}{tags}</body></html>'
    )


def write_viewer_data(comp, path: Path):
    rows = {}
    for name, row in comp.rows.items():
        rows[name] = {
            "title": row.title,
            "exposure": row.exposure,
            "error_scale": row.error_scale,
            "approx": base64.b64encode(
                np.ascontiguousarray(row.approx.pixels, "<f4").tobytes()
            ).decode(),
            "reference": base64.b64encode(
                np.ascontiguousarray(row.reference.pixels, "<f4").tobytes()
            ).decode(),
        }
    width, height = comp.scene.camera.resolution
    data = {
        "name": comp.scene.name,
        "width": width,
        "height": height,
        "rows": rows,
        "default_row": "full" if "full" in rows else next(iter(rows)),
    }
    _write(path, "window.VL_SCENE = " + json.dumps(data) + ";\n")


def metric_table(rows: dict) -> str:
    head = "".join(f"<th>{m}</th>" for m in SHOWN)
    lines = []
    for name in [r for r in ROW_ORDER if r in rows]:
        m = rows[name]["metrics"]
        cells = []
        for key in SHOWN:
            v = m[key]
            cls = ' class="noisy"' if v.get("noisy") else ""
            floor = (
                f' title="{escape(v["reason"])}"'
                if v.get("reason")
                else (
                    f' title="noise floor {fmt(v.get("noise_floor"))}; '
                    f'masked {fmt(v.get("masked"))}"'
                )
            )
            cells.append(f"<td{cls}{floor}>{fmt(v['value'])}</td>")
        lines.append(
            f"<tr><td>{name}: approx {escape(rows[name]['approx_mode'])} vs reference "
            f"{escape(rows[name]['reference_mode'])}</td>{''.join(cells)}</tr>"
        )
        floors = "".join(f"<td>{fmt(m[key].get('noise_floor'))}</td>" for key in SHOWN)
        lines.append(f'<tr class="note"><td>&nbsp;&nbsp;reference noise floor</td>{floors}</tr>')
        masked = "".join(f"<td>{fmt(m[key].get('masked'))}</td>" for key in SHOWN)
        lines.append(
            f'<tr class="note"><td>&nbsp;&nbsp;over the volume\'s coverage</td>{masked}</tr>'
        )
    return f"<table><tr><th>row</th>{head}</tr>{''.join(lines)}</table>"


def budget_section(budget: dict | None, plot: str | None) -> str:
    """The error budget's table (and its bar chart) for a scene page."""
    if not budget:
        return ""
    rows = "".join(
        f"<tr><td>{escape(label)}</td><td>{fmt(budget[name]['energy'])}</td>"
        f"<td>{fmt(budget[name]['energy_noise'])}</td><td>{fmt(budget[name]['relmse'])}</td>"
        f"<td>{fmt(budget[name]['relmse_noise'])}</td></tr>"
        for name, label in TITLES.items()
    )
    total = budget["sum_of_lines"]
    img = f'<img class="plot" src="{escape(plot)}" alt="error budget">' if plot else ""
    return (
        f"<h2>Error budget</h2>{img}<table><tr><th>line</th><th>energy error</th><th>noise</th>"
        f"<th>relMSE</th><th>noise floor</th></tr>{rows}"
        f"<tr class=note><td>{' + '.join(PARTS)}</td><td>{fmt(total['energy'])}</td>"
        f"<td></td><td>{fmt(total['relmse'])}</td><td></td></tr></table>"
        f"<p class=note>Energy error = Δ mean radiance / mean reference radiance. The largest "
        f"part here: <b>{escape(budget['dominant'])}</b>.</p>"
    )


def sweep_section(sweep: dict) -> str:
    rows = sweep["rows"]
    head = "".join(f"<th>{escape(r)} relMSE</th><th>{escape(r)} FLIP</th>" for r in rows)
    body = []
    for value, point in zip(sweep["values"], sweep["points"]):
        cells = "".join(
            f"<td{' class=noisy' if point['rows'][r]['relmse'].get('noisy') else ''}>"
            f"{fmt(point['rows'][r]['relmse']['value'])}</td><td>{fmt(point['rows'][r]['flip']['value'])}</td>"
            for r in rows
        )
        body.append(f"<tr><td>{escape(str(value))}</td>{cells}</tr>")
    extra = ""
    if sweep.get("budget_plot"):
        parts = (*PARTS, "total")
        head_b = "".join(f"<th>{p}</th>" for p in parts)
        body_b = "".join(
            f"<tr><td>{escape(str(v))}</td>"
            + "".join(f"<td>{fmt(pt['budget'][p]['energy'])}</td>" for p in parts)
            + "</tr>"
            for v, pt in zip(sweep["values"], sweep["points"])
        )
        extra += (
            f"<p>Every point split into the error budget (signed energy error per line):</p>"
            f'<img class="plot" src="{escape(sweep["budget_plot"])}" alt="budget along the sweep">'
            f"<table><tr><th>{escape(sweep['label'])}</th>{head_b}</tr>{body_b}</table>"
        )
    if "order" in sweep:
        extra += (
            f"<p>Measured convergence order (error ∝ slices<sup>−p</sup>): against the "
            f"reference p = {fmt(sweep['order']['vs_reference'])}; self-convergence "
            f"(|I<sub>n</sub> − I<sub>2n</sub>|) p = {fmt(sweep['order']['self'])}.</p>"
        )
    return (
        f'<h3 id="sweep-{escape(sweep["name"])}">{escape(sweep["title"])}</h3>'
        f'<p class="note">{escape(sweep["what"])}</p>'
        f'<img class="plot" src="{escape(sweep["plot"])}" alt="sweep {escape(sweep["name"])}">'
        f"{extra}<table><tr><th>{escape(sweep['label'])}</th>{head}</tr>{''.join(body)}</table>"
        f'<p class="note">Data: <a href="{escape(sweep["json"])}">{escape(sweep["json"])}</a></p>'
    )


def _flag_note(rows: dict) -> str:
    """The scene page's note on the reference's noise and the metrics not measured."""
    flagged = {
        r: [k for k, v in rows[r]["metrics"].items() if isinstance(v, dict) and v.get("noisy")]
        for r in rows
    }
    flagged = {r: ks for r, ks in flagged.items() if ks}
    flag_note = (
        '<p class="noisy">Reference noise is not well below the measured error (noise floor '
        "&gt; ¼ of the error; amber below; raise --spp) for: "
        + escape("; ".join(f"{r}: {', '.join(ks)}" for r, ks in flagged.items()))
        + "</p>"
        if flagged
        else (
            '<p class="note">The reference noise floor is below a quarter of every '
            "measured error.</p>"
        )
    )
    unmeasured = [
        f"{r}: {k}: {v['reason']}"
        for r in ROW_ORDER
        if r in rows
        for k, v in rows[r]["metrics"].items()
        if isinstance(v, dict) and v.get("reason")
    ]
    if unmeasured:
        flag_note += (
            '<p class="noisy">Not measured (shown as –): ' + escape("; ".join(unmeasured)) + "</p>"
        )
    return flag_note


def _row_parts(rows: dict) -> tuple[str, str, str, str]:
    """The viewer's row buttons, the error decomposition's figures, the EXR links and the
    timing rows: the rows shown, in :data:`ROW_ORDER`."""
    shown = [r for r in ROW_ORDER if r in rows]
    buttons = "".join(f'<button data-row="{r}">{i + 1} {r}</button>' for i, r in enumerate(shown))
    thumbs = "".join(
        f'<figure><img src="{r}_side_by_side.png" alt="{r} comparison">'
        f"<figcaption>{escape(rows[r]['title'])}"
        f" — relMSE {fmt(rows[r]['metrics']['relmse']['value'])}, "
        f"FLIP {fmt(rows[r]['metrics']['flip']['value'])}"
        f", ΔE₀₀ {fmt(rows[r]['metrics']['ciede2000']['value'])}</figcaption></figure>"
        for r in shown
    )
    exrs = " · ".join(
        f'<a href="{r}_{side}.exr">{r} {side}</a>'
        for r in shown
        for side in ("approx", "reference")
    )
    timing_rows = "".join(
        f"<tr><td>{r}</td><td>{fmt(rows[r].get('approx_frame_s'))}</td>"
        f"<td>{fmt(rows[r].get('reference_wall_s'))}</td>"
        f"<td>{escape(str(rows[r].get('reference_cache')))}</td></tr>"
        for r in shown
    )
    return buttons, thumbs, exrs, timing_rows


def write_scene_page(summary: dict, path: Path, sweeps: list, back_link: str | None = None):
    _copy_assets(path.parent)
    rows = summary["rows"]
    row_buttons, thumbs, exrs, timing_rows = _row_parts(rows)
    back = f'<p><a href="{back_link}">← report index</a></p>' if back_link else ""
    sweep_html = "".join(sweep_section(s) for s in sweeps)
    body = f"""{back}<h1>{escape(summary["scene"])}</h1><p>{escape(summary["description"])}</p>
{_flag_note(rows)}
<h2>Viewer</h2>
<div class="viewer"><canvas id="view"></canvas>
<div class="controls"><div><button data-which="approx">approx (a)</button>\
<button data-which="reference">reference (r)</button>\
<button data-which="error">error (e)</button></div>
<div>{row_buttons}</div>
<label>exposure <input id="exposure" type="range" min="-8" max="8" step="0.1"> \
<span id="exposure-value"></span></label>
<p class="note" id="showing"></p>\
<p class="note">Click the image to flip approx/reference; space too. \
The inset magnifies 8× around the cursor.</p>
<canvas id="inset"></canvas></div></div>
<h2>Metrics</h2>{metric_table(rows)}
<p class="note">Display metrics use exposure-normalised sRGB; \
FLIP is HDR-FLIP on linear radiance. Hover a value for its noise floor.</p>
<h2>Error decomposition</h2><div class="thumbs">{thumbs}</div>
{budget_section(summary.get("budget"), summary.get("budget_plot"))}
{"<h2>Sweeps</h2>" + sweep_html if sweeps else ""}
<h2>Timings (seconds)</h2>\
<table><tr><th>row</th><th>approx frame</th><th>reference wall</th><th>reference cache</th></tr>\
{timing_rows}</table>
<p class="note">Reference: {escape(json.dumps(summary["reference_settings"]))}. \
Coverage mask: {summary["coverage_pixels"]} pixels.</p>
<h2>Files</h2><p>{exrs} · <a href="metrics.json">metrics.json</a></p>
<h2>Settings</h2><pre>{escape(json.dumps(summary["approx_settings"], indent=1))}</pre>
<h2>Versions</h2><pre>{escape(json.dumps(summary["versions"], indent=1))}</pre>"""
    _write(path, _page(f"volumelight — {summary['scene']}", body, ("data.js", "viewer.js")))


def write_reference_only_page(
    name: str, description: str, reason: str, folder: Path, back_link: str
):
    _copy_assets(folder)
    body = (
        f'<p><a href="{back_link}">← report index</a></p><h1>{escape(name)}</h1>'
        f"<p>{escape(description)}</p>"
        f'<p class="noisy">The approximation cannot render this scene: {escape(reason)}</p>'
        f'<img src="reference.png" alt="reference multiple scattering">'
        f'<p><a href="reference.exr">reference.exr</a></p>'
    )
    _write(folder / "index.html", _page(f"volumelight — {name}", body))


def _worst_first(s):
    """Sort key: FLIP worst first; FLIP None (a black reference) after the measured."""
    flip = (s.get("headline") or {}).get("flip")
    return (0, -flip) if flip is not None else (1, 0)


def _headline_rows(scenes_) -> str:
    lines = []
    for s in scenes_:
        h = s.get("headline")
        if not h:
            lines.append(
                f'<tr><td><a href="{s["link"]}">{escape(s["name"])}</a></td>'
                f'<td colspan="9" class="note">{escape(s["reason"])}</td></tr>'
            )
            continue

        def cell(name, h=h):
            return f"<td{' class=noisy' if h['noisy'].get(name) else ''}>{fmt(h[name])}</td>"

        lines.append(
            f'<tr><td><a href="{s["link"]}">{escape(s["name"])}</a></td>'
            f"{cell('relmse')}{cell('flip')}{cell('ciede2000')}{cell('ssim')}"
            f"<td>{fmt(h['direct_relmse'])}</td><td>{fmt(h['indirect_relmse'])}</td>"
            f"{cell('bias')}<td>{fmt(h['approx_frame_s'])}</td><td>{fmt(h['reference_s'])}</td></tr>"
        )
    return "".join(lines)


def _sweeps_table_and_plots(report: dict) -> tuple[str, str]:
    sweeps = "".join(
        f'<tr><td><a href="{escape(sw["link"])}">{escape(sw["title"])}</a></td>'
        f"<td>{escape(sw['scene'])}</td>"
        f"<td>{escape(', '.join(map(str, sw['values'])))}</td>"
        f"<td>{escape(sw['rows'][-1])}</td>"
        "<td>"
        + escape(", ".join(fmt(p["rows"][sw["rows"][-1]]["relmse"]["value"]) for p in sw["points"]))
        + "</td></tr>"
        for sw in report["sweeps"]
    )
    sweep_plots = "".join(
        f'<figure><a href="{escape(sw["link"])}">'
        f'<img src="{escape(sw.get("folder", "") + sw["plot"])}" '
        f'alt="sweep {escape(sw["name"])}"></a>'
        f"<figcaption>{escape(sw['title'])} ({escape(sw['scene'])})"
        f"</figcaption></figure>"
        + (
            f'<figure><img src="{escape(sw.get("folder", "") + sw["budget_plot"])}" '
            f'alt="budget along {escape(sw["name"])}">'
            f"<figcaption>{escape(sw['title'])}: every point split into the error "
            f"budget</figcaption></figure>"
            if sw.get("budget_plot")
            else ""
        )
        for sw in report["sweeps"]
    )
    return sweeps, sweep_plots


def _strips(scenes_) -> str:
    return "".join(
        f'<figure class="strip"><a href="{escape(s["link"])}"><img src="{escape(s["strip"])}" '
        f'alt="{escape(s["name"])}: approx, reference, signed error"></a>'
        f"<figcaption><b>{escape(s['name'])}</b>"
        + (
            f" — relMSE {fmt(s['headline']['relmse'])}, "
            f"energy error {fmt(s['budget']['total']['energy'])}, "
            f"largest budget line: {escape(s['budget']['dominant'])}"
            if s.get("budget")
            else ""
        )
        + "</figcaption></figure>"
        for s in scenes_
        if s.get("strip")
    )


def _budget_figure(report: dict) -> str:
    if not report.get("budget_plot"):
        return ""
    return (
        f"<h2>Error budget: which approximation causes which error</h2>"
        f'<img class="plot" src="{escape(report["budget_plot"])}" alt="error budget per scene">'
        f'<p class="note">Signed energy error (Δ mean radiance / mean reference) of each of the '
        f"paper's approximations, stacked; black tick: the total; hollow circle: what one "
        f"sample per pixel would add. Each scene page has the table with noise floors and "
        f"relMSE.</p>"
    )


def write_index(report: dict, path: Path):
    """The report's index page: headline table, strips, budget, models, sweeps, versions."""
    _copy_assets(path.parent)
    scenes_ = sorted(report["scenes"], key=_worst_first)
    lines = [_headline_rows(scenes_)]
    sweeps, sweep_plots = _sweeps_table_and_plots(report)
    strips, budget = _strips(scenes_), _budget_figure(report)
    body = f"""<h1>volumelight: how wrong is Kniss et al. 2003?</h1>
<p>Suite <b>{escape(report["suite"])}</b>, {escape(report["created"])}, \
on {escape(report["machine"])}
(GL: {escape(report["versions"].get("gl_renderer") or "?")}; \
Mitsuba {escape(str(report["versions"].get("mitsuba")))}).
Reference: {escape(json.dumps(report["reference_settings"]))}; \
approx: {escape(json.dumps(report["approx_settings"]))}.
Wall time {fmt(report["wall_s"])} s.</p>
<h2>Headline: the paper's model (full) against all scattering orders, worst first</h2>
<table><tr><th>scene</th><th>relMSE</th><th>FLIP</th><th>ΔE₀₀</th><th>SSIM</th>\
<th>direct relMSE</th><th>indirect relMSE</th><th>bias</th>\
<th>approx s</th><th>reference s</th></tr>
{"".join(lines)}</table>
<p class="note">relMSE = mean (x−y)²/(y²+0.01) on linear radiance; FLIP is HDR-FLIP; \
ΔE₀₀ on exposure-normalised
Lab. "direct" compares approx direct light with single scattering, \
"indirect" the blurred indirect term with orders ≥ 2.
Amber: the reference's own noise is not well below the error.</p>
<h2>At a glance: approx | reference | signed error</h2><div class="strips">{strips}</div>
{budget}
{models_section(report)}
{volumetric_section(report)}
<h2>Sweeps</h2><div class="thumbs">{sweep_plots}</div>\
<table><tr><th>sweep</th><th>scene</th><th>values</th><th>row</th>\
<th>relMSE at each value</th></tr>{sweeps}</table>
<h2>Versions</h2><pre>{escape(json.dumps(report["versions"], indent=1))}</pre>"""
    _write(path, _page("volumelight report", body))
