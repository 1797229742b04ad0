"""Parameter sweeps: one parameter moves, everything else stays, both renderers re-measured.

Registry :data:`SWEEPS`. A sweep of an approx setting re-uses one reference render (from the
cache); a sweep of a scene parameter re-renders the reference at every point. FLIP's
exposure range is fixed per sweep (taken at the first point). Results are plotted, tabulated
and kept as JSON beside the plot.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import approx
import scenes
from reports.studies import compare


def _albedo(scene, value):
    points = [dict(p, albedo=value) for p in scene.to_dict()["transfer"]["points"]]
    for p in points:
        p.pop("indirect", None)  # re-derive the default τᵢ from the new albedo
    return scene.with_({"transfer.points": points})


def _density(scene, factor):
    return scene.with_({"medium.density_scale": scene.medium.density_scale * factor})


def light_at_angle(scene, degrees):
    """Rotate the light's direction of propagation to ``degrees`` from the view direction
    (0 = front-lit, light behind the eye; 180 = back-lit, shining at the eye) in the plane of
    the view direction and the camera's up vector."""
    right, up, forward = scene.camera.basis()
    phi = math.radians(degrees)
    direction = math.cos(phi) * forward - math.sin(phi) * up
    return scene.with_(
        {
            "light": {
                "type": "directional",
                "direction": [float(x) for x in direction],
                "irradiance": list(scene.light.irradiance or (1.0, 1.0, 1.0)),
            }
        }
    )


@dataclass(frozen=True)
class Sweep:
    name: str
    title: str
    label: str
    values: tuple
    what: str
    rows: tuple
    setting: str | None = None  # an approx setting, or
    apply: Callable | None = None  # a change to the scene
    log_x: bool = False
    budget: bool = False  # split every point into the error budget

    def points(self, scene, settings: dict) -> list:
        """``(value, scene, approx settings)`` at every point of the sweep."""
        out = []
        for value in self.values:
            if self.setting:
                out.append((value, scene, {**settings, self.setting: value}))
            else:
                out.append((value, self.apply(scene, value), dict(settings)))
        return out

    def references(self, scene, spp, seeds) -> list:
        """The reference requests :func:`run` renders (one per point; an approx-setting sweep
        repeats one request, which a plan de-duplicates)."""
        wanted = [
            compare.references(s, self.rows, spp, seeds, budget=self.budget)
            for _, s, _ in self.points(scene, {})
        ]
        return [r for w in wanted for r in w.values()]


SWEEPS = {
    s.name: s
    for s in [
        Sweep(
            "phase_g",
            "Phase approximation: Henyey–Greenstein g",
            "g",
            (0.0, 0.3, 0.6, 0.8, 0.95),
            "The paper applies the phase function to the direct term only and treats the blurred "
            "indirect light as isotropic; the sweep shows how that error grows with anisotropy.",
            ("direct", "indirect", "full"),
            apply=lambda s, g: s.with_({"medium.phase": {"type": "hg", "g": g}}),
            budget=True,
        ),
        Sweep(
            "blur_radius",
            "Indirect blur radius",
            "blur_radius (world units over the volume)",
            (0.0, 0.1, 0.25, 0.5, 1.0),
            "The spread of the blurred indirect light; 0 = no blur.",
            ("indirect", "full"),
            setting="blur_radius",
        ),
        Sweep(
            "blur_taps",
            "Indirect blur taps",
            "taps per slice",
            (1, 2, 4, 8, 16),
            "Perturbed taps averaged per slice in the light pass.",
            ("indirect", "full"),
            setting="blur_taps",
            log_x=True,
        ),
        Sweep(
            "indirect_scale",
            "Indirect attenuation τᵢ",
            "τᵢ scale",
            (0.25, 0.5, 1.0, 2.0, 4.0),
            "A multiplier on the indirect attenuation colour (default: the diffusion coefficient).",
            ("indirect", "full"),
            setting="indirect_scale",
            log_x=True,
        ),
        Sweep(
            "slices",
            "Slices (convergence)",
            "slices",
            (32, 64, 128, 256, 512),
            "Direct light against single scattering as the slice count doubles.",
            ("direct",),
            setting="slices",
            log_x=True,
        ),
        Sweep(
            "albedo",
            "Single-scattering albedo",
            "albedo ϖ",
            (0.3, 0.6, 0.9, 0.99),
            "Higher albedo means more multiple scattering for the indirect term to fake.",
            ("direct", "indirect", "full"),
            apply=_albedo,
        ),
        Sweep(
            "density_scale",
            "Optical thickness",
            "density scale × scene's",
            (0.25, 0.5, 1.0, 2.0, 4.0),
            "σt scaled with everything else fixed: from thin to thick.",
            ("direct", "indirect", "full"),
            apply=_density,
            log_x=True,
        ),
        Sweep(
            "light_angle",
            "Light angle: front-lit to back-lit",
            "angle between light and view (°)",
            (0, 45, 90, 135, 180),
            "0° = light behind the eye ('under' path); 180° = light shining at "
            "the eye ('over' path).",
            ("direct", "full"),
            apply=light_at_angle,
        ),
    ]
}


def convergence_order(values, errors) -> float:
    """Least-squares slope p of log(error) = −p log(value) + c."""
    x, y = np.log(np.asarray(values, float)), np.log(np.maximum(np.asarray(errors, float), 1e-30))
    return float(-np.polyfit(x, y, 1)[0])


def _point(value, comp, rows) -> dict:
    """One point of a sweep: its value, the rows' metrics and timings, the error budget."""
    return {
        "value": value,
        "rows": {r: comp.rows[r].metrics for r in rows},
        "approx_frame_s": {r: comp.rows[r].approx.meta["frame_s"] for r in rows},
        "reference_wall_s": {r: comp.rows[r].reference.meta["wall_s"] for r in rows},
        "budget": comp.budget,
    }


def _slices_order(values, points, direct_images) -> dict:
    """The slices sweep's measured convergence order: against the reference (the direct row's
    RMSE) and self-convergence (the RMSE between the direct images of successive points)."""
    errors = [p["rows"]["direct"]["rmse"]["value"] for p in points]
    steps = [
        float(np.sqrt(np.mean((a - b) ** 2))) for a, b in zip(direct_images, direct_images[1:])
    ]
    return {
        "vs_reference": convergence_order(values, errors),
        "self": convergence_order(values[:-1], steps),
        "self_differences_rmse": steps,
    }


def run(sweep: Sweep, scene, settings: dict, *, spp, seeds, progress=None, cache=True) -> dict:
    """Measure every point; :func:`reports.publish.pages.write_sweep` writes the result."""
    from tqdm import tqdm

    scene = scenes.load(scene)
    points, flip_ranges, direct_images = [], None, []
    with approx.Renderer(scene) as renderer:
        for value, s, kw in tqdm(
            sweep.points(scene, settings),
            desc=f"sweep {sweep.name} ({scene.name})",
            leave=False,
            disable=progress is False,
        ):
            comp = compare.run(
                s,
                kw,
                spp=spp,
                seeds=seeds,
                rows=sweep.rows,
                cache=cache,
                progress=False,
                flip_ranges=flip_ranges,
                renderer=renderer,
                budget=sweep.budget,
            )
            if flip_ranges is None:
                flip_ranges = {
                    r: tuple(comp.rows[r].metrics["_context"]["flip_exposure"]) for r in sweep.rows
                }
            points.append(_point(value, comp, sweep.rows))
            if sweep.name == "slices":
                direct_images.append(comp.rows["direct"].approx.pixels)
    result = {
        "name": sweep.name,
        "title": sweep.title,
        "label": sweep.label,
        "what": sweep.what,
        "scene": scene.name,
        "values": list(sweep.values),
        "rows": list(sweep.rows),
        "points": points,
        "log_x": sweep.log_x,
        "approx_settings": settings,
        "reference": {"spp": spp, "seeds": seeds},
        "flip_exposure": flip_ranges,
        "plot": f"sweep_{sweep.name}.png",
        "json": f"sweep_{sweep.name}.json",
    }
    if sweep.name == "slices":
        result["order"] = _slices_order(sweep.values, points, direct_images)
    return result
