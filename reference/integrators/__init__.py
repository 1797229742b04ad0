"""The reference's integrators: Mitsuba's ``volpath`` and the project's ``vl_volpath``.

Everything here imports without Mitsuba: the switch tables of ``vl_volpath``
(:data:`OPTIONS`, :data:`INT_OPTIONS`, :data:`SPARSE_OPTIONS`), their check
(:func:`check_options`), the resolution of ``integrator="auto"`` (:func:`resolve`), the
brick majorant grid (:func:`brick_majorants`) and the integrator's entry of a Mitsuba scene
dict (:func:`integrator_dict`). The integrator itself, :class:`vl_volpath.VolumePathTracer`,
imports Dr.Jit and Mitsuba at module level, so it is imported only once a variant is chosen:
:func:`register` does that, lazily, the first time a ``vl_volpath`` dict is built.
"""

from __future__ import annotations

from scenes.settings import REFERENCE

from ..variant import choose as _choose_variant

NAME = "vl_volpath"
#: String switches of ``vl_volpath``: name -> allowed values, the first the default. Always
#: recorded in the filled-in options.
OPTIONS = {
    "eye_indirect_phase": ("exact", "isotropic"),
    "eye_indirect_sampling": ("uniform", "phase"),
}
#: Integer switches: name -> default. The default is left out of the filled-in options, so
#: renders made before the switch existed keep their cache keys.
INT_OPTIONS = {"majorant_brick": 0}
#: String switches recorded only where they are not their default (the first value).
SPARSE_OPTIONS = {"majorant_transmittance": ("ratio", "residual")}
#: The largest brick edge ``majorant_brick`` accepts, in voxels.
MAX_BRICK = 256
#: The default reference integrator (``integrator="auto"``): ``vl_volpath`` tracking against
#: 8³-voxel brick majorants, on a JIT variant; Mitsuba's ``volpath`` on the scalar one.
DEFAULT_MAJORANT_BRICK = 8
INTEGRATORS = REFERENCE["integrator"].choices  # ("auto", "volpath", NAME)
_registered: set[str] = set()
_classes: dict[str, type] = {}


def _check_brick(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_BRICK:
        raise ValueError(
            f"{NAME} option {name} must be an integer in [0, {MAX_BRICK}], got {value!r}"
        )


def check_options(options: dict | None) -> dict:
    """The switches of ``vl_volpath`` with their defaults filled in.

    Parameters
    ----------
    options : dict or None
        Switch name -> value; names from :data:`OPTIONS`, :data:`INT_OPTIONS` and
        :data:`SPARSE_OPTIONS`.

    Returns
    -------
    dict
        Every :data:`OPTIONS` switch (given or default), and the :data:`INT_OPTIONS` and
        :data:`SPARSE_OPTIONS` switches only where they differ from their default
        (``majorant_brick`` only where it is not 0, the medium's global majorant). This
        dict is part of the reference's cache keys.

    Raises
    ------
    ValueError
        On an unknown switch or a value it does not allow (one line naming it).
    """
    out = {name: values[0] for name, values in OPTIONS.items()}
    for name, value in (options or {}).items():
        if name in INT_OPTIONS:
            _check_brick(name, value)
            if value != INT_OPTIONS[name]:
                out[name] = value
            continue
        values = OPTIONS.get(name) or SPARSE_OPTIONS.get(name)
        if values is None:
            known = ", ".join([*OPTIONS, *INT_OPTIONS, *SPARSE_OPTIONS])
            raise ValueError(f"unknown {NAME} option {name!r} (known: {known})")
        if value not in values:
            raise ValueError(
                f"{NAME} option {name} must be one of {', '.join(values)}, got {value!r}"
            )
        if name in OPTIONS or value != values[0]:
            out[name] = value
    return out


def brick_majorants(sigma_t, brick: int, scale: float = 1.0, minimum: bool = False):
    """The majorant (or control) grid of a σt grid, one value per brick of voxels.

    Parameters
    ----------
    sigma_t : array_like
        The extinction grid, ``[z, y, x]`` or ``[z, y, x, 1]``, in 1/world-unit before
        ``scale``.
    brick : int
        Brick edge in voxels (B ≥ 1): the grid has ⌈N/B⌉ bricks per axis.
    scale : float
        The medium's ``scale`` (multiplies σt).
    minimum : bool
        The minimum instead of the maximum: the constant control of residual ratio tracking.

    Returns
    -------
    numpy.ndarray
        ``[bz, by, bx]``, in 1/world-unit: :func:`scenes.sampling.brick_extremum` — the maximum
        (or minimum) over each brick dilated by one voxel, clamped at the edges, which bounds
        the trilinear + clamp field anywhere in the brick — times ``scale``.
    """
    import numpy as np

    from scenes.sampling import brick_extremum

    d = np.asarray(sigma_t)
    return brick_extremum(d[..., 0] if d.ndim == 4 else d, brick, minimum) * scale


def _load_class(variant: str) -> type:
    """:class:`vl_volpath.VolumePathTracer` built on ``variant``'s ``SamplingIntegrator``
    (the module is re-executed when the variant changed since its import, as Mitsuba does
    with its own Python integrators)."""
    import importlib

    module = importlib.import_module(".vl_volpath", __name__)
    if module.VARIANT != variant:
        module = importlib.reload(module)
    return module.VolumePathTracer


def register() -> type:
    """Register ``vl_volpath`` as a Mitsuba integrator plugin for the current variant.

    Chooses a variant first if none is set (:func:`reference.variant.choose`). Idempotent.

    Returns
    -------
    type
        The integrator class of that variant (:class:`vl_volpath.VolumePathTracer`).
    """
    _choose_variant()
    import mitsuba as mi

    variant = mi.variant()
    if variant not in _classes:
        _classes[variant] = _load_class(variant)
    if variant not in _registered:
        cls = _classes[variant]
        mi.register_integrator(NAME, lambda props: cls(props))
        _registered.add(variant)
    return _classes[variant]


def resolve(name: str, options: dict | None, variant: str) -> tuple[str, dict | None, str]:
    """The integrator that will run for a requested name.

    Parameters
    ----------
    name : str
        One of :data:`INTEGRATORS`: ``"auto"``, ``"volpath"`` or ``"vl_volpath"``.
    options : dict or None
        ``vl_volpath`` switches (see :func:`check_options`).
    variant : str
        The Mitsuba variant, e.g. ``"llvm_ad_rgb"``.

    Returns
    -------
    tuple
        ``(integrator, options, why)``. ``"auto"`` is ``vl_volpath`` with
        ``majorant_brick`` = :data:`DEFAULT_MAJORANT_BRICK` (unless ``options`` set it) on
        a JIT variant, and ``volpath`` on a scalar one (which cannot run a Python
        integrator); other names are returned as given, ``why`` ``"requested"``.

    Raises
    ------
    ValueError
        On an unknown name, or switches for ``auto`` on a scalar variant.
    """
    if name not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {name!r}")
    if name != "auto":
        return name, options, "requested"
    if variant.startswith("scalar"):
        if options:
            raise ValueError(
                f"integrator_options need {NAME}, which needs a JIT variant (not {variant})"
            )
        return "volpath", None, f"auto: {variant} cannot run {NAME}"
    return (
        NAME,
        {"majorant_brick": DEFAULT_MAJORANT_BRICK, **(options or {})},
        f"auto: {NAME} with {DEFAULT_MAJORANT_BRICK}³ brick majorants on {variant}",
    )


def integrator_dict(
    name: str,
    max_depth: int,
    rr_depth: int,
    options: dict | None = None,
    hide_emitters: bool = False,
) -> dict:
    """The integrator entry of a Mitsuba scene dict (used by :func:`reference.scene_dict`).

    Parameters
    ----------
    name : str
        ``"volpath"`` or ``"vl_volpath"`` (``"auto"`` resolved already, :func:`resolve`).
    max_depth : int
        Mitsuba's path depth: 1 transmittance, 2 single scattering, −1 all orders.
    rr_depth : int
        The depth at which Russian roulette starts.
    options : dict or None
        ``vl_volpath`` switches, filled in by :func:`check_options`; none for ``volpath``.
    hide_emitters : bool
        Hide emitters seen directly from the ray's origin (depth 0): True only for probes
        (:func:`reference.probe`), which count light that has scattered at least once.

    Returns
    -------
    dict
        ``{"type": name, "max_depth": …, "rr_depth": …, "hide_emitters": …, …}``; for
        ``vl_volpath`` the plugin is registered first (:func:`register`).

    Raises
    ------
    ValueError
        On another name, switches for ``volpath``, or ``vl_volpath`` on a scalar variant.
    """
    if name == "volpath":
        if options:
            raise ValueError("integrator_options need integrator='vl_volpath'")
        return {
            "type": "volpath",
            "max_depth": max_depth,
            "rr_depth": rr_depth,
            "hide_emitters": bool(hide_emitters),
        }
    if name == NAME:
        import mitsuba as mi

        if mi.variant() is None or mi.variant().startswith("scalar"):
            raise ValueError(
                f"{NAME} needs a JIT variant (llvm_ad_rgb or cuda_ad_rgb), not {mi.variant()}"
            )
        register()
        return {
            "type": NAME,
            "max_depth": max_depth,
            "rr_depth": rr_depth,
            "hide_emitters": bool(hide_emitters),
            **check_options(options),
        }
    raise ValueError(f"integrator must be 'volpath' or '{NAME}', got {name!r}")
