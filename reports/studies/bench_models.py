"""``volumelight bench``'s model phases: the auto defaults against the old fixed ones, and what
the learned field costs against the paper's frame (camera-only and light-change frames).

Like the rest of the bench, ratios within one run are what to read.
"""

from __future__ import annotations

import math
import statistics

import numpy as np

import approx
import reference
import scenes

FIXED_DEFAULTS = {"slices": 256, "light_resolution": 256}


def auto_defaults(scene_name: str, spp: int, seeds: int, frames: int) -> dict:
    """The auto defaults against the old fixed ones on one scene at its own resolution, one
    sample per pixel, ``full``: the median frame times (their ratio is the speed-up) and, where
    the suite's reference (``spp`` over ``seeds``) is in the cache, both relMSEs against it and
    its noise floor; for the paper's defaults and the ``recommended`` preset."""
    from reports.measures.metrics import EPS

    scene = scenes.load(scene_name)
    ref = reference.render(scene, "multiple", spp=spp, seeds=seeds, cache_only=True)
    out: dict = {"scene": scene_name, "models": {}}
    if ref is not None:
        r, se = ref.pixels.astype(np.float64), ref.stderr.astype(np.float64)
        out["noise_floor"] = float((se * se / (r * r + EPS)).mean())
    with approx.Renderer(scene) as renderer:
        for model, preset in (("paper", {}), ("recommended", {"preset": "recommended"})):
            row = {}
            for name, settings in (("fixed", FIXED_DEFAULTS), ("auto", {})):
                settings = {**preset, **settings, "mode": "full"}
                image = renderer.render(scene, **settings)
                row[name] = {
                    "frame_s": median_frame(renderer, scene, settings, ("eye", "light"), frames),
                    "slices": image.meta["settings"]["slices"],
                    "light_resolution": image.meta["settings"]["light_resolution"],
                }
                if ref is not None:
                    d = image.pixels.astype(np.float64) - r
                    row[name]["relmse"] = float((d * d / (r * r + EPS)).mean())
            row["speedup"] = row["fixed"]["frame_s"] / row["auto"]["frame_s"]
            out["models"][model] = row
    return out


def _turned(scene, part: str, degrees: float):
    """``scene`` with its camera (``part = "camera"``) or light turned about the y axis through
    the box's centre by ``degrees``."""
    a = math.radians(degrees)
    turn = np.array(
        [[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0, math.cos(a)]]
    )
    if part == "camera":
        return scene.with_({"camera.origin": (turn @ np.asarray(scene.camera.origin)).tolist()})
    key = "position" if scene.light.type == "point" else "direction"
    value = np.asarray(getattr(scene.light, key), dtype=np.float64)
    return scene.with_({f"light.{key}": (turn @ value).tolist()})


def learned_cost(scene, frames: int, field_resolution=64) -> dict:
    """What ``indirect_model = "learned"`` costs against the paper's frame at the same
    settings, in one renderer: the medians of ``frames`` frames (upload and field pass
    included, after a warm-up) of the learned model while the camera turns 2° a frame
    (camera-only: the field is reused) and while the light turns 2° a frame (every frame
    recomputes the field; ``field_s`` its share), each frame right after the paper's frame of
    the same view, whose median over both series is ``paper_s``: interleaved, the machine's
    drift falls on both sides of each ratio."""
    learned = {"indirect_model": "learned", "field_resolution": field_resolution}
    paper: list[float] = []

    def median(part):
        times, fields = [], []
        for k in range(frames + 1):
            turned = _turned(scene, part, 2.0 * k)
            p = renderer.frame(turned)
            f = renderer.frame(turned, **learned)
            if k > 0:  # the first pair warms up
                paper.append(p["upload_s"] + p["frame_s"])
                times.append(f["upload_s"] + f["frame_s"])
                fields.append(f["field"]["s"])
        return statistics.median(times), statistics.median(fields), f

    with approx.Renderer(scene) as renderer:
        camera_s, camera_field_s, last = median("camera")
        light_s, field_s, _ = median("light")
    paper_s = statistics.median(paper)
    return {
        "scene": scene.name,
        "image": list(scene.camera.resolution),
        "slices": last["settings"]["slices"],
        "field_resolution": last["field"]["resolution"],
        "paper_s": paper_s,
        "camera_only_s": camera_s,
        "light_change_s": light_s,
        "field_s": field_s,
        "camera_only_field_s": camera_field_s,
        "camera_only_ratio": camera_s / paper_s,
        "light_change_ratio": light_s / paper_s,
    }


def median_frame(renderer, scene, settings, passes, frames):
    """Median ``frame_s`` of ``frames`` frames after a warm-up (uploads are not timed)."""
    renderer.frame(scene, passes=passes, **settings)
    return statistics.median(
        renderer.frame(scene, passes=passes, **settings)["frame_s"] for _ in range(frames)
    )
