"""The learned multiple-scattering field on the GPU (``indirect_model = "learned"``).

``field.comp`` evaluates ``scenes/field.py``'s descriptor and network at every cell centre of
an R³ grid over the box (R = ``field_resolution``) and writes φ̃ and Ẽ (light frame) per channel,
as log φ̃ and Ẽ/φ̃ (``scenes.field.stored``), into three RGBA32F 3D textures that the observer
pass (``indirect/learned.glsl``) samples trilinearly in that form. Two caches keep the work off
camera-only frames:

- the inputs — the box-filtered σt levels and the albedo grid (``scenes.stencil.pyramid``, on
  the CPU in float64, uploaded as float32) — re-made when the volume, the transfer function,
  the density scale or R changes (:func:`inputs_key`);
- the field itself — one compute dispatch — re-run when, besides those, the light's direction
  or position, the phase's mean cosine or the network changes (:func:`field_key`). The light's
  power is not in the key: the field is normalised by the unattenuated irradiance.

A model says it needs the field with ``needs_field = True`` (``scenes/indirect.py``); the
renderer then calls :func:`update_field` and binds :data:`FIELD_UNITS`.
"""

from __future__ import annotations

import hashlib
import json
import time

import numpy as np

from scenes import field as learned
from scenes import stencil
from scenes.transfer import classify_values

from . import geometry as geo
from .context import set_uniform as _set
from .mlp import network_glsl
from .proxy import occupied_blocks
from .resources import TABLE_SIZE

#: The field's textures, one per channel (r, g, b): (log φ̃, (Ẽ·l, Ẽ·t₁, Ẽ·t₂)/φ̃) — the form the
#: observer pass interpolates (``scenes.field.stored``); and the units the
#: observer pass reads them on (a grey field: ``u_field_r`` alone, ``FIELD_GREY``).
FIELD_TEXTURES = ("field_r", "field_g", "field_b")
FIELD_UNITS = {
    f"u_{name}": (name, unit) for name, unit in zip(FIELD_TEXTURES, range(8, 11), strict=True)
}
#: The compute pass's inputs, uniform → texture (units 8…): the padded σt levels, the padded
#: absorption levels (RGB, with σt in alpha), the albedo.
INPUT_TEXTURES = {
    **{f"u_mip{level}": f"field_mip{level}" for level in range(stencil.LEVELS)},
    **{f"u_absorb{level}": f"field_absorb{level}" for level in range(stencil.LEVELS)},
    "u_field_albedo": "field_albedo",
}
#: ``field.comp``'s work group: invocations, one per cell of the list.
LOCAL_SIZE = 64


def defines(net: learned.Network, descriptor: bool = False, channels: int = 3) -> dict:
    """``field.comp``'s ``#define``s for ``net`` (its width; the weights themselves are compiled
    in as ``approx.mlp.network_glsl``) and ``channels`` (1: the program for grey cells, 3: the
    others)."""
    out = {
        "FIELD_FEATURES": len(learned.DESCRIPTOR),
        "FIELD_WIDTH": net.width,
        "FIELD_LEVELS": stencil.LEVELS,
        "FIELD_STENCIL": len(stencil.STENCIL),
        "FIELD_TAU": learned.DESCRIPTOR.index("tau_light"),
        "FIELD_CHANNEL": learned.DESCRIPTOR.index(stencil.CHANNEL_FEATURES[0]),
        "FIELD_CHANNEL_COUNT": len(stencil.CHANNEL_FEATURES),
        "FIELD_G": learned.DESCRIPTOR.index("g"),
        "MARCH_STEPS": stencil.MARCH_STEPS,
        "MARCH_LEVEL": stencil.MARCH_LEVEL,
        "LOCAL_SIZE": LOCAL_SIZE,
        "CHANNELS": channels,
    }
    if descriptor:
        out["WRITE_DESCRIPTOR"] = 1
    return out


def _digest(*parts) -> str:
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()


def inputs_key(scene, resolution: int) -> str:
    """What the σt levels and the albedo grid depend on: the volume, the transfer function, the
    density scale and R."""
    transfer = scene.describe()["transfer"]
    return _digest(scene.volume.key, transfer, scene.medium.density_scale, resolution)


def field_key(scene, resolution: int, net: learned.Network) -> str:
    """What the field depends on: :func:`inputs_key`, the light's type, direction and
    position, the phase's mean cosine and the network's weights."""
    light = scene.light
    return _digest(
        inputs_key(scene, resolution),
        light.type,
        light.direction,
        light.position,
        float(scene.medium.phase.mean_cosine()),
        hashlib.sha256(net.digest()).hexdigest(),
        net.width,
        net.blocks,
    )


def _rgba(grid: np.ndarray) -> np.ndarray:
    """An RGB grid ``[z, y, x, 3]`` as RGBA (its red channel repeated in alpha), contiguous."""
    return np.ascontiguousarray(np.concatenate([grid, grid[..., :1]], -1))


def upload_inputs(res, pyr: stencil.Pyramid, holds=None) -> None:
    """The padded σt levels, the padded absorption levels with σt in alpha (where ``field.comp``
    reads both at one point, one fetch) and the albedo grid as float32 3D textures (linear,
    clamp)."""
    for level, grid in enumerate(pyr.sigma):
        res._texture(f"field_mip{level}", grid.shape[::-1], 1, grid.tobytes(), "f4", holds=holds)
    for level, (absorb, sigma) in enumerate(zip(pyr.absorb, pyr.sigma, strict=True)):
        rgba = np.ascontiguousarray(np.concatenate([absorb, sigma[..., None]], -1))
        res._texture(f"field_absorb{level}", rgba.shape[2::-1], 4, rgba.tobytes(), holds=holds)
    albedo = _rgba(pyr.albedo)
    res._texture("field_albedo", albedo.shape[2::-1], 4, albedo.tobytes(), "f4", holds=holds)


def _support(n: int, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Per field cell i along an axis of ``n`` voxels: the first and last voxel (clamped) that a
    trilinear sample can mix anywhere the field's cell i is read — its trilinear support, the
    interval [(i − ½)/R, (i + 3/2)/R) of volume coordinates, unbounded at the two edge cells
    (clamp-to-edge) — widened by 10⁻³ voxel against rounding."""
    i = np.arange(resolution)
    first = np.floor((i - 0.5) / resolution * n - 0.5 - 1e-3).astype(np.int64)
    last = np.floor((i + 1.5) / resolution * n - 0.5 + 1e-3).astype(np.int64) + 1
    first[0], last[-1] = 0, n - 1
    return np.clip(first, 0, n - 1), np.clip(last, 0, n - 1)


def needed_cells(values: np.ndarray, table: np.ndarray, resolution: int) -> np.ndarray:
    """The field's cells some eye sample with σt > 0 reads, as flat indices ((z·R + y)·R + x).

    The observer pass reads the field trilinearly at a sample's volume coordinate (perturbed or
    not) and multiplies what it reads by the sample's α = 1 − exp(−σt·Δ) (``eye.frag``), σt
    looked up at that same coordinate, trilinear, pre- or post-classified. A cell is read only
    by samples in its trilinear support (:func:`_support`); every σt a sample there can take
    comes from a value in [lo, hi], the range of the voxels it can mix; where ``table`` has no
    non-zero extinction over that range (``approx.proxy.occupied_blocks``, the test empty-space
    skipping uses; the range widened by 10⁻³ of a table entry against the GPU's float32
    v·(N − 1)) α = 0 for all of them, and the cell provably contributes nothing: it is skipped
    (left 0).

    Parameters
    ----------
    values : numpy.ndarray
        The volume's values ``[z, y, x]`` (the renderer's ``values`` texture: float32, or
        rounded to float16 — both are covered).
    table : numpy.ndarray
        The transfer-function table (``scene.table(TABLE_SIZE)``).
    resolution : int
        R, the field's cells per side.

    Returns
    -------
    numpy.ndarray
        uint32 flat indices, ascending.
    """
    lo = np.asarray(values, dtype=np.float32)
    rounded = lo.astype(np.float16).astype(np.float32)  # the f16 precision's values texture
    lo, hi = np.minimum(lo, rounded), np.maximum(lo, rounded)
    for axis in range(3):
        first, last = _support(values.shape[axis], resolution)
        lo = _windows(lo, axis, first, last, np.min)
        hi = _windows(hi, axis, first, last, np.max)
    # a thousandth of a table entry more on each side: the GPU forms v·(N − 1) in float32;
    # not past an exact 0, which it forms exactly (every mix of voxels ≥ 0, or of voxels ≤ 0,
    # keeps its sign, and 0·(N − 1) is 0): a window of zeros, the empty space around a solid
    # whose table is 0 at 0, stays skipped
    margin = 1e-3 / (len(table) - 1)
    lo = np.where(lo == 0, lo, lo - margin)
    hi = np.where(hi == 0, hi, hi + margin)
    return np.flatnonzero(occupied_blocks(lo, hi, table)).astype(np.uint32)


def _windows(grid: np.ndarray, axis: int, first, last, reduce) -> np.ndarray:
    """``reduce`` (``np.min``, ``np.max``, ``np.all``) of ``grid`` over the index windows
    [first[i], last[i]] along ``axis``: the axis's length becomes ``len(first)``."""
    g = np.moveaxis(grid, axis, 0)
    out = np.stack([reduce(g[a : b + 1], axis=0) for a, b in zip(first, last, strict=True)])
    return np.moveaxis(out, 0, axis)


def _grey(grid: np.ndarray) -> np.ndarray:
    return (grid[..., 0] == grid[..., 1]) & (grid[..., 1] == grid[..., 2])


def grey_cells(pyr: stencil.Pyramid) -> np.ndarray:
    """``[z, y, x]`` bool (R³): the cells where every per-channel feature ``field.comp`` reads
    is grey, so that one evaluation of the network is the three channels' exactly: the
    trilinear albedo lookup at the cell centre (the cell and its 26 neighbours, clamped, have
    r = g = b), and the absorption levels, which the march toward the light reads far from
    the cell — so the cells count only where every absorption level is grey throughout (the
    volume's absorbing voxels all grey)."""
    if not all(_grey(level).all() for level in pyr.absorb):
        return np.zeros(pyr.albedo.shape[:3], dtype=bool)
    grey = _grey(pyr.albedo)
    for axis in range(3):
        i = np.arange(grey.shape[axis])
        grey = _windows(grey, axis, np.maximum(i - 1, 0), np.minimum(i + 1, len(i) - 1), np.all)
    return grey


def compute(
    res, light, extent, g: float, net, pyr, descriptor: bool = False, cells=None, grey=None
):
    """Run ``field.comp`` into the field's textures (made here, R = the albedo grid's side).

    Parameters
    ----------
    res : approx.resources.Resources
        The renderer whose context and GL objects to use (the inputs uploaded).
    light : scenes.Light
        Directional or point.
    extent : sequence of float
        The box, world units.
    g : float
        The phase's mean cosine (the ``g`` feature).
    net : scenes.field.Network
        The network.
    pyr : scenes.stencil.Pyramid
        The inputs (for R and c; :func:`upload_inputs` uploaded them).
    descriptor : bool
        Also return every descriptor the pass computed: float32 (R³, 3, F), [z, y, x] order
        (zeros for the cells not evaluated).
    cells : numpy.ndarray, optional
        The flat indices ((z·R + y)·R + x) of the cells to evaluate (:func:`needed_cells`); the
        others hold 0. All of them by default.
    grey : numpy.ndarray, optional
        Per listed cell, bool: :func:`grey_cells` there (made here if not given; a light change
        reuses the inputs', so that it costs no CPU pass over the grid).
    """
    network = network_glsl(net)
    resolution = pyr.albedo.shape[0]
    if cells is None:
        cells = np.arange(resolution**3, dtype=np.uint32)
    cells = np.asarray(cells, dtype=np.uint32)
    if grey is None:
        grey = grey_cells(pyr).ravel()[cells]
    # The dispatch writes every listed cell; the others must read 0. Textures made for this
    # size and cell list already hold those zeros (nothing else writes them), so a light
    # change keeps them instead of uploading R³ zeros again (0.1 s at 128³ on llvmpipe).
    layout = (resolution, hashlib.sha256(cells.tobytes()).hexdigest())
    if any(res._stale(name, layout) for name in FIELD_TEXTURES[1:]) or "field_r" not in res._gl:
        zeros = None if len(cells) == resolution**3 else bytes(16 * resolution**3)
        for name in FIELD_TEXTURES:
            res._texture(name, (resolution,) * 3, 4, zeros, dtype="f4", holds=layout)
    for unit, name in enumerate(FIELD_TEXTURES):
        res._gl[name].bind_to_image(unit, read=False, write=True)
    out = None
    if descriptor:
        size = resolution**3 * 3 * len(learned.DESCRIPTOR) * 4
        out = res._put("field_descriptor", res.ctx.buffer(bytes(size)))
        out.bind_to_storage_buffer(1)
    direction = geo.light_direction(light) if light.type == "directional" else (0.0, 0.0, 1.0)
    uniforms = {
        "u_extent": tuple(map(float, extent)),
        "u_resolution": resolution,
        "u_cell": float(pyr.cell),
        "u_g": float(g),
        "u_point_light": light.type == "point",
        "u_light_direction": tuple(map(float, direction)),
        "u_light_position": tuple(map(float, light.position or (0.0, 0.0, 0.0))),
    }
    for channels, part in ((1, cells[grey]), (3, cells[~grey])):
        if len(part) == 0:
            continue  # a program only for the cells that need it: one compile for grey media
        cs = res._program("field", defines(net, descriptor, channels), generated=network)
        for unit, (uniform, name) in enumerate(INPUT_TEXTURES.items(), start=8):
            res._gl[name].use(unit)
            _set(cs, uniform, unit)
        for name, value in {**uniforms, "u_count": len(part)}.items():
            _set(cs, name, value)
        index = res._put(f"field_cells{channels}", res.ctx.buffer(part.tobytes()))
        index.bind_to_storage_buffer(2)
        cs.run(-(-len(part) // LOCAL_SIZE))
        res.ctx.memory_barrier()
    res.ctx.finish()
    if out is None:
        return None
    return np.frombuffer(out.read(), dtype="f4").reshape(-1, 3, len(learned.DESCRIPTOR))


def read_field(res, raw: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The field's textures read back: φ̃ ``[z, y, x, 3]`` and Ẽ ``[z, y, x, 3 channels, 3]``
    (light frame), as ``scenes.field.field_grid`` returns them; with ``raw``, what the textures
    hold, log φ̃ and Ẽ/φ̃ (``scenes.field.stored``; 0 in the cells not evaluated)."""
    grids = []
    for name in FIELD_TEXTURES:
        tex = res._gl[name]
        grids.append(np.frombuffer(tex.read(), dtype="f4").reshape(*tex.size[::-1], 4))
    channels = np.stack(grids, -2)  # [z, y, x, channel, output]
    log_phi, ratio = channels[..., 0].copy(), channels[..., 1:].copy()
    if raw:
        return log_phi, ratio
    phi, e = learned.unstored(log_phi, ratio)
    return phi.astype(np.float32), e.astype(np.float32)


def write_field(res, phi, E, cells) -> None:
    """Overwrite the field's textures at ``cells`` (flat indices, as :func:`needed_cells`) with
    φ̃ (n, 3) and Ẽ (n, 3 channels, 3: light frame) in :func:`read_field`'s form — for a field
    from elsewhere (``tools/oracle_field.py`` puts probes there); the renderer keeps it until the
    field's key changes (a light, transfer or volume change)."""
    log_phi, ratio = learned.stored(phi, E)
    cells = np.asarray(cells)
    for channel, name in enumerate(FIELD_TEXTURES):
        tex = res._gl[name]
        texels = np.frombuffer(tex.read(), dtype="f4").reshape(-1, 4).copy()
        texels[cells, 0] = log_phi[:, channel]
        texels[cells, 1:] = ratio[:, channel]
        tex.write(texels.astype("f4").tobytes())


def update_field(res, scene, opts) -> dict:
    """The renderer's hook: the field for this frame, computed only when :func:`field_key`
    changed (on the cells :func:`needed_cells` keeps). Returns ``{"computed": bool, "s":
    seconds, "resolution": R, "grey": bool}`` for the frame's meta (``grey``: every evaluated
    cell is grey, the observer pass reads one texture), and ``"cells"``, how many were
    evaluated, when computed.

    Raises
    ------
    scenes.SettingsError
        The weights file (``learned_weights``) is missing or bad (one line naming it).
    """
    net = learned.load_network(opts.learned_weights)
    resolution = int(opts.field_resolution)
    key = field_key(scene, resolution, net)
    ikey = inputs_key(scene, resolution)
    if not res._stale("field_r", key):
        grey = bool(res._field_inputs[ikey][2].all())
        return {"computed": False, "s": 0.0, "resolution": resolution, "grey": grey}
    start = time.perf_counter()
    inputs = res._field_inputs.get(ikey)
    if inputs is None:
        grids = classify_values(scene.values, scene.transfer, scene.medium.density_scale)
        pyr = stencil.pyramid(grids.sigma_t, grids.albedo, scene.volume.extent, resolution)
        upload_inputs(res, pyr, holds=ikey)
        cells = needed_cells(scene.values, scene.table(TABLE_SIZE), resolution)
        inputs = (pyr, cells, grey_cells(pyr).ravel()[cells])
        res._field_inputs = {ikey: inputs}  # one entry: the inputs' textures hold only these
    pyr, cells, grey = inputs
    g = float(scene.medium.phase.mean_cosine())
    compute(res, scene.light, scene.volume.extent, g, net, pyr, cells=cells, grey=grey)
    res._holds["field_r"] = key
    return {
        "computed": True,
        "s": time.perf_counter() - start,
        "resolution": resolution,
        "grey": bool(grey.all()),
        "cells": len(cells),
    }
