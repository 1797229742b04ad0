"""The GL objects of a :class:`~approx.renderer.Renderer`, and its uploads.

:class:`Resources` is the renderer's base: every GL object sits in ``_gl`` under a name and is
freed by ``_put`` (when replaced) or ``_drop``; ``_upload`` uploads only what changed since the
last frame — the volume, the transfer-function table and the pre-classification
(``classify.comp``), the occupied bricks, the phase table, the noise, the eye buffer and the
ring of light buffers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scenes.perturb import NOISE_SIZE, noise_texture
from scenes.settings import UNLIT_MODES
from scenes.transfer import TABLE_CHANNELS

from . import geometry as geo
from .context import set_uniform as _set
from .context import shader_source
from .proxy import BLOCK, brick_ranges, occupied_blocks
from .support import check_limits

TABLE_SIZE = 4096
#: The compute passes (``shaders/<kind>.comp``); the other programs are slice.vert + <kind>.frag.
COMPUTE = ("classify", "field")
#: The two rows of the transfer-function texture, as common.glsl's ``table_row`` reads them.
TABLE_ROWS = (
    ("albedo_r", "albedo_g", "albedo_b", "extinction"),
    ("indirect_r", "indirect_g", "indirect_b", "surface"),
)


def _folded(table: np.ndarray, density_scale: float) -> np.ndarray:
    """The transfer table with σt = density_scale × extinction formed in float32, for f16
    property textures that then hold σt itself (``common_uniforms`` sets
    ``u_density_scale = 1``): a large extinction with a small scale would overflow or round
    in f16 as separate factors."""
    out = table.copy()
    out[:, TABLE_CHANNELS.index("extinction")] *= np.float32(density_scale)
    return out


class Resources:
    """The GL objects a renderer holds and the uploads that fill them (a base of
    :class:`~approx.renderer.Renderer`, which sets these attributes up)."""

    ctx: Any  # moderngl.Context
    _gl: dict  # name -> GL object (textures, framebuffers, programs, …)
    _holds: dict  # name -> identity of the content it holds
    _brick_ranges: dict  # volume key -> per-brick (min, max) values (one entry)
    _occupied: tuple | None  # (occupancy, grid shape, extent) of the last classification
    _hull: tuple | None  # (its world-space hull,), built when tight_geometry asks
    _field_inputs: (
        dict  # inputs key -> the learned field's (Pyramid, cells) (one entry; approx/field.py)
    )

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

    def _program(self, kind: str, defines: dict, includes: tuple = (), generated: str = ""):
        name = ("program", kind, tuple(sorted(defines.items())), includes, generated)
        if name not in self._gl:
            if kind in COMPUTE:
                source = shader_source(f"{kind}.comp", defines, generated=generated)
                prog = self.ctx.compute_shader(source)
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
        gl_table = _folded(table, scene.medium.density_scale) if dtype == "f2" else table
        ckey = (vkey, gl_table.tobytes(), classification, surface)
        if self._stale("table", ckey):
            rows = np.stack(
                [gl_table[:, [TABLE_CHANNELS.index(c) for c in row]] for row in TABLE_ROWS]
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
        table = phase.gl_table(self.ctx.info["GL_MAX_TEXTURE_SIZE"])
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
