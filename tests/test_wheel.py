"""The built wheel is the whole program: installed into a fresh environment (away from this
checkout), it renders a scene and a comparison, and every file the code opens is inside it."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("scenes", "approx", "reference", "peers", "learn", "reports", "volumelight")

# Runs inside the fresh environment: records every file opened under the installed packages
# while rendering and comparing a small scene through the CLI.
PROBE = r"""
import json, os, sys
opened = set()
def hook(event, args):
    if event == "open" and isinstance(args[0], (str, bytes, os.PathLike)):
        opened.add(os.path.realpath(os.fsdecode(args[0])))
sys.addaudithook(hook)
import scenes
from volumelight import cli
home = os.path.dirname(os.path.dirname(os.path.realpath(scenes.__file__)))
small = ["--scene-set", "camera.resolution=[16, 16]", "--slices", "16"]
codes = [cli.main(["render", "sphere-thin", *small, "-o", "out/s.exr"]),
         cli.main(["compare", "sphere-thin", *small, "--spp", "8", "--seeds", "2",
                   "-o", "out/cmp"])]
print(json.dumps({"codes": codes, "home": home, "scenes": scenes.__file__,
                  "opened": sorted(p for p in opened if p.startswith(home + os.sep))}))
"""


def test_the_wheel_installs_and_renders_away_from_the_checkout(tmp_path):
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path / "dist"),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp_path / "dist").glob("volumelight-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    # every data file of every package is inside the wheel
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*"):
            if (
                path.is_file()
                and path.suffix not in (".py", ".pyc")
                and "__pycache__" not in path.parts
            ):
                assert path.relative_to(ROOT).as_posix() in names, f"{path} is not in the wheel"

    # a fresh environment: the wheel itself, and this environment's dependencies on a path
    # (a .pth in a non-site folder is not executed, so this checkout's editable finder is not)
    env_dir = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True)
    python = env_dir / "bin" / "python"
    site = Path(
        subprocess.check_output(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            text=True,
        ).strip()
    )
    deps = [p for p in sys.path if p.endswith("site-packages")]
    (site / "dependencies.pth").write_text("\n".join(deps) + "\n")
    install = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "--no-deps",
            "--no-index",
            "-q",
            str(wheel),
        ],
        capture_output=True,
        text=True,
    )
    assert install.returncode == 0, install.stderr

    work = tmp_path / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    run = subprocess.run(
        [str(python), "-c", PROBE], cwd=work, capture_output=True, text=True, env=env, timeout=300
    )
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["codes"] == [0, 0]
    assert result["scenes"].startswith(str(site)), "imported the checkout, not the wheel"
    assert (work / "out" / "s.exr").is_file() and (work / "out" / "cmp" / "index.html").is_file()
    opened = [Path(p).relative_to(result["home"]).as_posix() for p in result["opened"]]
    assert any(p.startswith("approx/shaders/") for p in opened)  # the shaders were read
    assert "scenes/library/sphere-thin.toml" in opened
    assert any(p.startswith("reports/publish/templates/") for p in opened)
    missing = [p for p in opened if not p.endswith((".py", ".pyc")) and p not in names]
    assert not missing, missing
