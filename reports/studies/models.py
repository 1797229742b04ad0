"""The models table: every lighting model and peer on one scene, against the same reference.

Each entry is measured against the scene's reference (all orders, the suite's spp: a cache
hit after the scene's comparison) over the same coverage mask: relMSE, FLIP, the signed
energy error, a warm frame time, and the error-budget lines that apply to it
(:data:`reports.measures.budget.APPLIES`; the others are not measured and show as "—").

- :data:`MODELS`: the Kniss model with each indirect model (the paper's default is the scene's
  own comparison, not rendered again), drawn in the ``full`` mode;
- :data:`PEERS`: unlit slicing (``mode = unlit``: emission–absorption, each sample emitting
  ϖ E p(θ), no shadows), gradient-only shading (``mode = gradient``: unlit × Blinn-Phong with
  S = 1), both at the comparison's k×k samples; and VTK's volumetric scattering
  (:mod:`peers.vtk`, the optional extra), at k×k rays per pixel (its units are not
  physical: read its relMSE after the best scale, which every row gets); and the
  path-tracing peers (:mod:`reports.studies.pathpeers`).
"""

from __future__ import annotations

from dataclasses import dataclass

import approx
import scenes
from peers import pathtrace
from peers import vtk as vtk_peer
from reports.measures import budget, metrics, temporal
from reports.studies import compare, pathpeers

#: The lighting models (label → approx settings), each drawn in the full mode.
MODELS = {
    "paper (default)": {},
    "paper, fitted": {"preset": "fit-paper"},
    "scattered": {"indirect_model": "scattered"},
    "forward": {"indirect_model": "forward"},
    "octaves": {"indirect_model": "octaves"},
    "recommended": {"preset": "recommended"},
    "learned": {"indirect_model": "learned"},
}
#: Slice counts of each model's error-against-time curve (beside its own).
CURVE_SLICES = (64, 128)
#: The peers (label → approx settings; None: the VTK peer).
PEERS = {
    "unlit slicing": {"mode": "unlit"},
    "gradient-only": {"mode": "gradient"},
    "VTK scattering": None,
}
PEER_LABELS = (*PEERS, *pathpeers.LABELS.values())


@dataclass
class _Context:
    """What every model and peer of one scene is measured with."""

    scene: scenes.Scene
    settings: dict
    spp: int
    seeds: int
    cache: bool
    progress: object
    renderer: approx.Renderer

    def budget_images(self, own: dict, resolved: dict, lines) -> dict:
        return _budget_images(
            self.renderer,
            self.scene,
            own,
            resolved,
            lines,
            self.spp,
            self.seeds,
            self.cache,
            self.progress,
        )


def of_scene(scene, settings: dict, spp, seeds, cache, progress, baseline=None) -> dict:
    """label → scores for every model and peer on ``scene`` (``settings``: the suite's approx
    settings). ``baseline``: the scene's comparison (with its budget), which already is the
    paper's default."""
    scene = scenes.load(scene)
    out, comps = {}, {}
    with approx.Renderer(scene) as renderer:
        ctx = _Context(scene, settings, spp, seeds, cache, progress, renderer)
        for label, model in MODELS.items():
            comp = baseline if (baseline is not None and not model) else _compare(ctx, model)
            comps[label] = comp
            out[label] = _model_scores(ctx, model, comp)
        base = comps["paper (default)"]
        for label, peer in PEERS.items():
            out[label] = _peer_scores(ctx, peer, base)
        out.update(_path_peers(ctx, base))
    return out


def _path_peers(ctx: _Context, base) -> dict:
    """The path-tracing peers (:mod:`reports.studies.pathpeers`) against the same reference;
    the hybrid takes the paper's ``direct`` term at the comparison's settings, warm."""
    warm = {}
    for name, own in (
        ("direct", {**base.settings, "mode": "direct"}),
        ("coverage", {**base.settings, **pathtrace.COVERAGE_SETTINGS}),
    ):
        ctx.renderer.render(ctx.scene, **own)
        warm[name] = ctx.renderer.render(ctx.scene, **own)
    coverage = pathtrace.coverage(warm["coverage"])
    return pathpeers.of_scene(
        ctx.scene, base.rows["full"].reference, base.mask, warm["direct"], coverage=coverage
    )


def _compare(ctx: _Context, model: dict):
    return compare.run(
        ctx.scene,
        {**ctx.settings, **model},
        spp=ctx.spp,
        seeds=ctx.seeds,
        rows=("full",),
        cache=ctx.cache,
        progress=ctx.progress,
        renderer=ctx.renderer,
    )


def _model_scores(ctx: _Context, model: dict, comp) -> dict:
    """A lighting model's scores: its comparison's metrics, the budget lines that apply, and a
    warm frame time."""
    kind = comp.settings["indirect_model"]
    row = comp.rows["full"]
    lines = budget.APPLIES[kind]
    the_budget = comp.budget
    if the_budget is None:
        own = {**ctx.settings, **model, "mode": "full"}
        images = {
            "approx": row.approx,
            "reference": row.reference,
            **ctx.budget_images(own, comp.settings, lines),
        }
        the_budget = budget.compute(images, lines)
    frame = ctx.renderer.frame(ctx.scene, **{**comp.settings, "mode": "full"})  # warm
    shown = {
        k: v for k, v in comp.settings.items() if k in model or k.startswith(("octave", "indirect"))
    }
    scores = _scores(
        row.metrics,
        row.approx.pixels,
        row.reference.pixels,
        frame["frame_s"],
        kind,
        the_budget,
        shown,
    )
    scores["repeatability"] = temporal.repeatability(
        [row.approx.pixels, frame["pixels"]], row.reference.pixels
    )
    scores["curve"] = _slice_curve(ctx, comp.settings, row.reference, scores)
    return scores


def _slice_curve(ctx: _Context, resolved: dict, ref, at_default: dict) -> list:
    """The model at each of :data:`CURVE_SLICES` (and its own slice count): relMSE and a warm
    frame time, for the error-against-time plot."""
    points = {
        resolved["slices"]: {"relmse": at_default["relmse"], "frame_s": at_default["frame_s"]}
    }
    for n in CURVE_SLICES:
        if n not in points:
            frame = ctx.renderer.frame(ctx.scene, **{**resolved, "mode": "full", "slices": n})
            points[n] = {
                "relmse": pathpeers.relmse(frame["pixels"], ref.pixels),
                "frame_s": frame["frame_s"],
            }
    return [{"slices": n, **points[n]} for n in sorted(points)]


def _peer_scores(ctx: _Context, peer: dict | None, base) -> dict:
    """A peer's scores against the paper's comparison's reference, over the same pixels."""
    ref, mask = base.rows["full"].reference, base.mask
    k = base.settings["supersample"]
    if peer is None:
        return _vtk(ctx.scene, ref, mask, k)
    own = {"supersample": k, **ctx.settings, **peer}
    ctx.renderer.render(ctx.scene, **own)  # compiles its shaders
    image = ctx.renderer.render(ctx.scene, **own)
    lines = budget.APPLIES[peer["mode"]]
    resolved = ctx.renderer.settings_for(ctx.scene, own).as_dict()
    images = {"approx": image, "reference": ref, **ctx.budget_images(own, resolved, lines)}
    measured = metrics.compare(image.pixels, ref.pixels, ref.stderr, mask)
    return _scores(
        measured,
        image.pixels,
        ref.pixels,
        image.meta["frame_s"],
        peer["mode"],
        budget.compute(images, lines),
        dict(peer),
    )


def _scores(measured, test, ref, frame_s, kind, the_budget, settings, **extra) -> dict:
    mean = float(ref.mean())
    return {
        "relmse": measured["relmse"]["value"],
        "relmse_noise_floor": measured["relmse"].get("noise_floor"),
        **pathpeers.scaled(test, ref),
        "flip": measured["flip"]["value"],
        "energy": float((test.mean() - mean) / mean) if mean > 0 else None,
        "frame_s": frame_s,
        "kind": kind,
        "budget": the_budget,
        "settings": settings,
        **extra,
    }


def _budget_images(renderer, scene, own, resolved, lines, spp, seeds, cache, progress) -> dict:
    """The images ``lines`` need beyond the model's own (``own``: its settings, with mode)."""
    out = compare.budget_approx(renderer, scene, own, resolved["slices"], lines)
    if "phase" in lines:
        iso = references(scene, spp, seeds)[-1]
        out["reference_iso"] = iso.render(cache=cache, progress=progress)["multiple"]
    return out


def references(scene, spp, seeds) -> list:
    """The reference requests :func:`of_scene` renders: the ``full`` row's reference and the
    isotropic-eye reference of the budget's phase line (both shared with the comparison)."""
    wanted = compare.references(scene, ("full",), spp, seeds, budget=True)
    return [wanted["rows"], wanted["iso"]]


def _vtk(scene, ref, mask, supersample) -> dict:
    """The VTK peer's scores (as rendered, and after its best single scale like every row: its
    units are not physical), or why it is not measured."""
    why = vtk_peer.available()
    if why:
        return {"unavailable": why, "kind": "vtk"}
    image = vtk_peer.render(scene, supersample)  # its last, warm frame and the one before
    scores = _scores(
        metrics.compare(image.pixels, ref.pixels, ref.stderr, mask),
        image.pixels,
        ref.pixels,
        image.meta["frame_s"],
        "vtk",
        budget.compute({"approx": image, "reference": ref}, budget.APPLIES["vtk"]),
        {"supersample": supersample, "window": image.meta["window"]},
        vtk=image.meta["vtk"],
    )
    scores["repeatability"] = temporal.repeatability(
        [image.pixels, image.layers["previous_frame"]], ref.pixels
    )
    return scores
