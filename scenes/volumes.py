"""The scalar field of a scene: a typed source, oriented and normalised, and the cache of
loaded grids.

Every source returns a grid indexed ``[z, y, x]`` (x fastest) with values at voxel centres,
sampled at ``p·N − 0.5`` with clamp-to-edge (OpenGL ``GL_LINEAR`` and Mitsuba's ``gridvolume``
alike; :mod:`scenes.sampling`). The ``[volume]`` table is parsed once, by :func:`parse`, into a
:class:`Volume` whose source is typed (:mod:`scenes.sources`); generators and readers sit in
:data:`scenes.procedural.PROCEDURAL` and :data:`scenes.readers.READERS`.

Orientation: file readers return ``[z, y, x]`` exactly as the file stores it (NIfTI and NRRD
store ``[x, y, z]`` and are transposed); the scene's ``volume.axes`` then says which data
axis becomes which world axis (:func:`orient`).
"""

from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import Checker, SceneError
from .sources import Source, parse_source

# --------------------------------------------------------------------------------------------
# The scalar field: a source, oriented and normalised


def orient(raw: np.ndarray, axes: tuple[str, str, str]) -> np.ndarray:
    """Apply ``volume.axes``: world axis x, y, z takes data axis ``axes[i]`` ('-y' flips).

    Parameters
    ----------
    raw : numpy.ndarray
        A grid ``[z, y, x]`` as its file stores it (data axes).
    axes : tuple of str
        For world x, y and z in turn, the data axis it takes: ``"x"``, ``"y"`` or ``"z"``,
        ``"-"`` in front to reverse it (docs/DESIGN.md, "Units and conventions": +y is up).

    Returns
    -------
    numpy.ndarray
        A view ``[z, y, x]`` in world axes (no copy).

    Examples
    --------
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
    return np.flip(out, axis=tuple(flips)) if flips else out


def normalise(data: np.ndarray, how) -> np.ndarray:
    """Map raw values into [0, 1], the domain of the transfer function.

    Parameters
    ----------
    data : numpy.ndarray
        Finite float32 values in the data's own unit.
    how : str or tuple of float
        ``"max"`` (v / max; values must be ≥ 0), ``"range"`` ((v − min) / (max − min)),
        ``"none"`` (values must already lie in [0, 1]) or a window ``(lo, hi)``, clipped.

    Returns
    -------
    numpy.ndarray
        float32 values in [0, 1] (``data`` itself for ``"none"``).

    Raises
    ------
    SceneError
        Negative values without a window, values above 1 with ``"none"``, or a constant grid.

    Examples
    --------
    >>> normalise(np.array([0.0, 1.0, 4.0]), "max").tolist()
    [0.0, 0.25, 1.0]
    >>> normalise(np.array([-1.0, 0.0, 3.0]), (0.0, 2.0)).tolist()
    [0.0, 0.0, 1.0]
    """
    if isinstance(how, (tuple, list)):
        lo, hi = how
        return np.clip((data - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)
    if (data < 0).any():
        at = tuple(int(i) for i in np.argwhere(data < 0)[0])
        raise SceneError(
            f"negative value {data[at]} at voxel [z, y, x] = {list(at)} (use "
            "volume.normalize = [lo, hi] to window signed data)",
            "volume.source",
        )
    if how == "none":
        if data.max() > 1.0:
            raise SceneError(
                f"values reach {data.max():g} > 1 with normalize = 'none'", "volume.normalize"
            )
        return data
    hi = float(data.max())
    lo = float(data.min()) if how == "range" else 0.0
    if hi <= lo:
        raise SceneError(
            f"degenerate grid: all values equal {hi:g}, nothing to normalise by {how!r}",
            "volume.normalize",
        )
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
    normalize: Any  # "max" | "range" | "none" | (lo, hi)
    axes: tuple[str, str, str]
    origin: str | None  # the scene file, for messages

    @property
    def key(self) -> str:
        """Stable identity of the values this volume loads to."""
        return json.dumps(
            [self.source.key, self.normalize, self.axes], sort_keys=True, default=list
        )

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
            raise SceneError(
                err.problem,
                err.key or "volume.source",
                self.origin if err.source == "<dict>" else err.source,
            ) from None

    def _load(self) -> np.ndarray:
        raw = np.asarray(self.source.raw())
        if raw.ndim == 4 and raw.shape[-1] == 1:
            raw = raw[..., 0]
        if raw.ndim != 3 or raw.size == 0 or min(raw.shape) < 1:
            raise SceneError(
                f"must be a non-empty 3D grid [z, y, x], got shape {raw.shape}", "volume.source"
            )
        if not np.issubdtype(raw.dtype, np.number) or np.issubdtype(raw.dtype, np.complexfloating):
            raise SceneError(f"must hold real numbers, got dtype {raw.dtype}", "volume.source")
        with np.errstate(over="ignore", invalid="ignore"):
            data = orient(raw, self.axes).astype(np.float32)
            bad = ~np.isfinite(data)
            if bad.any():
                at = tuple(int(i) for i in np.argwhere(bad)[0])
                raise SceneError(
                    f"non-finite value {data[at]} at voxel [z, y, x] = {list(at)} (as float32)",
                    "volume.source",
                )
            out = normalise(data, self.normalize)
        if not np.isfinite(out).all():
            raise SceneError(
                "normalisation overflows float32 (narrow volume.normalize)", "volume.normalize"
            )
        return out


def parse(v, check: Checker, base: Path | None, source: str | None) -> Volume:
    """The ``[volume]`` table → a :class:`Volume` (validated; the data is loaded on use).

    Parameters
    ----------
    v : dict
        The ``[volume]`` table: ``source`` and its options, ``extent`` (world units, x y z),
        ``normalize`` and ``axes``.
    check : Checker
        Reads and fails, naming ``volume.KEY``.
    base : pathlib.Path or None
        The folder relative file paths are resolved against (the scene file's).
    source : str or None
        The scene file, kept for messages raised when the data is loaded.

    Returns
    -------
    Volume
        Its source typed by :func:`scenes.sources.parse_source`; nothing is loaded yet.
    """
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
    if (
        not isinstance(axes, list)
        or len(axes) != 3
        or not all(
            isinstance(a, str) and a.lstrip("-") in ("x", "y", "z") and len(a) <= 2 for a in axes
        )
        or sorted(a[-1] for a in axes) != ["x", "y", "z"]
    ):
        check.fail(
            "volume.axes",
            f"must be a permutation of ['x', 'y', 'z'], each optionally "
            f"negated like '-y', got {axes!r}",
        )
    return Volume(src, extent, norm, tuple(axes), source)
