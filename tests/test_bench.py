"""The benchmark is not a test; this only checks that `bench --quick` runs and writes valid JSON."""

import json

from reports import cli


def test_bench_quick_runs_and_writes_valid_json(tmp_path, capsys):
    assert cli.main(["bench", "--quick", "--json", "-o", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((tmp_path / "bench.json").read_text())
    assert printed == written
    (config,) = written["approx"]
    assert set(config["frame_s"]) == {"unlit", "direct", "full"}
    assert config["lit_unlit_ratio"] == config["frame_s"]["full"] / config["frame_s"]["unlit"]
    assert all(t > 0 for t in config["frame_s"].values())
    assert written["gl_renderer"] and written["threads"] >= 1
    assert written["reference"][0]["multiple"]["samples_per_s"] > 0
    assert written["integrators"][0]["multiple"]["vl_volpath_samples_per_s"] > 0
    assert (tmp_path / "bench.md").read_text().count("|") > 20
