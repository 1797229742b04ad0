"""Volume sources and the scalar field they load to: procedural generators, file readers, the
shared datasets, orientation, normalisation, and trilinear sampling.

Every source returns a grid indexed ``[z, y, x]`` (x fastest) with values at voxel centres,
sampled at ``p·N − 0.5`` with clamp-to-edge (OpenGL ``GL_LINEAR`` and Mitsuba's ``gridvolume``
alike). A ``volume.source`` string is parsed once, by :func:`parse`, into a typed source —
:class:`Procedural`, :class:`DatasetFile`, :class:`File` or :class:`Array` — and nothing
downstream sees the string again. Generators and readers sit in the registries
:data:`PROCEDURAL` and :data:`READERS`, each declaring the options it accepts.

Orientation: file readers return ``[z, y, x]`` exactly as the file stores it (NIfTI and NRRD
store ``[x, y, z]`` and are transposed); the scene's ``volume.axes`` then says which data
axis becomes which world axis (:func:`orient`).
"""

from __future__ import annotations

import hashlib
import json
import struct
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import Checker, Field, SceneError

UINT32 = 2 ** 32 - 1


# --------------------------------------------------------------------------------------------
# Sampling (OpenGL GL_LINEAR + CLAMP_TO_EDGE = Mitsuba gridvolume trilinear + clamp)

def brick_extremum(grid: np.ndarray, brick: int, minimum: bool = False) -> np.ndarray:
    """For each brick of ``brick``³ voxels of ``grid`` (``[z, y, x]``, values at voxel centres,
    trilinear + clamp): the maximum (``minimum``: the minimum) over the brick's voxels dilated
    by one voxel on each side, clamped at the grid's edges. A trilinear sample anywhere in the
    brick's region mixes only those voxels, so it lies between the brick's minimum and maximum.
    Shape ``ceil(N / brick)`` per axis, float64."""
    d = np.asarray(grid, dtype=np.float64)
    op = np.minimum if minimum else np.maximum
    for axis in range(3):
        n = d.shape[axis]
        p = np.take(d, np.clip(np.arange(-1, n + 1), 0, n - 1), axis=axis)   # clamp-dilate
        d = op(op(np.take(p, range(0, n), axis=axis), np.take(p, range(1, n + 1), axis=axis)),
               np.take(p, range(2, n + 2), axis=axis))
        nb = -(-n // brick)
        d = np.take(d, np.minimum(np.arange(nb * brick), n - 1), axis=axis)   # pad with edge
        shape = d.shape[:axis] + (nb, brick) + d.shape[axis + 1:]
        d = (d.reshape(shape).min if minimum else d.reshape(shape).max)(axis=axis + 1)
    return d


def sample_trilinear(grid: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Sample ``grid[z, y, x, ...]`` at points ``p[..., 3]`` = (x, y, z) in [0, 1]³.

    Texel centres sit at ``(i + 0.5) / N``; outside them the edge value is held.
    """
    p = np.asarray(p, dtype=np.float64)
    shape = grid.shape[:3]
    idx, frac = [], []
    for axis, n in zip((0, 1, 2), (shape[2], shape[1], shape[0])):
        c = np.clip(p[..., axis] * n - 0.5, 0.0, n - 1.0)
        i0 = np.minimum(np.floor(c).astype(np.int64), max(n - 2, 0))
        idx.append((i0, np.minimum(i0 + 1, n - 1)))
        frac.append(c - i0)
    (x0, x1), (y0, y1), (z0, z1) = idx
    fx, fy, fz = frac
    extra = (None,) * (grid.ndim - 3)
    fx, fy, fz = fx[(...,) + extra], fy[(...,) + extra], fz[(...,) + extra]
    g = grid.astype(np.float64, copy=False)
    c00 = g[z0, y0, x0] * (1 - fx) + g[z0, y0, x1] * fx
    c01 = g[z0, y1, x0] * (1 - fx) + g[z0, y1, x1] * fx
    c10 = g[z1, y0, x0] * (1 - fx) + g[z1, y0, x1] * fx
    c11 = g[z1, y1, x0] * (1 - fx) + g[z1, y1, x1] * fx
    c0 = c00 * (1 - fy) + c01 * fy
    c1 = c10 * (1 - fy) + c11 * fy
    return c0 * (1 - fz) + c1 * fz


def voxel_centres(resolution: tuple[int, int, int]) -> np.ndarray:
    """Voxel-centre positions in [0, 1]³ as an array ``[z, y, x, 3]`` of (x, y, z)."""
    nx, ny, nz = resolution
    x = (np.arange(nx) + 0.5) / nx
    y = (np.arange(ny) + 0.5) / ny
    z = (np.arange(nz) + 0.5) / nz
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    return np.stack([xx, yy, zz], axis=-1)


def upsample(grid: np.ndarray, factor: int) -> np.ndarray:
    """Resample a ``[z, y, x]`` grid at ``factor``× finer voxel centres (trilinear, clamp)."""
    if factor == 1:
        return grid
    nz, ny, nx = grid.shape[:3]
    return sample_trilinear(grid, voxel_centres((nx * factor, ny * factor, nz * factor))
                            ).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Procedural generators: f(resolution (x, y, z), options, rng) -> grid [z, y, x]

def _coords(resolution):
    """Voxel centres in the box's normalised coordinates u ∈ (−1, 1)³: (x, y, z) arrays."""
    c = voxel_centres(resolution) * 2.0 - 1.0
    return c[..., 0], c[..., 1], c[..., 2]


def _constant(res, opt, rng):
    return np.full(res[::-1], opt["value"], dtype=np.float32)


def _sphere(res, opt, rng):
    x, y, z = _coords(res)
    return (np.sqrt(x * x + y * y + z * z) <= opt["radius"]).astype(np.float32) * opt["value"]


def _gaussian(res, opt, rng):
    x, y, z = _coords(res)
    cx, cy, cz = opt["center"]
    r2 = (x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2
    return np.exp(-0.5 * r2 / opt["sigma"] ** 2).astype(np.float32)


def _shell(res, opt, rng):
    x, y, z = _coords(res)
    r = np.sqrt(x * x + y * y + z * z)
    return ((r >= opt["inner"]) & (r <= opt["outer"])).astype(np.float32)


def _step(res, opt, rng):
    x, y, z = _coords(res)
    u = {"x": x, "y": y, "z": z}[opt["axis"]]
    return np.where(u >= opt["position"], opt["high"], opt["low"]).astype(np.float32)


def _value_noise(res, freq, rng):
    """Trilinearly interpolated random lattice of ``freq``³ cells, periodic, in [0, 1]."""
    lattice = rng.random((freq + 1,) * 3)
    lattice[-1, :, :] = lattice[0, :, :]
    lattice[:, -1, :] = lattice[:, 0, :]
    lattice[:, :, -1] = lattice[:, :, 0]
    p = voxel_centres(res)
    # Lattice points sit at i / freq; map so that sample_trilinear's texel centres line up.
    q = (p * freq + 0.5) / (freq + 1)
    return sample_trilinear(lattice, q)


def _worley(res, cells, rng):
    """1 − normalised distance to the nearest of ``cells``³ jittered feature points."""
    g = np.stack(np.meshgrid(*(np.arange(cells),) * 3, indexing="ij"), -1).reshape(-1, 3)
    pts = (g + rng.random(g.shape)) / cells
    p = voxel_centres(res).reshape(-1, 3)
    best = np.full(len(p), np.inf)
    for chunk in np.array_split(pts, max(1, len(pts) // 64)):
        d = np.linalg.norm(p[:, None, :] - chunk[None, :, :], axis=-1).min(axis=1)
        best = np.minimum(best, d)
    w = 1.0 - np.clip(best * cells, 0.0, 1.0)
    return w.reshape(res[::-1])


def _cloud(res, opt, rng):
    """fBm value noise blended with Worley cells, under a spherical envelope, thresholded."""
    f = opt["frequency"]
    fbm, amp, total = 0.0, 1.0, 0.0
    for octave in range(opt["octaves"]):
        fbm = fbm + amp * _value_noise(res, int(f * 2 ** octave), rng)
        total += amp
        amp *= 0.5
    fbm = fbm / total
    worley = _worley(res, max(2, int(f)), rng)
    noise = (1.0 - opt["worley"]) * fbm + opt["worley"] * worley
    x, y, z = _coords(res)
    envelope = np.clip(1.0 - np.sqrt(x * x + y * y + z * z) / opt["radius"], 0.0, 1.0)
    d = np.clip(noise * envelope ** 0.5 - opt["coverage"], 0.0, None)
    return d.astype(np.float32)


def _plume(res, opt, rng):
    """A rising smoke plume: fBm-modulated density in a column that widens and meanders with
    height (y up), thinning toward the top and cut off at the floor of the box."""
    x, y, z = _coords(res)
    t = 0.5 * (y + 1.0)                                   # height in [0, 1]
    phase = rng.uniform(0.0, 2.0 * np.pi, 2)
    cx = opt["drift"] * np.sin(2.0 * np.pi * 1.3 * t + phase[0]) * t
    cz = opt["drift"] * np.cos(2.0 * np.pi * 0.9 * t + phase[1]) * t
    width = opt["radius"] * (0.35 + 0.65 * t ** 0.7)
    column = np.exp(-0.5 * ((x - cx) ** 2 + (z - cz) ** 2) / width ** 2)
    fbm, amp, total = 0.0, 1.0, 0.0
    for octave in range(opt["octaves"]):
        fbm = fbm + amp * _value_noise(res, int(opt["frequency"] * 2 ** octave), rng)
        total += amp
        amp *= 0.5
    noise = (fbm / total - 0.5) / max(float(np.std(fbm / total)), 1e-6)   # zero mean, unit sd
    wisps = np.clip(column + 0.35 * noise - 0.25, 0.0, None) * column
    density = wisps * np.clip(1.15 - t, 0.0, 1.0) * np.clip(8.0 * t, 0.0, 1.0)
    return np.clip(density - opt["coverage"], 0.0, None).astype(np.float32)


@dataclass(frozen=True)
class Loader:
    """A registered generator or reader and the options it accepts (name → Field)."""

    make: Callable
    options: dict[str, Field] = field(default_factory=dict)


def _res(default=64):
    return {"resolution": Field("resolution", default, "voxels: an integer or [x, y, z]"),
            "seed": Field("int", 0, "seed of the generator", lo=0, hi=UINT32)}


def _num(default, lo=-1e6, hi=1e6, doc=""):
    return Field("number", default, doc, lo=lo, hi=hi)


PROCEDURAL = {
    "constant": Loader(_constant, {**_res(), "value": _num(1.0)}),
    "sphere": Loader(_sphere, {**_res(), "radius": _num(0.8, 0.0, 1e3, "in units of the half-extent"),
                               "value": _num(1.0)}),
    "gaussian": Loader(_gaussian, {**_res(), "sigma": _num(0.35, 1e-6, 1e3),
                                   "center": Field("vector", [0.0, 0.0, 0.0], lo=-1e3, hi=1e3)}),
    "shell": Loader(_shell, {**_res(), "inner": _num(0.5, 0.0, 1e3), "outer": _num(0.8, 0.0, 1e3)}),
    "step": Loader(_step, {**_res(), "axis": Field("choice", "x", choices=("x", "y", "z")),
                           "position": _num(0.0), "low": _num(0.0), "high": _num(1.0)}),
    "cloud": Loader(_cloud, {**_res(), "octaves": Field("int", 4, "fBm octaves", lo=1, hi=8),
                             "frequency": _num(3.0, 1.0, 16.0, "base lattice cells across the box"),
                             "worley": _num(0.5, 0.0, 1.0), "coverage": _num(0.2, -1.0, 1.0),
                             "radius": _num(0.95, 1e-3, 1e3)}),
    "plume": Loader(_plume, {**_res(), "octaves": Field("int", 4, "fBm octaves", lo=1, hi=8),
                             "frequency": _num(4.0, 1.0, 16.0, "base lattice cells across the box"),
                             "radius": _num(0.3, 1e-3, 1e3, "column width at the top, half-extents"),
                             "drift": _num(0.25, 0.0, 1.0, "meander of the column's axis"),
                             "coverage": _num(0.02, -1.0, 1.0, "density cut below which air is clear")}),
}


# --------------------------------------------------------------------------------------------
# File readers: f(path, options) -> grid [z, y, x] (any numeric dtype)

def _read_npy(path, opt):
    return np.load(path, allow_pickle=False)


def _read_npz(path, opt):
    with np.load(path, allow_pickle=False) as z:
        key = opt.get("key")
        if key is None:
            if len(z.files) != 1:
                raise SceneError(f"has arrays {z.files}: say which with volume.key", "volume.key",
                                 str(path))
            key = z.files[0]
        if key not in z.files:
            raise SceneError(f"no array {key!r} in {path} (it has {z.files})", "volume.key")
        return z[key]


def _read_nifti(path, opt):
    import nibabel

    return np.asarray(nibabel.load(str(path)).dataobj).transpose(2, 1, 0)  # [x,y,z] → [z,y,x]


def _read_nrrd(path, opt):
    import nrrd

    data, _ = nrrd.read(str(path), index_order="C")  # C order is [z, y, x]
    return data


def _read_raw(path, opt):
    shape, dtype = opt.get("shape"), opt.get("dtype")
    if shape is None or dtype is None:
        raise SceneError("a .raw volume needs volume.shape [z, y, x] and volume.dtype",
                         "volume.shape")
    dt = np.dtype(dtype)
    count = int(np.prod(shape))
    data = np.fromfile(path, dtype=dt, count=count, offset=opt.get("offset", 0))
    if data.size != count:
        raise SceneError(f"file holds {data.size} values of {dt}, shape {shape} needs {count}",
                         "volume.shape")
    return data.reshape(shape)


def _read_mitsuba_vol(path, opt):
    """Mitsuba's binary grid: b'VOL', version 3, encoding 1 (float32), res x y z, channels, bbox."""
    with open(path, "rb") as f:
        head = f.read(48)
        if len(head) < 48 or head[:3] != b"VOL" or head[3] != 3:
            raise SceneError("not a Mitsuba .vol file (version 3)", "volume.source", str(path))
        encoding, nx, ny, nz, channels = struct.unpack("<5i", head[4:24])
        if encoding != 1:
            raise SceneError(f"unsupported .vol encoding {encoding} (only 1 = float32)",
                             "volume.source", str(path))
        data = np.fromfile(f, dtype="<f4", count=nx * ny * nz * channels)
    if data.size != nx * ny * nz * channels:
        raise SceneError("truncated .vol file", "volume.source", str(path))
    grid = data.reshape(nz, ny, nx, channels)
    return grid[..., 0] if channels == 1 else grid


_KEY = {"key": Field("string", None, "which array of the archive")}
READERS = {
    ".npy": Loader(_read_npy),
    ".npz": Loader(_read_npz, _KEY),
    ".nii": Loader(_read_nifti),
    ".nii.gz": Loader(_read_nifti),
    ".nrrd": Loader(_read_nrrd),
    ".raw": Loader(_read_raw, {"shape": Field("shape", None, "[z, y, x]"),
                               "dtype": Field("dtype", None, "a numpy dtype, e.g. '<u2'"),
                               "offset": Field("int", 0, "bytes to skip", lo=0, hi=2 ** 62)}),
    ".vol": Loader(_read_mitsuba_vol),
}


def reader_for(path: str) -> tuple[str, Loader] | None:
    name = path.lower()
    for ext in sorted(READERS, key=len, reverse=True):
        if name.endswith(ext):
            return ext, READERS[ext]
    return None


# --------------------------------------------------------------------------------------------
# The datasets: registry, cache and fetching live in scenes/data.py

from . import data as _data
from .data import DATASETS, dataset_path


# --------------------------------------------------------------------------------------------
# Typed sources: what `volume.source` names, parsed once

class Source:
    """A parsed ``volume.source``: :meth:`raw` loads its data ``[z, y, x]`` (any real dtype),
    :attr:`key` is a stable identity of that data, :meth:`describe` its JSON-safe spec."""

    key: str

    def raw(self) -> np.ndarray:
        raise NotImplementedError

    def describe(self) -> Any:
        return self.key

    def verify(self) -> None:
        """Raise :class:`SceneError` now if the data cannot be found (without loading it)."""


@dataclass(frozen=True)
class Procedural(Source):
    name: str
    options: dict

    @property
    def key(self) -> str:
        return json.dumps([f"procedural:{self.name}", self.options], sort_keys=True)

    def describe(self):
        return f"procedural:{self.name}"

    def raw(self):
        res = tuple(self.options["resolution"])
        return PROCEDURAL[self.name].make(res, self.options, np.random.default_rng(self.options["seed"]))


@dataclass(frozen=True)
class DatasetFile(Source):
    name: str

    @property
    def key(self) -> str:
        return f"dataset:{self.name}"

    def verify(self):
        dataset_path(self.name)

    def raw(self):
        return _data.read(self.name)


@dataclass(frozen=True)
class File(Source):
    path: Path           # as resolved against the scene file's folder
    given: str           # as written in the scene
    options: dict

    @property
    def key(self) -> str:
        return json.dumps([str(self.path), self.options], sort_keys=True)

    def describe(self):
        return self.given

    def verify(self):
        if not self.path.is_file():
            raise SceneError(f"file {str(self.path)!r} does not exist", "volume.source")

    def raw(self):
        self.verify()
        try:
            return reader_for(str(self.path))[1].make(self.path, self.options)
        except SceneError:
            raise
        except Exception as exc:  # a reader's own parse error, as one line
            raise SceneError(f"cannot read {self.path}: {exc}", "volume.source") from None


@dataclass(frozen=True, eq=False)
class Array(Source):
    array: np.ndarray

    @property
    def key(self) -> str:
        return "array:" + hashlib.sha256(np.ascontiguousarray(self.array).tobytes()).hexdigest()

    def raw(self):
        return self.array


def parse_source(v: dict, check: Checker, base: Path | None) -> tuple[Source, list[str]]:
    """The typed source of a ``[volume]`` table, and the option names it consumed."""
    src = v["source"]
    if isinstance(src, np.ndarray):
        return Array(src), []
    src = check.string(src, "volume.source")
    kind, _, name = src.partition(":")
    if kind == "procedural":
        if name not in PROCEDURAL:
            check.fail("volume.source", f"unknown procedural volume {name!r} (known: "
                       f"{', '.join(PROCEDURAL)})")
        loader = PROCEDURAL[name]
    elif kind == "dataset":
        if name not in DATASETS:
            check.fail("volume.source", f"unknown dataset {name!r} (known: {', '.join(DATASETS)})")
        return DatasetFile(name), []
    else:
        found = reader_for(src)
        if found is None:
            check.fail("volume.source", f"unknown file type {src!r} (readable: {', '.join(READERS)})")
        loader = found[1]
    given = {k: v[k] for k in v if k in loader.options}
    options = check_options(loader.options, given, check)
    if kind == "procedural":
        return Procedural(name, options), list(loader.options)
    path = Path(src).expanduser()
    if not path.is_absolute() and base is not None:
        path = base / path
    return File(path, src, options), list(loader.options)


def check_options(options: dict[str, Field], given: dict, check: Checker, key: str = "volume") -> dict:
    """Validate a source's options against its schema; fill in defaults."""
    out = {}
    for name, f in options.items():
        k = f"{key}.{name}"
        if name not in given:
            default = [f.default] * 3 if f.kind == "resolution" else f.default
            out[name] = list(default) if isinstance(default, list) else default
            continue
        v = given[name]
        if f.kind == "resolution":
            if isinstance(v, int) and not isinstance(v, bool):
                v = [v, v, v]
            if not (isinstance(v, list) and len(v) == 3):
                check.fail(k, f"must be an integer or [x, y, z], got {v!r}")
            out[name] = [check.integer(x, f"{k}[{i}]", lo=1, hi=16384) for i, x in enumerate(v)]
            _check_memory(out[name], k, check)
        elif f.kind == "shape":
            if not isinstance(v, list) or len(v) != 3:
                check.fail(k, f"must be [z, y, x], got {v!r}")
            out[name] = [check.integer(x, f"{k}[{i}]", lo=1, hi=16384) for i, x in enumerate(v)]
        elif f.kind == "dtype":
            try:
                dt = np.dtype(check.string(v, k))
            except TypeError:
                check.fail(k, f"not a numpy dtype: {v!r}")
            if dt.kind not in "uif":
                check.fail(k, f"must be an integer or float dtype, got {v!r}")
            out[name] = v
        else:
            out[name] = f.read(check, v, k)
            if f.kind == "vector":
                out[name] = list(out[name])
    return out


BYTES_PER_GENERATED_VOXEL = 64   # float64 coordinates and temporaries while generating


def _check_memory(resolution, key, check):
    voxels = int(np.prod(resolution))
    need = voxels * BYTES_PER_GENERATED_VOXEL
    avail = available_memory()
    if avail is not None and need > 0.5 * avail:
        check.fail(key, f"{resolution} = {voxels:.3g} voxels needs about {need / 2**30:.1f} GiB to "
                   f"generate, more than half of the {avail / 2**30:.1f} GiB available")


def available_memory() -> int | None:
    """MemAvailable from /proc/meminfo, bytes (None where unknown)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def read(source: str, options: dict, base: Path | None = None) -> np.ndarray:
    """Raw data of a source string with its options, ``[z, y, x]``, before axes and
    normalisation (a convenience for scripts and tests)."""
    src, _ = parse_source({"source": source, **options}, Checker(None), base)
    return src.raw()


# --------------------------------------------------------------------------------------------
# The scalar field: a source, oriented and normalised

def orient(raw: np.ndarray, axes: tuple[str, str, str]) -> np.ndarray:
    """Apply ``volume.axes``: world axis x, y, z takes data axis ``axes[i]`` ('-y' flips).

    >>> orient(np.zeros((2, 3, 4)), ("x", "z", "y")).shape   # data z becomes world y
    (3, 2, 4)
    """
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


class GridCache:
    """Loaded grids by volume key, least recently used first out; ``max_entries`` bounds it."""

    def __init__(self, max_entries: int = 4):
        self.max_entries = max_entries
        self._grids: OrderedDict[str, np.ndarray] = OrderedDict()

    def get(self, key: str, load: Callable[[], np.ndarray]) -> np.ndarray:
        if key in self._grids:
            self._grids.move_to_end(key)
            return self._grids[key]
        grid = load()
        grid.setflags(write=False)
        self._grids[key] = grid
        while len(self._grids) > self.max_entries:
            self._grids.popitem(last=False)
        return grid

    def clear(self) -> None:
        self._grids.clear()


#: The process's loaded grids (a scene's ``values`` reads through it).
GRIDS = GridCache()

VOLUME_KEYS = ("source", "extent", "normalize", "axes")


@dataclass(frozen=True)
class Volume:
    """The scalar field: a typed source, and the box [−extent/2, extent/2] it fills."""

    source: Source
    extent: tuple[float, float, float]
    normalize: Any                # "max" | "range" | "none" | (lo, hi)
    axes: tuple[str, str, str]
    origin: str | None            # the scene file, for messages

    @property
    def key(self) -> str:
        """Stable identity of the values this volume loads to."""
        return json.dumps([self.source.key, self.normalize, self.axes], sort_keys=True, default=list)

    def load(self) -> np.ndarray:
        """Normalised float32 grid ``[z, y, x]`` in [0, 1] (through :data:`GRIDS`)."""
        return self._named(lambda: GRIDS.get(self.key, self._load))

    def verify(self) -> None:
        """Fail now, naming the scene file, if the data cannot be found (loads nothing)."""
        self._named(self.source.verify)

    def _named(self, action):
        try:
            return action()
        except SceneError as err:
            raise SceneError(err.problem, err.key or "volume.source",
                             self.origin if err.source == "<dict>" else err.source) from None

    def _load(self) -> np.ndarray:
        raw = np.asarray(self.source.raw())
        if raw.ndim == 4 and raw.shape[-1] == 1:
            raw = raw[..., 0]
        if raw.ndim != 3 or raw.size == 0 or min(raw.shape) < 1:
            raise SceneError(f"must be a non-empty 3D grid [z, y, x], got shape {raw.shape}",
                             "volume.source")
        if not np.issubdtype(raw.dtype, np.number) or np.issubdtype(raw.dtype, np.complexfloating):
            raise SceneError(f"must hold real numbers, got dtype {raw.dtype}", "volume.source")
        with np.errstate(over="ignore", invalid="ignore"):
            data = orient(raw, self.axes).astype(np.float32)
            bad = ~np.isfinite(data)
            if bad.any():
                at = tuple(int(i) for i in np.argwhere(bad)[0])
                raise SceneError(f"non-finite value {data[at]} at voxel [z, y, x] = {list(at)} "
                                 "(as float32)", "volume.source")
            out = normalise(data, self.normalize)
        if not np.isfinite(out).all():
            raise SceneError("normalisation overflows float32 (narrow volume.normalize)",
                             "volume.normalize")
        return out


def parse(v, check: Checker, base: Path | None, source: str | None) -> Volume:
    """The ``[volume]`` table → a :class:`Volume` (validated; the data is loaded on use)."""
    v = check.table(v, "volume")
    if "source" not in v:
        check.fail("volume.source", "is required")
    src, option_names = parse_source(v, check, base)
    check.no_unknown(v, list(VOLUME_KEYS) + option_names, "volume")
    extent = check.vector(v.get("extent", [2.0, 2.0, 2.0]), "volume.extent", lo=1e-6, hi=1e6)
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
    return Volume(src, extent, norm, tuple(axes), source)
