"""volumelight's fast half: the Kniss et al. 2003 volume lighting model in GLSL (moderngl, EGL).

``approx.render(scene, mode="full", slices=256, opacity="physical", precision="f32", ...)``
returns an :class:`scenes.Image`; :class:`Renderer` keeps the volume on the GPU across frames;
``approx.check(scene, settings)`` says, without GL, whether a frame would be refused. The
settings and their defaults are :data:`scenes.settings.APPROX`; the indirect models are the
registry :data:`scenes.indirect.INDIRECT_MODELS`, each with its ``shaders/indirect/<name>.glsl``.
"""

from typing import Any

import scenes.settings
from scenes.settings import MODES

from .context import GLUnavailable, info
from .geometry import UnsupportedGeometry
from .renderer import Renderer, render
from .support import check

__all__ = [
    "GLUnavailable",
    "MODES",
    "Renderer",
    "Settings",
    "UnsupportedGeometry",
    "check",
    "info",
    "render",
]


def __getattr__(name: str) -> Any:
    if name == "Settings":  # rebuilt when an indirect model with settings of its own registers
        return scenes.settings.ApproxSettings
    raise AttributeError(f"module 'approx' has no attribute {name!r}")
