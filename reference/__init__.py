"""volumelight's ground truth: Mitsuba 3 heterogeneous-medium path tracing of a Scene.

The front doors: :func:`render` (one mode) and :func:`render_modes` (several, sharing
passes), :func:`settings_for` (a request's sampling settings, validated, without
rendering), :func:`load_pass` (one pass loaded once and rendered seed by seed, timed: for
benchmarks), :func:`scene_dict` (the Mitsuba scene dict, the only place one is built),
:func:`probe` (fluence and first moment of the already-scattered radiance at world points:
:class:`ProbeResult`) and :func:`choose_variant`.

Modules: :mod:`reference.rendering` (modes, seeds, standard error),
:mod:`reference.request` (a request's settings checked), :mod:`reference.passes` (one
Mitsuba pass), :mod:`reference.translate` (Scene → Mitsuba dict),
:mod:`reference.integrators` (``volpath`` / ``vl_volpath``), :mod:`reference.probes`,
:mod:`reference.cache`, :mod:`reference.variant`. Importing the package does not import Mitsuba.
"""

from .passes import Pass, PassImage, Renderer, load_pass
from .probes import ProbeResult, probe
from .rendering import render, render_modes
from .request import settings_for
from .translate import DEPTHS, scene_dict
from .variant import choose as choose_variant

MODES = tuple(DEPTHS)

__all__ = [
    "MODES",
    "Pass",
    "PassImage",
    "ProbeResult",
    "Renderer",
    "choose_variant",
    "load_pass",
    "probe",
    "render",
    "render_modes",
    "scene_dict",
    "settings_for",
]
