"""Measuring the indirect models against the reference, and fitting their free parameters.

:func:`evaluate` renders one scene with some approx settings at a small size and measures it
against the cached Mitsuba reference of all orders (``relmse``, relative bias, frame time);
:func:`measure` tabulates scenes × models; :func:`fit` minimises the mean relMSE over a
*training* set of scenes with Nelder–Mead on log-parameters and reports the mean relMSE of
the fitted set on a disjoint *test* set. ``volumelight fit`` is the command; a fitted set
is saved as a user preset (``NAME.toml`` in :func:`scenes.settings.user_preset_dir`, read by
``scenes.settings.preset`` before the shipped ones; never into the package).

The approximation is rendered ``ss``×``ss`` supersampled and box-averaged to the reference's
pixels (the reference's pixels are box-filtered; one sample per pixel adds error that is not
the model's).
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes import SettingsError
from scenes.indirect import View

#: The library scenes the models were measured on, split into training and test scenes.
SCENES = (
    "sphere-thin",
    "cloud-procedural",
    "sphere-forward-hg",
    "smoke-procedural",
    "sphere-thick",
    "sphere-low-albedo",
    "cube-back-lit",
    "point-light-outside",
)
#: Disjoint training and test sets for fitting (real data in the test set when available).
TRAIN = ("sphere-thin", "sphere-forward-hg", "smoke-procedural", "sphere-thick")
TEST = ("cloud-procedural", "sphere-low-albedo", "cube-back-lit", "point-light-outside", "bonsai")

#: Free parameters per model: (setting, initial value, lower, upper). Fitted on log scale. Each
#: indirect model's ``fit`` (:data:`scenes.indirect.INDIRECT_MODELS`), read live.
PARAMETERS = View("fit")


@dataclass
class Case:
    """One scene at the measuring size: the reference image and a live approx renderer."""

    name: str
    scene: object
    reference: object
    renderer: object = None
    ss: int = 2

    def render(self, settings: dict, frames: int = 1):
        """(pixels box-averaged to the reference's size, median frame_s over ``frames``)."""
        times, pixels = [], None
        for _ in range(frames):
            image = self.renderer.render(self.big, **settings)
            times.append(image.meta["frame_s"])
            pixels = image.pixels
        h, w = self.reference.pixels.shape[:2]
        pixels = pixels.reshape(h, self.ss, w, self.ss, 3).mean(axis=(1, 3))
        return pixels, statistics.median(times)

    @property
    def big(self):
        w, h = self.scene.camera.resolution
        return self.scene.with_({"camera.resolution": [w * self.ss, h * self.ss]})


def case(
    name: str, size: int = 64, spp: int = 256, seeds: int = 8, ss: int = 2, cache: bool = True
) -> Case:
    import approx
    import reference
    import scenes

    scene = scenes.load(name).with_({"camera.resolution": [size, size]})
    ref = reference.render(scene, "multiple", spp=spp, seeds=seeds, cache=cache)
    c = Case(name, scene, ref, ss=ss)
    c.renderer = approx.Renderer(c.big)
    return c


def score(c: Case, settings: dict, frames: int = 1) -> dict:
    """relMSE (and its noise floor), relative bias (mean signed error / mean reference) and
    frame time of ``settings`` on case ``c``."""
    from reports.measures import metrics

    pixels, frame_s = c.render(settings, frames)
    ref = c.reference
    m = metrics.compare(
        pixels,
        ref.pixels,
        ref.stderr,
        metrics={"relmse": metrics.METRICS["relmse"], "bias": metrics.METRICS["bias"]},
    )
    return {
        "relmse": m["relmse"]["value"],
        "relmse_noise": m["relmse"].get("noise_floor"),
        "bias": float(pixels.mean() / ref.pixels.mean() - 1.0),
        "frame_s": frame_s,
    }


def measure(names=SCENES, models: dict | None = None, frames: int = 5, **kw) -> dict:
    """{scene: {model label: score}}; ``models``: label → approx settings. Frame times are the
    median of ``frames`` frames per model, the models taking turns frame by frame (a shared
    machine's load then hits every model alike)."""
    models = models or {m: {"indirect_model": m} for m in PARAMETERS}
    out = {}
    for name in names:
        c = case(name, **kw)
        try:
            for s in models.values():
                c.render(s, 1)  # compile + upload outside the timings
            times = {label: [] for label in models}
            for _ in range(frames):
                for label, s in models.items():
                    times[label].append(c.render(s, 1)[1])
            out[name] = {
                label: {**score(c, s), "frame_s": statistics.median(times[label])}
                for label, s in models.items()
            }
        finally:
            c.renderer.release()
    return out


def table(results: dict, baseline: str = "paper") -> str:
    """A markdown table: scene × model → relMSE / relative bias / frame-time ratio."""
    labels = list(next(iter(results.values())))
    lines = ["| scene | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
    for name, row in results.items():
        base = row[baseline]["frame_s"] if baseline in row else None
        cells = [
            f"{r['relmse']:.4f} / {r['bias']:+.3f} / "
            f"{r['frame_s'] / base if base else float('nan'):.2f}×"
            for r in row.values()
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    means = [statistics.mean(row[l]["relmse"] for row in results.values()) for l in labels]
    lines.append("| **mean relMSE** | " + " | ".join(f"**{m:.4f}**" for m in means) + " |")
    return "\n".join(lines)


@dataclass
class Fit:
    model: str
    params: dict
    train: dict = field(default_factory=dict)  # scene -> relMSE
    test: dict = field(default_factory=dict)
    initial_train: dict = field(default_factory=dict)
    initial_test: dict = field(default_factory=dict)
    evaluations: int = 0
    seconds: float = 0.0
    fixed: dict = field(default_factory=dict)  # the settings held fixed (not optimised)

    def summary(self) -> dict:
        mean = lambda d: float(np.mean(list(d.values()))) if d else float("nan")
        return {
            "model": self.model,
            "params": self.params,
            "fixed": self.fixed,
            "evaluations": self.evaluations,
            "seconds": self.seconds,
            "train": self.train,
            "test": self.test,
            "mean_train": mean(self.train),
            "mean_test": mean(self.test),
            "initial_mean_train": mean(self.initial_train),
            "initial_mean_test": mean(self.initial_test),
        }


def _first_simplex(spec) -> tuple[np.ndarray, np.ndarray]:
    """The start (the log of the initial values) and the first simplex around it: each
    parameter ×2 (÷2 where ×2 leaves its range)."""
    x0 = np.log([init for _, init, _, _ in spec])
    steps = [math.log(2.0) if 2 * init <= hi else -math.log(2.0) for _, init, _, hi in spec]
    return x0, x0 + np.vstack([np.zeros(len(x0)), np.diag(steps)])


def _nelder_mead(minimize, objective, x0, simplex, max_evaluations: int) -> np.ndarray:
    """The minimum that ``minimize`` (scipy's) finds by Nelder–Mead from ``simplex``."""
    res = minimize(
        objective,
        x0,
        method="Nelder-Mead",
        options={
            "maxfev": max_evaluations,
            "xatol": 0.02,
            "fatol": 1e-5,
            "initial_simplex": simplex,
        },
    )
    return res.x


def _test_scores(test, best: dict, initial: dict, kw: dict) -> tuple[dict, dict]:
    """({scene: relMSE of ``best``}, {scene: relMSE of ``initial``}) on the ``test`` scenes,
    one scene's renderer alive at a time."""
    tested, initial_test = {}, {}
    for n in test:
        c = case(n, **kw)
        try:
            tested[n] = score(c, best)["relmse"]
            initial_test[n] = score(c, initial)["relmse"]
        finally:
            c.renderer.release()
    return tested, initial_test


def free_parameters(model: str, fixed: dict | None) -> tuple[dict, tuple]:
    """(the validated ``fixed`` settings, ``model``'s parameters left to fit). A fixed setting
    stays fixed: it is left out of the optimised set. An ``indirect_model`` other than
    ``model``, or nothing left to fit, is refused (:class:`~scenes.SettingsError`)."""
    from scenes import SettingsError
    from scenes.settings import APPROX, validate

    if model not in PARAMETERS:
        raise SettingsError(f"unknown model {model!r} (known: {', '.join(PARAMETERS)})", "model")
    fixed = validate(APPROX, dict(fixed or {}), None, "")
    if fixed.get("indirect_model", model) != model:
        raise SettingsError(
            f"{fixed['indirect_model']!r} conflicts with the model being fitted ({model!r}); "
            f"fit {fixed['indirect_model']} instead, or drop it",
            "--set indirect_model",
        )
    fixed.pop("indirect_model", None)
    spec = tuple(p for p in PARAMETERS[model] if p[0] not in fixed)
    if not spec:
        raise SettingsError(
            f"every free parameter of {model!r} is held fixed "
            f"({', '.join(p[0] for p in PARAMETERS[model])}); nothing to fit",
            "--set",
        )
    return fixed, spec


def _scene_id(name) -> str:
    """A scene named on the command line: a file by its resolved path, else its name."""
    path = Path(str(name))
    return str(path.resolve()) if path.suffix == ".toml" and path.is_file() else str(name)


def fit(
    model: str,
    train=TRAIN,
    test=TEST,
    *,
    fixed: dict | None = None,
    max_evaluations: int = 40,
    progress=None,
    **kw,
) -> Fit:
    """Nelder–Mead on the log of ``model``'s free parameters (clipped to their ranges),
    minimising the mean relMSE over ``train``; then the same numbers on ``test``. Settings in
    ``fixed`` keep their values and are not optimised (:func:`free_parameters`)."""
    from scipy.optimize import minimize

    shared = sorted(set(map(_scene_id, train)) & set(map(_scene_id, test)))
    if shared:
        raise SettingsError(
            f"train and test share {', '.join(shared)} (the test scenes must be unseen)", "--test"
        )
    fixed, spec = free_parameters(model, fixed)
    base = {"indirect_model": model, **fixed}
    start = time.perf_counter()
    cases = {n: case(n, **kw) for n in train}
    count = [0]

    def settings_of(x):
        return {
            **base,
            **{name: float(np.clip(math.exp(v), lo, hi)) for v, (name, _, lo, hi) in zip(x, spec)},
        }

    def objective(x):
        count[0] += 1
        scores = [score(c, settings_of(x))["relmse"] for c in cases.values()]
        value = float(np.mean(scores))
        if progress:
            progress(count[0], settings_of(x), value)
        return value

    try:
        x0, simplex = _first_simplex(spec)
        initial_train = {n: score(c, settings_of(x0))["relmse"] for n, c in cases.items()}
        best = settings_of(_nelder_mead(minimize, objective, x0, simplex, max_evaluations))
        trained = {n: score(c, best)["relmse"] for n, c in cases.items()}
    finally:
        for c in cases.values():
            c.renderer.release()
    tested, initial_test = _test_scores(test, best, settings_of(x0), kw)
    return Fit(
        model,
        best,
        trained,
        tested,
        initial_train,
        initial_test,
        count[0],
        time.perf_counter() - start,
        fixed,
    )


def params_text(settings: dict) -> str:
    return " ".join(
        f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in settings.items()
    )


def fit_text(summary: dict) -> str:
    fixed = summary.get("fixed") or {}
    lines = [
        f"{summary['model']}: "
        f"{params_text({k: v for k, v in summary['params'].items() if k not in fixed})} "
        f"({summary['evaluations']} evaluations, {summary['seconds']:.0f} s)",
        *([f"  held fixed: {params_text(summary['fixed'])}"] if summary.get("fixed") else []),
        f"  mean relMSE train {summary['mean_train']:.5f} "
        f"(start {summary['initial_mean_train']:.5f}), "
        f"test {summary['mean_test']:.5f} (start {summary['initial_mean_test']:.5f})",
    ]
    for split in ("train", "test"):
        lines += [f"  {split:5s} {n:22s} {v:.5f}" for n, v in summary[split].items()]
    if "preset" in summary:
        lines.append(f"  wrote {summary['preset']}")
    return "\n".join(lines)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(float(value)) if isinstance(value, float) else repr(value)


def preset_target(name: str, force: bool = False) -> Path:
    """Where ``volumelight fit --save NAME`` writes: ``NAME.toml`` in the user's presets folder
    (:func:`scenes.settings.user_preset_dir`), never the package. ``name`` must be a plain name
    (no path separator); a shipped preset's name is refused unless ``force`` (the user's preset
    then shadows the shipped one). Checked before any work (:class:`~scenes.SettingsError`)."""
    from scenes import SettingsError
    from scenes.settings import PRESET_NAME, SHIPPED_PRESETS, user_preset_dir

    if not PRESET_NAME.fullmatch(name):
        raise SettingsError(
            f"{name!r} is not a preset name: letters, digits, '_', '-', '.' and '+' only "
            "(no path; presets go to $VOLUMELIGHT_PRESETS or ~/.config/volumelight/presets)",
            "--save",
        )
    if name in SHIPPED_PRESETS and not force:
        raise SettingsError(
            f"{name!r} is a shipped preset; choose another name, or --force to save a user "
            "preset of that name that is looked up before the shipped one",
            "--save",
        )
    folder = user_preset_dir()
    if folder.exists() and not folder.is_dir():
        raise SettingsError(f"{folder}: the presets folder is not a folder", "--save")
    return folder / f"{name}.toml"


def save_preset(name: str, result: Fit, directory=None, force: bool = False) -> Path:
    """Write ``result``'s settings (fitted and fixed) as user preset ``name``
    (:func:`preset_target`; ``directory``: another folder, for tests), atomically."""
    from scenes.image import atomic_path

    summary = result.summary()
    path = preset_target(name, force)
    if directory is not None:
        path = Path(directory) / path.name
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [
        f'description = "indirect_model = {result.model}, fitted by volumelight fit: mean relMSE '
        f"{summary['mean_train']:.4f} on {len(result.train)} training scenes, "
        f'{summary["mean_test"]:.4f} on {len(result.test)} test scenes"',
        f"train = {list(result.train)!r}".replace("'", '"'),
        f"test = {list(result.test)!r}".replace("'", '"'),
        f"fixed = {_toml(sorted(result.fixed))}",
        "",
        "[approx]",
    ]
    for key, value in result.params.items():  # the fitted and the fixed settings
        lines.append(f"{key} = {_toml(value)}")
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path
