"""volumelight's ground truth: Mitsuba 3 heterogeneous-medium path tracing of a Scene."""

from .render import render, render_modes
from .translate import DEPTHS, scene_dict
from .variant import choose as choose_variant

MODES = tuple(DEPTHS)

__all__ = ["MODES", "choose_variant", "render", "render_modes", "scene_dict"]
