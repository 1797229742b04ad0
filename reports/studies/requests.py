"""A reference request: one call of the reference renderer that a study makes.

The studies say what they will render as data, before rendering it: :func:`compare.references
<reports.studies.compare.references>` lists a comparison's requests and :func:`compare.run
<reports.studies.compare.run>` renders exactly those. A suite's plan (:mod:`reports.suites.plan`)
collects them from the same functions, so the serial build and the Dask executor can never
disagree about what a report renders.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import reference
import scenes


@dataclass(frozen=True)
class Request:
    """One reference call: ``modes`` of ``scene`` at ``spp`` samples per pixel over ``seeds``.

    Parameters
    ----------
    scene : scenes.Scene
        The validated scene.
    modes : tuple of str
        Reference render modes (``reference.DEPTHS``), rendered together.
    spp, seeds, seed : int or None
        Total samples per pixel, independent seeds they are split over, the first seed value;
        None takes the scene's ``[reference]`` table.
    integrator : str or None
        None: the scene's ``[reference] integrator`` (default ``"auto"``).
    integrator_options : dict or None
        The integrator's switches (``reference.integrator.check_options``).
    """

    scene: scenes.Scene
    modes: tuple
    spp: int | None = None
    seeds: int | None = None
    seed: int | None = None
    integrator: str | None = None
    integrator_options: dict | None = None

    def render(self, *, cache: bool = True, progress=None) -> dict:
        """mode → :class:`scenes.Image`, through the reference cache."""
        return reference.render_modes(
            self.scene,
            self.modes,
            self.spp,
            self.seeds,
            self.seed,
            cache=cache,
            progress=progress,
            integrator=self.integrator,
            integrator_options=self.integrator_options,
        )

    def identity(self) -> tuple:
        """What makes two requests the same render (for de-duplicating a plan)."""
        return (
            self.scene.hash(),
            self.modes,
            self.spp,
            self.seeds,
            self.seed,
            self.integrator,
            json.dumps(self.integrator_options, sort_keys=True),
        )


def unique(requests) -> list:
    """``requests`` in order, each identical request once."""
    seen, out = set(), []
    for r in requests:
        key = r.identity()  # hashes the scene: once per request
        if key not in seen:
            seen.add(key)
            out.append(r)
    return out
