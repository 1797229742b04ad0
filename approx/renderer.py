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
Every GL object lives in ``Renderer._gl`` under a name and is freed in one place.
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
from scenes.perturb import NOISE_SIZE, noise_texture
from scenes.settings import APPROX, MAX_TAPS, UNLIT_MODES, validate
from scenes.transfer import TABLE_CHANNELS

from . import geometry as geo
from .context import common_uniforms, context, indirect_glsl, info, mode_defines, shader_source
from .context import set_uniform as _set
from .proxy import BLOCK, brick_ranges, occupied_blocks
from .support import check, check_limits, settings_for

TABLE_SIZE = 4096
#: The two rows of the transfer-function texture, as common.glsl's ``table_row`` reads them.
TABLE_ROWS = (
    ("albedo_r", "albedo_g", "albedo_b", "extinction"),
    ("indirect_r", "indirect_g", "indirect_b", "surface"),
)
#: The modes whose passes include the indirect model's GLSL (the others never call it).
INDIRECT_MODES = ("full", "indirect")
PASSES = ("eye", "light")


class Renderer:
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
            Every setting, ``light_resolution = "auto"`` resolved to texels per side for this
            scene's camera (:func:`approx.geometry.light_resolution_for`).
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
        if scene is not None:
            self.scene = scenes.load(scene)
        scene = self.scene
        opts = self.settings_for(scene, settings)
        check(scene, opts)
        t0 = time.perf_counter()
        state = self._upload(scene, opts)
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
            blur_radius=opts.blur_radius,
            blur_taps=opts.blur_taps,
            light_resolution=opts.light_resolution,
            ring=state["ring"],
            occupied=state["occupied"],
            tight=state["tight"],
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
        return {
            "pixels": pixels,
            "renderer": "approx",
            "settings": opts.as_dict(),
            "classification": state["classification"],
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

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    # -- GL objects --------------------------------------------------------------------------
    def _put(self, name, obj, holds=None):
        """Own ``obj`` under ``name``, freeing what was there."""
        old = self._gl.pop(name, None)
        if old is not None:
            old.release()
        self._gl[name] = obj
        self._holds[name] = holds
        return obj

    def _stale(self, name, holds) -> bool:
        return name not in self._gl or self._holds.get(name) != holds

    def _drop(self, *names):
        for name in names:
            if name in self._gl:
                self._gl.pop(name).release()
                self._holds.pop(name, None)

    def _texture(
        self,
        name,
        size,
        components,
        data=None,
        dtype="f4",
        *,
        nearest=False,
        repeat=False,
        holds=None,
    ):
        """Texture ``name`` (2D, or 3D for a 3-tuple ``size`` = (x, y, z)); linear (or nearest)
        filtering, clamp-to-edge (or repeat)."""
        import moderngl

        make = self.ctx.texture3d if len(size) == 3 else self.ctx.texture
        tex = make(size, components, data, dtype=dtype)
        mode = moderngl.NEAREST if nearest else moderngl.LINEAR
        tex.filter = (mode, mode)
        tex.repeat_x = tex.repeat_y = repeat
        if len(size) == 3:
            tex.repeat_z = repeat
        return self._put(name, tex, holds)

    def _program(self, kind: str, defines: dict, includes: tuple = ()):
        name = ("program", kind, tuple(sorted(defines.items())), includes)
        if name not in self._gl:
            if kind == "classify":
                prog = self.ctx.compute_shader(shader_source("classify.comp", defines))
            else:
                prog = self.ctx.program(
                    vertex_shader=shader_source("slice.vert", defines),
                    fragment_shader=shader_source(f"{kind}.frag", defines, includes),
                )
            self._put(name, prog)
        return self._gl[name]

    # -- uploads: only what changed since the last frame --------------------------------------
    def _upload(self, scene, opts) -> dict:
        classification = opts.classification or scene.transfer.classification
        lit = opts.mode not in UNLIT_MODES
        surface = (
            opts.mode == "gradient"
            or opts.surface
            and lit
            and any(p.surface > 0 for p in scene.transfer.points)
        )
        dtype = "f4" if opts.precision == "f32" else "f2"
        ring = min(opts.chunk, opts.slices) + 1
        check_limits(self.ctx.info, scene, opts, surface, ring)
        values = scene.values
        vkey = (scene.volume.key, dtype)
        if self._stale("values", vkey):
            data = np.ascontiguousarray(values, dtype=np.float32 if dtype == "f4" else np.float16)
            self._texture("values", values.shape[::-1], 1, data.tobytes(), dtype, holds=vkey)
        table = scene.table(TABLE_SIZE)
        ckey = (vkey, table.tobytes(), classification, surface)
        if self._stale("table", ckey):
            rows = np.stack(
                [table[:, [TABLE_CHANNELS.index(c) for c in row]] for row in TABLE_ROWS]
            )
            self._texture("table", (TABLE_SIZE, 2), 4, rows.astype("f4").tobytes(), holds=ckey)
            self._classify(scene, classification, surface, dtype)
            occupancy = self._occupancy(values, table, scene.volume.key)
            self._texture(
                "occupancy", occupancy.shape[::-1], 1, occupancy.tobytes(), "f1", nearest=True
            )
            self._occupied = (occupancy, values.shape, scene.volume.extent)
            self._hull = None
        self._upload_small(scene.medium.phase, opts)
        width, height = scene.camera.resolution
        k = opts.supersample
        self._buffers((width * k, height * k), opts.light_resolution, dtype, ring)
        tight = opts.tight_geometry if opts.perturb == 0 else "off"  # perturbed lookups move
        assert self._occupied is not None  # set with the volume, above
        if tight == "hull" and self._hull is None:  # only when asked for: a 3D hull per TF change
            self._hull = (geo.occupied_hull(self._occupied[0], BLOCK, *self._occupied[1:]),)
        occupied = {
            "off": None,
            "hull": self._hull[0] if tight == "hull" and self._hull is not None else None,
            "bricks": (self._occupied[0], BLOCK, self._occupied[1]),
        }[tight]
        return {
            "classification": classification,
            "lit": lit,
            "surface": surface,
            "ring": ring,
            "occupied": occupied,
            "tight": tight,
        }

    def _upload_small(self, phase, opts):
        table = phase.gl_table()
        if table is not None and self._stale("phase_table", table.tobytes()):
            self._texture("phase_table", (len(table), 1), 1, table.tobytes(), holds=table.tobytes())
        if opts.perturb > 0 and self._stale("noise", opts.perturb_seed):
            noise = noise_texture(opts.perturb_seed)
            self._texture(
                "noise", (NOISE_SIZE,) * 3, 3, noise.tobytes(), repeat=True, holds=opts.perturb_seed
            )

    def _buffers(self, resolution, light_resolution, dtype, ring):
        """The eye buffer and the ring of light buffers, re-made when their shape changes."""
        bkey = (tuple(resolution), light_resolution, dtype, ring)
        if not self._stale("eye_fbo", bkey):
            return
        self._drop(
            "eye", "eye_fbo", *[n for n in self._gl if isinstance(n, str) and n.startswith("ring")]
        )
        eye = self._put("eye", self.ctx.texture(tuple(resolution), 4, dtype=dtype))
        for i in range(ring):
            lt = self._texture(f"ring{i}", (light_resolution,) * 2, 4, dtype=dtype)
            self._put(f"ring{i}_fbo", self.ctx.framebuffer([lt]))
        self._put("eye_fbo", self.ctx.framebuffer([eye]), bkey)

    def _classify(self, scene, classification, surface, dtype):
        """Pre-classify the voxels (and the gradient for surface shading) with classify.comp."""
        values = scene.values
        defines: dict[str, object] = {"IMAGE_FORMAT": "rgba32f" if dtype == "f4" else "rgba16f"}
        if classification == "post":
            defines["CLASSIFY_POST"] = 1
        if surface:
            defines["SURFACE"] = 1
        self._drop("eye_properties", "light_properties", "surface")
        if classification == "post" and not surface:
            return
        cs = self._program("classify", defines)
        self._gl["values"].use(0)
        self._gl["table"].use(1)
        _set(cs, "u_values", 0)
        _set(cs, "u_table", 1)
        _set(cs, "u_table_size", float(TABLE_SIZE))
        nz, ny, nx = values.shape
        _set(
            cs,
            "u_voxel_size",
            tuple(float(e) / n for e, n in zip(scene.volume.extent, (nx, ny, nz), strict=True)),
        )
        outputs = (["eye_properties", "light_properties"] if classification == "pre" else []) + (
            ["surface"] if surface else []
        )
        for name in outputs:
            unit = ("eye_properties", "light_properties", "surface").index(name)
            tex = self._texture(name, values.shape[::-1], 4, dtype=dtype)
            tex.bind_to_image(unit, read=False, write=True)
        cs.run((nx + 3) // 4, (ny + 3) // 4, (nz + 3) // 4)
        self.ctx.memory_barrier()

    def _occupancy(self, values, table, key) -> np.ndarray:
        if key not in self._brick_ranges:
            self._brick_ranges = {key: brick_ranges(values)}
        lo, hi = self._brick_ranges[key]
        return occupied_blocks(lo, hi, table)

    # -- a frame -----------------------------------------------------------------------------
    def _bind(self, plan: geo.FramePlan, scene, opts, state) -> dict:
        """Programs, vertex arrays, textures and uniforms for ``plan``."""
        defines = {**mode_defines(opts.mode), "MAX_TAPS": MAX_TAPS}
        if state["classification"] == "post":
            defines["CLASSIFY_POST"] = 1
        if opts.perturb > 0:
            defines["PERTURB"] = 1
        phase = scene.medium.phase
        model = (indirect_glsl(opts.indirect_model),) if opts.mode in INDIRECT_MODES else ()
        eye_defines = dict(defines, EYE_PASS=1, **({"SURFACE": 1} if state["surface"] else {}))
        progs = {
            "eye": self._program(
                "eye", eye_defines, (f"phase/{phase.type}.glsl", "phase_octave.glsl", *model)
            )
        }
        if state["lit"]:
            progs["light"] = self._program("light", dict(defines, LIGHT_PASS=1), model)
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
        # 5 noise, 6 phase table, 7 occupancy.
        units = {
            "u_table": ("table", 3),
            "u_surface": ("surface", 4),
            "u_noise": ("noise", 5),
            "u_phase_table": ("phase_table", 6),
            "u_occupancy": ("occupancy", 7),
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
        ring = [(self._gl[f"ring{i}"], self._gl[f"ring{i}_fbo"]) for i in range(plan.ring)]
        eye_fbo = self._gl["eye_fbo"]
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        eye_fbo.use()
        eye_fbo.clear(0.0, 0.0, 0.0, 0.0)
        for _, fbo in ring:
            fbo.clear(1.0, 1.0, 1.0, 1.0)
        eye_blend = (
            (moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA)
            if bound["back_lit"]
            else (moderngl.ONE_MINUS_DST_ALPHA, moderngl.ONE)
        )
        light_prog, eye_prog = bound["programs"].get("light"), bound["programs"]["eye"]
        vaos = bound["vaos"]
        # GL reads matrices by columns
        plane_map = np.ascontiguousarray(plan.plane_maps[0].transpose(0, 2, 1), dtype="f4")
        plane_w = np.ascontiguousarray(plan.plane_maps[1], dtype="f4")
        ctx.finish()
        # The light buffer arriving at slice k lives in ring slot k mod R. Light passes for a
        # chunk of slices run first (each reads slot k, writes slot k + 1), then the chunk's
        # observer passes, back to back into the eye buffer: the same values as alternating
        # the two passes slice by slice (chunk = 1), without switching targets every slice.
        start = time.perf_counter()
        for chunk in plan.chunks():
            if light_prog is not None and "light" in passes:
                ctx.disable(moderngl.BLEND)
                for k in chunk:
                    ring[(k + 1) % plan.ring][1].use()
                    ring[k % plan.ring][0].use(0)
                    _set(light_prog, "u_taps", plan.taps[k])
                    first, count = plan.light_ranges[k]
                    vaos["light"].render(moderngl.TRIANGLES, vertices=count, first=first)
            if "eye" in passes:
                eye_fbo.use()
                ctx.enable(moderngl.BLEND)
                ctx.blend_func = eye_blend
                for k in chunk:
                    first, count = plan.eye_ranges[k]
                    if count:
                        ring[k % plan.ring][0].use(0)
                        _set(eye_prog, "u_plane_map", plane_map[k])
                        _set(eye_prog, "u_plane_w", plane_w[k])
                        vaos["eye"].render(moderngl.TRIANGLES, vertices=count, first=first)
        ctx.finish()
        return time.perf_counter() - start

    def _read(self, camera, mode, k: int = 1) -> np.ndarray:
        """The eye buffer as (H, W, 3) linear radiance, row 0 at the top (or 1 − α as T);
        with ``k`` > 1, the mean of each pixel's k×k samples (a box filter)."""
        width, height = camera.resolution
        raw = np.frombuffer(self._gl["eye_fbo"].read(components=4, dtype="f4"), dtype="f4")
        rgba = raw.reshape(height * k, width * k, 4)[::-1]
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
