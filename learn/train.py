"""Fitting the learned field's network with PyTorch, and writing it with its manifest.

The model (:class:`TorchField`) is ``scenes/network.py``'s residual MLP term for term — the
same input normalisation, ReLU blocks, output layer and output map (φ̃ = softplus(o₀),
Ẽ = φ̃·v/(1 + |v|)) — so that :func:`to_network` gives a :class:`scenes.network.Network`
whose numpy forward pass (``scenes.field.forward``) reproduces torch's outputs to float32
rounding. It starts from ``scenes.network.initial_network(seed, width, blocks)`` with the
normalisation set to the training inputs' mean and standard deviation.

The loss (:func:`loss_terms`) tracks the image error of the eye term
σs/(4π)·E₀·max(0, φ̃ + 3ḡ Ẽ·ω_o): per sample, the squared error of φ̃ plus, weighted by
3ḡ² + :data:`E_FLOOR` (the mean over ω_o of (3ḡ ΔẼ·ω_o)² is 3ḡ²|ΔẼ|²), that of Ẽ, both
relative to s² + :data:`EPSILON`, s the sample's scale (``learn.dataset.neighbour_scale``: the
mean φ̃ of the nearest other probe points, a weight independent of the sample's own noise, so
the optimum stays at the probes' mean). Adam with a cosine-decayed step, minibatches drawn by a
seeded generator, one thread and deterministic algorithms: the same data and seed give
bit-identical weights.

A network trained from one seed is a draw of its own: the 25 evaluation scenes' mean relMSE
moved by 0.0067–0.0082 between three seeds of the shipped command (docs/indirect-models.md);
``Options.tries`` trains several and ``learn.run.fit`` keeps the lowest validation loss.

PyTorch is optional (the ``train`` extra); :func:`require_torch` says so in one line.

References
----------
Kallweit et al., "Deep Scattering", ACM TOG 36(6), 2017, §5 (a relative loss on predicted
radiance). Kingma and Ba, "Adam: A Method for Stochastic Optimization", ICLR 2015.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from scenes import network as netmod
from scenes.stencil import DESCRIPTOR

#: The loss's ε (φ̃ is dimensionless; its median over training points is ~0.05).
EPSILON = 1e-3
#: Weight of Ẽ's relative error where ḡ = 0 (so that the first moment is learned anyway).
E_FLOOR = 0.1
#: Weight of a sample at a point where σt = 0 (the field is seen only where σs > 0).
EMPTY_WEIGHT = 0.25
#: Smallest input standard deviation used for normalisation (constant features).
MIN_STD = 1e-3
#: The output layer's initial scale (relative to ``initial_network``'s).
OUTPUT_SCALE = 0.1
G_INDEX = DESCRIPTOR.index("g")
CENTRE_INDEX = DESCRIPTOR.index("sigma0_c")


class TorchMissing(RuntimeError):
    """PyTorch is not installed: one line for the CLI."""


def require_torch():
    """The ``torch`` module, or :class:`TorchMissing` saying how to get it."""
    try:
        import torch
    except ImportError:
        raise TorchMissing(
            "volumelight train needs PyTorch, an optional dependency: "
            "pip install 'volumelight[train]'"
        ) from None
    return torch


@dataclass
class Options:
    """What one training run uses (the manifest records it).

    Attributes
    ----------
    width, blocks : int
        H and K of the network (the GPU pass's cost grows with H²·K).
    steps : int
        Adam steps.
    batch : int
        Samples per step.
    lr : float
        Initial step size (cosine-decayed to 1 % of it).
    seed : int
        Initialisation and minibatch seed.
    drop : tuple of str
        Input features replaced by their training mean (the ablation; empty: none).
    tries : int
        Networks trained from seeds ``seed`` … ``seed + tries − 1``; ``learn.run.fit`` keeps
        the one of lowest validation loss (the manifest lists all).
    """

    width: int = 16
    blocks: int = 1
    steps: int = 4000
    batch: int = 2048
    lr: float = 3e-3
    seed: int = 0
    drop: tuple = ()
    evaluate_every: int = 100
    tries: int = 1


@dataclass
class Result:
    """A trained network and its curves."""

    network: netmod.Network
    curves: dict = field(default_factory=dict)
    wall_s: float = 0.0


def _module(torch):
    nn = torch.nn
    fn = torch.nn.functional

    class TorchField(nn.Module):
        """``scenes.network.forward`` in torch (float32)."""

        def __init__(self, net: netmod.Network):
            super().__init__()
            for name, value in net.arrays().items():
                tensor = torch.tensor(np.asarray(value, dtype=np.float32))
                if name in ("mean", "std"):
                    self.register_buffer(name, tensor)
                else:
                    setattr(self, name, nn.Parameter(tensor))

        def forward(self, x):
            h = ((x - self.mean) / self.std) @ self.w_in.T + self.b_in
            for k in range(self.w1.shape[0]):
                h = h + fn.relu(h @ self.w1[k].T + self.b1[k]) @ self.w2[k].T + self.b2[k]
            o = fn.relu(h) @ self.w_out.T + self.b_out
            phi = fn.softplus(o[:, 0])
            v = o[:, 1:]
            e = phi[:, None] * v / (1.0 + torch.linalg.vector_norm(v, dim=1, keepdim=True))
            return torch.cat([phi[:, None], e], 1)

    return TorchField


def torch_field(net: netmod.Network):
    """A torch module computing ``scenes.network.forward(net, ·)``."""
    torch = require_torch()
    return _module(torch)(net)


def to_network(model) -> netmod.Network:
    """The module's weights as a :class:`scenes.network.Network` (float32)."""
    arrays = {
        name: getattr(model, name).detach().cpu().numpy().astype(np.float32)
        for name in netmod.ARRAYS
    }
    return netmod.Network(**arrays)


def normalisation(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-feature mean and standard deviation (floored at :data:`MIN_STD`) of inputs (m, F)."""
    X = np.asarray(X, dtype=np.float64)
    return X.mean(0).astype(np.float32), np.maximum(X.std(0), MIN_STD).astype(np.float32)


def start_network(X: np.ndarray, Y: np.ndarray, options: Options) -> netmod.Network:
    """``initial_network(seed, width, blocks)`` with the inputs' normalisation, the output
    layer scaled by :data:`OUTPUT_SCALE` and its bias the raw output of (median φ̃, Ẽ = 0):
    training starts near a constant field of the typical value, not at random outputs."""
    net = netmod.initial_network(options.seed, options.width, options.blocks)
    mean, std = normalisation(X)
    phi = max(float(np.median(Y[:, 0])), 1e-4)
    b_out = netmod.raw_outputs(np.float64(phi), np.zeros(3))
    arrays = {**net.arrays(), "mean": mean, "std": std, "b_out": b_out}
    arrays["w_out"] = (net.w_out * OUTPUT_SCALE).astype(np.float32)
    return netmod.Network(**arrays)


def sample_weights(X: np.ndarray) -> np.ndarray:
    """1 where σt > 0 at the point (``sigma0_c`` > 0), :data:`EMPTY_WEIGHT` elsewhere."""
    return np.where(X[:, CENTRE_INDEX] > 0, 1.0, EMPTY_WEIGHT).astype(np.float32)


def loss_terms(torch, pred, Y, scale, g, w):
    """Per-sample loss (m,): w·(sq. error of φ̃ + (3ḡ² + E_FLOOR)·that of Ẽ) over
    scale² + EPSILON (module docstring); inputs torch tensors (m, 4), (m, 4), (m,), (m,), (m,)."""
    denom = scale**2 + EPSILON
    err_phi = (pred[:, 0] - Y[:, 0]) ** 2 / denom
    err_e = ((pred[:, 1:] - Y[:, 1:]) ** 2).sum(1) / denom
    return w * (err_phi + (3.0 * g**2 + E_FLOOR) * err_e)


def _tensors(torch, X, Y, scale, mean, drop):
    """Training tensors; the inputs in ``drop`` replaced by their mean — in the network's
    inputs only: the loss's ḡ and sample weights are the sample's own, so that an ablation
    changes what the network sees, not what it is scored on."""
    own = np.asarray(X, dtype=np.float32)
    X = own.copy()
    for name in drop:
        X[:, DESCRIPTOR.index(name)] = mean[DESCRIPTOR.index(name)]
    return (
        torch.tensor(X),
        torch.tensor(np.asarray(Y, dtype=np.float32)),
        torch.tensor(np.asarray(scale, dtype=np.float32)),
        torch.tensor(own[:, G_INDEX]),
        torch.tensor(sample_weights(own)),
    )


def _mean_loss(torch, model, data, chunk: int = 1 << 16) -> float:
    X, Y, scale, g, w = data
    total = 0.0
    with torch.no_grad():
        for s in range(0, len(X), chunk):
            sl = slice(s, s + chunk)
            total += float(loss_terms(torch, model(X[sl]), Y[sl], scale[sl], g[sl], w[sl]).sum())
    return total / max(float(w.sum()), 1e-12)


def train(train_set, val_set, options: Options, progress=None) -> Result:
    """Fit the network.

    Parameters
    ----------
    train_set, val_set : learn.dataset.Samples
        Training samples, and the validation volumes' samples (disjoint volumes).
    options : Options
        Width, blocks, steps, batch, step size, seed, dropped inputs.
    progress : callable, optional
        ``progress(step, steps, train_loss)`` every :attr:`Options.evaluate_every` steps.

    Returns
    -------
    Result
        The network (from the last step) and the curves: ``step``, ``train`` (mean loss over
        the steps since the previous point), ``val`` (the validation volumes' mean loss),
        ``initial_train`` / ``initial_val`` (before the first step).
    """
    import time

    torch = require_torch()
    start = time.perf_counter()
    torch.manual_seed(options.seed)
    torch.use_deterministic_algorithms(True)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        net = start_network(train_set.X, train_set.Y, options)
        model = _module(torch)(net)
        tr = _tensors(torch, train_set.X, train_set.Y, train_set.scale, net.mean, options.drop)
        va = _tensors(torch, val_set.X, val_set.Y, val_set.scale, net.mean, options.drop)
        curves = _loop(torch, model, tr, va, options, progress)
    finally:
        torch.set_num_threads(threads)
    return Result(to_network(model), curves, time.perf_counter() - start)


def _loop(torch, model, tr, va, options: Options, progress) -> dict:
    gen = torch.Generator().manual_seed(options.seed)
    opt = torch.optim.Adam(model.parameters(), lr=options.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * min(s / options.steps, 1)))
    )
    X, Y, scale, g, w = tr
    curves = {
        "step": [],
        "train": [],
        "val": [],
        "initial_train": _mean_loss(torch, model, tr),
        "initial_val": _mean_loss(torch, model, va),
    }
    running, count = 0.0, 0
    for step in range(1, options.steps + 1):
        idx = torch.randint(0, len(X), (min(options.batch, len(X)),), generator=gen)
        terms = loss_terms(torch, model(X[idx]), Y[idx], scale[idx], g[idx], w[idx])
        loss = terms.sum() / w[idx].sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        running, count = running + float(loss.detach()), count + 1
        if step % options.evaluate_every == 0 or step == options.steps:
            curves["step"].append(step)
            curves["train"].append(running / count)
            curves["val"].append(_mean_loss(torch, model, va))
            running, count = 0.0, 0
            if progress is not None:
                progress(step, options.steps, curves["train"][-1])
    return curves


def split(samples, every: int = 8):
    """(training, validation samples, training volumes, validation volumes): every
    ``every``-th volume (every − 1, 2·every − 1, …) held out for validation, else the last."""
    n = len(samples.records)
    val = [i for i in range(n) if i % every == every - 1] or [n - 1]
    rest = [i for i in range(n) if i not in val] or val
    return samples.subset(rest), samples.subset(val), rest, val
