"""The real volume datasets: locating, a download cache, and converters (the registry of public
sources, :data:`DATASETS`, is :mod:`scenes.datasets`; re-exported here).

Each dataset has a *prepared* file, the one the scenes read (``bonsai.nii.gz``,
``chest_ct_lidc2.nrrd``, …), with its SHA-256; and one or more *upstream* files, the public
files it comes from, with theirs. Where the two differ the upstream file is converted here,
by the project's own readers, and the converted grid is checked against the SHA-256 of the
prepared file's array (:attr:`Dataset.array_sha256`), so a fetched dataset reads exactly the
grid that the shared file holds.

Where a dataset is looked for, in order (:func:`dataset_path`):

1. ``$VOLUMELIGHT_DATA`` (a folder of prepared files; ``.ci/run`` points it at
   ``../shared/datasets``);
2. the download cache, ``$VOLUMELIGHT_DATA_CACHE`` or else ``pooch.os_cache("volumelight")/data``
   (``~/.cache/volumelight/data`` on Linux, under ``$XDG_CACHE_HOME`` when that is set).

``volumelight data fetch NAME`` fills the cache: from the upstream sources, or, when
``$VOLUMELIGHT_DATA_URL`` is set, from a mirror that serves the prepared files by their names
(a lab's own copy of ``../shared/datasets`` behind any static web server).
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import readers
from .datasets import CACHE_ENV, DATA_ENV, DATASETS, URL_ENV, Dataset
from .errors import SceneError
from .image import atomic_path, current_umask, pid_prefix, remove, stale_temporaries


class DataError(SceneError):
    """A dataset that cannot be fetched or converted; prints as ``data fetch NAME: problem``."""

    def __init__(self, name: str, problem: str):
        super().__init__(problem, source=f"data fetch {name}".rstrip())


# --------------------------------------------------------------------------------------------
# Where datasets are


def data_dir() -> Path | None:
    value = os.environ.get(DATA_ENV)
    return Path(value).expanduser() if value else None


def cache_dir() -> Path:
    value = os.environ.get(CACHE_ENV)
    if value:
        return Path(value).expanduser()
    import pooch

    return Path(pooch.os_cache("volumelight")) / "data"


def mirror_url() -> str | None:
    """``$VOLUMELIGHT_DATA_URL`` as a folder URL (ending in ``/``), or None where unset;
    :class:`SceneError` naming the variable unless it is an http(s) URL with a host."""
    value = os.environ.get(URL_ENV, "").strip()
    if not value:
        return None
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(value)
        parts.port  # noqa: B018 — parses the port: ValueError if it is not a number
        ok = parts.scheme in ("http", "https") and bool(parts.hostname)
    except ValueError:
        ok = False
    if not ok:
        raise SceneError(
            f"must be the http:// or https:// URL of a mirror folder, got {value!r}",
            source=f"${URL_ENV}",
        )
    return value.rstrip("/") + "/"


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def array_sha256(grid: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(grid).tobytes()).hexdigest()


def read_prepared(path: Path, ds: Dataset) -> np.ndarray:
    """The grid of a dataset's prepared file, read by the reader of its extension.

    Parameters
    ----------
    path : pathlib.Path
        Where the prepared file is (need not be where :func:`dataset_path` looks).
    ds : Dataset
        The registry entry: its ``file`` names the format, its ``key`` the array of an ``.npz``.

    Returns
    -------
    numpy.ndarray
        The grid ``[z, y, x]`` as the file stores it, before ``volume.axes`` and normalisation.
    """
    found = readers.reader_for(ds.file)
    assert found is not None, f"no reader for {ds.file}"  # every registry file has one
    return found[1].make(path, {"key": ds.key})


_verified: dict[tuple[str, int, int], bool] = {}


def check(name: str, path: Path) -> str | None:
    """None if ``path`` holds dataset ``name``, else the problem (once per file version).

    A file is right if its SHA-256 is the prepared file's, or, for a converted dataset, if its
    grid is (dtype, shape and the SHA-256 of its bytes): a converter's container (the NRRD
    header's date) need not match byte for byte.
    """
    ds = DATASETS[name]
    st = path.stat()
    tag = (str(path), st.st_size, st.st_mtime_ns)
    if _verified.get(tag):
        return None
    digest = file_sha256(path)
    ok = digest == ds.sha256
    if not ok and ds.converted:
        try:
            grid = read_prepared(path, ds)
            ok = (
                str(grid.dtype) == ds.dtype
                and tuple(grid.shape) == ds.shape
                and array_sha256(grid) == ds.array_sha256
            )
        except Exception:
            ok = False
    if not ok:
        return (
            f"{path} has SHA-256 {digest[:16]}…, expected {ds.sha256[:16]}… "
            "(wrong or corrupted file)"
        )
    _verified[tag] = True
    return None


def locate(name: str) -> tuple[Path, str] | None:
    """The first place holding the dataset's file, and which (``$VOLUMELIGHT_DATA`` or cache)."""
    ds = DATASETS[name]
    root = data_dir()
    if root is not None and (root / ds.file).is_file():
        return root / ds.file, f"${DATA_ENV}"
    cached = cache_dir() / ds.file
    if cached.is_file():
        return cached, "cache"
    return None


def dataset_path(name: str) -> Path:
    """Path of a dataset, its SHA-256 checked: ``$VOLUMELIGHT_DATA`` first, then the cache."""
    if name not in DATASETS:
        raise SceneError(
            f"unknown dataset {name!r} (known: {', '.join(DATASETS)})", "volume.source"
        )
    found = locate(name)
    if found is None:
        root = data_dir()
        where = f"${DATA_ENV}={root}" if root is not None else f"${DATA_ENV} unset"
        raise SceneError(
            f"dataset {name!r} is not on this machine ({where}, cache "
            f"{cache_dir()}): fetch it with `volumelight data fetch {name}`",
            "volume.source",
        )
    path, _ = found
    problem = check(name, path)
    if problem:
        raise SceneError(f"dataset {name!r}: {problem}", "volume.source")
    return path


def read(name: str) -> np.ndarray:
    """The grid of dataset ``name``, ``[z, y, x]`` as its file stores it."""
    return read_prepared(dataset_path(name), DATASETS[name])


# --------------------------------------------------------------------------------------------
# Converters: upstream files -> the prepared file (read by scenes.readers, written atomically)


def _prepare_vtkjs(folder: Path, out: Path):
    import nrrd

    grid, meta = readers.read_vtkjs_image(folder / "index.json")
    sx, sy, sz = meta["spacing"]
    header = {
        "space": "left-posterior-superior",
        "encoding": "gzip",
        "space directions": np.diag([sx, sy, sz]).astype(float),
        "space origin": np.asarray(meta["origin"], dtype=float),
    }
    with atomic_path(out) as tmp:
        nrrd.write(str(tmp), grid, header, index_order="C")
    return grid


def _prepare_at3d(folder: Path, out: Path):
    grid, meta = readers.read_at3d_sparse(folder / "rico122x106x39.txt")
    with atomic_path(out) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, lwc=grid, spacing_km=np.array(meta["spacing_km"]))
    return grid


def _prepare_openvdb(folder: Path, out: Path):
    grid, meta = readers.read_openvdb_density(folder / "smoke.vdb")
    with atomic_path(out) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, density=grid, spacing=meta["spacing"])
    return grid


CONVERTERS: dict[str, Callable[[Path, Path], np.ndarray]] = {
    "vtkjs": _prepare_vtkjs,
    "at3d": _prepare_at3d,
    "openvdb": _prepare_openvdb,
}


# --------------------------------------------------------------------------------------------
# Fetching (pooch: download to a temporary file, check the SHA-256, then rename)


def _reason(exc: BaseException) -> str:
    """A one-line reason for a failed download: the OS error if there is one."""
    text = str(exc)
    m = re.search(r"\[Errno -?\d+\] [^'\")\]]+", text)
    if m:
        return m.group(0).strip()
    text = " ".join(text.split())
    return text if len(text) <= 200 else text[:200] + "…"


def sweep_downloads(folder: Path) -> None:
    """Remove the download folders (``.download.tmp-<pid>-…``) in ``folder`` that a killed
    fetch left; never those of a live process."""
    for _kind, path in stale_temporaries(folder, "download", ("tmp",)):
        remove(path)


def _download(name: str, url: str, sha256: str, target: Path, progressbar: bool):
    """``url`` into ``target``, through a folder of this process beside it
    (``.download.tmp-<pid>-…``, swept by the next fetch if this one is killed); its SHA-256
    checked before it is renamed into place."""
    target.parent.mkdir(parents=True, exist_ok=True)
    sweep_downloads(target.parent)
    folder = Path(tempfile.mkdtemp(prefix=pid_prefix("download"), dir=target.parent))
    try:
        _retrieve(name, url, sha256, folder / target.name, progressbar)
        os.replace(folder / target.name, target)
    finally:
        remove(folder)
    os.chmod(target, 0o666 & ~current_umask())  # pooch's temporary file is 0600


def _retrieve(name: str, url: str, sha256: str, target: Path, progressbar: bool):
    import pooch
    import requests

    pooch.get_logger().setLevel("WARNING")
    try:
        pooch.retrieve(
            url,
            known_hash=f"sha256:{sha256}",
            fname=target.name,
            path=target.parent,
            downloader=pooch.HTTPDownloader(progressbar=progressbar, timeout=60),
        )
    except ValueError as exc:  # pooch: the downloaded file's hash does not match
        if "hash" not in str(exc).lower():
            raise
        raise DataError(
            name, f"{url} does not have the recorded SHA-256 {sha256[:16]}… (refused; nothing kept)"
        ) from None
    except (requests.exceptions.RequestException, OSError) as exc:
        raise DataError(name, f"cannot download {url}: {_reason(exc)}") from None


def fetch(name: str, *, progressbar: bool = True, log: Callable[[str], None] = print) -> Path:
    """Bring dataset ``name`` into the cache (from the mirror, or upstream and converted)."""
    if name not in DATASETS:
        raise DataError(name, f"unknown dataset (known: {', '.join(DATASETS)})")
    ds = DATASETS[name]
    cache = cache_dir()
    target = cache / ds.file
    if target.is_file() and check(name, target) is None:
        log(f"{name}: already in the cache, {target}")
        return target
    mirror = mirror_url()
    if mirror is not None:
        log(f"{name}: {mirror}{ds.file} -> {target}")
        try:
            _download(name, mirror + ds.file, ds.sha256, target, progressbar)
        except DataError as exc:  # say where the URL came from
            raise DataError(name, f"{exc.problem} (the mirror ${URL_ENV})") from None
        return target
    if ds.conversion is None:  # not ds.converted
        up = ds.upstream[0]
        log(f"{name}: {up.url} -> {target}")
        _download(name, up.url, up.sha256, target, progressbar)
        return target
    if ds.conversion == "openvdb" and readers.openvdb_python() is None:
        raise DataError(name, f"cannot convert {ds.upstream[0].url}: {ds.note}")
    folder = cache / "upstream" / name
    for up in ds.upstream:
        log(f"{name}: {up.url} -> {folder / up.path}")
        _download(name, up.url, up.sha256, folder / up.path, progressbar)
    try:
        grid = CONVERTERS[ds.conversion](folder, target)
    except Exception as exc:
        raise DataError(name, f"cannot convert {folder}: {exc}") from None
    if (str(grid.dtype), tuple(grid.shape), array_sha256(grid)) != (
        ds.dtype,
        ds.shape,
        ds.array_sha256,
    ):
        target.unlink(missing_ok=True)
        raise DataError(
            name,
            f"the grid converted from {folder} is not the recorded one "
            f"({grid.dtype} {grid.shape}; refused)",
        )
    log(f"{name}: converted ({ds.conversion}) -> {target}")
    return target


# --------------------------------------------------------------------------------------------
# What `volumelight data list` prints


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.0f} kB"


def status(name: str) -> str:
    found = locate(name)
    if found is None:
        return "missing"
    path, where = found
    problem = check(name, path)
    return f"{'BAD FILE' if problem else 'present'} ({where}): {path}"


def listing() -> str:
    mirror = mirror_url()
    root = data_dir()
    lines = [
        f"data folder  ${DATA_ENV}: {root if root is not None else '(unset)'}",
        f"cache        {cache_dir()}  (${CACHE_ENV} to change)",
        "fetches from "
        + (
            f"{mirror} (mirror, ${URL_ENV})"
            if mirror
            else f"the upstream sources (${URL_ENV} for a mirror)"
        ),
        "",
    ]
    for name, ds in DATASETS.items():
        lines.append(f"{name:9s} {ds.file:22s} {_size(ds.size):>8s}  {status(name)}")
        lines.append(f"{'':9s} {ds.description}; licence: {ds.licence}")
        for up in ds.upstream:
            lines.append(
                f"{'':9s} upstream: {up.url}  ({_size(up.size)}, sha256 {up.sha256[:12]}…)"
            )
        if ds.conversion == "openvdb":
            python = readers.openvdb_python()
            lines.append(
                f"{'':9s} converter: "
                + (f"OpenVDB via {python}" if python else "NONE on this machine")
            )
        if ds.converted:
            lines.append(f"{'':9s} {ds.note}")
    return "\n".join(lines)
