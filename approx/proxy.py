"""Proxy geometry (Kniss et al. 2003, §4: "slices ... drawn as proxy polygons"), in numpy.

The polygons a pass draws: the box's slices (:func:`slice_polygons`), their clipping to a
convex polytope (:func:`polytope_slices`, :func:`occupied_hull`) or to the occupied bricks
(:func:`brick_slices`, watertight), the small 2D/3D helpers they share, and which bricks
empty-space skipping keeps (:func:`occupied_blocks`). The slicing plan
that chooses the planes is :mod:`approx.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.sampling import brick_extremum
from scenes.transfer import TABLE_CHANNELS

BLOCK = 8  # empty-space skipping brick, voxels per side
# The 12 edges of a box, as pairs of corner indices (corner i has bit 0 = x, 1 = y, 2 = z).
EDGES = [(a, b) for a in range(8) for b in range(8) if a < b and bin(a ^ b).count("1") == 1]


def box_corners(extent) -> np.ndarray:
    h = 0.5 * np.asarray(extent, dtype=np.float64)
    return np.array(
        [
            [
                (-1) ** (1 - (i & 1)) * h[0],
                (-1) ** (1 - ((i >> 1) & 1)) * h[1],
                (-1) ** (1 - ((i >> 2) & 1)) * h[2],
            ]
            for i in range(8)
        ]
    )


def orthonormal_basis(axis) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(axis, dtype=np.float64)
    helper = np.array([0.0, 1.0, 0.0]) if abs(a[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(helper, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def normalize(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def slice_polygons(extent, h, planes) -> list[np.ndarray]:
    """For every plane h·x = s in ``planes``: the vertices (n, 3), n ∈ {0, 3..6}, of its
    intersection with the box, in convex order."""
    return polytope_slices(box_corners(extent), EDGES, h, planes)


def polytope_slices(c: np.ndarray, edges, h, planes) -> list[np.ndarray]:
    """For every plane h·x = s in ``planes``: its intersection with the convex polytope of
    vertices ``c`` (n, 3) and ``edges`` (pairs of vertex indices), in convex order."""
    a, b = np.asarray(edges).T
    d = (c @ h)[None, :] - np.asarray(planes, dtype=np.float64)[:, None]  # (slices, 8)
    da, db = d[:, a], d[:, b]  # (slices, edges)
    crossing = (da < 0.0) != (db < 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crossing, da / (da - db), 0.0)
    points = c[a] + t[..., None] * (c[b] - c[a])  # (slices, edges, 3)
    count = crossing.sum(axis=1)
    centre = (points * crossing[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    e1, e2 = orthonormal_basis(h)
    rel = points - centre[:, None, :]
    angle = np.where(crossing, np.arctan2(rel @ e2, rel @ e1), np.inf)
    order = np.argsort(angle, axis=1)
    ordered = np.take_along_axis(points, order[..., None], axis=1)
    return [ordered[k, :n] if n >= 3 else np.zeros((0, 3)) for k, n in enumerate(count)]


@dataclass(frozen=True)
class Polytope:
    """A convex polytope: vertices (n, 3) and edges (m, 2)."""

    vertices: np.ndarray
    edges: np.ndarray


def occupied_hull(occupancy: np.ndarray, block: int, shape_zyx, extent) -> Polytope | None:
    """The convex hull, in world space, of the bricks that empty-space skipping keeps
    (``occupancy`` [bz, by, bx] > 0; bricks of ``block`` voxels of a ``shape_zyx`` grid):
    outside it σt = 0, so an observer pass needs no fragment there. None: nothing occupied."""
    from scipy.spatial import ConvexHull, QhullError

    bz, by, bx = np.nonzero(occupancy)
    if len(bz) == 0:
        return None
    # per (y, x) column of bricks only the first and last occupied brick can be on the hull
    key = by * occupancy.shape[2] + bx
    order = np.lexsort((bz, key))
    key_sorted = key[order]
    first = order[np.r_[True, key_sorted[1:] != key_sorted[:-1]]]
    last = order[np.r_[key_sorted[1:] != key_sorted[:-1], True]]
    keep = np.unique(np.concatenate([first, last]))
    lo = np.stack([bx[keep], by[keep], bz[keep]], axis=1) * block
    n = np.array(shape_zyx[::-1])
    corners = np.concatenate(
        [
            np.minimum(lo + block * np.array([i & 1, (i >> 1) & 1, (i >> 2) & 1]), n)
            for i in range(8)
        ]
    )
    world = (corners / n - 0.5) * np.asarray(extent, dtype=np.float64)
    try:
        hull = ConvexHull(world)
    except QhullError:  # flat or degenerate: the box itself
        return Polytope(box_corners(extent), np.array(EDGES))
    tri = hull.simplices
    pairs = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]])
    edges = np.unique(np.sort(pairs, axis=1), axis=0)
    used = np.unique(edges)
    remap = np.full(len(world), -1)
    remap[used] = np.arange(len(used))
    return Polytope(world[used], remap[edges])


def brick_slices(
    occupancy: np.ndarray, block: int, macro: int, shape_zyx, extent, h, planes, margin: float
) -> list[np.ndarray]:
    """Per plane h·x = s of ``planes``: triangles (n, 3) covering its intersection with every
    occupied macro-brick (``macro`` voxels per side, occupied where any ``block``³ brick of
    ``occupancy`` [bz, by, bx] is), world units. Watertight: a crossing point is computed from
    its lattice edge's two vertices in one order (the box-edge order of :data:`EDGES`, lower
    corner first), so neighbouring bricks share it bit for bit and GL's rasterisation rules
    cover every pixel of their shared edge once. The outer lattice planes lie ``margin`` outside
    the box (the shaders' exact in-box test decides there, as for the box's polygons)."""
    f = macro // block
    occ = occupancy > 0
    occ = np.pad(occ, [(0, (-n) % f) for n in occ.shape])
    mz, my, mx = (n // f for n in occ.shape)
    cells = occ.reshape(mz, f, my, f, mx, f).any(axis=(1, 3, 5))
    cz, cy, cx = np.nonzero(cells)
    empty = [np.zeros((0, 3))] * len(planes)
    if len(cz) == 0:
        return empty
    half = 0.5 * np.asarray(extent, dtype=np.float64)
    axes = []
    for n, m, hw in zip(shape_zyx[::-1], (mx, my, mz), half, strict=True):
        c = (np.minimum(np.arange(m + 1) * macro, n) / n - 0.5) * 2.0 * hw
        c[0], c[-1] = -hw - margin, hw + margin
        axes.append(c)
    bits = np.arange(8)
    ix = cx[:, None] + (bits & 1)  # (cells, 8) lattice indices of corners
    iy = cy[:, None] + ((bits >> 1) & 1)
    iz = cz[:, None] + ((bits >> 2) & 1)
    corners = np.stack([axes[0][ix], axes[1][iy], axes[2][iz]], axis=-1)  # (cells, 8, 3)
    d = (corners @ h)[None] - np.asarray(planes, dtype=np.float64)[:, None, None]  # (K, cells, 8)
    a, b = np.asarray(EDGES).T
    da, db = d[..., a], d[..., b]  # (K, cells, 12)
    crossing = (da < 0.0) != (db < 0.0)
    count = crossing.sum(axis=-1)
    k_idx, c_idx = np.nonzero(count >= 3)
    if len(k_idx) == 0:
        return empty
    da, db, crossing = da[k_idx, c_idx], db[k_idx, c_idx], crossing[k_idx, c_idx]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crossing, da / (da - db), 0.0)
    ca, cb = corners[c_idx][:, a], corners[c_idx][:, b]  # (P, 12, 3)
    points = ca + t[..., None] * (cb - ca)
    n = count[k_idx, c_idx]
    centre = (points * crossing[..., None]).sum(axis=1) / n[:, None]
    e1, e2 = orthonormal_basis(h)
    rel = points - centre[:, None]
    angle = np.where(crossing, np.arctan2(rel @ e2, rel @ e1), np.inf)
    ordered = np.take_along_axis(points, np.argsort(angle, axis=1)[..., None], axis=1)[:, :6]
    i = np.arange(1, 5)
    tris = np.stack(
        [np.broadcast_to(ordered[:, :1], (len(n), 4, 3)), ordered[:, i], ordered[:, i + 1]], axis=2
    )  # (P, 4, 3, 3)
    valid = i[None] + 1 < n[:, None]
    tri_k = np.broadcast_to(k_idx[:, None], valid.shape)[valid]
    tris = tris[valid]
    order = np.argsort(tri_k, kind="stable")
    tris, tri_k = tris[order], tri_k[order]
    bounds = np.searchsorted(tri_k, np.arange(len(planes) + 1))
    return [tris[bounds[k] : bounds[k + 1]].reshape(-1, 3) for k in range(len(planes))]


def expand_polygon(poly: np.ndarray, margin: float) -> np.ndarray:
    """Push a convex polygon's vertices ``margin`` further from its centroid.

    Proxy polygons are drawn slightly too large and the shaders' exact in-box test decides
    coverage, so no result depends on the rasteriser's sub-pixel precision at the box's edges.
    """
    if len(poly) < 3:
        return poly
    centre = poly.mean(axis=0)
    rel = poly - centre
    return centre + rel * (1.0 + margin / np.linalg.norm(rel, axis=-1, keepdims=True))


def fan_triangles(poly: np.ndarray) -> np.ndarray:
    """A convex polygon as a triangle list (n − 2 triangles, 3 vertices each)."""
    if len(poly) < 3:
        return np.zeros((0, 3))
    return np.concatenate([[poly[0], poly[i], poly[i + 1]] for i in range(1, len(poly) - 1)])


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain; counter-clockwise hull of (n, 2) points."""
    pts = sorted(map(tuple, np.asarray(points, dtype=np.float64)))
    if len(pts) <= 2:
        return np.array(pts)

    def half(seq):
        out: list = []
        for p in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                )
                <= 0
            ):
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def pack(triangle_lists) -> tuple[np.ndarray, tuple]:
    """One float32 vertex array for a list of triangle lists, and each one's (first, count)."""
    ranges, first = [], 0
    for tris in triangle_lists:
        ranges.append((first, len(tris)))
        first += len(tris)
    data = np.concatenate([t for t in triangle_lists if len(t)] or [np.zeros((3, 3))])
    return np.ascontiguousarray(data, dtype="f4"), tuple(ranges)


# --------------------------------------------------------------------------------------------
# Empty-space skipping: which bricks can hold σt > 0


def brick_ranges(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per BLOCK³ brick of ``values``: (min, max) over the brick's voxels and one more on each
    side (:func:`scenes.sampling.brick_extremum`), ``[z, y, x]``: every value a trilinear
    sample in the brick can give, interpolated (``post``) or classified first (``pre``)."""
    return brick_extremum(values, BLOCK, minimum=True), brick_extremum(values, BLOCK)


def occupied_blocks(lo: np.ndarray, hi: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Empty-space skipping: 255 for every brick whose value range [lo, hi] (with its one-voxel
    margin, :func:`brick_ranges`) can reach a non-zero extinction in ``table``; 0 bricks are
    skipped exactly (σt = 0 everywhere in them). ``[z, y, x]`` uint8."""
    size = len(table)
    extinction = table[:, TABLE_CHANNELS.index("extinction")]
    i = np.clip(np.floor(lo * (size - 1)).astype(int), 0, size - 1)
    j = np.clip(np.ceil(hi * (size - 1)).astype(int), 0, size - 1)
    nonzero = np.flatnonzero(extinction > 0)
    if len(nonzero) == 0:
        return np.zeros(lo.shape, np.uint8)
    # an interval holds a non-zero entry iff the first non-zero index at or after i is <= j
    next_nonzero = np.searchsorted(nonzero, i)
    hit = (next_nonzero < len(nonzero)) & (nonzero[np.minimum(next_nonzero, len(nonzero) - 1)] <= j)
    return np.ascontiguousarray(hit.astype(np.uint8) * 255)
