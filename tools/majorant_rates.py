"""Samples/s at equal noise: volpath vs vl_volpath with brick majorants (issue 14).

efficiency = 1 / (variance per sample × time per sample); variance per sample is the
per-pixel variance of the K per-seed images times their spp, averaged over pixels (RGB);
times are the medians of warm renders (JIT compiled first), the integrators interleaved.
Usage: python tools/majorant_rates.py SCENE IMAGE SPP SEEDS BRICK [BRICK ...]
"""
import statistics
import sys
import time

import numpy as np


def main(name, image, spp, seeds, bricks):
    import drjit as dr
    import mitsuba as mi

    import reference
    import scenes
    from reference.translate import DEPTHS, scene_dict

    reference.choose_variant()
    scene = scenes.load(name).with_({"camera.resolution": [image, image]})
    grids = scene.optical()
    configs = [("volpath", {})] + [("vl_volpath", {"majorant_brick": b} if b else {}) for b in bricks]
    for mode in ("single", "multiple"):
        (depth,) = DEPTHS[mode]
        loaded = [mi.load_dict(scene_dict(scene, grids, depth, spp, 64, "scene", n, o)) for n, o in configs]
        for s in loaded:
            mi.render(s, seed=10_000, spp=spp)
            dr.sync_thread()
        times = [[] for _ in configs]
        imgs = [[] for _ in configs]
        for k in range(seeds):
            for i, s in enumerate(loaded):
                start = time.perf_counter()
                img = mi.render(s, seed=k + 100 * i, spp=spp)
                dr.sync_thread()
                times[i].append(time.perf_counter() - start)
                imgs[i].append(np.array(img, dtype=np.float64)[..., :3])
        base = None
        for (n, o), t, im in zip(configs, times, imgs):
            im = np.stack(im)
            t_sample = statistics.median(t) / (image * image * spp)
            var = float(np.mean(im.var(axis=0, ddof=1)) * spp)
            cost = var * t_sample
            base = cost if base is None else base
            print(f"{name} {mode:8s} {n:10s} {str(o):24s} mean {im.mean():.5f} samples/s {1 / t_sample:10.0f} "
                  f"var/sample {var:.4g} equal-noise speed-up {base / cost:5.2f}", flush=True)
        print(flush=True)


if __name__ == "__main__":
    a = sys.argv[1:]
    main(a[0], int(a[1]), int(a[2]), int(a[3]), [int(b) for b in a[4:]])
