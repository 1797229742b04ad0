"""The headless OpenGL context (EGL) and the shader sources.

One standalone moderngl context per process, created on first use with ``backend='egl'``:
Mesa llvmpipe on a machine without a GPU, the NVIDIA driver's EGL on one with.
"""

from __future__ import annotations

from pathlib import Path

SHADER_DIR = Path(__file__).with_name("shaders")
GL_REQUIRED = 430  # compute shaders classify the volume on the GPU

_ctx = None


class GLUnavailable(RuntimeError):
    """No usable OpenGL: no EGL, a GL version below what the shaders need, or a GL limit."""


def context():
    """The process's moderngl context (GL ≥ 4.3 core, headless EGL), made on first use by
    :func:`create_context`."""
    global _ctx
    if _ctx is None:
        _ctx = create_context()
    return _ctx


def create_context():
    """A new standalone moderngl context through EGL; :class:`GLUnavailable` (one line, with
    what to install) where there is none."""
    import moderngl

    try:
        return moderngl.create_standalone_context(backend="egl", require=GL_REQUIRED)
    except Exception as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GLUnavailable(f"no headless OpenGL {GL_REQUIRED // 100}.{GL_REQUIRED % 100 // 10} "
                            f"context through EGL ({message}); install Mesa's EGL (Debian: "
                            "libegl1 libegl-mesa0 libgl1-mesa-dri)") from None


def info() -> dict:
    """GL renderer, version and the limits that matter here."""
    ctx = context()
    return {
        "renderer": ctx.info["GL_RENDERER"],
        "version": ctx.info["GL_VERSION"],
        "vendor": ctx.info["GL_VENDOR"],
        "max_3d_texture_size": ctx.info["GL_MAX_3D_TEXTURE_SIZE"],
        "max_texture_size": ctx.info["GL_MAX_TEXTURE_SIZE"],
    }


def shader_source(name: str, defines: dict | None = None, includes: tuple = ()) -> str:
    """``#version``, the ``#define``s, ``common.glsl``, the ``includes`` (e.g. ``phase/hg.glsl``),
    then ``shaders/<name>``."""
    header = ["#version 430 core"]
    for key, value in (defines or {}).items():
        header.append(f"#define {key} {value}")
    parts = [(SHADER_DIR / f).read_text() for f in ("common.glsl", *includes)]
    body = (SHADER_DIR / name).read_text()
    return "\n".join(header) + "\n" + "\n".join(parts) + "\n#line 1\n" + body
