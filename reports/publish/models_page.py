"""The models table of the report: every lighting model and peer, measured alike.

Per model (means over the scenes) and per scene and model: relMSE as rendered and after the
model's best single scale (the scale shown), FLIP, the signed energy error, a warm frame
time, repeatability, orbit flicker (on the orbit's scene), whether it is on the scene's
error-against-frame-time front (★, :mod:`reports.measures.front`), and the error-budget lines
that apply (signed energy, relMSE below; "—" where a line does not apply).
"""

from __future__ import annotations

from html import escape

from reports.measures import front
from reports.measures.budget import LINES
from reports.publish.text import fmt

QUANTITIES = ("relmse", "relmse_scaled", "flip", "energy", "frame_s", "repeatability")


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def fronts(models: dict) -> dict:
    """scene → the labels on its error-against-frame-time front."""
    out = {}
    for scene, entries in models.items():
        on = front.front(front.curves(entries))
        out[scene] = [label for label, points in on.items() if points]
    return out


def front_sentence(models: dict, suite: str, machine: str) -> str:
    """The report's result in one sentence: which methods are on the front, in how many
    scenes, on the machine the report ran on."""
    if not models:
        return ""
    on = fronts(models)
    counts: dict = {}
    for labels in on.values():
        for label in labels:
            counts[label] = counts.get(label, 0) + 1
    ranked = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    listed = "; ".join(f"{label} ({n} of {len(models)})" for label, n in ranked)
    return (
        f"On the {suite} suite, measured on {machine}, the methods no other beats on both "
        f"relMSE and frame time are: {listed}."
    )


def _summary_row(label: str, entries: list, on_front: int, scenes: int) -> str:
    kind = entries[0]["kind"]
    if any("unavailable" in e for e in entries):
        reason = next(e["unavailable"] for e in entries if "unavailable" in e)
        return (
            f"<tr><td>{escape(label)}</td><td>{escape(kind)}</td>"
            f'<td colspan="{len(QUANTITIES) + 2}" class="note">{escape(reason)}</td></tr>'
        )
    applies = [l for l in LINES if l in (entries[0]["budget"] or {})]
    cells = "".join(f"<td>{fmt(_mean(e.get(q) for e in entries))}</td>" for q in QUANTITIES)
    return (
        f"<tr><td>{escape(label)}</td><td>{escape(kind)}</td>{cells}"
        f"<td>{on_front} of {scenes}</td><td>{escape(', '.join(applies))}</td></tr>"
    )


def _scene_row(scene: str, label: str, e: dict, starred: bool) -> str:
    head = f"<tr><td>{escape(scene)}</td><td>{escape(label)}{' ★' if starred else ''}</td>"
    if "unavailable" in e:
        span = len(QUANTITIES) + 2 + len(LINES)
        return head + f'<td colspan="{span}" class="note">{escape(e["unavailable"])}</td></tr>'
    budget = e.get("budget") or {}
    lines = "".join(
        f"<td>{fmt(budget[l]['energy'])} <span class=note>{fmt(budget[l]['relmse'])}</span></td>"
        if l in budget
        else "<td>—</td>"
        for l in LINES
    )
    cells = "".join(
        f"<td>{fmt(e.get(q))}"
        + (
            f" <span class=note>× {e['scale']:.3g}</span>"
            if q == "relmse_scaled" and "scale" in e
            else ""
        )
        + "</td>"
        for q in QUANTITIES
    )
    setting = e.get("settings", {})
    shown = f"{setting['spp']} spp" if "spp" in setting else ""
    return (
        head
        + cells
        + f"<td>{fmt(e.get('orbit_flicker'))}</td>"
        + lines
        + (f"<td class=note>{escape(shown)}</td></tr>")
    )


def _rows(models: dict, labels: list) -> tuple[str, str]:
    on = fronts(models)
    summary = "".join(
        _summary_row(
            label,
            [m[label] for m in models.values()],
            sum(label in on[s] for s in models),
            len(models),
        )
        for label in labels
    )
    rows = "".join(
        _scene_row(scene, label, m[label], label in on[scene])
        for scene, m in models.items()
        for label in labels
    )
    return summary, rows


NOTE = (
    "Every model's image against all scattering orders over the same pixels. relMSE after "
    "scale: after the one factor that minimises that row's relMSE (× the factor), given to "
    "every row alike: VTK's units are not physical, and this column is where its light's shape "
    "is compared. Frame time: a warm frame on this machine at the comparison's k×k samples "
    "(VTK: k×k rays per pixel; path tracing: tracing + denoising + the hybrid's direct term, "
    "the first frame's compile apart). Repeatability: per-pixel variance over independent "
    "frames of one view, in relMSE units (0: deterministic). Orbit flicker: the frame-to-frame "
    "change against the reference's over a small orbit across the half-angle switch. ★: on "
    "the scene's error-against-frame-time front (over each method's curve: slice counts, spp). "
    "Budget lines: signed energy error, relMSE below; — where the line does not apply."
)


def models_section(report: dict) -> str:
    """The models section of the report's index: plot, summary and per-scene tables."""
    models = report.get("models")
    if not models:
        return ""
    labels = list(next(iter(models.values())))
    summary, rows = _rows(models, labels)
    heads = (
        "<th>relMSE</th><th>relMSE after scale</th><th>FLIP</th><th>energy error</th>"
        "<th>frame s</th><th>repeatability</th>"
    )
    line_heads = "".join(f"<th>{l}</th>" for l in LINES)
    orbit = report.get("orbits") or {}
    orbit_note = "".join(
        f" Orbit on {escape(name)}: {o['frames']} frames of {o['step_deg']:g}°, "
        f"{'across' if o['crosses_switch'] else 'not across'} the half-angle switch "
        f"({escape(' → '.join(dict.fromkeys(p for p in o['paths'] if p)))}); the reference's "
        f"own noise floor at most {fmt(o['reference_noise_floor'])} (adjacent references share "
        "their seeds)."
        for name, o in orbit.items()
    )
    sentence = front_sentence(models, report.get("suite", "?"), report.get("machine", "?"))
    return (
        "<h2>Lighting models and peers: the paper's, better ones, and others'</h2>"
        f"<p><b>{escape(sentence)}</b></p>"
        f'<img class="plot" src="{escape(report["models_plot"])}" alt="error against frame time">'
        f"<div class=wide><table><tr><th>model</th><th>kind</th>"
        f"{heads.replace('<th>', '<th>mean ')}"
        f"<th>on the front</th><th>budget lines that apply</th></tr>{summary}</table></div>"
        f"<div class=wide><table><tr><th>scene</th><th>model</th>{heads}<th>orbit flicker</th>"
        f"{line_heads}<th></th></tr>{rows}</table></div>"
        f"<p class=note>{NOTE}{orbit_note} Fitted presets were fitted on "
        f"{escape(', '.join(report.get('fit_train', ())))} (volumelight fit); see "
        "docs/indirect-models.md.</p>"
    )
