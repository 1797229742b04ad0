"""`volumelight view`: the live viewer under Xvfb, driven by real X input events (xdotool).

The viewer runs as a subprocess on a private X server; the test shows the (pre-cached)
reference of the opening view (R), drags to orbit, shift-drags the light, presses keys, saves
(S), grabs the window with ImageMagick's ``import``, asks for the reference of the new view
(R: rendered in the background, with progress), and quits (q). Then: the saved EXR equals
``approx.render`` of the view its
meta describes (float32 rounding), the screen equals the PNG preview within 8-bit rounding,
and the camera and light really moved.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import approx
import scenes
from scenes import read_exr

ROOT = Path(__file__).resolve().parents[1]
SCENE = "sphere-thin"  # 128 × 128
SLICES = 64


def _free_display() -> int:
    for n in range(91, 200):
        if not Path(f"/tmp/.X{n}-lock").exists() and not Path(f"/tmp/.X11-unix/X{n}").exists():
            return n
    raise RuntimeError("no free X display number")


@pytest.fixture(scope="module")
def display():
    for tool in ("Xvfb", "xdotool", "import"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not installed (tools/bootstrap.sh --viewer installs it)")
    n = _free_display()
    proc = subprocess.Popen(
        ["Xvfb", f":{n}", "-screen", "0", "800x600x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.time() + 10
    while not Path(f"/tmp/.X11-unix/X{n}").exists():
        if proc.poll() is not None or time.time() > deadline:
            proc.kill()
            pytest.skip(f"Xvfb :{n} did not start: {proc.stderr.read().decode()[-300:]}")
        time.sleep(0.05)
    yield f":{n}"
    proc.terminate()
    proc.wait(5)


class Session:
    """A running viewer: its log, its window, and xdotool on its display."""

    def __init__(self, display, tmp: Path, *args):
        self.env = {**os.environ, "DISPLAY": display, "VOLUMELIGHT_CACHE": str(tmp / "cache")}
        self.log_path = tmp / "viewer.log"
        self.out = tmp / "out"
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "volumelight.cli",
                "view",
                SCENE,
                "--scale",
                "1",
                "--log",
                "--slices",
                str(SLICES),
                "--spp",
                "4",
                "--seeds",
                "2",
                "-o",
                str(self.out),
                *args,
            ],
            cwd=ROOT,
            env=self.env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        self.wait_for("frame full", 1, timeout=60)
        self.window = self.xdo("search", "--name", "volumelight view").split()[0]

    def lines(self):
        return self.log_path.read_text().splitlines()

    def wait_for(self, prefix, count=1, timeout=30.0):
        deadline = time.time() + timeout
        while True:
            found = [line for line in self.lines() if line.startswith(prefix)]
            if len(found) >= count:
                return found
            if self.proc.poll() is not None:
                raise AssertionError(
                    f"viewer exited ({self.proc.returncode}):\n" + self.log_path.read_text()
                )
            if time.time() > deadline:
                raise AssertionError(
                    f"no {count}× {prefix!r} within {timeout} s:\n" + self.log_path.read_text()
                )
            time.sleep(0.05)

    def settle(self, quiet=0.6, timeout=30.0):
        """Wait until the newest frame is a full one and nothing was rendered for ``quiet`` s."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            before = [line for line in self.lines() if line.startswith("frame ")]
            time.sleep(quiet)
            after = [line for line in self.lines() if line.startswith("frame ")]
            if after == before and after[-1].startswith("frame full"):
                return
        raise AssertionError("the viewer did not settle:\n" + self.log_path.read_text())

    def xdo(self, *args) -> str:
        return subprocess.run(
            ["xdotool", *args], env=self.env, check=True, capture_output=True, text=True
        ).stdout

    def drag(self, x0, y0, dx, dy, steps=12, modifier=None):
        if modifier:
            self.xdo("keydown", modifier)
        self.xdo("mousemove", str(x0), str(y0), "mousedown", "1")
        for i in range(1, steps + 1):
            self.xdo("mousemove", str(x0 + dx * i // steps), str(y0 + dy * i // steps))
            time.sleep(0.03)
        self.xdo("mouseup", "1")
        if modifier:
            self.xdo("keyup", modifier)

    def key(self, *names):
        for name in names:
            self.xdo("key", name)
            time.sleep(0.05)

    def screenshot(self, path: Path) -> np.ndarray:
        subprocess.run(["import", "-window", self.window, str(path)], env=self.env, check=True)
        from PIL import Image

        return np.asarray(Image.open(path).convert("RGB")).astype(int)

    def close(self):
        if self.proc.poll() is None:
            try:
                self.key("q")
                self.proc.wait(15)
            except Exception:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def test_viewer_drag_keys_save_reference(display, tmp_path, monkeypatch):
    import reference

    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path / "cache"))
    reference.render(SCENE, "multiple", spp=4, seeds=2, progress=False)  # the opening view, cached
    s = Session(display, tmp_path)
    try:
        s.key("R")  # cached: shown without rendering
        s.wait_for("reference cached", timeout=60)
        s.key("R")  # back to the approximation
        s.drag(64, 64, 50, 12)  # orbit
        s.drag(64, 64, -30, 25, modifier="shift")  # the light
        s.key("2", "D", "G", "b")  # direct mode, density ×1.25, g + 0.1, blur − 0.05
        s.settle()  # refined: a full frame, then quiet
        s.key("S")
        saved = Path(s.wait_for("saved ")[0].split(" ", 1)[1])
        time.sleep(0.3)
        screen = s.screenshot(tmp_path / "screen.png")
        s.key("R")  # the reference of this view, rendered now
        s.wait_for("reference rendered", timeout=90)
        assert s.wait_for("reference progress") == [
            "reference progress 0/2",
            "reference progress 1/2",
            "reference progress 2/2",
        ]
        time.sleep(0.3)
        shown = s.screenshot(tmp_path / "reference-screen.png")
    finally:
        s.close()
    assert s.proc.returncode == 0, s.log_path.read_text()
    log = s.lines()

    # interactive frames were reduced, and refined when the input stopped
    previews = [line for line in log if line.startswith("frame preview")]
    assert previews, log
    first = dict(kv.split("=") for kv in previews[0].split()[3:])
    assert int(first["slices"]) < SLICES and previews[0].split()[2] == "64x64"

    # the saved EXR is approx.render of the view its meta describes
    image = read_exr(saved)
    view = image.meta["view"]
    from volumelight.viewer import reproduce

    scene, settings = reproduce(view)
    assert settings["mode"] == "direct" and settings["slices"] == SLICES
    assert settings["blur_radius"] == pytest.approx(0.20)
    base = scenes.load(SCENE)
    assert scene.medium.density_scale == pytest.approx(base.medium.density_scale * 1.25)
    assert scene.medium.phase.type == "hg"
    moved = np.linalg.norm(np.subtract(view["camera"]["origin"], base.camera.origin))
    assert moved > 0.1, view["camera"]
    a, b = (
        np.asarray(d, float) / np.linalg.norm(d)
        for d in (base.light.direction, view["light"]["direction"])
    )
    assert math.degrees(math.acos(np.clip(a @ b, -1.0, 1.0))) > 2.0, view["light"]
    again = approx.render(scene, **settings)
    peak = float(again.pixels.max())
    assert peak > 0
    np.testing.assert_allclose(image.pixels, again.pixels, rtol=1e-5, atol=1e-6 * peak)

    # what the window showed is the PNG preview of that image, to 8-bit rounding
    from PIL import Image

    png = np.asarray(Image.open(saved.with_suffix(".png")).convert("RGB")).astype(int)
    h, w = png.shape[:2]
    assert np.abs(screen[:h, :w] - png).max() <= 2
    own = np.asarray(Image.open(str(saved.with_suffix("")) + "-screen.png").convert("RGB")).astype(
        int
    )
    assert np.abs(own - png).max() <= 2

    # R showed something else (the path-traced reference), and cached it for this very view
    assert np.abs(shown[:h, :w] - png).mean() > 1.0
    cached = reference.render(scene, "multiple", spp=4, seeds=2, cache_only=True)
    assert cached is not None and cached.pixels.shape == image.pixels.shape
    assert len(list((tmp_path / "cache" / "reference").glob("*.exr"))) == 2


def test_view_without_display_is_one_line():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run(
        [sys.executable, "-m", "volumelight.cli", "view", SCENE],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert r.stderr.strip().startswith("volumelight: view needs a display")
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_view_math_and_refinement():
    from volumelight.viewer import Refiner, View, from_spherical, to_spherical

    up = np.array([0.0, 1.0, 0.0])
    v = np.array([0.3, -0.4, 2.0])
    assert np.allclose(from_spherical(*to_spherical(v, up), up), v)
    view = View(SCENE)
    assert view.overrides() == {}
    d0 = view.distance
    view.orbit(0.5, 0.2)
    view.zoom(0.5)
    origin = np.array(view.overrides()["camera.origin"])
    assert np.linalg.norm(origin - np.array(view.target)) == pytest.approx(
        max(d0 * 0.5, view.min_distance)
    )
    view.zoom(1e-6)  # never inside the volume
    assert view.distance == pytest.approx(view.min_distance)
    r = Refiner(target_s=0.05)
    (w, h), extra = r.preview((128, 160), {"slices": 256, "light_resolution": 256})
    assert (w, h) == (64, 80) and extra["slices"] == 32 and extra["light_resolution"] == 128
    r.measured(0.2)  # too slow: fewer slices
    assert r.preview((128, 160), {"slices": 256, "light_resolution": 256})[1]["slices"] < 32
