"""Scene → Mitsuba 3 scene dict, with every default that bites set explicitly.

The ground-truth set-up (README, "The reference"): a ``heterogeneous`` medium inside a
``cube`` with a ``null`` BSDF; ``gridvolume`` grids with ``filter_type='trilinear'``,
``wrap_mode='clamp'``, ``accel=False``; the integrator that ``integrator="auto"`` resolves
to (``vl_volpath`` with 8³ brick majorants on a JIT variant, ``volpath`` on ``scalar_rgb``:
:func:`reference.integrators.resolve`) with an explicit ``rr_depth``; ``hdrfilm`` with a
``box`` filter and float32 components; ``fov_axis='y'``. The grids come from
:meth:`scenes.Scene.optical`, the one classification step. This module is the only place
that builds Mitsuba scene dicts (its integrator entry:
:func:`reference.integrators.integrator_dict`).
"""

from __future__ import annotations

import numpy as np

from scenes import OpticalGrids, Scene, SceneError

#: mode -> the integrator ``max_depth`` renders it is made of: one depth, or the difference
#: of two renders with the same seeds. Order n (an int) is (n + 1, n).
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
    """The Mitsuba sensor of a camera: box-filtered float32 RGB ``hdrfilm``, an
    ``independent`` sampler of ``spp`` samples per pixel, ``fov_axis='y'`` (degrees); an
    orthographic camera's ``height`` (world units) spans the image's height."""
    import mitsuba as mi

    width, height = camera.resolution
    to_world = mi.ScalarTransform4f().look_at(
        origin=list(camera.origin), target=list(camera.target), up=list(camera.up)
    )
    sensor = {
        "film": {
            "type": "hdrfilm",
            "width": width,
            "height": height,
            "rfilter": {"type": "box"},
            "component_format": "float32",
            "pixel_format": "rgb",
        },
        "sampler": {"type": "independent", "sample_count": spp},
    }
    if camera.type == "perspective":
        return {
            "type": "perspective",
            "fov": camera.fov,
            "fov_axis": "y",
            "to_world": to_world,
            **sensor,
        }
    # Mitsuba's orthographic sensor spans x ∈ [−1, 1] across the width before to_world.
    s = 0.5 * camera.height * width / height
    return {"type": "orthographic", "to_world": to_world.scale([s, s, 1.0]), **sensor}


def emitter_dict(scene: Scene, mode: str) -> dict:
    """The scene's light as a Mitsuba emitter (``directional``: irradiance RGB; ``point``:
    intensity RGB in W/sr; else a ``constant`` sky of radiance RGB); ``mode``
    ``"transmittance"`` swaps in a unit ``constant`` sky."""
    light = scene.light
    if mode == "transmittance":
        return {"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}
    if light.type == "directional":
        return {
            "type": "directional",
            "direction": list(light.direction),
            "irradiance": {"type": "rgb", "value": list(light.irradiance)},
        }
    if light.type == "point":
        return {
            "type": "point",
            "position": list(light.position),
            "intensity": {"type": "rgb", "value": list(light.intensity)},
        }
    return {"type": "constant", "radiance": {"type": "rgb", "value": list(light.radiance)}}


def scene_dict(
    scene: Scene,
    grids: OpticalGrids,
    max_depth: int,
    spp: int,
    rr_depth: int,
    light_mode: str,
    integrator: str = "volpath",
    integrator_options: dict | None = None,
    hide_emitters: bool = False,
) -> dict:
    """The complete Mitsuba scene dict of a Scene.

    Parameters
    ----------
    scene : scenes.Scene
        The validated scene (extent, medium phase, light, camera).
    grids : scenes.OpticalGrids
        Its classified grids (:meth:`scenes.Scene.optical`): σt in 1/world-unit, albedo RGB.
    max_depth : int
        The integrator's path depth (1 transmittance, 2 single scattering, −1 all orders).
    spp : int
        Samples per pixel of the sampler.
    rr_depth : int
        Depth at which Russian roulette starts.
    light_mode : str
        ``"transmittance"`` swaps in a unit ``constant`` sky; anything else keeps the light.
    integrator : str
        ``"volpath"`` (Mitsuba's) or ``"vl_volpath"``, already resolved: the reference's
        default ``"auto"`` is resolved by :func:`reference.integrators.resolve` before this.
    integrator_options : dict, optional
        ``vl_volpath`` switches (:func:`reference.integrators.check_options`).
    hide_emitters : bool
        The integrator hides emitters seen directly from a ray's origin (probes only).

    Returns
    -------
    dict
        For :func:`mitsuba.load_dict`.
    """
    import mitsuba as mi

    from .integrators import integrator_dict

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
    sensor = sensor_dict(scene.camera, spp)
    inside = camera_inside(scene)
    if inside:
        # Mitsuba starts camera rays in the sensor's medium (vacuum without one): a camera
        # inside the box must carry the box's medium, shared by reference, not copied.
        sensor["medium"] = {"type": "ref", "id": "medium"}
        sensor["near_clip"] = NEAR_CLIP_INSIDE * float(ext.max())
    return {
        "type": "scene",
        "integrator": integrator_dict(
            integrator, max_depth, rr_depth, integrator_options, hide_emitters
        ),
        **({"medium": medium} if inside else {}),
        "volume": {
            "type": "cube",
            "to_world": mi.ScalarTransform4f().scale((0.5 * ext).tolist()),
            "bsdf": {"type": "null"},
            "interior": {"type": "ref", "id": "medium"} if inside else medium,
        },
        "light": emitter_dict(scene, light_mode),
        "sensor": sensor,
    }


#: A camera inside the box starts its rays this close to its origin (in units of the box's
#: largest side) instead of Mitsuba's default ``near_clip`` of 0.01, which would skip that
#: much of the medium in front of the lens.
NEAR_CLIP_INSIDE = 1e-6


def camera_inside(scene: Scene) -> bool:
    """Whether ``scene``'s camera rays start inside the box (the sensor must then carry the
    box's medium). :class:`scenes.SceneError` (key ``camera.origin``) for an orthographic
    image rectangle that cuts the box's boundary: rays would start both inside and outside
    the medium, and a Mitsuba sensor has one medium."""
    inside = scene.camera.starts_inside(scene.volume.extent)
    if inside is None:
        raise SceneError(
            "the orthographic camera's image rectangle (camera.height wide) cuts the volume's "
            "boundary: rays would start both inside and outside the medium; move the camera "
            "wholly inside or outside the box",
            "camera.origin",
            scene.source,
        )
    return inside
