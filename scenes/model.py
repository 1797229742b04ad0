"""The Scene: one validated description that both renderers read identically.

A scene is a TOML file or the same structure as a Python dict (see README, "Scene files").
:func:`load` is the one door in; :meth:`Scene.with_` returns a modified copy for sweeps.
Nothing outside this package reads TOML or resolves file paths.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import phase as phase_mod
from . import volumes
from .errors import Checker, SceneError
from .transfer import OpticalGrids, Transfer, TransferPoint, classify, lookup_table

LIBRARY_DIR = Path(__file__).with_name("library")
TOP_KEYS = ("name", "description", "volume", "transfer", "medium", "light", "camera",
            "approx", "reference")
VOLUME_KEYS = ("source", "extent", "normalize", "axes")


# --------------------------------------------------------------------------------------------
# Parts of a scene

@dataclass(frozen=True)
class Volume:
    """The scalar field: where it comes from and the box [−extent/2, extent/2] it fills."""

    source: Any                   # "procedural:NAME", "dataset:NAME", a path, or an ndarray
    extent: tuple[float, float, float]
    normalize: Any                # "max" | "range" | "none" | (lo, hi)
    axes: tuple[str, str, str]
    options: dict
    base: Path | None             # folder of the scene file, for relative paths
    origin: str | None            # the scene file, for messages

    @property
    def key(self) -> str:
        """Stable identity of the values this volume loads to."""
        src = self.source
        if isinstance(src, np.ndarray):
            src = "array:" + hashlib.sha256(np.ascontiguousarray(src).tobytes()).hexdigest()
        elif not src.startswith(("procedural:", "dataset:")):
            src = str((self.base / src) if self.base and not Path(src).is_absolute() else src)
        return json.dumps([src, self.normalize, self.axes, self.options], sort_keys=True,
                          default=list)

    def load(self) -> np.ndarray:
        """Normalised float32 grid ``[z, y, x]`` in [0, 1] (cached per :attr:`key`)."""
        key = self.key
        if key in _GRID_CACHE:
            _GRID_CACHE.move_to_end(key)
            return _GRID_CACHE[key]
        try:
            grid = self._load()
        except SceneError as err:
            raise SceneError(err.problem, err.key or "volume.source",
                             self.origin if err.source == "<dict>" else err.source) from None
        grid.setflags(write=False)
        _GRID_CACHE[key] = grid
        while len(_GRID_CACHE) > 4:
            _GRID_CACHE.popitem(last=False)
        return grid

    def _load(self) -> np.ndarray:
        src = self.source
        if isinstance(src, np.ndarray):
            raw = src
        elif src.startswith("procedural:"):
            raw = volumes.generate(src.split(":", 1)[1], self.options)
        else:
            raw = volumes.read(src, self.options, self.base)
        raw = np.asarray(raw)
        if raw.ndim == 4 and raw.shape[-1] == 1:
            raw = raw[..., 0]
        if raw.ndim != 3 or raw.size == 0 or min(raw.shape) < 1:
            raise SceneError(f"must be a non-empty 3D grid [z, y, x], got shape {raw.shape}",
                             "volume.source")
        if not np.issubdtype(raw.dtype, np.number) or np.issubdtype(raw.dtype, np.complexfloating):
            raise SceneError(f"must hold real numbers, got dtype {raw.dtype}", "volume.source")
        raw = orient(raw, self.axes)
        data = raw.astype(np.float32)
        bad = ~np.isfinite(data)
        if bad.any():
            at = tuple(int(i) for i in np.argwhere(bad)[0])
            raise SceneError(f"non-finite value {data[at]} at voxel [z, y, x] = {list(at)}",
                             "volume.source")
        return normalise(data, self.normalize)


_GRID_CACHE: "OrderedDict[str, np.ndarray]" = OrderedDict()


def orient(raw: np.ndarray, axes: tuple[str, str, str]) -> np.ndarray:
    """Apply ``volume.axes``: world axis x, y, z takes data axis ``axes[i]`` ('-y' flips)."""
    perm, flips = [], []
    for out_axis, world in enumerate("zyx"):
        spec = axes["xyz".index(world)]
        perm.append("zyx".index(spec[-1]))
        if spec.startswith("-"):
            flips.append(out_axis)
    out = raw.transpose(perm)
    return np.flip(out, axis=flips) if flips else out


def normalise(data: np.ndarray, how) -> np.ndarray:
    """Map raw values into [0, 1]: ``max`` (v / max), ``range``, ``none``, or a window [lo, hi]."""
    if isinstance(how, (tuple, list)):
        lo, hi = how
        return np.clip((data - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)
    if (data < 0).any():
        at = tuple(int(i) for i in np.argwhere(data < 0)[0])
        raise SceneError(f"negative value {data[at]} at voxel [z, y, x] = {list(at)} (use "
                         "volume.normalize = [lo, hi] to window signed data)", "volume.source")
    if how == "none":
        if data.max() > 1.0:
            raise SceneError(f"values reach {data.max():g} > 1 with normalize = 'none'",
                             "volume.normalize")
        return data
    hi = float(data.max())
    lo = float(data.min()) if how == "range" else 0.0
    if hi <= lo:
        raise SceneError(f"degenerate grid: all values equal {hi:g}, nothing to normalise by "
                         f"{how!r}", "volume.normalize")
    return ((data - lo) / (hi - lo)).astype(np.float32)


@dataclass(frozen=True)
class Medium:
    density_scale: float  # sigma_t = density_scale · extinction(value), per world unit
    phase: Any            # a scenes.phase function


@dataclass(frozen=True)
class Light:
    """``directional``: direction of propagation + irradiance (W/m² on a plane normal to it);
    ``point``: position + intensity (W/sr); ``environment``: uniform radiance (validation only)."""

    type: str
    direction: tuple[float, float, float] | None = None   # unit, of propagation
    position: tuple[float, float, float] | None = None
    irradiance: tuple[float, float, float] | None = None  # directional, RGB
    intensity: tuple[float, float, float] | None = None   # point, RGB W/sr
    radiance: tuple[float, float, float] | None = None    # environment, RGB


@dataclass(frozen=True)
class Camera:
    type: str                                 # perspective | orthographic
    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    resolution: tuple[int, int]               # width, height
    fov: float | None = None                  # vertical, degrees (perspective)
    height: float | None = None               # world-space view height (orthographic)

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
    approx: dict
    reference: dict
    spec: dict             # the validated input, as given (for with_ and to_dict)
    source: str | None     # the scene file, or None for a dict

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, spec: dict, source: str | None = None, base: Path | None = None) -> "Scene":
        check = Checker(source)
        spec = check.table(spec, "")
        check.no_unknown(spec, TOP_KEYS, "")
        for required in ("name", "volume", "transfer", "light", "camera"):
            if required not in spec:
                check.fail(required, "is required")
        name = check.string(spec["name"], "name")
        description = check.string(spec.get("description", ""), "description")
        medium = _medium(spec.get("medium", {}), check)
        return cls(
            name=name,
            description=description,
            volume=_volume(spec["volume"], check, base, source),
            transfer=_transfer(spec["transfer"], check, medium.phase.mean_cosine()),
            medium=medium,
            light=_light(spec["light"], check),
            camera=_camera(spec["camera"], check),
            approx=dict(check.table(spec.get("approx", {}), "approx")),
            reference=dict(check.table(spec.get("reference", {}), "reference")),
            spec=spec,
            source=source,
        )

    def to_dict(self) -> dict:
        return copy.deepcopy(self.spec)

    def with_(self, overrides: dict | None = None, **kw) -> "Scene":
        """A new, validated Scene with dotted-key overrides: ``with_({"medium.phase.g": 0.3})``."""
        spec = self.to_dict()
        for dotted, value in {**(overrides or {}), **kw}.items():
            node = spec
            parts = dotted.split(".")
            for part in parts[:-1]:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise SceneError(f"cannot override inside a non-table", dotted, self.source)
            node[parts[-1]] = copy.deepcopy(value)
        return Scene.from_dict(spec, self.source, self.volume.base)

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
        """The spec as JSON-safe data (arrays replaced by their hash), for output metadata."""
        spec = self.to_dict()
        if isinstance(spec["volume"].get("source"), np.ndarray):
            spec["volume"]["source"] = json.loads(self.volume.key)[0]
        return spec

    def hash(self) -> str:
        """SHA-256 of the scene description and its volume's identity."""
        blob = json.dumps([self.describe(), self.volume.key], sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# Section parsers

def _volume(v, check: Checker, base, source) -> Volume:
    v = check.table(v, "volume")
    if "source" not in v:
        check.fail("volume.source", "is required")
    src = v["source"]
    if isinstance(src, np.ndarray):
        allowed = {}
    else:
        src = check.string(src, "volume.source")
        if src.startswith("procedural:"):
            name = src.split(":", 1)[1]
            if name not in volumes.PROCEDURAL:
                check.fail("volume.source", f"unknown procedural volume {name!r} (known: "
                           f"{', '.join(volumes.PROCEDURAL)})")
            allowed = volumes.PROCEDURAL[name].options
        elif src.startswith("dataset:"):
            name = src.split(":", 1)[1]
            if name not in volumes.DATASETS:
                check.fail("volume.source", f"unknown dataset {name!r} (known: "
                           f"{', '.join(volumes.DATASETS)})")
            allowed = {}
        else:
            found = volumes.reader_for(src)
            if found is None:
                check.fail("volume.source", f"unknown file type {src!r} (readable: "
                           f"{', '.join(volumes.READERS)})")
            allowed = found[1].options
    check.no_unknown(v, list(VOLUME_KEYS) + list(allowed), "volume")
    options = volumes.check_options(allowed, {k: v[k] for k in v if k in allowed}, check)
    extent = check.vector(v.get("extent", [2.0, 2.0, 2.0]), "volume.extent", lo=0.0,
                          lo_open=True)
    norm = v.get("normalize", "max")
    if isinstance(norm, list):
        lo, hi = check.vector(norm, "volume.normalize", 2)
        if hi <= lo:
            check.fail("volume.normalize", f"window [lo, hi] needs hi > lo, got {norm!r}")
        norm = (lo, hi)
    else:
        check.string(norm, "volume.normalize", ["max", "range", "none"])
    axes = v.get("axes", ["x", "y", "z"])
    if (not isinstance(axes, list) or len(axes) != 3
            or not all(isinstance(a, str) and a.lstrip("-") in ("x", "y", "z") and len(a) <= 2
                       for a in axes)
            or sorted(a[-1] for a in axes) != ["x", "y", "z"]):
        check.fail("volume.axes", f"must be a permutation of ['x', 'y', 'z'], each optionally "
                   f"negated like '-y', got {axes!r}")
    return Volume(src, extent, norm, tuple(axes), options, base, source)


def _transfer(t, check: Checker, mean_cosine: float) -> Transfer:
    t = check.table(t, "transfer")
    check.no_unknown(t, ["classification", "points", "supersample"], "transfer")
    cls = check.string(t.get("classification", "pre"), "transfer.classification", ["pre", "post"])
    supersample = check.integer(t.get("supersample", 2), "transfer.supersample", lo=1)
    pts = t.get("points")
    if not isinstance(pts, list) or not pts:
        check.fail("transfer.points", "must be a non-empty list of points")
    points = []
    for i, p in enumerate(pts):
        key = f"transfer.points[{i}]"
        p = check.table(p, key)
        check.no_unknown(p, ["value", "extinction", "albedo", "indirect", "surface"], key)
        for required in ("value", "extinction", "albedo"):
            if required not in p:
                check.fail(f"{key}.{required}", "is required")
        albedo = check.vector(p["albedo"], f"{key}.albedo", lo=0.0, hi=1.0, scalar_ok=True)
        if "indirect" in p:
            indirect = check.vector(p["indirect"], f"{key}.indirect", lo=0.0, scalar_ok=True)
        else:
            indirect = tuple(diffusion_attenuation(a, mean_cosine) for a in albedo)
        points.append(TransferPoint(
            value=check.number(p["value"], f"{key}.value", lo=0.0, hi=1.0),
            extinction=check.number(p["extinction"], f"{key}.extinction", lo=0.0),
            albedo=albedo,
            indirect=indirect,
            surface=check.number(p.get("surface", 0.0), f"{key}.surface", lo=0.0, hi=1.0),
        ))
    for i in range(1, len(points)):
        if points[i].value <= points[i - 1].value:
            check.fail(f"transfer.points[{i}].value", "values must increase strictly")
    return Transfer(tuple(points), cls, supersample)


def diffusion_attenuation(albedo: float, mean_cosine: float) -> float:
    """Default τᵢ: σ_tr/σt = √(3 (1 − ϖ)(1 − g ϖ)), the diffusion approximation's effective
    attenuation in units of σt (clamped to 1)."""
    return min(1.0, math.sqrt(3.0 * (1.0 - albedo) * (1.0 - mean_cosine * albedo)))


def _medium(m, check: Checker) -> Medium:
    m = check.table(m, "medium")
    check.no_unknown(m, ["density_scale", "phase"], "medium")
    return Medium(
        density_scale=check.number(m.get("density_scale", 1.0), "medium.density_scale", lo=0.0,
                                   lo_open=True),
        phase=phase_mod.from_spec(m.get("phase"), check),
    )


def _light(li, check: Checker) -> Light:
    li = check.table(li, "light")
    kind = check.string(li.get("type", "directional"), "light.type",
                        ["directional", "point", "environment"])
    if kind == "directional":
        check.no_unknown(li, ["type", "direction", "irradiance"], "light")
        if "direction" not in li:
            check.fail("light.direction", "is required for a directional light")
        d = np.array(check.vector(li["direction"], "light.direction", nonzero=True))
        return Light(kind, direction=tuple(float(x) for x in d / np.linalg.norm(d)),
                     irradiance=check.vector(li.get("irradiance", 1.0), "light.irradiance",
                                             lo=0.0, scalar_ok=True))
    if kind == "point":
        check.no_unknown(li, ["type", "position", "intensity"], "light")
        if "position" not in li:
            check.fail("light.position", "is required for a point light")
        return Light(kind, position=check.vector(li["position"], "light.position"),
                     intensity=check.vector(li.get("intensity", 1.0), "light.intensity",
                                            lo=0.0, scalar_ok=True))
    check.no_unknown(li, ["type", "radiance"], "light")
    return Light(kind, radiance=check.vector(li.get("radiance", 1.0), "light.radiance", lo=0.0,
                                             scalar_ok=True))


def _camera(c, check: Checker) -> Camera:
    c = check.table(c, "camera")
    kind = check.string(c.get("type", "perspective"), "camera.type",
                        ["perspective", "orthographic"])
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
    resolution = tuple(check.integer(r, f"camera.resolution[{i}]", lo=1) for i, r in enumerate(res))
    if kind == "perspective":
        fov = check.number(c["fov"], "camera.fov", lo=0.0, hi=180.0, lo_open=True, hi_open=True)
        return Camera(kind, origin, target, up, resolution, fov=fov)
    height = check.number(c["height"], "camera.height", lo=0.0, lo_open=True)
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


def load(scene: "str | Path | dict | Scene") -> Scene:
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
        raise SceneError(f"no such scene file or built-in scene (built-in: {known})",
                         source=text)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}", source=str(path)) from None
    except OSError as exc:
        raise SceneError(f"cannot read: {exc.strerror}", source=str(path)) from None
    return Scene.from_dict(data, str(path), path.parent)
