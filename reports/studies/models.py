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
  (:mod:`peers.vtk`, the optional extra), at k×k rays per pixel, after one global
  scale fitted per scene (its units are not physical).
"""

from __future__ import annotations

import approx
import scenes
from peers import vtk as vtk_peer
from reports.measures import budget, metrics
from reports.studies import compare

#: The lighting models (label → approx settings), each drawn in the full mode.
MODELS = {
    "paper (default)": {},
    "paper, fitted": {"preset": "fit-paper"},
    "scattered": {"indirect_model": "scattered"},
    "forward": {"indirect_model": "forward"},
    "octaves": {"indirect_model": "octaves"},
    "recommended": {"preset": "recommended"},
}
#: The peers (label → approx settings; None: the VTK peer).
PEERS = {
    "unlit slicing": {"mode": "unlit"},
    "gradient-only": {"mode": "gradient"},
    "VTK scattering": None,
}


def of_scene(scene, settings: dict, spp, seeds, cache, progress, baseline=None) -> dict:
    """label → scores for every model and peer on ``scene`` (``settings``: the suite's approx
    settings). ``baseline``: the scene's comparison (with its budget), which already is the
    paper's default."""
    scene = scenes.load(scene)
    out, comps = {}, {}
    with approx.Renderer(scene) as renderer:
        for label, model in MODELS.items():
            comp = (
                baseline
                if (baseline is not None and not model)
                else compare.run(
                    scene,
                    {**settings, **model},
                    spp=spp,
                    seeds=seeds,
                    rows=("full",),
                    cache=cache,
                    progress=progress,
                    renderer=renderer,
                )
            )
            comps[label] = comp
            kind = comp.settings["indirect_model"]
            row = comp.rows["full"]
            lines = budget.APPLIES[kind]
            the_budget = comp.budget
            if the_budget is None:
                images = {
                    "approx": row.approx,
                    "reference": row.reference,
                    **_budget_images(
                        renderer,
                        scene,
                        {**settings, **model, "mode": "full"},
                        comp.settings,
                        lines,
                        spp,
                        seeds,
                        cache,
                        progress,
                    ),
                }
                the_budget = budget.compute(images, lines)
            frame = renderer.frame(scene, **{**comp.settings, "mode": "full"})  # warm
            out[label] = _scores(
                row.metrics,
                row.approx.pixels,
                row.reference.pixels,
                frame["frame_s"],
                kind,
                the_budget,
                {
                    k: v
                    for k, v in comp.settings.items()
                    if k in model or k.startswith(("octave", "indirect"))
                },
            )
        base = comps["paper (default)"]
        ref, mask = base.rows["full"].reference, base.mask
        k = base.settings["supersample"]
        for label, peer in PEERS.items():
            if peer is None:
                out[label] = _vtk(scene, ref, mask, k)
                continue
            own = {"supersample": k, **settings, **peer}
            renderer.render(scene, **own)  # compiles its shaders
            image = renderer.render(scene, **own)
            lines = budget.APPLIES[peer["mode"]]
            images = {
                "approx": image,
                "reference": ref,
                **_budget_images(
                    renderer,
                    scene,
                    own,
                    renderer.settings_for(scene, own).as_dict(),
                    lines,
                    spp,
                    seeds,
                    cache,
                    progress,
                ),
            }
            out[label] = _scores(
                metrics.compare(image.pixels, ref.pixels, ref.stderr, mask),
                image.pixels,
                ref.pixels,
                image.meta["frame_s"],
                peer["mode"],
                budget.compute(images, lines),
                dict(peer),
            )
    return out


def _scores(measured, test, ref, frame_s, kind, the_budget, settings, **extra) -> dict:
    mean = float(ref.mean())
    return {
        "relmse": measured["relmse"]["value"],
        "relmse_noise_floor": measured["relmse"].get("noise_floor"),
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
    """The VTK peer's scores after its fitted global scale, or why it is not measured."""
    why = vtk_peer.available()
    if why:
        return {"unavailable": why, "kind": "vtk"}
    image = vtk_peer.render(scene, supersample)  # its second, warm frame
    scale = vtk_peer.fit_scale(image.pixels, ref.pixels, mask)
    scaled = scenes.Image(image.pixels * scale, {**image.meta, "scale": scale})
    return _scores(
        metrics.compare(scaled.pixels, ref.pixels, ref.stderr, mask),
        scaled.pixels,
        ref.pixels,
        image.meta["frame_s"],
        "vtk",
        budget.compute({"approx": scaled, "reference": ref}, budget.APPLIES["vtk"]),
        {"supersample": supersample, "window": image.meta["window"]},
        scale=scale,
        vtk=image.meta["vtk"],
    )
