"""The camera's side of half-angle slicing, in numpy: no GL here.

The camera's projection (:func:`camera_matrices`) and its pixel → slice-plane maps
(:func:`plane_maps`), the eye buffer's footprint of the volume, the view and light directions at the
volume's centre, and :class:`UnsupportedGeometry`. :mod:`approx.geometry` builds the frame
plan from them (and re-exports them).
"""

from __future__ import annotations

import math

import numpy as np

from .proxy import box_corners, normalize

ORIGIN = np.zeros(3)  # the box's centre


class UnsupportedGeometry(ValueError):
    """A camera/light configuration that half-angle slicing cannot render correctly:
    ``"<file>: <key>: <problem>"`` once :func:`approx.support.check` knows the file (the
    scene's source, ``<dict>`` for a dict), ``key`` the scene key to change."""

    def __init__(self, problem: str, key: str = "", source: str | None = None):
        self.problem, self.key, self.source = problem, key, source
        super().__init__(f"{source or '<dict>'}: {key}: {problem}" if key else problem)


# --------------------------------------------------------------------------------------------
# Camera


def camera_matrices(camera, extent) -> tuple[np.ndarray, np.ndarray | None]:
    """(view_proj 4×4, eye position or None) mapping world → clip for the eye pass."""
    r, u, f = camera.basis()
    eye = np.asarray(camera.origin, dtype=np.float64)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = r, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    corners = box_corners(extent)
    depth = (corners - eye) @ f
    width, height = camera.resolution
    aspect = width / height
    far = max(float(depth.max()) * 1.5, 1e-3)
    proj = np.zeros((4, 4))
    if camera.type == "perspective":
        near = max(float(depth.min()) * 0.5, far * 1e-4)
        t = 1.0 / math.tan(math.radians(camera.fov) / 2.0)
        proj[0, 0], proj[1, 1] = t / aspect, t
        proj[2, 2], proj[2, 3] = -(far + near) / (far - near), -2.0 * far * near / (far - near)
        proj[3, 2] = -1.0
        return proj @ view, eye
    near = min(float(depth.min()) - 1.0, -far)
    half_h = 0.5 * camera.height
    proj[0, 0], proj[1, 1] = 1.0 / (half_h * aspect), 1.0 / half_h
    proj[2, 2], proj[2, 3] = -2.0 / (far - near), -(far + near) / (far - near)
    proj[3, 3] = 1.0
    return proj @ view, None


def plane_maps(camera, h, planes) -> tuple[np.ndarray, np.ndarray]:
    """For every plane h·x = s in ``planes``: (M 3×3, w 3) such that the eye ray through NDC
    point (x, y) of the image meets the plane at M (1, x, y) / (w · (1, x, y)) (world units) —
    the pixel → plane map, projective for a perspective camera, affine for an orthographic
    one. Shapes (planes, 3, 3) and (planes, 3)."""
    r, u, f = camera.basis()
    eye = np.asarray(camera.origin, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    s = np.asarray(planes, dtype=np.float64)
    width, height = camera.resolution
    aspect = width / height
    if camera.type == "perspective":
        # x = eye + D n (s − h·eye) / (h·D n), D n the ray direction (n = (1, x, y))
        t = math.tan(math.radians(camera.fov) / 2.0)
        d = np.stack([f, t * aspect * r, t * u], 1)
        hd = h @ d
        m = eye[None, :, None] * hd[None, None, :] + (s - h @ eye)[:, None, None] * d[None]
        return m, np.broadcast_to(hd, (len(s), 3)).copy()
    # x = O n + f (s − h·O n) / (h·f), O n the ray origin
    half_h = 0.5 * camera.height
    o = np.stack([eye, half_h * aspect * r, half_h * u], 1)
    m = (o - np.outer(f, h @ o) / (h @ f))[None] + (s / (h @ f))[:, None, None] * np.outer(
        f, [1, 0, 0]
    )[None]
    return m, np.broadcast_to(np.array([1.0, 0.0, 0.0]), (len(s), 3)).copy()


def eye_footprint(camera, extent, supersample: int = 1) -> float:
    """The larger side, in eye-buffer pixels (``supersample`` per image pixel), of the
    rectangle that the box's projection covers within the image."""
    view_proj, _ = camera_matrices(camera, extent)
    clip = np.c_[box_corners(extent), np.ones(8)] @ view_proj.T
    size = np.asarray(camera.resolution, dtype=np.float64) * supersample
    if (clip[:, 3] <= 1e-9).any():  # a corner behind the eye: the whole image
        return float(size.max())
    ndc = np.clip(clip[:, :2] / clip[:, 3:4], -1.0, 1.0)
    return float(((ndc.max(axis=0) - ndc.min(axis=0)) / 2.0 * size).max())


def view_direction(camera, center=ORIGIN) -> np.ndarray:
    """The view direction at the volume's centre (toward it from the eye)."""
    if camera.type == "orthographic":
        return camera.forward
    return normalize(center - np.asarray(camera.origin, dtype=np.float64))


POINT_LIGHT_INSIDE = (
    "the point light is inside or too close to the volume: half-angle slicing "
    "cannot sweep every light ray front to back (render this scene with the "
    "reference only)"
)


def light_direction(light, center=ORIGIN) -> np.ndarray:
    """The light's direction of propagation at the volume's centre."""
    if light.type == "directional":
        return normalize(light.direction)
    rel = center - np.asarray(light.position, dtype=np.float64)
    if np.linalg.norm(rel) < 1e-9:
        raise UnsupportedGeometry(POINT_LIGHT_INSIDE, "light.position")
    return normalize(rel)
