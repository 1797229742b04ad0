"""A content-addressed cache of reference renders.

Key: SHA-256 over the classified grids' bytes, everything else in the scene that the
reference sees (extent, the validated medium, light and camera — not the raw spec, whose
``[medium]`` table is optional), the mode, spp, seeds, ``rr_depth``, the integrator that
ran (``integrator="auto"`` resolved: ``vl_volpath`` with 8³ brick majorants on a JIT variant,
``volpath`` on ``scalar_rgb``) with its filled-in options, the variant and the Mitsuba
version.
Entries are EXR files written atomically; each carries a checksum over its key, its
metadata and its pixel data, verified on read, so an edited, truncated or corrupt entry —
or one copied over another key — is re-rendered, never trusted.

A hit's metadata is rebuilt from the request: :func:`get` takes the request's own meta
(``expected_meta``) and returns the stored meta updated with it, so an entry shared by two
scenes with the same optics never reports the first scene's name, transfer function or hash.
Identity fields the two both hold (:data:`IDENTITY`) must agree, else the entry is rejected.

Location: ``$VOLUMELIGHT_CACHE``, else ``~/.cache/volumelight``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

from scenes import Image, read_exr
from scenes.image import json_default as _json_default

CACHE_ENV = "VOLUMELIGHT_CACHE"
CHECKSUM = "checksum"
IDENTITY = (
    "renderer",
    "mode",
    "max_depth",
    "spp",
    "spp_per_seed",
    "seeds",
    "rr_depth",
    "variant",
    "mitsuba",
    "cache_key",
)


class CacheError(Exception):
    """The cache location is unusable (one line naming it and why)."""


def cache_dir() -> Path:
    root = os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "volumelight"
    return Path(root) / "reference"


def check_dir() -> Path:
    """The cache folder, created if needed; :class:`CacheError` if it cannot be."""
    folder = cache_dir()
    where = f"${CACHE_ENV}={os.environ[CACHE_ENV]}" if os.environ.get(CACHE_ENV) else "the cache"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        culprit = next((p for p in [folder, *folder.parents] if p.exists()), folder)
        why = (
            "is not a folder"
            if culprit.exists() and not culprit.is_dir()
            else (err.strerror or str(err))
        )
        raise CacheError(f"{where}: cannot use {culprit} as the reference cache: {why}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CacheError(f"{where}: {folder} is not writable")
    return folder


def _canonical(meta: dict) -> str:
    return json.dumps(meta, sort_keys=True, default=_json_default, allow_nan=True)


def checksum(entry_key: str, image: Image) -> str:
    """SHA-256 over the key, the metadata (less the checksum itself) and every pixel layer."""
    h = hashlib.sha256(entry_key.encode())
    meta = json.loads(_canonical({k: v for k, v in image.meta.items() if k != CHECKSUM}))
    h.update(_canonical(meta).encode())
    h.update(image.pixels.tobytes())
    for name in sorted(image.layers):
        h.update(name.encode())
        h.update(image.layers[name].tobytes())
    return h.hexdigest()


def _seen(scene) -> dict:
    """What the reference sees of a scene beyond its grids, from the validated objects."""
    light = {k: v for k, v in dataclasses.asdict(scene.light).items() if v is not None}
    camera = {k: v for k, v in dataclasses.asdict(scene.camera).items() if v is not None}
    return {
        "medium": {
            "density_scale": float(scene.medium.density_scale),
            "phase": scene.medium.phase.spec(),
        },
        "light": light,
        "camera": camera,
        "extent": list(scene.volume.extent),
    }


def key(grids, scene, settings: dict) -> str:
    h = hashlib.sha256()
    for array in (grids.sigma_t, grids.albedo):
        h.update(np.ascontiguousarray(array).tobytes())
    h.update(json.dumps([_seen(scene), settings], sort_keys=True, default=_json_default).encode())
    return h.hexdigest()


@contextlib.contextmanager
def _quiet_stderr():
    """Silence the OpenEXR library's own messages on file descriptor 2 (it prints raw C++
    errors for a damaged file); Python's sys.stderr is untouched."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _reject(path: Path, why: str):
    print(f"volumelight: corrupt cache entry {path.name} ({why}), re-rendering", file=sys.stderr)
    path.unlink(missing_ok=True)


def get(entry_key: str, expected_meta: dict | None = None) -> Image | None:
    """The cached image for ``entry_key``, or None (absent, or rejected and removed).

    Its metadata is the stored one updated with ``expected_meta`` (the request's own meta:
    scene, scene_hash, classification …) and ``cache = "hit"``; an entry whose stored
    :data:`IDENTITY` fields disagree with ``expected_meta`` is rejected."""
    path = cache_dir() / f"{entry_key}.exr"
    if not path.is_file():
        return None
    try:
        with _quiet_stderr():
            image = read_exr(path)
    except Exception as err:  # noqa: BLE001 - any damage means re-render
        _reject(path, f"unreadable: {type(err).__name__}")
        return None
    if image.meta.get(CHECKSUM) != checksum(entry_key, image):
        _reject(path, "checksum mismatch")
        return None
    expected = json.loads(_canonical(expected_meta or {}))
    for name in IDENTITY:
        if name in expected and name in image.meta and expected[name] != image.meta[name]:
            _reject(path, f"{name} is {image.meta[name]!r}, the request's {expected[name]!r}")
            return None
    meta = {k: v for k, v in image.meta.items() if k != CHECKSUM}
    image.meta = {**meta, **(expected_meta or {}), "cache": "hit"}
    return image


def put(entry_key: str, image: Image) -> Path:
    """Store ``image`` under ``entry_key`` (atomically), its checksum over key, meta and
    pixels; the caller's image is not modified."""
    meta = {k: v for k, v in image.meta.items() if k != CHECKSUM}
    stored = Image(image.pixels, meta, image.layers)
    stored.meta[CHECKSUM] = checksum(entry_key, stored)
    try:
        return stored.write_exr(check_dir() / f"{entry_key}.exr")
    except CacheError:
        raise
    except OSError as err:
        raise CacheError(
            f"cannot write the cache entry {cache_dir() / entry_key}.exr: {err.strerror or err}"
        ) from None


def keep(entry_key: str, image: Image) -> bool:
    """:func:`put`, where a cache that cannot be written (a full disk, a read-only folder)
    costs the entry and one line on stderr, never the render: False then."""
    try:
        put(entry_key, image)
    except CacheError as err:
        print(f"volumelight: {err}; the render is kept, not cached", file=sys.stderr)
        return False
    return True
