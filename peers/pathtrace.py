"""What a user would pick instead: low-spp path tracing, raw and denoised, and the hybrid.

Three peers of the lighting models, each at ``k`` samples per pixel (:data:`SPP`):

- ``raw``: the project's default reference integrator (``integrator="auto"``, i.e.
  ``vl_volpath`` with brick majorants on a JIT variant) at ``k`` spp, one frame;
- ``denoised``: that frame through Intel Open Image Denoise (``pyoidn``, the RT filter,
  ``hdr=True``, quality high; CPU device, or CUDA where torch sees one), with the
  approximation's coverage ``1 − T`` along the eye ray as its auxiliary albedo image — kept
  because it helps: measured on the quick suite it lowers the denoised relMSE by 22–31 % at
  1 spp and 12–31 % at 4 spp (``tools/denoiser_aux.py``, ``docs/results/denoiser-aux.md``);
- ``hybrid``: the approximation's ``direct`` term (noiseless, and single scattering within the
  reference's noise) plus the path tracer's orders ≥ 2 at ``k`` spp, denoised. Orders ≥ 2 are
  ``render(max_depth −1) − render(max_depth 2)`` with one seed: the two passes draw the same
  numbers up to the second vertex, so the difference is each path's own higher-order
  contribution (non-negative, up to rounding, which is clamped).

A :class:`PathTracer` keeps each pass loaded in Mitsuba (:class:`reference.Renderer`: the scene,
its grids and majorants) across frames, so a frame costs what the integrator does; the first
frame of each pass (its JIT compile) is timed apart. Frames use seeds from :data:`SEED` on,
far from the reference's (``0 … K−1`` per request), so a peer frame is never a sample of the
reference it is measured against.

References
----------
Áfra, A. T. (2024). Intel Open Image Denoise. https://www.openimagedenoise.org
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

import reference
import scenes
from scenes import Image

#: Samples per pixel of the peers' frames.
SPP = (1, 2, 4, 8, 16)
#: The first seed of the peers' frames (Mitsuba seeds are 32-bit).
SEED = 2**31
KINDS = ("raw", "denoised", "hybrid")
#: The approximation's settings for the denoiser's auxiliary coverage image: one sample per
#: pixel (the path tracer's pixels are the image's) and few slices — a feature, not a result.
COVERAGE_SETTINGS = {"mode": "transmittance", "supersample": 1, "slices": 64}


def denoiser() -> str | None:
    """Why the denoiser cannot run here (one line), or None when it can."""
    try:
        import pyoidn
    except Exception as err:  # noqa: BLE001 - an import of a native library may fail any way
        return f"pyoidn (Intel Open Image Denoise) cannot be imported: {err}"
    try:
        pyoidn.denoise(np.full((8, 8, 3), 0.5, np.float32), hdr=True, quality="high")
    except Exception as err:  # noqa: BLE001
        return f"pyoidn failed on a test image: {err}"
    return None


@functools.cache
def _device() -> str:
    """The denoiser's device, found once (``cuda`` where torch sees a GPU)."""
    try:
        import torch

        return "cuda" if torch.cuda.is_available() else "cpu"
    except Exception:  # noqa: BLE001 - torch is optional
        return "cpu"


def denoise(pixels: np.ndarray, albedo: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """``pixels`` (H, W, 3, linear, ≥ 0) denoised by OIDN's RT filter in HDR mode, and the
    seconds it took. ``albedo`` (same shape, in [0, 1]): OIDN's auxiliary albedo image.

    >>> flat = np.full((32, 32, 3), 0.25, np.float32)
    >>> out, seconds = denoise(flat)
    >>> bool(abs(out.mean() / 0.25 - 1) < 0.01)
    True
    """
    import pyoidn

    color = np.ascontiguousarray(np.maximum(pixels, 0.0), dtype=np.float32)
    aux = None if albedo is None else np.ascontiguousarray(albedo, dtype=np.float32)
    start = time.perf_counter()
    if _device() == "cuda":
        import torch

        out = pyoidn.denoise(
            torch.from_numpy(color).cuda(),
            None if aux is None else torch.from_numpy(aux).cuda(),
            hdr=True,
            quality="high",
        )
        torch.cuda.synchronize()
        out = out.cpu().numpy()
    else:
        out = pyoidn.denoise(color, aux, hdr=True, quality="high")
    return np.asarray(out, dtype=np.float32), time.perf_counter() - start


@dataclass
class Frame:
    """One peer frame: its pixels and where its time went (seconds)."""

    pixels: np.ndarray
    trace_s: float
    denoise_s: float = 0.0
    approx_s: float = 0.0

    @property
    def frame_s(self) -> float:
        return self.trace_s + self.denoise_s + self.approx_s


class PathTracer:
    """The default reference integrator at low spp on one scene, its passes kept loaded.

    Parameters
    ----------
    scene : scenes.Scene or anything :func:`scenes.load` takes
        The scene (its camera sets the image).
    """

    def __init__(self, scene):
        self.scene = scenes.load(scene)
        self.renderer = reference.Renderer(self.scene)
        self._traced: dict = {}

    @property
    def compile_s(self) -> dict:
        """(mode, spp) → the first frame's seconds of each pass (its JIT compile)."""
        return self.renderer.compile_s

    @property
    def integrator(self) -> dict:
        """What runs: the resolved integrator and its options."""
        any_pass = self.renderer.pass_of("multiple", 1)
        return {"integrator": any_pass.integrator, "options": any_pass.integrator_options}

    def trace(self, spp: int, seed: int, mode: str = "multiple") -> Frame:
        """One frame of ``mode`` at ``spp`` samples per pixel, warm. The same frame asked for
        again (the denoised peer denoises the raw peer's frames) is not traced twice: it is
        the same pixels (same seed), with the time it took."""
        key = (mode, spp, seed)
        if key not in self._traced:
            image = self.renderer.frame(mode, spp, seed)
            self._traced[key] = Frame(np.asarray(image.pixels, np.float32), image.wall_s)
        return self._traced[key]

    def higher(self, spp: int, seed: int) -> Frame:
        """Orders ≥ 2 of one frame: all orders minus single scattering, one seed."""
        everything, single = self.trace(spp, seed), self.trace(spp, seed, "single")
        pixels = np.maximum(everything.pixels - single.pixels, 0.0)
        return Frame(pixels, everything.trace_s + single.trace_s)

    def frame(
        self,
        kind: str,
        spp: int,
        index: int = 0,
        direct: Image | None = None,
        coverage: Image | None = None,
    ) -> Frame:
        """Frame ``index`` of peer ``kind`` (:data:`KINDS`) at ``spp``. ``hybrid`` adds
        ``direct`` (the approximation's ``direct`` image, its ``frame_s`` in its meta).
        ``coverage`` (the approximation's ``1 − T`` along the eye ray, its ``frame_s`` in its
        meta) is the denoiser's auxiliary albedo image, its time counted in the frame's."""
        seed = SEED + index
        if kind == "raw":
            return self.trace(spp, seed)
        aux = None if coverage is None else np.clip(coverage.pixels, 0.0, 1.0)
        aux_s = 0.0 if coverage is None else float(coverage.meta["frame_s"])
        if kind == "denoised":
            traced = self.trace(spp, seed)
            pixels, seconds = denoise(traced.pixels, aux)
            return Frame(pixels, traced.trace_s, seconds, aux_s)
        if kind == "hybrid":
            if direct is None:
                raise ValueError("the hybrid peer needs the approximation's direct image")
            traced = self.higher(spp, seed)
            pixels, seconds = denoise(traced.pixels, aux)
            return Frame(
                direct.pixels + pixels,
                traced.trace_s,
                seconds,
                float(direct.meta["frame_s"]) + aux_s,
            )
        raise ValueError(f"unknown path-tracing peer {kind!r} (known: {', '.join(KINDS)})")


def coverage(transmittance: Image) -> Image:
    """The denoiser's auxiliary image from the approximation's ``transmittance`` image: the
    coverage 1 − T along each eye ray, in [0, 1] (its frame time kept in its meta)."""
    return Image(np.clip(1.0 - transmittance.pixels, 0.0, 1.0), dict(transmittance.meta))
