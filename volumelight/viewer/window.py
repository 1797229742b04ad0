"""``volumelight view SCENE``: the approximation live in a window (glfw + moderngl).

Mouse: drag orbits the camera around the scene's target, the wheel (or a right-drag) zooms
(changes the distance), shift- or ctrl-drag turns the light. Keys (``h`` shows them on
screen): 1-4 the mode, d/D density scale, g/G the HG g, i/I the tau_i scale, b/B the blur
radius, [/] slices, e/E exposure, 0 the scene's own view, R the path-traced reference of the
current view, S saves EXR + PNG, q/Esc quits.

While the mouse moves (and for :data:`SETTLE_S` after the last input) frames are rendered at
a reduced image size, slice count and light-buffer size, adapted to stay near
:data:`PREVIEW_TARGET_S` per frame; when input stops the frame is refined to the full
settings. The image is shown as the PNG preview shows it (``scenes.image.preview`` with the
viewer's exposure), one image pixel per ``scale`` × ``scale`` screen pixels, with a status bar
below it.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

from scenes.image import check_exposure, preview

from .controls import Controls
from .gl import QUAD_FS, QUAD_VS, font, release_egl
from .model import (
    HELP,
    MIN_WIDTH,
    SETTLE_S,
    STATUS_H,
    Refiner,
    View,
    ViewerUnavailable,
    window_scale,
)


class Viewer(Controls):
    def __init__(
        self,
        view: View,
        *,
        scale=None,
        output_dir="out/view",
        spp=None,
        seeds=None,
        exposure=0.0,
        log=False,
    ):
        self.view = view
        self.output_dir = Path(output_dir)
        self.spp, self.seeds = spp, seeds
        self.log = log
        self.refiner = Refiner()
        self.resolution = tuple(view.base.camera.resolution)
        w, h = self.resolution
        self.scale = window_scale(scale, self.resolution)
        self.exposure = check_exposure(exposure)
        self.show_help = False
        self.show_reference = False
        self.reference = None  # (overrides key, Image)
        self.reference_job = None  # dict(key, done, total, start, error)
        self.message = ""
        self.message_until = 0.0
        self.dirty = True
        self.quality = None  # "full" | "preview" of what is on screen
        self.last_input = -1e9
        self.drag = None  # (button, x, y, light)
        self.frame_s = 0.0
        self.frame_info = ""
        self.image = None  # the last full Image
        self.saves = 0
        self.fps_times = []

    # -- setup ------------------------------------------------------------------------------------
    def open(self):
        if sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        ):
            raise ViewerUnavailable(
                "view needs a display (DISPLAY is not set); run it on a desktop, "
                "over ssh -X, or under Xvfb"
            )
        try:
            import glfw
        except ImportError:
            raise ViewerUnavailable(
                "view needs the glfw package (pip install glfw, or pip install -e '.[viewer]')"
            ) from None
        import moderngl

        import approx

        approx.info()  # approx's own context first (its info() goes into every image's meta)
        release_egl()
        glfw.ERROR_REPORTING = "ignore"
        if not glfw.init():
            raise ViewerUnavailable(
                f"view needs a display: cannot connect to "
                f"{os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')!r}"
            )
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 4)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.RESIZABLE, False)
        w, h = self.resolution
        self.win_size = (max(w * self.scale, MIN_WIDTH), h * self.scale + STATUS_H)
        self.window = glfw.create_window(
            *self.win_size, f"volumelight view {self.view.base.name}", None, None
        )
        if not self.window:
            glfw.terminate()
            raise ViewerUnavailable("view needs a display with OpenGL 4.3: cannot create a window")
        glfw.make_context_current(self.window)
        glfw.swap_interval(0)
        self.glfw = glfw
        self.ctx = moderngl.create_context(require=430)
        self.renderer = approx.Renderer(self.view.base, ctx=self.ctx)
        self.prog = self.ctx.program(vertex_shader=QUAD_VS, fragment_shader=QUAD_FS)
        quad = np.array([0, 0, 1, 0, 0, 1, 1, 1], dtype="f4")
        self.quad_vbo = self.ctx.buffer(quad.tobytes())
        self.quad = self.ctx.vertex_array(self.prog, [(self.quad_vbo, "2f", "in_pos")])
        self.strip = moderngl.TRIANGLE_STRIP
        self.tex_image = None
        self.tex_status = None
        self.tex_help = None
        self.font = font(12)
        glfw.set_cursor_pos_callback(self.window, self._on_motion)
        glfw.set_mouse_button_callback(self.window, self._on_button)
        glfw.set_scroll_callback(self.window, self._on_scroll)
        glfw.set_char_callback(self.window, self._on_char)
        glfw.set_key_callback(self.window, self._on_key)

    def close(self):
        try:
            self.renderer.release()
        finally:
            self.glfw.destroy_window(self.window)
            self.glfw.terminate()

    # -- frames ---------------------------------------------------------------------------------
    def full_settings(self) -> dict:
        return self.renderer.settings_for(self.view.scene(), self.view.settings).as_dict()

    def render_frame(self, quality):
        t0 = time.perf_counter()
        try:
            full = self.full_settings()
            if quality == "preview":
                res, extra = self.refiner.preview(self.resolution, full)
                scene = self.view.scene(res)
                settings = {**self.view.settings, **extra}
            else:
                scene = self.view.scene()
                settings = dict(self.view.settings)
            image = self.renderer.render(scene, **settings)
        except (
            Exception
        ) as err:  # a view the model refuses (camera inside, ...): say so, keep the last
            self.flash(f"{type(err).__name__}: {err}"[:120])
            self.quality = quality
            if quality == "full":
                self.image = None  # nothing to save for this view
            return None
        wall = time.perf_counter() - t0
        self.frame_s = wall
        if quality == "preview":
            self.refiner.measured(wall)
        else:
            self.image = image
        h, w = image.pixels.shape[:2]
        self.frame_info = (
            f"{quality} {w}x{h} {image.meta['settings']['slices']} slices {wall * 1000:.0f} ms"
        )
        self.upload_image(image.pixels, linear=quality == "preview")
        self.quality = quality
        if self.log:
            print(
                f"frame {quality} {w}x{h} slices={image.meta['settings']['slices']} "
                f"light={image.meta['settings']['light_resolution']} wall_s={wall:.4f} "
                f"t={time.perf_counter():.3f}",
                flush=True,
            )
        return image

    def upload_image(self, pixels, linear=False):
        import moderngl

        rgb = preview(pixels, self.exposure).astype("f4")
        h, w = rgb.shape[:2]
        if self.tex_image is None or self.tex_image.size != (w, h):
            if self.tex_image is not None:
                self.tex_image.release()
            self.tex_image = self.ctx.texture((w, h), 3, dtype="f4")
        self.tex_image.write(np.ascontiguousarray(rgb).tobytes())
        mode = moderngl.LINEAR if linear else moderngl.NEAREST
        self.tex_image.filter = (mode, mode)

    def flash(self, text, seconds=4.0):
        self.message = text
        self.message_until = time.perf_counter() + seconds

    # -- the reference ----------------------------------------------------------------------------
    def _reference_key(self):
        import json

        return json.dumps(self.view.overrides(), sort_keys=True)

    def toggle_reference(self):
        if self.show_reference:
            self.show_reference = False
            self.quality = None
            self.dirty = True
            return
        key = self._reference_key()
        if self.reference is not None and self.reference[0] == key:
            self._show_reference()
            return
        job = self.reference_job
        if job is not None and not job["finished"]:
            self.flash("the reference of an earlier view is still rendering")
            return
        scene = self.view.scene()
        job = {
            "key": key,
            "done": 0,
            "total": 0,
            "start": time.perf_counter(),
            "finished": False,
            "error": None,
            "image": None,
            "cached": False,
            "want": True,
        }
        self.reference_job = job

        def progress(done, total):
            job.update(done=done, total=total)
            if self.log:
                print(f"reference progress {done}/{total}", flush=True)

        def work():
            import reference

            try:
                image = reference.render(
                    scene, "multiple", spp=self.spp, seeds=self.seeds, cache_only=True
                )
                job["cached"] = image is not None
                if image is None:
                    image = reference.render(
                        scene, "multiple", spp=self.spp, seeds=self.seeds, progress=progress
                    )
                job["image"] = image
            except Exception as err:
                job["error"] = f"{type(err).__name__}: {err}"
            job["finished"] = True
            self.glfw.post_empty_event()

        threading.Thread(target=work, daemon=True).start()

    def _poll_reference(self):
        job = self.reference_job
        if job is None or not job["finished"] or job.get("taken"):
            return
        job["taken"] = True
        if job["error"]:
            self.flash(f"reference failed: {job['error']}"[:120], 8.0)
            return
        self.reference = (job["key"], job["image"])
        if self.log:
            print(
                f"reference {'cached' if job['cached'] else 'rendered'} "
                f"in {time.perf_counter() - job['start']:.2f} s",
                flush=True,
            )
        if job["key"] == self._reference_key():
            self._show_reference()
        else:
            self.flash("reference ready (for an earlier view)")

    def _show_reference(self):
        image = self.reference[1]
        self.upload_image(image.pixels)
        self.show_reference = True
        m = image.meta
        how = "from the cache" if m.get("cache") == "hit" else "rendered now"
        self.flash(f"reference: Mitsuba, all orders, {m.get('spp')} spp, {how} (R: back)", 6.0)

    # -- saving -----------------------------------------------------------------------------------
    def save(self):
        if self.dirty or self.quality != "full" or self.image is None or self.show_reference:
            self.show_reference = False
            self.render_frame("full")
            self.dirty = False
        image = self.image
        if image is None:
            self.flash("nothing to save")
            return
        self.draw(swap=False, help=False)  # the frame as shown, without the help overlay
        screen = self.grab()
        self.glfw.swap_buffers(self.window)
        image.meta["view"] = self.view.meta(image.meta["settings"])
        image.meta["view"]["exposure"] = self.exposure
        self.output_dir.mkdir(parents=True, exist_ok=True)
        while True:
            stem = self.output_dir / f"{self.view.base.name}-{self.saves:03d}"
            self.saves += 1
            if not stem.with_suffix(".exr").exists():
                break
        from PIL import Image as PILImage

        PILImage.fromarray(screen).save(str(stem) + "-screen.png")
        png = image.save_png(stem.with_suffix(".png"), exposure=self.exposure)
        exr = image.write_exr(stem.with_suffix(".exr"))  # last: its presence means all are written
        self.flash(f"saved {exr} and {png.name}")
        print(f"saved {exr}", flush=True)

    def grab(self) -> np.ndarray:
        """The image area of the window's back buffer, drawn and not yet swapped,
        (H·scale, W·scale, 3) uint8."""
        w, h = self.resolution
        fb = self.ctx.screen
        data = fb.read(viewport=(0, STATUS_H, w * self.scale, h * self.scale), components=3)
        return np.frombuffer(data, np.uint8).reshape(h * self.scale, w * self.scale, 3)[::-1].copy()

    # -- drawing ----------------------------------------------------------------------------------
    def _text_texture(self, old, lines, size, alpha=255):
        from PIL import Image as PILImage
        from PIL import ImageDraw

        img = PILImage.new("RGBA", size, (24, 24, 24, alpha))
        draw = ImageDraw.Draw(img)
        y = 3
        for line in lines:
            draw.text((6, y), line, fill=(235, 235, 235, 255), font=self.font)
            y += 15
        data = np.asarray(img)
        if old is None or old.size != size:
            if old is not None:
                old.release()
            old = self.ctx.texture(size, 4)
        old.write(np.ascontiguousarray(data).tobytes())
        return old

    def status_lines(self):
        full = self.full_settings()
        scene = self.view.scene()
        phase = scene.medium.phase
        g = f"g {phase.g:.2f}" if phase.type == "hg" else phase.type
        what = "REFERENCE" if self.show_reference else full["mode"]
        line1 = (
            f"{what} | density {scene.medium.density_scale:.3g} {g} "
            f"tau_i x{full['indirect_scale']:.3g} "
            f"blur {full['blur_radius']:.3g} slices {full['slices']} exp {self.exposure:+.1f}"
        )
        fps = ""
        if self.quality == "preview" and len(self.fps_times) > 1:
            span = self.fps_times[-1] - self.fps_times[0]
            if span > 0:
                fps = f" | {(len(self.fps_times) - 1) / span:.1f} fps"
        line2 = f"{self.frame_info}{fps} | h: help"
        job = self.reference_job
        if job is not None and not job["finished"]:
            elapsed = time.perf_counter() - job["start"]
            if job["total"]:
                bar = int(10 * job["done"] / job["total"])
                line2 = (
                    f"reference [{'#' * bar}{'.' * (10 - bar)}] {job['done']}/{job['total']} "
                    f"passes {elapsed:.0f} s | " + line2
                )
            else:
                line2 = f"reference: preparing {elapsed:.0f} s | " + line2
        if self.message and time.perf_counter() < self.message_until:
            line2 = self.message
        return [line1, line2]

    def _blit(self, tex, x0, y0, x1, y1):
        """Draw ``tex`` over window pixels [x0, x1) × [y0, y1), y from the bottom."""
        W, H = self.win_size
        self.prog["u_rect"].value = (2 * x0 / W - 1, 2 * y0 / H - 1, 2 * x1 / W - 1, 2 * y1 / H - 1)
        tex.use(0)
        self.prog["u_tex"].value = 0
        self.quad.render(self.strip)

    def draw(self, swap=True, help=None):
        import moderngl

        ctx = self.ctx
        ctx.screen.use()
        ctx.viewport = (0, 0, *self.win_size)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        ctx.clear(0.0, 0.0, 0.0, 1.0)
        w, h = self.resolution
        W, H = self.win_size
        if self.tex_image is not None:
            self._blit(self.tex_image, 0, STATUS_H, w * self.scale, H)
        self.tex_status = self._text_texture(self.tex_status, self.status_lines(), (W, STATUS_H))
        self._blit(self.tex_status, 0, 0, W, STATUS_H)
        if self.show_help if help is None else help:
            lines = HELP.splitlines()
            width = max(int(self.font.getlength(line)) for line in lines) + 12
            size = (min(W, width), min(H - STATUS_H, 15 * len(lines) + 8))
            self.tex_help = self._text_texture(self.tex_help, lines, size, alpha=200)
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
            self._blit(self.tex_help, 0, H - size[1], size[0], H)
            ctx.disable(moderngl.BLEND)
        if swap:
            self.glfw.swap_buffers(self.window)

    def run(self):
        glfw = self.glfw
        last_status = 0.0
        while not glfw.window_should_close(self.window):
            now = time.perf_counter()
            self._poll_reference()
            moving = now - self.last_input < SETTLE_S
            drew = False
            if not self.show_reference:
                if self.dirty and moving:
                    self.render_frame("preview")
                    self.dirty = False
                    drew = True
                elif not moving and (self.dirty or self.quality != "full"):
                    self.render_frame("full")
                    self.dirty = False
                    drew = True
            if drew:
                self.fps_times = [t for t in self.fps_times if now - t < 2.0] + [
                    time.perf_counter()
                ]
            job = self.reference_job
            busy = job is not None and not job["finished"]
            if drew or now - last_status > 0.25 or self.show_help:
                self.draw()
                last_status = now
            if moving or self.dirty:
                glfw.poll_events()
            else:
                glfw.wait_events_timeout(0.25 if busy or self.message else 1.0)


def run(scene, source=None, scene_overrides=None, settings=None, **options) -> int:
    view = View(scene, source, scene_overrides, settings)
    viewer = Viewer(view, **options)
    viewer.open()
    try:
        viewer.run()
    finally:
        viewer.close()
    return 0
