"""Training volume families: procedural scenes drawn at random, from disjoint seed ranges.

A learned field is trained on procedural volumes only (docs/DESIGN.md, "Probes and learned
fields"); each draw is one seed → one scene dict (:func:`draw`): the volume generator and its
options, the density scale, the transfer function (classification), the albedo, the phase and
the light all come from ``numpy.random.default_rng(seed)``, so a seed names a scene for good.

Seed ranges (:data:`TRAIN_SEEDS`, :data:`HELD_OUT_SEEDS`) are disjoint, and both are far from
the small seeds the scene library uses (``cloud-procedural`` has seed 7): training draws
seeds 10 000–19 999, evaluation's held-out draws 20 000–29 999. The manifest of a trained
network lists every training volume's hash (:func:`volume_hash`); ``learn.evaluate`` checks
that no evaluated scene's hash is among them.

Families (:data:`FAMILIES`): ``cloud`` (fBm + Worley), ``plume`` (rising smoke), ``shell``
(hollow spheres), ``blob`` (spheres, Gaussians, steps: homogeneous pieces with hard or soft
edges), ``layered`` (CT-like nested shells or slabs, ``procedural:layered``) and ``casting``
(CT-like thin-walled hollow parts with dense inserts and bores, ``procedural:casting``).

References
----------
Kallweit et al., "Deep Scattering", ACM TOG 36(6), 2017 (training on procedural clouds).
"""

from __future__ import annotations

import hashlib

import numpy as np

import scenes
from scenes.transfer import classify_values

#: Training seeds [start, stop) and the held-out seeds evaluation draws from.
TRAIN_SEEDS = (10_000, 20_000)
HELD_OUT_SEEDS = (20_000, 30_000)
#: The box's side (world units) and the range of the optical depth across it, σt_max × side.
SIDE = 2.0
OPTICAL_DEPTH = (0.1, 50.0)
#: Single-scattering albedo and HG mean cosine ranges.
ALBEDO = (0.3, 0.999)
G_RANGE = (-0.3, 0.95)
#: Fraction of draws lit by a point light (the others: directional).
POINT_LIGHTS = 0.25


def _unit(rng) -> list[float]:
    v = rng.standard_normal(3)
    return (v / np.linalg.norm(v)).tolist()


def _blob(rng) -> dict:
    """A sphere, a Gaussian or a step: homogeneous pieces, hard or soft edges."""
    kind = ("sphere", "gaussian", "step")[int(rng.integers(0, 3))]
    if kind == "sphere":
        return {"source": "procedural:sphere", "radius": float(rng.uniform(0.3, 0.95))}
    if kind == "gaussian":
        centre = rng.uniform(-0.3, 0.3, 3).tolist()
        return {
            "source": "procedural:gaussian",
            "sigma": float(rng.uniform(0.15, 0.5)),
            "center": centre,
        }
    axis = ("x", "y", "z")[int(rng.integers(0, 3))]
    low = float(rng.uniform(0.0, 0.3))
    return {
        "source": "procedural:step",
        "axis": axis,
        "position": float(rng.uniform(-0.6, 0.6)),
        "low": low,
        "high": 1.0,
    }


def _cloud(rng) -> dict:
    return {
        "source": "procedural:cloud",
        "octaves": int(rng.integers(2, 5)),
        "frequency": float(rng.uniform(2.0, 5.0)),
        "worley": float(rng.uniform(0.2, 0.7)),
        "coverage": float(rng.uniform(0.05, 0.3)),
        "radius": float(rng.uniform(0.8, 1.0)),
    }


def _plume(rng) -> dict:
    return {
        "source": "procedural:plume",
        "frequency": float(rng.uniform(3.0, 6.0)),
        "radius": float(rng.uniform(0.2, 0.45)),
        "drift": float(rng.uniform(0.0, 0.4)),
    }


def _shell(rng) -> dict:
    inner = float(rng.uniform(0.2, 0.7))
    return {
        "source": "procedural:shell",
        "inner": inner,
        "outer": inner + float(rng.uniform(0.1, 0.3)),
    }


def _layered(rng) -> dict:
    return {
        "source": "procedural:layered",
        "kind": "shells" if rng.random() < 0.7 else "slabs",
        "layers": int(rng.integers(2, 6)),
        "radius": float(rng.uniform(0.6, 0.95)),
        "noise": float(rng.uniform(0.0, 0.2)),
        "frequency": float(rng.uniform(2.0, 6.0)),
    }


def _casting(rng) -> dict:
    return {
        "source": "procedural:casting",
        "parts": int(rng.integers(1, 5)),
        "wall": float(rng.uniform(0.03, 0.15)),
        "inserts": int(rng.integers(0, 6)),
        "bores": int(rng.integers(0, 4)),
    }


#: family → its draw of the procedural source's options; a new family goes last (each draw's
#: generator is seeded with its family's index here).
SOURCES = {
    "cloud": _cloud,
    "plume": _plume,
    "shell": _shell,
    "blob": _blob,
    "layered": _layered,
    "casting": _casting,
}
#: The families, in the order a run cycles through them (each draw's generator is seeded with
#: its family's index here: the order is part of every recorded draw).
FAMILIES = tuple(SOURCES)


def _volume(family: str, rng, resolution: int) -> dict:
    seed = int(rng.integers(0, 2**31))
    if family not in SOURCES:
        raise ValueError(f"unknown family {family!r} (known: {', '.join(FAMILIES)})")
    return {"resolution": resolution, "seed": seed, "extent": [SIDE] * 3, **SOURCES[family](rng)}


def _transfer(rng) -> dict:
    """2–4 points: a ramp with a random threshold (classification), per-point RGB albedo."""
    count = int(rng.integers(2, 5))
    values = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, count - 2)]))
    extinction = np.sort(rng.uniform(0.0, 1.0, count))
    extinction[-1] = 1.0
    extinction[0] = 0.0 if rng.random() < 0.6 else extinction[0] * 0.2
    lo, hi = ALBEDO
    points = []
    for v, e in zip(values, extinction):
        # albedo near 1 matters most (multiple scattering): log-uniform in 1 − ϖ
        a = 1.0 - np.exp(rng.uniform(np.log(1.0 - hi), np.log(1.0 - lo), 3))
        points.append({"value": float(v), "extinction": float(e), "albedo": a.tolist()})
    return {"points": points}


def _light(rng) -> dict:
    if rng.random() < POINT_LIGHTS:
        position = (np.asarray(_unit(rng)) * rng.uniform(2.2, 4.0)).tolist()
        return {"type": "point", "position": position, "intensity": [1.0, 1.0, 1.0]}
    return {"type": "directional", "direction": _unit(rng), "irradiance": [1.0, 1.0, 1.0]}


def draw(family: str, seed: int, resolution: int = 32) -> dict:
    """The scene dict of one draw (``scenes.load`` takes it).

    Parameters
    ----------
    family : str
        One of :data:`FAMILIES`.
    seed : int
        The draw's seed (training: :data:`TRAIN_SEEDS`; held out: :data:`HELD_OUT_SEEDS`).
    resolution : int
        Voxels per side of the (cubic, :data:`SIDE`-wide) box.

    Returns
    -------
    dict
        A scene: optical depth across the box log-uniform in :data:`OPTICAL_DEPTH` (the
        density scale is set from the classified grid's maximum), albedo in :data:`ALBEDO`,
        HG g uniform in :data:`G_RANGE`, a directional light (or, with probability
        :data:`POINT_LIGHTS`, a point light outside the box) of unit power, a 64² camera.
    """
    rng = np.random.default_rng([seed, FAMILIES.index(family)])
    spec = {
        "name": f"{family}-{seed}",
        "volume": _volume(family, rng, resolution),
        "transfer": _transfer(rng),
        "medium": {
            "density_scale": 1.0,
            "phase": {"type": "hg", "g": float(rng.uniform(*G_RANGE))},
        },
        "light": _light(rng),
        "camera": _camera(rng),
    }
    tau = float(np.exp(rng.uniform(*np.log(OPTICAL_DEPTH))))
    sigma_max = float(sigma_t(scenes.load(spec)).max())
    spec["medium"]["density_scale"] = tau / SIDE / max(sigma_max, 1e-6)
    return spec


def _camera(rng) -> dict:
    origin = (np.asarray(_unit(rng)) * 5.0).tolist()
    return {
        "type": "perspective",
        "origin": origin,
        "target": [0.0, 0.0, 0.0],
        "up": [0.0, 1.0, 0.0] if abs(origin[1]) < 4.5 else [1.0, 0.0, 0.0],
        "fov": 30.0,
        "resolution": [64, 64],
    }


def seeds(count: int, start: int = TRAIN_SEEDS[0], families=FAMILIES) -> list[tuple[str, int]]:
    """``count`` (family, seed) pairs cycling through ``families``, seeds from ``start``."""
    return [(families[i % len(families)], start + i) for i in range(count)]


def sigma_t(scene) -> np.ndarray:
    """The classified extinction grid ``[z, y, x]`` (world units⁻¹, float32) that the field's
    descriptor reads (``approx/field.py``: pre-classified voxels, whatever ``classification``)."""
    return classify_values(scene.values, scene.transfer, scene.medium.density_scale).sigma_t


def volume_hash(scene) -> str:
    """SHA-256 of the classified σt grid's shape and float32 bytes: what a training manifest
    lists and evaluation checks against (equal grids give equal hashes, whatever their name)."""
    grid = np.ascontiguousarray(sigma_t(scenes.load(scene)), dtype=np.float32)
    h = hashlib.sha256(repr(grid.shape).encode())
    h.update(grid.tobytes())
    return h.hexdigest()
