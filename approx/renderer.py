"""The Kniss et al. 2003 renderer: half-angle slicing with a ping-ponged light buffer.

Per slice k (planes swept along the slice axis h, front to back from the light):
  1. observer update: draw slice k's proxy polygon into the eye buffer, reading the light
     buffer (light arriving at slice k) — shaders ``slice.vert`` + ``eye.frag``;
  2. light update: draw slice k from the light into the other light buffer, attenuating the
     direct light and blurring + attenuating the indirect light — ``slice.vert`` + ``light.frag``.

A frame is a plan (:func:`approx.geometry.plan_frame`: pure data) and a run: :meth:`Renderer.frame`
uploads what changed, binds the plan's uniforms, runs the passes and reads the eye buffer back.
The volume is uploaded once per :class:`Renderer`; new cameras, lights, transfer functions
and settings re-use it (a transfer-function change re-runs ``classify.comp`` on the GPU).
Every GL object lives in ``Renderer._gl`` under a name and is freed in one place
(:class:`approx.resources.Resources`, the renderer's base, with the uploads).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

import scenes
from scenes import Image, RenderError
from scenes.indirect import INDIRECT_MODELS
from scenes.settings import APPROX, MAX_TAPS, validate

from . import geometry as geo
from .context import common_uniforms, context, indirect_glsl, info, mode_defines, occupancy_scale
from .context import set_uniform as _set
from .field import FIELD_UNITS, update_field
from .proxy import brick_ranges as brick_ranges  # re-exported: tests import it from here
from .resources import TABLE_SIZE, Resources
from .support import blur_radius, check, check_peak_f16, settings_for

#: The modes whose passes include the indirect model's GLSL (the others never call it).
INDIRECT_MODES = ("full", "indirect")
PASSES = ("eye", "light")


class Renderer(Resources):
    """Holds the GL resources for one volume; :meth:`render` draws frames of it.

    A new scene with the same volume re-uses the uploaded grid; a new transfer function
    re-classifies it on the GPU. Use as a context manager (or call :meth:`release`).

    Parameters
    ----------
    scene : scenes.Scene, str, dict or path
        Anything :func:`scenes.load` takes.
    ctx : moderngl.Context, optional
        The context to draw with (default: the process's headless EGL context).
    **settings
        Approximation settings (:data:`scenes.settings.APPROX`) for every frame; a frame's own
        keyword arguments win over them.

    References
    ----------
    Kniss, Premože, Hansen, Shirley, McPherson, "A Model for Volume Lighting and Modeling",
    IEEE TVCG 9(2), 2003: §4 (half-angle slicing, the two passes per slice), §5 (the light
    transport: direct attenuation, the blurred indirect term).
    """

    def __init__(self, scene, ctx=None, **settings):
        self.ctx = ctx or context()
        self.scene = scenes.load(scene)
        self.defaults = validate(APPROX, settings)
        self._gl: dict = {}  # name -> GL object (textures, framebuffers, programs, …)
        self._holds: dict = {}  # name -> identity of the content it holds
        self._brick_ranges: dict = {}  # volume key -> per-brick (min, max) values (one entry)
        self._occupied = None  # (occupancy, grid shape, extent) of the last classification
        self._hull = None  # (its world-space hull,), built when tight_geometry asks
        self._field_inputs: dict = {}  # the learned field's inputs (approx/field.py), one entry

    # -- public ------------------------------------------------------------------------------
    def settings_for(self, scene, overrides: dict) -> scenes.settings.ApproxSettings:
        """The settings of a frame: defaults < the scene's [approx] < Renderer(...) < ``overrides``.

        Parameters
        ----------
        scene : scenes.Scene
            A loaded scene (its ``[approx]`` table was validated at load).
        overrides : dict
            The frame's settings, validated here.

        Returns
        -------
        scenes.settings.ApproxSettings
            Every setting, ``slices`` and ``light_resolution`` = "auto" resolved for this
            scene (:func:`approx.support.settings_for`).
        """
        return settings_for(scene, self.defaults, validate(APPROX, overrides))

    def render(self, scene=None, **settings) -> Image:
        """One frame as an image.

        Parameters
        ----------
        scene : scenes.Scene, str, dict or path, optional
            The scene to draw (default: the last one); the uploaded volume is re-used when it
            is the same.
        **settings
            Approximation settings for this frame (:data:`scenes.settings.APPROX`).

        Returns
        -------
        scenes.Image
            Linear RGB radiance (W m⁻² sr⁻¹ for irradiance in W m⁻²), float32 (H, W, 3), pixel
            (0, 0) top-left — or, in ``transmittance`` mode, T along the eye ray; ``meta``
            holds the settings, GL, timings (seconds) and slicing.

        Raises
        ------
        UnsupportedGeometry
            What :func:`approx.check` refuses.
        GLUnavailable
            No EGL, or a GL limit (texture size, memory) the frame exceeds.
        """
        frame = self.frame(scene, **settings)
        pixels = frame.pop("pixels")
        return Image(pixels, json.loads(json.dumps(frame, default=float)))

    def frame(self, scene=None, *, passes=PASSES, **settings) -> dict:
        """Draw one frame: :meth:`render`'s work without the :class:`~scenes.Image` (the
        benchmark's hook). ``passes`` ("eye", "light": Kniss et al. 2003, §4's observer and
        light updates) selects which passes run — the benchmark times them alone; an image
        needs both. Returns a dict: ``pixels`` (H, W, 3) float32 and what :meth:`render` puts
        in ``meta`` (``frame_s``, ``passes_s``, ``upload_s`` in seconds, …)."""
        scene, opts, state, learned, plan, upload_s, start, cpu_start = self._prepare(
            scene, settings
        )
        programs = self._bind(plan, scene, opts, state)
        passes_s = self._run(plan, programs, passes)
        pixels = self._read(scene.camera, opts.mode, opts.supersample)
        if not np.isfinite(pixels).all():
            raise RenderError(
                "the approximation's image is not finite (float32 overflow: lower "
                "medium.density_scale or the light's power)",
                "scene",
                scene.source,
            )
        if opts.precision == "f16" and opts.mode != "transmittance":
            check_peak_f16(scene, self._peak)
        return {
            "pixels": pixels,
            "renderer": "approx",
            "settings": opts.as_dict(),
            "classification": state["classification"],
            **({"field": learned} if learned is not None else {}),
            "gl": info(),
            "llvmpipe_threads": os.environ.get("LP_NUM_THREADS"),
            "upload_s": upload_s,
            "frame_s": time.perf_counter() - start,  # geometry, passes, read-back
            # the CPU time of this process's threads (llvmpipe's too) over the same span: on a
            # shared machine it counts the work, not the wait
            "frame_cpu_s": time.process_time() - cpu_start,
            "passes_s": passes_s,
            "slice_axis": plan.slicing.h.tolist(),
            "slice_spacing": plan.slicing.spacing,
            "compositing": (
                "over (back to front)" if plan.slicing.back_lit else "under (front to back)"
            ),
            "scene": scene.describe(),
            "scene_hash": scene.hash(),
        }

    def capture(self, scene=None, **kwargs):
        """The observer pass's indirect term E · L_indirect (per unit σs) and its world points
        at some slices: :func:`approx.capture.capture` (``fractions=``, ``indices=``, and the
        frame's settings), an :class:`approx.capture.Capture`."""
        from .capture import capture

        return capture(self, scene, **kwargs)

    @property
    def gl(self) -> Mapping[str, Any]:
        """The GL objects this renderer holds, by name (read-only): textures (``"values"``:
        the volume), framebuffers, programs, … — freed by :meth:`release`."""
        return MappingProxyType(self._gl)

    @property
    def occupied_hull(self) -> geo.Polytope | None:
        """The world-space convex hull of the non-empty bricks of the last classification
        (built when a frame asks for ``tight_geometry = "hull"``; None before, or when nothing
        is occupied)."""
        return self._hull[0] if self._hull is not None else None

    def release(self):
        """Free every GL object this renderer made."""
        for obj in self._gl.values():
            obj.release()
        self._gl.clear()
        self._holds.clear()
        self._field_inputs = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    # -- a frame -----------------------------------------------------------------------------
    def _prepare(self, scene, settings: dict) -> tuple:
        """A frame's work before its passes: the scene and settings, :func:`approx.check`'s
        refusals, the uploads, the learned field and the plan; returns (scene, opts, state,
        learned-field meta, plan, upload_s, then the perf_counter and process_time at which
        the frame's timing starts)."""
        if scene is not None:
            self.scene = scenes.load(scene)
        scene = self.scene
        opts = self.settings_for(scene, settings)
        check(scene, opts)
        t0 = time.perf_counter()
        state = self._upload(scene, opts)
        learned = self._learned_field(scene, opts, state)
        upload_s = time.perf_counter() - t0
        self.ctx.finish()
        start, cpu_start = time.perf_counter(), time.process_time()
        plan = geo.plan_frame(
            scene.camera,
            scene.light,
            scene.volume.extent,
            slices=opts.slices,
            lit=state["lit"],
            half_angle=opts.half_angle,
            blur_radius=blur_radius(opts),
            blur_taps=opts.blur_taps,
            light_resolution=opts.light_resolution,
            ring=state["ring"],
            occupied=state["occupied"],
            tight=state["tight"],
        )
        return scene, opts, state, learned, plan, upload_s, start, cpu_start

    def _learned_field(self, scene, opts, state: dict) -> dict | None:
        """The learned field, for a model that reads it (``needs_field``), recomputed only when
        its inputs changed (:func:`approx.field.update_field`): its meta, or None. Sets
        ``state["field_grey"]`` (the observer pass then reads one texture: ``FIELD_GREY``)."""
        state["field_grey"] = False
        if INDIRECT_MODELS[opts.indirect_model].needs_field and opts.mode in INDIRECT_MODES:
            meta = update_field(self, scene, opts)
            state["field_grey"] = meta["grey"]
            return meta
        return None

    def _bind(self, plan: geo.FramePlan, scene, opts, state, eye_extra=None) -> dict:
        """Programs, vertex arrays, textures and uniforms for ``plan``; ``eye_extra``: more
        ``#define``s for the observer pass (``CAPTURE``: :mod:`approx.capture`)."""
        defines = {**mode_defines(opts.mode), "MAX_TAPS": MAX_TAPS}
        if state["classification"] == "post":
            defines["CLASSIFY_POST"] = 1
        if occupancy_scale(scene.values.shape) != (1.0, 1.0, 1.0):
            defines["OCCUPANCY_SCALED"] = 1  # a side not a multiple of the brick
        if opts.perturb > 0:
            defines["PERTURB"] = 1
        if opts.slab == "exact":
            defines["SLAB_EXACT"] = 1  # compiled in only where used: front pays nothing
        phase = scene.medium.phase
        model = (indirect_glsl(opts.indirect_model),) if opts.mode in INDIRECT_MODES else ()
        eye_defines = dict(defines, EYE_PASS=1, **({"SURFACE": 1} if state["surface"] else {}))
        eye_defines.update(eye_extra or {})
        if state["field_grey"]:
            eye_defines["FIELD_GREY"] = 1  # the learned field's channels are equal
        progs = {
            "eye": self._program(
                "eye", eye_defines, (f"phase/{phase.type}.glsl", "phase_octave.glsl", *model)
            )
        }
        if state["lit"]:
            light_defines = dict(defines, LIGHT_PASS=1)
            if INDIRECT_MODELS[opts.indirect_model].light_blur:
                light_defines["LIGHT_BLUR"] = 1  # the taps, only where the buffer carries a blur
            progs["light"] = self._program("light", light_defines, model)
        self._bind_textures(progs.values(), state["classification"])
        uniforms = {
            **common_uniforms(plan, scene, opts, TABLE_SIZE),
            **INDIRECT_MODELS[opts.indirect_model].gl_uniforms(opts, phase),
        }
        for p in progs.values():
            for name, value in uniforms.items():
                _set(p, name, value)
        eye = progs["eye"]
        _set(eye, "u_mvp", plan.view_proj)
        _set(eye, "u_orthographic", scene.camera.type == "orthographic")
        _set(eye, "u_eye", tuple(map(float, plan.eye if plan.eye is not None else (0.0, 0.0, 0.0))))
        _set(eye, "u_forward", tuple(map(float, scene.camera.forward)))
        _set(eye, "u_viewport", tuple(float(n * opts.supersample) for n in scene.camera.resolution))
        _set(eye, "u_use_phase", opts.phase)
        _set(eye, "u_blinn_phong", tuple(opts.blinn_phong))
        _set(eye, "u_phase_params", tuple(phase.gl_params()))
        vaos = {"eye": self._vertex_array("eye", eye, plan.eye_vertices)}
        if plan.light is not None:  # lit
            _set(progs["light"], "u_mvp", plan.light.matrix)
            _set(progs["light"], "u_tap_count", opts.blur_taps)
            vaos["light"] = self._vertex_array("light", progs["light"], plan.light_vertices)
        return {"programs": progs, "vaos": vaos, "back_lit": plan.slicing.back_lit}

    def _vertex_array(self, name, program, vertices):
        vbo = self._put(f"{name}_vbo", self.ctx.buffer(vertices.tobytes()))
        return self._put(
            f"{name}_vao", self.ctx.vertex_array(program, [(vbo, "3f", "in_position")])
        )

    def _bind_textures(self, programs, classification):
        # Texture units: 0 light buffer, 1/2 properties (or 1 scalar), 3 table, 4 surface,
        # 5 noise, 6 phase table, 7 occupancy, 8-10 the learned field (approx/field.py).
        units = {
            "u_table": ("table", 3),
            "u_surface": ("surface", 4),
            "u_noise": ("noise", 5),
            "u_phase_table": ("phase_table", 6),
            "u_occupancy": ("occupancy", 7),
            **FIELD_UNITS,
        }
        if classification == "post":
            units["u_scalar"] = ("values", 1)
        else:
            units.update(
                u_eye_properties=("eye_properties", 1), u_light_properties=("light_properties", 2)
            )
        for uniform, (tex, unit) in units.items():
            if tex in self._gl:
                self._gl[tex].use(unit)
            for p in programs:
                _set(p, uniform, unit)

    def _run(self, plan: geo.FramePlan, bound: dict, passes) -> float:
        """The passes, chunk by chunk; returns their wall time (GL finished)."""
        import moderngl

        ctx = self.ctx
        ring = [self._gl[f"ring{i}_fbo"] for i in range(plan.ring)]
        eye_fbo = self._gl["eye_fbo"]
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        eye_fbo.use()
        eye_fbo.clear(0.0, 0.0, 0.0, 0.0)
        for fbo in ring:
            fbo.clear(1.0, 1.0, 1.0, 1.0)
        eye_blend = (
            (moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA)
            if bound["back_lit"]
            else (moderngl.ONE_MINUS_DST_ALPHA, moderngl.ONE)
        )
        light_prog = bound["programs"].get("light")
        ctx.finish()
        # The light buffer arriving at slice k lives in ring slot k mod R. Light passes for a
        # chunk of slices run first (each reads slot k, writes slot k + 1), then the chunk's
        # observer passes, back to back into the eye buffer: the same values as alternating
        # the two passes slice by slice (chunk = 1), without switching targets every slice.
        start = time.perf_counter()
        for chunk in plan.chunks():
            if light_prog is not None and "light" in passes:
                self._light_chunk(plan, bound, chunk)
            if "eye" in passes:
                eye_fbo.use()
                ctx.enable(moderngl.BLEND)
                ctx.blend_func = eye_blend
                for k in chunk:
                    self._eye_slice(plan, bound, k)
        ctx.finish()
        return time.perf_counter() - start

    def _eye_slice(self, plan: geo.FramePlan, bound: dict, k: int) -> None:
        """Slice k's observer pass into the bound framebuffer, reading ring slot k mod R."""
        import moderngl

        first, count = plan.eye_ranges[k]
        if count:
            eye_prog = bound["programs"]["eye"]
            self._gl[f"ring{k % plan.ring}"].use(0)
            # GL reads matrices by columns
            _set(eye_prog, "u_plane_map", np.ascontiguousarray(plan.plane_maps[0][k].T, "f4"))
            _set(eye_prog, "u_plane_w", np.ascontiguousarray(plan.plane_maps[1][k], "f4"))
            bound["vaos"]["eye"].render(moderngl.TRIANGLES, vertices=count, first=first)

    def _light_chunk(self, plan: geo.FramePlan, bound: dict, chunk) -> None:
        """The light passes of ``chunk``'s slices: slice k reads ring slot k mod R and writes
        slot k + 1 (no blending)."""
        import moderngl

        self.ctx.disable(moderngl.BLEND)
        light_prog, vao = bound["programs"]["light"], bound["vaos"]["light"]
        for k in chunk:
            self._gl[f"ring{(k + 1) % plan.ring}_fbo"].use()
            self._gl[f"ring{k % plan.ring}"].use(0)
            _set(light_prog, "u_taps", plan.taps[k])
            first, count = plan.light_ranges[k]
            vao.render(moderngl.TRIANGLES, vertices=count, first=first)

    def _read(self, camera, mode, k: int = 1) -> np.ndarray:
        """The eye buffer as (H, W, 3) linear radiance, row 0 at the top (or 1 − α as T);
        with ``k`` > 1, the mean of each pixel's k×k samples (a box filter)."""
        width, height = camera.resolution
        raw = np.frombuffer(self._gl["eye_fbo"].read(components=4, dtype="f4"), dtype="f4")
        rgba = raw.reshape(height * k, width * k, 4)[::-1]
        self._peak = float(np.max(rgba[..., :3], initial=0.0))  # before the box filter
        out = (
            np.repeat(1.0 - rgba[..., 3:4], 3, axis=2) if mode == "transmittance" else rgba[..., :3]
        )
        if k == 1:
            return out.copy()
        boxed = out.reshape(height, k, width, k, 3).mean(axis=(1, 3), dtype=np.float64)
        return boxed.astype(np.float32)


def render(scene, **settings) -> Image:
    """One frame of ``scene`` with the given settings, on a renderer made and freed for it.

    Parameters
    ----------
    scene : scenes.Scene, str, dict or path
        Anything :func:`scenes.load` takes.
    **settings
        Approximation settings (:data:`scenes.settings.APPROX`): ``mode``, ``slices``,
        ``indirect_model`` (:data:`scenes.indirect.INDIRECT_MODELS`), …

    Returns
    -------
    scenes.Image
        Linear RGB radiance, float32 (H, W, 3), as :meth:`Renderer.render`.

    References
    ----------
    Kniss et al. 2003, §4–5 (see :class:`Renderer`).
    """
    with Renderer(scene, **settings) as r:
        return r.render()
