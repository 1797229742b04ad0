"""Image metrics, each on the library that owns it, each beside the reference's own noise.

Registry :data:`METRICS`: name → :class:`Metric` (what it reads — linear radiance, display
encoding, Lab, or FLIP's HDR input — and whether lower or higher is better). :func:`compare`
evaluates all of them over the whole image and over the volume's coverage mask, and
propagates the reference's per-pixel standard error into each metric by Monte Carlo: the
*noise floor* is the metric between the reference and the reference re-drawn with its own
noise — what a perfect renderer would score against this reference. A comparison whose
noise floor is not well below the measured value is flagged ``noisy``.

Display encoding (PSNR, SSIM): both images × the exposure that puts the reference's 99.5th
luminance percentile at 1, clipped, sRGB-encoded. CIEDE2000: linear sRGB (same exposure) →
XYZ → CIELAB (D65), colour-science. FLIP: flip-evaluator, HDR mode, linear input, with an
exposure range fixed per sweep (:func:`flip_exposure`, FLIP's automatic range of the
reference's pixels inside the volume's coverage).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from scenes.image import LUMINANCE

EPS = 1e-2  # relMSE and SMAPE (Rousselle et al. 2011; Vogels et al. 2018)
NOISE_DRAWS = 3
NOISY_FRACTION = 0.25  # flag when the noise floor reaches a quarter of the measured error


@dataclass(frozen=True)
class Metric:
    """A metric: a per-pixel map reduced over the image (or the mask), or, for PSNR, a direct
    evaluation. The map is computed once for the whole image and its masked value."""

    name: str
    space: str  # "linear" | "display" | "lab" | "flip"
    better: str  # "lower" | "higher"
    description: str
    pixel_map: Callable | None = None  # (test, ref, ctx) -> per-pixel array
    reduce: Callable = np.mean  # per-pixel values -> the metric
    direct: Callable | None = None  # (test, ref, mask, ctx) -> float, without a map

    def values(self, test, ref, mask, ctx) -> tuple[float, float]:
        """(whole image, over ``mask``) — the mask value equals the whole when mask is None."""
        if self.direct is not None:
            whole = self.direct(test, ref, None, ctx)
            return whole, (self.direct(test, ref, mask, ctx) if mask is not None else whole)
        per_pixel = self.pixel_map(test, ref, ctx)
        whole = float(self.reduce(per_pixel))
        return whole, (float(self.reduce(per_pixel[mask])) if mask is not None else whole)

    def fn(self, test, ref, mask, ctx) -> float:
        """The metric over ``mask`` (None: the whole image)."""
        return self.values(test, ref, mask, ctx)[1 if mask is not None else 0]

    def dissimilarity(self, value: float) -> float:
        """A lower-is-better, error-like version (PSNR → MSE, SSIM → 1 − SSIM) for flags."""
        if self.name == "psnr":
            return 10 ** (-value / 10)
        if self.name == "ssim":
            return 1.0 - value
        return abs(value)


def display_encode(linear: np.ndarray, exposure_scale: float) -> np.ndarray:
    import colour

    return np.clip(
        colour.cctf_encoding(np.clip(linear * exposure_scale, 0.0, 1.0), function="sRGB"), 0.0, 1.0
    )


def _psnr(t, r, m, c):
    from skimage.metrics import peak_signal_noise_ratio

    a, b = display_encode(t, c["exposure"]), display_encode(r, c["exposure"])
    if m is not None:
        a, b = a[m], b[m]
    if np.array_equal(a, b):
        return float("inf")
    return float(peak_signal_noise_ratio(b, a, data_range=1.0))


def _ssim_map(t, r, c):
    from skimage.metrics import structural_similarity

    a, b = display_encode(t, c["exposure"]), display_encode(r, c["exposure"])
    _, full = structural_similarity(b, a, data_range=1.0, channel_axis=2, full=True)
    return full.mean(axis=2)


def to_lab(linear: np.ndarray, exposure_scale: float) -> np.ndarray:
    import colour

    cs = colour.RGB_COLOURSPACES["sRGB"]
    xyz = colour.RGB_to_XYZ(np.maximum(linear, 0.0) * exposure_scale, cs, apply_cctf_decoding=False)
    return colour.XYZ_to_Lab(xyz, cs.whitepoint)


def _ciede2000_map(t, r, c):
    import colour

    return colour.delta_E(to_lab(t, c["exposure"]), to_lab(r, c["exposure"]), method="CIE 2000")


def _flip_map(t, r, c):
    import flip_evaluator

    ref = np.ascontiguousarray(np.maximum(r, 0.0), dtype=np.float32)
    test = np.ascontiguousarray(np.maximum(t, 0.0), dtype=np.float32)
    if (
        ref.ndim != 3
        or ref.shape[2] != 3
        or not (np.isfinite(ref).all() and np.isfinite(test).all())
    ):
        raise ValueError("FLIP needs finite, non-negative (H, W, 3) images")  # it would exit()
    start, stop = c["flip_exposure"]
    if not (np.isfinite(start) and np.isfinite(stop) and start <= stop):
        raise ValueError(f"FLIP exposure range must have start <= stop, got {start}, {stop}")
    error_map, _, _ = flip_evaluator.evaluate(
        ref,
        test,
        "HDR",
        applyMagma=False,
        parameters={"startExposure": float(start), "stopExposure": float(stop)},
    )
    return np.asarray(error_map).reshape(ref.shape[:2])


def _root_mean(x):
    return np.sqrt(np.mean(x))


METRICS = {
    m.name: m
    for m in [
        Metric(
            "rmse",
            "linear",
            "lower",
            "root-mean-square error of linear radiance",
            lambda t, r, c: (t - r) ** 2,
            _root_mean,
        ),
        Metric(
            "relmse",
            "linear",
            "lower",
            "mean (x−y)²/(y²+0.01)",
            lambda t, r, c: (t - r) ** 2 / (r * r + EPS),
        ),
        Metric(
            "smape",
            "linear",
            "lower",
            "mean |x−y|/(|x|+|y|+0.01)",
            lambda t, r, c: np.abs(t - r) / (np.abs(t) + np.abs(r) + EPS),
        ),
        Metric("mae", "linear", "lower", "mean absolute error", lambda t, r, c: np.abs(t - r)),
        Metric(
            "max_abs",
            "linear",
            "lower",
            "largest absolute error",
            lambda t, r, c: np.abs(t - r),
            np.max,
        ),
        Metric(
            "bias",
            "linear",
            "lower",
            "mean signed error (approx − reference)",
            lambda t, r, c: t - r,
        ),
        Metric(
            "psnr",
            "display",
            "higher",
            "PSNR of exposure-normalised sRGB, dB (scikit-image)",
            direct=_psnr,
        ),
        Metric(
            "ssim",
            "display",
            "higher",
            "SSIM of exposure-normalised sRGB (scikit-image)",
            _ssim_map,
        ),
        Metric(
            "ciede2000",
            "lab",
            "lower",
            "mean ΔE₀₀, linear sRGB → XYZ → Lab (colour-science)",
            _ciede2000_map,
        ),
        Metric("flip", "flip", "lower", "mean HDR-FLIP (flip-evaluator)", _flip_map),
    ]
}


def exposure_scale(reference: np.ndarray) -> float:
    """The scale that puts the reference's 99.5th luminance percentile at display white."""
    lum = np.maximum(reference, 0.0) @ LUMINANCE
    top = float(np.percentile(lum, 99.5))
    return 1.0 / top if top > 0 else 1.0


# FLIP's automatic exposure range is [log2(x/Ymax), log2(x/max(Ymedian, 2^-23))] (luminance Y of
# the reference; measured on flip-evaluator 1.x). When Ymax is below that floor the start
# exceeds the stop and the C++ library aborts the whole process ("Start exposure must be
# smaller than stop exposure!", SIGABRT): such a reference is black to FLIP. A margin of 4×
# covers the library's float32 luminance.
FLIP_LUMINANCE_FLOOR = 4 * 2.0**-23


def _non_finite(image: np.ndarray) -> int:
    return int(np.size(image) - np.count_nonzero(np.isfinite(image)))


def flip_problem(
    reference: np.ndarray, test: np.ndarray | None = None, automatic_range: bool = True
) -> str | None:
    """Why FLIP cannot be evaluated on these images (None: it can). Checked before every call
    into flip-evaluator, which exits or aborts the process on such input."""
    for label, image in (("reference", reference), ("approximation", test)):
        if image is None:
            continue
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 1 or image.shape[1] < 1:
            return f"the {label} is not an (H, W, 3) image: shape {image.shape}"
        bad = _non_finite(image)
        if bad:
            return f"the {label} has {bad} values that are not finite (NaN or inf)"
    if automatic_range:
        peak = float(np.max(np.maximum(np.asarray(reference, dtype=np.float64), 0.0) @ LUMINANCE))
        if peak < FLIP_LUMINANCE_FLOOR:
            return (
                f"the reference is black (peak luminance {peak:.3g}, below FLIP's floor "
                f"{FLIP_LUMINANCE_FLOOR:.2g}): FLIP's automatic exposure range is undefined"
            )
    return None


def flip_exposure(reference: np.ndarray) -> tuple[float, float] | None:
    """FLIP's own automatic exposure range for this reference (fix it once per sweep); None
    where it has none (a black or non-finite reference: :func:`flip_problem` says why)."""
    import flip_evaluator

    if flip_problem(reference) is not None:
        return None
    ref = np.ascontiguousarray(np.maximum(reference, 0.0), dtype=np.float32)
    _, _, params = flip_evaluator.evaluate(ref, ref, "HDR", applyMagma=False)
    return float(params["startExposure"]), float(params["stopExposure"])


def _covered(reference: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """The reference's pixels inside the coverage mask, as an (N, 1, 3) image — FLIP's
    automatic exposure range from the volume, not from the black background (whose median
    would stretch the range to 24 stops: 22 exposures, 10× the work, for nothing)."""
    if mask is None or not mask.any() or flip_problem(reference[mask][:, None, :]) is not None:
        return reference
    return np.ascontiguousarray(reference[mask][:, None, :])


def coverage_mask(transmittance: np.ndarray, threshold: float = 1e-3) -> np.ndarray:
    """Pixels whose eye ray is attenuated by more than ``threshold``: where the volume is."""
    return transmittance[..., 0] < 1.0 - threshold


def _noise(name, metric, value, test, reference, stderr, mask, ctx, draws) -> dict:
    """The noise floor of one metric: its value for references redrawn within their standard
    error (``draws``), and whether the measured value is not well above it."""
    if not draws:
        return {}
    if metric.space == "flip" and not all(np.isfinite(d).all() for d in draws):
        return {
            "noise_floor": None,
            "noise_floor_masked": None,
            "noise_sd": None,
            "noise_reason": "the reference's standard error is not finite",
        }
    floors = [metric.values(d, reference, mask, ctx) for d in draws]
    spread = [metric.fn(test, d, None, ctx) for d in draws]
    row = {
        "noise_floor": float(np.mean([f[0] for f in floors])),
        "noise_floor_masked": float(np.mean([f[1] for f in floors])),
    }
    with np.errstate(invalid="ignore"):  # PSNR of identical images is inf
        row["noise_sd"] = float(np.std(spread, ddof=1)) if len(spread) > 1 else 0.0
    if name == "bias":  # the standard error of a mean signed error
        row["noise_floor"] = float(np.sqrt(np.sum(stderr**2)) / stderr.size)
    row["noisy"] = bool(
        metric.dissimilarity(row["noise_floor"]) > NOISY_FRACTION * metric.dissimilarity(value)
    )
    return row


def compare(
    test: np.ndarray,
    reference: np.ndarray,
    stderr: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    *,
    exposure: float | None = None,
    flip_range: tuple[float, float] | None = None,
    seed: int = 0,
    metrics=None,
) -> dict:
    """Every metric, whole image and masked, with the reference's noise floor beside it.

    Returns ``{name: {value, masked, noise_floor, noise_floor_masked, noise_sd, noisy}}`` plus
    ``"_context"`` with the exposure, FLIP range and mask size used. ``flip_range`` None or
    empty: FLIP's automatic range. Where FLIP cannot be evaluated (a black reference without
    a fixed range, non-finite pixels) its row is ``{"value": None, "reason": ...}`` — never a
    call into the library that would abort the process — and ``_context["reference_problem"]``
    says what is wrong with the reference.
    """
    test = np.asarray(test, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    if test.shape != reference.shape:
        raise ValueError(f"image shapes differ: {test.shape} vs {reference.shape}")
    metrics = metrics or METRICS
    flip_reason = None
    if any(m.space == "flip" for m in metrics.values()):
        flip_reason = flip_problem(reference, test, automatic_range=not flip_range)
        if flip_reason is None and not flip_range:
            flip_range = flip_exposure(_covered(reference, mask))
    ctx = {
        "exposure": exposure if exposure is not None else exposure_scale(reference),
        "flip_exposure": tuple(flip_range) if flip_range else None,
    }
    rng = np.random.default_rng(seed)
    draws = []
    if stderr is not None:
        draws = [
            np.maximum(reference + rng.standard_normal(reference.shape) * stderr, 0.0)
            for _ in range(NOISE_DRAWS)
        ]
    if mask is not None and not mask.any():
        mask = None
    out = {}
    for name, metric in metrics.items():
        if metric.space == "flip" and flip_reason:
            out[name] = {"value": None, "masked": None, "reason": flip_reason}
            continue
        value, masked = metric.values(test, reference, mask, ctx)
        out[name] = {
            "value": value,
            "masked": masked,
            **_noise(name, metric, value, test, reference, stderr, mask, ctx, draws),
        }
    problem = flip_problem(reference)  # a black or non-finite reference, said aloud
    # [] when FLIP had no range (sweeps pass tuple() of it back: then each point finds its own)
    out["_context"] = {
        "exposure": ctx["exposure"],
        "flip_exposure": list(ctx["flip_exposure"]) if ctx["flip_exposure"] else [],
        "reference_problem": problem,
        "mask_pixels": int(mask.sum()) if mask is not None else None,
        "noise_draws": len(draws),
    }
    return out


def nice_limit(x: float) -> float:
    """Round up to 1, 2 or 5 × 10^k (a readable colour-bar limit).

    >>> nice_limit(0.37), nice_limit(1.2), nice_limit(0.0)
    (0.5, 2, 1.0)
    """
    if not x > 0 or not math.isfinite(x):
        return 1.0
    k = math.floor(math.log10(x))
    for m in (1, 2, 5, 10):
        if m * 10**k >= x:
            return m * 10**k
    return 10 ** (k + 1)


def error_limit(difference: np.ndarray) -> float:
    """Symmetric scale for a signed error map: the 99th percentile of |error|, rounded up."""
    return nice_limit(float(np.percentile(np.abs(difference), 99)))
