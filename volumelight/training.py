"""``volumelight train``: its options checked before any work, the output path (never the
shipped weights without ``--force``), and the run (``learn.run``)."""

from __future__ import annotations

from pathlib import Path

from .commands import CLIError, _writing

#: ``volumelight train``'s default output: the user's folder, never the shipped file.
USER_WEIGHTS = Path("~/.config/volumelight/learned_field.npz")


def train_output(text, force: bool) -> Path:
    """``train -o``: an ``.npz`` path we may write; the shipped weights only with ``--force``."""
    from reports.publish.output import check_writable
    from scenes.network import WEIGHTS

    path = Path(text).expanduser() if text else USER_WEIGHTS.expanduser()
    if path.suffix != ".npz":
        raise CLIError(f"-o: {text}: the weights file must end in .npz")
    if path.is_dir():
        raise CLIError(f"-o: {path}: is a folder; name an .npz file")
    if path.resolve() == WEIGHTS.resolve() and not force:
        raise CLIError(f"-o: {path} is the shipped weights file; add --force to replace it")
    check_writable(path, CLIError)
    return path


def _train_options(args):
    from learn.train import Options

    if len(args.volumes) not in (1, len(args.resolution)):
        raise CLIError(
            f"--volumes: give one count or one per --resolution ({len(args.resolution)}), "
            f"got {len(args.volumes)}"
        )
    checks = (
        ("--volumes", sum(args.volumes), 2, 100_000),
        *(("--volumes", v, 1, 100_000) for v in args.volumes),
        *(("--resolution", r, 4, 256) for r in args.resolution),
        ("--points", args.points, 1, 10_000_000),
        ("--spp", args.spp, 2, 1 << 20),
        ("--steps", args.steps, 1, 10_000_000),
        ("--width", args.width, 1, 64),
        ("--blocks", args.blocks, 0, 8),
        ("--batch", args.batch, 1, 1 << 22),
        ("--seed", args.seed, 0, 2**31 - 1),
        ("--tries", args.tries, 1, 100),
    )
    for flag, value, lo, hi in checks:
        if not lo <= value <= hi:
            raise CLIError(f"{flag}: must be an integer in {lo}..{hi}, got {value}")
    if not (args.lr > 0 and args.lr < 1):
        raise CLIError(f"--lr: must be in (0, 1), got {args.lr}")
    _check_families("--families", args.families)
    return Options(
        width=args.width,
        blocks=args.blocks,
        steps=args.steps,
        batch=args.batch,
        lr=args.lr,
        seed=args.seed,
        tries=args.tries,
    )


def _check_families(flag: str, names) -> None:
    from learn import families

    unknown = [f for f in names if f not in families.FAMILIES]
    if unknown or not names:
        raise CLIError(
            f"{flag}: unknown {', '.join(unknown) or '(none given)'} "
            f"(known: {', '.join(families.FAMILIES)})"
        )


def extra_blocks(specs) -> list[tuple[tuple[str, ...], int, int]]:
    """``--extra FAMILIES:COUNT:RES`` values as ``learn.run.plan_draws``'s ``extra`` blocks;
    a malformed one is a :class:`CLIError` naming it."""
    blocks = []
    for spec in specs:
        parts = spec.split(":")
        try:
            if len(parts) != 3:
                raise ValueError
            names = [n for n in parts[0].split(",") if n]
            count, resolution = int(parts[1]), int(parts[2])
        except ValueError:
            raise CLIError(f"--extra: {spec}: expected FAMILIES:COUNT:RES") from None
        _check_families("--extra", names)
        if not 1 <= count <= 100_000 or not 4 <= resolution <= 256:
            raise CLIError(f"--extra: {spec}: COUNT in 1..100000, RES in 4..256")
        blocks.append((tuple(dict.fromkeys(names)), count, resolution))
    return blocks


def _train_command(args, output) -> str:
    """The run's options as one canonical command line (the manifest records it)."""
    flags = ("points", "spp", "steps", "width", "blocks", "batch", "lr", "seed", "tries")
    parts = ["--volumes " + " ".join(map(str, args.volumes))]
    parts += [f"--{name} {getattr(args, name)}" for name in flags]
    parts += ["--resolution " + " ".join(map(str, args.resolution))]
    parts += ["--families " + " ".join(args.families)]
    parts += [f"--extra {spec}" for spec in args.extra]
    return "volumelight train " + " ".join(parts) + f" -o {output}"


def cmd_train(args):
    from learn import dataset
    from learn import run as learn_run
    from learn.train import TorchMissing, require_torch

    options = _train_options(args)
    extra = extra_blocks(args.extra)
    output = train_output(args.output, args.force)
    try:
        require_torch()
    except TorchMissing as err:
        raise CLIError(str(err)) from None
    with _writing(output):
        doc = learn_run.run(
            output,
            volumes=tuple(args.volumes),
            points=args.points,
            spp=args.spp,
            options=options,
            family_names=tuple(dict.fromkeys(args.families)),
            resolution=tuple(args.resolution),
            cache=None if args.no_cache else dataset.cache_dir(),
            progress=not args.quiet,
            command=_train_command(args, output),
            extra=extra,
        )
    curves = doc["curves"]
    print(
        f"{output}: H={options.width} K={options.blocks}, {doc['data']['volumes']} volumes, "
        f"{doc['data']['samples']} samples; loss {curves['initial_train']:.4f} -> "
        f"{curves['train'][-1]:.4f} (val {curves['initial_val']:.4f} -> {curves['val'][-1]:.4f}); "
        f"{doc['wall_s']['total']:.0f} s"
    )
