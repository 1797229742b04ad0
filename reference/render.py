"""Ground-truth renders of a Scene with Mitsuba 3 volumetric path tracing.

Modes (DESIGN.md, "Ground truth modes"): ``transmittance`` (max_depth 1 under a unit
``constant`` sky: pixel = T along the camera ray), ``single`` (max_depth 2: exactly single
scattering), ``multiple`` (max_depth −1: all orders), and an integer ``n`` for the n-th
scattering order, ``render(max_depth n+1) − render(max_depth n)`` with the same seeds.

Noise: the image is the mean of K independent renders (``seeds``), each ``spp / K`` samples
per pixel; the ``stderr`` layer is the per-pixel standard error of that mean,
``std(ddof=1) / √K`` (not Mitsuba's ``moment`` integrator, which works in XYZ).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

import scenes
from scenes import Image, SettingsError

from . import cache as cache_mod
from . import variant as variant_mod
from .translate import MAX_DEPTH, scene_dict

SETTINGS = ("spp", "seeds", "rr_depth")
DEFAULTS = {"spp": 64, "seeds": 4, "rr_depth": 64}


def _settings(scene, mode, spp, seeds, seed, rr_depth) -> dict:
    table = scene.reference
    for name in table:
        if name not in SETTINGS:
            raise SettingsError(f"unknown reference setting (known: {', '.join(SETTINGS)})",
                                f"reference.{name}", scene.source)
    given = {"spp": spp, "seeds": seeds, "rr_depth": rr_depth}
    out = {}
    for name in SETTINGS:
        value = given[name] if given[name] is not None else table.get(name, DEFAULTS[name])
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise SettingsError(f"must be a positive integer, got {value!r}", name, scene.source)
        out[name] = value
    if isinstance(mode, bool) or not (mode in MAX_DEPTH or (isinstance(mode, int) and mode >= 1)):
        raise SettingsError(f"must be one of {', '.join(MAX_DEPTH)} or a scattering order n >= 1,"
                            f" got {mode!r}", "mode", scene.source)
    if scene.light.type == "environment" and mode == "transmittance":
        raise SettingsError("transmittance mode brings its own unit sky", "mode", scene.source)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SettingsError(f"must be a non-negative integer, got {seed!r}", "seed", scene.source)
    out["spp_per_seed"] = math.ceil(out["spp"] / out["seeds"])
    out["seed_values"] = [seed * out["seeds"] + i for i in range(out["seeds"])]
    return out


def render(scene, mode="multiple", spp: int | None = None, seeds: int | None = None,
           seed: int = 0, variant: str | None = None, *, rr_depth: int | None = None,
           cache: bool = True, progress: bool | None = None) -> Image:
    """Render ``scene`` (anything :func:`scenes.load` takes) as ground truth.

    ``spp`` is the total samples per pixel, split over ``seeds`` independent renders;
    defaults come from the scene's ``[reference]`` table, then 64 spp over 4 seeds.
    """
    scene = scenes.load(scene)
    opts = _settings(scene, mode, spp, seeds, seed, rr_depth)
    variant_name, why = variant_mod.choose(variant)
    import drjit as dr
    import mitsuba as mi

    grids = scene.optical()
    depths = (mode + 1, mode) if isinstance(mode, int) else (MAX_DEPTH[mode],)
    identity = {"mode": mode, "spp_per_seed": opts["spp_per_seed"], "seeds": opts["seed_values"],
                "rr_depth": opts["rr_depth"], "variant": variant_name, "mitsuba": mi.__version__}
    entry = cache_mod.key(grids, scene, identity)
    if cache:
        hit = cache_mod.get(entry)
        if hit is not None:
            hit.meta["cache"] = "hit"
            return hit

    start = time.perf_counter()
    per_depth = []
    show = progress if progress is not None else sys.stderr.isatty()
    from tqdm import tqdm

    with tqdm(total=len(depths) * len(opts["seed_values"]), disable=not show, leave=False,
              desc=f"reference {scene.name} {mode}", unit="pass") as bar:
        for depth in depths:
            light_mode = "transmittance" if mode == "transmittance" else "scene"
            mi_scene = mi.load_dict(scene_dict(scene, grids, depth, opts["spp_per_seed"],
                                               opts["rr_depth"], light_mode))
            passes = []
            for s in opts["seed_values"]:
                passes.append(np.array(mi.render(mi_scene, seed=s, spp=opts["spp_per_seed"]),
                                       dtype=np.float64)[..., :3])
                bar.update()
            per_depth.append(np.stack(passes))
    dr.sync_thread()
    wall = time.perf_counter() - start

    samples = per_depth[0] - per_depth[1] if len(per_depth) == 2 else per_depth[0]
    k = samples.shape[0]
    mean = samples.mean(axis=0)
    layers = {}
    if k > 1:
        layers["stderr"] = samples.std(axis=0, ddof=1) / math.sqrt(k)
    meta = {
        "renderer": "reference",
        "mode": mode,
        "max_depth": list(depths),
        "spp": opts["spp_per_seed"] * k,
        "spp_per_seed": opts["spp_per_seed"],
        "seeds": opts["seed_values"],
        "rr_depth": opts["rr_depth"],
        "integrator": "volpath",
        "variant": variant_name,
        "variant_reason": why,
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "stderr_method": (f"std(ddof=1)/sqrt(K) over K={k} independent seeds" if k > 1
                          else "none (one seed)"),
        "classification": scene.transfer.classification
        + (f" (reference grid supersampled x{grids.supersample})" if grids.supersample > 1 else ""),
        "wall_s": wall,
        "samples_per_s": float(mean.shape[0] * mean.shape[1] * opts["spp_per_seed"] * k
                               * len(depths) / wall),
        "scene": scene.describe(),
        "scene_hash": scene.hash(),
        "cache_key": entry,
        "cache": "miss" if cache else "off",
    }
    image = Image(mean.astype(np.float32), meta, layers)
    if cache:
        cache_mod.put(entry, image)
    return image
