"""``volumelight view SCENE``: the approximation live in a window (glfw + moderngl).

:mod:`.model` is the headless view model (tests drive it without a display); :mod:`.window`
only draws it and turns input into its calls (see its docstring for the controls)."""

from .model import (
    Refiner,
    View,
    ViewerUnavailable,
    from_spherical,
    reproduce,  # noqa: F401
    to_spherical,
)

__all__ = [
    "Refiner",
    "View",
    "ViewerUnavailable",
    "from_spherical",
    "reproduce",
    "to_spherical",
    "run",
]


def run(scene, source=None, scene_overrides=None, settings=None, **options) -> int:
    """Open the window on ``scene`` and run it until closed; returns the exit code."""
    from .window import run as run_window

    return run_window(scene, source, scene_overrides, settings, **options)
