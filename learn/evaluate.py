"""The trained field measured: images against the all-orders reference on scenes it never saw,
and an ablation of its input groups.

- :func:`evaluation_scenes`: held-out procedural draws (seeds in
  ``learn.families.HELD_OUT_SEEDS``) and the library's scenes (datasets where present);
  :func:`leaks` lists any whose volume hash is in the network's training manifest (there must
  be none: DESIGN, "Probes and learned fields").
- :func:`measure`: per scene and model (:data:`MODELS`: the paper's defaults, the
  ``recommended`` preset, ``learned``), relMSE (ε = 1e-2, the formula of
  ``reports.measures.metrics``' ``relmse``, whole image) and the relative bias of the ``full``
  image, rendered ``supersample``×``supersample`` (the comparisons' 4 by default), against
  ``reference.render(scene, "multiple", spp, seeds)`` (cached), with the reference's own
  relMSE noise floor mean(se²/(r² + ε)).
- :func:`view_scenes`: the real datasets from :data:`VIEWS` cameras each, the library's
  orbited about its up axis in equal steps — one view decides a scene's row in :func:`measure`,
  and the models' errors do not follow the view alike (docs/indirect-models.md).
- :func:`ablation`: the same training run with input groups (:data:`GROUPS`) replaced by their
  training mean; the validation loss of each.

References
----------
Kallweit et al., "Deep Scattering", ACM TOG 36(6), 2017, §7 (ablating the stencil).
"""

from __future__ import annotations

import time

import numpy as np

import scenes
from scenes.stencil import CHANNEL_FEATURES, DESCRIPTOR, LEVELS

from . import families
from . import run as learn_run
from . import train as train_mod

#: relMSE's ε (reports.measures.metrics.EPS).
EPS = 1e-2
#: The held-out draws' irradiance at the box's centre, W m⁻² (:func:`_bright`).
HELD_OUT_IRRADIANCE = 4.0
#: The library scenes evaluated (those whose data is missing are skipped).
LIBRARY = (
    "sphere-thin",
    "sphere-thick",
    "sphere-forward-hg",
    "sphere-low-albedo",
    "cloud-procedural",
    "smoke-procedural",
    "smoke-backlit",
    "cube-back-lit",
    "cube-front-lit",
    "cube-side-lit",
    "point-light-outside",
    "bonsai",
    "chest-ct",
    "engine",
    "cumulus",
)

#: The library's real datasets (:func:`view_scenes`).
DATASETS = ("bonsai", "chest-ct", "engine", "cumulus", "smoke-backlit")
#: Views of each dataset in :func:`view_scenes`: 360°/VIEWS apart.
VIEWS = 3


def models(weights=None) -> dict:
    """label → approx settings: ``paper`` (defaults), ``recommended``, ``learned``."""
    learned = {"indirect_model": "learned"}
    if weights is not None:
        learned["learned_weights"] = str(weights)
    return {"paper": {}, "recommended": {"preset": "recommended"}, "learned": learned}


#: Input groups of the ablation: name → the features replaced by their mean.
GROUPS = {
    "side directions (±t1, ±t2 at every level)": tuple(
        f"sigma{level}_{d}" for level in range(LEVELS) for d in ("+t1", "-t1", "+t2", "-t2")
    ),
    "coarse levels (2, 3)": tuple(n for n in DESCRIPTOR if n[:6] in ("sigma2", "sigma3")),
    "tau_light": ("tau_light",),
    "absorption (absorb0–3, tau_absorb)": tuple(
        name for name in CHANNEL_FEATURES if name != "albedo"
    ),
    "albedo and g": ("albedo", "g"),
}


def evaluation_scenes(per_family: int = 2, library=LIBRARY) -> dict:
    """label → scene: ``per_family`` held-out draws of every family (``FAMILY-SEED``, seeds
    from ``HELD_OUT_SEEDS``), then the library's scenes that load here."""
    out = {}
    for i in range(per_family):
        for f, s in families.seeds(len(families.FAMILIES), families.HELD_OUT_SEEDS[0] + 100 * i):
            out[f"{f}-{s}"] = _bright(scenes.load(families.draw(f, s)))
    for name in library:
        try:
            scene = scenes.load(name)
            scene.values  # noqa: B018 (a dataset not fetched raises here)
        except scenes.SceneError:
            continue
        out[name] = scene
    return out


def view_scenes(names=DATASETS, views: int = VIEWS) -> dict:
    """label → scene: each library scene of ``names`` whose data loads, seen from ``views``
    cameras — its own orbited by 360°·k/views about the axis through its target along its up
    vector (``scenes.Camera.turned``; k = 0 is the library's view) — labelled ``NAME@DEGREES``.
    The angles are fixed in advance, the same for every model."""
    out = {}
    for name, scene in evaluation_scenes(0, tuple(names)).items():
        for k in range(views):
            degrees = round(360.0 * k / views)
            out[f"{name}@{degrees}"] = scene.turned(degrees) if degrees else scene
    return out


def views_table(results: dict) -> str:
    """Markdown: :func:`table` of :func:`view_scenes`' rows, then each scene's mean relMSE over
    its views per model."""
    labels = list(next(iter(results.values())))
    by_scene: dict[str, list] = {}
    for label, row in results.items():
        by_scene.setdefault(label.split("@")[0], []).append(row)
    lines = [table(results), "", "| scene, mean over its views | " + " | ".join(labels) + " |"]
    lines.append("|---" * (len(labels) + 1) + "|")
    for name, rows in by_scene.items():
        means = [np.mean([row[m]["relmse"] for row in rows]) for m in labels]
        lines.append(f"| {name} ({len(rows)}) | " + " | ".join(f"{v:.4f}" for v in means) + " |")
    return "\n".join(lines)


def _bright(scene):
    """A draw lit with :data:`HELD_OUT_IRRADIANCE` at the box's centre instead of 1 (the
    library's scenes are lit with 3–4): relMSE's ε = 1e-2 then weighs its pixels alike."""
    e = HELD_OUT_IRRADIANCE
    if scene.light.type == "point":
        r2 = float(np.sum(np.square(scene.light.position)))
        return scene.with_({"light.intensity": [e * r2] * 3})
    return scene.with_({"light.irradiance": [e] * 3})


def leaks(scene_map: dict, weights=None) -> list[str]:
    """The labels whose volume hash is among the training volumes of ``weights``' manifest."""
    trained = {v["volume_hash"] for v in learn_run.load_manifest(weights)["volumes"]}
    return [label for label, s in scene_map.items() if families.volume_hash(s) in trained]


def score(pixels: np.ndarray, ref) -> dict:
    """relMSE, relative bias and the reference's relMSE noise floor."""
    r = ref.pixels.astype(np.float64)
    t = np.asarray(pixels, dtype=np.float64)
    noise = float((ref.stderr.astype(np.float64) ** 2 / (r * r + EPS)).mean())
    return {
        "relmse": float(((t - r) ** 2 / (r * r + EPS)).mean()),
        "bias": float(t.mean() / max(r.mean(), 1e-30) - 1.0),
        "noise": noise,
    }


def measure_scene(scene, model_map: dict, supersample: int = 4, spp=256, seeds=4) -> dict:
    """model label → :func:`score` (+ ``frame_s``) of the ``full`` image on ``scene``."""
    import approx
    import reference

    ref = reference.render(scene, "multiple", spp=spp, seeds=seeds)
    out = {}
    with approx.Renderer(scene) as r:
        for label, settings in model_map.items():
            image = r.render(scene, mode="full", supersample=supersample, **settings)
            out[label] = {**score(image.pixels, ref), "frame_s": image.meta.get("frame_s")}
    return out


def measure(scene_map: dict, model_map: dict, supersample: int = 4, progress=None) -> dict:
    """label → :func:`measure_scene`; ``progress(label, row, seconds)`` after each scene."""
    out = {}
    for label, scene in scene_map.items():
        start = time.perf_counter()
        out[label] = measure_scene(scene, model_map, supersample)
        if progress is not None:
            progress(label, out[label], time.perf_counter() - start)
    return out


def table(results: dict) -> str:
    """Markdown: scene × model → relMSE / relative bias; the reference's noise floor; means
    over the held-out draws, the library and everything."""
    labels = list(next(iter(results.values())))
    head = "| scene | " + " | ".join(labels) + " | ref. noise | best |"
    lines = [head, "|---" * (len(labels) + 3) + "|"]
    for name, row in results.items():
        cells = [f"{row[m]['relmse']:.4f} / {row[m]['bias']:+.2f}" for m in labels]
        best = min(labels, key=lambda m: row[m]["relmse"])
        noise = row[labels[0]]["noise"]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {noise:.4f} | {best} |")
    groups = {
        "held-out draws": [n for n in results if n.split("-")[-1].isdigit()],
        "library": [n for n in results if not n.split("-")[-1].isdigit()],
        "all": list(results),
    }
    for title, names in groups.items():
        if not names or (title != "all" and len(names) == len(results)):
            continue  # an empty group, or one that is all of them (its row is "all")
        means = [np.mean([results[n][m]["relmse"] for n in names]) for m in labels]
        wins = sum(min(labels, key=lambda m: results[n][m]["relmse"]) == "learned" for n in names)
        cells = " | ".join(f"**{v:.4f}**" for v in means)
        lines.append(f"| **mean, {title} ({len(names)})** | {cells} | | learned best on {wins} |")
    return "\n".join(lines)


def ablation(samples, options: train_mod.Options, groups=GROUPS, progress=None) -> dict:
    """group → (final validation loss, final training loss) of a run with that group's
    features replaced by their training mean; ``"none"`` first (all inputs)."""
    tr, va, _, _ = train_mod.split(samples)
    out = {}
    for name, drop in {"none": (), **groups}.items():
        run_options = train_mod.Options(**{**options.__dict__, "drop": tuple(drop)})
        result = train_mod.train(tr, va, run_options)
        out[name] = {"val": result.curves["val"][-1], "train": result.curves["train"][-1]}
        if progress is not None:
            progress(name, out[name])
    return out


def ablation_table(results: dict) -> str:
    """Markdown: input group removed → validation and training loss (and the change)."""
    base = results["none"]["val"]
    lines = ["| inputs removed | val loss | vs all inputs | train loss |", "|---|---|---|---|"]
    for name, r in results.items():
        change = f"{r['val'] / base - 1:+.1%}" if name != "none" else "—"
        lines.append(f"| {name} | {r['val']:.4f} | {change} | {r['train']:.4f} |")
    return "\n".join(lines)
