"""The ``volumelight`` subcommands (``cmd_*``, one per subcommand) and what they share: the
scene and settings flags read into a scene and a settings table, the output paths checked
before any work, and :class:`CLIError`. :mod:`volumelight.cli` builds the parser that
dispatches to them and turns every error into one line on stderr.
"""

from __future__ import annotations

import contextlib
import sys
import tomllib
from pathlib import Path

EXIT_BAD_INPUT = 2


class CLIError(Exception):
    """Bad input found by the command line itself: one line, exit code 2."""


@contextlib.contextmanager
def _writing(path):
    """An OSError while writing ``path`` becomes one line naming the path and why."""
    try:
        yield
    except OSError as err:
        where = f" ({err.filename})" if err.filename and str(err.filename) != str(path) else ""
        raise CLIError(f"cannot write {path}: {err.strerror or err}{where}") from None


def exr_output(text: str) -> Path:
    """``render -o``: an ``.exr`` file path (the PNG preview goes beside it, same stem)."""
    if text == "":
        raise CLIError("-o: the output path is empty")
    path = Path(text)
    if path.suffix.lower() != ".exr":
        raise CLIError(
            f"{text}: render -o must name an .exr file (the PNG preview is written beside it)"
        )
    for target in (path, path.with_suffix(".png")):
        if target.is_dir():
            raise CLIError(f"{target}: is a folder; render -o names an .exr file")
    from reports.publish.output import check_writable

    check_writable(path, CLIError)
    return path


def output_dir(text: str) -> Path:
    """``compare``/``report``/``bench -o``: a folder we may (re)place, checked before any work."""
    from reports.publish.output import check_output_dir

    return check_output_dir(text)


def check_reference_settings(scene, spp, seeds, seed):
    """spp, seeds and seed as the reference will resolve them (flag, else the scene's
    ``[reference]`` table, else the defaults), through the one settings vocabulary — refused
    before any work, never substituted (spp a positive multiple of seeds, seeds 32-bit)."""
    from reference import settings_for

    settings_for(scene, spp, seeds, seed, None)


def check_exposure(value, flag: str) -> float:
    """``--exposure``: finite, within ±64 stops (:func:`scenes.image.check_exposure`)."""
    from scenes.image import check_exposure as check

    return check(value, flag)


def check_cache(args):
    if not getattr(args, "no_cache", False):
        from reference import cache

        cache.check_dir()


def _json(obj) -> str:
    """``--json`` output: strict JSON, non-finite numbers as null with a reason
    (:func:`reports.publish.output.dumps`, the writer of every JSON file too)."""
    from reports.publish.output import dumps

    return dumps(obj)


def _value(text: str):
    """A TOML value (``3``, ``0.5``, ``[1, 0, 0]``, ``true``, ``"pre"``), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _pairs(items, flag):
    from scenes import SettingsError

    out = {}
    for item in items or []:
        if "=" not in item:
            raise SettingsError(f"expected NAME=VALUE, got {item!r}", flag)
        name, text = item.split("=", 1)
        out[name.strip()] = _value(text.strip())
    return out


def _from_working_folder(overrides: dict) -> dict:
    """A relative file path given on the command line (``--scene-set volume.source=foo.npy``,
    or a ``volume`` table's ``source``) is the working folder's, not the scene file's: made
    absolute here. ``procedural:``/``dataset:`` sources are not paths."""

    def absolute(src):
        if not isinstance(src, str) or src.partition(":")[0] in ("procedural", "dataset"):
            return src
        path = Path(src).expanduser()
        return src if path.is_absolute() else str(Path.cwd() / path)

    out = dict(overrides)
    if "volume.source" in out:
        out["volume.source"] = absolute(out["volume.source"])
    if isinstance(out.get("volume"), dict) and "source" in out["volume"]:
        out["volume"] = {**out["volume"], "source": absolute(out["volume"]["source"])}
    return out


def _load_scene(args):
    import scenes

    scene = scenes.load(args.scene)
    overrides = _pairs(getattr(args, "scene_set", None), "--scene-set")
    return scene.with_(_from_working_folder(overrides)) if overrides else scene


#: The approx settings that have a flag of their own (``mode``: ``render --mode``).
FLAGGED = ("mode", "slices", "opacity", "precision", "preset")


def approx_settings(args) -> dict:
    """Approx settings from the shared flags (``--slices`` …) and ``--set NAME=VALUE``.

    A setting with a flag of its own (:data:`FLAGGED`) may be given either way: ``--set
    mode=direct`` is ``--mode direct``. Given both ways with different values it is refused
    (one line naming both), never silently decided."""
    from scenes import SettingsError

    out = {}
    for name in FLAGGED:
        if getattr(args, name, None) is not None:
            out[name] = getattr(args, name)
    for name, value in _pairs(getattr(args, "set", None), "--set").items():
        if name in out and out[name] != value:
            raise SettingsError(
                f"contradicts --{name} {out[name]!r} (give the setting once)",
                f"--set {name}={value!r}",
            )
        out[name] = value
    return out


# --------------------------------------------------------------------------------------------
# Commands


def cmd_scenes(args):
    import scenes

    for name, (_path, description) in scenes.library().items():
        print(f"{name:24s} {description}")


def cmd_render(args):
    import approx
    import reference

    check_exposure(args.exposure, "--exposure")
    scene = _load_scene(args)
    out = exr_output(args.output)
    if args.renderer == "reference" and (set(approx_settings(args)) - {"mode"} or args.set):
        flags = [f"--{n}" for n in ("slices", "opacity", "precision", "preset")]
        given = [f for f in flags if getattr(args, f[2:], None) is not None]
        given += ["--set"] if args.set else []
        raise CLIError(
            f"{', '.join(given)}: approx settings; --renderer reference does not use them "
            "(drop them, or render with --renderer approx)"
        )
    if args.renderer == "approx":
        settings = approx_settings(args)  # --mode, or --set mode=…
        image = approx.render(scene, **{"mode": "full", **settings})
    else:
        mode = args.mode or "multiple"
        mode = int(mode) if str(mode).isdigit() else mode
        check_reference_settings(scene, args.spp, args.seeds, args.seed)
        check_cache(args)
        image = reference.render(
            scene,
            mode=mode,
            spp=args.spp,
            seeds=args.seeds,
            seed=args.seed,
            cache=not args.no_cache,
            progress=None,
        )
    png = out.with_suffix(".png")
    with _writing(out):
        image.write_exr(out)
    print(f"wrote {out}")
    try:
        with _writing(png):
            image.save_png(png, exposure=args.exposure)
    except CLIError as err:
        raise CLIError(f"{err} ({out} was written and is kept)") from None
    print(f"wrote {png}")
    if image.stderr is not None:
        print(
            f"mean per-pixel standard error {float(image.stderr.mean()):.3g} "
            f"(relative {float(image.stderr.mean() / max(image.pixels.mean(), 1e-12)):.2%})"
        )


def _metric_text(row: dict, name: str, label: str, spec: str) -> str:
    value = row[name]["value"]
    if value is None:
        return f"{label} n/a ({row[name].get('reason', 'not measured')})"
    return f"{label} {value:{spec}}"


def budget_lines(budget: dict | None) -> list[str]:
    """The error budget as text: one line per budget line, as the report's table has them
    (signed energy and relMSE, each beside its noise floor)."""
    from reports.measures.budget import TITLES

    if not budget:
        return []
    out = []
    for name, title in TITLES.items():
        if name in budget:
            b = budget[name]
            out.append(
                f"  budget {name:14s} energy {b['energy']:+.4f} (noise {b['energy_noise']:.2g}) "
                f"relMSE {b['relmse']:.4g} (noise {b['relmse_noise']:.2g})  {title}"
            )
    if budget.get("dominant"):
        out.append(f"  budget dominant: {budget['dominant']}")
    return out


def cmd_compare(args):
    from reports.publish import pages
    from reports.publish.output import replace_dir
    from reports.studies import compare

    scene = _load_scene(args)
    settings = approx_settings(args)
    if "mode" in settings:
        raise CLIError(
            f"--set mode={settings['mode']}: compare renders every mode "
            "(full, direct, indirect, transmittance); use render --mode for one"
        )
    check_reference_settings(scene, args.spp, args.seeds, args.seed)
    out = output_dir(args.output)
    check_cache(args)
    comp = compare.run(
        scene,
        settings,
        spp=args.spp,
        seeds=args.seeds,
        seed=args.seed,
        cache=not args.no_cache,
        budget=not args.no_budget,
    )
    with _writing(out), replace_dir(out, "compare") as tmp:
        summary = pages.write_comparison(comp, tmp)
    if args.json:
        print(_json(summary))
    else:
        full = summary["rows"]["full"]["metrics"]
        print(
            f"{scene.name}: full vs multiple {_metric_text(full, 'relmse', 'relMSE', '.4g')} "
            f"{_metric_text(full, 'flip', 'FLIP', '.4g')} "
            f"{_metric_text(full, 'ciede2000', 'ΔE00', '.3g')}"
        )
        for text in budget_lines(summary.get("budget")):
            print(text)
        print(f"wrote {out / 'index.html'}")


def cmd_report(args):
    from reports.suites import cluster as distributed

    if args.scheduler is not None and not args.scheduler.strip():
        raise CLIError(
            "--scheduler: the address is empty (give the Dask scheduler's, e.g. "
            "tcp://host:8786, or leave the flag out to render in this process)"
        )
    out = output_dir(args.output)
    check_cache(args)
    index = distributed.build(
        args.suite,
        out,
        cache=not args.no_cache,
        spp=args.spp,
        workers=args.workers,
        scheduler=args.scheduler,
        threads=args.worker_threads,
        seeds_per_task=args.seeds_per_task,
        integrator=args.integrator,
    )
    print(f"report: {index.resolve()}")


def cmd_bench(args):
    """Measured into a temporary folder beside ``-o`` (bench.json and bench.md rewritten after
    each measurement), swapped in whole at the end (:func:`reports.publish.output.replace_dir`):
    an error, a full disk, Ctrl-C or SIGTERM leave the previous output as it was."""
    from reports.publish import bench as bench_files
    from reports.publish.output import replace_dir
    from reports.studies import bench
    from reports.suites.plan import SUITES

    out = output_dir(args.output)
    if not args.quick:
        check_cache(args)  # the equal-error part reads and fills the reference cache
    config = _pairs(args.config, "--config") if args.config else None

    def save(result, folder):
        with _writing(out):
            bench_files.write(result, folder)

    with replace_dir(out, "bench") as tmp:
        result = bench.run(
            quick=args.quick,
            save=lambda r: save(r, tmp),
            config=config,
            equal_error_suite=SUITES["quick"],
        )
    if args.json:
        print(_json(result))
    else:
        print(bench_files.table(result), end="")
        print(f"wrote {out / 'bench.json'}")


def cmd_fit(args):
    from reports.studies import fit

    fixed, _free = fit.free_parameters(args.model, _pairs(args.set, "--set"))
    if args.save:  # checked before any work
        fit.preset_target(args.save, args.force)
    result = fit.fit(
        args.model,
        args.train or fit.TRAIN,
        args.test or fit.TEST,
        fixed=fixed,
        max_evaluations=args.evaluations,
        size=args.size,
        spp=args.spp,
        seeds=args.seeds,
        progress=None
        if args.json
        else lambda n, s, v: print(f"  {n:3d} {fit.params_text(s)} mean relMSE {v:.5f}"),
    )
    summary = result.summary()
    if args.save:
        with _writing(fit.preset_target(args.save, args.force)):
            summary["preset"] = str(fit.save_preset(args.save, result, force=args.force))
    print(_json(summary) if args.json else fit.fit_text(summary))


def cmd_data_list(args):
    from scenes import data

    print(data.listing())


def cmd_data_fetch(args):
    from scenes import data

    if args.all == bool(args.names):
        raise data.DataError(
            " ".join(args.names) or "",
            f"name one or more datasets, or --all (known: {', '.join(data.DATASETS)})",
        )
    for name in list(data.DATASETS) if args.all else args.names:
        data.fetch(name, progressbar=not args.no_progress)


def cmd_view(args):
    from volumelight import viewer
    from volumelight.viewer.model import window_scale

    check_exposure(args.exposure, "--exposure")
    scene = _load_scene(args)
    window_scale(args.scale, scene.camera.resolution, "--scale")  # before any window opens
    source = str(Path(args.scene).resolve()) if Path(args.scene).is_file() else args.scene
    try:
        viewer.run(
            scene,
            source=source,
            scene_overrides=_pairs(args.scene_set, "--scene-set"),
            settings=approx_settings(args),
            scale=args.scale,
            output_dir=args.output,
            spp=args.spp,
            seeds=args.seeds,
            exposure=args.exposure,
            log=args.log,
        )
    except viewer.ViewerUnavailable as err:
        print(f"volumelight: {err}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT) from None
