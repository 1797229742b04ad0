"""Ground-truth renders of a Scene with Mitsuba 3 volumetric path tracing.

Modes: ``transmittance`` (max_depth 1 under a unit ``constant`` sky: pixel = T along the
camera ray), ``single`` (max_depth 2: exactly single scattering), ``multiple`` (max_depth
−1: all orders), ``higher`` (multiple − single: every order ≥ 2), and an integer ``n`` for
the n-th order, ``render(max_depth n+1) − render(n)``. Differences use the same seeds, so
their noise is that of the difference itself.

Noise: the image is the mean of K independent renders (``seeds``), each ``spp / K`` samples
per pixel; the ``stderr`` layer is the per-pixel standard error of that mean,
``std(ddof=1) / √K`` (not Mitsuba's ``moment`` integrator, which works in XYZ).

Integrator: ``"auto"`` (the default) is the project's ``vl_volpath`` with 8³ brick
majorants on a JIT variant and Mitsuba's ``volpath`` on ``scalar_rgb``
(:func:`reference.integrators.resolve`).

One pass — one ``max_depth``, with or without the unit sky — is loaded into Mitsuba once
(:class:`reference.passes.Pass`) and rendered once per seed; :func:`render_modes`,
:func:`render_seeds` and :func:`load_pass` (for benchmarks) all go through it.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

import scenes
from scenes import Image
from scenes.errors import RenderError

from . import cache as cache_mod
from . import variant as variant_mod
from .passes import Pass
from .request import (
    check_integrator_options,
    check_memory,
    check_mode,
    passes_of,
    resolve_integrator,
    settings_for,
)
from .translate import camera_inside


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
    integrator: str  # the one that runs ("auto" resolved)
    integrator_options: dict
    integrator_reason: str
    request: dict
    keys: dict


def _request(scene, grids) -> dict:
    """The request's own metadata (scene, its hash, the classification)."""
    supersampled = (
        f" (reference grid supersampled x{grids.supersample})" if grids.supersample > 1 else ""
    )
    return {
        "scene": scene.describe(),
        "scene_hash": scene.hash(),
        "classification": scene.transfer.classification + supersampled,
    }


def prepare(
    scene,
    modes,
    spp: int | None = None,
    seeds: int | None = None,
    seed: int | None = None,
    variant: str | None = None,
    *,
    rr_depth: int | None = None,
    integrator: str | None = None,
    integrator_options: dict | None = None,
) -> Plan:
    """Validate a request as :func:`render_modes` would and resolve it, rendering nothing.

    Loads Mitsuba to name the variant. Parameters are those of :func:`render_modes`.

    Returns
    -------
    Plan
        The loaded scene, its settings (:func:`settings_for`), classified grids, variant,
        the integrator that will run with its filled-in options, and each mode's cache key.
    """
    scene = scenes.load(scene)
    for mode in modes:
        check_mode(scene, mode)
    inside = camera_inside(scene)  # refuses a camera whose rays start inside and outside
    opts = settings_for(scene, spp, seeds, seed, rr_depth, integrator)
    check_memory(scene, opts)
    check_integrator_options(integrator_options)
    variant_name, why = variant_mod.choose_setting(variant)
    import mitsuba as mi

    name, int_opts, int_why = resolve_integrator(
        scene, opts["integrator"], integrator_options, variant_name
    )
    grids = scene.optical()
    keys = {}
    for mode in modes:
        identity = {
            "mode": mode,
            "spp_per_seed": opts["spp_per_seed"],
            "seeds": opts["seed_values"],
            "rr_depth": opts["rr_depth"],
            "variant": variant_name,
            "mitsuba": mi.__version__,
            "integrator": name,
            "integrator_options": int_opts,
            # entries rendered before the sensor carried the medium (black) never match
            **({"sensor_medium": True} if inside else {}),
        }
        keys[mode] = cache_mod.key(grids, scene, identity)
    return Plan(
        scene,
        tuple(modes),
        opts,
        grids,
        variant_name,
        why,
        name,
        int_opts,
        int_why,
        _request(scene, grids),
        keys,
    )


def _load(plan: Plan, depth: int, sky: bool) -> Pass:
    return Pass(
        plan.scene,
        plan.grids,
        depth,
        sky,
        plan.opts["spp_per_seed"],
        plan.opts["rr_depth"],
        plan.integrator,
        plan.integrator_options,
    )


# Per-seed entries: one seed of one pass (max_depth, unit sky), as Mitsuba rendered it
# (float32, stored exactly). Written by distributed runs (reports/distributed.py); a mode's
# image is then the same mean and std(ddof=1)/sqrt(K) over them that a serial render computes.
SEED_RENDERER = "reference-seed"

#: Per-seed passes :func:`render_modes` rendered itself in this process rather than finding
#: them cached (a distributed run checks that it enumerated every one).
STATS = {"local_renders": 0}


def seed_key(plan: Plan, depth: int, sky: bool, seed_value: int) -> str:
    """The cache key of one seed of one pass of ``plan``."""
    import mitsuba as mi

    identity = {
        "pass": [depth, bool(sky)],
        "seed": seed_value,
        "spp_per_seed": plan.opts["spp_per_seed"],
        "rr_depth": plan.opts["rr_depth"],
        "variant": plan.variant,
        "mitsuba": mi.__version__,
        "integrator": plan.integrator,
        "integrator_options": plan.integrator_options,
        **({"sensor_medium": True} if camera_inside(plan.scene) else {}),
    }
    return cache_mod.key(plan.grids, plan.scene, identity)


def _seed_expected(plan, depth, sky, seed_value) -> dict:
    return {
        "renderer": SEED_RENDERER,
        "max_depth": [depth],
        "seeds": [seed_value],
        "spp_per_seed": plan.opts["spp_per_seed"],
        "rr_depth": plan.opts["rr_depth"],
        "variant": plan.variant,
        "cache_key": seed_key(plan, depth, sky, seed_value),
    }


def get_seed(plan: Plan, depth: int, sky: bool, seed_value: int) -> Image | None:
    """The cached per-seed image of one pass, or None (absent, or corrupt and removed)."""
    expected = _seed_expected(plan, depth, sky, seed_value)
    return cache_mod.get(expected["cache_key"], expected)


def render_seeds(plan: Plan, depth: int, sky: bool, seed_values) -> list:
    """Render one pass for each of ``seed_values`` and store each as a per-seed cache entry.

    The same renders :func:`render_modes` makes (:class:`reference.passes.Pass`), each stored
    as soon as it is done (atomically); seeds already cached are skipped.

    Parameters
    ----------
    plan : Plan
        From :func:`prepare`.
    depth : int
        The pass's ``max_depth``.
    sky : bool
        The pass renders under the unit sky (transmittance).
    seed_values : iterable of int
        The seeds to render.

    Returns
    -------
    list of str
        The cache keys of the per-seed entries (:func:`seed_key`), in ``seed_values`` order.
    """
    import drjit as dr
    import mitsuba as mi

    scene, loaded, done = plan.scene, None, []
    for s in seed_values:
        expected = _seed_expected(plan, depth, sky, s)
        if cache_mod.get(expected["cache_key"], expected) is None:
            start = time.perf_counter()
            if loaded is None:
                loaded = _load(plan, depth, sky)
            raw = loaded.render(s).pixels
            if raw.dtype != np.float32:
                raise RenderError(
                    f"per-seed cache entries hold float32; variant {plan.variant} "
                    f"renders {raw.dtype}",
                    "variant",
                    scene.source,
                )
            meta = {
                **plan.request,
                **expected,
                "sky": bool(sky),
                "integrator": plan.integrator,
                "integrator_options": plan.integrator_options,
                "mitsuba": mi.__version__,
                "drjit": dr.__version__,
                "drjit_threads": dr.thread_count(),
                "wall_s": time.perf_counter() - start,
            }
            cache_mod.put(expected["cache_key"], Image(raw, meta))
        done.append(expected["cache_key"])
    return done


def render(
    scene,
    mode="multiple",
    spp: int | None = None,
    seeds: int | None = None,
    seed: int | None = None,
    variant: str | None = None,
    *,
    rr_depth: int | None = None,
    cache: bool = True,
    progress=None,
    cache_only: bool = False,
    integrator: str | None = None,
    integrator_options: dict | None = None,
) -> Image | None:
    """Render ``scene`` as ground truth in one mode.

    Parameters
    ----------
    scene : str, dict or scenes.Scene
        Anything :func:`scenes.load` takes.
    mode : str or int
        ``"transmittance"``, ``"single"``, ``"multiple"``, ``"higher"``, or a scattering
        order n ≥ 1.
    spp : int, optional
        Samples per pixel in total, split over ``seeds`` independent renders (default: the
        scene's ``[reference]`` table, then 64).
    seeds : int, optional
        Number K of independent renders (default: the table, then 4).
    seed : int, optional
        Base seed (default 0): the same seed gives the same pixels.
    variant : str, optional
        Mitsuba variant (default: :func:`reference.variant.choose`'s choice).
    rr_depth : int, optional
        Depth at which Russian roulette starts (default 64).
    cache : bool
        Read and write the content-addressed cache (:mod:`reference.cache`).
    progress : bool or callable, optional
        True/False for a progress bar on stderr (None: when it is a terminal), or a
        callable ``progress(done, total)`` called after each pass.
    cache_only : bool
        Return the cached image, or None without rendering.
    integrator : str, optional
        Default: the scene's ``[reference]`` table, else ``"auto"`` = ``vl_volpath`` with
        8³ brick majorants on a JIT variant (``volpath`` on the scalar one); ``"volpath"``
        (Mitsuba's C++ plugin, one global majorant) or ``"vl_volpath"`` (the project's,
        :mod:`reference.integrators.vl_volpath`).
    integrator_options : dict, optional
        ``vl_volpath`` switches, e.g. ``{"eye_indirect_phase": "isotropic"}``.

    Returns
    -------
    scenes.Image or None
        Linear RGB radiance (float32, (H, W, 3)), the ``stderr`` layer (K > 1) in the same
        units; ``meta["integrator"]``, ``["integrator_options"]`` and
        ``["integrator_reason"]`` say what ran, ``meta["wall_s"]`` and
        ``["samples_per_s"]`` what it cost. None only with ``cache_only`` and a miss.
    """
    return render_modes(
        scene,
        [mode],
        spp,
        seeds,
        seed,
        variant,
        rr_depth=rr_depth,
        cache=cache,
        progress=progress,
        cache_only=cache_only,
        integrator=integrator,
        integrator_options=integrator_options,
    ).get(mode)


def _render_pass(plan: Plan, depth: int, sky: bool, cache: bool, tick) -> tuple:
    """Every seed of one pass as a float64 stack (K, H, W, 3), from per-seed cache entries
    where a distributed run left them, and its wall time in seconds (theirs included)."""
    import drjit as dr

    start, stored, loaded, passes = time.perf_counter(), 0.0, None, []
    for s in plan.opts["seed_values"]:
        hit = get_seed(plan, depth, sky, s) if cache else None  # from a distributed run
        if hit is not None:
            passes.append(hit.pixels.astype(np.float64))
            stored += float(hit.meta.get("wall_s", 0.0))
        else:
            if loaded is None:
                loaded = _load(plan, depth, sky)
            passes.append(loaded.render(s).pixels.astype(np.float64))
            STATS["local_renders"] += 1
        tick()
    dr.sync_thread()
    return np.stack(passes), time.perf_counter() - start + stored


def _render_passes(plan: Plan, missing, cache: bool, progress) -> tuple[dict, dict]:
    """Each pass the ``missing`` modes need, once: ``(stacks, walls)`` by (depth, sky)."""
    needed = sorted({p for m in missing for p in passes_of(m)}, key=lambda p: (p[0] < 0, p))
    report = progress if callable(progress) else None
    total = len(needed) * len(plan.opts["seed_values"])
    show = bool(progress) and not report if progress is not None else sys.stderr.isatty()
    done = [0]
    if report:
        report(0, total)
    from tqdm import tqdm

    with tqdm(
        total=total, disable=not show, leave=False, desc=f"reference {plan.scene.name}", unit="pass"
    ) as bar:

        def tick():
            bar.update()
            if report:
                done[0] += 1
                report(done[0], total)

        stacks, walls = {}, {}
        for depth, sky in needed:
            stacks[depth, sky], walls[depth, sky] = _render_pass(plan, depth, sky, cache, tick)
    return stacks, walls


def _mode_image(plan: Plan, mode, stacks: dict, walls: dict, cache: bool) -> Image:
    """A mode's image from its passes' stacks: the mean over seeds, its standard error, and
    the metadata that says what ran."""
    import drjit as dr
    import mitsuba as mi

    opts, scene = plan.opts, plan.scene
    width, height = scene.camera.resolution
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
        "integrator": plan.integrator,
        "integrator_options": plan.integrator_options,
        "integrator_reason": plan.integrator_reason,
        "variant": plan.variant,
        "variant_reason": plan.variant_reason,
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "stderr_method": (
            f"std(ddof=1)/sqrt(K) over K={k} independent seeds" if k > 1 else "none (one seed)"
        ),
        "wall_s": wall,
        "samples_per_s": float(width * height * opts["spp_per_seed"] * k * len(parts) / wall),
        **plan.request,
        "cache_key": plan.keys[mode],
        "cache": "miss" if cache else "off",
    }
    image = Image(samples.mean(axis=0).astype(np.float32), meta, layers)
    if not (np.isfinite(image.pixels).all() and all(np.isfinite(v).all() for v in layers.values())):
        raise RenderError(
            f"the {mode} reference render is not finite (float32 overflow: "
            "lower medium.density_scale or the light's power)",
            "scene",
            scene.source,
        )
    return image


def render_modes(
    scene,
    modes,
    spp: int | None = None,
    seeds: int | None = None,
    seed: int | None = None,
    variant: str | None = None,
    *,
    rr_depth: int | None = None,
    cache: bool = True,
    progress=None,
    cache_only: bool = False,
    integrator: str | None = None,
    integrator_options: dict | None = None,
) -> dict:
    """Several modes of one scene, rendering each pass they need once.

    ``single``, ``multiple`` and ``higher`` together cost two passes, not four.

    Parameters
    ----------
    scene : str, dict or scenes.Scene
        Anything :func:`scenes.load` takes.
    modes : list
        Modes as :func:`render` takes them.
    spp, seeds, seed, variant, rr_depth, cache, progress, cache_only, integrator, \
integrator_options
        As for :func:`render`.

    Returns
    -------
    dict
        mode -> :class:`scenes.Image` (linear RGB radiance with its ``stderr`` layer); with
        ``cache_only``, only the modes found cached.
    """
    plan = prepare(
        scene,
        modes,
        spp,
        seeds,
        seed,
        variant,
        rr_depth=rr_depth,
        integrator=integrator,
        integrator_options=integrator_options,
    )
    out = {}
    for mode in modes:
        expected = {**plan.request, "mode": mode, "cache_key": plan.keys[mode]}
        hit = cache_mod.get(plan.keys[mode], expected) if cache else None
        if hit is not None:
            out[mode] = hit
    missing = [m for m in modes if m not in out]
    if not missing or cache_only:
        return out
    stacks, walls = _render_passes(plan, missing, cache, progress)
    for mode in missing:
        out[mode] = _mode_image(plan, mode, stacks, walls, cache)
        if cache:  # a full disk loses the cache entry, not the render
            cache_mod.keep(plan.keys[mode], out[mode])
    return out
