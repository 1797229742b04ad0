"""Volume sources: procedural generators, file readers, the shared datasets, and sampling.

Every source returns a float32 grid indexed ``[z, y, x]`` (x fastest) with values at voxel
centres (DESIGN.md, "Units and conventions"). A source string is ``procedural:NAME``,
``dataset:NAME`` or a file path; generators and readers sit in the registries
:data:`PROCEDURAL` and :data:`READERS`, each declaring the options it accepts.

Orientation: file readers return ``[z, y, x]`` exactly as the file stores it (NIfTI and NRRD
store ``[x, y, z]`` and are transposed); the scene's ``volume.axes`` then says which data
axis becomes which world axis.
"""

from __future__ import annotations

import hashlib
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import Checker, SceneError

from .data import DATA_ENV  # noqa: F401  (re-exported; the datasets live in scenes/data.py)


# --------------------------------------------------------------------------------------------
# Sampling (OpenGL GL_LINEAR + CLAMP_TO_EDGE = Mitsuba gridvolume trilinear + clamp)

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


@dataclass(frozen=True)
class Source:
    """A registered generator or reader and the options it accepts (name → (kind, default))."""

    make: Callable
    options: dict[str, tuple[str, Any]] = field(default_factory=dict)
    description: str = ""


_RES = {"resolution": ("resolution", 64), "seed": ("int", 0)}
PROCEDURAL = {
    "constant": Source(_constant, {**_RES, "value": ("number", 1.0)}, "homogeneous box"),
    "sphere": Source(_sphere, {**_RES, "radius": ("number", 0.8), "value": ("number", 1.0)},
                     "hard-edged sphere (radius in units of the half-extent)"),
    "gaussian": Source(_gaussian, {**_RES, "sigma": ("number", 0.35),
                                   "center": ("vector", [0.0, 0.0, 0.0])}, "Gaussian blob"),
    "shell": Source(_shell, {**_RES, "inner": ("number", 0.5), "outer": ("number", 0.8)},
                    "hollow spherical shell"),
    "step": Source(_step, {**_RES, "axis": ("axis", "x"), "position": ("number", 0.0),
                           "low": ("number", 0.0), "high": ("number", 1.0)},
                   "sharp step along one axis (for edge tests)"),
    "cloud": Source(_cloud, {**_RES, "octaves": ("int", 4), "frequency": ("number", 3.0),
                             "worley": ("number", 0.5), "coverage": ("number", 0.2),
                             "radius": ("number", 0.95)}, "fBm + Worley cloud"),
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


_FILE_OPTS = {"key": ("str", None), "shape": ("shape", None), "dtype": ("str", None),
              "offset": ("int", 0)}
READERS = {
    ".npy": Source(_read_npy, {}, "numpy array [z, y, x]"),
    ".npz": Source(_read_npz, {"key": _FILE_OPTS["key"]}, "numpy archive; volume.key names the array"),
    ".nii": Source(_read_nifti, {}, "NIfTI (nibabel), stored [x, y, z]"),
    ".nii.gz": Source(_read_nifti, {}, "NIfTI (nibabel), stored [x, y, z]"),
    ".nrrd": Source(_read_nrrd, {}, "NRRD (pynrrd), stored [x, y, z]"),
    ".raw": Source(_read_raw, {k: _FILE_OPTS[k] for k in ("shape", "dtype", "offset")},
                   "raw binary; volume.shape [z, y, x] and volume.dtype (numpy) required"),
    ".vol": Source(_read_mitsuba_vol, {}, "Mitsuba binary grid"),
}


def reader_for(path: str) -> tuple[str, Source] | None:
    name = path.lower()
    for ext in sorted(READERS, key=len, reverse=True):
        if name.endswith(ext):
            return ext, READERS[ext]
    return None


# --------------------------------------------------------------------------------------------
# The datasets: registry, cache and fetching live in scenes/data.py

from . import data as _data
from .data import DATASETS, Dataset, data_dir, dataset_path  # noqa: F401  (re-exported)


# --------------------------------------------------------------------------------------------
# Option validation shared by all sources

def check_options(options: dict, given: dict, check: Checker, key: str = "volume") -> dict:
    """Validate a source's options (``options``: name → (kind, default)); fill in defaults."""
    out = {}
    for name, (kind, default) in options.items():
        k = f"{key}.{name}"
        if name not in given:
            out[name] = list(default) if isinstance(default, list) else default
            continue
        v = given[name]
        if kind == "resolution":
            if isinstance(v, int) and not isinstance(v, bool):
                v = [v, v, v]
            if not (isinstance(v, list) and len(v) == 3):
                check.fail(k, f"must be an integer or [x, y, z], got {v!r}")
            out[name] = [check.integer(x, f"{k}[{i}]", lo=1) for i, x in enumerate(v)]
            if np.prod(out[name]) > 1024 ** 3:
                check.fail(k, f"{out[name]} is larger than 1024³ voxels")
        elif kind == "int":
            out[name] = check.integer(v, k, lo=0)
        elif kind == "number":
            out[name] = check.number(v, k)
        elif kind == "vector":
            out[name] = list(check.vector(v, k))
        elif kind == "axis":
            out[name] = check.string(v, k, ["x", "y", "z"])
        elif kind == "str":
            out[name] = check.string(v, k)
        elif kind == "shape":
            if not isinstance(v, list) or len(v) != 3:
                check.fail(k, f"must be [z, y, x], got {v!r}")
            out[name] = [check.integer(x, f"{k}[{i}]", lo=1) for i, x in enumerate(v)]
    if "dtype" in out and out["dtype"] is not None:
        try:
            np.dtype(out["dtype"])
        except TypeError:
            check.fail(f"{key}.dtype", f"not a numpy dtype: {out['dtype']!r}")
    return out


def generate(name: str, options: dict) -> np.ndarray:
    src = PROCEDURAL[name]
    res = tuple(options["resolution"])
    rng = np.random.default_rng(options["seed"])
    return src.make(res, options, rng)


def read(source: str, options: dict, base: Path | None) -> np.ndarray:
    """Raw data of a file or dataset source, ``[z, y, x]``, before axes and normalisation."""
    if source.startswith("dataset:"):
        return _data.read(source.split(":", 1)[1])
    path = Path(source).expanduser()
    if not path.is_absolute() and base is not None:
        path = base / path
    if not path.is_file():
        raise SceneError(f"file {str(path)!r} does not exist", "volume.source")
    ext, reader = reader_for(str(path))
    try:
        return reader.make(path, options)
    except SceneError:
        raise
    except Exception as exc:  # a reader's own parse error, as one line
        raise SceneError(f"cannot read {path}: {exc}", "volume.source") from None
