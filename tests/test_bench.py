"""The benchmark is not a test of speed; this checks that `bench --quick` measures what it says
and that its table shows the JSON's numbers."""

import json

import numpy as np

import approx
from reports.studies import bench
from volumelight import cli


def test_bench_quick_runs_and_its_table_shows_its_json(tmp_path, capsys):
    assert cli.main(["bench", "--quick", "--json", "-o", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((tmp_path / "bench.json").read_text())
    assert printed == written
    (config,) = written["approx"]
    assert set(config["frame_s"]) == {"unlit", "direct", "full"}
    assert all(t > 0 for t in config["frame_s"].values())
    assert written["gl_renderer"] and written["threads"] >= 1
    assert written["reference"][0]["multiple"]["samples_per_s"] > 0
    # The markdown row of this configuration carries the JSON's numbers, column by column.
    lines = (tmp_path / "bench.md").read_text().splitlines()
    header = next(l for l in lines if l.startswith("| volume |"))
    row = next(l for l in lines if l.startswith(f"| {config['volume']}³ |"))
    cells = dict(
        zip(
            [c.strip() for c in header.strip("|").split("|")],
            [c.strip() for c in row.strip("|").split("|")],
        )
    )
    assert float(cells["full s"]) == round(config["frame_s"]["full"], 3)
    assert float(cells["unlit s"]) == round(config["frame_s"]["unlit"], 3)
    assert float(cells["full / unlit"]) == round(config["lit_unlit_ratio"], 2)
    # the learned field's cost: camera-only frames reuse the field, light changes recompute it
    (cost,) = written["learned_cost"]
    assert cost["camera_only_field_s"] == 0.0 and cost["field_s"] > 0.0
    assert cost["field_resolution"] == 64 and cost["light_change_s"] > cost["field_s"]
    assert np.isclose(cost["light_change_ratio"], cost["light_change_s"] / cost["paper_s"])
    row = next(l for l in lines if l.startswith(f"| {cost['scene']} | {cost['image'][0]}² |"))
    assert f"{cost['light_change_s']:.3f} ({cost['light_change_ratio']:.2f}×)" in row
    rates = written["integrators"][0]["multiple"]
    assert rates["vl_volpath_samples_per_s"] > 0
    assert written["reference"][0]["multiple"]["integrator"] == "vl_volpath"  # the default
    # equal noise: (variance × seconds per sample) of volpath over the majorants'
    assert (
        rates["volpath_variance_per_sample"] > 0
        and rates["vl_volpath_majorants_variance_per_sample"] > 0
    )
    assert np.isclose(
        rates["vl_volpath_majorants_efficiency_over_volpath"],
        rates["volpath_variance_per_sample"]
        / rates["volpath_samples_per_s"]
        / (
            rates["vl_volpath_majorants_variance_per_sample"]
            / rates["vl_volpath_majorants_samples_per_s"]
        ),
    )


def test_bench_frames_are_the_renders_it_names():
    """What the bench times is a real frame of its scene: the image of a timed frame is the
    image approx.render gives for the same settings."""
    scene = bench.bench_scene(32, 24)
    settings = {"slices": 16, "precision": "f32", "surface": False, "mode": "full"}
    with approx.Renderer(scene) as r:
        timed = r.frame(scene, **settings)
    assert timed["frame_s"] > 0 and timed["passes_s"] <= timed["frame_s"]
    assert np.array_equal(timed["pixels"], approx.render(scene, **settings).pixels)
    assert timed["pixels"].max() > 0


def test_the_gpu_script_says_no_gpu_in_one_line_and_writes_json(tmp_path):
    """On a machine without an NVIDIA GPU (here: nvidia-smi not on PATH) the one-shot GPU
    script measures nothing, says so in one line and writes the reason as JSON."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    run = subprocess.run(
        ["bash", str(root / "tools/gpu-check.sh"), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines() == [
        "gpu-check: no GPU (nvidia-smi finds no NVIDIA device); nothing measured"
    ]
    assert json.loads((tmp_path / "out" / "gpu-check.json").read_text())["gpu"] is None
