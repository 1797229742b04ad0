"""The learned term with a perfect network: its field replaced by probes at the grid's cells.

    VOLUMELIGHT_CACHE=... python tools/oracle_field.py [-o build/oracle-field] \\
        [--scenes NAME ...] [--spp 256] [--max-cells 40000] [--field-resolution auto]

For each evaluation scene (``learn.evaluate.evaluation_scenes``: the held-out draws and the
library's scenes), ``indirect_model = "learned"`` renders the ``full`` image as the report
compares it (4×4 samples per pixel, the auto settings); then the field's textures are
overwritten, at every cell the network evaluated, with ``reference.probe``'s φ and E at the
cell centres (``--spp`` directions each, normalised and rotated as the training targets are:
``learn.dataset.targets``), and the image is rendered again (a camera-only frame: the field is
kept). Both are scored against the all-orders reference (``learn.evaluate.score``). The second
image is what the field pipeline gives with the network's error removed: what remains is the
grid's resolution, its interpolation, the HG-lobe closure, the slicing and the probes' own
noise. Scenes whose field needs more than ``--max-cells`` cells are left out (said). Writes
``oracle-field.json`` and ``oracle-field.md`` (a table) under ``-o``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import approx
import reference
from approx import field as gl_field
from learn import dataset, evaluate
from scenes import stencil


def measure(scene, spp: int, max_cells: int, supersample: int = 4, resolution="auto") -> dict:
    """``{"network": score, "oracle": score, "cells", "resolution", "probe_s"}``, or
    ``{"skipped": reason}``; ``resolution`` the field's (``field_resolution``)."""
    ref = reference.render(scene, "multiple", spp=256, seeds=4)
    settings = {
        "mode": "full",
        "supersample": supersample,
        "indirect_model": "learned",
        "field_resolution": resolution,
    }
    with approx.Renderer(scene) as r:
        network = r.render(scene, **settings)
        resolution = int(network.meta["settings"]["field_resolution"])
        cells = gl_field.needed_cells(scene.values, scene.table(gl_field.TABLE_SIZE), resolution)
        if len(cells) > max_cells:
            return {"skipped": f"{len(cells)} cells at {resolution}³ (> {max_cells})"}
        points = stencil.cell_centres(scene.volume.extent, resolution).reshape(-1, 3)[cells]
        start = time.perf_counter()
        probe = reference.probe(scene, points, spp=spp, seed=1)
        probe_s = time.perf_counter() - start
        y, _ = dataset.targets(scene.light, points, probe.phi, probe.E, probe.phi_se, probe.E_se)
        gl_field.write_field(r, y[..., 0], y[..., 1:], cells)
        oracle = r.render(scene, **settings)
        if oracle.meta["field"]["computed"]:
            raise RuntimeError("the field was recomputed over the probes")
    return {
        "network": evaluate.score(network.pixels, ref),
        "oracle": evaluate.score(oracle.pixels, ref),
        "cells": len(cells),
        "resolution": resolution,
        "probe_s": round(probe_s, 1),
    }


def table(results: dict, spp: int) -> str:
    lines = [
        f"Field from probes at the cell centres ({spp} spp each) against the shipped network; "
        "relMSE / relative bias of `full` against all orders (4×4 samples per pixel); "
        "`ref. noise` the reference's own relMSE floor (the probes add their own).\n",
        "| scene | field | network | probes at the cells | ref. noise |",
        "|---|---|---|---|---|",
    ]
    for name, row in results.items():
        if "skipped" in row:
            lines.append(f"| {name} | left out: {row['skipped']} | | | |")
            continue
        n, o = row["network"], row["oracle"]
        lines.append(
            f"| {name} | {row['resolution']}³ ({row['cells']} cells) | "
            f"{n['relmse']:.4f} / {n['bias']:+.2f} | {o['relmse']:.4f} / {o['bias']:+.2f} | "
            f"{n['noise']:.4f} |"
        )
    done = [r for r in results.values() if "skipped" not in r]
    if done:
        mean = {k: sum(r[k]["relmse"] for r in done) / len(done) for k in ("network", "oracle")}
        lines.append(
            f"| **mean ({len(done)})** | | **{mean['network']:.4f}** | **{mean['oracle']:.4f}** | |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=Path("build/oracle-field"))
    parser.add_argument("--scenes", nargs="*", default=None)
    parser.add_argument("--spp", type=int, default=256)
    parser.add_argument("--max-cells", type=int, default=40_000)
    parser.add_argument(
        "--field-resolution",
        type=lambda v: v if v == "auto" else int(v),
        default="auto",
        help="the field's cells per side (default: the renderer's auto)",
    )
    args = parser.parse_args(argv)
    scene_map = evaluate.evaluation_scenes(2)
    names = args.scenes or list(scene_map)
    results = {}
    for name in names:
        results[name] = measure(
            scene_map[name], args.spp, args.max_cells, resolution=args.field_resolution
        )
        print(name, json.dumps(results[name]), flush=True)
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "oracle-field.json").write_text(json.dumps(results, indent=1))
    (args.output / "oracle-field.md").write_text(table(results, args.spp))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
