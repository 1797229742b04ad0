"""``vl_volpath``: the project's own volumetric path tracer, a Mitsuba integrator on Dr.Jit.

A :class:`mitsuba.SamplingIntegrator` written in Python (primal only), registered as the
plugin ``vl_volpath`` (:func:`reference.integrators.register`). With nothing imposed it
computes what Mitsuba's C++ ``volpath`` computes for the project's scenes (one
``heterogeneous`` medium inside a ``null``-BSDF ``cube``; ``directional``, ``point`` or
``constant`` emitters):

- free flights by delta tracking against the medium's majorant, one colour channel chosen
  per path (as ``volpath``; σt must be achromatic: ``has_spectral_extinction=False``);
- at every real scattering vertex, next-event estimation: one emitter sample, its
  transmittance by ratio tracking, MIS (power heuristic) against phase sampling where the
  emitter is not a delta light; then phase sampling for the continuation;
- ``max_depth`` / ``rr_depth`` exactly as in ``volpath``: only real scattering events (and
  non-null BSDFs) add depth; ``max_depth=1`` sees emitters directly (attenuated), ``2`` is
  exactly single scattering, ``-1`` all orders; Russian roulette once ``depth > rr_depth``
  with q = min(max throughput, 0.95);
- the sampler's numbers drawn in the same order as the 3.9.1 wheel's ``volpath`` (including
  its compiled right-to-left evaluation of ``phase->sample(…, next_1d(), next_2d())``), so the
  same seed traces the same paths: images agree to float rounding (~1e-7 relative), which
  tests/test_integrator.py checks beside the per-pixel Z-tests on independent seeds.

The reference's default (``integrator="auto"`` on a JIT variant) is this integrator with
``majorant_brick=8`` and ratio tracking (:data:`reference.integrators.DEFAULT_MAJORANT_BRICK`).

Parameters (properties of the plugin; the switches impose one of the paper's assumptions at
a time, or choose an estimator):

``max_depth`` : int, default −1
    Longest path (−1: unbounded), counted as in ``volpath``.
``rr_depth`` : int, default 5
    Depth at which Russian roulette starts (the reference passes its own, 64).
``hide_emitters`` : bool, default False
    Hide emitters seen directly from the camera (or a probe's origin: :meth:`probe`).
``eye_indirect_phase`` = ``"exact"`` (default) | ``"isotropic"``
    At the first real scattering vertex seen from the camera (depth 1), light that has
    already scattered — the radiance carried by every path that continues from that vertex
    and scatters again — is weighted by the isotropic phase 1/4π instead of p(θ). Next-event
    estimation at that vertex keeps p(θ), and so does the unscattered light that the
    continuation ray reaches directly (an emitter hit at depth 1, the MIS partner of NEE, seen
    only with a ``constant`` sky); deeper vertices keep the true phase.
    Estimator (unbiased): at the depth-1 vertex the continuation direction is drawn
    uniformly on the sphere (pdf 1/4π) instead of from the phase function, so the weight
    (1/4π)/pdf of every indirect contribution is exactly 1 (no heavy weights for a peaked
    HG lobe); an emitter hit at depth 1 gets p(θ)/(1/4π), and both MIS weights at that vertex
    (NEE and the emitter hit) use the pdf 1/4π actually used for the continuation. The
    sampler draws the same numbers in both settings, so with a delta light and
    ``max_depth=2`` (single scattering: only NEE contributes) the image is bit-identical to
    ``"exact"`` with the same seed.
``eye_indirect_sampling`` = ``"uniform"`` (default) | ``"phase"``
    Only with ``eye_indirect_phase="isotropic"``: how the depth-1 continuation is drawn.
    ``"phase"`` samples the true phase function and weights indirect light by (1/4π)/pdf
    (unbiased too; its weights reach (1+g)³/(1−g²) in the backward lobe). It exists to check
    the default estimator against a second one with the same expectation, and it can be the
    quieter of the two where the indirect light at the eye is itself forward-peaked (a
    back-lit HG 0.8 cube: 2.5× lower standard error at equal samples).
``majorant_brick`` = 0 (the plugin's default: the medium's one global majorant, as
``volpath``) | B ≥ 1
    Local majorants (:class:`reference.integrators.majorants.BrickGrid`). At the scene's
    first render the integrator reads the σt grid of the scene's one ``heterogeneous``
    medium (``mi.traverse``: ``sigma_t.data`` times ``scale``) and builds a grid of ⌈N/B⌉
    bricks per axis holding, per brick of B³ voxels, the maximum σt over the brick's voxels
    dilated by one voxel (clamped at the edges), which bounds the trilinear + clamp field
    anywhere in the brick (:func:`reference.integrators.brick_majorants`); the grid spans
    the medium's own box, probed with ``Medium.intersect_aabb`` (for the project's scenes
    the cube [−extent/2, extent/2]). Nothing goes through the scene dict, so any scene with
    one heterogeneous medium works; the grid is not rebuilt if the σt grid is changed
    through ``mi.traverse`` afterwards. Both trackers walk the bricks along the ray with a 3D
    DDA (Amanatides & Woo) from the ray origin to the nearer of the next surface and the box
    exit: in each brick the tentative collisions follow an exponential at that brick's
    majorant μ, and crossing a face restarts it (memoryless); an empty brick (μ = 0) costs one
    DDA step and no random number.

    - free flights: delta tracking, the whole flight in one call — a tentative collision is
      real with probability σt(x)/μ (σt achromatic), so the path loop sees only real
      collisions and escapes (no null-collision iterations, and no per-iteration Russian
      roulette at null collisions as ``volpath`` does past ``rr_depth``);
    - next-event transmittance: ratio tracking, ∏(1 − σt/μ) over the tentative collisions, with
      Russian roulette once the estimate falls below 0.05 (go on with probability T/0.05 at
      weight 0.05: unbiased).

    Non-zero majorants are raised by 1e-5 (relative) against float32 rounding of the
    trilinear weights. The sampler's numbers are then drawn in another order than
    ``volpath``'s: images agree within noise (tests/test_majorants.py), not sample for sample.
``majorant_transmittance`` = ``"ratio"`` (default) | ``"residual"``
    Only with ``majorant_brick``: ``"residual"`` is residual ratio tracking (Novák et al.
    2014) with a constant control per brick, σc = the brick's minimum over the same dilated
    voxels (a lower bound of σt there): e^{−σc ℓ} analytically over each stretch ℓ, and ratio
    tracking of σt − σc against μ − σc; a uniform brick costs no look-up. On the CT scenes it
    was no faster than ``"ratio"`` at equal noise (their bricks are rarely uniform).

This module imports Dr.Jit and Mitsuba at module level and builds its class on the variant
set at import: import it only after :func:`reference.variant.choose` (registration does).

References
----------
Novák, J., Selle, A. and Jarosz, W. 2014. Residual ratio tracking for estimating
attenuation in participating media. ACM TOG 33(6).
Kutz, P., Habel, R., Li, Y. K. and Novák, J. 2017. Spectral and decomposition tracking for
rendering heterogeneous volumes. ACM TOG 36(4).
Novák, J., Georgiev, I., Hanika, J. and Jarosz, W. 2018. Monte Carlo methods for volumetric
light transport simulation. Computer Graphics Forum 37(2) (delta and ratio tracking).
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

from . import INT_OPTIONS, NAME, OPTIONS, SPARSE_OPTIONS, check_options
from .majorants import BrickGrid

if mi.variant() is None:
    raise ImportError(
        f"{__name__} builds on a Mitsuba variant: choose one first (reference.variant.choose)"
    )
#: The variant whose ``SamplingIntegrator`` this module's class extends.
VARIANT = mi.variant()
INV_FOUR_PI = 1.0 / (4.0 * math.pi)


def mis_weight(pdf_a, pdf_b):
    """The power heuristic (β = 2) weight of strategy a against b; 0 where undefined."""
    a2, b2 = dr.square(pdf_a), dr.square(pdf_b)
    w = a2 / (a2 + b2)
    return dr.select(dr.isfinite(w), w, 0.0)


def _check_media(scene) -> None:
    """NotImplementedError unless every medium is heterogeneous with achromatic σt."""
    for shape in scene.shapes():
        for medium in (shape.interior_medium(), shape.exterior_medium()):
            if medium is None:
                continue
            if medium.is_homogeneous():
                raise NotImplementedError(f"{NAME} tracks heterogeneous media only")
            if medium.has_spectral_extinction():
                raise NotImplementedError(
                    f"{NAME} needs an achromatic sigma_t (has_spectral_extinction=False)"
                )


class VolumePathTracer(mi.SamplingIntegrator):
    """The ``vl_volpath`` plugin (its parameters: the module's docstring)."""

    def __init__(self, props):
        super().__init__(props)
        max_depth = props.get("max_depth", -1)
        if max_depth < 0 and max_depth != -1:
            raise ValueError('"max_depth" must be -1 (infinite) or >= 0')
        self.max_depth = max_depth if max_depth != -1 else 0xFFFFFFFF
        self.rr_depth = props.get("rr_depth", 5)
        if self.rr_depth <= 0:
            raise ValueError('"rr_depth" must be > 0')
        self.hide_emitters = props.get("hide_emitters", False)
        names = (*OPTIONS, *INT_OPTIONS, *SPARSE_OPTIONS)
        opts = check_options({k: props.get(k) for k in names if k in props})
        self.options = opts
        self.eye_isotropic = opts["eye_indirect_phase"] == "isotropic"
        self.eye_uniform = opts["eye_indirect_sampling"] == "uniform"
        self.brick = int(opts.get("majorant_brick", 0))
        self.residual = opts.get("majorant_transmittance", "ratio") == "residual"
        self._grid = None
        self._checked = False

    def _check_scene(self, scene):
        """Refuse media it cannot track; build the brick grid once (``majorant_brick``)."""
        if self._checked:
            return
        _check_media(scene)
        if self.brick:
            self._grid = BrickGrid.of_scene(scene, self.brick, self.residual)
        self._checked = True

    @property
    def majorant_stats(self) -> dict | None:
        """The brick grid's summary (bricks per axis, empty fraction, global and mean
        majorant in 1/world-unit, the box), once a render built it; else None."""
        return None if self._grid is None else self._grid.stats

    @dr.syntax
    def sample(self, scene, sampler, ray, medium=None, active=True):
        self._check_scene(scene)
        ray = mi.Ray3f(ray)
        active = mi.Bool(active)
        L = mi.Spectrum(0.0)
        throughput = mi.Spectrum(1.0)
        depth = mi.UInt32(0)
        si = dr.zeros(mi.SurfaceInteraction3f)
        needs_intersection = mi.Bool(True)
        last_scatter_event = dr.zeros(mi.Interaction3f)
        last_scatter_direction_pdf = mi.Float(1.0)
        direct_scale = mi.Spectrum(1.0)  # p(θ)/(1/4π) of the depth-1 continuation (isotropic)
        # the medium the camera sits in (none for the project's scenes)
        medium = dr.zeros(mi.MediumPtr) if medium is None else mi.MediumPtr(medium)
        specular_chain = mi.Bool(active & (not self.hide_emitters))
        valid_ray = mi.Bool((not self.hide_emitters) and scene.environment() is not None)
        channel = mi.UInt32(dr.minimum(3 * sampler.next_1d(active), 2))
        phase_ctx = mi.PhaseFunctionContext(sampler)
        bsdf_ctx = mi.BSDFContext()
        eye_iso = self.eye_isotropic

        while active:
            # --- Russian roulette and depth (volpath: depth > rr_depth, q <= 0.95) ---
            active &= dr.any(throughput != 0.0)
            q = dr.minimum(dr.max(throughput), 0.95)
            perform_rr = depth > self.rr_depth
            active &= (sampler.next_1d(active) < q) | ~perform_rr
            throughput[perform_rr] = throughput * dr.rcp(q)
            active &= depth < self.max_depth

            # --- delta tracking: one tentative collision against the majorant ---
            active_medium = active & (medium != None)  # noqa: E711
            active_surface = active & ~active_medium
            if dr.hint(self.brick > 0, mode="scalar"):
                # the whole free flight at once: delta tracking over the brick majorants
                intersect = needs_intersection & active_medium
                si[intersect] = scene.ray_intersect(ray, intersect)
                needs_intersection &= ~active_medium
                t_hit = self._grid.delta_track(ray, si.t, sampler, active_medium)
                mei = self._grid.interaction(ray, t_hit, active_medium)
                escaped_medium = active_medium & ~mei.is_valid()
                active_medium &= mei.is_valid()
                act_scatter = mi.Bool(active_medium)
            else:
                mei = medium.sample_interaction(
                    ray, sampler.next_1d(active_medium), channel, active_medium
                )
                intersect = needs_intersection & active_medium
                si[intersect] = scene.ray_intersect(ray, intersect)
                needs_intersection &= ~active_medium
                mei.t[active_medium & (si.t < mei.t)] = dr.inf
                escaped_medium = active_medium & ~mei.is_valid()
                active_medium &= mei.is_valid()

                # null collision with probability mean(σn/μ), as volpath 3.9 draws it; its
                # weight (σn/μ) / P(null) is 1 for an achromatic σt: move on unchanged
                null_prob = dr.mean(mei.sigma_n / mei.combined_extinction)
                act_null = (sampler.next_1d(active_medium) < null_prob) & active_medium
                act_scatter = ~act_null & active_medium
                ray.o[act_null] = mei.p
                si.t[act_null] = si.t - mei.t

            depth[act_scatter] += 1
            last_scatter_event[act_scatter] = mei
            active &= depth < self.max_depth
            act_scatter &= active
            # real collision, chosen with probability σt/μ: weight σs/σt (the albedo)
            throughput[act_scatter] = throughput * dr.select(
                mei.sigma_t > 0, mei.sigma_s / dr.maximum(mei.sigma_t, 1e-30), 0.0
            )

            phase = mei.medium.phase_function()
            phase[~act_scatter] = dr.zeros(mi.PhaseFunctionPtr)

            # --- next-event estimation with ratio tracking ---
            valid_ray |= act_scatter
            specular_chain &= ~act_scatter
            emitted, ds = self._sample_emitter(scene, sampler, mei, medium, channel, act_scatter)
            phase_val, phase_pdf = phase.eval_pdf(phase_ctx, mei, ds.d, act_scatter)
            if dr.hint(eye_iso and self.eye_uniform, mode="scalar"):
                # MIS against the strategy actually used: uniform continuation at depth 1
                phase_pdf[depth == 1] = INV_FOUR_PI
            L[act_scatter] = L + throughput * phase_val * emitted * mis_weight(
                ds.pdf, dr.select(ds.delta, 0.0, phase_pdf)
            )

            # --- continuation: phase sampling (uniform at the eye vertex if isotropic) ---
            # volpath's compiled C++ evaluates these two arguments right to left
            s2 = sampler.next_2d(act_scatter)
            s1 = sampler.next_1d(act_scatter)
            wo, phase_weight, phase_pdf = phase.sample(phase_ctx, mei, s1, s2, act_scatter)
            if dr.hint(eye_iso, mode="scalar"):
                first = act_scatter & (depth == 1)
                if dr.hint(self.eye_uniform, mode="scalar"):
                    wo[first] = mi.warp.square_to_uniform_sphere(s2)
                    phase_pdf[first] = INV_FOUR_PI
                p_wo, _ = phase.eval_pdf(phase_ctx, mei, wo, first)
                # indirect: (1/4π)/pdf (exactly 1 when uniform); direct hit: p/(1/4π) on top
                phase_weight[first] = mi.Spectrum(INV_FOUR_PI / phase_pdf)
                direct_scale[first] = p_wo / INV_FOUR_PI
            act_scatter &= phase_pdf > 0.0
            ray[act_scatter] = mei.spawn_ray(wo)
            needs_intersection |= act_scatter
            last_scatter_direction_pdf[act_scatter] = phase_pdf
            throughput[act_scatter] = throughput * phase_weight

            # --- surfaces: the cube's null boundary, emitters hit by the path ---
            active_surface |= escaped_medium
            intersect = active_surface & needs_intersection
            si[intersect] = scene.ray_intersect(ray, intersect)

            emitter = si.emitter(scene)
            active_e = active_surface & (emitter != None)  # noqa: E711
            if dr.hint(self.hide_emitters, mode="scalar"):
                active_e &= depth != 0
            count_direct = (depth == 0) | specular_chain
            ds_hit = mi.DirectionSample3f(scene, si, last_scatter_event)
            emitter_pdf = scene.pdf_emitter_direction(
                last_scatter_event, ds_hit, active_e & ~count_direct
            )
            weight = dr.select(
                count_direct, 1.0, mis_weight(last_scatter_direction_pdf, emitter_pdf)
            )
            if dr.hint(eye_iso, mode="scalar"):
                weight *= dr.select(depth == 1, direct_scale, 1.0)
            L[active_e] = L + throughput * weight * emitter.eval(si, active_e)

            active_surface &= si.is_valid()
            bsdf = si.bsdf(ray)
            bs, bsdf_weight = bsdf.sample(
                bsdf_ctx,
                si,
                sampler.next_1d(active_surface),
                sampler.next_2d(active_surface),
                active_surface,
            )
            throughput[active_surface] = throughput * bsdf_weight
            ray[active_surface] = si.spawn_ray(si.to_world(bs.wo))
            needs_intersection |= active_surface
            non_null = active_surface & ~mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null)
            depth[non_null] += 1
            last_scatter_event[non_null] = si
            last_scatter_direction_pdf[non_null] = bs.pdf
            valid_ray |= non_null
            specular_chain |= non_null & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            specular_chain &= ~(active_surface & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Smooth))
            transition = active_surface & si.is_medium_transition()
            medium[transition] = si.target_medium(ray.d)
            active &= active_surface | active_medium

        return L, valid_ray, []

    def probe(self, scene, sampler, origins, directions, medium):
        """Radiance at ``origins`` propagating along ``directions`` that has scattered at
        least once: :meth:`sample`'s estimator on the ray from each origin toward
        −direction (where that light comes from), started in ``medium`` (a ``MediumPtr``
        per lane; null where the origin is in vacuum). The origin is not a scattering vertex:
        ``max_depth`` counts as for a camera ray (2: light scattered exactly once). The
        plugin must hide emitters (``hide_emitters=True``), so a sky seen directly from the
        origin does not count. Returns a ``Spectrum`` per lane (:func:`reference.probe`)."""
        if not self.hide_emitters:
            raise ValueError(f"{NAME}.probe needs the plugin built with hide_emitters=True")
        ray = mi.Ray3f(mi.Point3f(origins), -mi.Vector3f(directions))
        L, _, _ = self.sample(scene, sampler, ray, mi.MediumPtr(medium), True)
        return L

    @dr.syntax
    def _sample_emitter(self, scene, sampler, mei, medium, channel, active):
        """One emitter sample from a medium vertex: (its value × transmittance, the sample)."""
        active = mi.Bool(active)
        ds, emitter_val = scene.sample_emitter_direction(
            mei, sampler.next_2d(active), False, active
        )
        emitter_val[ds.pdf == 0.0] = 0.0
        active &= ds.pdf != 0.0
        medium = dr.select(active, medium, dr.zeros(mi.MediumPtr))
        ray = mei.spawn_ray_to(ds.p)
        max_dist = mi.Float(ray.maxt)
        total_dist = mi.Float(0.0)
        si = dr.zeros(mi.SurfaceInteraction3f)
        needs_intersection = mi.Bool(True)
        transmittance = mi.Spectrum(1.0)

        while active:
            remaining = max_dist - total_dist
            ray.maxt = remaining
            active &= remaining > 0.0
            needs_intersection &= active
            si[needs_intersection] = scene.ray_intersect(ray, needs_intersection)
            needs_intersection &= False

            active_medium = active & (medium != None)  # noqa: E711
            active_surface = active & ~active_medium
            if dr.hint(self.brick > 0, mode="scalar"):
                # the whole segment in the medium at once: ratio tracking over the bricks
                transmittance[active_medium] = transmittance * self._grid.ratio_track(
                    ray, dr.minimum(si.t, remaining), sampler, active_medium
                )
                escaped = mi.Bool(active_medium)
                active_medium &= False
                step_t = mi.Float(si.t)
            else:
                m = medium.sample_interaction(
                    ray, sampler.next_1d(active_medium), channel, active_medium
                )
                m.t[active_medium & (si.t < m.t)] = dr.inf
                escaped = active_medium & ~m.is_valid()
                active_medium &= m.is_valid()
                ray.o[active_medium] = m.p
                si.t[active_medium] = si.t - m.t
                transmittance[active_medium] = transmittance * m.sigma_n / m.combined_extinction
                step_t = dr.select(active_medium, m.t, si.t)

            active_surface |= escaped
            active_surface &= si.is_valid() & ~active_medium
            bsdf = si.bsdf(ray)
            transmittance[active_surface] = transmittance * bsdf.eval_null_transmission(
                si, active_surface
            )
            ray[active_surface] = si.spawn_ray(mi.Vector3f(ray.d))
            needs_intersection |= active_surface

            active &= (active_medium | active_surface) & dr.any(transmittance != 0.0)
            total_dist[active] = total_dist + step_t
            transition = active_surface & si.is_medium_transition()
            medium[transition] = si.target_medium(ray.d)

        return emitter_val * transmittance, ds

    def to_string(self):
        return (
            f"VolumePathTracer[max_depth={self.max_depth}, rr_depth={self.rr_depth}, "
            f"options={self.options}]"
        )
