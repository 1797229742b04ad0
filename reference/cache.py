"""A content-addressed cache of reference renders.

Key: SHA-256 over the classified grids' bytes, everything else in the scene that the
reference sees (extent, medium, light, camera), the mode, spp, seeds, variant and the
Mitsuba version. Entries are EXR files written atomically; each carries a checksum of its
pixel data, verified on read, so a corrupt or truncated entry is re-rendered, never trusted.
Location: ``$VOLUMELIGHT_CACHE``, else ``~/.cache/volumelight``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from scenes import Image, read_exr

CACHE_ENV = "VOLUMELIGHT_CACHE"


def cache_dir() -> Path:
    root = os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "volumelight"
    return Path(root) / "reference"


def pixel_checksum(image: Image) -> str:
    h = hashlib.sha256(image.pixels.tobytes())
    for name in sorted(image.layers):
        h.update(name.encode())
        h.update(image.layers[name].tobytes())
    return h.hexdigest()


def key(grids, scene, settings: dict) -> str:
    h = hashlib.sha256()
    for array in (grids.sigma_t, grids.albedo):
        h.update(np.ascontiguousarray(array).tobytes())
    seen = {k: scene.describe()[k] for k in ("medium", "light", "camera")}
    seen["extent"] = list(scene.volume.extent)
    h.update(json.dumps([seen, settings], sort_keys=True).encode())
    return h.hexdigest()


def get(entry_key: str) -> Image | None:
    path = cache_dir() / f"{entry_key}.exr"
    if not path.is_file():
        return None
    try:
        image = read_exr(path)
    except Exception:
        path.unlink(missing_ok=True)
        return None
    if image.meta.get("checksum") != pixel_checksum(image):
        path.unlink(missing_ok=True)
        return None
    return image


def put(entry_key: str, image: Image) -> Path:
    image.meta["checksum"] = pixel_checksum(image)
    return image.write_exr(cache_dir() / f"{entry_key}.exr")
