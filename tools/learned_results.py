"""Evaluate the shipped learned field and ablate its inputs; write docs/results/learned.md.

    VOLUMELIGHT_CACHE=... VOLUMELIGHT_DATA=... python tools/learned_results.py \\
        [--part eval|ablation|views|page|all] [--supersample 4] [--per-family 2] [--steps 1500]

``eval``: ``learn.evaluate`` on held-out procedural draws (seeds 20 000…) and the library's
scenes: relMSE / relative bias of the ``full`` image of ``paper`` (defaults), the
``recommended`` preset and ``learned`` against the all-orders reference (256 spp over 4
seeds, from the cache; rendered where missing), after refusing any scene whose volume hash is
in the shipped manifest. ``ablation``: short retrainings on the shipped network's cached data
with input groups replaced by their mean. ``views``: the real datasets from
``learn.evaluate.VIEWS`` cameras each (``learn.evaluate.view_scenes``: the library's view
orbited about its up axis in equal steps), the same three models. Each part's numbers go to
``build/learned/{eval,ablation,views}.json``; ``page`` writes the Markdown from them. ``all`` runs
the ablation first (training is much slower in a process that has loaded Mitsuba and GL).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from learn import dataset, evaluate, families
from learn import run as learn_run
from learn import train as train_mod
from scenes import network as netmod

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build" / "learned"
PAGE = ROOT / "docs" / "results" / "learned.md"


def _said(label: str, row: dict, seconds: float) -> None:
    print(
        f"{label:24s} "
        + " ".join(f"{m} {r['relmse']:.4f}/{r['bias']:+.2f}" for m, r in row.items())
        + f"  ({seconds:.0f} s)",
        flush=True,
    )


def _measured(scene_map: dict, args) -> dict:
    """``learn.evaluate.measure`` of the three models on ``scene_map`` after refusing any scene
    whose volume is in the shipped manifest; with the scenes, the settings and the wall time."""
    bad = evaluate.leaks(scene_map)
    if bad:
        sys.exit(f"learned_results: training volumes evaluated: {', '.join(bad)}")
    start = time.perf_counter()
    results = evaluate.measure(scene_map, evaluate.models(), args.supersample, progress=_said)
    return {
        "supersample": args.supersample,
        "scenes": list(scene_map),
        "leaks": bad,
        "results": results,
        "wall_s": time.perf_counter() - start,
    }


def part_eval(args) -> dict:
    return _measured(evaluate.evaluation_scenes(args.per_family), args)


def part_views(args) -> dict:
    return {**_measured(evaluate.view_scenes(), args), "views": evaluate.VIEWS}


def part_ablation(args) -> dict:
    doc = learn_run.load_manifest()
    data = doc["data"]
    draws = [(v["family"], v["seed"], v["resolution"]) for v in doc["volumes"]]
    samples = dataset.build(draws, data["points_per_volume"], data["spp"], dataset.cache_dir())
    options = train_mod.Options(
        width=doc["network"]["width"],
        blocks=doc["network"]["blocks"],
        steps=args.steps,
        batch=doc["training"]["batch"],
        lr=doc["training"]["lr"],
        seed=doc["seed"],
        evaluate_every=max(1, args.steps // 5),
    )
    start = time.perf_counter()
    results = evaluate.ablation(
        samples, options, progress=lambda name, r: print(f"{name}: {r}", flush=True)
    )
    return {"steps": args.steps, "results": results, "wall_s": time.perf_counter() - start}


def _manifest_text(doc: dict) -> str:
    c, d, w = doc["curves"], doc["data"], doc["wall_s"]
    return "\n".join(
        [
            f"- command: `{doc['command']}`",
            f"- network: H = {doc['network']['width']}, K = {doc['network']['blocks']} "
            f"({doc['network']['weights']} numbers: weights, biases and the input "
            f"normalisation); torch {doc['versions']['torch']}, "
            f"Mitsuba {doc['versions']['mitsuba']}",
            f"- data: {d['volumes']} volumes ({d['train_volumes']} training, "
            f"{d['val_volumes']} validation) of {', '.join(d['families'])}, seeds "
            f"{d['seed_range'][0]}–{d['seed_range'][1] - 1}, at "
            f"{' and '.join(f'{r}³' for r in d.get('resolutions', [32]))} voxels; "
            f"{d['points_per_volume']} points "
            f"× {d['spp']} spp each; {d['samples']} samples (point × channel)",
            f"- loss: training {c['initial_train']:.4f} → {c['train'][-1]:.4f}, validation "
            f"{c['initial_val']:.4f} → {c['val'][-1]:.4f} ({doc['training']['steps']} steps)",
            f"- wall time: {w['total']:.0f} s in all (data {w['data']:.0f} s — the probes' own "
            f"time summed {w['probe_sum']:.0f} s, cached probes read in seconds —, "
            f"training {w['train']:.0f} s)",
        ]
    )


def _part_json(name: str) -> dict | None:
    """A part's numbers (``build/learned/NAME.json``), or None if that part has not run."""
    path = BUILD / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def part_page(args) -> None:
    doc = learn_run.load_manifest()
    ev, ab, views = (_part_json(name) for name in ("eval", "ablation", "views"))
    lines = [
        '# The learned field (`indirect_model = "learned"`): shipped weights, measured',
        "",
        'Written by `python tools/learned_results.py` (docs/indirect-models.md, "learned").',
        "",
        "## The shipped network (`scenes/data/learned_field.npz`, manifest beside it)",
        "",
        _manifest_text(doc),
        "",
    ]
    if ev is not None:
        lines += [
            f"## Images against the all-orders reference ({ev['supersample']}×"
            f"{ev['supersample']} supersampled)",
            "",
            "Cell = relMSE (ε = 1e-2, whole image) / relative bias of the `full` image; "
            "`ref. noise` = the reference's own relMSE floor. Held-out draws: seeds "
            f"{families.HELD_OUT_SEEDS[0]}…, 64² pixels; library scenes at their own size. "
            f"No evaluated volume is in the training manifest (checked: {len(ev['scenes'])} "
            f"scenes, leaks: {ev['leaks'] or 'none'}). Evaluation took {ev['wall_s']:.0f} s.",
            "",
            evaluate.table(ev["results"]),
            "",
        ]
    if views is not None:
        lines += [
            f"## The real datasets from {views['views']} views",
            "",
            "Each dataset's library camera orbited about its up axis by 0°, "
            f"{360 // views['views']}°, … (`learn.evaluate.view_scenes`; label "
            "`NAME@DEGREES`): a scene's row above is one of these. Cells as above; "
            f"{views['wall_s']:.0f} s.",
            "",
            evaluate.views_table(views["results"]),
            "",
        ]
    if ab is not None:
        lines += [
            f"## Ablation ({ab['steps']} steps each, the shipped data and shape)",
            "",
            evaluate.ablation_table(ab["results"]),
            "",
        ]
    PAGE.write_text("\n".join(lines))
    print(PAGE)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("eval", "ablation", "views", "page", "all"), default="all")
    ap.add_argument("--supersample", type=int, default=4)
    ap.add_argument("--per-family", type=int, default=2)
    ap.add_argument("--steps", type=int, default=1500)
    args = ap.parse_args(argv)
    if not netmod.WEIGHTS.exists():
        sys.exit("learned_results: no shipped weights (volumelight train --force -o ...)")
    BUILD.mkdir(parents=True, exist_ok=True)
    # the ablation first: torch trains several times slower once Mitsuba and llvmpipe are
    # loaded in the process (measured: minutes instead of seconds per 1500 steps)
    for name, fn in (("ablation", part_ablation), ("eval", part_eval), ("views", part_views)):
        if args.part in (name, "all"):
            (BUILD / f"{name}.json").write_text(json.dumps(fn(args), indent=1))
    if args.part in ("page", "all"):
        part_page(args)


if __name__ == "__main__":
    main()
