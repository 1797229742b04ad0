"""Issue 23, class 6: every JSON volumelight writes is strict JSON — a non-finite number is
null with a reason, never ``NaN`` or ``Infinity`` (which ``json.dumps`` writes by default)."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from reports.publish import bench as bench_files
from reports.publish import pages
from volumelight import cli

ROOT = Path(__file__).resolve().parents[1]


def strict(text: str):
    """``json.loads`` that refuses NaN, Infinity and -Infinity, as a strict parser does."""

    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def test_dumps_writes_null_with_a_reason_and_lists_where():
    from reports.publish.output import dumps

    data = {
        "relmse": {"value": float("inf")},
        "flip": {"value": None, "reason": "black reference"},
        "psnr": np.float32("inf"),
        "series": np.array([1.0, np.nan, -np.inf]),
        "n": np.int64(3),
        "fine": 0.5,
    }
    out = strict(dumps(data))
    assert out["relmse"] == {"value": None, "reason": "not finite (Infinity)"}
    assert out["flip"] == {"value": None, "reason": "black reference"}
    assert out["psnr"] is None and out["series"] == [1.0, None, None]
    assert out["n"] == 3 and out["fine"] == 0.5
    assert out["non_finite"] == [
        {"key": "relmse.value", "was": "Infinity"},
        {"key": "psnr", "was": "Infinity"},
        {"key": "series[1]", "was": "NaN"},
        {"key": "series[2]", "was": "-Infinity"},
    ]
    assert "non_finite" not in strict(dumps({"a": 1.0}))


def test_compare_json_and_metrics_json_are_strict_for_a_black_scene(tmp_path, capsys):
    """light.irradiance = 0: both images black, PSNR infinite — written as null."""
    code = cli.main(
        [
            *("compare", "sphere-thin", "--scene-set", "light.irradiance=0"),
            *("--scene-set", "camera.resolution=[8, 8]", "--slices", "8"),
            *("--spp", "2", "--seeds", "1", "--json", "-o", str(tmp_path / "c")),
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0
    for text in (printed, (tmp_path / "c" / "metrics.json").read_text()):
        summary = strict(text)
        assert summary["non_finite"]
        for where in summary["non_finite"]:
            assert where["was"] in ("NaN", "Infinity", "-Infinity")


def test_sweep_and_bench_json_are_strict(tmp_path, monkeypatch):
    monkeypatch.setattr(pages.figures, "sweep_plot", lambda result, path: None)
    result = {"name": "s", "plot": "s.png", "json": "sweep_s.json", "points": [{"x": np.nan}]}
    pages.write_sweep(result, tmp_path)
    assert strict((tmp_path / "sweep_s.json").read_text())["points"] == [{"x": None}]
    monkeypatch.setattr(bench_files, "table", lambda result: "")
    bench_files.write({"approx": [{"lit_unlit_ratio": float("inf")}]}, tmp_path / "b")
    assert strict((tmp_path / "b" / "bench.json").read_text())["approx"][0] == {
        "lit_unlit_ratio": None
    }


@pytest.mark.parametrize("folder", ["reports", "volumelight"])
def test_every_json_file_and_print_goes_through_the_one_writer(folder):
    """No ``write_text(json.dumps(…))`` or ``print(json.dumps(…))`` outside ``dumps``."""
    pattern = re.compile(r"(write_text|print)\(\s*json\.dumps\(")
    found = [
        f"{path.relative_to(ROOT)}:{i}"
        for path in sorted((ROOT / folder).rglob("*.py"))
        for i, line in enumerate(path.read_text().splitlines(), 1)
        if pattern.search(line)
    ]
    assert found == []
