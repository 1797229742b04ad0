"""The Scene: one validated description that both renderers read identically.

A scene is a TOML file or the same structure as a Python dict (see README, "Scene files").
:func:`load` is the one door in; :meth:`Scene.with_` returns a modified copy for sweeps.
Scene files are read here (:func:`read_toml`) and presets in :mod:`scenes.settings`; the
renderers (``approx/``, ``reference/``) never read TOML or resolve file paths. Outside this
package only the CLI touches TOML: ``reports/cli.py`` parses each ``--set KEY=VALUE`` value as
a TOML literal, and ``volumelight fit`` (``reports/fit.py``) writes presets.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import phase as phase_mod
from . import settings as settings_mod
from . import transfer as transfer_mod
from . import volumes
from .errors import Checker, SceneError
from .transfer import OpticalGrids, Transfer, classify, lookup_table
from .volumes import Volume

LIBRARY_DIR = Path(__file__).with_name("library")
TOP_KEYS = (
    "name",
    "description",
    "volume",
    "transfer",
    "medium",
    "light",
    "camera",
    "approx",
    "reference",
)
MAX_RESOLUTION = 16384  # pixels per side (GL_MAX_TEXTURE_SIZE of common GL drivers)
MAX_DESCRIPTION = 1000  # characters: copied into every output's metadata
MAX_TOML_BYTES = 1 << 20
#: The largest optical depth across the box (σt_max × its largest side): bounded work.
MAX_OPTICAL_DEPTH = 1e4


# --------------------------------------------------------------------------------------------
# Parts of a scene (the volume and the transfer function parse in their own modules)


def rotate(v, axis, degrees: float) -> np.ndarray:
    """``v`` (3,) turned by ``degrees`` about ``axis`` (through the origin, right-handed:
    counter-clockwise seen from the axis's tip), by Rodrigues' formula.

    >>> rotate([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 90.0).round(12).tolist()
    [0.0, 0.0, -1.0]
    """
    v = np.asarray(v, dtype=np.float64)
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    a = math.radians(degrees)
    return v * math.cos(a) + np.cross(k, v) * math.sin(a) + k * (k @ v) * (1.0 - math.cos(a))


@dataclass(frozen=True)
class Medium:
    density_scale: float  # sigma_t = density_scale · extinction(value), per world unit
    phase: Any  # a scenes.phase function


@dataclass(frozen=True)
class Light:
    """``directional``: direction of propagation + irradiance (W/m² on a plane normal to it);
    ``point``: position + intensity (W/sr); ``environment``: uniform radiance (validation only)."""

    type: str
    direction: tuple[float, float, float] | None = None  # unit, of propagation
    position: tuple[float, float, float] | None = None
    irradiance: tuple[float, float, float] | None = None  # directional, RGB
    intensity: tuple[float, float, float] | None = None  # point, RGB W/sr
    radiance: tuple[float, float, float] | None = None  # environment, RGB


@dataclass(frozen=True)
class Camera:
    type: str  # perspective | orthographic
    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    resolution: tuple[int, int]  # width, height
    fov: float | None = None  # vertical, degrees (perspective)
    height: float | None = None  # world-space view height (orthographic)

    @property
    def forward(self) -> np.ndarray:
        f = np.subtract(self.target, self.origin)
        return f / np.linalg.norm(f)

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) orthonormal, right-handed image axes: +x right, +y up."""
        f = self.forward
        r = np.cross(f, self.up)
        r /= np.linalg.norm(r)
        return r, np.cross(r, f), f

    def turned(self, degrees: float) -> Camera:
        """This camera orbited by ``degrees`` about the axis through its target along its up
        vector (:func:`rotate`): the same target, distance and up, the origin moved."""
        offset = np.subtract(self.origin, self.target)
        x, y, z = np.asarray(self.target, dtype=np.float64) + rotate(offset, self.up, degrees)
        return replace(self, origin=(float(x), float(y), float(z)))

    def starts_inside(self, extent) -> bool | None:
        """Where the camera's rays start against the box of size ``extent`` centred at the
        origin (the boundary counts as inside): True all inside, False all outside, None
        both — an orthographic image rectangle that cuts the box's boundary. A perspective
        camera's rays all start at its origin."""
        half = 0.5 * np.asarray(extent, dtype=np.float64)
        o = np.asarray(self.origin, dtype=np.float64)
        if self.type == "perspective":
            return bool(np.all(np.abs(o) <= half))
        r, u, f = self.basis()
        width, height = self.resolution
        hh = 0.5 * float(self.height or 0.0)
        hw = hh * width / height
        corners = np.array([o + a * hw * r + b * hh * u for a in (-1, 1) for b in (-1, 1)])
        if np.all(np.abs(corners) <= half):
            return True
        # Separating axes of a rectangle and a box: the box's axes, the rectangle's normal,
        # and the cross products of the box's axes with the rectangle's edges.
        axes = [*np.eye(3), f] + [np.cross(e, v) for e in np.eye(3) for v in (r, u)]
        for a in axes:
            if np.linalg.norm(a) < 1e-9:
                continue
            p = corners @ a
            radius = float(np.abs(a) @ half)
            if p.min() > radius or p.max() < -radius:
                return False
        return None


# --------------------------------------------------------------------------------------------
# The Scene


@dataclass(frozen=True)
class Scene:
    name: str
    description: str
    volume: Volume
    transfer: Transfer
    medium: Medium
    light: Light
    camera: Camera
    approx: dict  # a FrozenTable: validated at load, read-only
    reference: dict  # a FrozenTable
    spec: dict  # the validated input, as given (for with_ and to_dict)
    source: str | None  # the scene file, or None for a dict
    base: Path | None = None  # its folder, against which relative volume paths resolve

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, spec: dict, source: str | None = None, base: Path | None = None) -> Scene:
        check = Checker(source)
        spec = check.table(spec, "")
        check.no_unknown(spec, TOP_KEYS, "")
        for required in ("name", "volume", "transfer", "light", "camera"):
            if required not in spec:
                check.fail(required, "is required")
        name = check.string(spec["name"], "name")
        if not 0 < len(name) <= 200 or any(c in name for c in "/\\\0"):
            check.fail("name", "must be 1 to 200 characters without '/', '\\' or NUL")
        description = check.string(spec.get("description", ""), "description")
        if len(description) > MAX_DESCRIPTION:
            check.fail(
                "description",
                f"must be at most {MAX_DESCRIPTION} characters (it is copied "
                f"into every output), got {len(description)}",
            )
        medium = _medium(spec.get("medium", {}), check)
        volume = volumes.parse(spec["volume"], check, base, source)
        transfer = transfer_mod.parse(spec["transfer"], check, medium.phase.mean_cosine())
        _check_work(volume, transfer, medium, check)
        return cls(
            name=name,
            description=description,
            volume=volume,
            transfer=transfer,
            medium=medium,
            light=_light(spec["light"], check),
            camera=_camera(spec["camera"], check),
            approx=settings_mod.FrozenTable(
                settings_mod.validate(
                    settings_mod.APPROX, spec.get("approx", {}), source, "approx."
                )
            ),
            reference=settings_mod.FrozenTable(
                settings_mod.validate(
                    settings_mod.REFERENCE, spec.get("reference", {}), source, "reference."
                )
            ),
            spec=spec,
            source=source,
            base=base,
        )

    def to_dict(self) -> dict:
        return copy.deepcopy(self.spec)

    def with_(self, overrides: dict | None = None, **kw) -> Scene:
        """A new, validated Scene with dotted-key overrides: ``with_({"medium.phase.g": 0.3})``."""
        spec = self.to_dict()
        for dotted, value in {**(overrides or {}), **kw}.items():
            node = spec
            parts = dotted.split(".")
            for part in parts[:-1]:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise SceneError("cannot override inside a non-table", dotted, self.source)
            node[parts[-1]] = copy.deepcopy(value)
        return Scene.from_dict(spec, self.source, self.base)

    def turned(self, degrees: float) -> Scene:
        """The scene seen from its camera orbited by ``degrees`` (:meth:`Camera.turned`)."""
        return self.with_({"camera.origin": list(self.camera.turned(degrees).origin)})

    # -- derived data -----------------------------------------------------------------------
    @property
    def values(self) -> np.ndarray:
        """The normalised scalar grid ``[z, y, x]``."""
        return self.volume.load()

    def optical(self) -> OpticalGrids:
        """Classified grids for the reference (pre, or supersampled post)."""
        return classify(self.values, self.transfer, self.medium.density_scale)

    def table(self, size: int = 4096) -> np.ndarray:
        return lookup_table(self.transfer, size)

    def describe(self) -> dict:
        """The spec as JSON-safe data (an array source replaced by its hash), for metadata."""
        spec = self.to_dict()
        spec["volume"]["source"] = self.volume.source.describe()
        return spec

    def hash(self) -> str:
        """SHA-256 of the scene description and its volume's identity."""
        blob = json.dumps([self.describe(), self.volume.key], sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# Section parsers


def _medium(m, check: Checker) -> Medium:
    m = check.table(m, "medium")
    check.no_unknown(m, ["density_scale", "phase"], "medium")
    return Medium(
        density_scale=check.number(
            m.get("density_scale", 1.0), "medium.density_scale", lo=0.0, lo_open=True, hi=1e6
        ),
        phase=phase_mod.from_spec(m.get("phase"), check),
    )


def _check_work(volume, transfer, medium, check: Checker) -> None:
    """Bound the work a render may take: the optical depth of the densest σt across the box's
    largest side, σt_max × max(extent), at most :data:`MAX_OPTICAL_DEPTH` (a path tracer takes
    about that many null collisions per ray through the box; the library's densest scene,
    ``bonsai``, has 160)."""
    sigma = max(p.extinction for p in transfer.points) * medium.density_scale
    depth = sigma * max(volume.extent)
    if depth > MAX_OPTICAL_DEPTH:
        check.fail(
            "medium.density_scale",
            f"with the transfer's largest extinction (× density_scale: σt = {sigma:g}) the "
            f"box's largest side (volume.extent) is {depth:g} mean free paths across, more "
            f"than {MAX_OPTICAL_DEPTH:g}: a render would take that many collisions per ray",
        )


def _light(li, check: Checker) -> Light:
    li = check.table(li, "light")
    kind = check.string(
        li.get("type", "directional"), "light.type", ["directional", "point", "environment"]
    )
    if kind == "directional":
        check.no_unknown(li, ["type", "direction", "irradiance"], "light")
        if "direction" not in li:
            check.fail("light.direction", "is required for a directional light")
        d = np.array(check.vector(li["direction"], "light.direction", nonzero=True))
        x, y, z = d / np.linalg.norm(d)
        return Light(
            kind,
            direction=(float(x), float(y), float(z)),
            irradiance=check.vector(
                li.get("irradiance", 1.0), "light.irradiance", lo=0.0, scalar_ok=True
            ),
        )
    if kind == "point":
        check.no_unknown(li, ["type", "position", "intensity"], "light")
        if "position" not in li:
            check.fail("light.position", "is required for a point light")
        return Light(
            kind,
            position=check.vector(li["position"], "light.position"),
            intensity=check.vector(
                li.get("intensity", 1.0), "light.intensity", lo=0.0, scalar_ok=True
            ),
        )
    check.no_unknown(li, ["type", "radiance"], "light")
    return Light(
        kind,
        radiance=check.vector(li.get("radiance", 1.0), "light.radiance", lo=0.0, scalar_ok=True),
    )


def _camera(c, check: Checker) -> Camera:
    c = check.table(c, "camera")
    kind = check.string(
        c.get("type", "perspective"), "camera.type", ["perspective", "orthographic"]
    )
    lens = "fov" if kind == "perspective" else "height"
    check.no_unknown(c, ["type", "origin", "target", "up", "resolution", lens], "camera")
    for required in ("origin", "target", "resolution", lens):
        if required not in c:
            check.fail(f"camera.{required}", f"is required for a {kind} camera")
    origin = check.vector(c["origin"], "camera.origin")
    target = check.vector(c.get("target"), "camera.target")
    if np.linalg.norm(np.subtract(target, origin)) < 1e-9:
        check.fail("camera.target", "must differ from camera.origin")
    up = check.vector(c.get("up", [0.0, 1.0, 0.0]), "camera.up", nonzero=True)
    f = np.subtract(target, origin)
    if np.linalg.norm(np.cross(f / np.linalg.norm(f), np.divide(up, np.linalg.norm(up)))) < 1e-6:
        check.fail("camera.up", "must not be parallel to the view direction")
    res = c["resolution"]
    if not isinstance(res, list) or len(res) != 2:
        check.fail("camera.resolution", f"must be [width, height], got {res!r}")
    resolution = (
        check.integer(res[0], "camera.resolution[0]", lo=1, hi=MAX_RESOLUTION),
        check.integer(res[1], "camera.resolution[1]", lo=1, hi=MAX_RESOLUTION),
    )
    if kind == "perspective":
        fov = check.number(c["fov"], "camera.fov", lo=1e-3, hi=180.0, hi_open=True)
        return Camera(kind, origin, target, up, resolution, fov=fov)
    height = check.number(c["height"], "camera.height", lo=1e-6)
    return Camera(kind, origin, target, up, resolution, height=height)


# --------------------------------------------------------------------------------------------
# The one door in


def library() -> dict[str, tuple[Path, str]]:
    """Built-in scenes: name → (TOML path, one-line description)."""
    out = {}
    for path in sorted(LIBRARY_DIR.glob("*.toml")):
        with open(path, "rb") as f:
            data = tomllib.load(f)
        out[path.stem] = (path, data.get("description", ""))
    return out


def load(scene: str | Path | dict | Scene) -> Scene:
    """A validated Scene from a built-in name, a ``.toml`` path, a dict, or a Scene."""
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, dict):
        return Scene.from_dict(scene)
    text = str(scene)
    path = Path(text).expanduser()
    if not path.suffix and "/" not in text and (LIBRARY_DIR / f"{text}.toml").is_file():
        path = LIBRARY_DIR / f"{text}.toml"
    if not path.is_file():
        known = ", ".join(library())
        raise SceneError(f"no such scene file or built-in scene (built-in: {known})", source=text)
    return Scene.from_dict(read_toml(path), str(path), path.parent)


def read_toml(path: Path) -> dict:
    """A TOML file as a dict: UTF-8 (a byte-order mark is allowed), at most 1 MiB; every
    failure is one :class:`SceneError` line naming the file."""
    try:
        with open(path, "rb") as f:
            blob = f.read(MAX_TOML_BYTES + 1)
    except OSError as exc:
        raise SceneError(f"cannot read: {exc.strerror}", source=str(path)) from None
    if len(blob) > MAX_TOML_BYTES:
        raise SceneError(
            f"larger than {MAX_TOML_BYTES >> 20} MiB: not a scene file", source=str(path)
        )
    try:
        text = blob.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SceneError(
            f"not UTF-8 text (byte {exc.start}: {blob[exc.start : exc.start + 1]!r}); "
            "save the scene file as UTF-8",
            source=str(path),
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}", source=str(path)) from None
    except RecursionError:
        raise SceneError("not valid TOML: nested too deeply", source=str(path)) from None
