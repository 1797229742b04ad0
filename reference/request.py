"""A reference render request checked and resolved before anything renders: its modes, its
sampling settings (one vocabulary: :data:`scenes.settings.REFERENCE`) and its integrator.
"""

from __future__ import annotations

from collections.abc import Mapping

from scenes import SettingsError
from scenes import settings as settings_mod
from scenes.settings import REFERENCE, validate
from scenes.sources import available_memory

from .translate import DEPTHS


def passes_of(mode) -> tuple[tuple[int, bool], ...]:
    """The ``(max_depth, unit sky)`` passes a mode is made of (one, or two to subtract)."""
    depths = (mode + 1, mode) if isinstance(mode, int) else DEPTHS[mode]
    return tuple((d, mode == "transmittance") for d in depths)


def check_mode(scene, mode):
    """SettingsError (key ``mode``) unless ``mode`` is a known mode or an order in [1, 1000]."""
    if isinstance(mode, bool) or not (
        mode in DEPTHS or (isinstance(mode, int) and 1 <= mode <= 1000)
    ):
        raise SettingsError(
            f"must be one of {', '.join(DEPTHS)} or a scattering order n in "
            f"[1, 1000], got {mode!r}",
            "mode",
            scene.source,
        )
    if scene.light.type == "environment" and mode == "transmittance":
        raise SettingsError("transmittance mode brings its own unit sky", "mode", scene.source)


def check_memory(scene, opts):
    """The K per-seed images are held in float64: refuse what would not fit."""
    width, height = scene.camera.resolution
    need = (opts["seeds"] * 2 + 4) * width * height * 3 * 8
    avail = available_memory()
    if avail is not None and need > 0.5 * avail:
        raise SettingsError(
            f"{width}×{height} pixels over {opts['seeds']} seeds need about "
            f"{need / 2**30:.1f} GiB, more than half of the "
            f"{avail / 2**30:.1f} GiB available (fewer pixels or seeds)",
            "camera.resolution",
            scene.source,
        )


def settings_for(
    scene,
    spp: int | None = None,
    seeds: int | None = None,
    seed: int | None = None,
    rr_depth: int | None = None,
    integrator: str | None = None,
) -> dict:
    """The reference's sampling settings of a request, validated.

    Precedence: the defaults < the scene's ``[reference]`` table < the arguments given (not
    None), all checked by the one settings vocabulary (:data:`scenes.settings.REFERENCE`).

    Parameters
    ----------
    scene : scenes.Scene
        A loaded scene (its ``[reference]`` table and source, for messages).
    spp : int, optional
        Samples per pixel in total over the seeds (a positive multiple of ``seeds``).
    seeds : int, optional
        Number K of independent renders.
    seed : int, optional
        Base seed; the renders use seeds ``seed·K … seed·K + K − 1``.
    rr_depth : int, optional
        Depth at which Russian roulette starts.
    integrator : str, optional
        ``"auto"``, ``"volpath"`` or ``"vl_volpath"`` (not resolved here).

    Returns
    -------
    dict
        ``spp``, ``seeds``, ``rr_depth``, ``integrator``, ``spp_per_seed`` (spp / K) and
        ``seed_values`` (the K seeds).

    Raises
    ------
    scenes.SettingsError
        On a value out of range, naming its key.
    """
    given = {
        k: v
        for k, v in (
            ("spp", spp),
            ("seeds", seeds),
            ("seed", seed),
            ("rr_depth", rr_depth),
            ("integrator", integrator),
        )
        if v is not None
    }
    s = settings_mod.reference(scene.reference, validate(REFERENCE, given), source=scene.source)
    return {
        "spp": s.spp,
        "seeds": s.seeds,
        "rr_depth": s.rr_depth,
        "integrator": s.integrator,
        "spp_per_seed": s.spp // s.seeds,
        "seed_values": [s.seed * s.seeds + i for i in range(s.seeds)],
    }


def check_integrator_options(options) -> None:
    """``integrator_options`` must be None or a table (its switches are checked on resolve)."""
    if options is not None and not isinstance(options, Mapping):
        raise SettingsError(
            "must be a table of vl_volpath switches, e.g. {'eye_indirect_phase': 'isotropic'}, "
            f"got {type(options).__name__} {options!r:.40}",
            "integrator_options",
        )


def resolve_integrator(
    scene, name: str, options: dict | None, variant: str
) -> tuple[str, dict, str]:
    """``(integrator, filled-in options, why)``: ``name`` resolved, its switches validated
    and completed with their defaults (what the cache keys hold)."""
    from .integrators import integrator_dict, resolve

    check_integrator_options(options)
    try:
        integrator, options, why = resolve(name, options, variant)
        filled = {
            k: v
            for k, v in integrator_dict(integrator, -1, 1, options).items()
            if k not in ("type", "max_depth", "rr_depth", "hide_emitters")
        }
    except ValueError as err:
        raise SettingsError(str(err), "integrator", scene.source) from None
    return integrator, filled, why
