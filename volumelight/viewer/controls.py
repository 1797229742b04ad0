"""The viewer's input: mouse drags orbit the camera, turn the light or zoom; keys change the
settings, show the help, ask for the reference and save (the controls are listed in
:mod:`.window`'s docstring and :data:`.model.HELP`). :class:`Controls` is a base of
:class:`.window.Viewer`, whose glfw callbacks these are.
"""

from __future__ import annotations

import math
import time

from scenes.image import MAX_EXPOSURE

from .model import MODES, SETTLE_S


class Controls:
    """Input → the view model's calls (mixed into :class:`.window.Viewer`, which sets up
    ``glfw``, ``view``, ``drag``, ``win_size`` and the actions the keys call)."""

    # -- input ----------------------------------------------------------------------------------
    def _touch(self):
        self.last_input = time.perf_counter()
        self.dirty = True
        self.show_reference = False

    def _on_button(self, window, button, action, mods):
        glfw = self.glfw
        if action == glfw.PRESS:
            x, y = glfw.get_cursor_pos(window)
            light = bool(mods & (glfw.MOD_SHIFT | glfw.MOD_CONTROL))
            self.drag = (button, x, y, light)
        elif action == glfw.RELEASE:
            self.drag = None

    def _on_motion(self, window, x, y):
        if self.drag is None:
            return
        button, x0, y0, light = self.drag
        dx, dy = x - x0, y - y0
        self.drag = (button, x, y, light)
        if dx == 0 and dy == 0:
            return
        per_pixel = math.pi / max(self.win_size)  # a window width: ~180°
        if button == self.glfw.MOUSE_BUTTON_RIGHT:
            self.view.zoom(math.exp(0.01 * dy))
        elif light:
            self.view.turn_light(-dx * per_pixel, -dy * per_pixel)
        else:
            self.view.orbit(-dx * per_pixel, dy * per_pixel)
        self._touch()

    def _on_scroll(self, window, dx, dy):
        self.view.zoom(0.9**dy)
        self._touch()

    def _on_key(self, window, key, scancode, action, mods):
        if action == self.glfw.PRESS and key == self.glfw.KEY_ESCAPE:
            self.glfw.set_window_should_close(window, True)

    def _on_char(self, window, codepoint):
        c = chr(codepoint)
        v = self.view
        s = v.settings
        full = self.full_settings()
        if c in "1234":
            s["mode"] = MODES[int(c) - 1]
        elif c in "dD":
            v.set_value(
                "medium.density_scale",
                float(v.value("medium.density_scale")) * (1.25 if c == "D" else 0.8),
            )
        elif c in "gG":
            phase = v.value("medium.phase")
            g = float(phase.get("g", 0.0)) if phase.get("type") == "hg" else 0.0
            g = max(-0.95, min(0.95, round(g + (0.1 if c == "G" else -0.1), 4)))
            v.set_value("medium.phase", {"type": "hg", "g": g})
        elif c in "iI":
            s["indirect_scale"] = float(full["indirect_scale"]) * (1.25 if c == "I" else 0.8)
        elif c in "bB":
            s["blur_radius"] = max(
                0.0, round(float(full["blur_radius"]) + (0.05 if c == "B" else -0.05), 4)
            )
        # (room for more: an ``indirect_model`` setting would cycle on "m")
        elif c in "[]":
            s["slices"] = int(max(8, min(2048, full["slices"] * (2 if c == "]" else 0.5))))
        elif c in "eE":
            step = 0.5 if c == "E" else -0.5
            self.exposure = max(-MAX_EXPOSURE, min(MAX_EXPOSURE, self.exposure + step))
            if self.show_reference:
                self.upload_image(self.reference[1].pixels)
            elif self.quality == "full" and self.image is not None:
                self.upload_image(self.image.pixels)
            else:
                self.quality = None
            return
        elif c == "0":
            v.reset()
        elif c in "hH":
            self.show_help = not self.show_help
            return
        elif c in "rR":
            self.toggle_reference()
            return
        elif c in "sS":
            self.save()
            return
        elif c in "qQ":
            self.glfw.set_window_should_close(window, True)
            return
        else:
            return
        self._touch()
        self.last_input -= SETTLE_S  # a key: refine at once
