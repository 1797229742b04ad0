"""A suite and its plan: every render a report makes, listed once, before any is made.

:func:`plan` turns a :class:`Suite` into a :class:`Plan`: per scene an :class:`Entry` (the
validated scene, whether the approximation draws it, the sweeps it runs) whose reference
requests come from the studies' own listings (:func:`reports.studies.compare.references`,
:meth:`reports.studies.sweeps.Sweep.references`, :func:`reports.studies.models.references`).
The serial build (:mod:`reports.suites.build`) walks the entries; the Dask executor
(:mod:`reports.suites.cluster`) renders :meth:`Plan.references` on workers first and then runs
the same build, which finds every image in the cache.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import approx
import scenes
from reports.publish.output import folder_name
from reports.studies import compare, models, orbit, sweeps
from reports.studies.requests import unique
from scenes import SettingsError
from scenes import settings as settings_mod


@dataclass(frozen=True)
class Suite:
    """A named set of scenes and sweeps with the reference's sampling.

    ``sweeps`` maps a scene's folder name to the names of its sweeps
    (:data:`reports.studies.sweeps.SWEEPS`), run at ``sweep_resolution`` with ``sweep_spp``;
    ``approx`` and ``reference`` are settings applied to every scene.
    """

    name: str
    scenes: tuple
    spp: int
    seeds: int
    sweeps: dict = field(default_factory=dict)
    sweep_spp: int | None = None
    sweep_resolution: tuple | None = None
    approx: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)
    orbits: tuple = ()  # scenes with an orbit-flicker study ("*": every scene)
    volumetric_spp: int | None = None  # the volumetric check's probe directions (None: none)


SUITES = {
    # ≤ 10 minutes on 2 cores with an empty cache, and no dataset needed: four procedural
    # scenes (thin, forward-scattering, a cloud, a back-lit smoke plume), and the phase, blur,
    # slice and light-angle sweeps on a small image. The datasets belong to the full suite.
    "quick": Suite(
        "quick",
        scenes=("sphere-thin", "sphere-forward-hg", "cloud-procedural", "smoke-procedural"),
        spp=512,
        seeds=8,
        sweeps={"sphere-thin": ("phase_g", "blur_radius", "slices", "light_angle")},
        sweep_spp=256,
        sweep_resolution=(64, 64),
        orbits=("sphere-thin",),
        volumetric_spp=1024,
    ),
    "full": Suite(
        "full",
        scenes=tuple(scenes.library()),
        spp=1024,
        seeds=8,
        sweeps={"sphere-thin": tuple(sweeps.SWEEPS), "cloud-procedural": tuple(sweeps.SWEEPS)},
        sweep_spp=512,
        sweep_resolution=(96, 96),
        orbits=("*",),
        volumetric_spp=1024,
    ),
}


def resolve_suite(suite: str | Suite, integrator: str | None = None) -> Suite:
    """A :class:`Suite` from its name; ``integrator`` (``--integrator``) set on every scene."""
    suite = SUITES[suite] if isinstance(suite, str) else suite
    return (
        suite
        if integrator is None
        else replace(suite, reference={**suite.reference, "integrator": integrator})
    )


def load_suite(suite: Suite) -> dict:
    """Every scene of the suite, validated and its data found, before the first render: a
    missing dataset fails in a second, not after minutes of rendering."""
    loaded = {
        name: scenes.load(name).with_({f"reference.{k}": v for k, v in suite.reference.items()})
        for name in suite.scenes
    }
    for scene in loaded.values():
        scene.volume.verify()
    return loaded


def check_spp(spp, seeds: int, key: str = "spp") -> int:
    """``spp`` if the reference's schema takes it with ``seeds`` (a positive multiple of them:
    each seed renders spp / seeds samples per pixel), else :class:`SettingsError` naming
    ``key``: never a silent substitution."""
    try:
        table = settings_mod.validate(settings_mod.REFERENCE, {"spp": spp, "seeds": seeds})
        return settings_mod.reference(table).spp
    except SettingsError as err:
        raise SettingsError(err.problem, key) from None


@dataclass
class Entry:
    """One scene of a plan: drawn by both renderers (``refused`` None), or by the reference
    alone, with the reason the approximation gives."""

    name: str
    scene: scenes.Scene
    refused: str | None
    sweeps: list  # (Sweep, the scene at the sweep's resolution)
    orbit: bool = False  # the orbit-flicker study (reports.studies.orbit)

    def references(self, spp: int, sweep_spp: int, seeds: int) -> list:
        """The reference requests this entry's pages need, in the order the build makes them."""
        if self.refused is not None:
            return [compare.Request(self.scene, ("multiple",), spp, seeds)]
        out = list(
            compare.references(self.scene, tuple(compare.ROWS), spp, seeds, budget=True).values()
        )
        for sweep, small in self.sweeps:
            out += sweep.references(small, sweep_spp, seeds)
        out += models.references(self.scene, spp, seeds)
        return out + (orbit.references(self.scene) if self.orbit else [])


@dataclass
class Plan:
    """A suite resolved: its sampling and one :class:`Entry` per scene."""

    suite: Suite
    spp: int
    sweep_spp: int
    entries: list

    def references(self) -> list:
        """Every reference request of the suite, each once, in build order."""
        return unique(
            r
            for e in self.entries
            for r in e.references(self.spp, self.sweep_spp, self.suite.seeds)
        )


def refusal(scene, settings: dict) -> str | None:
    """Why the approximation will not draw ``scene`` in a comparison (None: it will)."""
    try:
        approx.check(scene, {"supersample": compare.COMPARE_SUPERSAMPLE, **settings})
    except approx.UnsupportedGeometry as why:
        return str(why)
    return None


def plan(suite: str | Suite, spp: int | None = None, integrator: str | None = None) -> Plan:
    """The :class:`Plan` of ``suite``; ``spp`` (``--spp``) overrides the suite's and its
    sweeps' samples, ``integrator`` sets the reference integrator on every scene."""
    suite = resolve_suite(suite, integrator)
    if spp is not None:
        spp = sweep_spp = check_spp(spp, suite.seeds, "--spp")
    else:
        spp = check_spp(suite.spp, suite.seeds, f"suite {suite.name}: spp")
        sweep_spp = check_spp(
            suite.sweep_spp or suite.spp, suite.seeds, f"suite {suite.name}: sweep_spp"
        )
    entries = []
    for scene in load_suite(suite).values():
        name = folder_name(scene.name)
        small = (
            scene.with_({"camera.resolution": list(suite.sweep_resolution)})
            if suite.sweep_resolution
            else scene
        )
        refused = refusal(scene, suite.approx)
        studied = [(sweeps.SWEEPS[s], small) for s in suite.sweeps.get(name, ())]
        orbits = refused is None and ("*" in suite.orbits or name in suite.orbits)
        entries.append(Entry(name, scene, refused, studied, orbits))
    return Plan(suite, spp, sweep_spp, entries)
