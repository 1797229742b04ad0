"""Half-angle slicing geometry (Kniss et al. 2003, §4), in numpy: no GL here.

:func:`plan_frame` builds a frame's whole :class:`FramePlan` — the slicing, the camera and
light-buffer projections, the proxy polygons of every eye and light pass, the blur taps —
as pure data; the renderer only binds it and runs the passes.

Conventions: ``v`` is the view direction of propagation (from the eye into the volume), ``l``
(``ld`` in code) the light's. Front-lit (v·l ≥ 0): slice axis h = normalize(v + l), slices
swept along +h are front to back for both the eye ("under") and the light. Back-lit:
h = normalize(l − v), the sweep is front to back for the light and back to front for the eye
("over"). Slice k lies on the plane h·x = s_k = s_min + (k + ½) d over the box's extent along h.
The proxy polygons themselves are :mod:`approx.proxy`, the camera's projection and the view
and light directions :mod:`approx.projection` (both re-exported here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenes.settings import MAX_TAPS

from .auto import light_resolution_for, slices_for, voxels_along
from .projection import (
    POINT_LIGHT_INSIDE,
    UnsupportedGeometry,
    camera_matrices,
    eye_footprint,
    light_direction,
    plane_maps,
    view_direction,
)
from .proxy import (
    EDGES,
    Polytope,
    box_corners,
    brick_slices,
    convex_hull_2d,
    expand_polygon,
    fan_triangles,
    normalize,
    occupied_hull,
    orthonormal_basis,
    pack,
    polytope_slices,
    slice_polygons,
)

#: tight_geometry = "bricks": voxels per side of the bricks whose slice pieces are drawn
#: (32: the bonsai's frame 21 % faster than the box's polygons; 16 cuts as many fragments but
#: its geometry takes 0.3 s per 256-slice frame)
MACRO_BRICK = 32

GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


__all__ = [  # the slicing plan, and the proxy geometry (approx.proxy) it draws with
    "EDGES",
    "GOLDEN_ANGLE",
    "MACRO_BRICK",
    "MAX_TAPS",
    "FramePlan",
    "LightProjection",
    "Polytope",
    "Slicing",
    "UnsupportedGeometry",
    "blur_taps_at",
    "box_corners",
    "brick_slices",
    "camera_matrices",
    "check_eye_order",
    "choose_slicing",
    "convex_hull_2d",
    "expand_polygon",
    "eye_footprint",
    "eye_triangles",
    "fan_triangles",
    "light_direction",
    "light_footprint",
    "light_projection",
    "light_resolution_for",
    "light_slab_triangles",
    "normalize",
    "occupied_hull",
    "orthonormal_basis",
    "pack",
    "plan_frame",
    "plane_maps",
    "polytope_slices",
    "slice_polygons",
    "slices_for",
    "slicing_for",
    "view_direction",
    "voxels_along",
]


# --------------------------------------------------------------------------------------------
# Slices


@dataclass
class Slicing:
    h: np.ndarray  # slice axis (unit)
    back_lit: bool  # True: eye composites back to front ("over")
    s_min: float
    spacing: float  # d, distance between slice planes along h
    count: int

    def plane(self, k: int) -> float:
        return self.s_min + (k + 0.5) * self.spacing

    def planes(self) -> list[float]:
        return [self.plane(k) for k in range(self.count)]


def choose_slicing(
    v, ld, extent, slices: int, half_angle: str = "auto", lit: bool = True
) -> Slicing:
    """Slice axis and spacing. ``half_angle``: 'auto', or force 'front' / 'back'."""
    v, ld = normalize(v), normalize(ld)
    if not lit:
        h, back = v, False
    else:
        back = {"auto": float(v @ ld) < 0.0, "front": False, "back": True}[half_angle]
        hv = ld - v if back else ld + v
        if np.linalg.norm(hv) < 1e-6:
            raise UnsupportedGeometry(
                "view and light directions are exactly opposed to the "
                f"forced '{half_angle}' half-angle path",
                "approx.half_angle",
            )
        h = normalize(hv)
    s = box_corners(extent) @ h
    return Slicing(h, back, float(s.min()), float(s.max() - s.min()) / slices, slices)


def light_footprint(light, extent, h) -> float:
    """The side of the box as the light sees it, world units: its larger extent across the
    light's axis (a point light: on the plane through the box's nearest point, normal to the
    axis). ``h`` is unused by a directional light; a point light on the box refuses as
    :func:`light_projection` does."""
    corners = box_corners(extent)
    axis = normalize(light.direction) if light.type == "directional" else light_direction(light)
    e1, e2 = orthonormal_basis(axis)
    if light.type != "point":
        a, b = corners @ e1, corners @ e2
        return float(max(np.ptp(a), np.ptp(b)))
    rel = corners - np.asarray(light.position, dtype=np.float64)
    w = rel @ axis
    if (w <= 1e-6).any():
        raise UnsupportedGeometry(POINT_LIGHT_INSIDE, "light.position")
    a, b = (rel @ e1) / w, (rel @ e2) / w
    return float(max(np.ptp(a), np.ptp(b)) * w.min())


def check_eye_order(camera, extent, slicing: Slicing) -> None:
    """Every eye ray must cross the slices in one order (front to back, or back to front)."""
    sign = -1.0 if slicing.back_lit else 1.0
    if camera.type == "orthographic":
        cos = np.array([camera.forward @ slicing.h])
    else:
        rel = box_corners(extent) - np.asarray(camera.origin, dtype=np.float64)
        cos = (rel / np.linalg.norm(rel, axis=1, keepdims=True)) @ slicing.h
    if (sign * cos <= 1e-6).any():
        raise UnsupportedGeometry(
            "the camera is inside the volume or sees it at too wide an angle to the slice axis "
            f"(min cos = {float((sign * cos).min()):.3f}): half-angle slicing cannot order every "
            "eye ray",
            "camera.origin",
        )


# --------------------------------------------------------------------------------------------
# The light buffer's projection


@dataclass
class LightProjection:
    """World → light-buffer clip coordinates; NDC [−1, 1]² covers the box as seen from the light.

    Directional: NDC = ((x·e1, x·e2) − centre) / half. Point light at P: the same in the
    tangent plane at unit depth along ``axis`` (clip.w = (x − P)·axis).
    """

    matrix: np.ndarray  # 4×4 world → clip
    axis: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    centre: tuple[float, float]
    half: float  # world length of one NDC unit at clip.w = 1
    point: np.ndarray | None  # light position for a point light

    def to_ndc(self, world: np.ndarray) -> np.ndarray:
        """Light-buffer NDC (n, 2) of world points (n, 3)."""
        clip = np.c_[world, np.ones(len(world))] @ self.matrix.T
        return clip[:, :2] / clip[:, 3:4]

    def lift_to_plane(self, ndc: np.ndarray, h, s: float) -> np.ndarray:
        """World points on the plane h·x = s that project to NDC points ``ndc`` (n, 2)."""
        u = ndc[:, :1] * self.half + self.centre[0]
        w = ndc[:, 1:2] * self.half + self.centre[1]
        if self.point is None:
            q = u * self.e1 + w * self.e2
            t = (s - q @ h) / (self.axis @ h)
            return q + t[:, None] * self.axis
        dirs = self.axis + u * self.e1 + w * self.e2
        t = (s - self.point @ h) / (dirs @ h)
        return self.point + t[:, None] * dirs


def light_projection(
    light, extent, slicing: Slicing, margin_world: float, resolution: int
) -> LightProjection:
    """Fit the light buffer to the box, with ``margin_world`` (blur reach) and a few texels
    spare."""
    corners = box_corners(extent)
    if light.type == "directional":
        axis, point = normalize(light.direction), None
        e1, e2 = orthonormal_basis(axis)
        a, b = corners @ e1, corners @ e2
    else:
        point = np.asarray(light.position, dtype=np.float64)
        axis = light_direction(light)
        e1, e2 = orthonormal_basis(axis)
        rel = corners - point
        w = rel @ axis
        if (rel @ slicing.h <= 1e-6 * np.linalg.norm(rel, axis=1)).any() or (w <= 1e-6).any():
            raise UnsupportedGeometry(POINT_LIGHT_INSIDE, "light.position")
        a, b = (rel @ e1) / w, (rel @ e2) / w
        margin_world = margin_world / float(w.min())
    ca, cb = 0.5 * (a.max() + a.min()), 0.5 * (b.max() + b.min())
    half = 0.5 * max(a.max() - a.min(), b.max() - b.min()) * (1.0 + 8.0 / resolution) + margin_world
    m = np.zeros((4, 4))
    if point is None:
        m[0] = [*(e1 / half), -ca / half]
        m[1] = [*(e2 / half), -cb / half]
        m[3, 3] = 1.0
    else:
        for row, e, c in ((0, e1, ca), (1, e2, cb)):
            m[row, :3] = (e - c * axis) / half
            m[row, 3] = -m[row, :3] @ point
        m[3] = [*axis, -axis @ point]
    return LightProjection(m, axis, e1, e2, (float(ca), float(cb)), float(half), point)


def blur_taps_at(count: int, radius_world: float, k: int, half: float) -> np.ndarray:
    """Light-buffer uv offsets (count, 2) at clip.w = 1 of a Vogel disk of ``radius_world``,
    rotated by the golden angle per slice ``k`` (the paper's 'perturbed' taps)."""
    i = np.arange(count)
    r = radius_world * np.sqrt((i + 0.5) / count)
    phi = i * GOLDEN_ANGLE + k * GOLDEN_ANGLE * 0.5
    ndc = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1) / half
    return 0.5 * ndc


# --------------------------------------------------------------------------------------------
# The frame plan


@dataclass(frozen=True)
class FramePlan:
    """Everything a frame draws, as data. Vertex arrays are float32 world positions of
    triangle lists; ``*_ranges[k]`` = (first vertex, vertex count) of slice k's pass."""

    slicing: Slicing
    view_proj: np.ndarray  # 4×4 world → eye clip
    eye: np.ndarray | None  # perspective eye position
    light: LightProjection | None  # None for unlit modes
    plane_maps: tuple  # (slices, 3, 3), (slices, 3): pixel → slice plane (plane_maps)
    eye_vertices: np.ndarray
    eye_ranges: tuple
    light_vertices: np.ndarray | None
    light_ranges: tuple
    taps: np.ndarray  # (slices, MAX_TAPS, 2) light-buffer uv offsets
    ring: int  # light buffers in the ring (chunk + 1)

    def chunks(self):
        """Slice ranges whose light passes run before their observer passes."""
        step = self.ring - 1
        return [
            range(first, min(first + step, self.slicing.count))
            for first in range(0, self.slicing.count, step)
        ]


def slicing_for(
    camera,
    light,
    extent,
    *,
    slices: int,
    lit: bool,
    half_angle: str = "auto",
    blur_radius: float = 0.25,
    light_resolution: int = 256,
) -> tuple[Slicing, LightProjection | None]:
    """A frame's slicing and light-buffer projection — and with them every refusal of
    :func:`plan_frame` (:class:`UnsupportedGeometry`): a view exactly opposed to a forced
    half-angle path, eye rays the slices cannot order, a point light inside the box.

    Parameters
    ----------
    camera, light : scenes.Camera, scenes.Light
        The scene's camera and light (an environment light: the view direction stands in).
    extent : sequence of 3 floats
        The box's size, world units.
    slices : int
        Slice count across the box along the slice axis.
    lit : bool
        False for the modes without a light buffer (slices along the view direction).
    half_angle : {"auto", "front", "back"}
        Kniss et al. 2003, §4: h = normalize(v + l) ("under") or normalize(l − v) ("over").
    blur_radius : float
        World-space spread of the indirect blur over the box's depth (the light buffer's margin).
    light_resolution : int
        Light-buffer texels per side.

    Returns
    -------
    (Slicing, LightProjection or None)
        The slice planes (spacing in world units) and, when ``lit``, world → light-buffer clip.
    """
    v = view_direction(camera)
    ld = light_direction(light) if light.type != "environment" else v
    slicing = choose_slicing(v, ld, extent, slices, half_angle, lit)
    check_eye_order(camera, extent, slicing)
    blur_per_slice = blur_radius / math.sqrt(slices)
    proj = (
        light_projection(light, extent, slicing, blur_per_slice, light_resolution) if lit else None
    )
    return slicing, proj


def plan_frame(
    camera,
    light,
    extent,
    *,
    slices: int,
    lit: bool,
    half_angle: str = "auto",
    blur_radius: float = 0.25,
    blur_taps: int = 4,
    light_resolution: int = 256,
    ring: int = 17,
    occupied=None,
    tight: str = "off",
) -> FramePlan:
    """The plan of one frame: slicing, eye and light proxy geometry, blur taps — pure data.

    Parameters
    ----------
    camera, light, extent, slices, lit, half_angle, blur_radius, light_resolution
        As :func:`slicing_for` (extent and blur radius in world units, the light buffer's
        side in texels).
    blur_taps : int
        Perturbed taps per slice (≤ ``MAX_TAPS``), a Vogel disk of radius
        blur_radius/√slices rotated by the golden angle per slice.
    ring : int
        Light buffers in the ring (chunk + 1).
    occupied, tight
        Tight observer geometry, below.

    Returns
    -------
    FramePlan
        Vertex arrays (float32, world units) and their per-slice ranges, the matrices, the
        pixel → plane maps and the taps (light-buffer uv at clip.w = 1).

    Raises
    ------
    UnsupportedGeometry
        What :func:`slicing_for` refuses.

    References
    ----------
    Kniss et al. 2003, §4 (half-angle slicing: h = normalize(v ± l), slices drawn as proxy
    polygons from the eye and from the light) and §5 (the indirect blur's perturbed taps).

    Notes
    -----
    ``tight``: the observer passes draw each slice clipped to ``occupied`` instead of the whole
    box — "hull": a :class:`Polytope` (the hull of the non-empty bricks; None = nothing to
    draw); "bricks": (occupancy, block, shape_zyx), drawn by :func:`brick_slices`. Exact: where
    they draw nothing σt = 0, and the observer pass's samples do not depend on the polygon.
    The light passes always cover the box: the blur spreads indirect light through empty
    space too."""
    slicing, proj = slicing_for(
        camera,
        light,
        extent,
        slices=slices,
        lit=lit,
        half_angle=half_angle,
        blur_radius=blur_radius,
        light_resolution=light_resolution,
    )
    view_proj, eye = camera_matrices(camera, extent)
    blur_per_slice = blur_radius / math.sqrt(slices)
    planes = slicing.planes()
    polygons = slice_polygons(extent, slicing.h, planes)
    eye_vertices, eye_ranges = pack(eye_triangles(extent, slicing, polygons, occupied, tight))
    light_vertices, light_ranges, taps = None, (), np.zeros((slices, MAX_TAPS, 2), dtype="f4")
    if proj is not None:  # lit
        tris = light_slab_triangles(extent, slicing, polygons, proj, ring, light_resolution)
        light_vertices, light_ranges = pack(tris)
        for k in range(slices):
            taps[k, :blur_taps] = blur_taps_at(blur_taps, blur_per_slice, k, proj.half)
    maps = plane_maps(camera, slicing.h, planes)
    return FramePlan(
        slicing,
        view_proj,
        eye,
        proj,
        maps,
        eye_vertices,
        eye_ranges,
        light_vertices,
        light_ranges,
        taps,
        ring,
    )


def eye_triangles(extent, slicing: Slicing, polygons, occupied, tight: str) -> list[np.ndarray]:
    """Per slice, the triangles (n, 3) its observer pass draws: the box's ``polygons`` pushed
    out by a margin (the shaders' exact in-box test decides), or with ``tight`` the pieces
    inside ``occupied`` (see :func:`plan_frame`)."""
    planes = slicing.planes()
    margin = 1e-3 * float(np.linalg.norm(extent))
    if tight == "bricks":
        occupancy, block, shape = occupied
        return brick_slices(occupancy, block, MACRO_BRICK, shape, extent, slicing.h, planes, margin)
    eye_polygons = polygons
    if tight == "hull":
        eye_polygons = (
            [np.zeros((0, 3))] * slicing.count
            if occupied is None
            else polytope_slices(occupied.vertices, occupied.edges, slicing.h, planes)
        )
    return [fan_triangles(expand_polygon(p, margin)) for p in eye_polygons]


def light_slab_triangles(
    extent, slicing: Slicing, polygons, proj: LightProjection, ring: int, light_resolution: int
) -> list[np.ndarray]:
    """Light pass k writes the ring slot last written ``ring`` slices ago, so it must cover
    every texel whose light ray was inside the box at slices k − ring + 1 .. k: the hull of
    those polygons as seen from the light (a slab of the box), lifted onto plane k."""
    corners = box_corners(extent)
    along = corners @ slicing.h
    planes = slicing.planes()
    out = []
    for k in range(slicing.count):
        k0 = max(0, k - ring + 1)
        between = corners[(along > planes[k0]) & (along < planes[k])]
        slab = np.concatenate([polygons[k0], polygons[k], between])
        if len(slab) < 3:
            out.append(np.zeros((0, 3)))
            continue
        hull = expand_polygon(convex_hull_2d(proj.to_ndc(slab)), 4.0 / light_resolution)
        out.append(fan_triangles(proj.lift_to_plane(hull, slicing.h, planes[k])))
    return out
