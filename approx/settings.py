"""The approximate renderer's settings: every approximation of the model is a switch.

Public names (scripts and the report rely on them): ``mode``, ``slices``, ``opacity``,
``precision``. Defaults are overridden by the scene's ``[approx]`` table, then by keyword
arguments.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from scenes import SettingsError

MODES = ("full", "direct", "indirect", "transmittance", "unlit")
MAX_TAPS = 64   # the shaders' u_taps array


@dataclass(frozen=True)
class Settings:
    #: "full" = the paper's model (direct + indirect); "direct" = shadows and phase, no
    #: indirect; "indirect" = the indirect term alone (full − direct); "transmittance" =
    #: pixel is T along the eye ray; "unlit" = emission–absorption slicing with no light
    #: buffer (the speed baseline: colour α·ϖ·E).
    mode: str = "full"
    #: number of slices across the box along the slice axis
    slices: int = 256
    #: "physical": α = 1 − exp(−σt Δs) with Δs the distance the eye (or light) ray travels
    #: between slices, d/|cos|; "paper": one α = 1 − exp(−σt d) for both.
    opacity: str = "physical"
    #: "f32" or "f16" eye/light buffers and volume textures (never 8-bit)
    precision: str = "f32"
    #: light buffer texels per side
    light_resolution: int = 256
    #: slices whose light buffers are computed before their observer passes run (a ring of
    #: chunk + 1 light buffers); 1 = the paper's slice-by-slice alternation. Same result.
    chunk: int = 16
    #: perturbed taps per slice in the light pass's blur of the indirect light (the paper: 4)
    blur_taps: int = 4
    #: world-space spread of the indirect blur over the whole depth of the volume; each slice
    #: blurs with radius blur_radius/√slices so the accumulated spread is independent of slices
    blur_radius: float = 0.25
    #: multiplier on the indirect attenuation τᵢ
    indirect_scale: float = 1.0
    #: phase function on the direct term (False: isotropic 1/4π)
    phase: bool = True
    #: Blinn-Phong surface shading blended in by the transfer function's surface weight S
    surface: bool = True
    #: Blinn-Phong (ambient, diffuse, specular, shininess) for the surface term
    blinn_phong: tuple = (0.1, 0.9, 0.3, 32.0)
    #: None: the scene's; or force "pre" / "post"
    classification: str | None = None
    #: "auto", or force the "front" (under) or "back" (over) half-angle path
    half_angle: str = "auto"
    #: volume perturbation amplitude, as a fraction of the box (0 = off)
    perturb: float = 0.0
    perturb_frequency: float = 1.0
    perturb_seed: int = 0

    def replace(self, **changes) -> "Settings":
        return make({**asdict(self), **changes})

    def as_dict(self) -> dict:
        return asdict(self)


NAMES = tuple(f.name for f in fields(Settings))


def _int(name, v, lo, hi=None):
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
        bound = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise SettingsError(f"must be an integer {bound}, got {v!r}", name)
    return v


def _num(name, v, lo=0.0):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v >= lo) or v == float("inf"):
        raise SettingsError(f"must be a finite number >= {lo:g}, got {v!r}", name)
    return float(v)


def _choice(name, v, choices):
    if v not in choices:
        raise SettingsError(f"must be one of {', '.join(map(repr, choices))}, got {v!r}", name)
    return v


def _bool(name, v):
    if not isinstance(v, bool):
        raise SettingsError(f"must be true or false, got {v!r}", name)
    return v


def make(values: dict, source: str | None = None, prefix: str = "") -> Settings:
    """Validated Settings from a dict (unknown names and bad values raise SettingsError)."""
    try:
        for name in values:
            if name not in NAMES:
                raise SettingsError(f"unknown approx setting (known: {', '.join(NAMES)})", name)
        v = {**asdict(Settings()), **values}
        bp = v["blinn_phong"]
        if not isinstance(bp, (list, tuple)) or len(bp) != 4:
            raise SettingsError(f"must be [ambient, diffuse, specular, shininess], got {bp!r}",
                                "blinn_phong")
        return Settings(
            mode=_choice("mode", v["mode"], MODES),
            slices=_int("slices", v["slices"], 1),
            opacity=_choice("opacity", v["opacity"], ("physical", "paper")),
            precision=_choice("precision", v["precision"], ("f32", "f16")),
            light_resolution=_int("light_resolution", v["light_resolution"], 2),
            chunk=_int("chunk", v["chunk"], 1),
            blur_taps=_int("blur_taps", v["blur_taps"], 1, MAX_TAPS),
            blur_radius=_num("blur_radius", v["blur_radius"]),
            indirect_scale=_num("indirect_scale", v["indirect_scale"]),
            phase=_bool("phase", v["phase"]),
            surface=_bool("surface", v["surface"]),
            blinn_phong=tuple(_num("blinn_phong", x) for x in bp),
            classification=_choice("classification", v["classification"], (None, "pre", "post")),
            half_angle=_choice("half_angle", v["half_angle"], ("auto", "front", "back")),
            perturb=_num("perturb", v["perturb"]),
            perturb_frequency=_num("perturb_frequency", v["perturb_frequency"]),
            perturb_seed=_int("perturb_seed", v["perturb_seed"], 0),
        )
    except SettingsError as err:
        raise SettingsError(err.problem, prefix + err.name, source) from None
