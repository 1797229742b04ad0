"""volumelight's fast half: the Kniss et al. 2003 volume lighting model in GLSL (moderngl, EGL).

``approx.render(scene, mode="full", slices=256, opacity="physical", precision="f32", ...)``
returns an :class:`scenes.Image`; :class:`Renderer` keeps the volume on the GPU across frames.
The settings and their defaults are :data:`scenes.settings.APPROX`.
"""

from scenes.settings import MODES, ApproxSettings as Settings

from .context import GLUnavailable, info
from .geometry import UnsupportedGeometry
from .renderer import Renderer, render

__all__ = ["GLUnavailable", "MODES", "Renderer", "Settings", "UnsupportedGeometry", "info", "render"]
