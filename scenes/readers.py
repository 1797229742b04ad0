"""Volume file formats: the readers behind a ``volume.source`` path, and the converters of the
datasets' upstream formats.

A reader is ``make(path, options) -> grid`` in the registry :data:`READERS` (by file
extension, with the options it accepts); it returns the grid ``[z, y, x]`` exactly as the
file stores it, in the file's own dtype (NIfTI and NRRD store ``[x, y, z]`` and are
transposed here); the scene's ``volume.axes`` is applied later
(:func:`scenes.volumes.orient`). The converters (:func:`read_vtkjs_image`,
:func:`read_at3d_sparse`, :func:`read_openvdb_density`) read the public formats the datasets
come from (:mod:`scenes.data` writes the prepared files from them).

This module is a leaf: of the project it imports only :mod:`scenes.errors`.
"""

from __future__ import annotations

import gzip
import json
import os
import struct
import sys
import tempfile
from pathlib import Path

import numpy as np

from .errors import Field, Loader, SceneError

OPENVDB_PYTHON_ENV = "VOLUMELIGHT_OPENVDB_PYTHON"  # a Python that can import pyopenvdb


# --------------------------------------------------------------------------------------------
# File readers: f(path, options) -> grid [z, y, x] (any numeric dtype)


def _read_npy(path, opt):
    return np.load(path, allow_pickle=False)


def _read_npz(path, opt):
    with np.load(path, allow_pickle=False) as z:
        key = opt.get("key")
        if key is None:
            if len(z.files) != 1:
                raise SceneError(
                    f"has arrays {z.files}: say which with volume.key", "volume.key", str(path)
                )
            key = z.files[0]
        if key not in z.files:
            raise SceneError(f"no array {key!r} in {path} (it has {z.files})", "volume.key")
        return z[key]


def _read_nifti(path, opt):
    import nibabel

    image = nibabel.load(str(path))
    return np.asarray(image.dataobj).transpose(2, 1, 0)  # type: ignore[attr-defined]  # [x,y,z] → [z,y,x]


def _read_nrrd(path, opt):
    import nrrd

    data, _ = nrrd.read(str(path), index_order="C")  # C order is [z, y, x]
    return data


def _read_raw(path, opt):
    shape, dtype = opt.get("shape"), opt.get("dtype")
    if shape is None or dtype is None:
        raise SceneError(
            "a .raw volume needs volume.shape [z, y, x] and volume.dtype", "volume.shape"
        )
    dt = np.dtype(dtype)
    count = int(np.prod(shape))
    offset = opt.get("offset", 0)
    size = os.path.getsize(path)
    if size != offset + count * dt.itemsize:  # never truncated, never padded, in silence
        raise SceneError(
            f"file is {size} bytes; shape {list(shape)} of {dt} at offset {offset} is "
            f"{offset + count * dt.itemsize} (the size must match exactly)",
            "volume.shape",
        )
    data = np.fromfile(path, dtype=dt, count=count, offset=offset)
    if data.size != count:
        raise SceneError(
            f"file holds {data.size} values of {dt}, shape {shape} needs {count}", "volume.shape"
        )
    return data.reshape(shape)


def _read_mitsuba_vol(path, opt):
    """Mitsuba's binary grid: b'VOL', version 3, encoding 1 (float32), res x y z, channels, bbox."""
    with open(path, "rb") as f:
        head = f.read(48)
        if len(head) < 48 or head[:3] != b"VOL" or head[3] != 3:
            raise SceneError("not a Mitsuba .vol file (version 3)", "volume.source", str(path))
        encoding, nx, ny, nz, channels = struct.unpack("<5i", head[4:24])
        if encoding != 1:
            raise SceneError(
                f"unsupported .vol encoding {encoding} (only 1 = float32)",
                "volume.source",
                str(path),
            )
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
    ".raw": Loader(
        _read_raw,
        {
            "shape": Field("shape", None, "[z, y, x]"),
            "dtype": Field("dtype", None, "a numpy dtype, e.g. '<u2'"),
            "offset": Field("int", 0, "bytes to skip", lo=0, hi=2**62),
        },
    ),
    ".vol": Loader(_read_mitsuba_vol),
}


def reader_for(path: str) -> tuple[str, Loader] | None:
    """The reader of a file, by its extension (the longest registered one that matches).

    Parameters
    ----------
    path : str
        A file name or path; case is ignored.

    Returns
    -------
    tuple of (str, Loader) or None
        The matched extension and its entry of :data:`READERS`, or None where no reader fits.

    Examples
    --------
    >>> reader_for("data/CT.nii.gz")[0]
    '.nii.gz'
    >>> reader_for("notes.txt") is None
    True
    """
    name = path.lower()
    for ext in sorted(READERS, key=len, reverse=True):
        if name.endswith(ext):
            return ext, READERS[ext]
    return None


# --------------------------------------------------------------------------------------------
# Converters: the datasets' upstream formats -> grid

_VTK_TYPES = {
    "Int8Array": "i1",
    "Uint8Array": "u1",
    "Int16Array": "i2",
    "Uint16Array": "u2",
    "Int32Array": "i4",
    "Uint32Array": "u4",
    "Float32Array": "f4",
    "Float64Array": "f8",
}


def read_vtkjs_image(index_json: Path) -> tuple[np.ndarray, dict]:
    """A vtk-js HttpDataSet ``vtkImageData`` (``NAME.vti/index.json`` + ``data/ID[.gz]``).

    This is what vtk-js's ``Data/volume/*.vti`` folders hold (not VTK's XML format): the
    scalars array is raw little-endian values in ``basepath/id``, gzipped as ``id.gz``, x
    fastest over ``extent``.

    Parameters
    ----------
    index_json : pathlib.Path
        The folder's ``index.json``.

    Returns
    -------
    grid : numpy.ndarray
        ``[z, y, x]`` in the array's own dtype (native byte order), values unchanged.
    meta : dict
        ``{"spacing": (sx, sy, sz), "origin": (ox, oy, oz)}`` in the file's unit (mm for CT).

    Raises
    ------
    ValueError
        Not a single-component ``vtkImageData``, or a missing or mis-sized array file.
    """
    meta = json.loads(Path(index_json).read_text())
    if meta.get("vtkClass") != "vtkImageData":
        raise ValueError(f"{index_json}: vtkClass {meta.get('vtkClass')!r}, not vtkImageData")
    arrays = meta.get("pointData", {}).get("arrays", [])
    if not arrays:
        raise ValueError(f"{index_json}: no point data arrays")
    arr = arrays[0]["data"]
    if arr.get("numberOfComponents", 1) != 1:
        raise ValueError(f"{index_json}: {arr['numberOfComponents']} components, expected 1")
    ref = arr["ref"]
    base = Path(index_json).parent / ref.get("basepath", "")
    blob = base / ref["id"]
    if blob.is_file():
        raw = blob.read_bytes()
    elif blob.with_name(blob.name + ".gz").is_file():
        raw = gzip.decompress(blob.with_name(blob.name + ".gz").read_bytes())
    else:
        raise ValueError(f"{index_json}: array file {blob}(.gz) is missing")
    order = "<" if ref.get("encode", "LittleEndian") == "LittleEndian" else ">"
    dtype = np.dtype(order + _VTK_TYPES[arr["dataType"]])
    e = meta["extent"]
    nx, ny, nz = e[1] - e[0] + 1, e[3] - e[2] + 1, e[5] - e[4] + 1
    grid = np.frombuffer(raw, dtype=dtype)
    if grid.size != nx * ny * nz or arr.get("size", grid.size) != grid.size:
        raise ValueError(f"{blob}: {grid.size} values, extent {e} needs {nx * ny * nz}")
    return grid.reshape(nz, ny, nx).astype(dtype.newbyteorder("="), copy=False), {
        "spacing": tuple(meta.get("spacing", (1, 1, 1))),
        "origin": tuple(meta.get("origin", (0, 0, 0))),
    }


def read_at3d_sparse(path: Path) -> tuple[np.ndarray, dict]:
    """AT3D's sparse LES text (``at3d.util.load_from_csv``), LWC densified to ``[z, y, x]``.

    Lines: a comment; ``nx,ny,nz``; ``dx,dy`` [km]; the ``nz`` altitude levels [km]; column
    names (``i,j,k,lwc,reff`` or ``x,y,z,lwc,reff``); then one row per cloudy voxel, its
    first three columns the 0-based indices (AT3D puts row ``i, j, k`` at ``data[i, j, k]``).
    Empty voxels (NaN in AT3D) are 0 here.

    Parameters
    ----------
    path : pathlib.Path
        The text file (e.g. ``rico122x106x39.txt``).

    Returns
    -------
    grid : numpy.ndarray
        float32 liquid water content ``[z, y, x]``, g/m³.
    meta : dict
        ``{"spacing_km": (dz, dy, dx), "levels_km": altitudes}``, km.

    Raises
    ------
    ValueError
        Not an AT3D LES text file, or an index outside the grid.
    """

    def fields(line):
        return [t for t in line.split("#", 1)[0].replace(",", " ").split()]

    with open(path) as f:
        lines = f.read().splitlines()
    nx, ny, nz = (int(t) for t in fields(lines[1])[:3])
    dx, dy = (float(t) for t in fields(lines[2])[:2])
    levels = np.array([float(t) for t in fields(lines[3])], dtype=np.float64)
    names = [t.strip().lower() for t in fields(lines[4])]
    if "lwc" not in names or len(levels) != nz:
        raise ValueError(
            f"{path}: not an AT3D LES text file (columns {names}, "
            f"{len(levels)} levels for nz = {nz})"
        )
    rows = np.loadtxt(lines[5:], delimiter=",", ndmin=2)
    i, j, k = (rows[:, c].astype(np.int64) for c in range(3))
    if len(rows) and (
        i.min() < 0 or j.min() < 0 or k.min() < 0 or i.max() >= nx or j.max() >= ny or k.max() >= nz
    ):
        raise ValueError(f"{path}: an index lies outside {nx}×{ny}×{nz}")
    grid = np.zeros((nz, ny, nx), dtype=np.float32)
    grid[k, j, i] = rows[:, names.index("lwc")]
    dz = float(levels[1] - levels[0]) if nz > 1 else 0.0
    return grid, {"spacing_km": (dz, dy, dx), "levels_km": levels}


# Run in that interpreter: pyopenvdb builds (Debian's python3-openvdb) are compiled against
# their own numpy, and importing one into this process can crash it (numpy 1.x vs 2.x ABI).
_VDB_SCRIPT = """
import sys, numpy as np
try:
    import openvdb as vdb
except ImportError:
    import pyopenvdb as vdb
grid = vdb.readAll(sys.argv[1])[0][0]
(x0, y0, z0), (x1, y1, z1) = grid.evalActiveVoxelBoundingBox()
dense = np.zeros((x1 - x0 + 1, y1 - y0 + 1, z1 - z0 + 1), dtype=np.float32)
grid.copyToArray(dense, ijk=(x0, y0, z0))
np.save(sys.argv[2], np.ascontiguousarray(dense.transpose(2, 1, 0)))
np.save(sys.argv[3], np.array(grid.transform.voxelSize(), dtype=np.float64)[::-1].copy())
"""


def openvdb_python() -> str | None:
    """An interpreter that imports OpenVDB's Python module.

    Tried in order: ``$VOLUMELIGHT_OPENVDB_PYTHON``, this one, the system
    ``/usr/bin/python3`` (Debian's ``python3-openvdb``), then ``python3`` on the ``PATH``.

    Returns
    -------
    str or None
        The first that imports ``openvdb`` or ``pyopenvdb``; None where none does.
    """
    import shutil
    import subprocess

    candidates = [
        os.environ.get(OPENVDB_PYTHON_ENV),
        sys.executable,
        "/usr/bin/python3",
        shutil.which("python3"),
    ]
    for exe in dict.fromkeys(c for c in candidates if c):
        try:
            r = subprocess.run(
                [exe, "-c", "try:\n import openvdb\nexcept ImportError:\n import pyopenvdb"],
                capture_output=True,
                timeout=60,
            )
        except (OSError, subprocess.TimeoutExpired):
            continue
        if r.returncode == 0:
            return exe
    return None


def read_openvdb_density(path: Path, python: str | None = None) -> tuple[np.ndarray, dict]:
    """The first grid of an OpenVDB file, densified over its active voxels' bounding box.

    OpenVDB's own reader does the work, in :func:`openvdb_python`'s interpreter (a separate
    process: its numpy ABI need not be this one's).

    Parameters
    ----------
    path : pathlib.Path
        The ``.vdb`` file.
    python : str, optional
        The interpreter to run; default :func:`openvdb_python`.

    Returns
    -------
    grid : numpy.ndarray
        float32 ``[z, y, x]`` over the active voxels' bounding box, in the grid's own unit.
    meta : dict
        ``{"spacing": (dz, dy, dx)}``, the voxel size in world units.

    Raises
    ------
    ImportError
        No interpreter with OpenVDB's module.
    ValueError
        That interpreter could not read the file.
    """
    import subprocess

    python = python or openvdb_python()
    if python is None:
        raise ImportError(
            "no Python with OpenVDB's module (pyopenvdb); install Debian's "
            f"python3-openvdb or set ${OPENVDB_PYTHON_ENV}"
        )
    with tempfile.TemporaryDirectory() as tmp:
        grid_npy, spacing_npy = Path(tmp) / "grid.npy", Path(tmp) / "spacing.npy"
        r = subprocess.run(
            [python, "-c", _VDB_SCRIPT, str(path), str(grid_npy), str(spacing_npy)],
            capture_output=True,
            text=True,
            timeout=600,
        )
        if r.returncode != 0:
            last = (r.stderr.strip().splitlines() or [f"exit code {r.returncode}"])[-1]
            raise ValueError(f"{python} could not read {path}: {last}")
        return np.load(grid_npy), {"spacing": np.load(spacing_npy)}
