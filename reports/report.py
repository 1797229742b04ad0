"""The HTML report: every scene of a suite compared and decomposed, plus the sweeps.

``volumelight report --suite quick|full -o DIR``. The report is built in a temporary folder
beside DIR and swapped in at the end, so an interrupted run leaves the previous report intact.
:func:`replace_dir` (used by ``compare``, ``report`` and ``bench``) only ever replaces an empty
folder or one that a previous run marked as ours (:data:`MARKER`); a folder it did not write,
or a file, is refused with :class:`OutputError`.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import re
import shutil
import signal
import tempfile
import time
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import approx
import reference
import scenes
from scenes import SettingsError
from scenes.image import atomic_path, current_umask

from . import compare, figures, html, models, sweeps


@dataclass(frozen=True)
class Suite:
    name: str
    scenes: tuple
    spp: int
    seeds: int
    sweeps: dict = field(default_factory=dict)   # scene -> sweep names
    sweep_spp: int | None = None
    sweep_resolution: tuple | None = None        # sweeps at a smaller image, for time
    approx: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)  # [reference] keys set on every scene


SUITES = {
    # ≤ 10 minutes on 2 cores with an empty cache, and no dataset needed: four procedural
    # scenes (thin, forward-scattering, a cloud, a back-lit smoke plume), and the phase, blur,
    # slice and light-angle sweeps on a small image. The datasets belong to the full suite.
    "quick": Suite(
        "quick", scenes=("sphere-thin", "sphere-forward-hg", "cloud-procedural", "smoke-procedural"),
        spp=512, seeds=8,
        sweeps={"sphere-thin": ("phase_g", "blur_radius", "slices", "light_angle")},
        sweep_spp=256, sweep_resolution=(64, 64)),
    "full": Suite(
        "full", scenes=tuple(scenes.library()), spp=1024, seeds=8,
        sweeps={"sphere-thin": tuple(sweeps.SWEEPS), "cloud-procedural": tuple(sweeps.SWEEPS)},
        sweep_spp=512, sweep_resolution=(96, 96)),
}


MARKER = ".volumelight-output"     # in every output folder: "a previous output of ours"


class OutputError(Exception):
    """An output path that volumelight refuses to write (one line: the path and why)."""


def _is_ours(folder: Path) -> bool:
    try:
        data = json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("tool") == "volumelight"


def check_output_dir(out) -> Path:
    """The absolute path of ``out`` if an output folder may be written there — it does not
    exist, or it is an empty folder, or a previous output of ours (it holds :data:`MARKER`);
    else :class:`OutputError`. Nothing is ever deleted that volumelight did not write, and a
    file is never replaced by a folder."""
    if str(out) == "":
        raise OutputError("-o: the output path is empty")
    given = Path(out)
    out = Path(os.path.abspath(given))
    if out.parent == out:
        raise OutputError(f"{out}: refusing to replace the root folder")
    if out.is_symlink():
        raise OutputError(f"{out}: is a symbolic link; refusing to replace it (name the folder itself)")
    cwd = Path.cwd().resolve()
    if out.exists() and (out.resolve() == cwd or out.resolve() in cwd.parents):
        raise OutputError(f"{given}: is the working folder (or contains it); choose a new folder for -o")
    if out.exists():
        if not out.is_dir():
            raise OutputError(f"{out}: exists and is not a folder; refusing to replace a file with a folder")
        if os.listdir(out) and not _is_ours(out):
            raise OutputError(f"{out}: folder exists and is not a volumelight output (it has no {MARKER}); "
                              f"refusing to delete it: empty it or choose another -o")
    check_writable(out, OutputError)               # where the temporary folder goes
    return out


def check_writable(path: Path, error=None) -> None:
    """Raise ``error`` (default :class:`OutputError`) unless ``path`` can be created: its
    nearest existing ancestor is a writable folder."""
    error = error or OutputError
    ancestor = Path(path).parent
    while not ancestor.exists() and ancestor.parent != ancestor:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise error(f"cannot write {path}: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise error(f"cannot write {path}: {ancestor} is not writable")


def _marker(command: str) -> str:
    import importlib.metadata as md

    try:
        version = md.version("volumelight")
    except md.PackageNotFoundError:
        version = None
    return json.dumps({"tool": "volumelight", "command": command, "version": version,
                       "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                       "note": "written by volumelight; the next run with this -o replaces the "
                               "whole folder (a folder without this file is never replaced)"},
                      indent=1) + "\n"


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    import ctypes
    import errno

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def replace_dir(out: Path, command: str = "output"):
    """Yield a new temporary folder beside ``out``, marked as ours; on success it replaces
    ``out`` in one step. ``out`` must pass :func:`check_output_dir` (checked before and again
    at the end). On any error, Ctrl-C or SIGTERM the temporary folder is removed and the
    previous content of ``out`` is untouched. Folders get ``0o777 & ~umask``."""
    out = check_output_dir(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())
        (tmp / MARKER).write_text(_marker(command))
        yield tmp
        check_output_dir(out)                      # it may have changed while we worked
        _swap(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap(tmp: Path, out: Path):
    signals = {signal.SIGINT, signal.SIGTERM}
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, signals)   # no half-done swap
    try:
        if not out.exists():
            os.rename(tmp, out)
        elif _exchange(tmp, out):                 # tmp now holds the previous output
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.replace(out, old)
            try:
                os.replace(tmp, out)
            except BaseException:
                os.replace(old, out)
                raise
            shutil.rmtree(old, ignore_errors=True)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def load_suite(suite: Suite) -> dict:
    """Every scene of the suite, validated and its data found, before the first render: a
    missing dataset fails in a second, not after minutes of rendering."""
    loaded = {name: scenes.load(name).with_({f"reference.{k}": v for k, v in suite.reference.items()})
              for name in suite.scenes}
    for scene in loaded.values():
        scene.volume.verify()
    return loaded


def _headline(summary: dict) -> dict:
    full = summary["rows"]["full"]["metrics"]
    rows = summary["rows"]
    shown = ("relmse", "flip", "ciede2000", "ssim", "bias", "rmse")
    return {
        **{name: full[name]["value"] for name in shown},
        "noisy": {name: bool(full[name].get("noisy")) for name in shown},
        "direct_relmse": rows["direct"]["metrics"]["relmse"]["value"],
        "indirect_relmse": rows["indirect"]["metrics"]["relmse"]["value"],
        "approx_frame_s": rows["full"]["approx_frame_s"],
        "reference_s": rows["full"]["reference_wall_s"],
    }


def _folder_name(name: str) -> str:
    """A scene's folder inside the report (its name, made safe as one path component)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip(".-") or "scene"


def check_spp(spp, seeds: int, flag: str = "spp") -> int:
    """``spp`` if it is a positive multiple of ``seeds`` (each seed renders spp / seeds samples
    per pixel), else :class:`SettingsError`: never a silent substitution."""
    if isinstance(spp, bool) or not isinstance(spp, int) or spp < 1:
        raise SettingsError(f"must be a positive integer, got {spp!r}", flag)
    if spp % seeds:
        raise SettingsError(f"must be a positive multiple of seeds ({seeds}), got {spp}", flag)
    return spp


def resolve_suite(suite: "str | Suite", integrator: str | None = None) -> Suite:
    """A :class:`Suite` from its name; ``integrator`` (``--integrator``) set on every scene."""
    suite = SUITES[suite] if isinstance(suite, str) else suite
    return suite if integrator is None else replace(suite, reference={**suite.reference,
                                                                      "integrator": integrator})


def build(suite: "str | Suite", out: Path, *, progress: bool | None = None, cache: bool = True,
          spp: int | None = None, integrator: str | None = None) -> Path:
    """Build the report of a suite (a name in :data:`SUITES`, or a :class:`Suite`) into ``out``."""
    from tqdm import tqdm

    suite = resolve_suite(suite, integrator)
    suite_name = suite.name
    if spp is not None:                              # --spp overrides both
        spp = sweep_spp = check_spp(spp, suite.seeds, "--spp")
    else:
        spp = check_spp(suite.spp, suite.seeds, f"suite {suite_name}: spp")
        sweep_spp = check_spp(suite.sweep_spp or suite.spp, suite.seeds, f"suite {suite_name}: sweep_spp")
    started = time.perf_counter()
    loaded = load_suite(suite)
    report = {"suite": suite_name, "created": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
              "machine": f"{platform.node()} ({os.cpu_count()} CPUs, {platform.machine()})",
              "reference_settings": {"spp": spp, "seeds": suite.seeds, **suite.reference}, "approx_settings": suite.approx,
              "scenes": [], "sweeps": []}
    with replace_dir(out, f"report --suite {suite_name}") as tmp:
        for entry, scene in tqdm(loaded.items(), desc=f"report {suite_name}", unit="scene",
                                 disable=progress is False):
            name = _folder_name(scene.name)
            folder = tmp / "scenes" / name
            folder.mkdir(parents=True)
            try:
                comp = compare.run(scene, suite.approx, spp=spp, seeds=suite.seeds, cache=cache,
                                   progress=progress, budget=True)
            except approx.UnsupportedGeometry as why:
                image = reference.render(scene, "multiple", spp=spp, seeds=suite.seeds, cache=cache,
                                         progress=progress)
                image.write_exr(folder / "reference.exr")
                image.save_png(folder / "reference.png", exposure=compare.preview_exposure(image.pixels))
                html.write_reference_only_page(name, scene.description, str(why), folder, "../../index.html")
                report["scenes"].append({"name": name, "link": f"scenes/{name}/index.html",
                                         "reason": str(why)})
                continue
            scene_sweeps = []
            for sweep_name in suite.sweeps.get(name, ()):
                small = scene.with_({"camera.resolution": list(suite.sweep_resolution)}) \
                    if suite.sweep_resolution else scene
                result = sweeps.run(sweeps.SWEEPS[sweep_name], small, suite.approx,
                                    spp=sweep_spp, seeds=suite.seeds, progress=progress,
                                    out=folder, cache=cache)
                scene_sweeps.append(result)
                report["sweeps"].append({**result, "link": f"scenes/{name}/index.html#sweep-{sweep_name}",
                                         "folder": f"scenes/{name}/"})
            summary = compare.write(comp, folder, sweeps=scene_sweeps, back_link="../../index.html")
            report.setdefault("models", {})[name] = models.of_scene(scene, suite.approx, spp, suite.seeds,
                                                                    cache, progress, baseline=comp)
            report["scenes"].append({"name": name, "link": f"scenes/{name}/index.html",
                                     "strip": f"scenes/{name}/full_side_by_side.png",
                                     "budget": summary["budget"],
                                     "headline": _headline(summary)})
            report["versions"] = summary["versions"]
        report["wall_s"] = time.perf_counter() - started
        report.setdefault("versions", compare.versions())
        with atomic_path(tmp / "report.json") as t:
            t.write_text(json.dumps(report, indent=1, default=float))
        if report.get("models"):
            figures.pareto(report["models"], tmp / "models.png", peers=tuple(models.PEERS))
            report["models_plot"] = "models.png"
        budgets = {s["name"]: s["budget"] for s in report["scenes"] if s.get("budget")}
        if budgets:
            figures.budget_bars(budgets, tmp / "budget.png", "Error budget per scene")
            report["budget_plot"] = "budget.png"
        html.write_index(report, tmp / "index.html")
    return Path(out) / "index.html"
