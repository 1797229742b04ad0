"""What the approximation can render, decided without GL: a frame's settings and its refusals.

:func:`check` runs every refusal :meth:`approx.Renderer.frame` makes before it draws — an
environment light, a camera or point light inside (or too close to) the box, a view that
half-angle slicing cannot order — on the CPU, so that a planner (``reports/distributed.py``)
can ask before it schedules a comparison.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

import scenes
from scenes.indirect import INDIRECT_MODELS
from scenes.settings import APPROX, UNLIT_MODES, validate
from scenes.sources import available_memory

from . import auto
from . import geometry as geo
from .context import GLUnavailable

#: float16's largest finite value and its smallest normal one (buffers under precision "f16").
F16_MAX = 65504.0
F16_TINY = 2.0**-14
#: Under f16, σt must round to within this relative error wherever it matters — where the
#: optical depth across the box, σt × its largest side, is at least F16_DEPTH_FLOOR.
F16_RELATIVE = 1e-3
F16_DEPTH_FLOOR = 1e-3

#: The modes whose light buffer carries the blurred indirect term (the blur term of the light
#: buffer's auto size).
BLURRED_MODES = ("full", "indirect")


def blur_radius(opts) -> float:
    """The blur radius over the box's depth (world units) that a frame's light buffer is
    margined for (``approx.geometry.light_projection``) and, in :data:`BLURRED_MODES`, sized
    for (``approx.auto.light_resolution_for``): ``opts.blur_radius`` for a model whose buffer
    carries the blurred term (``light_blur``, ``scenes/indirect.py``), else 0."""
    return float(opts.blur_radius) if INDIRECT_MODELS[opts.indirect_model].light_blur else 0.0


ENVIRONMENT = "the Kniss model has no environment lighting; use a directional or point light"


def settings_for(scene: scenes.Scene, *tables: dict) -> Any:
    """A frame's settings: the defaults < the scene's ``[approx]`` < ``tables`` (validated
    partial tables, later ones winning), with ``slices = "auto"`` resolved to a count for the
    scene's volume, camera and light (:func:`approx.auto.slices_for`), then
    ``light_resolution = "auto"`` to texels (:func:`approx.auto.light_resolution_for`) and
    ``field_resolution = "auto"`` to cells (:func:`approx.auto.field_resolution_for`).

    Parameters
    ----------
    scene : scenes.Scene
        A loaded scene.
    *tables : dict
        Already validated partial settings tables (:func:`scenes.settings.validate`).

    Returns
    -------
    scenes.settings.ApproxSettings
        Every setting, ``slices`` a count, ``light_resolution`` in texels per side and
        ``field_resolution`` in cells per side: what the frame draws and what its
        ``meta["settings"]`` records.
    """
    opts: Any = scenes.settings.approx(scene.approx, *tables)
    extent, lit = scene.volume.extent, opts.mode not in UNLIT_MODES
    cam = scene.camera
    inside = np.all(np.abs(np.asarray(cam.origin, dtype=np.float64)) <= 0.5 * np.asarray(extent))
    v = cam.forward if inside else geo.view_direction(cam)  # inside: refused by check()
    try:
        ld = v if scene.light.type == "environment" else geo.light_direction(scene.light)
        h = geo.choose_slicing(v, ld, extent, 1, opts.half_angle, lit).h
        footprint = geo.light_footprint(scene.light, extent, h) if lit else 0.0
    except geo.UnsupportedGeometry:  # refused by check(); any size will do until then
        h, footprint = v, 0.0
    shape = scene.values.shape
    slices = auto.slices_for(opts.slices, h, shape, extent)
    voxel = float(min(np.asarray(extent, dtype=np.float64) / np.asarray(shape[:3][::-1])))
    blur = blur_radius(opts) / math.sqrt(slices) if opts.mode in BLURRED_MODES else 0.0
    spacing = float(np.ptp(geo.box_corners(extent) @ h)) / slices
    light = (
        auto.light_resolution_for(
            opts.light_resolution,
            footprint,
            voxel,
            spacing,
            blur,
            geo.eye_footprint(scene.camera, extent, opts.supersample),
        )
        if footprint > 0.0
        else auto.LIGHT_AUTO_RANGE[0]
        if opts.light_resolution == "auto"
        else int(opts.light_resolution)
    )
    field = auto.field_resolution_for(opts.field_resolution, shape)
    return opts.replace(slices=slices, light_resolution=light, field_resolution=field)


def check(scene: Any, settings: Any = None) -> None:
    """Raise :class:`~approx.geometry.UnsupportedGeometry` (with the reason) where
    :meth:`approx.Renderer.frame` would refuse the frame; return None where it would draw.

    The refusals are the model's limits, not GL's (GL limits raise ``GLUnavailable`` when
    the renderer uploads): the model has no environment light (docs/DESIGN.md, "Lights"); the
    half-angle sweep (Kniss et al. 2003, §4) must order every eye ray and every light ray
    front to back — no camera inside the box or seeing it at too wide an angle to the slice
    axis, no point light inside or too close to it, no view exactly opposed to a forced
    half-angle path.

    Parameters
    ----------
    scene : scenes.Scene, str, dict or path
        Anything :func:`scenes.load` takes.
    settings : dict, ApproxSettings or None
        Settings overrides (validated here, layered over the scene's ``[approx]`` as
        :func:`approx.render` layers them), or a frame's resolved settings
        (:meth:`approx.Renderer.settings_for`).

    Raises
    ------
    UnsupportedGeometry
        The configuration half-angle slicing cannot render, with the reason.
    scenes.SettingsError
        A setting is invalid.

    Examples
    --------
    >>> check("sphere-thin", {"slices": 64})
    >>> try:
    ...     check("point-light-inside")
    ... except geo.UnsupportedGeometry as refusal:
    ...     print(refusal.key, "|", refusal.problem.split(":")[0])
    light.position | the point light is inside or too close to the volume
    """
    scene = scenes.load(scene)
    if settings is None or isinstance(settings, Mapping):
        opts = settings_for(scene, validate(APPROX, dict(settings or {})))
    else:
        opts = settings
    where = scene.source
    if scene.light.type == "environment" and opts.mode != "transmittance":
        raise geo.UnsupportedGeometry(ENVIRONMENT, "light.type", where)
    check_camera(scene)
    if opts.precision == "f16":
        check_sigma_f16(scene)
    try:
        geo.slicing_for(
            scene.camera,
            scene.light,
            scene.volume.extent,
            slices=opts.slices,
            lit=opts.mode not in UNLIT_MODES,
            half_angle=opts.half_angle,
            blur_radius=blur_radius(opts),
            light_resolution=opts.light_resolution,
        )
    except geo.UnsupportedGeometry as refusal:  # name the scene's file beside the key
        raise geo.UnsupportedGeometry(refusal.problem, refusal.key, where) from None


CAMERA_INSIDE = (
    "the camera is inside the volume (the box of volume.extent): half-angle slicing composites "
    "whole slices and cannot start an eye ray inside the medium; render this view with the "
    "reference, or move the camera outside"
)
ORTHOGRAPHIC_BEHIND = (
    "the orthographic camera's image plane cuts the volume: the part of the box behind "
    "camera.origin would be drawn; move the camera back until the whole box is in front of it"
)


def check_camera(scene: Any) -> None:
    """Refuse (key ``camera.origin``) a camera whose eye rays would start inside the box: a
    perspective camera whose origin is inside or on the box; an orthographic camera whose
    image plane (through its origin, normal to the view) has any part of the box behind it —
    the eye pass's orthographic projection draws both sides of that plane."""
    cam, extent = scene.camera, scene.volume.extent
    if cam.type == "perspective":
        if np.all(np.abs(np.asarray(cam.origin, dtype=np.float64)) <= 0.5 * np.asarray(extent)):
            raise geo.UnsupportedGeometry(CAMERA_INSIDE, "camera.origin", scene.source)
        return
    depth = (geo.box_corners(extent) - np.asarray(cam.origin, dtype=np.float64)) @ cam.forward
    if depth.min() <= 0.0:
        raise geo.UnsupportedGeometry(ORTHOGRAPHIC_BEHIND, "camera.origin", scene.source)


def check_sigma_f16(scene: Any) -> None:
    """Under precision "f16" the property textures hold σt = density_scale × extinction
    (formed in float32, :mod:`approx.resources`): refuse (:class:`scenes.SettingsError`
    naming the transfer point) a σt above :data:`F16_MAX`, or one that f16 rounds by more
    than :data:`F16_RELATIVE` where the box's optical depth is at least
    :data:`F16_DEPTH_FLOOR` (f16 subnormals)."""
    scale, side = scene.medium.density_scale, float(max(scene.volume.extent))
    for i, point in enumerate(scene.transfer.points):
        sigma = float(np.float32(np.float32(point.extinction) * np.float32(scale)))
        key = f"transfer.points[{i}].extinction"
        if sigma > F16_MAX:
            raise scenes.SettingsError(
                f"σt = {point.extinction:g} × medium.density_scale {scale:g} = {sigma:g} "
                f"per world unit exceeds float16's largest value {F16_MAX:g} "
                '(approx.precision = "f16"); use precision "f32"',
                key,
                scene.source,
            )
        rounded = float(np.float16(sigma))
        if sigma * side >= F16_DEPTH_FLOOR and abs(rounded - sigma) > F16_RELATIVE * sigma:
            raise scenes.SettingsError(
                f"σt = {sigma:g} per world unit is below float16's normal range ({F16_TINY:.3g}) "
                f'and rounds to {rounded:g} (approx.precision = "f16"); use precision "f32"',
                key,
                scene.source,
            )


def check_peak_f16(scene: Any, peak: float) -> None:
    """Under precision "f16" the eye buffer saturates at :data:`F16_MAX`: a frame whose
    brightest sample reaches it is refused (:class:`scenes.RenderError` naming the light's
    power), never returned capped."""
    if not peak < F16_MAX * (1.0 - 2.0**-11):
        light = scene.light
        key = {"directional": "light.irradiance", "point": "light.intensity"}.get(
            light.type, "light.radiance"
        )
        raise scenes.RenderError(
            f"the image reaches float16's largest value {F16_MAX:g} (approx.precision = "
            f'"f16" buffers saturate): lower {key} or use precision "f32"',
            key,
            scene.source,
        )


def check_limits(
    limits: Mapping[str, Any], scene: Any, opts: Any, surface: bool, ring: int
) -> None:
    """Raise :class:`~approx.context.GLUnavailable` where a frame exceeds the GL's limits
    (``limits``: ``ctx.info``) or 80 % of the available memory: the volume texture's side, the
    eye or light buffer's side, the bytes of the textures and buffers."""
    shape = scene.values.shape
    where = scene.source or "<dict>"
    if max(shape) > limits["GL_MAX_3D_TEXTURE_SIZE"]:
        raise GLUnavailable(
            f"{where}: volume.source: the volume's {max(shape)} voxels along one axis exceed "
            f"GL_MAX_3D_TEXTURE_SIZE = {limits['GL_MAX_3D_TEXTURE_SIZE']}"
        )
    eye_side = max(scene.camera.resolution) * opts.supersample
    side = max(eye_side, opts.light_resolution)
    viewport = min(limits["GL_MAX_TEXTURE_SIZE"], *limits["GL_MAX_VIEWPORT_DIMS"])
    if side > viewport:
        which = "camera.resolution × supersample" if eye_side == side else "light_resolution"
        key = "camera.resolution" if eye_side == side else "approx.light_resolution"
        raise GLUnavailable(
            f"{where}: {key}: {which} {side} exceeds this GL's limit of {viewport} pixels "
            "per side "
            f"(GL_MAX_TEXTURE_SIZE {limits['GL_MAX_TEXTURE_SIZE']}, "
            f"GL_MAX_VIEWPORT_DIMS {list(limits['GL_MAX_VIEWPORT_DIMS'])})"
        )
    bytes_per = 4 if opts.precision == "f32" else 2
    width, height = (n * opts.supersample for n in scene.camera.resolution)
    need = int(np.prod(shape)) * bytes_per * (1 + 4 * (2 + surface)) + bytes_per * 4 * (
        ring * opts.light_resolution**2 + width * height
    )
    avail = available_memory()
    if avail is not None and need > 0.8 * avail:
        raise GLUnavailable(
            f"the volume and buffers need {need / 2**30:.1f} GiB, more "
            f"than 80% of the {avail / 2**30:.1f} GiB of memory available"
        )
