"""Images: linear float32 RGB radiance ``(H, W, 3)``, pixel (0, 0) top-left, plus metadata.

Written as OpenEXR float32 (ZIP) with ``meta`` as a JSON string in the header attribute
``volumelight``; extra layers (such as the reference's per-pixel standard error
``stderr``) travel as further channel groups. PNG previews (exposure, tonemap, sRGB
encoding) are for eyes only and never replace the data.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

META_ATTRIBUTE = "volumelight"


@dataclass
class Image:
    pixels: np.ndarray  # (H, W, 3) float32 linear RGB radiance
    meta: dict = field(default_factory=dict)
    layers: dict = field(default_factory=dict)  # name -> (H, W, 3) float32

    def __post_init__(self):
        self.pixels = np.ascontiguousarray(self.pixels, dtype=np.float32)
        if self.pixels.ndim != 3 or self.pixels.shape[2] != 3:
            raise ValueError(f"Image pixels must be (H, W, 3), got {self.pixels.shape}")
        self.layers = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in self.layers.items()}

    def __repr__(self) -> str:
        h, w = self.pixels.shape[:2]
        what = " ".join(str(self.meta[k]) for k in ("renderer", "mode") if k in self.meta)
        if "settings" in self.meta and "mode" in self.meta["settings"]:
            what += f" {self.meta['settings']['mode']}"
        layers = f", layers {', '.join(self.layers)}" if self.layers else ""
        return f"Image({w}×{h}{', ' + what.strip() if what.strip() else ''}{layers})"

    @property
    def stderr(self) -> np.ndarray | None:
        """Per-pixel standard error of the mean, where the renderer estimated it."""
        return self.layers.get("stderr")

    def write_exr(self, path: str | Path) -> Path:
        """Write atomically (temporary file, then rename); return the path."""
        import OpenEXR

        path = Path(path)
        header = {
            "compression": OpenEXR.ZIP_COMPRESSION,
            "type": OpenEXR.scanlineimage,
            META_ATTRIBUTE: json.dumps(self.meta, sort_keys=True, default=json_default),
        }
        channels = {"RGB": self.pixels, **self.layers}
        with atomic_path(path) as tmp:
            try:
                OpenEXR.File(header, channels).write(str(tmp))
            except RuntimeError as err:  # OpenEXR's I/O errors, e.g. "No space left on device"
                raise OSError(f"cannot write the EXR: {err}") from None
        return path

    def save_png(self, path: str | Path, exposure: float = 0.0, tonemap: str = "reinhard") -> Path:
        """An 8-bit sRGB preview: ``2^exposure`` scale, tonemap, sRGB encoding."""
        import matplotlib.image

        path = Path(path)
        with atomic_path(path) as tmp:
            matplotlib.image.imsave(str(tmp), preview(self.pixels, exposure, tonemap), format="png")
        return path

    def _repr_png_(self) -> bytes:
        """Notebooks show an Image as its exposure-normalised PNG preview (:func:`auto_exposure`,
        Reinhard, sRGB)."""
        import io

        import matplotlib.image

        buffer = io.BytesIO()
        matplotlib.image.imsave(
            buffer, preview(self.pixels, auto_exposure(self.pixels)), format="png"
        )
        return buffer.getvalue()


def read_exr(path: str | Path) -> Image:
    import OpenEXR

    f = OpenEXR.File(str(path))
    channels = f.channels()
    if "RGB" not in channels:
        raise ValueError(f"{path}: no RGB channels")
    meta_text = f.header().get(META_ATTRIBUTE)
    meta = json.loads(meta_text) if meta_text else {}
    layers = {k: np.array(c.pixels, dtype=np.float32) for k, c in channels.items() if k != "RGB"}
    return Image(np.array(channels["RGB"].pixels, dtype=np.float32), meta, layers)


TONEMAPS = {
    "clip": lambda x: np.clip(x, 0.0, 1.0),
    "reinhard": lambda x: x / (1.0 + x),
    # Narkowicz's fit of the ACES filmic curve.
    "aces": lambda x: np.clip(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0),
}


LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 / linear sRGB


def auto_exposure(pixels: np.ndarray, percentile: float = 99.0, target: float = 0.8) -> float:
    """The exposure (stops) that scales the ``percentile``-th luminance percentile of the linear
    pixels to ``target`` before the tonemap (0 for an image with no light), within ±10 stops."""
    lum = np.maximum(np.asarray(pixels, dtype=np.float64), 0.0) @ LUMINANCE
    level = float(np.percentile(lum, percentile)) if lum.size else 0.0
    if not np.isfinite(level) or level <= 0.0:
        level = float(lum.max()) if lum.size and np.isfinite(lum.max()) else 0.0
    return float(np.clip(np.log2(target / level), -10.0, 10.0)) if level > 0.0 else 0.0


MAX_EXPOSURE = 64.0  # stops: 2^64 scales any float32 radiance to a finite float64


def check_exposure(exposure, key: str = "exposure") -> float:
    """``exposure`` in stops as a float: finite and within ±:data:`MAX_EXPOSURE`, else a
    :class:`~scenes.errors.SettingsError` naming ``key``."""
    from .errors import SettingsError

    if isinstance(exposure, bool) or not isinstance(exposure, (int, float, np.number)):
        raise SettingsError(f"must be a number of stops, got {exposure!r}", key)
    if not abs(float(exposure)) <= MAX_EXPOSURE:  # NaN fails too
        raise SettingsError(
            f"must be a finite number of stops in [-{MAX_EXPOSURE:g}, {MAX_EXPOSURE:g}], "
            f"got {exposure!r}",
            key,
        )
    return float(exposure)


def preview(pixels: np.ndarray, exposure: float = 0.0, tonemap: str = "reinhard") -> np.ndarray:
    """Display-encoded RGB in [0, 1]: exposure, tonemap, then the sRGB transfer function."""
    import colour

    exposure = check_exposure(exposure)

    x = np.maximum(np.asarray(pixels, dtype=np.float64), 0.0) * 2.0**exposure
    return np.clip(colour.cctf_encoding(TONEMAPS[tonemap](x), function="sRGB"), 0.0, 1.0)


def current_umask() -> int:
    """The process umask, read without changing it where Linux allows (``/proc``)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (``os.kill(pid, 0)``; one we may not
    signal exists too)."""
    if pid <= 0:
        return True  # not a pid we wrote: never treated as dead
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def pid_prefix(name: str, kind: str = "tmp") -> str:
    """The prefix of a temporary of this process beside ``name``: ``.NAME.KIND-<pid>-``, so that
    a later run can tell one left by a killed process (:func:`stale_temporaries`)."""
    return f".{name}.{kind}-{os.getpid()}-"


def stale_temporaries(folder: Path, name: str, kinds=("tmp",)) -> list[tuple[str, Path]]:
    """The temporaries beside ``name`` in ``folder`` (``.NAME.KIND-<pid>-…``) whose process is
    gone (SIGKILL, a crash, a power cut): [(kind, path)]. Those of live processes are never
    listed."""
    pattern = re.compile(rf"\.{re.escape(name)}\.({'|'.join(map(re.escape, kinds))})-(\d+)-[^/]*\Z")
    try:
        entries = sorted(os.listdir(folder))
    except OSError:
        return []
    out = []
    for entry in entries:
        m = pattern.match(entry)
        if m and int(m.group(2)) != os.getpid() and not pid_alive(int(m.group(2))):
            out.append((m.group(1), Path(folder) / entry))
    return out


def remove(path: Path) -> None:
    """Remove a file or a folder tree (what is already gone is fine)."""
    import shutil

    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


class atomic_path:
    """``with atomic_path(p) as tmp``: write ``tmp`` (beside ``p``); renamed to ``p`` on success,
    removed on error, Ctrl-C, SIGTERM (the CLI turns it into an exception) or a failed rename,
    so no half-written output and no temporary file is ever left behind. The file gets the
    mode an ordinary ``open`` would give it (``0o666 & ~umask``), not mkstemp's 0600."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def __enter__(self) -> Path:
        if self.path.name in ("", ".", ".."):
            raise IsADirectoryError(21, "Is a directory", str(self.path))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(
            prefix=f".{self.path.name}.", suffix=self.path.suffix, dir=self.path.parent
        )
        self.tmp = Path(name)
        try:
            os.fchmod(fd, 0o666 & ~current_umask())
        except BaseException:
            os.close(fd)
            self.tmp.unlink(missing_ok=True)
            raise
        os.close(fd)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                os.replace(self.tmp, self.path)
            except BaseException:
                self.tmp.unlink(missing_ok=True)
                raise
        else:
            self.tmp.unlink(missing_ok=True)
        return False


def json_default(obj):
    """The ``default=`` of :func:`json.dumps` for image metadata: numpy scalars and arrays
    become Python numbers and lists, paths strings.

    Parameters
    ----------
    obj : object
        A value :mod:`json` cannot serialise by itself.

    Returns
    -------
    int, float, bool, list or str
        Its JSON-safe equivalent.

    Raises
    ------
    TypeError
        For any other type (as :func:`json.dumps` expects).

    Examples
    --------
    >>> json.dumps({"n": np.float32(0.5), "p": Path("a/b"), "v": np.arange(2)},
    ...            default=json_default)
    '{"n": 0.5, "p": "a/b", "v": [0, 1]}'
    """
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
