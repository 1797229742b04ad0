"""volumelight's shared scene vocabulary: scenes, volumes, classification, phase, settings, images.

This package imports no renderer. ``scenes.load`` is the one door in (a built-in name, a
``.toml`` path, a dict); both renderers take the validated :class:`Scene` it returns.
"""

from . import settings
from .errors import RenderError, SceneError, SettingsError
from .image import Image, read_exr
from .model import Camera, Light, Medium, Scene, library, load
from .phase import PHASE_FUNCTIONS
from .phase import from_spec as phase_from_spec
from .transfer import OpticalGrids, Transfer, classify, lookup_table
from .volumes import Volume

__all__ = [
    "Camera",
    "Image",
    "Light",
    "Medium",
    "OpticalGrids",
    "PHASE_FUNCTIONS",
    "Scene",
    "RenderError",
    "SceneError",
    "SettingsError",
    "Transfer",
    "Volume",
    "classify",
    "library",
    "load",
    "lookup_table",
    "phase_from_spec",
    "read_exr",
    "settings",
]
