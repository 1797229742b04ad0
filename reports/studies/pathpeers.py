"""The path-tracing peers on one scene: raw, denoised and hybrid, at every spp of their curve.

Each peer (:mod:`peers.pathtrace`) renders :data:`FRAMES` independent frames at each ``k`` of
:data:`peers.pathtrace.SPP` and is measured against the scene's reference like every model:
relMSE (the mean over its frames: the error a user sees on a typical frame), relMSE after its
best single scale (the scale shown), FLIP (first frame), frame time (warm; tracing, denoising
and, for the hybrid, the approximation's direct term apart; the first frame's JIT compile
apart) and repeatability (:func:`reports.measures.temporal.repeatability`). The table's row
is the peer at :data:`SHOWN_SPP`; the curve has every ``k``.
"""

from __future__ import annotations

import numpy as np

from peers import pathtrace
from reports.measures import budget, metrics, temporal
from scenes import Image

#: Table labels of the peers.
LABELS = {
    "raw": "path tracing",
    "denoised": "path tracing + OIDN",
    "hybrid": "hybrid (direct + traced orders ≥ 2, OIDN)",
}
#: Independent frames per spp (repeatability; the relMSE is their mean).
FRAMES = 3
#: The spp of each peer's row in the table (its curve has all of :data:`peers.pathtrace.SPP`).
SHOWN_SPP = 4


def relmse(test: np.ndarray, ref: np.ndarray) -> float:
    """relMSE over the whole image, as :data:`reports.measures.metrics.METRICS` defines it."""
    x, r = np.asarray(test, np.float64), np.asarray(ref, np.float64)
    return float(metrics.METRICS["relmse"].fn(x, r, None, {}))


def scaled(test: np.ndarray, ref: np.ndarray) -> dict:
    """relMSE after the best single scale, and that scale (every row of the table gets it)."""
    s = temporal.best_scale(test, ref)
    return {"scale": s, "relmse_scaled": relmse(s * np.asarray(test, np.float64), ref)}


def _point(frames, ref, spp: int) -> dict:
    pixels = [f.pixels for f in frames]
    errors = [relmse(p, ref.pixels) for p in pixels]
    return {
        "spp": spp,
        "relmse": float(np.mean(errors)),
        **scaled(pixels[0], ref.pixels),
        "frame_s": float(np.median([f.frame_s for f in frames])),
        "trace_s": float(np.median([f.trace_s for f in frames])),
        "denoise_s": float(np.median([f.denoise_s for f in frames])),
        "approx_s": float(np.median([f.approx_s for f in frames])),
        "repeatability": temporal.repeatability(pixels, ref.pixels),
    }


def of_scene(scene, ref, mask, direct, spp=None, frames: int | None = None, coverage=None) -> dict:
    """label → scores of each peer on ``scene`` against ``ref`` (the scene's reference image),
    FLIP over ``mask``; ``direct``: the approximation's warm ``direct`` image (for the hybrid),
    ``coverage``: its warm ``transmittance`` image's 1 − T (the denoiser's auxiliary image)."""
    spp, frames = spp or pathtrace.SPP, frames or FRAMES
    why = pathtrace.denoiser()
    tracer = pathtrace.PathTracer(scene)
    out = {}
    for kind, label in LABELS.items():
        if kind != "raw" and why:
            out[label] = {"unavailable": why, "kind": "pathtrace"}
            continue
        curve, first = [], None
        for k in spp:
            drawn = [tracer.frame(kind, k, i, direct, coverage) for i in range(frames)]
            curve.append(_point(drawn, ref, k))
            if k == SHOWN_SPP or first is None:
                first = (drawn[0].pixels, curve[-1])
        pixels, shown = first
        measured = metrics.compare(pixels, ref.pixels, ref.stderr, mask)
        mean = float(ref.pixels.mean())
        out[label] = {
            **shown,
            "relmse_noise_floor": measured["relmse"].get("noise_floor"),
            "flip": measured["flip"]["value"],
            "energy": float((pixels.mean() - mean) / mean) if mean > 0 else None,
            "kind": "pathtrace",
            "budget": budget.compute(
                {"approx": Image(pixels), "reference": ref}, budget.APPLIES["pathtrace"]
            ),
            "settings": {"spp": shown["spp"], "peer": kind, "frames": frames},
            "curve": curve,
            "compile_s": {f"{m} {k} spp": s for (m, k), s in tracer.compile_s.items()},
            "integrator": tracer.integrator,
        }
    return out
