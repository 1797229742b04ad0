"""The renderers' settings, as part of the scene vocabulary: one schema per renderer, read
with the same :class:`~scenes.errors.Checker` as the scene itself.

A scene's ``[approx]`` and ``[reference]`` tables are validated when the scene is loaded (a
typo fails at load and names the key); keyword arguments are validated when the call is
made. Layering: defaults < the scene's table < the renderer's own defaults < the call.
"""

from __future__ import annotations

import dataclasses
import os
import re
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from . import indirect
from .errors import UINT32, Checker, Field, SettingsError, defaults

MODES = ("full", "direct", "indirect", "transmittance", "unlit", "gradient")
#: The modes without a light buffer (slices along the view direction, observer passes only).
UNLIT_MODES = ("transmittance", "unlit", "gradient")
#: The registered indirect models' names (:data:`scenes.indirect.INDIRECT_MODELS`, live).
INDIRECT_MODELS = indirect.View("name")
#: Named sets of approx settings (``NAME.toml``: a description and an ``[approx]`` table), e.g.
#: the parameters ``volumelight fit`` found; ``recommended`` is the README's. The shipped ones
#: sit in the package (``presets/``, never written at run time); a user's own (``volumelight
#: fit --save NAME``) in :func:`user_preset_dir`, which is looked up first.
PRESET_DIR = Path(__file__).parent / "presets"
SHIPPED_PRESETS = tuple(sorted(p.stem for p in PRESET_DIR.glob("*.toml")))
#: A preset's name: one plain path component (no separator, no leading dot).
PRESET_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]*")


def user_preset_dir() -> Path:
    """The user's presets: ``$VOLUMELIGHT_PRESETS``, else ``$XDG_CONFIG_HOME/volumelight/presets``
    (``~/.config/volumelight/presets``)."""
    if os.environ.get("VOLUMELIGHT_PRESETS"):
        return Path(os.environ["VOLUMELIGHT_PRESETS"]).expanduser()
    config = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(config) / "volumelight" / "presets"


def _user_presets() -> dict[str, Path]:
    try:
        paths = sorted(user_preset_dir().glob("*.toml"))
    except OSError:
        return {}
    return {p.stem: p for p in paths if PRESET_NAME.fullmatch(p.stem) and p.is_file()}


def preset_path(name: str) -> Path | None:
    """Where preset ``name`` is read from: the user's folder first, then the shipped ones."""
    user = _user_presets()
    if name in user:
        return user[name]
    return PRESET_DIR / f"{name}.toml" if name in SHIPPED_PRESETS else None


def preset_names() -> tuple[str, ...]:
    """Every preset name, the user's and the shipped ones (looked up now)."""
    return tuple(sorted({*SHIPPED_PRESETS, *_user_presets()}))


class _Live(Sequence):
    """A tuple-like view recomputed at each use (the presets a user has saved since import)."""

    def __init__(self, head: tuple, names):
        self.head, self.names = head, names

    def _items(self) -> tuple:
        return (*self.head, *self.names())

    def __getitem__(self, i):
        return self._items()[i]

    def __len__(self) -> int:
        return len(self._items())

    def __iter__(self) -> Iterator:
        return iter(self._items())

    def __contains__(self, value) -> bool:
        return value in self._items()

    def __repr__(self) -> str:
        return repr(self._items())


#: Every preset name (user's and shipped), live: ``name in PRESET_NAMES`` looks now.
PRESET_NAMES = _Live((), preset_names)
MAX_TAPS = 64  # the shaders' u_taps array

APPROX = {
    "preset": Field(
        "choice",
        None,
        "a named set of settings (NAME.toml in the user's presets folder, "
        "$VOLUMELIGHT_PRESETS or ~/.config/volumelight/presets, else shipped in "
        "scenes/presets/, e.g. 'recommended'); it fills in the settings that no layer "
        "sets explicitly",
        choices=_Live((None,), preset_names),  # type: ignore[arg-type]
    ),
    "mode": Field(
        "choice",
        "full",
        "full = the paper's model (direct + indirect); direct = "
        "shadows and phase, no indirect; indirect = the indirect term alone "
        "(full − direct); transmittance = pixel is T along the eye ray; unlit = "
        "emission–absorption slicing without a light buffer (the speed baseline): each "
        "sample emits ϖ E p(θ), the direct term without shadows; gradient = unlit × "
        "Blinn-Phong from the scalar gradient everywhere (surface shading with S = 1: a "
        "gradient-only peer)",
        choices=MODES,
    ),
    "slices": Field(
        "int",
        "auto",
        "slices across the box along the slice axis; auto = 0.35 slices per voxel layer the "
        "slice axis crosses, 80–512 (approx.auto.slices_for; the resolved count is in "
        'meta["settings"])',
        lo=1,
        hi=16384,
        choices=("auto",),
    ),
    "opacity": Field(
        "choice",
        "physical",
        "physical: α = 1 − exp(−σt Δs), Δs the distance the eye "
        "(light) ray travels between slices, d/|cos|; paper: one α = 1 − exp(−σt d)",
        choices=("physical", "paper"),
    ),
    "slab": Field(
        "choice",
        "exact",
        "the light across a slice's own slab: exact = the single scattering of a "
        "homogeneous slab between two planes, the light attenuated inside it as the eye ray "
        "crosses it (removes the first-order error in the slice spacing; the direct light, "
        "and the paper model's Tᵢ by its own τᵢ); front = the light of the slab's light-side "
        "plane for all of it (Kniss et al. 2003)",
        choices=("exact", "front"),
    ),
    "precision": Field(
        "choice",
        "f32",
        "f32 or f16 buffers and volume textures (never 8-bit)",
        choices=("f32", "f16"),
    ),
    "supersample": Field(
        "int",
        1,
        "k: k×k samples per pixel, box-filtered (the footprint "
        "Mitsuba's box filter integrates); 1 = the pixel centre",
        lo=1,
        hi=8,
    ),
    "light_resolution": Field(
        "int",
        "auto",
        "light-buffer texels per side; auto = half a texel per voxel across the light's view "
        "of the box, one per slice spacing and per blur radius of a slice, 128–1024 "
        "(approx.auto.light_resolution_for)",
        lo=2,
        hi=16384,
        choices=("auto",),
    ),
    "chunk": Field(
        "int",
        16,
        "slices whose light passes run before their observer passes (a ring "
        "of chunk + 1 light buffers); 1 = the paper's alternation; same result",
        lo=1,
        hi=16384,
    ),
    "blur_taps": Field(
        "int", 4, "perturbed taps per slice in the indirect blur (the paper: 4)", lo=1, hi=MAX_TAPS
    ),
    "blur_radius": Field(
        "number",
        0.25,
        "world-space spread of the indirect blur over the "
        "volume's depth; each slice blurs with radius/√slices",
        lo=0.0,
        hi=1e6,
    ),
    "indirect_model": indirect.model_field(),
    **indirect.parameters(),
    "phase": Field("bool", True, "the phase function on the direct term (false: isotropic 1/4π)"),
    "surface": Field(
        "bool",
        True,
        "Blinn-Phong surface shading blended in by the transfer function's surface weight S",
    ),
    "blinn_phong": Field(
        "vector",
        (0.1, 0.9, 0.3, 32.0),
        "Blinn-Phong ambient, diffuse, specular, shininess",
        lo=0.0,
        hi=1e4,
        n=4,
    ),
    "classification": Field(
        "choice", None, "None: the scene's; or force 'pre' / 'post'", choices=(None, "pre", "post")
    ),
    "tight_geometry": Field(
        "choice",
        "bricks",
        "observer passes draw each slice as: bricks = its "
        "pieces inside the occupied 32³-voxel bricks; hull = clipped to the "
        "convex hull of the non-empty bricks; off = the whole box (exact: the "
        "same image)",
        choices=("bricks", "hull", "off"),
    ),
    "half_angle": Field(
        "choice",
        "auto",
        "auto, or force the 'front' (under) or 'back' (over) half-angle path",
        choices=("auto", "front", "back"),
    ),
    "perturb": Field(
        "number",
        0.0,
        "volume perturbation amplitude, a fraction of the box (0 = off)",
        lo=0.0,
        hi=10.0,
    ),
    "perturb_frequency": Field("number", 1.0, "noise periods across the box", lo=0.0, hi=1e4),
    "perturb_seed": Field("int", 0, "seed of the perturbation noise", lo=0, hi=UINT32),
}

REFERENCE = {
    "spp": Field("int", 64, "samples per pixel, in total over the seeds", lo=1, hi=2**24),
    "seeds": Field(
        "int", 4, "independent renders (the standard error comes from their spread)", lo=1, hi=4096
    ),
    "rr_depth": Field("int", 64, "depth at which Russian roulette starts", lo=1, hi=2**16),
    "seed": Field(
        "int", 0, "base seed: the renders use seeds seed·K … seed·K + K − 1", lo=0, hi=UINT32
    ),
    "integrator": Field(
        "choice",
        "auto",
        "auto = vl_volpath with 8³ brick majorants (volpath on "
        "the scalar variant) | volpath (Mitsuba's, one global majorant) | "
        "vl_volpath",
        choices=("auto", "volpath", "vl_volpath"),
    ),
}


def _settings_class(name: str, schema: dict, doc: str):
    cls = dataclasses.make_dataclass(
        name,
        [(n, Any, dataclasses.field(default=f.default)) for n, f in schema.items()],
        frozen=True,
        namespace={
            "__doc__": doc,
            "as_dict": lambda self: dataclasses.asdict(self),
            "replace": lambda self, **kw: dataclasses.replace(self, **validate(schema, kw)),
        },
    )
    cls.__module__ = __name__
    return cls


class FrozenTable(dict):
    """A validated settings table that refuses change (a :class:`Scene`'s ``approx`` and
    ``reference``): still a dict for ``**``, JSON, equality, copies and pickling, but
    ``table[k] = v``, ``del``, ``update`` … raise ``TypeError`` (as a ``mappingproxy`` does),
    so no table reaches a renderer without having been validated. A changed table is a new
    scene: ``scene.with_({"approx.slices": 64})``."""

    def _refuse(self, *args, **kwargs):
        raise TypeError(
            "a Scene's settings table is read-only (it was validated at load); "
            "use scene.with_({'approx.NAME': value}) for a changed scene"
        )

    __setitem__ = __delitem__ = __ior__ = _refuse
    clear = pop = popitem = setdefault = update = _refuse

    def __reduce__(self):
        return (FrozenTable, (dict(self),))

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __hash__(self):  # type: ignore[override]
        return hash(tuple(sorted((k, repr(v)) for k, v in self.items())))


def validate(schema: dict, table: dict, source: str | None = None, prefix: str = "") -> dict:
    """The entries of ``table``, each checked against ``schema``; raises :class:`SettingsError`
    naming ``prefix + name`` (and ``source``)."""
    check = Checker(source, SettingsError)
    out = check.fields(check.table(table, prefix.rstrip(".") or "settings"), schema, prefix)
    if "blinn_phong" in out:
        out["blinn_phong"] = tuple(out["blinn_phong"])
    return out


ApproxSettings = _settings_class(
    "ApproxSettings",
    APPROX,
    "The approximation's settings: every "
    "approximation of the model is a switch (see the README's table).",
)
_MODEL_KEYS = set(indirect.parameters())


def _follow_the_registry() -> None:
    """A model (un)registered after import: its name among ``indirect_model``'s choices, its
    settings in :data:`APPROX` (in place, after ``indirect_model``) and in a new
    :class:`ApproxSettings`."""
    global ApproxSettings, _MODEL_KEYS
    rows = [(k, v) for k, v in APPROX.items() if k not in _MODEL_KEYS]
    APPROX.clear()
    for key, value in rows:
        APPROX[key] = value
        if key == "indirect_model":
            APPROX[key] = indirect.model_field()
            APPROX.update(indirect.parameters())
    _MODEL_KEYS = set(indirect.parameters())
    ApproxSettings = _settings_class("ApproxSettings", APPROX, ApproxSettings.__doc__ or "")


indirect.on_change(_follow_the_registry)
ReferenceSettings = _settings_class(
    "ReferenceSettings", REFERENCE, "The reference's sampling settings."
)


def preset(name: str) -> dict:
    """The settings of preset ``name`` (validated; a preset does not name another): the user's
    ``NAME.toml`` (:func:`user_preset_dir`) if there is one, else the shipped one."""
    path = preset_path(name)
    if path is None:
        raise SettingsError(
            f"unknown preset {name!r} (known: {', '.join(preset_names()) or 'none'})", "preset"
        )
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8")).get("approx", {})
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise SettingsError(f"cannot read preset {name!r}: {err}", "preset", str(path)) from None
    out = validate(APPROX, table, str(path), "approx.")
    if "preset" in out:
        raise SettingsError("a preset cannot name another preset", "approx.preset", str(path))
    return out


def approx(*tables: dict) -> Any:
    """The approximation's settings from already validated partial tables.

    Later tables win. A ``preset`` (the last one named) sits between the defaults and the
    tables: it fills in what no table sets.

    Parameters
    ----------
    *tables : dict
        Partial settings tables, each already checked by :func:`validate` against
        :data:`APPROX`.

    Returns
    -------
    ApproxSettings
        A frozen settings object (typed ``Any``: the class is made at import time by
        :func:`dataclasses.make_dataclass`).
    """
    merged = defaults(APPROX)
    name = next((t["preset"] for t in reversed(tables) if t.get("preset") is not None), None)
    if name is not None:
        merged.update(preset(name))
    for table in tables:
        merged.update({k: v for k, v in table.items() if not (k == "preset" and v is None)})
    merged["preset"] = name
    return ApproxSettings(**merged)


def reference(*tables: dict, source: str | None = None) -> Any:
    """The reference's settings from already validated partial tables.

    Later tables win; checks that ``spp`` splits evenly over the seeds and that every seed
    fits in 32 bits (docs/DESIGN.md, "Ground truth modes": noise from K independent seeds).

    Parameters
    ----------
    *tables : dict
        Partial settings tables, each already checked by :func:`validate` against
        :data:`REFERENCE`.
    source : str, optional
        Where the tables came from, for messages.

    Returns
    -------
    ReferenceSettings
        A frozen settings object (typed ``Any``, as for :func:`approx`).

    Raises
    ------
    SettingsError
        If ``spp`` is not a multiple of ``seeds``, or a seed exceeds 32 bits.
    """
    merged = defaults(REFERENCE)
    for table in tables:
        merged.update(table)
    out = ReferenceSettings(**merged)
    if out.spp % out.seeds:
        raise SettingsError(
            f"must be a positive multiple of seeds ({out.seeds}), got {out.spp} "
            f"(each of the {out.seeds} seeds renders spp / seeds samples per "
            "pixel)",
            "spp",
            source,
        )
    if (out.seed + 1) * out.seeds - 1 > UINT32:
        raise SettingsError(
            f"seed · seeds + seeds − 1 must fit in 32 bits, got seed {out.seed} "
            f"with {out.seeds} seeds",
            "seed",
            source,
        )
    return out
