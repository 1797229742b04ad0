"""Figures (matplotlib, Agg): side-by-side comparisons with a signed error map, sweep plots.

Every figure is written atomically and states its scale: previews share one exposure; the
error map is approx − reference in linear radiance on a symmetric scale printed on its
colour bar.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports.measures import front
from reports.measures.budget import PARTS
from reports.measures.metrics import error_limit
from scenes.image import atomic_path, preview


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def side_by_side(
    approx: np.ndarray,
    reference: np.ndarray,
    path: Path,
    *,
    exposure: float,
    title: str,
    labels=("approx", "reference"),
    limit: float | None = None,
) -> float:
    """approx | reference | signed difference (luminance-free, per-pixel mean over RGB)."""
    plt = _pyplot()
    diff = (np.asarray(approx, float) - np.asarray(reference, float)).mean(axis=2)
    limit = limit or error_limit(diff)
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.6), constrained_layout=True)
    for ax, img, label in zip(axes[:2], (approx, reference), labels):
        ax.imshow(preview(img, exposure))
        ax.set_title(label)
    im = axes[2].imshow(diff, cmap="RdBu_r", vmin=-limit, vmax=limit)
    axes[2].set_title("approx − reference")
    bar = fig.colorbar(im, ax=axes[2], shrink=0.85)
    bar.set_label(f"radiance difference (scale ±{limit:g})")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return limit


def sweep_plot(sweep: dict, path: Path, metric: str = "relmse") -> None:
    """One panel per decomposition row: metric vs parameter, with the reference's noise floor."""
    plt = _pyplot()
    rows = sweep["rows"]
    fig, axes = plt.subplots(
        1, len(rows), figsize=(4.2 * len(rows), 3.4), constrained_layout=True, squeeze=False
    )
    x = np.asarray(sweep["values"], dtype=float)
    for ax, row in zip(axes[0], rows):
        y = np.array([p["rows"][row][metric]["value"] for p in sweep["points"]])
        floor = np.array(
            [p["rows"][row][metric].get("noise_floor", np.nan) for p in sweep["points"]]
        )
        ax.plot(x, y, "o-", label=f"{metric} ({row})")
        if np.isfinite(floor).any():
            ax.fill_between(x, 0, floor, color="0.8", label="reference noise floor")
        if sweep.get("log_x"):
            ax.set_xscale("log")
        if (y > 0).all():
            ax.set_yscale("log")
        ax.set_xlabel(sweep["label"])
        ax.set_ylabel(metric)
        ax.set_title(f"{sweep['scene']}: {row}", fontsize=9)
        ax.legend(fontsize=7)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


BUDGET_COLOURS = {
    "slicing": "#7f7f7f",
    "phase": "#1f77b4",
    "unscattered": "#d62728",
    "diffusion": "#2ca02c",
}


def budget_bars(budgets: dict, path: Path, title: str = "") -> None:
    """One horizontal bar per scene (``budgets``: name → reports.measures.budget result): the signed
    energy error of each approximation stacked from zero (positives right, negatives left),
    the total as a black tick, the reconstruction line as a hollow tick."""
    plt = _pyplot()
    names = list(budgets)
    fig, ax = plt.subplots(figsize=(7.5, 0.55 * len(names) + 1.3), constrained_layout=True)
    for row, name in enumerate(names):
        b = budgets[name]
        left = {1: 0.0, -1: 0.0}
        for part in PARTS:
            e = b[part]["energy"]
            sign = 1 if e >= 0 else -1
            ax.barh(
                row,
                e,
                left=left[sign],
                color=BUDGET_COLOURS[part],
                height=0.6,
                label=part if row == 0 else None,
            )
            left[sign] += e
        ax.plot(
            [b["total"]["energy"]] * 2,
            [row - 0.38, row + 0.38],
            color="k",
            lw=2,
            label="total" if row == 0 else None,
        )
        ax.plot(
            b["reconstruction"]["energy"],
            row,
            marker="o",
            mfc="none",
            mec="k",
            ls="none",
            label="reconstruction (1 sample/pixel)" if row == 0 else None,
        )
    ax.axvline(0.0, color="0.6", lw=0.8)
    ax.set_yticks(range(len(names)), names)
    ax.invert_yaxis()
    ax.set_xlabel("signed energy error (Δ mean radiance / mean reference)")
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(
        fontsize=7,
        ncol=3,
        loc="lower center",
        bbox_to_anchor=(0.5, 1.0 if not title else 1.08),
        frameon=False,
    )
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def budget_sweep_plot(sweep: dict, path: Path) -> None:
    """Each budget line's signed energy error (left) and relMSE (right) along a sweep."""
    plt = _pyplot()
    x = np.asarray(sweep["values"], dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.4), constrained_layout=True)
    for quantity, ax in zip(("energy", "relmse"), axes):
        for part in (*PARTS, "total"):
            y = [p["budget"][part][quantity] for p in sweep["points"]]
            ax.plot(
                x,
                y,
                "o-",
                color=BUDGET_COLOURS.get(part, "k"),
                label=part,
                lw=2.2 if part == "total" else 1.4,
            )
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel(sweep["label"])
        ax.set_ylabel("signed energy error" if quantity == "energy" else "relMSE")
        ax.set_title(f"{sweep['scene']}: error budget, {quantity}", fontsize=9)
    axes[0].legend(fontsize=7)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def pareto(models: dict, path: Path, peers=()) -> None:
    """Error against cost, one panel per scene: each method's relMSE against its frame time,
    as a curve over its settings (slice counts, spp) where it has one; ``peers`` (labels) in
    squares; the scene's front (:mod:`reports.measures.front`) joined by a black step line and
    its points ringed. Entries not measured (``unavailable``) are left out.
    ``models``: scene → label → scores."""
    plt = _pyplot()
    names = list(models)
    cols = min(2, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(6.2 * cols, 4.2 * rows), squeeze=False, constrained_layout=True
    )
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = list(next(iter(models.values())))
    for ax, scene in zip(axes.flat, names):
        pts = front.curves(models[scene])
        on = front.front(pts)
        for i, label in enumerate(labels):
            if label not in pts:
                continue
            t, e = np.array(pts[label]).T
            c = colours[i % len(colours)]
            marker = "s" if label in peers else "o"
            ax.plot(t, e, marker=marker, ms=4, lw=1, color=c, label=label)
            for j in on[label]:
                ax.scatter([t[j]], [e[j]], s=90, facecolor="none", edgecolor="k", zorder=3)
        best = sorted((p for label in pts for j, p in enumerate(pts[label]) if j in on[label]))
        if best:
            ax.step(*np.array(best).T, where="post", color="k", lw=0.8, zorder=2)
        ax.set_xscale("log")
        if all(e > 0 for label in pts for _, e in pts[label]):
            ax.set_yscale("log")
        ax.set_title(f"{scene}: ringed = on the front", fontsize=9)
        ax.set_xlabel("frame time (s, this machine)", fontsize=8)
        ax.set_ylabel("relMSE against all orders", fontsize=8)
    for ax in list(axes.flat)[len(names) :]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=6, loc="best")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def volumetric_slice(grid: dict, path: Path, title: str = "") -> None:
    """The volumetric check's error slice: the probe's in-scattered radiance p on one captured
    slice's grid of points (its own colour bar), then each model's signed relative error
    r = (m − p)/√(p² + ε p̄²) there on one shared symmetric colour bar (±the largest 98th
    percentile of |r|, at most 4). Blank: no point (σt = 0 or outside the box).
    ``grid``: :attr:`reports.studies.volumetric.Check.grid`."""
    plt = _pyplot()
    errors = grid["errors"]
    n = 1 + len(errors)
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(2.6 * cols + 0.8, 2.6 * rows + 0.4),
        squeeze=False,
        constrained_layout=True,
    )
    flat = list(axes.flat)
    im = flat[0].imshow(grid["probe"], cmap="viridis", interpolation="nearest")
    flat[0].set_title("probe: p", fontsize=8)
    fig.colorbar(im, ax=flat[0], shrink=0.8)
    finite = [np.abs(e[np.isfinite(e)]) for e in errors.values()]
    limit = max((float(np.percentile(f, 98)) for f in finite if f.size), default=1.0)
    limit = min(max(limit, 1e-3), 4.0)
    shown = None
    for ax, (label, e) in zip(flat[1:], errors.items()):
        shown = ax.imshow(e, cmap="RdBu_r", vmin=-limit, vmax=limit, interpolation="nearest")
        ax.set_title(label, fontsize=8)
    for ax in flat:
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in flat[n:]:
        ax.set_visible(False)
    if shown is not None:
        fig.colorbar(shown, ax=flat[1:n], shrink=0.8, label="relative error r")
    fig.suptitle(title, fontsize=9)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
