"""The ``volumelight`` command line.

Bad input (a scene file, a key, a setting) prints one line on stderr naming the file and the
key or value at fault, and exits with code 2; outputs are written to temporary files and
renamed, so an error or Ctrl-C never leaves a half-written file.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

EXIT_BAD_INPUT = 2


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


def _load_scene(args):
    import scenes

    scene = scenes.load(args.scene)
    overrides = _pairs(getattr(args, "scene_set", None), "--scene-set")
    return scene.with_(overrides) if overrides else scene


def approx_settings(args) -> dict:
    """Approx settings from the shared flags (``--slices`` …) and ``--set NAME=VALUE``."""
    out = {}
    for name in ("slices", "opacity", "precision", "preset"):
        if getattr(args, name, None) is not None:
            out[name] = getattr(args, name)
    out.update(_pairs(getattr(args, "set", None), "--set"))
    return out


# --------------------------------------------------------------------------------------------
# Commands

def cmd_scenes(args):
    import scenes

    for name, (path, description) in scenes.library().items():
        print(f"{name:24s} {description}")


def cmd_render(args):
    import approx
    import reference

    scene = _load_scene(args)
    out = Path(args.output)
    if args.renderer == "approx":
        mode = args.mode or "full"
        image = approx.render(scene, mode=mode, **approx_settings(args))
    else:
        mode = args.mode or "multiple"
        mode = int(mode) if str(mode).isdigit() else mode
        image = reference.render(scene, mode=mode, spp=args.spp, seeds=args.seeds, seed=args.seed,
                                 cache=not args.no_cache, progress=None)
    image.write_exr(out)
    png = image.save_png(out.with_suffix(".png"), exposure=args.exposure)
    print(f"wrote {out}")
    print(f"wrote {png}")
    if image.stderr is not None:
        print(f"mean per-pixel standard error {float(image.stderr.mean()):.3g} "
              f"(relative {float(image.stderr.mean() / max(image.pixels.mean(), 1e-12)):.2%})")


def cmd_compare(args):
    from . import compare
    from .report import replace_dir

    scene = _load_scene(args)
    comp = compare.run(scene, approx_settings(args), spp=args.spp, seeds=args.seeds, seed=args.seed,
                       cache=not args.no_cache)
    out = Path(args.output)
    with replace_dir(out) as tmp:
        summary = compare.write(comp, tmp)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        full = summary["rows"]["full"]["metrics"]
        print(f"{scene.name}: full vs multiple relMSE {full['relmse']['value']:.4g} "
              f"FLIP {full['flip']['value']:.4g} ΔE00 {full['ciede2000']['value']:.3g}")
        print(f"wrote {out / 'index.html'}")


def cmd_report(args):
    from .report import build

    index = build(args.suite, Path(args.output), cache=not args.no_cache, spp=args.spp)
    print(f"report: {index.resolve()}")


def cmd_bench(args):
    from . import bench

    config = _pairs(args.config, "--config") if args.config else None
    result = bench.run(quick=args.quick, out=Path(args.output), config=config)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(bench.table(result), end="")
        print(f"wrote {Path(args.output) / 'bench.json'}")


def cmd_fit(args):
    from . import fit

    result = fit.fit(args.model, args.train or fit.TRAIN, args.test or fit.TEST,
                     fixed=_pairs(args.set, "--set"), max_evaluations=args.evaluations, size=args.size, spp=args.spp, seeds=args.seeds,
                     progress=None if args.json else
                     lambda n, s, v: print(f"  {n:3d} {fit.params_text(s)} mean relMSE {v:.5f}"))
    summary = result.summary()
    if args.save:
        summary["preset"] = str(fit.save_preset(args.save, result))
    print(json.dumps(summary, indent=1) if args.json else fit.fit_text(summary))


def cmd_data_list(args):
    from scenes import data

    print(data.listing())


def cmd_data_fetch(args):
    from scenes import data

    if args.all == bool(args.names):
        raise data.DataError(" ".join(args.names) or "", "name one or more datasets, or --all "
                             f"(known: {', '.join(data.DATASETS)})")
    for name in list(data.DATASETS) if args.all else args.names:
        data.fetch(name, progressbar=not args.no_progress)


def cmd_view(args):
    from . import viewer

    scene = _load_scene(args)
    source = str(Path(args.scene).resolve()) if Path(args.scene).is_file() else args.scene
    try:
        viewer.run(scene, source=source, scene_overrides=_pairs(args.scene_set, "--scene-set"),
                   settings=approx_settings(args), scale=args.scale, output_dir=args.output,
                   spp=args.spp, seeds=args.seeds, exposure=args.exposure, log=args.log)
    except viewer.ViewerUnavailable as err:
        print(f"volumelight: {err}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT) from None


def _add_approx_flags(p):
    p.add_argument("--slices", type=int, help="approx: slices across the volume")
    p.add_argument("--opacity", choices=["physical", "paper"], help="approx: opacity model")
    p.add_argument("--precision", choices=["f32", "f16"], help="approx: buffer precision")
    p.add_argument("--preset", help="approx: a named set of settings, e.g. recommended")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="approx: any other setting, e.g. --set blur_radius=0.3 (repeatable)")


def _add_scene_flags(p):
    p.add_argument("scene", help="built-in scene name, or a .toml scene file")
    p.add_argument("--scene-set", action="append", metavar="KEY=VALUE",
                   help="override a scene key, e.g. --scene-set medium.density_scale=4")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="volumelight", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scenes", help="list the built-in scenes")
    p.set_defaults(func=cmd_scenes)

    p = sub.add_parser("render", help="render a scene to EXR (and a PNG preview)")
    _add_scene_flags(p)
    p.add_argument("--renderer", choices=["approx", "reference"], default="approx")
    p.add_argument("--mode", help="approx: full|direct|indirect|transmittance|unlit; "
                   "reference: transmittance|single|multiple|N (scattering order)")
    _add_approx_flags(p)
    p.add_argument("--spp", type=int, help="reference: samples per pixel (total over seeds)")
    p.add_argument("--seeds", type=int, help="reference: independent renders for the noise estimate")
    p.add_argument("--seed", type=int, default=0, help="reference: base seed")
    p.add_argument("--no-cache", action="store_true", help="reference: bypass the render cache")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG preview exposure (stops)")
    p.add_argument("-o", "--output", required=True, help="output .exr")
    p.set_defaults(func=cmd_render)
    p = sub.add_parser("compare", help="approx vs reference for one scene: images, metrics, page")
    _add_scene_flags(p)
    _add_approx_flags(p)
    p.add_argument("--spp", type=int, help="reference samples per pixel (total over seeds)")
    p.add_argument("--seeds", type=int, help="reference: independent renders for the noise estimate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-cache", action="store_true", help="re-render the reference")
    p.add_argument("--json", action="store_true", help="print metrics.json to stdout")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("view", help="an interactive window: the approximation live, the reference on R")
    _add_scene_flags(p)
    _add_approx_flags(p)
    p.add_argument("--scale", type=int, help="screen pixels per image pixel (default: up to 512 px)")
    p.add_argument("--spp", type=int, help="reference (R): samples per pixel (default: the scene's)")
    p.add_argument("--seeds", type=int, help="reference (R): independent renders")
    p.add_argument("--exposure", type=float, default=0.0, help="display exposure (stops)")
    p.add_argument("--log", action="store_true", help="print a line per frame (size, slices, time)")
    p.add_argument("-o", "--output", default="out/view", help="folder for S (save)")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("report", help="the comparison report: every scene and sweep of a suite")
    p.add_argument("--suite", choices=["quick", "full"], default="quick")
    p.add_argument("--spp", type=int, help="override the suite's reference samples per pixel (scenes and sweeps)")
    p.add_argument("--no-cache", action="store_true", help="re-render every reference")
    p.add_argument("-o", "--output", default="build/report", help="output folder")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("bench", help="frame times, lit/unlit ratios, reference rates, equal-error speed-up")
    p.add_argument("--quick", action="store_true", help="one small configuration (seconds)")
    p.add_argument("--config", action="append", metavar="NAME=VALUE",
                   help="measure only this configuration: volume=256, image=512, slices=256, "
                        "precision=f32 (repeatable; skips the equal-error phase)")
    p.add_argument("--json", action="store_true", help="print the JSON to stdout")
    p.add_argument("-o", "--output", default="build/bench", help="output folder")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("fit", help="fit an indirect model's free parameters to cached references "
                       "(mean relMSE on training scenes, reported on disjoint test scenes)")
    p.add_argument("model", choices=["paper", "scattered", "forward", "octaves"])
    p.add_argument("--train", nargs="+", metavar="SCENE", help="training scenes (default: reports.fit.TRAIN)")
    p.add_argument("--test", nargs="+", metavar="SCENE", help="test scenes (default: reports.fit.TEST)")
    p.add_argument("--evaluations", type=int, default=40, help="Nelder–Mead evaluations at most")
    p.add_argument("--size", type=int, default=64, help="camera pixels per side")
    p.add_argument("--spp", type=int, default=256, help="reference samples per pixel")
    p.add_argument("--seeds", type=int, default=8, help="reference seeds")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="an approx setting held fixed while fitting, e.g. --set octaves=4 (repeatable)")
    p.add_argument("--save", metavar="NAME", help="save the fitted settings as preset NAME")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("data", help="the real datasets: list them, fetch them into the cache")
    data_sub = p.add_subparsers(dest="data_command", required=True)
    q = data_sub.add_parser("list", help="each dataset: where it is, its size, licence, source")
    q.set_defaults(func=cmd_data_list)
    q = data_sub.add_parser("fetch", help="download (and convert) datasets into the cache; "
                            "$VOLUMELIGHT_DATA_URL names a mirror of the prepared files")
    q.add_argument("names", nargs="*", metavar="NAME", help="dataset name(s)")
    q.add_argument("--all", action="store_true", help="every dataset")
    q.add_argument("--no-progress", action="store_true", help="no progress bar")
    q.set_defaults(func=cmd_data_fetch)
    return ap


def main(argv=None) -> int:
    from scenes import SceneError, SettingsError

    import approx

    args = parser().parse_args(argv)
    try:
        args.func(args)
    except (SceneError, SettingsError, approx.UnsupportedGeometry, approx.GLUnavailable) as err:
        print(f"volumelight: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("volumelight: interrupted; no output written", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
