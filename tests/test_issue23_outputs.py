"""Issue 23 (classes 8–11, 13): fit holds fixed parameters and writes user presets only;
bench -o swapped in whole; no silent substitutions; stale temporaries of killed processes swept
at the next start; compare gives the error budget."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import scenes
from volumelight import cli

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = Path(scenes.library()["sphere-thin"][0])


def _tiny(tmp_path, name="tiny") -> Path:
    text = LIBRARY.read_text().replace("resolution = [128, 128]", "resolution = [16, 16]")
    text = text.replace('name = "sphere-thin"', f'name = "{name}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(text + "\n[approx]\nslices = 8\n\n[reference]\nspp = 4\nseeds = 2\n")
    return path


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line_exit_2(code, err, *needles):
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("volumelight: "), err
    for needle in needles:
        assert needle in err, err


# --------------------------------------------------------------------------------------------
# 13. compare gives the error budget (fails on the starting code: "budget": null)


def test_compare_gives_the_budget_by_default_and_no_budget_skips_it(tmp_path, capsys):
    scene = _tiny(tmp_path)
    code, out, err = run(capsys, "compare", scene, "--json", "-o", tmp_path / "c")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["budget"] is not None
    assert {"slicing", "phase", "unscattered", "diffusion", "total"} <= set(summary["budget"])
    saved = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert saved["budget"] == summary["budget"]
    code, out, err = run(capsys, "compare", scene, "-o", tmp_path / "c")
    assert code == 0, err
    assert "budget total" in out and "budget diffusion" in out
    code, out, err = run(capsys, "compare", scene, "--no-budget", "--json", "-o", tmp_path / "c")
    assert code == 0, err
    assert json.loads(out)["budget"] is None
