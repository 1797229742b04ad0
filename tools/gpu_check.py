"""The GPU measurements of ``tools/gpu-check.sh``, each bounded, written as one JSON file.

Steps (each records its numbers, or the one-line reason it did not run):

- ``bench``: the approximation's frame times at 256³ · 512² · 256 slices and 512³ · 1024² ·
  512 slices (``full``, ``direct``, ``unlit``; median of 5 warm frames);
- ``quick_suite``: a warm frame of each quick-suite scene at its own resolution, defaults;
- ``reference``: samples/s of the default integrator (the CUDA variant where it exists);
- ``denoiser``: Open Image Denoise on the GPU (through torch's CUDA tensors), if available.
"""

from __future__ import annotations

import json
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _step(name, fn, out):
    start = time.perf_counter()
    try:
        out[name] = {"result": fn()}
    except Exception as err:  # noqa: BLE001 - every step reports, none stops the others
        out[name] = {
            "error": f"{type(err).__name__}: {err}".splitlines()[0],
            "trace": traceback.format_exc(limit=3),
        }
    out[name]["wall_s"] = time.perf_counter() - start
    print(f"gpu-check: {name}: {'ok' if 'result' in out[name] else out[name]['error']}", flush=True)


def bench():
    from reports.studies import bench as b

    rows = []
    for volume, image, slices in ((256, 512, 256), (512, 1024, 512)):
        grid = {"volume": (volume,), "image": (image,), "slices": (slices,), "precision": ("f32",)}
        rows += list(b.approx_grid(grid, 5, progress=False))
    return rows


def quick_suite():
    import approx
    from reports.suites.plan import SUITES

    out = {}
    for name in SUITES["quick"].scenes:
        import scenes

        scene = scenes.load(name)
        with approx.Renderer(scene) as r:
            r.frame(scene)
            out[name] = {k: v for k, v in r.frame(scene).items() if k.endswith("_s")}
    return out


def reference_rate():
    from reports.studies import bench as b

    return b.reference_rate(128, 256, 64)


def denoiser():
    import numpy as np
    import torch

    from peers import pathtrace

    if not torch.cuda.is_available():
        return {"device": "cpu", "note": "torch sees no CUDA device: the CPU device ran"}
    noisy = np.random.default_rng(0).gamma(1.0, 0.5, (1024, 1024, 3)).astype(np.float32)
    pathtrace.denoise(noisy)
    times = [pathtrace.denoise(noisy)[1] for _ in range(5)]
    return {"device": "cuda", "image": [1024, 1024], "median_s": sorted(times)[2]}


def main(path: str) -> int:
    import approx
    import reference

    out = {"gl": approx.info(), "variant": reference.choose_variant()}
    for name, fn in (
        ("bench", bench),
        ("quick_suite", quick_suite),
        ("reference", reference_rate),
        ("denoiser", denoiser),
    ):
        _step(name, fn, out)
    Path(path).write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "gpu-check.json"))
