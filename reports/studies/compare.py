"""One scene, both renderers, the error decomposition, and the files that show it.

:func:`run` renders and measures, returning a :class:`Comparison` whose :meth:`~Comparison.summary`
is everything the writers need; :func:`write` writes its files. Decomposition rows:

============== ================= ===================== ==========================================
row            approx mode       reference mode        isolates
============== ================= ===================== ==========================================
transmittance  transmittance     transmittance         the slicing of the eye ray alone
direct         direct            single                shadows, phase, slicing (no indirect)
indirect       indirect          higher (orders ≥ 2)   the indirect-blur approximation
full           full              multiple              the paper's model against everything
============== ================= ===================== ==========================================
"""

from __future__ import annotations

import platform
import time
from dataclasses import dataclass, field

import numpy as np

import approx
import scenes
from reference.integrators import DEFAULT_MAJORANT_BRICK
from reports.measures import budget as budget_mod
from reports.measures import metrics
from reports.studies.requests import Request
from scenes import Image
from scenes.image import auto_exposure

ROWS = {
    "transmittance": ("transmittance", "transmittance", "transmittance along the eye ray"),
    "direct": ("direct", "single", "direct light (shadows, phase, slicing) vs single scattering"),
    "indirect": ("indirect", "higher", "the blurred indirect term vs scattering orders ≥ 2"),
    "full": ("full", "multiple", "the paper's model vs all orders"),
}


@dataclass
class Row:
    name: str
    approx_mode: str
    reference_mode: str
    title: str
    approx: Image
    reference: Image
    metrics: dict
    exposure: float  # preview stops shared by both sides' PNGs
    error_scale: float  # ± limit of the signed error map's colour bar


@dataclass
class Comparison:
    scene: scenes.Scene
    settings: dict
    rows: dict
    mask: np.ndarray
    timings: dict
    reference_settings: dict
    versions: dict = field(default_factory=dict)
    budget: dict | None = None

    def summary(self) -> dict:
        """Everything measured: the content of metrics.json, the report's headline source."""
        return {
            "scene": self.scene.name,
            "description": self.scene.description,
            "scene_hash": self.scene.hash(),
            "approx_settings": self.settings,
            "reference_settings": self.reference_settings,
            "coverage_pixels": int(self.mask.sum()),
            "rows": {
                name: {
                    "approx_mode": r.approx_mode,
                    "reference_mode": r.reference_mode,
                    "title": r.title,
                    "metrics": r.metrics,
                    "exposure": r.exposure,
                    "error_scale": r.error_scale,
                    "approx_frame_s": r.approx.meta.get("frame_s"),
                    "reference_wall_s": r.reference.meta.get("wall_s"),
                    "reference_cache": r.reference.meta.get("cache"),
                }
                for name, r in self.rows.items()
            },
            "budget": self.budget,
            "timings": self.timings,
            "versions": self.versions,
        }


def versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in (
        "volumelight",
        "numpy",
        "mitsuba",
        "drjit",
        "moderngl",
        "OpenEXR",
        "colour-science",
        "scikit-image",
        "flip-evaluator",
        "matplotlib",
    ):
        try:
            out[dist] = md.version(dist)
        except md.PackageNotFoundError:
            out[dist] = None
    out["gl_renderer"] = approx.info()["renderer"]
    return out


#: k×k samples per pixel for the approximation in comparisons (unless the scene or the call
#: says otherwise): both renderers then integrate the same pixel footprint.
COMPARE_SUPERSAMPLE = 4


def run(
    scene,
    settings: dict | None = None,
    *,
    spp: int | None = None,
    seeds: int | None = None,
    seed: int | None = None,
    rows=tuple(ROWS),
    cache: bool = True,
    progress: bool | None = None,
    flip_ranges: dict | None = None,
    renderer: approx.Renderer | None = None,
    budget: bool = False,
) -> Comparison:
    """Render both sides of every requested row and measure them; with ``budget`` (needs the
    ``full`` row), also the error budget (:mod:`reports.measures.budget`).

    ``flip_ranges`` (row → (start, stop)) fixes FLIP's exposure range, e.g. across a sweep.
    """
    scene = scenes.load(scene)
    settings = {
        "supersample": scene.approx.get("supersample", COMPARE_SUPERSAMPLE),
        **(settings or {}),
    }
    timings = {}
    start = time.perf_counter()
    resolved, approx_images, extra = _approx_side(scene, settings, rows, renderer, budget)
    timings["approx_s"] = time.perf_counter() - start
    start = time.perf_counter()
    wanted = references(scene, rows, spp, seeds, seed, budget=budget)
    ref_images = wanted["rows"].render(cache=cache, progress=progress)
    if budget:
        extra["reference_iso"] = wanted["iso"].render(cache=cache, progress=progress)["multiple"]
    timings["reference_s"] = time.perf_counter() - start
    mask = metrics.coverage_mask(approx_images["transmittance"].pixels)
    start = time.perf_counter()
    out = {
        name: _row(name, approx_images[name], ref_images[ROWS[name][1]], mask, flip_ranges)
        for name in rows
    }
    the_budget = None
    if budget:
        full = out["full"]
        the_budget = budget_mod.compute(
            {**extra, "approx": full.approx, "reference": full.reference}
        )
    timings["metrics_s"] = time.perf_counter() - start
    any_ref = next(iter(ref_images.values())).meta
    keys = ("spp", "seeds", "variant", "rr_depth", "integrator", "integrator_options")
    return Comparison(
        scene, resolved, out, mask, timings, {k: any_ref[k] for k in keys}, versions(), the_budget
    )


def _approx_side(scene, settings: dict, rows, renderer, budget: bool) -> tuple:
    """(resolved settings, row → approx image, the budget's extra approx images)."""
    own = renderer is None
    renderer = renderer or approx.Renderer(scene)
    try:
        resolved = renderer.settings_for(scene, settings).as_dict()
        images = {}
        for name in dict.fromkeys(("transmittance",) + tuple(rows)):
            images[name] = renderer.render(scene, **{**settings, "mode": ROWS[name][0]})
        extra = {}
        if budget:
            own_full = {**settings, "mode": "full"}
            extra = budget_approx(renderer, scene, own_full, resolved["slices"])
    finally:
        if own:
            renderer.release()
    return resolved, images, extra


def _row(name: str, image: Image, ref: Image, mask, flip_ranges) -> Row:
    """One decomposition row measured: the metrics over ``mask``, the preview exposure and the
    error map's colour-bar limit."""
    a_mode, r_mode, title = ROWS[name]
    test = image.pixels
    measured = metrics.compare(
        test, ref.pixels, ref.stderr, mask, flip_range=(flip_ranges or {}).get(name)
    )
    scale = metrics.error_limit((test.astype(float) - ref.pixels).mean(axis=2))
    return Row(name, a_mode, r_mode, title, image, ref, measured, auto_exposure(ref.pixels), scale)


def references(
    scene, rows=tuple(ROWS), spp=None, seeds=None, seed=None, *, budget: bool = False
) -> dict:
    """The reference requests :func:`run` renders for ``rows`` (and with ``budget``, the
    isotropic-eye reference): ``{"rows": Request, "iso": Request}``. The suite's plan reads the
    same function, so what a report renders is listed once."""
    out = {"rows": Request(scene, tuple(ROWS[name][1] for name in rows), spp, seeds, seed)}
    if budget:
        out["iso"] = Request(scene, ("multiple",), spp, seeds, seed, **ISOTROPIC_EYE)
    return out


#: The reference with the paper's phase assumption imposed (reports.measures.budget, "phase").
#: The same tracking as the default reference (``integrator="auto"``: brick majorants).
ISOTROPIC_EYE = {
    "integrator": "vl_volpath",
    "integrator_options": {
        "eye_indirect_phase": "isotropic",
        "majorant_brick": DEFAULT_MAJORANT_BRICK,
    },
}


def budget_approx(renderer, scene, own: dict, slices: int, lines=budget_mod.LINES) -> dict:
    """The approximation's images the budget ``lines`` need beyond the image of ``own`` (its
    settings, mode included; ``slices``: its resolved slice count)."""
    out = {}
    if "reconstruction" in lines:
        out["approx_1spp"] = renderer.render(scene, **{**own, "supersample": 1})
    if "slicing" in lines:
        out["approx_fine"] = renderer.render(
            scene, **{**own, "slices": slices * budget_mod.SLICING_FACTOR}
        )
    if "unscattered" in lines:
        out["unscattered"] = renderer.render(scene, **{**own, "mode": "direct", "phase": False})
    return out
