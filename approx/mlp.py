"""The learned field's network (``scenes/network.py``) as GLSL for ``field.comp``: straight-line
code with its weights written in as literal constants.

Why constants: on llvmpipe a uniform-block load is a bounds-checked load per lane, and the
network is ~1,100 multiply-adds per cell against 36 inputs (H = 16, K = 1). Read from a
uniform block, in loops, it took 0.11–0.13 s of a 0.31 s field pass over 64³ cells; written
out with its weights as constants the whole pass took 0.11 s (docs/indirect-models.md, "Cost,
third round"). The cost moves to the compile, once per weights file and program.

The functions it defines (``field.comp`` includes them before its body):

- ``void network_input(float feature[F], out vec4 h[Q])``: the input layer without its
  per-channel columns, with the normalisation folded in (``W/std``, ``b − W·mean/std``) — the
  part the three colour channels share;
- ``vec4 network_channel(vec4 common_part[Q], float chan[NC])``: one channel's per-channel
  columns, the residual blocks and the output layer: the output activations, before
  ``outputs()`` (``scenes/network.py:outputs``).

Hidden units are zero-padded to a multiple of 4 (padded units stay 0: exact) and products with
an all-zero 4×4 block are left out.
"""

from __future__ import annotations

import numpy as np

from scenes import field as learned
from scenes import stencil

__all__ = ["network_glsl"]

_SOURCES: dict[bytes, str] = {}  # network_glsl's, by the weights' bytes


def _folded_input(net: learned.Network) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The input layer with the normalisation folded in: ``(w, b, columns)``, float64 — ``w``
    (H, F) with the per-channel features' columns (``scenes.stencil.CHANNEL_FEATURES``) zeroed,
    ``b`` (H,), and those columns apart, (NC, H)."""
    per_channel = [learned.DESCRIPTOR.index(name) for name in stencil.CHANNEL_FEATURES]
    w = net.w_in.astype(np.float64) / net.std
    b = net.b_in - w @ net.mean.astype(np.float64)
    columns = w[:, per_channel].T.copy()
    w[:, per_channel] = 0.0
    return w, b, columns


def _float(value) -> str:
    """A float32 as a GLSL literal that parses back to the same float32."""
    return repr(float(np.float32(value)))


def _vec4(values) -> str:
    return "vec4(" + ", ".join(map(_float, values)) + ")"


def _padded(a: np.ndarray, rows: int, cols: int | None = None) -> np.ndarray:
    shape = (rows,) if cols is None else (rows, cols)
    out = np.zeros(shape)
    out[tuple(slice(0, n) for n in a.shape)] = a
    return out


def _affine(out: str, w: np.ndarray, b: np.ndarray, x: str, op: str = "=", relu=False) -> list:
    """GLSL lines ``out[q] op b_q + Σ_p mat4(W_qp) * x[p]`` over the quads of ``w`` (rows × cols,
    both padded to multiples of 4), ``x[p]`` through ``max(·, 0)`` where ``relu``."""
    Q, P = -(-w.shape[0] // 4), -(-w.shape[1] // 4)
    w, b = _padded(w, 4 * Q, 4 * P), _padded(b, 4 * Q)
    lines = []
    for q in range(Q):
        terms = [_vec4(b[4 * q : 4 * q + 4])]
        for p in range(P):
            block = w[4 * q : 4 * q + 4, 4 * p : 4 * p + 4]
            if block.any():  # mat4(...) fills columns: column i multiplies x[p][i]
                arg = f"max({x}[{p}], 0.0)" if relu else f"{x}[{p}]"
                terms.append("mat4(" + ", ".join(map(_float, block.T.ravel())) + f") * {arg}")
        lines.append(f"    {out}[{q}] {op} " + "\n        + ".join(terms) + ";")
    return lines


def network_glsl(net: learned.Network) -> str:
    """The GLSL of ``net``'s two functions (the module's docstring), its weights as constants;
    made once per weights."""
    key = net.digest()
    if key not in _SOURCES:
        _SOURCES[key] = _source(net)
    return _SOURCES[key]


def _source(net: learned.Network) -> str:
    F, H, NC = len(learned.DESCRIPTOR), net.width, len(stencil.CHANNEL_FEATURES)
    Q, P = -(-H // 4), -(-F // 4)
    w, b, columns = _folded_input(net)
    lines = [
        f"// The network of {net.source} (H = {H}, K = {net.blocks}), by approx/mlp.py.",
        f"void network_input(float feature[{F}], out vec4 h[{Q}]) {{",
        f"    vec4 x[{P}];",
    ]
    for p in range(P):
        parts = [f"feature[{i}]" if i < F else "0.0" for i in range(4 * p, 4 * p + 4)]
        lines.append(f"    x[{p}] = vec4({', '.join(parts)});")
    lines += _affine("h", w, b, "x")
    lines += ["}", "", f"vec4 network_channel(vec4 common_part[{Q}], float chan[{NC}]) {{"]
    lines.append(f"    vec4 h[{Q}];")
    padded_columns = _padded(columns, NC, 4 * Q)
    for q in range(Q):
        terms = [f"common_part[{q}]"] + [
            f"{_vec4(padded_columns[j, 4 * q : 4 * q + 4])} * chan[{j}]" for j in range(NC)
        ]
        lines.append(f"    h[{q}] = " + "\n        + ".join(terms) + ";")
    for k in range(net.blocks):
        lines.append(f"    vec4 a{k}[{Q}];")
        lines += _affine(f"a{k}", net.w1[k], net.b1[k], "h")
        for q in range(Q):
            lines.append(f"    a{k}[{q}] = max(a{k}[{q}], 0.0);")
        lines += _affine("h", net.w2[k], net.b2[k], f"a{k}", op="+=")
    lines.append("    vec4 o[1];")
    lines += _affine("o", net.w_out, net.b_out, "h", relu=True)
    lines += ["    return o[0];", "}", ""]
    return "\n".join(lines)
