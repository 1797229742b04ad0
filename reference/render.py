"""Ground-truth renders of a Scene with Mitsuba 3 volumetric path tracing.

Modes (DESIGN.md, "Ground truth modes"): ``transmittance`` (max_depth 1 under a unit
``constant`` sky: pixel = T along the camera ray), ``single`` (max_depth 2: exactly single
scattering), ``multiple`` (max_depth −1: all orders), ``higher`` (multiple − single: every
order ≥ 2), and an integer ``n`` for the n-th order, ``render(max_depth n+1) − render(n)``.
Differences use the same seeds, so their noise is that of the difference itself.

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
from .translate import DEPTHS, scene_dict

SETTINGS = ("spp", "seeds", "rr_depth")
DEFAULTS = {"spp": 64, "seeds": 4, "rr_depth": 64}


def passes_of(mode) -> tuple[tuple[int, bool], ...]:
    """The (max_depth, unit-sky) renders a mode is made of."""
    depths = (mode + 1, mode) if isinstance(mode, int) else DEPTHS[mode]
    return tuple((d, mode == "transmittance") for d in depths)


def _check_mode(scene, mode):
    if isinstance(mode, bool) or not (mode in DEPTHS or (isinstance(mode, int) and mode >= 1)):
        raise SettingsError(f"must be one of {', '.join(DEPTHS)} or a scattering order n >= 1, "
                            f"got {mode!r}", "mode", scene.source)
    if scene.light.type == "environment" and mode == "transmittance":
        raise SettingsError("transmittance mode brings its own unit sky", "mode", scene.source)


def _settings(scene, spp, seeds, seed, rr_depth) -> dict:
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
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SettingsError(f"must be a non-negative integer, got {seed!r}", "seed", scene.source)
    out["spp_per_seed"] = math.ceil(out["spp"] / out["seeds"])
    out["seed_values"] = [seed * out["seeds"] + i for i in range(out["seeds"])]
    return out


def render(scene, mode="multiple", spp: int | None = None, seeds: int | None = None,
           seed: int = 0, variant: str | None = None, *, rr_depth: int | None = None,
           cache: bool = True, progress: bool | None = None, integrator: str = "volpath",
           integrator_options: dict | None = None) -> Image:
    """Render ``scene`` (anything :func:`scenes.load` takes) as ground truth.

    ``spp`` is the total samples per pixel, split over ``seeds`` independent renders;
    defaults come from the scene's ``[reference]`` table, then 64 spp over 4 seeds.
    ``integrator``: ``"volpath"`` (Mitsuba's C++ plugin) or ``"vl_volpath"`` (the project's,
    reference/integrator.py) with its switches in ``integrator_options``, e.g.
    ``{"eye_indirect_phase": "isotropic"}``.
    """
    return render_modes(scene, [mode], spp, seeds, seed, variant, rr_depth=rr_depth,
                        cache=cache, progress=progress, integrator=integrator,
                        integrator_options=integrator_options)[mode]


def render_modes(scene, modes, spp: int | None = None, seeds: int | None = None, seed: int = 0,
                 variant: str | None = None, *, rr_depth: int | None = None, cache: bool = True,
                 progress: bool | None = None, integrator: str = "volpath",
                 integrator_options: dict | None = None) -> dict:
    """Several modes of one scene, rendering each max_depth they need once (``single``,
    ``multiple`` and ``higher`` together cost two renders, not four)."""
    scene = scenes.load(scene)
    for mode in modes:
        _check_mode(scene, mode)
    opts = _settings(scene, spp, seeds, seed, rr_depth)
    variant_name, why = variant_mod.choose(variant)
    import drjit as dr
    import mitsuba as mi

    from .integrator import integrator_dict

    try:  # validates the name and the switches; the options with their defaults filled in
        int_opts = {k: v for k, v in integrator_dict(integrator, -1, 1, integrator_options).items()
                    if k not in ("type", "max_depth", "rr_depth", "hide_emitters")}
    except ValueError as err:
        raise SettingsError(str(err), "integrator", scene.source) from None
    grids = scene.optical()
    out, keys = {}, {}
    for mode in modes:
        identity = {"mode": mode, "spp_per_seed": opts["spp_per_seed"],
                    "seeds": opts["seed_values"], "rr_depth": opts["rr_depth"],
                    "variant": variant_name, "mitsuba": mi.__version__,
                    "integrator": integrator, "integrator_options": int_opts}
        keys[mode] = cache_mod.key(grids, scene, identity)
        hit = cache_mod.get(keys[mode]) if cache else None
        if hit is not None:
            hit.meta["cache"] = "hit"
            out[mode] = hit
    missing = [m for m in modes if m not in out]
    if not missing:
        return out

    needed = sorted({p for m in missing for p in passes_of(m)}, key=lambda p: (p[0] < 0, p))
    stacks, walls = {}, {}
    show = progress if progress is not None else sys.stderr.isatty()
    from tqdm import tqdm

    with tqdm(total=len(needed) * len(opts["seed_values"]), disable=not show, leave=False,
              desc=f"reference {scene.name}", unit="pass") as bar:
        for depth, sky in needed:
            start = time.perf_counter()
            mi_scene = mi.load_dict(scene_dict(scene, grids, depth, opts["spp_per_seed"],
                                               opts["rr_depth"], "transmittance" if sky else "scene",
                                               integrator, int_opts))
            passes = []
            for s in opts["seed_values"]:
                passes.append(np.array(mi.render(mi_scene, seed=s, spp=opts["spp_per_seed"]),
                                       dtype=np.float64)[..., :3])
                bar.update()
            dr.sync_thread()
            stacks[depth, sky], walls[depth, sky] = np.stack(passes), time.perf_counter() - start

    width, height = scene.camera.resolution
    for mode in missing:
        parts = passes_of(mode)
        samples = stacks[parts[0]] - stacks[parts[1]] if len(parts) == 2 else stacks[parts[0]]
        k = samples.shape[0]
        layers = {"stderr": samples.std(axis=0, ddof=1) / math.sqrt(k)} if k > 1 else {}
        wall = sum(walls[p] for p in parts)
        meta = {
            "renderer": "reference",
            "mode": mode,
            "max_depth": [d for d, _ in parts],
            "spp": opts["spp_per_seed"] * k,
            "spp_per_seed": opts["spp_per_seed"],
            "seeds": opts["seed_values"],
            "rr_depth": opts["rr_depth"],
            "integrator": integrator,
            "integrator_options": int_opts,
            "variant": variant_name,
            "variant_reason": why,
            "mitsuba": mi.__version__,
            "drjit": dr.__version__,
            "stderr_method": (f"std(ddof=1)/sqrt(K) over K={k} independent seeds" if k > 1
                              else "none (one seed)"),
            "classification": scene.transfer.classification
            + (f" (reference grid supersampled x{grids.supersample})" if grids.supersample > 1 else ""),
            "wall_s": wall,
            "samples_per_s": float(width * height * opts["spp_per_seed"] * k * len(parts) / wall),
            "scene": scene.describe(),
            "scene_hash": scene.hash(),
            "cache_key": keys[mode],
            "cache": "miss" if cache else "off",
        }
        image = Image(samples.mean(axis=0).astype(np.float32), meta, layers)
        if cache:
            cache_mod.put(keys[mode], image)
        out[mode] = image
    return out
