"""``volumelight bench``: what the approximation costs, and what the path tracer would cost
for the same error.

- Frame time of the approximation over a grid of configurations (volume 128³ / 256³, image
  256² / 512², 128 / 256 slices, float16 / float32), for ``full``, ``direct`` and ``unlit``
  slicing in the same run, with the per-pass breakdown (observer passes alone, light passes
  alone) and ``lit_unlit_ratio``. Median of several frames after a warm-up; the GL context is
  finished before every clock read (inside the renderer).
- Reference samples per second on the same scene.
- What the learned field costs (``bench_models.learned_cost``): camera-only and light-change
  frames against the paper's, at a 64³ field, on the grid's largest configuration (and the
  quick-suite scenes in a full run).
- On the quick-suite scenes: the equal-error speed-up — the samples per pixel the path tracer
  needs for the approximation's error against a high-sample reference, their time, divided
  by the approximation's frame time.

Benchmarks are not tests: absolute times on a shared machine are noise; ratios within one
run are what to read.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from datetime import UTC, datetime

import numpy as np

import approx
import reference
import scenes
from reference.integrators import DEFAULT_MAJORANT_BRICK
from scenes import SettingsError
from scenes.model import MAX_RESOLUTION

from .bench_models import auto_defaults, learned_cost, median_frame

BENCH_SCENE = "bonsai"  # a real 256³ dataset; surface shading off (light transport only)
QUICK_GRID = {"volume": (64,), "image": (128,), "slices": (64,), "precision": ("f16",)}
FULL_GRID = {
    "volume": (128, 256),
    "image": (256, 512),
    "slices": (128, 256),
    "precision": ("f16", "f32"),
}


def bench_base():
    """The bonsai, or — where its dataset is absent (said in the result) — a procedural cloud."""
    base = scenes.load(BENCH_SCENE)
    try:
        base.volume.verify()
        return base
    except scenes.SceneError:
        return scenes.load("cloud-procedural").with_({"volume.resolution": 64})


def bench_scene(volume: int, image: int):
    """:func:`bench_base` resampled to ``volume``³ voxels, seen at ``image``² pixels."""
    base = bench_base()
    values = base.values
    n = values.shape[0]
    if volume != n:
        from scenes.sampling import sample_trilinear, voxel_centres

        values = sample_trilinear(values, voxel_centres((volume,) * 3)).astype(np.float32)
    spec = base.to_dict()
    spec["volume"] = {
        "source": np.ascontiguousarray(values),
        "extent": list(base.volume.extent),
        "normalize": "none",
    }
    spec["camera"]["resolution"] = [image, image]
    return scenes.load(spec)


def approx_grid(grid: dict, frames: int, progress=None):
    """Each configuration's frame times, yielded as soon as it is measured."""
    from tqdm import tqdm

    configs = [
        (v, i, s, p)
        for v in grid["volume"]
        for i in grid["image"]
        for s in grid["slices"]
        for p in grid["precision"]
    ]
    for volume, image, slices, precision in tqdm(
        configs, desc="bench approx", disable=progress is False
    ):
        scene = bench_scene(volume, image)
        base = {"slices": slices, "precision": precision, "surface": False}
        with approx.Renderer(scene) as r:
            t = {
                mode: median_frame(r, scene, {**base, "mode": mode}, ("eye", "light"), frames)
                for mode in ("unlit", "direct", "full")
            }
            interleaved = median_frame(
                r, scene, {**base, "mode": "full", "chunk": 1}, ("eye", "light"), frames
            )
            eye = median_frame(r, scene, {**base, "mode": "full"}, ("eye",), frames)
            light = median_frame(r, scene, {**base, "mode": "full"}, ("light",), frames)
        yield {
            "volume": volume,
            "image": image,
            "slices": slices,
            "precision": precision,
            "frame_s": t,
            "full_interleaved_s": interleaved,
            "full_observer_pass_s": eye,
            "full_light_pass_s": light,
            "lit_unlit_ratio": t["full"] / t["unlit"],
            "direct_unlit_ratio": t["direct"] / t["unlit"],
            "full_fps": 1.0 / t["full"],
        }


def reference_rate(volume: int, image: int, spp: int) -> dict:
    scene = bench_scene(volume, image)
    out = {}
    for mode in ("single", "multiple"):
        img = reference.render(scene, mode, spp=spp, seeds=2, cache=False, progress=False)
        out[mode] = {
            "samples_per_s": img.meta["samples_per_s"],
            "wall_s": img.meta["wall_s"],
            "spp": img.meta["spp"],
            "variant": img.meta["variant"],
            "integrator": img.meta["integrator"],
            "integrator_options": img.meta["integrator_options"],
        }
    return {"volume": volume, "image": image, **out}


def equal_error(scene_name: str, spp_high: int, seeds: int, frames: int) -> dict:
    """Samples per pixel at which the reference's own RMSE equals the approximation's RMSE
    against a high-sample reference (noise model σ₁/√n, checked by rendering at that n)."""
    scene = scenes.load(scene_name)
    high = reference.render(scene, "multiple", spp=spp_high, seeds=seeds, progress=False)
    with approx.Renderer(scene) as r:
        image = r.render(scene, mode="full")
        frame = median_frame(r, scene, {"mode": "full"}, ("eye", "light"), frames)
    mean_var_high = float(np.mean(high.stderr.astype(float) ** 2))
    err2 = float(np.mean((image.pixels.astype(float) - high.pixels) ** 2))
    true_err2 = max(err2 - mean_var_high, 1e-30)  # remove the ruler's own noise
    sigma1_sq = mean_var_high * high.meta["spp"]  # per-sample variance
    n_star = sigma1_sq / true_err2
    n_check = max(seeds, int(2 ** math.ceil(math.log2(max(n_star, 1.0)))))
    check = reference.render(
        scene, "multiple", spp=n_check, seeds=seeds, seed=1, cache=False, progress=False
    )
    check_err2 = float(np.mean((check.pixels.astype(float) - high.pixels) ** 2)) - mean_var_high
    seconds_per_spp = check.meta["wall_s"] / check.meta["spp"]
    ref_time = n_star * seconds_per_spp
    return {
        "scene": scene_name,
        "approx_rmse": math.sqrt(true_err2),
        "approx_frame_s": frame,
        "reference_spp_for_equal_error": n_star,
        "reference_seconds_per_spp": seconds_per_spp,
        "reference_time_for_equal_error_s": ref_time,
        "speedup": ref_time / frame,
        "check": {"spp": check.meta["spp"], "rmse": math.sqrt(max(check_err2, 0.0))},
        "high_reference_spp": high.meta["spp"],
        "denoised": denoised_at_equal_error(scene, high, math.sqrt(true_err2), frame),
    }


def denoised_at_equal_error(scene, high, approx_rmse: float, approx_frame_s: float) -> dict:
    """The path tracer + OIDN peer (:mod:`peers.pathtrace`) beside the approximation: the
    fewest spp of its curve whose RMSE (against ``high``, its noise removed, mean of two
    frames) is at most the approximation's, with their frame time; and at equal time, the
    RMSE at the most spp whose frame fits in the approximation's frame time."""
    from peers import pathtrace

    why = pathtrace.denoiser()
    if why:
        return {"unavailable": why}
    tracer = pathtrace.PathTracer(scene)
    var_high = float(np.mean(high.stderr.astype(float) ** 2))
    curve = []
    for k in (*pathtrace.SPP, 32, 64):
        shots = [tracer.frame("denoised", k, i) for i in range(2)]
        err2 = np.mean([np.mean((f.pixels - high.pixels) ** 2) for f in shots]) - var_high
        curve.append(
            {
                "spp": k,
                "rmse": math.sqrt(max(float(err2), 0.0)),
                "frame_s": float(np.median([f.frame_s for f in shots])),
            }
        )
    equal_error = next((c for c in curve if c["rmse"] <= approx_rmse), None)
    in_time = [c for c in curve if c["frame_s"] <= approx_frame_s]
    return {
        "curve": curve,
        "at_equal_error": equal_error,
        "at_equal_time": in_time[-1] if in_time else None,
    }


def machine() -> str:
    """This machine in words: host, CPUs, architecture and (where known) the CPU model."""
    model = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(
                (line.split(":", 1)[1].strip() for line in f if line.startswith("model name")),
                model,
            )
    except OSError:
        pass
    return (
        f"{platform.node()} ({os.cpu_count()} CPUs, "
        f"{platform.machine()}{', ' + model if model else ''})"
    )


MAX_VOLUME = 2048  # voxels per side (GL_MAX_3D_TEXTURE_SIZE of common drivers)
RESAMPLE_BYTES_PER_VOXEL = 170  # peak of bench_scene's trilinear resampling (measured)


def check_volume(volume: int) -> None:
    """``--config volume=N``: at most :data:`MAX_VOLUME`, and N³ voxels whose resampling fits
    in 80 % of the available memory — refused before anything is allocated."""
    from scenes.sources import available_memory

    if volume > MAX_VOLUME:
        raise SettingsError(
            f"must be at most {MAX_VOLUME} voxels per side, got {volume}", "--config volume"
        )
    need, avail = volume**3 * RESAMPLE_BYTES_PER_VOXEL, available_memory()
    if avail is not None and need > 0.8 * avail:
        raise SettingsError(
            f"{volume}³ voxels need about {need / 2**30:.1f} GiB to resample, more than 80% "
            f"of the {avail / 2**30:.1f} GiB available",
            "--config volume",
        )


def select(grid: dict, config: dict | None) -> dict:
    """The grid restricted by ``config`` ({"volume": 256, "precision": "f32", ...})."""
    out = dict(grid)
    for name, value in (config or {}).items():
        if name not in grid:
            raise SettingsError(
                f"unknown bench configuration key (known: {', '.join(grid)})", "--config"
            )
        if value not in grid[name] and not (
            name != "precision" and isinstance(value, int) and value > 0
        ):
            raise SettingsError(
                f"{name} must be one of {list(grid[name])} or a positive integer, got {value!r}",
                "--config",
            )
        if name == "volume":
            check_volume(value)
        if name == "image" and value > MAX_RESOLUTION:
            raise SettingsError(
                f"must be at most {MAX_RESOLUTION} pixels per side (camera.resolution's "
                f"limit), got {value!r}",
                "--config image",
            )
        out[name] = (value,)
    return out


def _header(quick: bool, frames: int, config: dict | None) -> dict:
    """The result's header (when, where, what), with empty ``approx`` and ``reference`` lists."""
    gl = approx.info()
    return {
        "created": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine(),
        "gl_renderer": gl["renderer"],
        "gl_version": gl["version"],
        "threads": int(os.environ.get("LP_NUM_THREADS") or os.cpu_count() or 1),
        "quick": quick,
        "scene": bench_base().name,
        "frames_per_median": frames,
        "config": config or {},
        "approx": [],
        "reference": [],
    }


def _integrators(grid: dict, quick: bool) -> list:
    """The integrator phase: a small scene when quick, else the cloud and the bench scene."""
    if quick:
        return [integrator_rates(bench_scene(grid["volume"][-1], 32), 32, 4, repeats=2)]
    rates = [integrator_rates("cloud-procedural", 64, 64)]
    base = bench_base()
    if base.name == BENCH_SCENE:
        rates.append(integrator_rates(base, 64, 32))
    return rates


def run(
    quick: bool = False,
    save=None,
    progress=None,
    config: dict | None = None,
    equal_error_suite=None,
) -> dict:
    """Every phase of the benchmark. ``save(result)`` is called after each measurement (the CLI
    rewrites bench.json and bench.md in its temporary output folder, swapped in when the bench
    ends: an interrupted bench leaves the previous output as it was, like every command).
    ``equal_error_suite`` (a :class:`reports.suites.plan.Suite`): its scenes, spp and seeds
    for the equal-error phase (full runs without ``config`` only)."""
    from tqdm import tqdm

    grid = select(QUICK_GRID if quick else FULL_GRID, config)
    frames = 2 if quick else 5
    started = time.perf_counter()
    result = _header(quick, frames, config)

    def saved():
        result["wall_s"] = time.perf_counter() - started
        if save is not None:
            save(result)

    for found in approx_grid(grid, frames, progress):
        result["approx"].append(found)
        saved()
    with tqdm(total=1, desc="bench reference", disable=progress is False) as bar:
        result["reference"].append(
            reference_rate(grid["volume"][-1], grid["image"][0], 4 if quick else 64)
        )
        bar.update()
    saved()
    with tqdm(total=1, desc="bench integrators", disable=progress is False) as bar:
        result["integrators"] = _integrators(grid, quick)
        bar.update()
    saved()
    result["learned_cost"] = []
    suite_scenes = [] if quick or config or equal_error_suite is None else equal_error_suite.scenes
    costed = [scenes.load(name) for name in suite_scenes]
    costed.append(bench_scene(grid["volume"][-1], grid["image"][-1]))
    for scene in tqdm(costed, desc="bench learned cost", disable=progress is False):
        result["learned_cost"].append(learned_cost(scene, frames))
        saved()
    if not quick and not config and equal_error_suite is not None:
        suite = equal_error_suite
        result["auto_defaults"] = []
        for name in tqdm(suite.scenes, desc="bench auto defaults", disable=progress is False):
            result["auto_defaults"].append(auto_defaults(name, suite.spp, suite.seeds, frames))
            saved()
        result["equal_error"] = []
        for name in tqdm(suite.scenes, desc="bench equal error", disable=progress is False):
            result["equal_error"].append(equal_error(name, suite.spp, suite.seeds, frames))
            saved()
    saved()
    return result


MAJORANTS = {"majorant_brick": DEFAULT_MAJORANT_BRICK}  # what integrator="auto" runs


def integrator_rates(scene_name, image: int, spp: int, repeats: int = 4) -> dict:
    """Samples per second of Mitsuba's ``volpath`` and the project's ``vl_volpath`` (without
    and with brick majorants, the default) on the same scene (a library name or a Scene) at
    ``image``² pixels, primal, for ``single`` and ``multiple``: a warm-up render of each first
    (JIT compile), then ``repeats`` renders with seeds 0…repeats−1, the integrators interleaved
    so that load from elsewhere hits them alike. Rate: from the median time. Variance per
    sample: the per-pixel variance over the repeats (ddof 1) × spp, averaged over pixels and
    channels — the variance of a one-sample estimate. ``*_efficiency_over_volpath``: equal-noise
    speed-up, (variance × time per sample) of volpath over that of the integrator. At least
    two repeats (a variance needs two)."""
    if repeats < 2:
        raise ValueError("integrator_rates needs repeats >= 2 for the variance per sample")
    variant, _ = reference.choose_variant()
    scene = scenes.load(scene_name).with_({"camera.resolution": [image, image]})
    grids = scene.optical()
    out = {"scene": scene.name, "image": image, "spp": spp, "variant": variant}
    for mode in ("single", "multiple"):
        configs = {
            "volpath": ("volpath", None),
            "vl_volpath": ("vl_volpath", None),
            "vl_volpath_majorants": ("vl_volpath", MAJORANTS),
        }
        loaded = {
            name: reference.load_pass(
                scene, mode, spp, rr_depth=64, integrator=i, integrator_options=o, grids=grids
            )
            for name, (i, o) in configs.items()
        }
        times = {name: [] for name in loaded}
        images = {name: [] for name in loaded}
        for _name, one_pass in loaded.items():  # twice: vl_volpath's first trace differs
            for warm in range(2):
                one_pass.render(1000 + warm)
        for r in range(repeats):
            for name, one_pass in loaded.items():
                run = one_pass.render(r)  # timed from mi.render to Dr.Jit's sync
                times[name].append(run.wall_s)
                images[name].append(run.pixels.astype(np.float64))
        rates = {name: image * image * spp / statistics.median(t) for name, t in times.items()}
        variance = {
            name: float(np.var(np.stack(im), axis=0, ddof=1).mean() * spp)
            for name, im in images.items()
        }
        cost = {name: variance[name] / rates[name] for name in loaded}  # variance × s per sample
        out[mode] = {
            **{f"{name}_samples_per_s": rate for name, rate in rates.items()},
            **{f"{name}_variance_per_sample": v for name, v in variance.items()},
            "vl_over_volpath": rates["vl_volpath"] / rates["volpath"],
            "majorants_over_volpath": rates["vl_volpath_majorants"] / rates["volpath"],
            **{
                f"{name}_efficiency_over_volpath": (
                    cost["volpath"] / cost[name] if cost[name] > 0 else None
                )
                for name in ("vl_volpath", "vl_volpath_majorants")
            },
        }
    out["majorant_options"] = MAJORANTS
    return out
