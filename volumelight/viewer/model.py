"""The viewer's headless model: the view (camera and light orbits, scene values, settings)
and the refiner that sizes interactive frames. No window or GL import: tests drive it."""

from __future__ import annotations

import math

import numpy as np

import scenes
from approx.geometry import normalize, orthonormal_basis

MODES = ("full", "direct", "indirect", "transmittance")
SETTLE_S = 0.3  # no input for this long: refine
PREVIEW_TARGET_S = 0.06  # aim of an interactive frame (≥ 10 fps with the event handling)
STATUS_H = 36  # status bar height, screen pixels
MIN_PREVIEW_SLICES = 8
MIN_WIDTH = 520  # room for the status bar
HELP = """\
drag              orbit the camera
wheel, right-drag zoom (distance)
shift/ctrl-drag   turn the light
1 2 3 4           full/direct/indirect/transmittance
d D               density scale / 1.25, x 1.25
g G               HG g - 0.1, + 0.1
i I               tau_i scale / 1.25, x 1.25
b B               blur radius - 0.05, + 0.05
[ ]               slices / 2, x 2
e E               exposure - 0.5, + 0.5 stops
0                 the scene's camera and light
R                 path-traced reference (toggle)
S                 save EXR + PNG (+ the screen)
h                 this help     q Esc  quit"""


class ViewerUnavailable(RuntimeError):
    """No display (or no windowing library): the viewer cannot open a window."""


MAX_WINDOW = 8192  # screen pixels per side of the window, at most


def window_scale(scale, resolution, key: str = "scale") -> int:
    """Screen pixels per image pixel: ``scale`` (None: up to 512 px, at most 4), checked
    before a window opens: an integer ≥ 1 whose window (``resolution`` × scale, plus the
    status bar) is at most :data:`MAX_WINDOW` pixels per side; else a
    :class:`scenes.SettingsError` naming ``key``."""
    w, h = resolution
    if scale is None:
        return max(1, min(4, 512 // max(w, h)))
    if isinstance(scale, bool) or not isinstance(scale, (int, np.integer)) or scale < 1:
        raise scenes.SettingsError(f"must be an integer of at least 1, got {scale!r}", key)
    width, height = max(w * scale, MIN_WIDTH), h * scale + STATUS_H
    if max(width, height) > MAX_WINDOW:
        most = max(1, min(MAX_WINDOW // w, (MAX_WINDOW - STATUS_H) // h))
        raise scenes.SettingsError(
            f"{scale} gives a {width}×{height} window for a {w}×{h} image, more than "
            f"{MAX_WINDOW} pixels per side (at most {most} here)",
            key,
        )
    return int(scale)


def _basis(up):
    """Orthonormal (u, a, b) with u = up (a right-handed frame: b = a × u)."""
    u = normalize(up)
    a, _ = orthonormal_basis(u)
    return u, a, np.cross(a, u)


def to_spherical(v, up):
    """(length, azimuth, elevation) of ``v`` about ``up``."""
    u, a, b = _basis(up)
    r = float(np.linalg.norm(v))
    w = np.asarray(v, float) / r
    return r, math.atan2(w @ b, w @ a), math.asin(max(-1.0, min(1.0, float(w @ u))))


def from_spherical(r, azimuth, elevation, up):
    u, a, b = _basis(up)
    c = math.cos(elevation)
    return r * (c * math.cos(azimuth) * a + c * math.sin(azimuth) * b + math.sin(elevation) * u)


class View:
    """The scene as the user has turned it: camera and light orbits, scene values, settings."""

    MAX_ELEVATION = math.radians(85.0)

    def __init__(self, scene, source=None, scene_overrides=None, settings=None):
        self.base = scenes.load(scene)
        self.source = source if source is not None else str(self.base.source)
        self.base_overrides = dict(scene_overrides or {})
        self.settings = {"mode": "full", **(settings or {})}
        self.reset()

    def reset(self):
        """Back to the scene's own camera and light (the values and settings stay)."""
        scene = self.base
        cam = scene.camera
        self.target = np.asarray(cam.target, float)
        self.up = np.asarray(cam.up, float)
        self.distance, self.azimuth, self.elevation = to_spherical(
            np.asarray(cam.origin, float) - self.target, self.up
        )
        self.height = getattr(cam, "height", None)
        self.camera_changed = False
        light = scene.light
        if light.type == "point":
            _, self.light_azimuth, self.light_elevation = to_spherical(
                np.asarray(light.position, float) - self.target, self.up
            )
            self.light_distance = float(np.linalg.norm(np.asarray(light.position) - self.target))
        elif light.type == "directional":
            _, self.light_azimuth, self.light_elevation = to_spherical(light.direction, self.up)
        self.light_changed = False
        extent = np.asarray(scene.volume.extent, float)
        self.min_distance = 0.5 * float(np.linalg.norm(extent)) * 1.05 + 1e-3

    # -- interaction --------------------------------------------------------------------------
    def orbit(self, d_azimuth, d_elevation):
        self.azimuth += d_azimuth
        self.elevation = max(
            -self.MAX_ELEVATION, min(self.MAX_ELEVATION, self.elevation + d_elevation)
        )
        self.camera_changed = True

    def zoom(self, factor):
        new = max(self.min_distance, self.distance * factor)
        if self.height is not None:
            self.height *= new / self.distance
        self.distance = new
        self.camera_changed = True

    def turn_light(self, d_azimuth, d_elevation):
        if self.base.light.type not in ("directional", "point"):
            return
        self.light_azimuth += d_azimuth
        self.light_elevation = max(
            -self.MAX_ELEVATION, min(self.MAX_ELEVATION, self.light_elevation + d_elevation)
        )
        self.light_changed = True

    # -- what it renders ------------------------------------------------------------------------
    def camera_overrides(self) -> dict:
        origin = self.target + from_spherical(self.distance, self.azimuth, self.elevation, self.up)
        out = {"camera.origin": [float(x) for x in origin]}
        if self.height is not None:
            out["camera.height"] = float(self.height)
        return out

    def light_overrides(self) -> dict:
        light = self.base.light
        if light.type == "directional":
            d = from_spherical(1.0, self.light_azimuth, self.light_elevation, self.up)
            return {"light.direction": [float(x) for x in d]}
        if light.type == "point":
            p = self.target + from_spherical(
                self.light_distance, self.light_azimuth, self.light_elevation, self.up
            )
            return {"light.position": [float(x) for x in p]}
        return {}

    def overrides(self) -> dict:
        """Scene overrides of this view on top of the loaded scene (values, camera, light)."""
        out = dict(self.base_overrides)
        if self.camera_changed:
            out.update(self.camera_overrides())
        if self.light_changed:
            out.update(self.light_overrides())
        return out

    def scene(self, resolution=None):
        overrides = self.overrides()
        if resolution is not None:
            overrides["camera.resolution"] = [int(resolution[0]), int(resolution[1])]
        return self.base.with_(overrides) if overrides else self.base

    def set_value(self, key, value):
        self.base_overrides[key] = value

    def value(self, key):
        scene = self.scene()
        node = scene.describe()
        for part in key.split("."):
            node = node[part]
        return node

    def meta(self, full_settings: dict) -> dict:
        """Enough to reproduce the frame: ``approx.render(scenes.load(source).with_(overrides),
        **settings)``."""
        scene = self.scene()
        return {
            "source": self.source,
            "scene_overrides": self.overrides(),
            "settings": full_settings,
            "camera": {k: scene.describe()["camera"][k] for k in scene.describe()["camera"]},
            "light": scene.describe()["light"],
            "reproduce": "approx.render(scenes.load(view['source'])"
            ".with_(view['scene_overrides']), "
            "**view['settings'])",
        }


def reproduce(view_meta: dict):
    """The scene and settings a saved frame's ``meta['view']`` describes."""
    scene = scenes.load(view_meta["source"])
    if view_meta["scene_overrides"]:
        scene = scene.with_(view_meta["scene_overrides"])
    return scene, dict(view_meta["settings"])


class Refiner:
    """Interactive frames at reduced size and slices, adapted to :data:`PREVIEW_TARGET_S`."""

    def __init__(self, target_s=PREVIEW_TARGET_S):
        self.target_s = target_s
        self.fraction = 1 / 8  # of the full slices while moving

    def preview(self, resolution, full):
        """(resolution, settings overrides) of an interactive frame."""
        w, h = resolution
        shrink = 2 if max(w, h) > 64 else 1
        slices = max(MIN_PREVIEW_SLICES, int(round(full["slices"] * self.fraction)))
        slices = min(slices, full["slices"])
        return (
            (max(8, w // shrink), max(8, h // shrink)),
            {
                "slices": slices,
                "light_resolution": "auto"
                if full["light_resolution"] == "auto"
                else min(full["light_resolution"], 128),
            },
        )

    def measured(self, frame_s):
        if frame_s > 1.25 * self.target_s:
            self.fraction = max(1 / 64, self.fraction / 1.5)
        elif frame_s < 0.6 * self.target_s:
            self.fraction = min(1 / 2, self.fraction * 1.25)
