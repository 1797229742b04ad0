"""Typed volume sources: what a ``volume.source`` names, parsed once.

A ``volume.source`` string (or array) becomes, the moment it is read (:func:`parse_source`),
one of :class:`Procedural` (``procedural:NAME``, :data:`scenes.procedural.PROCEDURAL`),
:class:`DatasetFile` (``dataset:NAME``, :data:`scenes.data.DATASETS`), :class:`File` (a
path, read by :data:`scenes.readers.READERS`) or :class:`Array` (a numpy array in a dict
scene); nothing downstream sees the string again. Each source's options are checked against
its schema (:func:`check_options`), and a generated grid must fit in memory
(:func:`available_memory`).
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import data as _data
from .data import DATASETS, dataset_path
from .errors import Checker, Field, SceneError
from .procedural import PROCEDURAL
from .readers import READERS, reader_for


class Source:
    """A parsed ``volume.source``: :meth:`raw` loads its data ``[z, y, x]`` (any real dtype),
    :attr:`key` is a stable identity of that data, :meth:`describe` its JSON-safe spec."""

    @property
    def key(self) -> str:
        """A stable identity of the data (the cache key of :data:`scenes.volumes.GRIDS`)."""
        raise NotImplementedError

    def raw(self) -> np.ndarray:
        """The data ``[z, y, x]`` (any real dtype), before ``volume.axes`` and normalisation."""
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
        return PROCEDURAL[self.name].make(
            res, self.options, np.random.default_rng(self.options["seed"])
        )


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
    path: Path  # as resolved against the scene file's folder
    given: str  # as written in the scene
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
        found = reader_for(str(self.path))
        if found is None:  # parse_source makes a File only for a readable extension
            raise SceneError(f"unknown file type {self.given!r}", "volume.source")
        try:
            return found[1].make(self.path, self.options)
        except SceneError:
            raise
        except Exception as exc:  # a reader's own parse error, as one line
            raise SceneError(f"cannot read {self.path}: {exc}", "volume.source") from None


@dataclass(frozen=True, eq=False)
class Array(Source):
    """An in-memory grid. It holds a read-only copy, so its key — a SHA-256 of the bytes, about
    0.1 s for 256³ float32 — is computed once, and no later change to the caller's array can
    leave a stale key behind."""

    array: np.ndarray

    def __post_init__(self):
        held = np.array(self.array, copy=True)
        held.flags.writeable = False
        object.__setattr__(self, "array", held)

    @functools.cached_property
    def key(self) -> str:
        return "array:" + hashlib.sha256(np.ascontiguousarray(self.array).tobytes()).hexdigest()

    def raw(self):
        return self.array


def parse_source(v: dict, check: Checker, base: Path | None) -> tuple[Source, list[str]]:
    """The typed source of a ``[volume]`` table, and the option names it consumed.

    Parameters
    ----------
    v : dict
        The ``[volume]`` table: ``source`` (``procedural:NAME``, ``dataset:NAME``, a file path
        or a numpy array) and the options of that source, beside the table's other keys.
    check : Checker
        Reads and fails with the scene's file named.
    base : pathlib.Path or None
        The folder a relative file path is resolved against (the scene file's).

    Returns
    -------
    source : Source
        A :class:`Procedural`, :class:`DatasetFile`, :class:`File` or :class:`Array`, its
        options validated and defaulted (no data is loaded).
    option_names : list of str
        The keys of ``v`` that belong to the source's schema.

    Raises
    ------
    SceneError
        An unknown generator, dataset or file type, or a bad option (naming ``volume.KEY``).
    """
    src = v["source"]
    if isinstance(src, np.ndarray):
        return Array(src), []
    src = check.string(src, "volume.source")
    kind, _, name = src.partition(":")
    if kind == "procedural":
        if name not in PROCEDURAL:
            check.fail(
                "volume.source",
                f"unknown procedural volume {name!r} (known: {', '.join(PROCEDURAL)})",
            )
        loader = PROCEDURAL[name]
    elif kind == "dataset":
        if name not in DATASETS:
            check.fail("volume.source", f"unknown dataset {name!r} (known: {', '.join(DATASETS)})")
        return DatasetFile(name), []
    else:
        found = reader_for(src)
        if found is None:
            check.fail(
                "volume.source", f"unknown file type {src!r} (readable: {', '.join(READERS)})"
            )
        loader = found[1]
    given = {k: v[k] for k in v if k in loader.options}
    options = check_options(loader.options, given, check)
    if kind == "procedural":
        return Procedural(name, options), list(loader.options)
    path = Path(src).expanduser()
    if not path.is_absolute() and base is not None:
        path = base / path
    return File(path, src, options), list(loader.options)


def check_options(
    options: dict[str, Field], given: dict, check: Checker, key: str = "volume"
) -> dict:
    """Validate a source's options against its schema and fill in the defaults.

    Parameters
    ----------
    options : dict of str to Field
        The schema (a :class:`~scenes.errors.Loader`'s ``options``).
    given : dict
        The options the scene sets (a subset of the schema's names).
    check : Checker
        Reads and fails, naming ``KEY.NAME``.
    key : str, optional
        The table the options sit in, for messages.

    Returns
    -------
    dict
        Every option of the schema: ``resolution`` as ``[x, y, z]`` voxels, ``shape`` as
        ``[z, y, x]``, vectors as lists, the rest as read by their :class:`Field`.

    Raises
    ------
    SceneError
        A bad value, or a resolution whose generation would not fit in memory.
    """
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


BYTES_PER_GENERATED_VOXEL = 64  # float64 coordinates and temporaries while generating


def _check_memory(resolution, key, check):
    voxels = int(np.prod(resolution))
    need = voxels * BYTES_PER_GENERATED_VOXEL
    avail = available_memory()
    if avail is not None and need > 0.5 * avail:
        check.fail(
            key,
            f"{resolution} = {voxels:.3g} voxels needs about {need / 2**30:.1f} GiB to "
            f"generate, more than half of the {avail / 2**30:.1f} GiB available",
        )


def available_memory() -> int | None:
    """The memory available to a new allocation, as the kernel estimates it.

    The renderers size their grids and buffers against it too.

    Returns
    -------
    int or None
        ``MemAvailable`` from ``/proc/meminfo``, bytes; None where it is unknown (not Linux).
    """
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def read(source: str, options: dict, base: Path | None = None) -> np.ndarray:
    """The raw data of a source string with its options (a convenience for scripts and tests).

    Parameters
    ----------
    source : str
        What ``volume.source`` would say: ``procedural:NAME``, ``dataset:NAME`` or a path.
    options : dict
        The source's options (``resolution``, ``seed``, ``key``, ``shape``, …).
    base : pathlib.Path, optional
        The folder a relative path is resolved against.

    Returns
    -------
    numpy.ndarray
        The grid ``[z, y, x]`` in the source's own dtype, before ``volume.axes`` and
        normalisation.

    Examples
    --------
    >>> read("procedural:constant", {"resolution": [3, 2, 1], "value": 0.5}).shape
    (1, 2, 3)
    """
    src, _ = parse_source({"source": source, **options}, Checker(None), base)
    return src.raw()
