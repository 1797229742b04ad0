"""Ground-truth renders of a Scene with Mitsuba 3 volumetric path tracing.

Modes: ``transmittance`` (max_depth 1 under a unit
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
from dataclasses import dataclass

import numpy as np

import scenes
from scenes import Image, SettingsError
from scenes.errors import RenderError
from scenes.sources import available_memory
from scenes import settings as settings_mod
from scenes.settings import REFERENCE, validate

from . import cache as cache_mod
from . import variant as variant_mod
from .translate import DEPTHS, scene_dict

def passes_of(mode) -> tuple[tuple[int, bool], ...]:
    """The (max_depth, unit-sky) renders a mode is made of."""
    depths = (mode + 1, mode) if isinstance(mode, int) else DEPTHS[mode]
    return tuple((d, mode == "transmittance") for d in depths)


def _check_mode(scene, mode):
    if isinstance(mode, bool) or not (mode in DEPTHS or (isinstance(mode, int) and 1 <= mode <= 1000)):
        raise SettingsError(f"must be one of {', '.join(DEPTHS)} or a scattering order n in [1, 1000], "
                            f"got {mode!r}", "mode", scene.source)
    if scene.light.type == "environment" and mode == "transmittance":
        raise SettingsError("transmittance mode brings its own unit sky", "mode", scene.source)


def _check_memory(scene, opts):
    """The K per-seed images are held in float64: refuse what would not fit."""
    width, height = scene.camera.resolution
    need = (opts["seeds"] * 2 + 4) * width * height * 3 * 8
    avail = available_memory()
    if avail is not None and need > 0.5 * avail:
        raise SettingsError(f"{width}×{height} pixels over {opts['seeds']} seeds need about "
                            f"{need / 2**30:.1f} GiB, more than half of the {avail / 2**30:.1f} GiB "
                            "available (fewer pixels or seeds)", "camera.resolution", scene.source)


def _settings(scene, spp, seeds, seed, rr_depth, integrator=None) -> dict:
    """The sampling settings: defaults < the scene's [reference] table < the call's arguments."""
    given = {k: v for k, v in (("spp", spp), ("seeds", seeds), ("seed", seed), ("rr_depth", rr_depth),
                               ("integrator", integrator)) if v is not None}
    s = settings_mod.reference(scene.reference, validate(REFERENCE, given), source=scene.source)
    return {"spp": s.spp, "seeds": s.seeds, "rr_depth": s.rr_depth, "integrator": s.integrator,
            "spp_per_seed": s.spp // s.seeds,
            "seed_values": [s.seed * s.seeds + i for i in range(s.seeds)]}


@dataclass
class Plan:
    """A render request resolved without rendering: the scene, its sampling settings, the
    variant and integrator options, and the cache key of every mode (:func:`prepare`)."""
    scene: object
    modes: tuple
    opts: dict
    grids: object
    variant: str
    variant_reason: str
    integrator: str            # the one that runs ("auto" resolved)
    integrator_options: dict
    integrator_reason: str
    request: dict
    keys: dict


def prepare(scene, modes, spp: int | None = None, seeds: int | None = None, seed: int | None = None,
            variant: str | None = None, *, rr_depth: int | None = None, integrator: str | None = None,
            integrator_options: dict | None = None) -> Plan:
    """Validate a request as :func:`render_modes` would and resolve it into a :class:`Plan`
    (loads Mitsuba to name the variant, renders nothing)."""
    scene = scenes.load(scene)
    for mode in modes:
        _check_mode(scene, mode)
    opts = _settings(scene, spp, seeds, seed, rr_depth, integrator)
    _check_memory(scene, opts)
    variant_name, why = variant_mod.choose(variant)
    import mitsuba as mi

    from .integrator import integrator_dict, resolve

    try:  # validates the name and the switches; the options with their defaults filled in
        integrator, integrator_options, int_why = resolve(opts["integrator"], integrator_options, variant_name)
        int_opts = {k: v for k, v in integrator_dict(integrator, -1, 1, integrator_options).items()
                    if k not in ("type", "max_depth", "rr_depth", "hide_emitters")}
    except ValueError as err:
        raise SettingsError(str(err), "integrator", scene.source) from None
    grids = scene.optical()
    request = {"scene": scene.describe(), "scene_hash": scene.hash(),
               "classification": scene.transfer.classification
               + (f" (reference grid supersampled x{grids.supersample})" if grids.supersample > 1 else "")}
    keys = {}
    for mode in modes:
        identity = {"mode": mode, "spp_per_seed": opts["spp_per_seed"],
                    "seeds": opts["seed_values"], "rr_depth": opts["rr_depth"],
                    "variant": variant_name, "mitsuba": mi.__version__,
                    "integrator": integrator, "integrator_options": int_opts}
        keys[mode] = cache_mod.key(grids, scene, identity)
    return Plan(scene, tuple(modes), opts, grids, variant_name, why, integrator, int_opts, int_why,
                request, keys)


# Per-seed entries: one seed of one pass (max_depth, unit sky), as Mitsuba rendered it
# (float32, stored exactly). Written by distributed runs (reports/distributed.py); a mode's
# image is then the same mean and std(ddof=1)/sqrt(K) over them that a serial render computes.
SEED_RENDERER = "reference-seed"

#: Per-seed passes :func:`render_modes` rendered itself in this process rather than finding
#: them cached (a distributed run checks that it enumerated every one).
STATS = {"local_renders": 0}


def seed_key(plan: Plan, depth: int, sky: bool, seed_value: int) -> str:
    import mitsuba as mi

    identity = {"pass": [depth, bool(sky)], "seed": seed_value, "spp_per_seed": plan.opts["spp_per_seed"],
                "rr_depth": plan.opts["rr_depth"], "variant": plan.variant, "mitsuba": mi.__version__,
                "integrator": plan.integrator, "integrator_options": plan.integrator_options}
    return cache_mod.key(plan.grids, plan.scene, identity)


def _seed_expected(plan, depth, sky, seed_value) -> dict:
    return {"renderer": SEED_RENDERER, "max_depth": [depth], "seeds": [seed_value],
            "spp_per_seed": plan.opts["spp_per_seed"], "rr_depth": plan.opts["rr_depth"],
            "variant": plan.variant, "cache_key": seed_key(plan, depth, sky, seed_value)}


def get_seed(plan: Plan, depth: int, sky: bool, seed_value: int) -> Image | None:
    """The cached per-seed image of one pass, or None (absent, or corrupt and removed)."""
    expected = _seed_expected(plan, depth, sky, seed_value)
    return cache_mod.get(expected["cache_key"], expected)


def render_seeds(plan: Plan, depth: int, sky: bool, seed_values) -> list:
    """Render one pass for each of ``seed_values`` (the same calls :func:`render_modes`
    makes), storing each as a per-seed cache entry as soon as it is done (atomically); seeds
    already cached are skipped. Returns their cache keys."""
    import drjit as dr
    import mitsuba as mi

    scene, opts, mi_scene, done = plan.scene, plan.opts, None, []
    for s in seed_values:
        expected = _seed_expected(plan, depth, sky, s)
        if cache_mod.get(expected["cache_key"], expected) is None:
            start = time.perf_counter()
            if mi_scene is None:
                mi_scene = mi.load_dict(scene_dict(scene, plan.grids, depth, opts["spp_per_seed"],
                                                   opts["rr_depth"], "transmittance" if sky else "scene",
                                                   plan.integrator, plan.integrator_options))
            raw = np.array(mi.render(mi_scene, seed=s, spp=opts["spp_per_seed"]))[..., :3]
            dr.sync_thread()
            if raw.dtype != np.float32:
                raise RenderError(f"per-seed cache entries hold float32; variant {plan.variant} "
                                  f"renders {raw.dtype}", "variant", scene.source)
            meta = {**plan.request, **expected, "sky": bool(sky), "integrator": plan.integrator,
                    "integrator_options": plan.integrator_options, "mitsuba": mi.__version__,
                    "drjit": dr.__version__, "drjit_threads": dr.thread_count(),
                    "wall_s": time.perf_counter() - start}
            cache_mod.put(expected["cache_key"], Image(raw, meta))
        done.append(expected["cache_key"])
    return done


def render(scene, mode="multiple", spp: int | None = None, seeds: int | None = None,
           seed: int | None = None, variant: str | None = None, *, rr_depth: int | None = None,
           cache: bool = True, progress=None, cache_only: bool = False, integrator: str | None = None,
           integrator_options: dict | None = None) -> Image | None:
    """Render ``scene`` (anything :func:`scenes.load` takes) as ground truth.

    ``spp`` is the total samples per pixel, split over ``seeds`` independent renders;
    defaults come from the scene's ``[reference]`` table, then 64 spp over 4 seeds.
    ``progress``: True/False for a progress bar on stderr (None: when it is a terminal), or a
    callable ``progress(done, total)`` called after each pass. ``cache_only``: return the
    cached image, or None without rendering. ``integrator`` (default: the scene's
    ``[reference]`` table, else ``"auto"``): ``"auto"`` = ``vl_volpath`` with 8³ brick majorants
    on a JIT variant (``volpath`` on the scalar one), ``"volpath"`` (Mitsuba's C++ plugin, one
    global majorant) or ``"vl_volpath"`` (the project's, reference/integrator.py) with its
    switches in ``integrator_options``, e.g. ``{"eye_indirect_phase": "isotropic"}``.
    ``meta["integrator"]``, ``["integrator_options"]`` and ``["integrator_reason"]`` say what ran.
    """
    return render_modes(scene, [mode], spp, seeds, seed, variant, rr_depth=rr_depth,
                        cache=cache, progress=progress, cache_only=cache_only, integrator=integrator,
                        integrator_options=integrator_options).get(mode)


def render_modes(scene, modes, spp: int | None = None, seeds: int | None = None,
                 seed: int | None = None,
                 variant: str | None = None, *, rr_depth: int | None = None, cache: bool = True,
                 progress=None, cache_only: bool = False, integrator: str | None = None,
                 integrator_options: dict | None = None) -> dict:
    """Several modes of one scene, rendering each max_depth they need once (``single``,
    ``multiple`` and ``higher`` together cost two renders, not four)."""
    plan = prepare(scene, modes, spp, seeds, seed, variant, rr_depth=rr_depth,
                   integrator=integrator, integrator_options=integrator_options)
    scene, opts, grids, request, keys = plan.scene, plan.opts, plan.grids, plan.request, plan.keys
    variant_name, why, int_opts = plan.variant, plan.variant_reason, plan.integrator_options
    integrator = plan.integrator
    import drjit as dr
    import mitsuba as mi

    out = {}
    for mode in modes:
        hit = cache_mod.get(keys[mode], {**request, "mode": mode, "cache_key": keys[mode]}) if cache else None
        if hit is not None:
            out[mode] = hit
    missing = [m for m in modes if m not in out]
    if not missing or cache_only:
        return out

    needed = sorted({p for m in missing for p in passes_of(m)}, key=lambda p: (p[0] < 0, p))
    stacks, walls = {}, {}
    report = progress if callable(progress) else None
    done, total = 0, len(needed) * len(opts["seed_values"])
    show = bool(progress) and not report if progress is not None else sys.stderr.isatty()
    if report:
        report(done, total)
    from tqdm import tqdm

    with tqdm(total=total, disable=not show, leave=False,
              desc=f"reference {scene.name}", unit="pass") as bar:
        for depth, sky in needed:
            start, stored, mi_scene, passes = time.perf_counter(), 0.0, None, []
            for s in opts["seed_values"]:
                hit = get_seed(plan, depth, sky, s) if cache else None   # from a distributed run
                if hit is not None:
                    passes.append(hit.pixels.astype(np.float64))
                    stored += float(hit.meta.get("wall_s", 0.0))
                else:
                    if mi_scene is None:
                        mi_scene = mi.load_dict(scene_dict(scene, grids, depth, opts["spp_per_seed"],
                                                           opts["rr_depth"], "transmittance" if sky else "scene",
                                                           integrator, int_opts))
                    passes.append(np.array(mi.render(mi_scene, seed=s, spp=opts["spp_per_seed"]),
                                           dtype=np.float64)[..., :3])
                    STATS["local_renders"] += 1
                bar.update()
                if report:
                    done += 1
                    report(done, total)
            dr.sync_thread()
            stacks[depth, sky], walls[depth, sky] = np.stack(passes), time.perf_counter() - start + stored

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
            "integrator_reason": plan.integrator_reason,
            "variant": variant_name,
            "variant_reason": why,
            "mitsuba": mi.__version__,
            "drjit": dr.__version__,
            "stderr_method": (f"std(ddof=1)/sqrt(K) over K={k} independent seeds" if k > 1
                              else "none (one seed)"),
            "wall_s": wall,
            "samples_per_s": float(width * height * opts["spp_per_seed"] * k * len(parts) / wall),
            **request,
            "cache_key": keys[mode],
            "cache": "miss" if cache else "off",
        }
        image = Image(samples.mean(axis=0).astype(np.float32), meta, layers)
        if not (np.isfinite(image.pixels).all() and all(np.isfinite(v).all() for v in layers.values())):
            raise RenderError(f"the {mode} reference render is not finite (float32 overflow: "
                              "lower medium.density_scale or the light's power)", "scene", scene.source)
        if cache:
            cache_mod.put(keys[mode], image)
        out[mode] = image
    return out
