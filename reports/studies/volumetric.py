"""The volumetric check: each model's indirect term at 3D points against probes there.

The image metrics say how wrong a model is on the screen; this says where in the volume. For
a scene, every lighting model of :data:`reports.studies.models.MODELS` (all have a light
buffer, the learned one a field too; drawn in the ``full`` mode at one slice count) is
captured at a few slices (:meth:`approx.Renderer.capture`: the observer pass's own
E · L_indirect per unit σs at the samples where σt > 0, reading slice k's light buffer). A
regular grid of at most :data:`PER_SLICE`² of those samples per slice is probed
(:func:`reference.probe` with ``toward`` = each point's direction ω_o toward the eye:
``spp`` directions for φ and E, ``spp`` more drawn from the phase function about ω_o, a
fixed seed; cached on disk beside the reference renders), and the model's value m is
compared with the probe's exact in-scattered radiance toward the eye per unit σs,

    p = S(x, ω_o) = ∫ p(ω·ω_o) L(x, ω) dω          (:attr:`reference.ProbeResult.inscattered`),

per point and colour channel — for any phase function, forward HG included. Both sides
count light scattered at least once before x (orders ≥ 2 of the image); the paper's model
also carries the unscattered light there (its known double count). The P1 (first-order
spherical harmonics) truncation (φ + 3 g E·ω_o)/4π of the same integral, from the same
probes' φ and E (:func:`in_scattered`), is measured against S the same way: the scene's
"P1 truncation error" (zero in expectation at g = 0, where P1 is exact; what a model that
reproduced φ and E perfectly but closed the eye term with P1 would score at best).

Numbers, scale-free (so that scenes of any brightness compare), with p̄ the mean of p over the
points and channels and ε = :data:`EPSILON`:

- per-point relative error r = (m − p) / √(p² + ε p̄²) — signed, what the figure shows;
- relMSE = mean r² (the image relMSE's form, its ε relative to p̄² rather than absolute);
- bias = (mean m − p̄) / p̄, the signed energy error over the points;
- noise floor = mean s² / (p² + ε p̄²), s the probe's standard error of S: the relMSE a
  perfect model would show against these probes; and the bias's noise, √(Σ s²) / n / p̄.
  For the P1 line, s combines S's and P1's errors (independent paths; φ's and E's errors
  taken as independent).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

import approx
import reference
import scenes
from reference import cache as ref_cache
from reference.probes import p1_in_scattered
from reports.studies import models
from scenes.image import atomic_path

#: At most PER_SLICE × PER_SLICE probed points per captured slice (a regular pixel grid).
PER_SLICE = 32
#: Probe directions per point, and the probes' seed.
SPP = 1024
SEED = 0
#: The relMSE's ε, relative to the squared mean probe value.
EPSILON = 1e-2
#: Bumped when the cached probe arrays' meaning changes.
VERSION = "volumetric-probe/2"
#: Points closer than this (a fraction of the half-extent) to the box's faces are not probed
#: (probes refuse points on the boundary).
MARGIN = 1e-4


@dataclass
class Check:
    """One scene's volumetric check.

    ``models``: label → {relmse, bias, noise_floor, bias_noise, kind} against the exact S;
    ``probe``: what was probed (points, spp, seed, slices, seconds) and ``p1``, the P1
    truncation's {relmse, bias, noise_floor, bias_noise} against S; ``grid``: the figure's
    slice — ``probe`` (rows, cols) the probe's S (channel mean, NaN where no point) and
    ``errors`` label → (rows, cols) the per-point relative error r (channel mean)."""

    scene: str
    g: float
    models: dict
    probe: dict
    grid: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The JSON-able numbers (report.json), without the figure's arrays."""
        return {"scene": self.scene, "g": self.g, "models": self.models, "probe": self.probe}


def checked(labels=None) -> dict:
    """The models the check applies to (label → settings): those of ``MODELS`` drawn with a
    light buffer or a field — all of them, in the ``full`` mode."""
    wanted = models.MODELS if labels is None else {k: models.MODELS[k] for k in labels}
    return {label: {**m, "mode": "full"} for label, m in wanted.items()}


def grid_pixels(shape, per_slice: int = PER_SLICE) -> tuple[np.ndarray, np.ndarray]:
    """The regular subsample of a slice's (H, W) samples: every ``s``-th pixel (s = ⌈max(H, W)
    / per_slice⌉, from s // 2) — its (rows, cols) index vectors; deterministic.

    >>> [v.tolist() for v in grid_pixels((4, 6), 3)]
    [[1, 3], [1, 3, 5]]
    """
    height, width = shape
    stride = max(1, math.ceil(max(height, width) / per_slice))
    return np.arange(stride // 2, height, stride), np.arange(stride // 2, width, stride)


def relative(m: np.ndarray, p: np.ndarray, s: np.ndarray | None = None, eps=EPSILON) -> dict:
    """The check's numbers for model values ``m`` against probe values ``p`` (same shape;
    ``s``: the probe's standard errors): ``relmse``, ``bias``, and with ``s`` ``noise_floor``
    and ``bias_noise`` (module docstring), plus ``r`` the per-element relative error.

    >>> out = relative(np.array([2.0, 1.0]), np.array([1.0, 1.0]), np.array([0.1, 0.1]))
    >>> round(out["relmse"], 6), out["bias"], round(out["noise_floor"], 6)
    (0.49505, 0.5, 0.009901)
    """
    m, p = np.asarray(m, dtype=np.float64), np.asarray(p, dtype=np.float64)
    mean = float(p.mean())
    denom = p**2 + eps * mean**2
    r = (m - p) / np.sqrt(denom)
    out = {"relmse": float(np.mean(r**2)), "bias": float((m.mean() - mean) / mean), "r": r}
    if s is not None:
        s = np.asarray(s, dtype=np.float64)
        out["noise_floor"] = float(np.mean(s**2 / denom))
        out["bias_noise"] = float(np.sqrt(np.sum(s**2)) / s.size / mean)
    return out


def in_scattered(probed: dict, to_eye: np.ndarray, g: float) -> tuple[np.ndarray, np.ndarray]:
    """The P1 closure of the probe's φ and E, (φ + 3 g E·ω_o)/4π per point and channel (n, 3),
    and its standard error (φ's and E's taken as independent): the check's "P1 truncation"
    line, measured against the exact S."""
    return p1_in_scattered(probed["phi"], probed["E"], to_eye, g, probed["phi_se"], probed["E_se"])


def probe_cached(
    scene: scenes.Scene, points: np.ndarray, spp: int, seed: int, cache=True, toward=None
) -> dict:
    """:func:`reference.probe` at ``points`` (and ``toward``, (n, 3) directions toward the
    eye) as arrays (phi, E, phi_se, E_se, inscattered, inscattered_se, wall_s; the two
    ``inscattered`` ones only with ``toward``), kept as ``.npz`` under the reference cache
    (``$VOLUMELIGHT_CACHE/reference/probes``) keyed by the scene's hash, the points' and
    directions' bytes, spp and seed."""
    h = hashlib.sha256(f"{VERSION}:{scene.hash()}:{spp}:{seed}:".encode())
    h.update(np.ascontiguousarray(points, dtype=np.float64).tobytes())
    if toward is not None:
        h.update(b"toward:" + np.ascontiguousarray(toward, dtype=np.float64).tobytes())
    path = ref_cache.cache_dir() / "probes" / f"{h.hexdigest()[:40]}.npz"
    names = ("phi", "E", "phi_se", "E_se")
    names += () if toward is None else ("inscattered", "inscattered_se")
    if cache and path.is_file():
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in (*names, "wall_s")} | {"cache": "hit"}
    result = reference.probe(scene, points, spp=spp, seed=seed, toward=toward)
    arrays = {k: getattr(result, k) for k in names} | {"wall_s": np.float64(result.wall_s)}
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
    return arrays | {"cache": "miss"}


def _points(capture, extent, per_slice: int) -> tuple:
    """The probed samples of a capture: (slice, row, col) index arrays on each slice's regular
    grid where σt > 0, away from the box's faces."""
    rows, cols = grid_pixels(capture.mask.shape[1:], per_slice)
    grid = np.zeros(capture.mask.shape, bool)
    grid[:, rows[:, None], cols[None, :]] = True
    half = 0.5 * np.asarray(extent, dtype=np.float64)
    away = np.all(np.abs(capture.world) < (1.0 - MARGIN) * half, axis=-1)
    return np.nonzero(capture.mask & grid & away)


def _captures(scene, settings: dict, labels, per_slice: int):
    """Every checked model's capture at the paper default's slices and slice count; the probed
    (slice, row, col) indices (the same samples in every capture: checked)."""
    wanted = checked(labels)
    with approx.Renderer(scene) as renderer:
        first, *_ = wanted
        own = {**settings, **wanted[first]}
        base = renderer.capture(scene, **own)
        fixed = {"slices": base.slice_count}
        caps = {first: base}
        for label, model in list(wanted.items())[1:]:
            own = {**settings, **model, **fixed}
            caps[label] = renderer.capture(scene, indices=base.slices, **own)
    at = _points(base, scene.volume.extent, per_slice)
    for label, cap in caps.items():
        if not np.array_equal(cap.world[at], base.world[at]):
            raise RuntimeError(f"the volumetric check: {label}'s samples moved")
    return caps, at


def of_scene(
    scene,
    settings: dict,
    *,
    spp: int = SPP,
    seed: int = SEED,
    per_slice: int = PER_SLICE,
    labels=None,
    cache: bool = True,
) -> Check:
    """The volumetric check of ``scene`` (``settings``: the suite's approx settings) for the
    models ``labels`` (default: :func:`checked`'s, all of ``MODELS``): a :class:`Check`."""
    scene = scenes.load(scene)
    caps, at = _captures(scene, settings, labels, per_slice)
    base = next(iter(caps.values()))
    points = base.world[at].astype(np.float64)
    g = float(scene.medium.phase.mean_cosine())
    if not len(points):  # nothing with σt > 0 on the captured slices' grids
        return Check(scene.name, g, {}, {"points": 0, "spp": spp, "seed": seed, "slices": []})
    to_eye = base.to_eye[at].astype(np.float64)
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
    probed = probe_cached(scene, points, spp, seed, cache, to_eye)
    p, s = probed["inscattered"], probed["inscattered_se"]
    p1, p1_se = in_scattered(probed, to_eye, g)
    truncation = relative(p1, p, np.hypot(s, p1_se))
    truncation.pop("r")
    out, errors = {}, {}
    for label, cap in caps.items():
        numbers = relative(cap.values[at], p, s)
        errors[label] = numbers.pop("r").mean(axis=1)
        out[label] = {**numbers, "kind": cap.settings["indirect_model"]}
    middle = len(base.slices) // 2
    return Check(
        scene.name,
        g,
        out,
        {
            "points": int(len(points)),
            "spp": spp,
            "seed": seed,
            "slices": list(base.slices),
            "slice_count": base.slice_count,
            "p_mean": float(p.mean()),
            "p1": truncation,
            "wall_s": float(probed["wall_s"]),
            "cache": probed["cache"],
        },
        _grid(base, at, p.mean(axis=1), errors, middle, per_slice),
    )


def _grid(base, at, p, errors: dict, which: int, per_slice: int) -> dict:
    """The figure's arrays on slice ``which``'s regular grid (NaN where nothing was probed)."""
    rows, cols = grid_pixels(base.mask.shape[1:], per_slice)
    index = {r: i for i, r in enumerate(rows)}, {c: j for j, c in enumerate(cols)}
    on = at[0] == which
    ii = np.array([index[0][r] for r in at[1][on]], dtype=int)
    jj = np.array([index[1][c] for c in at[2][on]], dtype=int)

    def image(values):
        out = np.full((len(rows), len(cols)), np.nan)
        out[ii, jj] = values[on]
        return out

    return {
        "slice": int(base.slices[which]) if base.slices else None,
        "probe": image(p),
        "errors": {label: image(r) for label, r in errors.items()},
    }
