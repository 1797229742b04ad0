"""Output folders: written in a temporary folder beside the target and swapped in whole.

:func:`replace_dir` (used by ``compare``, ``report`` and ``bench``) only ever replaces an empty
folder or one that a previous run marked as ours (:data:`MARKER`); a folder it did not write,
or a file, is refused with :class:`OutputError`. An interrupted run leaves the previous output
intact.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import tempfile
from datetime import UTC, datetime
from pathlib import Path

from scenes.image import atomic_path, current_umask, pid_prefix, remove, stale_temporaries

MARKER = ".volumelight-output"  # in every output folder: "a previous output of ours"


def dumps(obj, indent: int | None = 1) -> str:
    """THE JSON writer of every file and ``--json`` output (metrics.json, report.json, sweep
    and bench JSON): strict JSON, which ``json.dumps`` is not (it writes ``NaN`` and
    ``Infinity``). A non-finite number becomes ``null``; where it is a ``"value"`` beside no
    ``"reason"``, a ``"reason"`` says what it was; and a top-level object lists every such
    place under ``"non_finite"`` (``{"key": "rows.full.metrics.relmse.value", "was":
    "Infinity"}``). numpy scalars and arrays become numbers and lists, paths strings, other
    numbers ``float``.

    >>> dumps({"a": {"value": float("inf")}, "b": [1.0, float("nan")]}, indent=None)
    '{"a": {"value": null, "reason": "not finite (Infinity)"}, "b": [1.0, null], \
"non_finite": [{"key": "a.value", "was": "Infinity"}, {"key": "b[1]", "was": "NaN"}]}'
    """
    bad: list[dict] = []
    clean = _finite(obj, "", bad)
    if bad and isinstance(clean, dict):
        clean["non_finite"] = bad
    return json.dumps(clean, indent=indent, allow_nan=False)


def _spelled(x: float) -> str:
    return "NaN" if x != x else ("Infinity" if x > 0 else "-Infinity")


def _finite(obj, key: str, bad: list):
    """``obj`` with every non-finite float replaced by None (recorded in ``bad``)."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        out = {k: _finite(v, f"{key}.{k}" if key else str(k), bad) for k, v in obj.items()}
        v = obj.get("value")
        if isinstance(v, (float, np.floating)) and not math.isfinite(v) and "reason" not in obj:
            out["reason"] = f"not finite ({_spelled(float(v))})"
        return out
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_finite(v, f"{key}[{i}]", bad) for i, v in enumerate(list(obj))]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    x = float(obj)  # what default=float did; a TypeError for anything else
    if math.isfinite(x):
        return x
    bad.append({"key": key, "was": _spelled(x)})
    return None


class OutputError(Exception):
    """An output path that volumelight refuses to write (one line: the path and why)."""


def is_ours(folder: Path) -> bool:
    try:
        data = json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("tool") == "volumelight"


def check_output_dir(out) -> Path:
    """The absolute path of ``out`` if an output folder may be written there — it does not
    exist, or it is an empty folder, or a previous output of ours (it holds :data:`MARKER`);
    else :class:`OutputError`. Nothing is ever deleted that volumelight did not write, and a
    file is never replaced by a folder."""
    if str(out) == "":
        raise OutputError("-o: the output path is empty")
    given = Path(out)
    out = Path(os.path.abspath(given))
    if out.parent == out:
        raise OutputError(f"{out}: refusing to replace the root folder")
    if out.is_symlink():
        raise OutputError(
            f"{out}: is a symbolic link; refusing to replace it (name the folder itself)"
        )
    cwd = Path.cwd().resolve()
    if out.exists() and (out.resolve() == cwd or out.resolve() in cwd.parents):
        raise OutputError(
            f"{given}: is the working folder (or contains it); choose a new folder for -o"
        )
    if out.exists():
        if not out.is_dir():
            raise OutputError(
                f"{out}: exists and is not a folder; refusing to replace a file with a folder"
            )
        if os.listdir(out) and not is_ours(out):
            raise OutputError(
                f"{out}: folder exists and is not a volumelight output (it has no {MARKER}); "
                f"refusing to delete it: empty it or choose another -o"
            )
    check_writable(out, OutputError)  # where the temporary folder goes
    return out


def check_writable(path: Path, error=None) -> None:
    """Raise ``error`` (default :class:`OutputError`) unless ``path`` can be created: its
    nearest existing ancestor is a writable folder."""
    error = error or OutputError
    ancestor = Path(path).parent
    while not ancestor.exists() and ancestor.parent != ancestor:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise error(f"cannot write {path}: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise error(f"cannot write {path}: {ancestor} is not writable")


def marker(command: str) -> str:
    """The content of :data:`MARKER` for an output written by ``command`` (JSON)."""
    import importlib.metadata as md

    try:
        version = md.version("volumelight")
    except md.PackageNotFoundError:
        version = None
    return (
        json.dumps(
            {
                "tool": "volumelight",
                "command": command,
                "version": version,
                "created": datetime.now(UTC).isoformat(timespec="seconds"),
                "note": "written by volumelight; the next run with this -o replaces the "
                "whole folder (a folder without this file is never replaced)",
            },
            indent=1,
        )
        + "\n"
    )


def write_marker(folder: Path, command: str) -> None:
    """:data:`MARKER` into ``folder``, atomically (a full disk never leaves an empty marker)."""
    with atomic_path(Path(folder) / MARKER) as tmp:
        tmp.write_text(marker(command))


def sweep(out: Path) -> None:
    """Remove the temporaries beside ``out`` that a killed run left (``.NAME.tmp-<pid>-…``,
    ``.NAME.old-<pid>-…`` of a process that is gone); never those of a live process. A
    previous output a killed swap had moved aside (``.old-``, ``out`` missing) is put back."""
    for kind, path in stale_temporaries(out.parent, out.name, ("tmp", "old")):
        if kind == "old" and not os.path.lexists(out) and is_ours(path):
            os.rename(path, out)
        else:
            remove(path)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    import ctypes
    import errno

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def replace_dir(out: Path, command: str = "output"):
    """Yield a new temporary folder beside ``out``, marked as ours; on success it replaces
    ``out`` in one step. ``out`` must pass :func:`check_output_dir` (checked before and again
    at the end). On any error, Ctrl-C or SIGTERM the temporary folder is removed and the
    previous content of ``out`` is untouched. Folders get ``0o777 & ~umask``. The temporary
    folder is named ``.NAME.tmp-<pid>-…``: one a SIGKILLed run left is removed by the next
    run's :func:`sweep`."""
    out = check_output_dir(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sweep(out)
    tmp = Path(tempfile.mkdtemp(prefix=pid_prefix(out.name, "tmp"), dir=out.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())
        write_marker(tmp, command)
        yield tmp
        check_output_dir(out)  # it may have changed while we worked
        _swap(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap(tmp: Path, out: Path):
    signals = {signal.SIGINT, signal.SIGTERM}
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, signals)  # no half-done swap
    try:
        if not out.exists():
            os.rename(tmp, out)
        elif _exchange(tmp, out):  # tmp now holds the previous output
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            old = Path(tempfile.mkdtemp(prefix=pid_prefix(out.name, "old"), dir=out.parent))
            os.replace(out, old)
            try:
                os.replace(tmp, out)
            except BaseException:
                os.replace(old, out)
                raise
            shutil.rmtree(old, ignore_errors=True)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def folder_name(name: str) -> str:
    """A scene's folder inside a report: its name, made safe as one path component."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip(".-") or "scene"
