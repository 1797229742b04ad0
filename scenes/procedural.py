"""Procedural volumes: the generators behind ``procedural:NAME`` and their registry.

Each generator is ``make(resolution, options, rng)`` with ``resolution`` the voxels along
(x, y, z), ``options`` its validated options (:func:`scenes.sources.check_options` fills in
the defaults) and ``rng`` a :class:`numpy.random.Generator` seeded by ``seed``; it returns a
float32 grid ``[z, y, x]`` (x fastest) of values at voxel centres, in the box's normalised
coordinates u ∈ (−1, 1)³ (docs/DESIGN.md, "Units and conventions"). A new generator is one
entry in :data:`PROCEDURAL` with its option schema.
"""

from __future__ import annotations

import numpy as np

from .errors import UINT32, Field, Loader
from .sampling import sample_trilinear, voxel_centres


def _coords(resolution):
    """Voxel centres in the box's normalised coordinates u ∈ (−1, 1)³: (x, y, z) arrays."""
    c = voxel_centres(resolution) * 2.0 - 1.0
    return c[..., 0], c[..., 1], c[..., 2]


def _constant(res, opt, rng):
    return np.full(res[::-1], opt["value"], dtype=np.float32)


def _sphere(res, opt, rng):
    x, y, z = _coords(res)
    return (np.sqrt(x * x + y * y + z * z) <= opt["radius"]).astype(np.float32) * opt["value"]


def _gaussian(res, opt, rng):
    x, y, z = _coords(res)
    cx, cy, cz = opt["center"]
    r2 = (x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2
    return np.exp(-0.5 * r2 / opt["sigma"] ** 2).astype(np.float32)


def _shell(res, opt, rng):
    x, y, z = _coords(res)
    r = np.sqrt(x * x + y * y + z * z)
    return ((r >= opt["inner"]) & (r <= opt["outer"])).astype(np.float32)


def _step(res, opt, rng):
    x, y, z = _coords(res)
    u = {"x": x, "y": y, "z": z}[opt["axis"]]
    return np.where(u >= opt["position"], opt["high"], opt["low"]).astype(np.float32)


def _value_noise(res, freq, rng):
    """Trilinearly interpolated random lattice of ``freq``³ cells, periodic, in [0, 1]."""
    lattice = rng.random((freq + 1,) * 3)
    lattice[-1, :, :] = lattice[0, :, :]
    lattice[:, -1, :] = lattice[:, 0, :]
    lattice[:, :, -1] = lattice[:, :, 0]
    p = voxel_centres(res)
    # Lattice points sit at i / freq; map so that sample_trilinear's texel centres line up.
    q = (p * freq + 0.5) / (freq + 1)
    return sample_trilinear(lattice, q)


#: Voxels per chunk of :func:`_worley`'s distance computation.
VOXEL_CHUNK = 1 << 16


def _worley(res, cells, rng):
    """1 − normalised distance to the nearest of ``cells``³ jittered feature points."""
    g = np.stack(np.meshgrid(*(np.arange(cells),) * 3, indexing="ij"), -1).reshape(-1, 3)
    pts = (g + rng.random(g.shape)) / cells
    p = voxel_centres(res).reshape(-1, 3)
    chunks = np.array_split(pts, max(1, len(pts) // 64))
    # voxels and feature points both in chunks: (voxels × points × 3) float64 stays ≤ ~100 MB
    # at any resolution (one chunk of every voxel took 24 GiB at 256³)
    best = np.concatenate(
        [
            np.min([np.linalg.norm(part[:, None] - c[None], axis=-1).min(1) for c in chunks], 0)
            for part in np.array_split(p, max(1, -(-len(p) // VOXEL_CHUNK)))
        ]
    )
    w = 1.0 - np.clip(best * cells, 0.0, 1.0)
    return w.reshape(res[::-1])


def _cloud(res, opt, rng):
    """fBm value noise blended with Worley cells, under a spherical envelope, thresholded."""
    f = opt["frequency"]
    fbm, amp, total = 0.0, 1.0, 0.0
    for octave in range(opt["octaves"]):
        fbm = fbm + amp * _value_noise(res, int(f * 2**octave), rng)
        total += amp
        amp *= 0.5
    fbm = fbm / total
    worley = _worley(res, max(2, int(f)), rng)
    noise = (1.0 - opt["worley"]) * fbm + opt["worley"] * worley
    x, y, z = _coords(res)
    envelope = np.clip(1.0 - np.sqrt(x * x + y * y + z * z) / opt["radius"], 0.0, 1.0)
    d = np.clip(noise * envelope**0.5 - opt["coverage"], 0.0, None)
    return d.astype(np.float32)


def _plume(res, opt, rng):
    """A rising smoke plume: fBm-modulated density in a column that widens and meanders with
    height (y up), thinning toward the top and cut off at the floor of the box."""
    x, y, z = _coords(res)
    t = 0.5 * (y + 1.0)  # height in [0, 1]
    phase = rng.uniform(0.0, 2.0 * np.pi, 2)
    cx = opt["drift"] * np.sin(2.0 * np.pi * 1.3 * t + phase[0]) * t
    cz = opt["drift"] * np.cos(2.0 * np.pi * 0.9 * t + phase[1]) * t
    width = opt["radius"] * (0.35 + 0.65 * t**0.7)
    column = np.exp(-0.5 * ((x - cx) ** 2 + (z - cz) ** 2) / width**2)
    fbm, amp, total = 0.0, 1.0, 0.0
    for octave in range(opt["octaves"]):
        fbm = fbm + amp * _value_noise(res, int(opt["frequency"] * 2**octave), rng)
        total += amp
        amp *= 0.5
    noise = (fbm / total - 0.5) / max(float(np.std(fbm / total)), 1e-6)  # zero mean, unit sd
    wisps = np.clip(column + 0.35 * noise - 0.25, 0.0, None) * column
    density = wisps * np.clip(1.15 - t, 0.0, 1.0) * np.clip(8.0 * t, 0.0, 1.0)
    return np.clip(density - opt["coverage"], 0.0, None).astype(np.float32)


def _layered(res, opt, rng):
    """CT-like layered solid: nested shells (or parallel slabs) with sharp boundaries.

    A radial coordinate (``kind = "shells"``: ellipsoidal radius with random semi-axes in
    [0.75, 1]·``radius``; ``"slabs"``: the distance along y from the centre plane) is displaced
    by value noise of relative amplitude ``noise`` and cut into ``layers`` bands of equal
    thickness; band k holds a constant value drawn in [0.15, 1] (the outermost ≥ 0.5, a
    "cortex"), and everything beyond the outermost band is 0: a piecewise-constant grid whose
    jumps are what a classified CT scan's tissue boundaries look like.
    """
    x, y, z = _coords(res)
    if opt["kind"] == "shells":
        axes = opt["radius"] * rng.uniform(0.75, 1.0, 3)
        d = np.sqrt((x / axes[0]) ** 2 + (y / axes[1]) ** 2 + (z / axes[2]) ** 2)
    else:
        d = np.abs(y) / opt["radius"]
    noise = _value_noise(res, int(opt["frequency"]), rng) - 0.5
    d = d * (1.0 + 2.0 * opt["noise"] * noise)
    n = opt["layers"]
    values = rng.uniform(0.15, 1.0, n)
    values[-1] = max(values[-1], 0.5)
    band = np.clip((d * n).astype(np.int64), 0, n)
    out = np.where(band < n, values[np.minimum(band, n - 1)], 0.0)
    return out.astype(np.float32)


def _rotation(rng) -> np.ndarray:
    """A uniformly random rotation (3 × 3), from the QR of a Gaussian matrix."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def _casting(res, opt, rng):
    """CT-like cast part: hollow, thin-walled solids with dense inserts, cut by bores.

    ``parts`` boxes (centres in [−0.35, 0.35]³, half-sizes in [0.2, 0.65], randomly rotated)
    are united; the union's wall — the solid within ``wall`` half-extents of its surface
    (the boxes' signed distance) — holds the casting's value, drawn in [0.4, 0.75], and the
    inside a filling in [0.05, 0.3] or, half the time, nothing; ``inserts`` spheres of radius
    in [0.04, 0.12] centred in the solid hold 1 (the dense inserts of a machined part), and
    ``bores`` cylinders of radius in [0.04, 0.15] along the axes clear everything they cross.
    A piecewise-constant grid of thin walls and small dense pieces with empty space around:
    what the engine and bonsai CT scans look like after classification, and what the other
    families lack.
    """
    x, y, z = _coords(res)
    p = np.stack([x, y, z], -1)
    sd = np.full(x.shape, np.inf)
    for _ in range(opt["parts"]):
        centre, half = rng.uniform(-0.35, 0.35, 3), rng.uniform(0.2, 0.65, 3)
        q = np.abs((p - centre) @ _rotation(rng)) - half
        box = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)
        sd = np.minimum(sd, box)
    filling = 0.0 if rng.random() < 0.5 else rng.uniform(0.05, 0.3)
    out = np.where(sd <= -opt["wall"], filling, np.where(sd <= 0.0, rng.uniform(0.4, 0.75), 0.0))
    inside = np.argwhere(sd <= 0.0)
    for _ in range(opt["inserts"] if len(inside) else 0):
        at = p[tuple(inside[rng.integers(len(inside))])]
        out[np.linalg.norm(p - at, axis=-1) <= rng.uniform(0.04, 0.12)] = 1.0
    for _ in range(opt["bores"]):
        axis = int(rng.integers(3))
        across = [a for a in range(3) if a != axis]
        offset = rng.uniform(-0.5, 0.5, 2)
        r = np.linalg.norm(p[..., across] - offset, axis=-1)
        out[r <= rng.uniform(0.04, 0.15)] = 0.0
    return out.astype(np.float32)


def _res(default=64):
    return {
        "resolution": Field("resolution", default, "voxels: an integer or [x, y, z]"),
        "seed": Field("int", 0, "seed of the generator", lo=0, hi=UINT32),
    }


def _num(default, lo=-1e6, hi=1e6, doc=""):
    return Field("number", default, doc, lo=lo, hi=hi)


PROCEDURAL = {
    "constant": Loader(_constant, {**_res(), "value": _num(1.0)}),
    "sphere": Loader(
        _sphere,
        {
            **_res(),
            "radius": _num(0.8, 0.0, 1e3, "in units of the half-extent"),
            "value": _num(1.0),
        },
    ),
    "gaussian": Loader(
        _gaussian,
        {
            **_res(),
            "sigma": _num(0.35, 1e-6, 1e3),
            "center": Field("vector", [0.0, 0.0, 0.0], lo=-1e3, hi=1e3),
        },
    ),
    "shell": Loader(_shell, {**_res(), "inner": _num(0.5, 0.0, 1e3), "outer": _num(0.8, 0.0, 1e3)}),
    "step": Loader(
        _step,
        {
            **_res(),
            "axis": Field("choice", "x", choices=("x", "y", "z")),
            "position": _num(0.0),
            "low": _num(0.0),
            "high": _num(1.0),
        },
    ),
    "cloud": Loader(
        _cloud,
        {
            **_res(),
            "octaves": Field("int", 4, "fBm octaves", lo=1, hi=8),
            "frequency": _num(3.0, 1.0, 16.0, "base lattice cells across the box"),
            "worley": _num(0.5, 0.0, 1.0),
            "coverage": _num(0.2, -1.0, 1.0),
            "radius": _num(0.95, 1e-3, 1e3),
        },
    ),
    "plume": Loader(
        _plume,
        {
            **_res(),
            "octaves": Field("int", 4, "fBm octaves", lo=1, hi=8),
            "frequency": _num(4.0, 1.0, 16.0, "base lattice cells across the box"),
            "radius": _num(0.3, 1e-3, 1e3, "column width at the top, half-extents"),
            "drift": _num(0.25, 0.0, 1.0, "meander of the column's axis"),
            "coverage": _num(0.02, -1.0, 1.0, "density cut below which air is clear"),
        },
    ),
    "casting": Loader(
        _casting,
        {
            **_res(),
            "parts": Field("int", 3, "boxes united into the part", lo=1, hi=8),
            "wall": _num(0.08, 1e-3, 1.0, "wall thickness, half-extents"),
            "inserts": Field("int", 3, "dense spheres inside the solid", lo=0, hi=16),
            "bores": Field("int", 2, "cylinders cut along the axes", lo=0, hi=8),
        },
    ),
    "layered": Loader(
        _layered,
        {
            **_res(),
            "kind": Field("choice", "shells", choices=("shells", "slabs")),
            "layers": Field("int", 3, "bands of constant value", lo=1, hi=8),
            "radius": _num(0.85, 1e-3, 1e3, "outer boundary, half-extents"),
            "noise": _num(0.08, 0.0, 0.5, "relative displacement of the boundaries"),
            "frequency": _num(4.0, 1.0, 16.0, "noise lattice cells across the box"),
        },
    ),
}
