"""The command line: one clear line and exit code 2 for bad input, outputs only when complete."""

import pytest

import scenes
from volumelight import cli


def run(capsys, *argv):
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(
    "args, needle",
    [
        (["render", "no-such-scene", "-o", "{tmp}/x.exr"], "no-such-scene: no such scene"),
        (["render", "{bad_toml}", "-o", "{tmp}/x.exr"], "bad.toml: not valid TOML"),
        (["render", "{bad_key}", "-o", "{tmp}/x.exr"], "badkey.toml: light.colour: unknown key"),
        (
            ["render", "sphere-thin", "--slices", "0", "-o", "{tmp}/x.exr"],
            "slices: must be an integer in [1, 16384]",
        ),
        (
            ["render", "sphere-thin", "--set", "blur_taps=0", "-o", "{tmp}/x.exr"],
            "blur_taps: must be",
        ),
        (
            ["render", "sphere-thin", "--set", "nonsense", "-o", "{tmp}/x.exr"],
            "--set: expected NAME=VALUE",
        ),
        (
            [
                "render",
                "sphere-forward-hg",
                "--scene-set",
                "medium.phase.g=1.5",
                "-o",
                "{tmp}/x.exr",
            ],
            "medium.phase.g: must be < 1",
        ),
        (
            [
                "render",
                "sphere-thin",
                "--renderer",
                "reference",
                "--mode",
                "double",
                "-o",
                "{tmp}/x.exr",
            ],
            "mode: must be one of",
        ),
        (
            ["render", "point-light-inside", "--slices", "8", "-o", "{tmp}/x.exr"],
            "point light is inside",
        ),
        (
            ["compare", "point-light-inside", "--slices", "8", "-o", "{tmp}/cmp"],
            "point light is inside",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys, args, needle):
    (tmp_path / "bad.toml").write_text("name = [\n")
    (tmp_path / "badkey.toml").write_text(
        (scenes.library()["sphere-thin"][0]).read_text().replace("[light]", "[light]\ncolour = 1")
    )
    argv = [
        a.format(tmp=tmp_path, bad_toml=tmp_path / "bad.toml", bad_key=tmp_path / "badkey.toml")
        for a in args
    ]
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("volumelight: ") and needle in err
    assert "Traceback" not in err
    assert not (tmp_path / "x.exr").exists() and not (tmp_path / "cmp").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_render_writes_exr_and_png_and_says_where(tmp_path, capsys):
    out = tmp_path / "out" / "s.exr"
    code, stdout, _ = run(
        capsys,
        "render",
        "sphere-thin",
        "--slices",
        "32",
        "--scene-set",
        "camera.resolution=[16, 16]",
        "-o",
        str(out),
    )
    assert code == 0
    image = scenes.read_exr(out)
    assert image.pixels.shape == (16, 16, 3) and image.meta["settings"]["slices"] == 32
    assert out.with_suffix(".png").is_file()
    assert f"wrote {out}" in stdout


def test_reference_render_reports_its_noise(tmp_path, capsys):
    out = tmp_path / "r.exr"
    code, stdout, _ = run(
        capsys,
        "render",
        "cube-side-lit",
        "--renderer",
        "reference",
        "--mode",
        "single",
        "--spp",
        "8",
        "--seeds",
        "2",
        "--no-cache",
        "--scene-set",
        "camera.resolution=[8, 8]",
        "-o",
        str(out),
    )
    assert code == 0
    assert scenes.read_exr(out).stderr.shape == (8, 8, 3)
    assert "standard error" in stdout


def test_scenes_lists_the_library(capsys):
    code, stdout, _ = run(capsys, "scenes")
    assert code == 0
    assert len(stdout.strip().splitlines()) == len(scenes.library())
    assert "bonsai" in stdout
