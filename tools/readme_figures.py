"""Regenerate the README's pictures: `python tools/readme_figures.py [REPORT_DIR]`.

docs/bonsai-direct-full.png — the bonsai in `direct` and `full` mode, side by side;
docs/report-index.png, docs/report-scene.png — screenshots of a built report (headless Chromium).
"""

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import approx
import scenes
from scenes.image import Image

DOCS = Path(__file__).resolve().parents[1] / "docs"


def bonsai():
    scene = scenes.load("bonsai").with_({"camera.resolution": [320, 320]})
    with approx.Renderer(scene) as r:
        direct = r.render(mode="direct").pixels
        full = r.render(mode="full").pixels
    gap = np.zeros((320, 8, 3), np.float32)
    Image(np.concatenate([direct, gap, full], axis=1)).save_png(
        DOCS / "bonsai-direct-full.png", exposure=0.5
    )


def screenshot(page: Path, out: Path, height: int):
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [
                "chromium",
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={profile}",
                f"--window-size=1280,{height}",
                f"--screenshot={out}",
                page.resolve().as_uri(),
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )


if __name__ == "__main__":
    DOCS.mkdir(exist_ok=True)
    bonsai()
    report = Path(sys.argv[1] if len(sys.argv) > 1 else "build/report")
    if (report / "index.html").is_file():
        screenshot(report / "index.html", DOCS / "report-index.png", 1500)
        screenshot(
            report / "scenes" / "smoke-procedural" / "index.html", DOCS / "report-scene.png", 1300
        )
