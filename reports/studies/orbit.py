"""Orbit flicker: every model and peer over a small camera orbit across the half-angle switch.

The camera turns about its target's up axis in :data:`STEP` degree steps, :data:`FRAMES`
frames centred on the azimuth where the angle between the view direction and the light's
direction of propagation crosses 90° — where half-angle slicing switches between its "under"
(front-to-back) and "over" (back-to-front) paths, and is known to pop. Each method's
frame-to-frame change is measured against the reference's on the same orbit
(:func:`reports.measures.temporal.orbit_flicker`), beside the reference's own noise floor.
The orbit is drawn at :data:`RESOLUTION` against references of :data:`SPP` samples over
:data:`SEEDS` seeds (cached like every reference).
"""

from __future__ import annotations

import numpy as np

import approx
from peers import pathtrace
from peers import vtk as vtk_peer
from reports.measures import temporal
from reports.studies.requests import Request
from scenes.model import rotate

FRAMES = 6
STEP = 6.0  # degrees of camera azimuth per frame
RESOLUTION = (64, 64)
SPP, SEEDS = 256, 8


def _light_direction(scene) -> np.ndarray:
    light = scene.light
    if light.type == "point":
        d = np.asarray(scene.camera.target, float) - np.asarray(light.position, float)
    else:
        d = np.asarray(light.direction, float)
    return d / np.linalg.norm(d)


def switch_azimuth(scene) -> float | None:
    """The camera azimuth (degrees, nearest 0) at which view·light changes sign, or None when
    no orbit about the up axis crosses it."""
    cam = scene.camera
    target, up = np.asarray(cam.target, float), np.asarray(cam.up, float)
    offset, light = np.asarray(cam.origin, float) - target, _light_direction(scene)

    def cosine(phi):
        view = -rotate(offset, up, phi)
        return float(view @ light) / float(np.linalg.norm(view))

    grid = np.arange(-180.0, 180.5, 1.0)
    values = [cosine(p) for p in grid]
    crossings = [i for i in range(len(grid) - 1) if values[i] * values[i + 1] <= 0]
    if not crossings:
        return None
    i = min(crossings, key=lambda j: abs(grid[j]))
    lo, hi = grid[i], grid[i + 1]
    for _ in range(40):  # bisection on the sign change
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cosine(lo) * cosine(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def frames(scene, count: int | None = None, step: float | None = None) -> tuple[list, float | None]:
    """The orbit's scenes at :data:`RESOLUTION` and the switch azimuth they straddle."""
    count, step = count or FRAMES, step or STEP
    centre = switch_azimuth(scene)
    start = (centre or 0.0) - step * (count - 1) / 2
    out = []
    for t in range(count):
        origin = scene.camera.turned(start + t * step).origin
        out.append(
            scene.with_({"camera.origin": list(origin), "camera.resolution": list(RESOLUTION)})
        )
    return out, centre


def references(scene, orbit=None) -> list:
    """The orbit's reference requests (the suite's plan lists them); ``orbit``: its scenes,
    if :func:`frames` has made them already."""
    return [Request(s, ("multiple",), SPP, SEEDS) for s in orbit or frames(scene)[0]]


def _approx_frames(orbit, renderer, settings) -> list:
    return [renderer.render(s, **settings).pixels for s in orbit]


def of_scene(scene, models: dict, peers: dict, supersample: int, cache=True, progress=None) -> dict:
    """Orbit flicker of every method on ``scene``: ``models`` and ``peers`` (label → approx
    settings; a peer of None is VTK), and the path-tracing peers."""
    orbit, centre = frames(scene)
    refs = [r.render(cache=cache, progress=progress)["multiple"] for r in references(scene, orbit)]
    ref_pixels = [r.pixels for r in refs]
    flicker = {}
    with approx.Renderer(orbit[0]) as renderer:
        for label, settings in {**models, **peers}.items():
            if settings is None:
                if vtk_peer.available() is None:
                    shots = [i.pixels for i in vtk_peer.render_all(orbit, supersample, frames=2)]
                    flicker[label] = temporal.orbit_flicker(shots, ref_pixels)
                continue
            own = {"supersample": supersample, "mode": "full", **settings}
            flicker[label] = temporal.orbit_flicker(
                _approx_frames(orbit, renderer, own), ref_pixels
            )
        direct = [renderer.render(s, supersample=supersample, mode="direct") for s in orbit]
        paths = [d.meta.get("compositing") for d in direct]
        cover = [
            pathtrace.coverage(renderer.render(s, **pathtrace.COVERAGE_SETTINGS)) for s in orbit
        ]
    flicker.update(_path_tracing(orbit, ref_pixels, direct, cover))
    return {
        "frames": len(orbit),
        "step_deg": STEP,
        "switch_azimuth_deg": centre,
        "crosses_switch": centre is not None,
        "paths": paths,
        "resolution": list(RESOLUTION),
        "reference": {"spp": SPP, "seeds": SEEDS},
        "reference_noise_floor": temporal.orbit_noise_floor(ref_pixels, [r.stderr for r in refs]),
        "flicker": flicker,
    }


def _path_tracing(orbit, ref_pixels, direct, cover) -> dict:
    from reports.studies.pathpeers import LABELS, SHOWN_SPP

    why = pathtrace.denoiser()
    tracers = [pathtrace.PathTracer(s) for s in orbit]  # each frame's passes, shared by the peers
    out = {}
    for kind, label in LABELS.items():
        if kind != "raw" and why:
            continue
        shots = [
            t.frame(kind, SHOWN_SPP, i, direct[i], cover[i]).pixels for i, t in enumerate(tracers)
        ]
        out[label] = temporal.orbit_flicker(shots, ref_pixels)
    return out
