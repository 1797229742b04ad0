"""The approximation's indirect models (``indirect_model``): one registered class each.

Kniss et al. 2003 (§5, "the light transport") carry an indirect term in the light buffer —
a blurred, τᵢ-attenuated transmittance — and show it at the eye isotropically. The other models
change what the buffer's three indirect channels carry and how the observer pass shows them
(the README, "Indirect models"). Each model is one class here, registered with
:func:`register` into :data:`INDIRECT_MODELS`, plus its GLSL file (``approx/shaders/indirect/
<name>.glsl``, or the class's own :attr:`IndirectModel.glsl` path) defining
``indirect_light_update`` (light pass) and ``indirect_eye`` (observer pass), plus its function
in the numpy oracle (``tests/kniss_numpy.py:ORACLES``). The class says everything the rest of
the house needs: its settings (``params``: :class:`~scenes.errors.Field` s, validated with the
scene at load), the GLSL uniforms it feeds (:meth:`IndirectModel.gl_uniforms`), its free
parameters and their fit bounds (``fit``: ``reports/fit.py``), and the error-budget lines that
apply to it (``budget``: ``reports/budget.py``).

The registry lives in ``scenes`` (pure data, no GL) because a scene's ``[approx]`` table is
validated when :func:`scenes.load` runs, before — and without — ``approx`` being imported.

>>> sorted(INDIRECT_MODELS)
['forward', 'learned', 'octaves', 'paper', 'scattered']
>>> [p[0] for p in INDIRECT_MODELS["octaves"].fit]
['octave_a', 'octave_b', 'octave_c']
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, ClassVar

from .errors import Field

#: name → model class, in registration order (the order of ``indirect_model``'s choices).
INDIRECT_MODELS: dict[str, type[IndirectModel]] = {}
_LISTENERS: list[Callable[[], None]] = []
#: Every error-budget line (``reports/budget.py:LINES``).
ALL_LINES = ("reconstruction", "slicing", "phase", "unscattered", "diffusion", "total")


class IndirectModel:
    """Base of the registry. Subclasses set the class attributes; nothing is instantiated.

    Attributes
    ----------
    name : str
        The value of the ``indirect_model`` setting.
    summary : str
        One phrase for the setting's description (``name = summary``).
    params : dict of str to Field
        The settings this model reads, with defaults and bounds. Models may share a setting
        (``indirect_scale``) only as the same :class:`~scenes.errors.Field` object.
    fit : tuple of (setting, initial, lower, upper)
        Its free parameters for ``volumelight fit`` (Nelder–Mead on their logarithms, clipped
        to [lower, upper]); any approx setting may be named, not only ``params``.
    budget : tuple of str
        The error-budget lines that apply to the model (a subset of :data:`ALL_LINES`).
    glsl : pathlib.Path or None
        Its GLSL file; None: ``approx/shaders/indirect/<name>.glsl``.
    needs_field : bool
        The observer pass reads the learned field (``approx/field.py``): the renderer computes
        it (from the settings ``field_resolution`` and ``learned_weights``) and binds its
        textures.
    light_blur : bool
        The light buffer's channels carry a blurred term (the paper's §5 chromatic blur): the
        light pass samples the blur taps (``light.frag``, ``LIGHT_BLUR``), and the buffer is sized
        (``approx.auto.light_resolution_for``) and margined (``approx.geometry.light_projection``)
        for the blur's reach (:func:`approx.support.blur_radius`). False: the buffer carries the
        direct light alone, and the blur settings change nothing.
    """

    name: ClassVar[str]
    summary: ClassVar[str] = ""
    params: ClassVar[dict[str, Field]] = {}
    fit: ClassVar[tuple[tuple[str, float, float, float], ...]] = ()
    budget: ClassVar[tuple[str, ...]] = ("reconstruction", "slicing", "diffusion", "total")
    glsl: ClassVar[Path | None] = None
    needs_field: ClassVar[bool] = False
    light_blur: ClassVar[bool] = True

    @classmethod
    def gl_uniforms(cls, settings: Any, phase: Any) -> dict[str, Any]:
        """The GLSL uniforms of the model's file, from the frame's validated ``settings``
        (an ``ApproxSettings``) and the medium's phase function; both passes get them all
        (a pass sets only those its program declares)."""
        return {}


def register(cls: type[IndirectModel]) -> type[IndirectModel]:
    """Add ``cls`` to :data:`INDIRECT_MODELS` (a class decorator); the settings schema
    (``scenes.settings.APPROX``) follows at once.

    Raises
    ------
    ValueError
        The name is taken, or a setting it declares is already declared differently.
    """
    if cls.name in INDIRECT_MODELS:
        raise ValueError(f"indirect model {cls.name!r} is already registered")
    taken = parameters()
    for key, spec in cls.params.items():
        if key in taken and taken[key] is not spec:
            raise ValueError(
                f"indirect model {cls.name!r}: setting {key!r} is already declared "
                "by another model with a different Field"
            )
    INDIRECT_MODELS[cls.name] = cls
    _changed()
    return cls


def unregister(name: str) -> None:
    """Remove model ``name`` (and the settings only it declared)."""
    del INDIRECT_MODELS[name]
    _changed()


def parameters() -> dict[str, Field]:
    """The settings every registered model declares, in registration order."""
    out: dict[str, Field] = {}
    for cls in INDIRECT_MODELS.values():
        out.update(cls.params)
    return out


def model_field() -> Field:
    """The ``indirect_model`` setting: one of the registered names, "paper" by default."""
    doc = "; ".join(f"{name} = {cls.summary}" for name, cls in INDIRECT_MODELS.items())
    return Field("choice", "paper", doc, choices=tuple(INDIRECT_MODELS))


def on_change(listener: Callable[[], None]) -> None:
    """Call ``listener`` after every :func:`register` / :func:`unregister`."""
    _LISTENERS.append(listener)


def _changed() -> None:
    for listener in _LISTENERS:
        listener()


class View(Mapping):
    """A read-only, live mapping name → ``getattr(model, attribute)`` over the registry
    (``reports/fit.py:PARAMETERS`` is ``View("fit")``)."""

    def __init__(self, attribute: str):
        self.attribute = attribute

    def __getitem__(self, name: str) -> Any:
        return getattr(INDIRECT_MODELS[name], self.attribute)

    def __iter__(self) -> Iterator[str]:
        return iter(list(INDIRECT_MODELS))

    def __len__(self) -> int:
        return len(INDIRECT_MODELS)


# -- the settings the built-in models share ------------------------------------------------------
INDIRECT_SCALE = Field("number", 1.0, "multiplier on the indirect attenuation τᵢ", lo=0.0, hi=1e6)
OCTAVES = Field(
    "int",
    3,
    "indirect_model = octaves: octaves including octave 0 (the direct term); 1 = no indirect light",
    lo=1,
    hi=4,
)
OCTAVE_A = Field("number", 0.5, "octave i's weight aⁱ at the eye", lo=0.0, hi=1.0)
OCTAVE_B = Field("number", 0.5, "octave i's extinction scale bⁱ", lo=0.0, hi=1.0)
OCTAVE_C = Field(
    "number",
    0.5,
    "octave i's phase eccentricity (mean cosine) scale cⁱ "
    "(indirect_model = forward: c¹ for its scattered light)",
    lo=0.0,
    hi=1.0,
)
OCTAVE_ALBEDO = Field(
    "bool",
    False,
    "octave i also weighted by ϖⁱ (the sample's RGB albedo: "
    "light that scattered i more times kept ϖ of itself each time); "
    "false = Wrenninge's octaves",
)
SCALE_FIT = ("indirect_scale", 1.0, 1e-3, 1e3)
BLUR_FIT = ("blur_radius", 0.25, 1e-3, 10.0)


@register
class Paper(IndirectModel):
    """Kniss et al. 2003, §5: the light buffer carries a blurred transmittance Tᵢ (starting at
    1) attenuated by τᵢσt per slice; the eye sees it isotropically, Tᵢ/4π."""

    name = "paper"
    summary = "the paper's blurred, τᵢ-attenuated transmittance seen isotropically"
    params = {"indirect_scale": INDIRECT_SCALE}
    fit = (SCALE_FIT, BLUR_FIT)
    budget = ALL_LINES

    @classmethod
    def gl_uniforms(cls, settings, phase):
        return {"u_indirect_scale": float(settings.indirect_scale)}


@register
class Scattered(IndirectModel):
    """Only light that has scattered at least once: S ← blur(S)·e^{−τᵢσtΔ} + T_d(1 − e^{−σtΔ})ϖ
    (what the direct beam lost to σs), seen isotropically, S/4π. No unscattered light is
    counted twice, so the budget has no unscattered line."""

    name = "scattered"
    summary = (
        "only light that has scattered at least once (what the direct beam loses to σs, "
        "blurred and τᵢ-attenuated, seen isotropically)"
    )
    params = {"indirect_scale": INDIRECT_SCALE}
    fit = (SCALE_FIT, BLUR_FIT)
    budget = ("reconstruction", "slicing", "phase", "diffusion", "total")

    @classmethod
    def gl_uniforms(cls, settings, phase):
        return {"u_indirect_scale": float(settings.indirect_scale)}


@register
class Octaves(IndirectModel):
    """Wrenninge et al.'s multiple-scattering octaves on half-angle slices: transmittances
    T₁..T₃ attenuated by bⁱσt, seen with weight aⁱ (× ϖⁱ with ``octave_albedo``) through the
    phase with its mean cosine scaled by cⁱ; octave 0 is the direct term. Its indirect light
    has a phase of its own: no phase or unscattered budget line."""

    name = "octaves"
    summary = (
        "Wrenninge's multiple-scattering octaves (extinction ×bⁱ, weight aⁱ, phase "
        "eccentricity ×cⁱ)"
    )
    params = {
        "octaves": OCTAVES,
        "octave_a": OCTAVE_A,
        "octave_b": OCTAVE_B,
        "octave_c": OCTAVE_C,
        "octave_albedo": OCTAVE_ALBEDO,
    }
    fit = (("octave_a", 0.5, 1e-3, 1.0), ("octave_b", 0.5, 1e-3, 1.0), ("octave_c", 0.5, 1e-3, 1.0))

    @classmethod
    def gl_uniforms(cls, settings, phase):
        powers = (1, 2, 3)  # octaves 1..3 (octave 0 is the direct term)
        return {
            "u_octave_extinction": tuple(settings.octave_b**i for i in powers),
            "u_octave_weight": tuple(
                settings.octave_a**i if i < settings.octaves else 0.0 for i in powers
            ),
            "u_octave_phase": tuple(settings.octave_c**i for i in powers),
            "u_octave_albedo": bool(settings.octave_albedo),
        }


@register
class Forward(IndirectModel):
    """``scattered`` whose S is attenuated by the similarity-reduced τᵢσt(1 − ϖḡ) (ḡ the
    phase's mean cosine) and seen through the phase with its mean cosine scaled by c."""

    name = "forward"
    summary = (
        "scattered, attenuated by the similarity-reduced τᵢσt(1 − ϖḡ) and seen through "
        "the phase with its mean cosine ×octave_c"
    )
    params = {"indirect_scale": INDIRECT_SCALE, "octave_c": OCTAVE_C}
    fit = (SCALE_FIT, ("octave_c", 0.5, 1e-3, 1.0))

    @classmethod
    def gl_uniforms(cls, settings, phase):
        return {
            "u_indirect_scale": float(settings.indirect_scale),
            "u_mean_cosine": float(phase.mean_cosine()),
            "u_octave_c": float(settings.octave_c),
        }


FIELD_RESOLUTION = Field(
    "int",
    "auto",
    "indirect_model = learned: the field's cells per side over the box (its grid: R³); auto = "
    "half a cell per voxel of the volume's longest side, 32–128 (approx.auto.field_resolution_"
    'for; the resolved count is in meta["settings"])',
    lo=4,
    hi=256,
    choices=("auto",),
)
LEARNED_WEIGHTS = Field(
    "string",
    None,
    "indirect_model = learned: the network's .npz (scenes/field.py's format); "
    "unset: the shipped scenes/data/learned_field.npz",
)


@register
class Learned(IndirectModel):
    """A learned multiple-scattering field (``scenes/field.py``): a residual MLP predicts, on a
    grid over the box, the fluence φ̃ and first moment Ẽ of the light that has scattered at
    least once (over the unattenuated irradiance E₀), from a light-oriented hierarchical σt
    stencil (Kallweit et al. 2017); the eye sees, per channel, σs·E₀·φ̃·HG(ê·ω_o; ḡ|Ẽ|/φ̃) (the
    HG-lobe closure, ``scenes.field.in_scattered``).
    The light buffer carries the direct light only. Its indirect light has a phase of its own
    and no unscattered light: the default budget lines."""

    name = "learned"
    summary = (
        "a learned multiple-scattering field (φ, E per channel on a grid, from a light-oriented "
        "density stencil), seen through an HG-lobe closure of its phase"
    )
    params = {"field_resolution": FIELD_RESOLUTION, "learned_weights": LEARNED_WEIGHTS}
    fit = ()
    needs_field = True
    light_blur = False

    @classmethod
    def gl_uniforms(cls, settings, phase):
        return {"u_mean_cosine": float(phase.mean_cosine())}
