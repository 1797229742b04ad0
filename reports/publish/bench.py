"""The benchmark's files: bench.json and its Markdown tables (bench.md)."""

from __future__ import annotations

from pathlib import Path

from reports.publish.output import MARKER, dumps, write_marker
from scenes.image import atomic_path


def write(result: dict, out: Path) -> None:
    """bench.json and bench.md into ``out``, marked as ours: the CLI's temporary folder of
    :func:`reports.publish.output.replace_dir` (swapped in whole when the bench ends). Every
    file, the marker too, is written under a temporary name and renamed."""
    out.mkdir(parents=True, exist_ok=True)
    if not (out / MARKER).exists():
        write_marker(out, "bench")
    with atomic_path(out / "bench.json") as tmp:
        tmp.write_text(dumps(result))
    with atomic_path(out / "bench.md") as tmp:
        tmp.write_text(table(result))


def table(result: dict) -> str:
    """Markdown tables of a bench result."""
    lines = [
        f"Measured {result['created']} on {result['machine']}, scene {result['scene']}; "
        f"GL: {result['gl_renderer']}, "
        f"{result['threads']} threads; median of {result['frames_per_median']} frames.",
        "",
        "| volume | image | slices | precision | unlit s | direct s | full s "
        "| full, interleaved (chunk 1) s | observer passes s | light passes s | full / unlit |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in result["approx"]:
        t = c["frame_s"]
        lines.append(
            f"| {c['volume']}³ | {c['image']}² | {c['slices']} | {c['precision']} | "
            f"{t['unlit']:.3f} | {t['direct']:.3f} | {t['full']:.3f} | "
            f"{c['full_interleaved_s']:.3f} | {c['full_observer_pass_s']:.3f} | "
            f"{c['full_light_pass_s']:.3f} | {c['lit_unlit_ratio']:.2f} |"
        )
    lines += [
        "",
        "| reference | image | mode | samples/s | variant | integrator |",
        "|---|---|---|---|---|---|",
    ]
    for r in result["reference"]:
        for mode in ("single", "multiple"):
            m = r[mode]
            brick = m["integrator_options"].get("majorant_brick")
            lines.append(
                f"| {r['volume']}³ | {r['image']}² | {mode} | {m['samples_per_s']:.3g} | "
                f"{m['variant']} | "
                f"{m['integrator']}{f' ({brick}³ majorants)' if brick else ''} |"
            )
    if result.get("equal_error"):
        lines += [
            "",
            "| scene | approx RMSE | approx frame s | reference spp for that error "
            "| reference s | speed-up | path tracing + OIDN: spp, s for that error "
            "| its RMSE in the approx's frame time |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for e in result["equal_error"]:
            lines.append(
                f"| {e['scene']} | {e['approx_rmse']:.4f} | {e['approx_frame_s']:.3f} | "
                f"{e['reference_spp_for_equal_error']:.2f} | "
                f"{e['reference_time_for_equal_error_s']:.3f} | "
                f"{e['speedup']:.1f}× | {_denoised_cells(e.get('denoised'))} |"
            )
    tables = _integrator_table(result) + _auto_table(result) + _learned_table(result)
    return "\n".join(lines) + "\n" + tables


def _auto_table(result: dict) -> str:
    """The auto defaults against the fixed 256 slices and 256² light buffer."""
    rows = result.get("auto_defaults")
    if not rows:
        return ""
    lines = [
        "",
        "| scene | model | fixed: slices, texels, s | auto: slices, texels, s | speed-up "
        "| relMSE fixed → auto (noise floor) |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        for model, m in row["models"].items():
            f, a = m["fixed"], m["auto"]
            error = (
                f"{f['relmse']:.4f} → {a['relmse']:.4f} ({row['noise_floor']:.4f})"
                if "relmse" in a
                else "no cached reference"
            )
            lines.append(
                f"| {row['scene']} | {model} | {f['slices']}, {f['light_resolution']}², "
                f"{f['frame_s']:.3f} | {a['slices']}, {a['light_resolution']}², "
                f"{a['frame_s']:.3f} | {m['speedup']:.1f}× | {error} |"
            )
    return "\n".join(lines) + "\n"


def _learned_table(result: dict) -> str:
    """The learned field's frame against the paper's: camera-only and light-change frames."""
    rows = result.get("learned_cost")
    if not rows:
        return ""
    lines = [
        "",
        "| scene | image | slices | field | paper s | learned, camera-only s (ratio) "
        "| learned, light change s (ratio) | field pass s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['image'][0]}² | {r['slices']} | {r['field_resolution']}³ | "
            f"{r['paper_s']:.3f} | {r['camera_only_s']:.3f} ({r['camera_only_ratio']:.2f}×) | "
            f"{r['light_change_s']:.3f} ({r['light_change_ratio']:.2f}×) | {r['field_s']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def _denoised_cells(d: dict | None) -> str:
    if not d:
        return "– | –"
    if "unavailable" in d:
        return f"{d['unavailable']} | –"
    eq, at = d.get("at_equal_error"), d.get("at_equal_time")
    first = f"{eq['spp']} spp, {eq['frame_s']:.3f} s" if eq else "not within 64 spp"
    second = f"{at['rmse']:.4f} ({at['spp']} spp)" if at else "no frame fits"
    return f"{first} | {second}"


def _integrator_table(result: dict) -> str:
    if not result.get("integrators"):
        return ""
    lines = [
        "",
        "| scene | image | spp | mode | volpath samples/s | variance/sample | vl_volpath samples/s "
        "| vl / volpath | vl_volpath + majorants (default) samples/s | variance/sample "
        "| majorants / volpath "
        "| at equal noise |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["integrators"]:
        for mode in ("single", "multiple"):
            m = r[mode]
            eff = m.get("vl_volpath_majorants_efficiency_over_volpath")
            lines.append(
                f"| {r['scene']} | {r['image']}² | {r['spp']} | {mode} | "
                f"{m['volpath_samples_per_s']:.3g} | "
                f"{m['volpath_variance_per_sample']:.3g} | {m['vl_volpath_samples_per_s']:.3g} | "
                f"{m['vl_over_volpath']:.2f} | {m['vl_volpath_majorants_samples_per_s']:.3g} | "
                f"{m['vl_volpath_majorants_variance_per_sample']:.3g} | "
                f"{m['majorants_over_volpath']:.2f} | "
                + (f"{eff:.2f}× |" if eff is not None else "– |")
            )
    return "\n".join(lines) + "\n"
