"""Training data for the learned field: drawn volumes, probed, as descriptor/target arrays.

For each drawn scene (:mod:`learn.families`) :func:`volume_samples` picks world points — most
of them (:data:`OCCUPIED_FRACTION`) jittered inside voxels where σt > 0, where the field is
seen (the observer pass weights it by σs), the rest uniform in the box —, probes them with
``reference.probe`` (fluence φ and first moment E of the already-scattered radiance, with
standard errors; docs/reference.md, "Probes"), and computes the network's inputs there with
``scenes.field.descriptors`` at the field's resolution for that volume
(``approx.auto.field_resolution_for``, what ``field_resolution = "auto"`` renders with: the
stencil's cell is the field's, not the volume's voxel). The targets are what the network predicts
(``scenes/network.py``): φ̃ = φ/E₀ and Ẽ = E/E₀ in the light's frame (l, t₁, t₂), E₀ the
light's unattenuated irradiance at the point; one sample per point and colour channel.

Probed volumes are cached as ``.npz`` under a folder (:func:`cache_dir`, keyed by the scene's
hash, the points, spp and seed), so a retraining or an ablation does not probe again. The cache
holds the probes' targets and the points; the descriptor is computed when a volume is read, so
a change of descriptor needs no new probes (files written before the points were stored: the
points are drawn again from the same seed, :func:`draw_points`).

References
----------
Kallweit et al., "Deep Scattering", ACM TOG 36(6), 2017, §5 (training data from path-traced
radiance at points in procedural clouds).
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import scenes
from scenes import field as learned
from scenes import stencil
from scenes.image import atomic_path

from . import families

#: Fraction of the points drawn inside occupied voxels (the rest: uniform in the box).
OCCUPIED_FRACTION = 0.85
#: How far from the box's faces points stay, as a fraction of the half-extent.
MARGIN = 1e-3
#: Bumped when the cached arrays' meaning changes.
VERSION = "learn-data/1"
#: The other probe points of a volume whose mean φ̃ normalises a sample's loss
#: (:func:`neighbour_scale`).
NEIGHBOURS = 8


@dataclass
class Samples:
    """Per (point, channel) samples of one or more volumes.

    Attributes
    ----------
    X : numpy.ndarray
        float32 (m, F): the descriptor (``scenes.field.DESCRIPTOR``).
    Y : numpy.ndarray
        float32 (m, 4): φ̃, Ẽ_l, Ẽ_t1, Ẽ_t2 (dimensionless).
    SE : numpy.ndarray
        float32 (m, 4): their standard errors.
    scale : numpy.ndarray
        float32 (m,): the φ̃ that normalises the sample's loss (:func:`neighbour_scale`).
    volume : numpy.ndarray
        int32 (m,): which volume (index into the manifest's list) each sample came from.
    records : list of dict
        One per volume: family, seed, hashes, points, spp, probe time.
    """

    X: np.ndarray
    Y: np.ndarray
    SE: np.ndarray
    scale: np.ndarray
    volume: np.ndarray
    records: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.X)

    def subset(self, volumes) -> Samples:
        """The samples of the volumes listed (indices into :attr:`records`)."""
        keep = np.isin(self.volume, np.asarray(list(volumes)))
        return Samples(
            self.X[keep],
            self.Y[keep],
            self.SE[keep],
            self.scale[keep],
            self.volume[keep],
            self.records,
        )


def cache_dir() -> Path:
    """Where probed volumes are kept: ``$VOLUMELIGHT_LEARN_CACHE``, else
    ``$VOLUMELIGHT_CACHE/learn``, else ``~/.cache/volumelight/learn``."""
    if os.environ.get("VOLUMELIGHT_LEARN_CACHE"):
        return Path(os.environ["VOLUMELIGHT_LEARN_CACHE"])
    if os.environ.get("VOLUMELIGHT_CACHE"):
        return Path(os.environ["VOLUMELIGHT_CACHE"]) / "learn"
    return Path.home() / ".cache" / "volumelight" / "learn"


def draw_points(scene, count: int, rng) -> np.ndarray:
    """World points (count, 3): :data:`OCCUPIED_FRACTION` jittered uniformly inside voxels of
    σt > 0 (chosen uniformly among them), the rest uniform in the box; all at least
    :data:`MARGIN` half-extents inside it (probes refuse points on the boundary)."""
    sigma = families.sigma_t(scene)
    half = 0.5 * np.asarray(scene.volume.extent, dtype=np.float64)
    shape = np.array(sigma.shape[::-1], dtype=np.float64)  # (x, y, z) voxels
    occupied = np.argwhere(sigma > 0)[:, ::-1]  # (x, y, z) indices
    n_occ = int(round(count * OCCUPIED_FRACTION)) if len(occupied) else 0
    pick = occupied[rng.integers(0, len(occupied), n_occ)] if n_occ else np.zeros((0, 3))
    u_occ = (pick + rng.random((n_occ, 3))) / shape
    u_all = rng.random((count - n_occ, 3))
    u = np.concatenate([u_occ, u_all])
    world = (u * 2.0 - 1.0) * half
    return np.clip(world, -(1 - MARGIN) * half, (1 - MARGIN) * half)


def irradiance(light, points: np.ndarray) -> np.ndarray:
    """E₀ (n, 3): the light's unattenuated irradiance at the points, W m⁻² (directional: its
    irradiance; point: I/r²)."""
    if light.type == "point":
        r2 = ((points - np.asarray(light.position)) ** 2).sum(-1)
        return np.asarray(light.intensity, dtype=np.float64)[None, :] / r2[:, None]
    return np.broadcast_to(np.asarray(light.irradiance, dtype=np.float64), points.shape).copy()


def targets(light, points, phi, E, phi_se, E_se) -> tuple[np.ndarray, np.ndarray]:
    """φ̃, Ẽ in the light frame and their standard errors, per (point, channel): (n, 3, 4) each.

    ``E``/``E_se`` are ``[point, channel, xyz]`` (``reference.ProbeResult``); a component's
    standard error along a frame axis a is taken as sqrt(Σ_k a_k² se_k²) (the xyz errors'
    correlation ignored)."""
    l = stencil.propagation(light, points)
    t1, t2 = stencil.light_frame(l)
    frame = np.stack([l, t1, t2], 1)  # (n, axis, xyz)
    e0 = irradiance(light, points)  # (n, 3)
    e_local = np.einsum("nax,ncx->nca", frame, E)
    se_local = np.sqrt(np.einsum("nax,ncx->nca", frame**2, E_se**2))
    y = np.concatenate([phi[..., None], e_local], -1) / e0[..., None]
    se = np.concatenate([phi_se[..., None], se_local], -1) / e0[..., None]
    return y, se


def neighbour_scale(points: np.ndarray, phi: np.ndarray, k: int = NEIGHBOURS) -> np.ndarray:
    """Per probe point and channel, the mean φ̃ of its ``k`` nearest *other* probe points of
    the same volume: the scale a sample's loss is relative to (``learn.train.loss_terms``).

    Not the sample's own φ̃: a probe's φ̃ is noisy — heavy-tailed where the scattered light is
    forward-peaked —, and dividing each sample's squared error by its own value weights the
    samples that happen low more than those that happen high, which sets the optimum below
    the mean (the network trained so predicted 0.46× the probes' mean φ̃ at ḡ 0.8–0.95, and
    sphere-forward-hg's image came out 35 % dark). The neighbours' probes carry the local
    scale of the field with noise independent of the sample's: a weight that does not
    correlate with the target's error leaves the least-squares optimum at the mean.

    Parameters
    ----------
    points : numpy.ndarray
        (n, 3) world points of one volume.
    phi : numpy.ndarray
        (n, 3) their probes' φ̃ per channel.
    k : int
        Neighbours (at most n − 1).

    Returns
    -------
    numpy.ndarray
        (n, 3) float64.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    k = min(k, len(points) - 1)
    if k < 1:
        return np.asarray(phi, dtype=np.float64).copy()
    _, idx = cKDTree(points).query(points, k + 1)
    # each row's k first indices other than its own (a stable sort puts the point itself last)
    own = idx == np.arange(len(points))[:, None]
    others = np.take_along_axis(idx, np.argsort(own, axis=1, kind="stable")[:, :k], axis=1)
    return np.asarray(phi, dtype=np.float64)[others].mean(1)


def volume_samples(spec: dict, points: int, spp: int, seed: int, cache: Path | None = None):
    """Probe one scene and build its samples.

    Parameters
    ----------
    spec : dict
        A scene (:func:`learn.families.draw`).
    points : int
        World points probed (each gives 3 samples, one per channel).
    spp : int
        Probe directions per point.
    seed : int
        Seeds the points and the probe.
    cache : pathlib.Path, optional
        A folder of probed volumes (read if there, written if not); None: no cache.

    Returns
    -------
    X, Y, SE : numpy.ndarray
        (points·3, F), (points·3, 4), (points·3, 4) float32.
    scale : numpy.ndarray
        (points·3,) float32: :func:`neighbour_scale`.
    record : dict
        family/seed metadata, the volume hash, the scene hash, sizes, probe time (s).
    """
    scene = scenes.load(spec)
    key = hashlib.sha256(f"{VERSION}:{scene.hash()}:{points}:{spp}:{seed}".encode()).hexdigest()
    path = cache / f"{key[:32]}.npz" if cache is not None else None
    if path is not None and path.exists():
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in ("Y", "SE", "wall_s")}
            arrays["points"] = npz["points"] if "points" in npz else _points(scene, points, seed)
    else:
        arrays = _probe(scene, points, spp, seed)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(path) as tmp:
                with open(tmp, "wb") as f:
                    np.savez(f, **arrays)
    record = {
        "name": spec["name"],
        "volume_hash": families.volume_hash(scene),
        "scene_hash": scene.hash(),
        "points": points,
        "spp": spp,
        "probe_seed": seed,
        "light": scene.light.type,
        "g": float(scene.medium.phase.mean_cosine()),
        "density_scale": float(scene.medium.density_scale),
        "probe_s": round(float(arrays["wall_s"]), 3),
    }
    phi = arrays["Y"].reshape(-1, 3, 4)[..., 0]
    scale = neighbour_scale(arrays["points"], phi).reshape(-1).astype(np.float32)
    return descriptors(scene, arrays["points"]), arrays["Y"], arrays["SE"], scale, record


def descriptors(scene, points: np.ndarray) -> np.ndarray:
    """The network's inputs at ``points``, (points·3, F) float32 in (point, channel) order, at
    the field resolution ``field_resolution = "auto"`` gives this volume."""
    from approx.auto import field_resolution_for

    grids = scenes.transfer.classify_values(
        scene.values, scene.transfer, scene.medium.density_scale
    )
    g = float(scene.medium.phase.mean_cosine())
    resolution = field_resolution_for("auto", grids.sigma_t.shape)
    X = learned.descriptors(
        grids.sigma_t, grids.albedo, g, scene.volume.extent, scene.light, points, resolution
    )
    return X.reshape(-1, X.shape[-1]).astype(np.float32)


def _points(scene, points: int, seed: int) -> np.ndarray:
    """The probe points of a volume drawn with ``seed`` (what :func:`_probe` probed)."""
    return draw_points(scene, points, np.random.default_rng([seed, 1]))


def _probe(scene, points: int, spp: int, seed: int) -> dict:
    import reference

    start = time.perf_counter()
    p = _points(scene, points, seed)
    result = reference.probe(scene, p, spp=spp, seed=seed)
    y, se = targets(scene.light, p, result.phi, result.E, result.phi_se, result.E_se)
    return {
        "points": p,
        "Y": y.reshape(-1, 4).astype(np.float32),
        "SE": se.reshape(-1, 4).astype(np.float32),
        "wall_s": np.float64(time.perf_counter() - start),
    }


def build(draws, points: int, spp: int, cache: Path | None = None, progress=None) -> Samples:
    """Samples of every draw ``(family, seed)`` (:func:`learn.families.seeds`), probed or read
    from ``cache``; ``progress(i, n, record)`` after each volume.

    Each volume's probe seed is its draw seed; its scene is
    ``families.draw(family, seed, resolution)`` with the resolution in the draw (3-tuples
    ``(family, seed, resolution)``) or 32."""
    Xs, Ys, SEs, scales, vol, records = [], [], [], [], [], []
    for i, d in enumerate(draws):
        family, seed = d[0], d[1]
        resolution = d[2] if len(d) > 2 else 32
        X, Y, SE, scale, rec = volume_samples(
            families.draw(family, seed, resolution), points, spp, seed, cache
        )
        rec = {"family": family, "seed": seed, "resolution": resolution, **rec}
        Xs.append(X)
        Ys.append(Y)
        SEs.append(SE)
        scales.append(scale)
        vol.append(np.full(len(X), i, dtype=np.int32))
        records.append(rec)
        if progress is not None:
            progress(i + 1, len(draws), rec)
    return Samples(
        np.concatenate(Xs),
        np.concatenate(Ys),
        np.concatenate(SEs),
        np.concatenate(scales),
        np.concatenate(vol),
        records,
    )
