"""The error budget: how much of the paper's error each of its approximations causes.

Every line is the difference between two images, one with the approximation in question and
one without it, reported as a signed energy error (Δ mean radiance / mean reference radiance)
and as its relMSE contribution, mean((x − y)² / (ref² + ε)), each beside its noise floor (the
same quantities for the reference's own noise). A = the approximation's ``full`` image as the
comparison renders it (k×k samples per pixel), R = the reference (all orders), R_iso = the
reference with the paper's phase assumption imposed (at the first scattering vertex seen
from the camera, light that has already scattered arrives with 1/4π instead of p(θ); the
project's Dr.Jit integrator, ``eye_indirect_phase="isotropic"``).

======================= ==================================== =====================================
line                    difference                           what it measures
======================= ==================================== =====================================
reconstruction          A(1 sample/pixel) − A(k×k)           what point-sampling pixel centres adds
slicing                 A − A(4× the slices)                 the slice discretisation
phase                   R_iso − R                            the isotropic indirect light at the eye
unscattered             U = A(direct, isotropic phase)       the unscattered light the indirect
                                                             buffer counts a second time
diffusion               A(4× slices) − U − R_iso             the rest: forward-only blurred
                                                             diffusion with attenuation τᵢ
total                   A − R                                = slicing + phase + unscattered
                                                             + diffusion
======================= ==================================== =====================================

The last four lines telescope: their energies add up to the total's exactly; their relMSEs
need not (cross terms), and the report shows both. ``reconstruction`` is not part of the
total: the comparison integrates the pixel footprint; the line says what it would add.
"""

from __future__ import annotations

import math
from collections import ChainMap

import numpy as np

from reports.measures.metrics import EPS
from scenes.indirect import ALL_LINES, View

#: Every line of the budget and what it measures, in the order the tables show them.
TITLES = {
    "reconstruction": "pixel reconstruction: 1 sample/pixel vs k×k (not in the total)",
    "slicing": "slicing: default vs 4× the slices",
    "phase": "phase: isotropic indirect light at the eye (reference with the paper's assumption "
    "vs exact)",
    "unscattered": "unscattered light counted twice by the indirect term",
    "diffusion": "diffusion/blur: the rest of the indirect model",
    "total": "total: the paper's model vs all orders",
}
LINES = ALL_LINES  # the names, as scenes.indirect's models declare theirs
#: The lines whose signed energies add up to the total's.
PARTS = ("slicing", "phase", "unscattered", "diffusion")
SLICING_FACTOR = 4


def line(x: np.ndarray, y: np.ndarray, ref: np.ndarray, se_x=None, se_y=None) -> dict:
    """Signed energy and relMSE of the difference x − y, normalised by ``ref``, with the noise
    floors from the per-pixel standard errors of x and y (None: noiseless)."""
    x, y, ref = (np.asarray(a, dtype=np.float64) for a in (x, y, ref))
    mean_ref = float(ref.mean()) or 1.0
    var = sum(np.asarray(se, dtype=np.float64) ** 2 for se in (se_x, se_y) if se is not None)
    var = var if isinstance(var, np.ndarray) else np.zeros_like(ref)
    weight = 1.0 / (ref * ref + EPS)
    return {
        "energy": float((x - y).mean()) / mean_ref,
        "energy_noise": math.sqrt(float(var.sum())) / var.size / mean_ref,
        "relmse": float(((x - y) ** 2 * weight).mean()),
        "relmse_noise": float((var * weight).mean()),
    }


#: The lines that apply to each kind of model (:mod:`reports.studies.models`); a model is
#: measured on these only. Models whose indirect light reaches the eye through a phase of their own
#: (forward, octaves) have no separate phase line, and no unscattered line (the light they
#: count twice is not the isotropic direct term): their diffusion line is their whole indirect
#: error, A(4× slices) − R. ``scattered`` carries no unscattered light. Without a light buffer
#: (unlit, gradient) no lighting line applies; VTK has only its total.
APPLIES = ChainMap(
    {  # the peers; then each indirect model's ``budget`` (live)
        "unlit": ("reconstruction", "slicing", "total"),
        "gradient": ("reconstruction", "slicing", "total"),
        "vtk": ("total",),
        "pathtrace": ("total",),
    },
    View("budget"),
)


def compute(images: dict, lines=LINES) -> dict:
    """The budget's ``lines`` from the images they need (``scenes.Image`` each): ``approx``
    (full, k×k) and ``reference`` (with its ``stderr`` layer) always; ``approx_1spp``
    (reconstruction), ``approx_fine`` (4× slices: slicing, diffusion), ``unscattered``
    (direct, isotropic phase) and ``reference_iso`` (phase) where those lines are asked for.
    Without the phase (unscattered) line, diffusion is measured against R (from zero), so that
    the lines present still telescope to the total."""
    a = images["approx"].pixels
    r = images["reference"]
    ref = r.pixels
    out = {}
    if "reconstruction" in lines:
        out["reconstruction"] = line(images["approx_1spp"].pixels, a, ref)
    if "slicing" in lines:
        out["slicing"] = line(a, images["approx_fine"].pixels, ref)
    base = images["reference_iso"] if "phase" in lines else r
    if "phase" in lines:
        out["phase"] = line(base.pixels, ref, ref, base.stderr, r.stderr)
    u = images["unscattered"].pixels if "unscattered" in lines else np.zeros_like(a)
    if "unscattered" in lines:
        out["unscattered"] = line(u, np.zeros_like(u), ref)
    if "diffusion" in lines:
        out["diffusion"] = line(
            images["approx_fine"].pixels - u, base.pixels, ref, None, base.stderr
        )
    out["total"] = line(a, ref, ref, None, r.stderr)
    parts = [p for p in PARTS if p in out]
    if "diffusion" in out:  # the lines present telescope to the total
        out["sum_of_lines"] = {
            "energy": sum(out[p]["energy"] for p in parts),
            "relmse": sum(out[p]["relmse"] for p in parts),
        }
    out["dominant"] = max(parts, key=lambda p: abs(out[p]["energy"])) if parts else None
    return out
