"""Scene → Mitsuba 3 scene dict, with every default that bites set explicitly.

The ground-truth set-up (README, "The reference"): a ``heterogeneous`` medium inside a ``cube`` with a ``null``
BSDF; ``gridvolume`` grids with ``filter_type='trilinear'``, ``wrap_mode='clamp'``,
``accel=False``; ``volpath`` with an explicit ``rr_depth``; ``hdrfilm`` with a ``box`` filter
and float32 components; ``fov_axis='y'``. The grids come from :meth:`scenes.Scene.optical`,
the one classification step.
"""

from __future__ import annotations

import numpy as np

from scenes import OpticalGrids, Scene

# mode -> the volpath max_depth renders it is made of: one depth, or the difference of two
# renders with the same seeds. Order n (an int) is (n + 1, n).
DEPTHS = {"transmittance": (1,), "single": (2,), "multiple": (-1,), "higher": (-1, 2)}


def _grid(data: np.ndarray, extent, raw: bool) -> dict:
    import mitsuba as mi

    if data.ndim == 3:
        data = data[..., None]
    ext = np.asarray(extent, dtype=float)
    return {
        "type": "gridvolume",
        "data": mi.TensorXf(np.ascontiguousarray(data, dtype=np.float32)),
        "to_world": mi.ScalarTransform4f().translate((-0.5 * ext).tolist()).scale(ext.tolist()),
        "filter_type": "trilinear",
        "wrap_mode": "clamp",
        "accel": False,
        "use_grid_bbox": False,
        "raw": raw,
    }


def sensor_dict(camera, spp: int) -> dict:
    import mitsuba as mi

    width, height = camera.resolution
    to_world = mi.ScalarTransform4f().look_at(origin=list(camera.origin),
                                              target=list(camera.target), up=list(camera.up))
    sensor = {
        "film": {"type": "hdrfilm", "width": width, "height": height,
                 "rfilter": {"type": "box"}, "component_format": "float32",
                 "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": spp},
    }
    if camera.type == "perspective":
        return {"type": "perspective", "fov": camera.fov, "fov_axis": "y",
                "to_world": to_world, **sensor}
    # Mitsuba's orthographic sensor spans x ∈ [−1, 1] across the width before to_world.
    s = 0.5 * camera.height * width / height
    return {"type": "orthographic", "to_world": to_world.scale([s, s, 1.0]), **sensor}


def emitter_dict(scene: Scene, mode: str) -> dict:
    light = scene.light
    if mode == "transmittance":
        return {"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}
    if light.type == "directional":
        return {"type": "directional", "direction": list(light.direction),
                "irradiance": {"type": "rgb", "value": list(light.irradiance)}}
    if light.type == "point":
        return {"type": "point", "position": list(light.position),
                "intensity": {"type": "rgb", "value": list(light.intensity)}}
    return {"type": "constant", "radiance": {"type": "rgb", "value": list(light.radiance)}}


def scene_dict(scene: Scene, grids: OpticalGrids, max_depth: int, spp: int,
               rr_depth: int, light_mode: str, integrator: str = "volpath",
               integrator_options: dict | None = None) -> dict:
    """The complete Mitsuba scene dict; ``light_mode`` 'transmittance' swaps in a unit sky.
    ``integrator``: Mitsuba's ``volpath`` or the project's ``vl_volpath`` (reference/integrator.py)
    with its switches ``integrator_options``."""
    import mitsuba as mi

    from .integrator import integrator_dict

    ext = np.asarray(scene.volume.extent, dtype=float)
    medium = {
        "type": "heterogeneous",
        "sigma_t": _grid(grids.sigma_t, ext, raw=True),
        "albedo": _grid(grids.albedo, ext, raw=False),
        "scale": 1.0,
        "has_spectral_extinction": False,
        "sample_emitters": True,
        "phase": scene.medium.phase.mitsuba(),
    }
    return {
        "type": "scene",
        "integrator": integrator_dict(integrator, max_depth, rr_depth, integrator_options),
        "volume": {"type": "cube", "to_world": mi.ScalarTransform4f().scale((0.5 * ext).tolist()),
                   "bsdf": {"type": "null"}, "interior": medium},
        "light": emitter_dict(scene, light_mode),
        "sensor": sensor_dict(scene.camera, spp),
    }
