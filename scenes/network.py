"""The learned field's network: a small residual MLP, its ``.npz`` format and its numpy forward
pass (``scenes/field.py`` is the public face; ``approx/shaders/field.comp`` the GLSL twin).

The network, for one point and one colour channel, F = len(DESCRIPTOR) inputs, width H, K
blocks (float32 throughout, ReLU the activation, r(u) = max(u, 0)):

    x̂ = (x − mean) / std                         input normalisation
    h = W_in x̂ + b_in                             input layer (linear)
    h ← h + W2_k r(W1_k h + b1_k) + b2_k          residual block k = 0..K−1
    o = W_out r(h) + b_out                        output layer, o ∈ R⁴
    φ̃ = softplus(o₀) = log(1 + e^{o₀}) ≥ 0
    Ẽ = φ̃ · v / (1 + |v|),  v = (o₁, o₂, o₃)       so that |Ẽ| < φ̃, as |E| ≤ φ for any radiance

(:data:`OUTPUTS`: φ̃, then Ẽ in the light's frame l, t₁, t₂). The ``.npz`` keys
(:data:`KEYS`): ``format`` = :data:`FORMAT`, ``descriptor`` (the feature names, must equal
:data:`scenes.stencil.DESCRIPTOR`), ``outputs`` (:data:`OUTPUTS`), ``mean`` (F,), ``std`` (F,)
(> 0), ``w_in`` (H, F), ``b_in`` (H,), ``w1`` (K, H, H), ``b1`` (K, H), ``w2`` (K, H, H),
``b2`` (K, H), ``w_out`` (4, H), ``b_out`` (4,), all float32 (``W x`` = ``w @ x``: row = output).
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import SettingsError
from .stencil import DESCRIPTOR

#: The file format's name and version (the ``format`` key).
FORMAT = "volumelight-learned-field/1"
#: The network's outputs, in order: φ̃, then Ẽ's components along l, t₁, t₂.
OUTPUTS = ("phi", "E_l", "E_t1", "E_t2")
#: The weight arrays, in the order :meth:`Network.packed` lays them out.
ARRAYS = ("mean", "std", "w_in", "b_in", "w1", "b1", "w2", "b2", "w_out", "b_out")
#: Every key of the ``.npz``.
KEYS = ("format", "descriptor", "outputs", *ARRAYS)
#: The trained weights the package ships (``volumelight train`` writes them): the one place
#: the default network's path is named.
WEIGHTS = Path(__file__).with_name("data") / "learned_field.npz"
#: The setting that names a weights file (the errors name it).
SETTING = "learned_weights"


@dataclass(frozen=True)
class Network:
    """A residual MLP (the module's docstring has its definition); float32 arrays.

    Attributes
    ----------
    mean, std : numpy.ndarray
        (F,) input normalisation (std > 0).
    w_in, b_in : numpy.ndarray
        (H, F), (H,): the input layer.
    w1, b1, w2, b2 : numpy.ndarray
        (K, H, H), (K, H), (K, H, H), (K, H): the residual blocks.
    w_out, b_out : numpy.ndarray
        (4, H), (4,): the output layer.
    source : str
        Where it came from (a path, or ``"<memory>"``), for messages.
    """

    mean: np.ndarray
    std: np.ndarray
    w_in: np.ndarray
    b_in: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    w_out: np.ndarray
    b_out: np.ndarray
    source: str = field(default="<memory>", compare=False)

    @property
    def width(self) -> int:
        """H, the hidden width."""
        return int(self.w_in.shape[0])

    @property
    def blocks(self) -> int:
        """K, the residual blocks."""
        return int(self.w1.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in ARRAYS}

    def packed(self) -> np.ndarray:
        """Every weight as one float32 vector: :data:`ARRAYS` in order, each row-major, except
        the blocks, interleaved per block (w1[k], b1[k], w2[k], b2[k]). (``field.comp`` compiles
        them in as constants: ``approx/mlp.py``.)"""
        a = self.arrays()
        parts = [a["mean"], a["std"], a["w_in"], a["b_in"]]
        for k in range(self.blocks):
            parts += [a["w1"][k], a["b1"][k], a["w2"][k], a["b2"][k]]
        parts += [a["w_out"], a["b_out"]]
        return np.concatenate([np.ravel(p) for p in parts]).astype(np.float32)

    def digest(self) -> bytes:
        """The weights' bytes (the renderer's field cache keys on them)."""
        return self.packed().tobytes()

    def save(self, path) -> Path:
        """Write the ``.npz`` (:data:`KEYS`); returns its path."""
        path = Path(path)
        payload: dict[str, Any] = {
            "format": np.array(FORMAT),
            "descriptor": np.array(DESCRIPTOR),
            "outputs": np.array(OUTPUTS),
            **self.arrays(),
        }
        np.savez(path, **payload)
        return path


def _relu(u):
    return np.maximum(u, np.float32(0.0))


def outputs(o: np.ndarray) -> np.ndarray:
    """The raw outputs o (…, 4) mapped to (φ̃, Ẽ_l, Ẽ_t1, Ẽ_t2) (the module's docstring)."""
    o = np.asarray(o, dtype=np.float32)
    phi = np.maximum(o[..., 0], 0) + np.log1p(np.exp(-np.abs(o[..., 0])))
    v = o[..., 1:]
    e = phi[..., None] * v / (1 + np.linalg.norm(v, axis=-1, keepdims=True))
    return np.concatenate([phi[..., None], e], -1).astype(np.float32)


def raw_outputs(phi, E) -> np.ndarray:
    """The inverse of :func:`outputs`: the raw o (…, 4) giving φ̃ > 0 and |Ẽ| < φ̃ (training's
    targets in raw form; :func:`constant_network`)."""
    phi = np.asarray(phi, dtype=np.float64)
    E = np.asarray(E, dtype=np.float64)
    o0 = phi + np.log(-np.expm1(-phi))  # softplus⁻¹
    r = E / phi[..., None]
    v = r / (1 - np.linalg.norm(r, axis=-1, keepdims=True))
    return np.concatenate([o0[..., None], v], -1).astype(np.float32)


def forward(net: Network, X: np.ndarray) -> np.ndarray:
    """The network on inputs X (…, F), float32: (…, 4) = (φ̃, Ẽ_l, Ẽ_t1, Ẽ_t2)."""
    x = (np.asarray(X, dtype=np.float32) - net.mean) / net.std
    h = x @ net.w_in.T + net.b_in
    for k in range(net.blocks):
        h = h + _relu(h @ net.w1[k].T + net.b1[k]) @ net.w2[k].T + net.b2[k]
    return outputs(_relu(h) @ net.w_out.T + net.b_out)


def _f32(**arrays) -> Network:
    converted: dict[str, Any] = {
        k: np.ascontiguousarray(v, dtype=np.float32) for k, v in arrays.items()
    }
    return Network(**converted)


def initial_network(seed: int = 0, width: int = 24, blocks: int = 2, scale: float = 1.0):
    """A deterministically initialised network (He-normal layers, the blocks' second layers
    scaled by ``0.5 / sqrt(K)``): training's starting point, and the tests' random weights.
    Inputs are not normalised (mean 0, std 1); ``scale`` multiplies every weight and bias."""
    rng = np.random.default_rng(seed)
    F, H = len(DESCRIPTOR), width

    def he(*shape):
        return rng.standard_normal(shape) * math.sqrt(2.0 / shape[-1]) * scale

    return _f32(
        mean=np.zeros(F),
        std=np.ones(F),
        w_in=he(H, F),
        b_in=0.1 * scale * rng.standard_normal(H),
        w1=he(blocks, H, H),
        b1=0.1 * scale * rng.standard_normal((blocks, H)),
        w2=he(blocks, H, H) * 0.5 / math.sqrt(max(blocks, 1)),
        b2=0.1 * scale * rng.standard_normal((blocks, H)),
        w_out=he(len(OUTPUTS), H) * 0.5,
        b_out=np.zeros(len(OUTPUTS)),
    )


def constant_network(phi: float = 1.0, E=(0.0, 0.0, 0.0), width: int = 8, blocks: int = 1):
    """A network whose output is (φ̃, Ẽ) everywhere: zero weights, the output bias
    :func:`raw_outputs` (φ̃, Ẽ) (closed-form tests)."""
    F, H = len(DESCRIPTOR), width
    return _f32(
        mean=np.zeros(F),
        std=np.ones(F),
        w_in=np.zeros((H, F)),
        b_in=np.zeros(H),
        w1=np.zeros((blocks, H, H)),
        b1=np.zeros((blocks, H)),
        w2=np.zeros((blocks, H, H)),
        b2=np.zeros((blocks, H)),
        w_out=np.zeros((len(OUTPUTS), H)),
        b_out=raw_outputs(np.float64(phi), np.asarray(E, dtype=np.float64)),
    )


_LOADED: dict[tuple, Network] = {}


def load_network(path=None) -> Network:
    """The network in ``path`` (None: :data:`WEIGHTS`), checked; cached per
    (path, size, mtime).

    Raises
    ------
    SettingsError
        ``"<path>: learned_weights: <problem>"``, one line: missing, unreadable, another
        format, a descriptor other than :data:`~scenes.stencil.DESCRIPTOR`, a missing key, a
        wrong shape or a non-finite weight.
    """
    path = Path(path) if path is not None else WEIGHTS
    try:
        stat = path.stat()
    except OSError:
        hint = " (the trained weights: `volumelight train`)" if path == WEIGHTS else ""
        raise SettingsError(f"no such weights file{hint}", SETTING, str(path)) from None
    key = (str(path), stat.st_size, stat.st_mtime_ns)
    if key not in _LOADED:
        _LOADED.clear()
        _LOADED[key] = _read(path)
    return _LOADED[key]


def _read(path: Path) -> Network:
    def fail(problem: str):
        raise SettingsError(problem, SETTING, str(path))

    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        fail(f"not a readable .npz ({str(exc).strip().splitlines()[0] if str(exc) else exc!r})")
    missing = [k for k in KEYS if k not in data]
    if missing:
        fail(f"missing keys {', '.join(missing)} (a {FORMAT} file has {', '.join(KEYS)})")
    if str(data["format"]) != FORMAT:
        fail(f"format {str(data['format'])!r}, expected {FORMAT!r}")
    if tuple(map(str, data["descriptor"])) != DESCRIPTOR:
        fail("descriptor differs from scenes.field.DESCRIPTOR (trained on other inputs)")
    if tuple(map(str, data["outputs"])) != OUTPUTS:
        fail(f"outputs must be {', '.join(OUTPUTS)}")
    _check_shapes(data, fail)
    net = _f32(**{k: data[k] for k in ARRAYS})
    if not all(np.isfinite(a).all() for a in net.arrays().values()) or not (net.std > 0).all():
        fail("weights must be finite and std > 0")
    return Network(**net.arrays(), source=str(path))


def _check_shapes(data: dict, fail) -> None:
    F = len(DESCRIPTOR)
    w_in = data["w_in"]
    H = w_in.shape[0] if w_in.ndim == 2 else -1
    K = data["w1"].shape[0] if data["w1"].ndim == 3 else -1
    want = {
        "mean": (F,),
        "std": (F,),
        "w_in": (H, F),
        "b_in": (H,),
        "w1": (K, H, H),
        "b1": (K, H),
        "w2": (K, H, H),
        "b2": (K, H),
        "w_out": (len(OUTPUTS), H),
        "b_out": (len(OUTPUTS),),
    }
    for name, shape in want.items():
        if data[name].shape != shape or not np.issubdtype(data[name].dtype, np.floating):
            fail(f"{name} must be a float array of shape {shape}, got {data[name].shape}")
    if not 1 <= H <= 64 or K < 0:
        fail(f"hidden width must be 1..64 (the GLSL's bound), got {H}")
