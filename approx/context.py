"""The headless OpenGL context (EGL) and the shader sources.

One standalone moderngl context per process, created on first use with ``backend='egl'``:
Mesa llvmpipe on a machine without a GPU, the NVIDIA driver's EGL on one with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scenes.indirect import INDIRECT_MODELS
from scenes.settings import MODES

from . import geometry as geo
from .proxy import BLOCK

SHADER_DIR = Path(__file__).with_name("shaders")
GL_REQUIRED = 430  # compute shaders classify the volume on the GPU

_ctx = None
#: The shaders' ``MODE_<NAME>`` numbers: a mode's index in :data:`scenes.settings.MODES`.
MODE_IDS = {m: i for i, m in enumerate(MODES)}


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
        return moderngl.create_standalone_context(backend="egl", require=GL_REQUIRED)  # type: ignore[arg-type]
    except Exception as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GLUnavailable(
            f"no headless OpenGL {GL_REQUIRED // 100}.{GL_REQUIRED % 100 // 10} "
            f"context through EGL ({message}); install Mesa's EGL (Debian: "
            "libegl1 libegl-mesa0 libgl1-mesa-dri)"
        ) from None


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


def shader_source(
    name: str, defines: dict | None = None, includes: tuple = (), generated: str = ""
) -> str:
    """``#version``, the ``#define``s, ``common.glsl``, the ``includes`` (e.g. ``phase/hg.glsl``),
    the ``generated`` GLSL (e.g. ``approx.mlp.network_glsl``), then ``shaders/<name>``."""
    header = ["#version 430 core"]
    for key, value in (defines or {}).items():
        header.append(f"#define {key} {value}")
    parts = [(SHADER_DIR / f).read_text() for f in ("common.glsl", *includes)] + [generated]
    body = (SHADER_DIR / name).read_text()
    return "\n".join(header) + "\n" + "\n".join(parts) + "\n#line 1\n" + body


def mode_defines(mode: str) -> dict[str, int]:
    """The ``#define``s the passes' ``#if MODE == MODE_…`` read: ``MODE`` and one
    ``MODE_<NAME>`` per mode of :data:`scenes.settings.MODES` (numbered by :data:`MODE_IDS`).

    >>> mode_defines("direct")["MODE"] == mode_defines("direct")["MODE_DIRECT"] == 1
    True
    """
    return {"MODE": MODE_IDS[mode], **{f"MODE_{m.upper()}": i for m, i in MODE_IDS.items()}}


def indirect_glsl(name: str) -> str:
    """The GLSL file of indirect model ``name``: the class's own ``glsl`` path, or
    ``indirect/<name>.glsl`` under ``approx/shaders``."""
    model = INDIRECT_MODELS[name]
    return str(model.glsl) if model.glsl is not None else f"indirect/{name}.glsl"


def set_uniform(prog, name, value) -> None:
    """Set a uniform if the compiler kept it (unused uniforms are optimised away)."""
    if name in prog:
        if isinstance(value, np.ndarray) and value.shape == (4, 4):
            prog[name].write(np.ascontiguousarray(value.T, dtype="f4").tobytes())
        elif isinstance(value, np.ndarray):
            prog[name].write(np.ascontiguousarray(value, dtype="f4").tobytes())
        else:
            prog[name].value = value


def occupancy_scale(shape_zyx) -> tuple[float, float, float]:
    """Per axis (x, y, z), N / (BLOCK · ceil(N / BLOCK)): the occupancy texture has one texel
    per BLOCK³ brick, ceil(N / BLOCK) of them spread over [0, 1], while brick k covers volume
    coordinates [BLOCK k / N, BLOCK (k + 1) / N] — the factor that maps one onto the other where
    N is not a multiple of BLOCK (``occupied`` in common.glsl)."""
    n = np.asarray(shape_zyx[:3][::-1], dtype=np.float64)
    x, y, z = (float(v) for v in n / (BLOCK * np.ceil(n / BLOCK)))
    return x, y, z


def common_uniforms(plan: geo.FramePlan, scene, opts, table_size: int) -> dict:
    """The uniforms both passes read (common.glsl)."""
    light = scene.light
    return {
        "u_extent": tuple(map(float, scene.volume.extent)),
        "u_occupancy_scale": occupancy_scale(scene.values.shape),
        # f16: σt is folded into the transfer table in float32 (approx/resources.py)
        "u_density_scale": 1.0 if opts.precision == "f16" else float(scene.medium.density_scale),
        "u_perturb": float(opts.perturb),
        "u_perturb_frequency": float(opts.perturb_frequency),
        "u_table_size": float(table_size),
        "u_point_light": light.type == "point",
        "u_light_direction": tuple(map(float, geo.light_direction(light)))
        if light.type != "environment"
        else (0.0, 0.0, 1.0),
        "u_light_position": tuple(map(float, light.position or (0.0, 0.0, 0.0))),
        "u_light_power": tuple(map(float, light.irradiance or light.intensity or light.radiance)),
        "u_slice_axis": tuple(map(float, plan.slicing.h)),
        "u_slice_spacing": float(plan.slicing.spacing),
        "u_physical_opacity": opts.opacity == "physical",
        "u_back_lit": bool(plan.slicing.back_lit),
        "u_light_matrix": plan.light.matrix if plan.light is not None else np.eye(4),
        "u_light_buffer": 0,
    }
