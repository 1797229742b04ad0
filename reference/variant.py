"""Choosing the Mitsuba variant without ever letting LLVM abort the process.

Dr.Jit's LLVM backend aborts ("Cannot select fminimum") on libLLVM 15, Debian 12's default,
so a usable libLLVM (>= 16) is found *before* Mitsuba is imported and handed to Dr.Jit via
``DRJIT_LIBLLVM_PATH``. Preference: ``cuda_ad_rgb`` with a CUDA GPU, ``llvm_ad_rgb`` with
libLLVM >= 16, else ``scalar_rgb`` (said aloud, on one line).
"""

from __future__ import annotations

import ctypes
import glob
import os
import re
import sys

MIN_LLVM = 16
_LLVM_GLOBS = (
    "/usr/lib/*/libLLVM-*.so*",
    "/usr/lib/*/libLLVM.so.*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/lib64/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM*.dylib",
)
_chosen: tuple[str, str] | None = None


def llvm_version(path: str) -> int | None:
    m = re.search(r"LLVM[-.]?(?:so\.)?(\d+)", os.path.basename(path)) or re.search(
        r"llvm-(\d+)", path
    )
    return int(m.group(1)) if m else None


def find_libllvm() -> tuple[str, int] | None:
    """The newest libLLVM >= 16 on this machine (or ``$DRJIT_LIBLLVM_PATH`` if it qualifies)."""
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env and os.path.exists(env):
        v = llvm_version(env)
        if v is None or v >= MIN_LLVM:
            return env, v or MIN_LLVM
    found = []
    for pattern in _LLVM_GLOBS:
        for path in glob.glob(pattern):
            v = llvm_version(path)
            if v is not None and v >= MIN_LLVM:
                found.append((v, path))
    if not found:
        return None
    v, path = max(found)
    return path, v


def _has_cuda_gpu() -> bool:
    try:
        cuda = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return False
    count = ctypes.c_int(0)
    return (
        cuda.cuInit(0) == 0 and cuda.cuDeviceGetCount(ctypes.byref(count)) == 0 and count.value > 0
    )


def choose(variant: str | None = None) -> tuple[str, str]:
    """Choose and set the Mitsuba variant; the first choice in a process sticks.

    Parameters
    ----------
    variant : str, optional
        A variant to require (e.g. ``"llvm_ad_rgb"``); None: ``cuda_ad_rgb`` with a CUDA
        GPU, else ``llvm_ad_rgb`` with libLLVM ≥ 16, else ``scalar_rgb`` (said on stderr).

    Returns
    -------
    tuple of str
        ``(variant, why)``: the variant set and the reason it was chosen.

    Raises
    ------
    RuntimeError
        If a requested variant cannot run here (no usable libLLVM, or not built).
    """
    global _chosen
    if variant is None and _chosen is not None:
        return _chosen
    why = "requested"
    if variant is None:
        if _has_cuda_gpu():
            variant, why = "cuda_ad_rgb", "CUDA GPU found"
        else:
            llvm = find_libllvm()
            if llvm is not None:
                os.environ["DRJIT_LIBLLVM_PATH"] = llvm[0]
                variant, why = "llvm_ad_rgb", f"libLLVM {llvm[1]} at {llvm[0]}"
            else:
                variant = "scalar_rgb"
                why = (
                    f"no libLLVM >= {MIN_LLVM} found (Dr.Jit aborts on older LLVM); install "
                    "Debian's libllvm19 for the fast llvm_ad_rgb variant"
                )
                print(f"reference: using scalar_rgb: {why}", file=sys.stderr)
    elif variant.startswith("llvm"):
        llvm = find_libllvm()
        if llvm is None:
            raise RuntimeError(
                f"variant {variant} needs libLLVM >= {MIN_LLVM}; none found "
                "(apt-get install libllvm19)"
            )
        os.environ["DRJIT_LIBLLVM_PATH"] = llvm[0]
    import mitsuba as mi

    if variant not in mi.variants():
        raise RuntimeError(f"Mitsuba has no variant {variant!r} (has: {', '.join(mi.variants())})")
    mi.set_variant(variant)
    _chosen = (variant, why)
    return _chosen


def choose_setting(variant) -> tuple[str, str]:
    """:func:`choose` for a render's ``variant`` argument: its refusals as a
    :class:`~scenes.SettingsError` naming ``variant``."""
    from scenes import SettingsError

    if variant is not None and not isinstance(variant, str):
        raise SettingsError(
            f"must be a Mitsuba variant name, got {type(variant).__name__}", "variant"
        )
    try:
        return choose(variant)
    except RuntimeError as err:
        raise SettingsError(str(err), "variant") from None
