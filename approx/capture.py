"""A capture of the observer pass's indirect term at chosen slices: where in the volume a model
is wrong, not only in the image (``reports/studies/volumetric.py`` checks it against probes).

Per captured slice k, the model's own observer program compiled with ``CAPTURE``
(``shaders/eye.frag``) draws slice k's proxy unblended into a float32 framebuffer at the
eye-buffer resolution, reading ring slot k mod R — the light buffer slice k's observer pass
reads, after the light passes up to slice k have run (the observer passes change no light
buffer, so they are not drawn). At every sample with σt > 0 it writes

    E(x) · L_indirect(x, ω_o)          (``light_irradiance_at(x) * indirect_eye(...)``)

and the sample's world position x; ω_o points from x toward the eye. Per unit σs this is the
model's in-scattered radiance of orders ≥ 2 toward the eye (W m⁻² sr⁻¹ per unit σs, for
irradiance in W m⁻²): the eye pass adds α ϖ times it (α ≈ σt Δs), before surface shading
(Kniss et al. 2003, §5; DESIGN.md, "The approximation").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from scenes import SettingsError

#: The modes whose observer pass has an indirect term to capture.
CAPTURE_MODES = ("full", "indirect")
#: Default captured slices: where the running count of the frame's σt > 0 samples reaches
#: these fractions of their total.
FRACTIONS = (0.25, 0.5, 0.75)


@dataclass
class Capture:
    """The indirect term of the observer pass at some slices, per eye-buffer pixel.

    Attributes
    ----------
    slices : tuple of int
        The captured slice indices (0: the first slice from the light).
    values : numpy.ndarray
        float32 (S, H, W, 3): E · L_indirect per unit σs, RGB (zero where ``mask`` is False).
    world : numpy.ndarray
        float32 (S, H, W, 3): the samples' world points (the pixel centre's eye ray met with
        the slice plane).
    mask : numpy.ndarray
        bool (S, H, W): a sample with σt > 0 there.
    to_eye : numpy.ndarray
        float64 (S, H, W, 3): unit direction from the point toward the eye (ω_o).
    slice_count : int
        The frame's slice count.
    settings : dict
        The frame's resolved settings.

    Rows run top to bottom (row 0: the image's top), as :meth:`Renderer.render`'s pixels.
    """

    slices: tuple
    values: np.ndarray
    world: np.ndarray
    mask: np.ndarray
    to_eye: np.ndarray
    slice_count: int
    settings: dict


def occupied_slices(plan) -> list[int]:
    """The slices whose observer pass draws anything (``eye_ranges`` count > 0): with tight
    geometry, the slices through occupied bricks."""
    return [k for k, (_, count) in enumerate(plan.eye_ranges) if count]


def by_samples(counts: dict, fractions) -> tuple[int, ...]:
    """The slices where the running count of σt > 0 samples (slice → count, in slice order)
    first reaches each fraction of their total (sorted, unique; () when there are none).

    >>> by_samples({3: 0, 4: 10, 5: 10, 6: 20}, (0.25, 0.5, 0.75))
    (4, 5, 6)
    """
    ks = sorted(k for k, n in counts.items() if n > 0)
    if not ks:
        return ()
    running = np.cumsum([counts[k] for k in ks])
    at = np.searchsorted(running, np.asarray(fractions, dtype=np.float64) * running[-1])
    return tuple(sorted({ks[min(int(i), len(ks) - 1)] for i in at}))


def check_indices(plan, indices) -> tuple[int, ...]:
    """``indices`` sorted and unique, all in [0, slice count); SettingsError otherwise."""
    count = plan.slicing.count
    try:
        picked = sorted({int(k) for k in indices})
    except (TypeError, ValueError):
        picked = []
    if not picked or picked[0] < 0 or picked[-1] >= count:
        raise SettingsError(f"must be slice indices in [0, {count}), got {indices!r}", "indices")
    return tuple(picked)


def to_eye(camera, world: np.ndarray) -> np.ndarray:
    """Unit directions from world points (…, 3) toward the eye: −forward (orthographic) or
    toward the camera's origin (perspective)."""
    if camera.type == "orthographic":
        return np.broadcast_to(-np.asarray(camera.forward, dtype=np.float64), world.shape).copy()
    d = np.asarray(camera.origin, dtype=np.float64) - world.astype(np.float64)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def capture(renderer, scene=None, *, fractions=FRACTIONS, indices=None, **settings) -> Capture:
    """The observer pass's indirect term at some slices (:class:`Capture`).

    Parameters
    ----------
    renderer : approx.Renderer
        Draws with its context and uploads (its programs compiled with ``CAPTURE``).
    scene : scenes.Scene, str, dict or path, optional
        As :meth:`Renderer.frame` (default: the renderer's last).
    fractions : sequence of float
        Captured slices: where the running count of σt > 0 samples, slice by slice from the
        light, reaches these fractions of all of them (:func:`by_samples`; a first run of the
        light passes counts them).
    indices : sequence of int, optional
        Captured slice indices instead.
    **settings
        Approximation settings; ``mode`` must be ``full`` or ``indirect``.

    Raises
    ------
    scenes.SettingsError
        A mode without an indirect term, or bad ``indices``.
    UnsupportedGeometry, GLUnavailable
        As :meth:`Renderer.frame`.
    """
    scene, opts, state, _, plan, *_ = renderer._prepare(scene, settings)
    if opts.mode not in CAPTURE_MODES:
        raise SettingsError(
            f"the capture reads the indirect term: one of {', '.join(CAPTURE_MODES)}, "
            f"got {opts.mode!r}",
            "mode",
        )
    bound = renderer._bind(plan, scene, opts, state, {"CAPTURE": 1})
    size = tuple(n * opts.supersample for n in scene.camera.resolution)
    if indices is None:  # a first run counts each slice's samples
        counts = _draw(renderer, plan, bound, occupied_slices(plan), size, _count)
        wanted = by_samples(counts, fractions)
    else:
        wanted = check_indices(plan, indices)
    shots = _draw(renderer, plan, bound, wanted, size, lambda fbo: (_read(fbo, 0), _read(fbo, 1)))
    width, height = size
    values = np.zeros((len(wanted), height, width, 3), np.float32)
    world = np.zeros_like(values)
    mask = np.zeros((len(wanted), height, width), bool)
    for i, k in enumerate(wanted):
        rgba, xyz = shots[k]
        values[i], world[i], mask[i] = rgba[..., :3], xyz[..., :3], rgba[..., 3] > 0.5
    return Capture(
        wanted, values, world, mask, to_eye(scene.camera, world), plan.slicing.count, opts.as_dict()
    )


def _draw(renderer, plan, bound: dict, wanted, size, keep) -> dict[int, Any]:
    """The light passes up to the last wanted slice, and each wanted slice's capture: slice →
    ``keep(framebuffer)``."""
    import moderngl

    ctx = renderer.ctx
    fbo = _framebuffer(renderer, size)
    ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
    for i in range(plan.ring):
        renderer.gl[f"ring{i}_fbo"].clear(1.0, 1.0, 1.0, 1.0)
    out: dict[int, Any] = {}
    wanted = set(wanted)
    for chunk in plan.chunks():
        if len(out) == len(wanted):
            break
        renderer._light_chunk(plan, bound, chunk)
        for k in (k for k in chunk if k in wanted):
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 0.0)
            ctx.disable(moderngl.BLEND)
            renderer._eye_slice(plan, bound, k)
            out[k] = keep(fbo)
    ctx.finish()
    return out


def _count(fbo) -> int:
    return int(np.count_nonzero(_read(fbo, 0)[..., 3] > 0.5))


def _framebuffer(renderer, size):
    """The capture's framebuffer (value, world: float32 RGBA), re-made when its size changes."""
    if renderer._stale("capture_fbo", size):
        renderer._drop("capture_fbo", "capture", "capture_world")
        textures = [
            renderer._put(n, renderer.ctx.texture(size, 4, dtype="f4"))
            for n in ("capture", "capture_world")
        ]
        renderer._put("capture_fbo", renderer.ctx.framebuffer(textures), size)
    return renderer.gl["capture_fbo"]


def _read(fbo, attachment: int) -> np.ndarray:
    """Attachment ``attachment`` as float32 (H, W, 4), row 0 at the top."""
    width, height = fbo.size
    raw = fbo.read(components=4, dtype="f4", attachment=attachment)
    return np.frombuffer(raw, dtype="f4").reshape(height, width, 4)[::-1].copy()
