"""volumelight's ground truth: Mitsuba 3 heterogeneous-medium path tracing of a Scene."""

from .render import render
from .translate import MAX_DEPTH, scene_dict
from .variant import choose as choose_variant

MODES = tuple(MAX_DEPTH)

__all__ = ["MODES", "choose_variant", "render", "scene_dict"]
