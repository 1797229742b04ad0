"""The ``volumelight`` command line.

Bad input (a scene file, a key, a setting, an output path that cannot or may not be written)
prints one line on stderr naming the file and the key, value or path at fault, and exits with
code 2 — every such path goes through :func:`fail`. Outputs are written to temporary files
and folders and renamed, so an error, Ctrl-C (exit 130) or SIGTERM (exit 143) never leaves a
half-written file or a temporary one. An output folder (``compare``/``report``/``bench -o``)
replaces only an empty folder or a previous output of ours (it holds ``.volumelight-output``);
``render -o`` names an ``.exr`` file and its PNG preview goes beside it.
"""

from __future__ import annotations

import argparse
import signal
import sys

from scenes.settings import APPROX, REFERENCE

from .commands import (
    EXIT_BAD_INPUT,
    CLIError,
    cmd_bench,
    cmd_compare,
    cmd_data_fetch,
    cmd_data_list,
    cmd_fit,
    cmd_render,
    cmd_report,
    cmd_scenes,
    cmd_view,
)
from .training import cmd_train

EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that every ``with`` block unwinds (a BaseException,
    like KeyboardInterrupt, so that no ``except Exception`` swallows it)."""


_signalled = []  # SIGTERM received in this run (a library may wrap the exception)


def _on_sigterm(signum, frame):
    _signalled.append(signum)
    raise Terminated()


def fail(message) -> int:
    """THE error exit: print ``volumelight: <message>`` as one line on stderr; return 2."""
    text = " ".join(str(message).split())
    print(f"volumelight: {text}", file=sys.stderr)
    return EXIT_BAD_INPUT


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's usage + error: one line too
        raise CLIError(f"{self.prog}: {message}")


# --------------------------------------------------------------------------------------------
# The parser


def _add_approx_flags(p):
    p.add_argument("--slices", type=int, help="approx: slices across the volume")
    p.add_argument("--opacity", choices=APPROX["opacity"].choices, help="approx: opacity model")
    p.add_argument(
        "--precision", choices=APPROX["precision"].choices, help="approx: buffer precision"
    )
    p.add_argument("--preset", help="approx: a named set of settings, e.g. recommended")
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="approx: any other setting, e.g. --set blur_radius=0.3 (repeatable)",
    )


def _add_scene_flags(p):
    p.add_argument("scene", help="built-in scene name, or a .toml scene file")
    p.add_argument(
        "--scene-set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scene key, e.g. --scene-set medium.density_scale=4",
    )


def _add_render(sub):
    from reference import DEPTHS

    p = sub.add_parser("render", help="render a scene to EXR (and a PNG preview)")
    _add_scene_flags(p)
    p.add_argument("--renderer", choices=["approx", "reference"], default="approx")
    p.add_argument(
        "--mode",
        help=f"approx: {'|'.join(APPROX['mode'].choices)}; "
        f"reference: {'|'.join(DEPTHS)}|N (scattering order)",
    )
    _add_approx_flags(p)
    p.add_argument("--spp", type=int, help="reference: samples per pixel (total over seeds)")
    p.add_argument(
        "--seeds", type=int, help="reference: independent renders for the noise estimate"
    )
    p.add_argument("--seed", type=int, default=0, help="reference: base seed")
    p.add_argument("--no-cache", action="store_true", help="reference: bypass the render cache")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG preview exposure (stops)")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="output .exr file (the PNG preview is written beside it, same name)",
    )
    p.set_defaults(func=cmd_render)


def _add_compare(sub):
    p = sub.add_parser("compare", help="approx vs reference for one scene: images, metrics, page")
    _add_scene_flags(p)
    _add_approx_flags(p)
    p.add_argument("--spp", type=int, help="reference samples per pixel (total over seeds)")
    p.add_argument(
        "--seeds", type=int, help="reference: independent renders for the noise estimate"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-cache", action="store_true", help="re-render the reference")
    p.add_argument(
        "--no-budget",
        action="store_true",
        help="skip the error budget (its extra approx and reference renders)",
    )
    p.add_argument("--json", action="store_true", help="print metrics.json to stdout")
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)
    p.set_defaults(func=cmd_compare)


def _add_view(sub):
    p = sub.add_parser(
        "view", help="an interactive window: the approximation live, the reference on R"
    )
    _add_scene_flags(p)
    _add_approx_flags(p)
    p.add_argument(
        "--scale", type=int, help="screen pixels per image pixel (default: up to 512 px)"
    )
    p.add_argument(
        "--spp", type=int, help="reference (R): samples per pixel (default: the scene's)"
    )
    p.add_argument("--seeds", type=int, help="reference (R): independent renders")
    p.add_argument("--exposure", type=float, default=0.0, help="display exposure (stops)")
    p.add_argument("--log", action="store_true", help="print a line per frame (size, slices, time)")
    p.add_argument("-o", "--output", default="out/view", help="folder for S (save)")
    p.set_defaults(func=cmd_view)


def _add_report(sub):
    from reports.suites.plan import SUITES

    p = sub.add_parser("report", help="the comparison report: every scene and sweep of a suite")
    p.add_argument("--suite", choices=tuple(SUITES), default="quick")
    p.add_argument(
        "--spp",
        type=int,
        help="override the suite's reference samples per pixel (scenes and sweeps)",
    )
    p.add_argument("--no-cache", action="store_true", help="re-render every reference")
    p.add_argument(
        "--integrator",
        choices=REFERENCE["integrator"].choices,
        help="the reference integrator for every scene (default: each scene's "
        "[reference] integrator, else auto = vl_volpath with brick majorants)",
    )
    p.add_argument(
        "--workers",
        type=int,
        help="render the references on a local Dask cluster of N "
        "worker processes ($VOLUMELIGHT_WORKERS; default: in this process)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="render the references on an existing Dask "
        "cluster whose workers share $VOLUMELIGHT_CACHE ($VOLUMELIGHT_SCHEDULER)",
    )
    p.add_argument(
        "--worker-threads",
        type=int,
        help="Dr.Jit threads per worker "
        "($VOLUMELIGHT_WORKER_THREADS; default: cores / workers, at least 2)",
    )
    p.add_argument(
        "--seeds-per-task",
        type=int,
        help="seeds each task renders ($VOLUMELIGHT_SEEDS_PER_TASK; default 1)",
    )
    p.add_argument("-o", "--output", default="build/report", help=OUTPUT_HELP)
    p.set_defaults(func=cmd_report)


def _add_bench(sub):
    p = sub.add_parser(
        "bench", help="frame times, lit/unlit ratios, reference rates, equal-error speed-up"
    )
    p.add_argument("--quick", action="store_true", help="one small configuration (seconds)")
    p.add_argument(
        "--config",
        action="append",
        metavar="NAME=VALUE",
        help="measure only this configuration: volume=256, image=512, slices=256, "
        "precision=f32 (repeatable; skips the equal-error phase)",
    )
    p.add_argument("--json", action="store_true", help="print the JSON to stdout")
    p.add_argument("-o", "--output", default="build/bench", help=OUTPUT_HELP)
    p.set_defaults(func=cmd_bench)


def _add_fit(sub):
    from reports.studies import fit

    p = sub.add_parser(
        "fit",
        help="fit an indirect model's free parameters to cached references "
        "(mean relMSE on training scenes, reported on disjoint test scenes)",
    )
    p.add_argument("model", choices=tuple(fit.PARAMETERS))
    p.add_argument(
        "--train",
        nargs="+",
        metavar="SCENE",
        help=f"training scenes (default: {' '.join(fit.TRAIN)})",
    )
    p.add_argument(
        "--test", nargs="+", metavar="SCENE", help=f"test scenes (default: {' '.join(fit.TEST)})"
    )
    p.add_argument("--evaluations", type=int, default=40, help="Nelder–Mead evaluations at most")
    p.add_argument("--size", type=int, default=64, help="camera pixels per side")
    p.add_argument("--spp", type=int, default=256, help="reference samples per pixel")
    p.add_argument("--seeds", type=int, default=8, help="reference seeds")
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="an approx setting held fixed while fitting (left out of the fitted set), "
        "e.g. --set octaves=4 (repeatable)",
    )
    p.add_argument(
        "--save",
        metavar="NAME",
        help="save the fitted settings as user preset NAME "
        "($VOLUMELIGHT_PRESETS, else ~/.config/volumelight/presets; looked up before the "
        "shipped presets)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="--save: allow a shipped preset's name (the user's preset then shadows it)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_fit)


def _add_data(sub):
    p = sub.add_parser("data", help="the real datasets: list them, fetch them into the cache")
    data_sub = p.add_subparsers(dest="data_command", required=True)
    q = data_sub.add_parser("list", help="each dataset: where it is, its size, licence, source")
    q.set_defaults(func=cmd_data_list)
    q = data_sub.add_parser(
        "fetch",
        help="download (and convert) datasets into the cache; "
        "$VOLUMELIGHT_DATA_URL names a mirror of the prepared files",
    )
    q.add_argument("names", nargs="*", metavar="NAME", help="dataset name(s)")
    q.add_argument("--all", action="store_true", help="every dataset")
    q.add_argument("--no-progress", action="store_true", help="no progress bar")
    q.set_defaults(func=cmd_data_fetch)


def _add_train(sub):
    p = sub.add_parser(
        "train",
        help="train the learned field's network on probed procedural volumes "
        "(needs PyTorch: pip install 'volumelight[train]')",
    )
    p.add_argument(
        "--volumes",
        type=int,
        nargs="+",
        default=[100],
        help="procedural training volumes: one count, or one per --resolution",
    )
    p.add_argument("--points", type=int, default=2000, help="probe points per volume")
    p.add_argument("--spp", type=int, default=256, help="probe directions per point")
    p.add_argument("--steps", type=int, default=4000, help="Adam steps")
    p.add_argument("--width", type=int, default=16, help="hidden width H (1..64)")
    p.add_argument("--blocks", type=int, default=1, help="residual blocks K")
    p.add_argument("--batch", type=int, default=2048, help="samples per step")
    p.add_argument("--lr", type=float, default=3e-3, help="initial Adam step size")
    p.add_argument("--seed", type=int, default=0, help="initialisation and minibatch seed")
    p.add_argument(
        "--tries",
        type=int,
        default=1,
        help="networks trained from seeds --seed, --seed + 1, …; the lowest validation loss "
        "is kept (the manifest lists all)",
    )
    _add_train_volumes(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--force", action="store_true", help="allow -o to name the shipped weights file")
    p.add_argument(
        "-o",
        "--output",
        help="weights .npz (its manifest goes beside it as .json; default "
        "~/.config/volumelight/learned_field.npz)",
    )
    p.set_defaults(func=cmd_train)


def _add_train_volumes(p):
    """``volumelight train``'s options for which volumes are drawn."""
    from learn.families import FAMILIES

    p.add_argument(
        "--resolution",
        type=int,
        nargs="+",
        default=[32],
        help="voxels per side of the volumes (several: a block of volumes at each, seeds "
        "following on)",
    )
    p.add_argument(
        "--families",
        nargs="+",
        default=list(FAMILIES),
        metavar="FAMILY",
        help=f"volume families ({', '.join(FAMILIES)})",
    )
    p.add_argument(
        "--extra",
        action="append",
        default=[],
        metavar="FAMILIES:COUNT:RES",
        help="one more block of COUNT volumes at RES voxels, cycling through FAMILIES "
        "(comma-separated), with the seeds after the others' (repeatable; adds a family "
        "without redrawing the volumes before it)",
    )
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="probe again (default: reuse probed volumes "
        "under $VOLUMELIGHT_LEARN_CACHE, else $VOLUMELIGHT_CACHE/learn)",
    )


OUTPUT_HELP = "output folder: new, empty, or a previous volumelight output (it is replaced whole)"
#: The subcommands, in the order ``--help`` lists them.
COMMANDS = (
    _add_render,
    _add_compare,
    _add_view,
    _add_report,
    _add_bench,
    _add_fit,
    _add_train,
    _add_data,
)


def parser() -> argparse.ArgumentParser:
    """The argument parser: one builder per subcommand (:data:`COMMANDS`)."""
    ap = _Parser(prog="volumelight", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("scenes", help="list the built-in scenes")
    p.set_defaults(func=cmd_scenes)
    for add in COMMANDS:
        add(sub)
    return ap


def main(argv=None) -> int:
    """Run the command line; return the exit code (0, 2 for bad input, 130 Ctrl-C, 143 SIGTERM)."""
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    _signalled.clear()
    try:
        return _run(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        _signalled.clear()


def _run(argv) -> int:
    try:
        return _dispatch(argv)
    except KeyboardInterrupt:
        print("volumelight: interrupted; nothing half-written is left behind", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated:
        return _terminated()
    except Exception:
        if _signalled:  # e.g. Mitsuba's import turns it into an ImportError
            return _terminated()
        raise


def _dispatch(argv) -> int:
    import approx
    from reference.cache import CacheError
    from reports.publish.output import OutputError
    from scenes import SceneError, SettingsError

    try:
        args = parser().parse_args(argv)
        args.func(args)
    except (
        CLIError,
        SceneError,
        SettingsError,
        OutputError,
        CacheError,
        approx.UnsupportedGeometry,
        approx.GLUnavailable,
    ) as err:
        if _signalled:
            raise
        return fail(err)
    except OSError as err:  # a path the commands did not wrap: still one line
        if _signalled:
            raise
        where = f"{err.filename} -> {err.filename2}" if err.filename2 else err.filename
        return fail(f"{where or 'I/O error'}: {err.strerror or err}")
    return 0


def _terminated() -> int:
    print("volumelight: terminated (SIGTERM); nothing half-written is left behind", file=sys.stderr)
    return EXIT_TERMINATED


if __name__ == "__main__":
    sys.exit(main())
