"""One training run end to end (``volumelight train``): draw, probe, fit, write weights and
manifest.

The weights go through ``scenes.network.Network.save`` (the ``.npz`` keys are the contract),
the manifest (:func:`manifest`) beside them as ``<stem>.json``: the command line, the seed,
library versions, the data's sizes (volumes, points, spp, samples), every training volume's
record with its hash (``learn.families.volume_hash``: evaluation checks that no evaluated
scene is among them), the loss curves and the wall times. Both files are written atomically
(``scenes.image.atomic_path``): an error or Ctrl-C leaves neither half-written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from scenes import network as netmod
from scenes.image import atomic_path

from . import dataset, families
from . import train as train_mod

#: The manifest's format name.
MANIFEST_FORMAT = "volumelight-learned-field-manifest/1"


def manifest_path(weights) -> Path:
    """The manifest beside a weights file: same stem, ``.json``."""
    return Path(weights).with_suffix(".json")


def versions() -> dict:
    """Python and the libraries that made the data and the weights."""
    out = {"python": platform.python_version(), "numpy": np.__version__}
    for name in ("torch", "mitsuba", "drjit"):
        try:
            out[name] = __import__(name).__version__
        except (ImportError, AttributeError):
            out[name] = None
    return out


def _progress_bar(total: int, desc: str, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="step" if "train" in desc else "vol", leave=False)


def plan_draws(
    volumes, family_names=families.FAMILIES, resolution=32, start=families.TRAIN_SEEDS[0], extra=()
):
    """The training draws ``(family, seed, resolution)``: ``sum(volumes)`` draws cycling
    through the families with seeds from ``start`` (:func:`learn.families.seeds`), in blocks,
    one per resolution (``resolution`` an int or a sequence; ``volumes`` an int — the same
    count for each — or one count per resolution). A block keeps its volumes when another is
    added after it. ``extra``: more blocks ``(families, count, resolution)`` after those, each
    cycling through its own families with the seeds that follow — so that a family can be
    added without redrawing (and reprobing) the volumes before it.

    >>> plan_draws((2, 1), ("cloud", "plume"), (32, 64))
    [('cloud', 10000, 32), ('plume', 10001, 32), ('cloud', 10002, 64)]
    >>> plan_draws(1, ("cloud",), 32, extra=[(("casting", "blob"), 3, 64)])[1:]
    [('casting', 10001, 64), ('blob', 10002, 64), ('casting', 10003, 64)]
    """
    resolutions = (resolution,) if isinstance(resolution, int) else tuple(resolution)
    counts = (volumes,) * len(resolutions) if isinstance(volumes, int) else tuple(volumes)
    if len(counts) == 1:
        counts *= len(resolutions)
    per_draw = [r for count, r in zip(counts, resolutions, strict=True) for _ in range(count)]
    pairs = families.seeds(len(per_draw), start, tuple(family_names))
    draws = [(f, s, r) for (f, s), r in zip(pairs, per_draw, strict=True)]
    for names, count, r in extra:
        block = families.seeds(count, start + len(draws), tuple(names))
        draws += [(f, s, r) for f, s in block]
    return draws


def collect(
    volumes,
    points: int,
    spp: int,
    family_names=families.FAMILIES,
    resolution=32,
    start: int = families.TRAIN_SEEDS[0],
    cache: Path | None = None,
    progress: bool = False,
    extra=(),
):
    """The samples of the training draws (:func:`plan_draws`), probed or cached."""
    draws = plan_draws(volumes, family_names, resolution, start, extra)
    bar = _progress_bar(len(draws), "probe", progress)
    try:
        return dataset.build(
            draws, points, spp, cache, None if bar is None else lambda i, n, r: bar.update(1)
        )
    finally:
        if bar is not None:
            bar.close()


def fit(samples, options: train_mod.Options, progress: bool = False):
    """Split by volume, train ``options.tries`` networks from seeds ``options.seed`` on, keep
    the lowest final validation loss; (result, training volume indices, validation indices).
    With several tries, ``result.curves["tries"]`` lists each seed's final losses."""
    tr, va, tr_idx, va_idx = train_mod.split(samples)
    results = []
    for i in range(max(1, options.tries)):
        seed = options.seed + i
        bar = _progress_bar(options.steps, f"train (seed {seed})", progress)

        def tick(step, steps, loss, bar=bar):
            bar.n = step
            bar.set_postfix(loss=f"{loss:.4f}")
            bar.refresh()

        try:
            run_options = dataclasses.replace(options, seed=seed, tries=1)
            results.append(train_mod.train(tr, va, run_options, None if bar is None else tick))
        finally:
            if bar is not None:
                bar.close()
    best = min(range(len(results)), key=lambda i: results[i].curves["val"][-1])
    result = results[best]
    if len(results) > 1:
        tries = [
            {"seed": options.seed + i, "train": r.curves["train"][-1], "val": r.curves["val"][-1]}
            for i, r in enumerate(results)
        ]
        curves = {**result.curves, "tries": tries, "kept_seed": options.seed + best}
        result = dataclasses.replace(result, curves=curves, wall_s=sum(r.wall_s for r in results))
    return result, tr_idx, va_idx


def manifest(samples, result, options, tr_idx, va_idx, info: dict) -> dict:
    """The JSON manifest of a trained network (the module's docstring)."""
    net = result.network
    records = samples.records
    return {
        "format": MANIFEST_FORMAT,
        "weights_format": netmod.FORMAT,
        "command": info.get("command", " ".join(sys.argv)),
        "seed": result.curves.get("kept_seed", options.seed),
        "versions": versions(),
        "network": {
            "width": net.width,
            "blocks": net.blocks,
            "weights": int(net.packed().size),
            "dropped_inputs": list(options.drop),
        },
        "training": {
            "steps": options.steps,
            "batch": options.batch,
            "lr": options.lr,
            "loss": "squared error of φ̃ + (3ḡ² + 0.1)·that of Ẽ, over s² + "
            f"{train_mod.EPSILON:g}, s the mean φ̃ of the {dataset.NEIGHBOURS} nearest other "
            "probe points (learn/train.py, learn.dataset.neighbour_scale)",
            "tries": options.tries,
        },
        "data": {
            "volumes": len(records),
            "train_volumes": len(tr_idx),
            "val_volumes": len(va_idx),
            "points_per_volume": records[0]["points"] if records else 0,
            "spp": records[0]["spp"] if records else 0,
            "samples": len(samples),
            "samples_per": "point and colour channel",
            "train_samples": int(np.isin(samples.volume, tr_idx).sum()),
            "families": sorted({r["family"] for r in records}),
            "resolutions": sorted({r["resolution"] for r in records}),
            "seed_range": list(families.TRAIN_SEEDS),
            "held_out_seed_range": list(families.HELD_OUT_SEEDS),
        },
        "volumes": [
            {**r, "split": "val" if i in va_idx else "train"} for i, r in enumerate(records)
        ],
        "curves": result.curves,
        "wall_s": {
            "probe_sum": round(sum(r["probe_s"] for r in records), 1),
            "data": round(info.get("data_s", 0.0), 1),
            "train": round(result.wall_s, 1),
            "total": round(info.get("total_s", 0.0), 1),
        },
    }


def write(net: netmod.Network, doc: dict, path) -> tuple[Path, Path]:
    """The weights (``Network.save``) and the manifest (with the weights' SHA-256), each
    written to a temporary file and renamed."""
    path = Path(path)
    with atomic_path(path) as tmp:
        net.save(tmp)
        digest = hashlib.sha256(Path(tmp).read_bytes()).hexdigest()
        side = manifest_path(path)
        with atomic_path(side) as tmp_json:
            tmp_json.write_text(json.dumps({**doc, "weights_sha256": digest}, indent=1) + "\n")
    return path, side


def run(
    output,
    volumes=100,
    points: int = 2000,
    spp: int = 256,
    options: train_mod.Options | None = None,
    family_names=families.FAMILIES,
    resolution=32,
    cache: Path | None = None,
    progress: bool = False,
    command: str | None = None,
    extra=(),
) -> dict:
    """Draw, probe, train and write ``output`` (+ its manifest); returns the manifest.
    ``extra``: more blocks of draws (:func:`plan_draws`)."""
    options = options or train_mod.Options()
    train_mod.require_torch()
    start = time.perf_counter()
    samples = collect(
        volumes, points, spp, family_names, resolution, cache=cache, progress=progress, extra=extra
    )
    data_s = time.perf_counter() - start
    result, tr_idx, va_idx = fit(samples, options, progress)
    info = {"data_s": data_s, "total_s": time.perf_counter() - start}
    if command is not None:
        info["command"] = command
    doc = manifest(samples, result, options, tr_idx, va_idx, info)
    write(result.network, doc, output)
    return doc


def load_manifest(weights=None) -> dict:
    """The manifest beside ``weights`` (None: the shipped weights)."""
    return json.loads(manifest_path(weights or netmod.WEIGHTS).read_text())
