"""The Kniss et al. 2003 renderer: half-angle slicing with a ping-ponged light buffer.

Per slice k (planes swept along the slice axis h, front to back from the light):
  1. observer update: draw slice k's proxy polygon into the eye buffer, reading the light
     buffer (light arriving at slice k) — shaders ``slice.vert`` + ``eye.frag``;
  2. light update: draw slice k from the light into the other light buffer, attenuating the
     direct light and blurring + attenuating the indirect light — ``slice.vert`` + ``light.frag``.
The volume is uploaded once per :class:`Renderer`; new cameras, lights, transfer functions
and settings re-use it (a transfer-function change re-runs ``classify.comp`` on the GPU).
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

import scenes
from scenes import Image
from scenes.perturb import NOISE_SIZE, noise_texture

from . import geometry as geo
from . import settings as settings_mod
from .context import GLUnavailable, context, info, shader_source

MAX_TAPS = settings_mod.MAX_TAPS
TABLE_SIZE = 4096
PHASE_TABLE_SIZE = 512
PHASE_IDS = {"isotropic": 0, "hg": 1, "rayleigh": 2, "tabulated": 3}
MODE_IDS = {"full": 0, "direct": 1, "indirect": 2, "transmittance": 3, "unlit": 4}


def _set(prog, name, value):
    """Set a uniform if the compiler kept it (unused uniforms are optimised away)."""
    if name in prog:
        if isinstance(value, np.ndarray) and value.shape == (4, 4):
            prog[name].write(np.ascontiguousarray(value.T, dtype="f4").tobytes())
        elif isinstance(value, np.ndarray):
            prog[name].write(np.ascontiguousarray(value, dtype="f4").tobytes())
        else:
            prog[name].value = value


class Renderer:
    """Holds the GL resources for one volume; :meth:`render` draws frames of it.

    ``Renderer(scene, **settings)``; ``render(scene=None, **settings) -> Image``. A new scene
    with the same volume re-uses the uploaded grid.
    """

    def __init__(self, scene, ctx=None, **settings):
        self.ctx = ctx or context()
        self.scene = scenes.load(scene)
        self.defaults = settings
        self._programs: dict = {}
        self._textures: dict = {}
        self._volume_key = None
        self._classified_key = None
        self._buffers_key = None
        self._ring: list = []          # (texture, framebuffer) light buffers
        self._eye_fbo = None
        self._small_keys: dict = {}    # what the phase table and noise texture hold

    # -- public ------------------------------------------------------------------------------
    def settings_for(self, scene, overrides: dict) -> settings_mod.Settings:
        """The settings of a frame: defaults < the scene's [approx] < Renderer(...) < render(...)."""
        table = settings_mod.make(scene.approx, scene.source, "approx.")
        return table.replace(**{**self.defaults, **overrides})

    def render(self, scene=None, **settings) -> Image:
        if scene is not None:
            self.scene = scenes.load(scene)
        scene = self.scene
        opts = self.settings_for(scene, settings)
        if scene.light.type == "environment" and opts.mode not in ("transmittance",):
            raise geo.UnsupportedGeometry("the Kniss model has no environment lighting; use a "
                                          "directional or point light")
        t0 = time.perf_counter()
        self._prepare(scene, opts)
        t_upload = time.perf_counter() - t0
        frame = self._draw(scene, opts)
        pixels = frame.pop("pixels")
        meta = {
            "renderer": "approx",
            "settings": opts.as_dict(),
            "classification": opts.classification or scene.transfer.classification,
            "gl": info(),
            "llvmpipe_threads": os.environ.get("LP_NUM_THREADS"),
            "upload_s": t_upload,
            **frame,
            "scene": scene.describe(),
            "scene_hash": scene.hash(),
        }
        return Image(pixels, json.loads(json.dumps(meta, default=float)))

    def release(self):
        """Free every GL object this renderer made."""
        fbos = [fbo for _, fbo in self._ring] + ([self._eye_fbo] if self._eye_fbo else [])
        for obj in list(self._programs.values()) + list(self._textures.values()) + fbos:
            obj.release()
        self._programs.clear()
        self._textures.clear()
        self._ring, self._eye_fbo, self._small_keys = [], None, {}
        self._volume_key = self._classified_key = self._buffers_key = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    # -- resources ----------------------------------------------------------------------------
    def _dtype(self, opts):
        return "f4" if opts.precision == "f32" else "f2"

    def _program(self, kind: str, defines: dict):
        key = (kind, tuple(sorted(defines.items())))
        if key not in self._programs:
            if kind == "classify":
                self._programs[key] = self.ctx.compute_shader(shader_source("classify.comp", defines))
            else:
                self._programs[key] = self.ctx.program(
                    vertex_shader=shader_source("slice.vert", defines),
                    fragment_shader=shader_source(f"{kind}.frag", defines))
        return self._programs[key]

    def _texture(self, name, size, components, data=None, dtype="f4", *, nearest=False,
                 repeat=False):
        """Create texture ``name`` (2D, or 3D for a 3-tuple ``size`` = (x, y, z)), replacing
        any old one; linear (or nearest) filtering, clamp-to-edge (or repeat)."""
        import moderngl

        make = self.ctx.texture3d if len(size) == 3 else self.ctx.texture
        tex = make(size, components, data, dtype=dtype)
        mode = moderngl.NEAREST if nearest else moderngl.LINEAR
        tex.filter = (mode, mode)
        tex.repeat_x = tex.repeat_y = repeat
        if len(size) == 3:
            tex.repeat_z = repeat
        self._replace(name, tex)
        return tex

    def _texture3d(self, name, shape_zyx, components, dtype, data=None):
        return self._texture(name, tuple(shape_zyx[::-1]), components, data, dtype)

    def _check_limits(self, shape, opts, surface):
        limit = self.ctx.info["GL_MAX_3D_TEXTURE_SIZE"]
        if max(shape) > limit:
            raise GLUnavailable(f"the volume's {max(shape)} voxels along one axis exceed "
                                f"GL_MAX_3D_TEXTURE_SIZE = {limit}")
        bytes_per = 4 if opts.precision == "f32" else 2
        per_voxel = bytes_per * (1 + 4 * (2 + surface))
        need = int(np.prod(shape)) * per_voxel
        avail = _available_memory()
        if avail is not None and need > 0.8 * avail:
            raise GLUnavailable(f"the volume's textures need {need / 2**30:.1f} GiB, more than 80% "
                                f"of the {avail / 2**30:.1f} GiB of memory available")

    def _prepare(self, scene, opts):
        classification = opts.classification or scene.transfer.classification
        surface = opts.surface and any(p.surface > 0 for p in scene.transfer.points) \
            and opts.mode not in ("transmittance", "unlit")
        values = scene.values
        dtype = self._dtype(opts)
        self._check_limits(values.shape, opts, surface)
        vkey = (scene.volume.key, dtype)
        if vkey != self._volume_key:
            data = np.ascontiguousarray(values, dtype=np.float32 if dtype == "f4" else np.float16)
            self._texture3d("values", values.shape, 1, dtype, data.tobytes())
            self._volume_key, self._classified_key = vkey, None

        table = scene.table(TABLE_SIZE)
        ckey = (vkey, table.tobytes(), classification, surface)
        if ckey != self._classified_key:
            rows = np.stack([table[:, :4], table[:, 4:]])          # (2, N, 4)
            self._texture("table", (TABLE_SIZE, 2), 4, rows.astype("f4").tobytes())
            self._classify(scene, opts, classification, surface, dtype)
            occupancy = occupied_blocks(values, table, scene.volume.key)
            self._texture("occupancy", occupancy.shape[::-1], 1, occupancy.tobytes(), "f1", nearest=True)
            self._classified_key = ckey

        phase = scene.medium.phase
        if phase.type == "tabulated" and self._small_keys.get("phase_table") != phase.values:
            mu = np.linspace(-1.0, 1.0, PHASE_TABLE_SIZE)
            self._texture("phase_table", (PHASE_TABLE_SIZE, 1), 1, phase(mu).astype("f4").tobytes())
            self._small_keys["phase_table"] = phase.values
        if opts.perturb > 0 and self._small_keys.get("noise") != opts.perturb_seed:
            noise = noise_texture(opts.perturb_seed)
            self._texture("noise", (NOISE_SIZE,) * 3, 3, noise.tobytes(), repeat=True)
            self._small_keys["noise"] = opts.perturb_seed

        width, height = scene.camera.resolution
        ring = min(opts.chunk, opts.slices) + 1
        bkey = (width, height, opts.light_resolution, dtype, ring)
        if bkey != self._buffers_key:
            for name in [n for n in self._textures if n == "eye" or n.startswith("ring")]:
                self._textures.pop(name).release()
            for fbo in [fbo for _, fbo in self._ring] + ([self._eye_fbo] if self._eye_fbo else []):
                fbo.release()
            self._textures["eye"] = self.ctx.texture((width, height), 4, dtype=dtype)
            self._ring = []
            for i in range(ring):
                lt = self._texture(f"ring{i}", (opts.light_resolution,) * 2, 4, dtype=dtype)
                self._ring.append((lt, self.ctx.framebuffer([lt])))
            self._eye_fbo = self.ctx.framebuffer([self._textures["eye"]])
            self._buffers_key = bkey
        self._surface = surface
        self._classification = classification

    def _replace(self, name, tex):
        old = self._textures.pop(name, None)
        if old is not None:
            old.release()
        self._textures[name] = tex

    def _classify(self, scene, opts, classification, surface, dtype):
        values = scene.values
        defines = {"IMAGE_FORMAT": "rgba32f" if dtype == "f4" else "rgba16f"}
        if classification == "post":
            defines["CLASSIFY_POST"] = 1
        if surface:
            defines["SURFACE"] = 1
        for name in ("eye_properties", "light_properties", "surface"):
            old = self._textures.pop(name, None)
            if old is not None:
                old.release()
        if classification == "post" and not surface:
            return
        cs = self._program("classify", defines)
        self._textures["values"].use(0)
        self._textures["table"].use(1)
        _set(cs, "u_values", 0)
        _set(cs, "u_table", 1)
        _set(cs, "u_table_size", float(TABLE_SIZE))
        nz, ny, nx = values.shape
        _set(cs, "u_voxel_size", tuple(float(e) / n for e, n in zip(scene.volume.extent, (nx, ny, nz))))
        if classification == "pre":
            self._texture3d("eye_properties", values.shape, 4, dtype).bind_to_image(0, read=False, write=True)
            self._texture3d("light_properties", values.shape, 4, dtype).bind_to_image(1, read=False, write=True)
        if surface:
            self._texture3d("surface", values.shape, 4, dtype).bind_to_image(2, read=False, write=True)
        cs.run((nx + 3) // 4, (ny + 3) // 4, (nz + 3) // 4)
        self.ctx.memory_barrier()

    # -- a frame ----------------------------------------------------------------------------
    def _draw(self, scene, opts, passes=("eye", "light")) -> dict:
        import moderngl

        ctx = self.ctx
        ctx.finish()
        frame_start = time.perf_counter()
        cam, light = scene.camera, scene.light
        extent = scene.volume.extent
        lit = opts.mode not in ("transmittance", "unlit")
        v = geo.view_direction(cam)
        l = geo.light_direction(light) if light.type != "environment" else v
        slicing = geo.choose_slicing(v, l, extent, opts.slices, opts.half_angle, lit)
        geo.check_eye_order(cam, extent, slicing)
        view_proj, eye = geo.camera_matrices(cam, extent)
        blur_per_slice = opts.blur_radius / np.sqrt(opts.slices)
        proj = geo.light_projection(light, extent, slicing, blur_per_slice, opts.light_resolution) \
            if lit else None

        # Proxy geometry for every slice. Eye: the box–plane polygon. Light pass k writes the
        # ring slot last written R slices ago, so it must cover every texel whose light ray
        # was inside the box at slices k − R + 1 .. k: the hull of those polygons as seen from
        # the light (a slab of the box), lifted onto plane k.
        ring = len(self._ring)
        eye_margin = 1e-3 * float(np.linalg.norm(extent))
        planes = [slicing.plane(k) for k in range(opts.slices)]
        polygons = geo.slice_polygons(extent, slicing.h, planes)
        eye_tris = [geo.fan_triangles(geo.expand_polygon(p, eye_margin)) for p in polygons]
        light_tris = []
        if lit:
            corners = geo.box_corners(extent)
            along = corners @ slicing.h
            for k in range(opts.slices):
                # the slab of box between planes k0 and k: its two polygons and the corners between
                k0 = max(0, k - ring + 1)
                between = corners[(along > planes[k0]) & (along < planes[k])]
                slab = np.concatenate([polygons[k0], polygons[k], between])
                if len(slab) < 3:
                    light_tris.append(np.zeros((0, 3)))
                    continue
                hull = geo.expand_polygon(geo.convex_hull_2d(proj.to_ndc(slab)), 4.0 / opts.light_resolution)
                light_tris.append(geo.fan_triangles(proj.lift_to_plane(hull, slicing.h, planes[k])))
        eye_vbo, eye_ranges = self._vertex_buffer(eye_tris)
        light_vbo, light_ranges = self._vertex_buffer(light_tris) if lit else (None, None)

        defines = {"MODE": MODE_IDS[opts.mode], "MAX_TAPS": MAX_TAPS,
                   **{f"MODE_{m.upper()}": i for m, i in MODE_IDS.items()}}
        if self._classification == "post":
            defines["CLASSIFY_POST"] = 1
        if opts.perturb > 0:
            defines["PERTURB"] = 1
        eye_defines = dict(defines, **({"SURFACE": 1} if self._surface else {}))
        eye_prog = self._program("eye", eye_defines)
        light_prog = self._program("light", defines) if lit else None
        progs = [p for p in (eye_prog, light_prog) if p is not None]

        # Texture units: 0 light buffer, 1/2 properties (or 1 scalar), 3 table, 4 surface,
        # 5 noise, 6 phase table, 7 occupancy.
        units = {"u_table": ("table", 3), "u_surface": ("surface", 4), "u_noise": ("noise", 5),
                 "u_phase_table": ("phase_table", 6), "u_occupancy": ("occupancy", 7)}
        if self._classification == "post":
            units["u_scalar"] = ("values", 1)
        else:
            units.update(u_eye_properties=("eye_properties", 1), u_light_properties=("light_properties", 2))
        for uniform, (tex, unit) in units.items():
            if tex in self._textures:
                self._textures[tex].use(unit)
            for p in progs:
                _set(p, uniform, unit)
        phase = scene.medium.phase
        common = {
            "u_extent": tuple(map(float, extent)),
            "u_density_scale": float(scene.medium.density_scale),
            "u_perturb": float(opts.perturb),
            "u_perturb_frequency": float(opts.perturb_frequency),
            "u_table_size": float(TABLE_SIZE),
            "u_phase_type": PHASE_IDS[phase.type],
            "u_phase_g": float(getattr(phase, "g", 0.0)),
            "u_phase_table_size": float(PHASE_TABLE_SIZE),
            "u_point_light": light.type == "point",
            "u_light_direction": tuple(map(float, geo.light_direction(light))) if light.type != "environment" else (0.0, 0.0, 1.0),
            "u_light_position": tuple(map(float, light.position or (0.0, 0.0, 0.0))),
            "u_light_power": tuple(map(float, light.irradiance or light.intensity or light.radiance)),
            "u_slice_axis": tuple(map(float, slicing.h)),
            "u_slice_spacing": float(slicing.spacing),
            "u_physical_opacity": opts.opacity == "physical",
            "u_light_matrix": proj.matrix if lit else np.eye(4),
            "u_light_buffer": 0,
        }
        for p in progs:
            for name, value in common.items():
                _set(p, name, value)
        _set(eye_prog, "u_mvp", view_proj)
        _set(eye_prog, "u_orthographic", cam.type == "orthographic")
        _set(eye_prog, "u_eye", tuple(map(float, eye if eye is not None else (0.0, 0.0, 0.0))))
        _set(eye_prog, "u_forward", tuple(map(float, cam.forward)))
        _set(eye_prog, "u_use_phase", opts.phase)
        _set(eye_prog, "u_blinn_phong", tuple(opts.blinn_phong))
        eye_vao = ctx.vertex_array(eye_prog, [(eye_vbo, "3f", "in_position")])
        if lit:
            _set(light_prog, "u_mvp", proj.matrix)
            _set(light_prog, "u_tap_count", opts.blur_taps)
            _set(light_prog, "u_indirect_scale", float(opts.indirect_scale))
            light_vao = ctx.vertex_array(light_prog, [(light_vbo, "3f", "in_position")])

        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        eye_fbo = self._eye_fbo
        eye_fbo.use()
        eye_fbo.clear(0.0, 0.0, 0.0, 0.0)
        for _, fbo in self._ring:
            fbo.clear(1.0, 1.0, 1.0, 1.0)
        eye_blend = (moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA) if slicing.back_lit \
            else (moderngl.ONE_MINUS_DST_ALPHA, moderngl.ONE)
        taps = np.zeros((opts.slices, MAX_TAPS, 2), dtype="f4")
        if lit:
            for k in range(opts.slices):
                taps[k, : opts.blur_taps] = geo.blur_taps(opts.blur_taps, blur_per_slice, k, proj.half)
        ctx.finish()

        # The light buffer arriving at slice k lives in ring slot k mod R. Light passes for a
        # chunk of slices run first (each reads slot k, writes slot k + 1), then the chunk's
        # observer passes, back to back into the eye buffer: the same values as alternating
        # the two passes slice by slice (chunk = 1), without switching targets every slice.
        start = time.perf_counter()
        for first in range(0, opts.slices, ring - 1):
            chunk = range(first, min(first + ring - 1, opts.slices))
            if lit and "light" in passes:
                ctx.disable(moderngl.BLEND)
                for k in chunk:
                    self._ring[(k + 1) % ring][1].use()
                    self._ring[k % ring][0].use(0)
                    _set(light_prog, "u_taps", taps[k])
                    light_vao.render(moderngl.TRIANGLES, vertices=light_ranges[k][1],
                                     first=light_ranges[k][0])
            if "eye" in passes:
                eye_fbo.use()
                ctx.enable(moderngl.BLEND)
                ctx.blend_func = eye_blend
                for k in chunk:
                    if eye_ranges[k][1]:
                        self._ring[k % ring][0].use(0)
                        eye_vao.render(moderngl.TRIANGLES, vertices=eye_ranges[k][1],
                                       first=eye_ranges[k][0])
        ctx.finish()
        passes_s = time.perf_counter() - start

        raw = np.frombuffer(eye_fbo.read(components=4, dtype="f4"), dtype="f4")
        rgba = raw.reshape(cam.resolution[1], cam.resolution[0], 4)[::-1]
        if opts.mode == "transmittance":
            pixels = np.repeat(1.0 - rgba[..., 3:4], 3, axis=2)
        else:
            pixels = rgba[..., :3].copy()
        eye_vao.release()
        eye_vbo.release()
        if lit:
            light_vao.release()
            light_vbo.release()
        return {
            "pixels": pixels,
            "frame_s": time.perf_counter() - frame_start,   # geometry, passes, read-back
            "passes_s": passes_s,
            "slice_axis": slicing.h.tolist(),
            "slice_spacing": slicing.spacing,
            "compositing": "over (back to front)" if slicing.back_lit else "under (front to back)",
        }

    def _vertex_buffer(self, triangle_lists):
        ranges, first = [], 0
        for tris in triangle_lists:
            ranges.append((first, len(tris)))
            first += len(tris)
        data = np.concatenate([t for t in triangle_lists if len(t)] or [np.zeros((3, 3))])
        return self.ctx.buffer(data.astype("f4").tobytes()), ranges


BLOCK = 8
_value_ranges: dict = {}


def occupied_blocks(values: np.ndarray, table: np.ndarray, key: str) -> np.ndarray:
    """Empty-space skipping: 1 for every BLOCK³ brick whose values can reach a non-zero
    extinction, dilated by one brick so that trilinear footprints across brick faces are
    covered; 0 bricks are skipped exactly (σt = 0 there). ``[z, y, x]`` uint8."""
    if key not in _value_ranges:
        pad = [(0, (-n) % BLOCK) for n in values.shape]
        v = np.pad(values, pad, mode="edge")
        bz, by, bx = (n // BLOCK for n in v.shape)
        blocks = v.reshape(bz, BLOCK, by, BLOCK, bx, BLOCK)
        _value_ranges.clear()
        _value_ranges[key] = (blocks.min(axis=(1, 3, 5)), blocks.max(axis=(1, 3, 5)))
    lo, hi = _value_ranges[key]
    size = len(table)
    extinction = table[:, 3]
    i = np.clip(np.floor(lo * (size - 1)).astype(int), 0, size - 1)
    j = np.clip(np.ceil(hi * (size - 1)).astype(int), 0, size - 1)
    nonzero = np.flatnonzero(extinction > 0)
    if len(nonzero) == 0:
        return np.zeros(lo.shape, np.uint8)
    # an interval holds a non-zero entry iff the first non-zero index at or after i is <= j
    next_nonzero = np.searchsorted(nonzero, i)
    hit = (next_nonzero < len(nonzero)) & (nonzero[np.minimum(next_nonzero, len(nonzero) - 1)] <= j)
    occ = hit.astype(np.uint8)
    for axis in range(3):    # separable 3×3×3 dilation
        grown = occ.copy()
        for shift in (1, -1):
            grown = np.maximum(grown, np.roll(occ, shift, axis=axis) * _not_wrapped(occ.shape, axis, shift))
        occ = grown
    return np.ascontiguousarray(occ * 255, dtype=np.uint8)


def _not_wrapped(shape, axis, shift):
    mask = np.ones(shape, np.uint8)
    index = [slice(None)] * 3
    index[axis] = 0 if shift == 1 else -1
    mask[tuple(index)] = 0
    return mask


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def render(scene, **settings) -> Image:
    """One frame of ``scene`` (anything :func:`scenes.load` takes) with the given settings."""
    with Renderer(scene, **settings) as r:
        return r.render()
