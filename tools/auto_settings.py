"""Measure the auto settings (``slices``, ``light_resolution`` = "auto") on every library scene.

For each scene the approximation can draw, and for the paper's defaults and the
``recommended`` preset: relMSE against the scene's all-orders reference at the old fixed
defaults (256 slices, the old light-buffer floor of 256 texels) and at the auto settings for
several values of ``approx.auto.SLICES_PER_VOXEL``; the error budget's slicing line,
A(auto) − A(4× the auto slices), as a signed energy fraction; and the frame times of both, warm,
in this one process (ratios only). Writes JSON and a Markdown table::

    python tools/auto_settings.py -o build/auto-settings [--spp 256 --seeds 4] [--scenes …]

The references come from the cache (``reference.render``), rendered at ``--spp`` over
``--seeds`` seeds where missing; each relMSE has the reference's noise floor beside it,
mean(se² / (ref² + ε)), which both settings' relMSE contain alike.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import approx
import reference
import scenes
from approx import auto
from reports.measures.budget import SLICING_FACTOR
from reports.measures.metrics import EPS
from reports.studies.compare import COMPARE_SUPERSAMPLE

FACTORS = (0.35, 0.5, 0.75)
OLD = {"slices": 256, "light_resolution": 256}  # the fixed defaults before "auto"
MODELS = {"paper": {}, "recommended": {"preset": "recommended"}}


def relmse(x, ref) -> float:
    return float(((x - ref) ** 2 / (ref * ref + EPS)).mean())


def timed(renderer, scene, settings, repeat=2):
    """The image and the best of ``repeat`` warm frame times (s)."""
    image = renderer.render(scene, **settings)
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        image = renderer.render(scene, **settings)
        best = min(best, time.perf_counter() - t)
    return image, best


def slices_at(scene, settings, factor) -> int:
    saved = auto.SLICES_PER_VOXEL
    auto.SLICES_PER_VOXEL = factor
    try:
        return approx.support.settings_for(
            scene, scenes.settings.validate(scenes.settings.APPROX, settings)
        ).slices
    finally:
        auto.SLICES_PER_VOXEL = saved


def measure(renderer, name, spp, seeds) -> dict:
    scene = scenes.load(name)
    ref = reference.render(scene, "multiple", spp=spp, seeds=seeds, progress=False)
    r = np.asarray(ref.pixels, dtype=np.float64)
    se = np.asarray(ref.stderr, dtype=np.float64)
    row = {"scene": name, "noise_floor": float((se * se / (r * r + EPS)).mean()), "models": {}}
    k = scene.approx.get("supersample", COMPARE_SUPERSAMPLE)
    for model, preset in MODELS.items():
        base = {"supersample": k, **preset}
        old, t_old = timed(renderer, scene, {**base, **OLD})
        new, t_new = timed(renderer, scene, base)
        resolved = new.meta["settings"]
        fine = renderer.render(scene, **base, slices=resolved["slices"] * SLICING_FACTOR)
        entry = {
            "old": {"relmse": relmse(old.pixels, r), "frame_s": t_old},
            "auto": {
                "relmse": relmse(new.pixels, r),
                "frame_s": t_new,
                "slices": resolved["slices"],
                "light_resolution": resolved["light_resolution"],
                "slicing_energy": float((new.pixels - fine.pixels).mean()) / float(r.mean()),
            },
            "factors": {},
        }
        for factor in FACTORS:
            n = slices_at(scene, base, factor)
            image = renderer.render(scene, **base, slices=n)
            entry["factors"][str(factor)] = {"slices": n, "relmse": relmse(image.pixels, r)}
        row["models"][model] = entry
        print(name, model, json.dumps(entry), flush=True)
    return row


def table(rows) -> str:
    head = (
        "| scene | model | noise floor | 256 slices, 256² relMSE | auto slices, texels | "
        "auto relMSE | rise | slicing line (energy) | frame-time ratio 256 / auto |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for row in rows:
        for model, e in row["models"].items():
            o, a = e["old"], e["auto"]
            rise = a["relmse"] / o["relmse"] - 1.0
            lines.append(
                f"| {row['scene']} | {model} | {row['noise_floor']:.2g} | {o['relmse']:.4g} | "
                f"{a['slices']}, {a['light_resolution']}² | {a['relmse']:.4g} | {rise:+.1%} | "
                f"{a['slicing_energy']:+.2%} | {o['frame_s'] / a['frame_s']:.1f} |"
            )
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=Path("build/auto-settings"))
    parser.add_argument("--spp", type=int, default=256)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--scenes", nargs="*", default=None)
    args = parser.parse_args(argv)
    names = args.scenes or [n for n in scenes.library() if n != "point-light-inside"]
    rows = []
    with approx.Renderer(names[0]) as renderer:
        for name in names:
            try:
                rows.append(measure(renderer, name, args.spp, args.seeds))
            except scenes.SceneError as err:  # a dataset that is not on this machine
                print(f"{name}: skipped: {err}", flush=True)
    args.output.mkdir(parents=True, exist_ok=True)
    meta = {"spp": args.spp, "seeds": args.seeds, "factor": auto.SLICES_PER_VOXEL}
    (args.output / "auto-settings.json").write_text(json.dumps({"meta": meta, "rows": rows}))
    (args.output / "auto-settings.md").write_text(table(rows))
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
