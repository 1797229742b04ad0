"""One render pass of a scene: loaded into Mitsuba once, rendered seed by seed, timed.

Every reference render goes through :class:`Pass` (:func:`reference.render_modes`,
:func:`reference.rendering.render_seeds`, and :func:`load_pass` for benchmarks).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

import scenes
from scenes import SettingsError

from . import variant as variant_mod
from .request import check_mode, passes_of, resolve_integrator, settings_for
from .translate import scene_dict


@dataclass
class PassImage:
    """One seed of one :class:`Pass`: ``pixels`` (H, W, 3) linear radiance as Mitsuba
    rendered it (float32 on the ``*_rgb`` variants), ``wall_s`` the render's wall time in
    seconds (JIT included, the scene load not), ``samples_per_s`` = pixels × spp / wall_s."""

    pixels: np.ndarray
    wall_s: float
    samples_per_s: float


class Pass:
    """One render pass of a scene, loaded into Mitsuba once and rendered once per seed.

    The only place the reference calls ``mi.load_dict`` and ``mi.render``; the dict comes
    from :func:`reference.translate.scene_dict`. Build one with
    :func:`reference.load_pass` (validated settings) rather than directly.

    Parameters
    ----------
    scene : scenes.Scene
        The validated scene.
    grids : scenes.OpticalGrids
        Its classified grids (:meth:`scenes.Scene.optical`).
    depth : int
        The integrator's ``max_depth`` (1, 2, …, or −1 for all orders).
    sky : bool
        Render under the unit ``constant`` sky (transmittance) instead of the scene's light.
    spp : int
        Samples per pixel of each render.
    rr_depth : int
        Depth at which Russian roulette starts.
    integrator : str
        ``"volpath"`` or ``"vl_volpath"`` (resolved).
    integrator_options : dict or None
        ``vl_volpath`` switches.
    hide_emitters : bool
        The integrator hides emitters seen directly from a ray's origin: the probes' pass
        (:func:`reference.probe`), never an image's.
    """

    def __init__(
        self,
        scene,
        grids,
        depth: int,
        sky: bool,
        spp: int,
        rr_depth: int,
        integrator: str,
        integrator_options: dict | None,
        hide_emitters: bool = False,
    ):
        import mitsuba as mi

        self.depth, self.sky, self.spp, self.rr_depth = depth, bool(sky), spp, rr_depth
        self.integrator, self.integrator_options = integrator, integrator_options
        width, height = scene.camera.resolution
        self.pixel_count = width * height
        self.mi_scene = mi.load_dict(
            scene_dict(
                scene,
                grids,
                depth,
                spp,
                rr_depth,
                "transmittance" if sky else "scene",
                integrator,
                integrator_options,
                hide_emitters,
            )
        )

    def render(self, seed: int) -> PassImage:
        """Render with ``seed`` (same seed, same pixels); timed up to Dr.Jit's sync."""
        import drjit as dr
        import mitsuba as mi

        start = time.perf_counter()
        image = mi.render(self.mi_scene, seed=seed, spp=self.spp)
        dr.sync_thread()
        wall = time.perf_counter() - start
        return PassImage(np.array(image)[..., :3], wall, self.pixel_count * self.spp / wall)


def load_pass(
    scene,
    mode="multiple",
    spp: int | None = None,
    *,
    rr_depth: int | None = None,
    integrator: str | None = None,
    integrator_options: dict | None = None,
    variant: str | None = None,
    grids=None,
) -> Pass:
    """One pass of a scene loaded into Mitsuba, to render seed by seed (benchmarks).

    The same code path as :func:`render_modes`, without seeds, cache or standard error:
    settings through :func:`settings_for`, the integrator through
    :func:`reference.integrators.resolve`, the dict from :func:`reference.scene_dict`.

    Parameters
    ----------
    scene : str, dict or scenes.Scene
        Anything :func:`scenes.load` takes.
    mode : str
        A one-pass mode: ``"transmittance"``, ``"single"`` or ``"multiple"``.
    spp : int, optional
        Samples per pixel of each render (default: the scene's ``[reference]`` table, else
        64).
    rr_depth, integrator, integrator_options, variant
        As for :func:`reference.render`.
    grids : scenes.OpticalGrids, optional
        ``scene.optical()`` if the caller has it already.

    Returns
    -------
    Pass
        ``Pass.render(seed)`` gives a :class:`PassImage` (pixels, wall seconds,
        samples per second); ``Pass.integrator`` / ``integrator_options`` say what runs.
    """
    scene = scenes.load(scene)
    check_mode(scene, mode)
    if len(passes_of(mode)) != 1:
        raise SettingsError(
            f"load_pass renders one pass; {mode!r} is a difference of two", "mode", scene.source
        )
    ((depth, sky),) = passes_of(mode)
    opts = settings_for(scene, spp, 1, None, rr_depth, integrator)
    variant_name, _ = variant_mod.choose_setting(variant)
    name, int_opts, _ = resolve_integrator(
        scene, opts["integrator"], integrator_options, variant_name
    )
    return Pass(
        scene,
        scene.optical() if grids is None else grids,
        depth,
        sky,
        opts["spp"],
        opts["rr_depth"],
        name,
        int_opts,
    )


class Renderer:
    """A scene kept loaded in Mitsuba across frames and seeds, like :class:`approx.Renderer`:
    each (mode, spp) pass is loaded once — the scene dict, its grids and the integrator's
    majorant grid — so that a frame costs what the integrator does. The first frame of each
    pass compiles its kernels; its time is kept apart in :attr:`compile_s`.

    Parameters
    ----------
    scene : str, dict or scenes.Scene
        Anything :func:`scenes.load` takes.
    integrator, integrator_options, rr_depth
        As for :func:`reference.render` (default: the scene's ``[reference]`` table, else
        ``"auto"``).
    """

    def __init__(self, scene, *, integrator=None, integrator_options=None, rr_depth=None):
        self.scene = scenes.load(scene)
        self._grids = self.scene.optical()
        self._options = {
            "integrator": integrator,
            "integrator_options": integrator_options,
            "rr_depth": rr_depth,
        }
        self._passes: dict = {}
        self.compile_s: dict = {}  # (mode, spp) → the first frame's seconds (JIT included)

    def pass_of(self, mode: str, spp: int) -> Pass:
        """The loaded pass of one-pass ``mode`` at ``spp`` (loaded and compiled on first use)."""
        key = (mode, spp)
        if key not in self._passes:
            loaded = load_pass(self.scene, mode, spp, grids=self._grids, **self._options)
            self.compile_s[key] = loaded.render(2**32 - 1).wall_s  # compiles its kernels
            self._passes[key] = loaded
        return self._passes[key]

    def frame(self, mode: str = "multiple", spp: int = 1, seed: int = 0) -> PassImage:
        """One warm frame: ``spp`` samples per pixel of ``mode`` with ``seed``."""
        return self.pass_of(mode, spp).render(seed)
