"""The volumetric check's section of the report's index: per scene and model, the relMSE of
the model's indirect term against probes at 3D points, its bias and the probes' noise floor,
and per scene the error slice (reports/studies/volumetric.py; docs/reports.md)."""

from __future__ import annotations

from html import escape

from reports.publish.text import fmt

NOTE = (
    "Each model's in-scattered radiance of orders ≥ 2 toward the eye, per unit σs, captured "
    "from its own observer pass (E·L<sub>indirect</sub>, reading slice k's light buffer) at "
    "samples where σt &gt; 0 on a few slices, against probes at the same points: the exact "
    "p = ∫ p(ω·ω<sub>o</sub>) L dω, estimated by drawing ω from the phase function about "
    "ω<sub>o</sub> (any phase, forward HG included). The row “P1 truncation” scores the "
    "probes' own P1 closure (φ + 3gE·ω<sub>o</sub>)/4π against the exact value: zero in "
    "expectation at g = 0, the best a model with exact φ and E but a P1 eye term could do "
    "otherwise. relMSE = mean (m−p)²/(p²+εp̄²), "
    "ε = 0.01 relative to the mean probe value p̄; bias = (mean m − p̄)/p̄; the noise floor is "
    "the relMSE a perfect model would show against these probes. Amber: the noise floor is "
    "not well below the relMSE."
)


#: The row of the probes' own P1 closure against the exact in-scattering.
P1_LABEL = "P1 truncation"


def _row(scene: str, label: str, m: dict) -> str:
    noisy = m["noise_floor"] > 0.3 * m["relmse"]
    cls = ' class="noisy"' if noisy else ""
    return (
        f"<tr><td>{escape(scene)}</td><td>{escape(label)}</td><td>{escape(m['kind'])}</td>"
        f"<td{cls}>{fmt(m['relmse'])}</td><td>{fmt(m['bias'])} ± {fmt(m['bias_noise'])}</td>"
        f"<td>{fmt(m['noise_floor'])}</td></tr>"
    )


def _scene_rows(scene: str, check: dict) -> str:
    """A scene's rows: every model, then the probes' own P1 closure (where measured)."""
    rows = "".join(_row(scene, label, m) for label, m in check["models"].items())
    p1 = check["probe"].get("p1")
    return rows + (_row(scene, P1_LABEL, {**p1, "kind": "probe"}) if p1 else "")


def volumetric_section(report: dict) -> str:
    """The section (empty when the suite runs no volumetric check)."""
    checks = report.get("volumetric")
    if not checks:
        return ""
    rows = "".join(_scene_rows(scene, c) for scene, c in checks.items())
    figures = "".join(
        f'<figure><img src="{escape(c["figure"])}" alt="volumetric error slice, '
        f'{escape(scene)}"><figcaption>{escape(scene)}: slice {c["figure_slice"]} of '
        f"{c['probe']['slice_count']} (g = {fmt(c['g'])}; {c['probe']['points']} points on "
        f"slices {escape(', '.join(map(str, c['probe']['slices'])))}, "
        f"{c['probe']['spp']} directions each)</figcaption></figure>"
        for scene, c in checks.items()
        if c.get("figure")
    )
    return (
        "<h2>Volumetric check: where in the volume each model is wrong</h2>"
        "<div class=wide><table><tr><th>scene</th><th>model</th><th>kind</th><th>relMSE</th>"
        f"<th>bias ± noise</th><th>noise floor</th></tr>{rows}</table></div>"
        f'<div class="thumbs">{figures}</div><p class=note>{NOTE}</p>'
    )
