"""``vl_volpath``: the project's own volumetric path tracer, a Mitsuba integrator on Dr.Jit.

A :class:`mitsuba.SamplingIntegrator` written in Python (primal only), registered as the
plugin ``vl_volpath``. With nothing imposed it computes what Mitsuba's C++ ``volpath``
computes for the project's scenes (one ``heterogeneous`` medium inside a ``null``-BSDF
``cube``; ``directional``, ``point`` or ``constant`` emitters):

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

Switches that impose one of the paper's assumptions at a time (properties of the plugin):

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
    (NEE and the emitter hit) use the pdf 1/4π actually used for the continuation. The sampler draws the same numbers in both settings, so with a delta light and
    ``max_depth=2`` (single scattering: only NEE contributes) the image is bit-identical to
    ``"exact"`` with the same seed.

``eye_indirect_sampling`` = ``"uniform"`` (default) | ``"phase"``
    Only with ``eye_indirect_phase="isotropic"``: how the depth-1 continuation is drawn.
    ``"phase"`` samples the true phase function and weights indirect light by (1/4π)/pdf
    (unbiased too; its weights reach (1+g)³/(1−g²) in the backward lobe). It exists to check
    the default estimator against a second one with the same expectation, and it can be the
    quieter of the two where the indirect light at the eye is itself forward-peaked (a
    back-lit HG 0.8 cube: 2.5× lower standard error at equal samples).

``majorant_brick`` = 0 (default: the medium's one global majorant, as ``volpath``) | B ≥ 1
    Local majorants (issue 14). At the scene's first render the integrator reads the σt grid
    of the scene's one ``heterogeneous`` medium (``mi.traverse``: ``sigma_t.data`` times
    ``scale``) and builds a grid of ⌈N/B⌉ bricks per axis holding, per brick of B³ voxels,
    the maximum σt over the brick's voxels dilated by one voxel (clamped at the edges), which
    bounds the trilinear + clamp field anywhere in the brick (:func:`brick_majorants`); the
    grid spans the medium's own box, probed with ``Medium.intersect_aabb`` (for the project's
    scenes the cube [−extent/2, extent/2]). Nothing goes through the scene dict, so any scene
    with one heterogeneous medium works; the grid is not rebuilt if the σt grid is changed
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
    trilinear weights. The sampler's numbers are then drawn in another order than ``volpath``'s: images agree
    within noise (tests/test_majorants.py), not sample for sample.

``majorant_transmittance`` = ``"ratio"`` (default) | ``"residual"``
    Only with ``majorant_brick``: ``"residual"`` is residual ratio tracking (Novák et al.
    2014) with a constant control per brick, σc = the brick's minimum over the same dilated
    voxels (a lower bound of σt there): e^{−σc ℓ} analytically over each stretch ℓ, and ratio
    tracking of σt − σc against μ − σc; a uniform brick costs no look-up. On the CT scenes it
    was no faster than ``"ratio"`` at equal noise (their bricks are rarely uniform).
"""

from __future__ import annotations

import math

from scenes.settings import REFERENCE

from .variant import choose as _choose_variant

NAME = "vl_volpath"
OPTIONS = {"eye_indirect_phase": ("exact", "isotropic"),
           "eye_indirect_sampling": ("uniform", "phase")}
# integer switches: name -> default (the default is left out of the filled-in options, so
# renders made before the switch existed keep their cache keys)
INT_OPTIONS = {"majorant_brick": 0}
# switches recorded only where they are not their default (the first value), likewise
SPARSE_OPTIONS = {"majorant_transmittance": ("ratio", "residual")}
MAX_BRICK = 256
#: The default reference integrator (``integrator="auto"``): ``vl_volpath`` tracking against
#: 8³-voxel brick majorants, on a JIT variant; Mitsuba's ``volpath`` on the scalar one.
DEFAULT_MAJORANT_BRICK = 8
INTEGRATORS = REFERENCE["integrator"].choices      # ("auto", "volpath", NAME)
_registered: set[str] = set()
_classes: dict[str, type] = {}


def check_options(options: dict | None) -> dict:
    """The switches with defaults filled in; raises ValueError on an unknown one.
    ``majorant_brick`` appears only where it is not 0 (0 = the medium's global majorant)."""
    out = {name: values[0] for name, values in OPTIONS.items()}
    for name, value in (options or {}).items():
        if name in INT_OPTIONS:
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_BRICK:
                raise ValueError(f"{NAME} option {name} must be an integer in [0, {MAX_BRICK}], "
                                 f"got {value!r}")
            if value != INT_OPTIONS[name]:
                out[name] = value
            continue
        values = OPTIONS.get(name) or SPARSE_OPTIONS.get(name)
        if values is None:
            known = ", ".join([*OPTIONS, *INT_OPTIONS, *SPARSE_OPTIONS])
            raise ValueError(f"unknown {NAME} option {name!r} (known: {known})")
        if value not in values:
            raise ValueError(f"{NAME} option {name} must be one of {', '.join(values)}, "
                             f"got {value!r}")
        if name in OPTIONS or value != values[0]:
            out[name] = value
    return out


def brick_majorants(sigma_t, brick: int, scale: float = 1.0, minimum: bool = False):
    """The majorant grid of a σt grid ``sigma_t`` (``[z, y, x]`` or ``[z, y, x, 1]``):
    :func:`scenes.sampling.brick_extremum` (the maximum, or the ``minimum``, over each brick
    dilated by one voxel, which bounds the trilinear field there) times ``scale``."""
    import numpy as np

    from scenes.sampling import brick_extremum

    d = np.asarray(sigma_t)
    return brick_extremum(d[..., 0] if d.ndim == 4 else d, brick, minimum) * scale


INV_FOUR_PI = 1.0 / (4.0 * math.pi)
RR_TRANSMITTANCE = 0.05   # ratio tracking with majorant_brick: roulette below this estimate
dr = mi = None  # bound by _make_class(): @dr.syntax code reads module globals, not closures


def mis_weight(pdf_a, pdf_b):
    a2, b2 = dr.square(pdf_a), dr.square(pdf_b)
    w = a2 / (a2 + b2)
    return dr.select(dr.isfinite(w), w, 0.0)


def _make_class():
    global dr, mi
    import drjit as dr
    import mitsuba as mi

    class VolumePathTracer(mi.SamplingIntegrator):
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
            opts = check_options({k: props.get(k) for k in (*OPTIONS, *INT_OPTIONS, *SPARSE_OPTIONS)
                                  if k in props})
            self.options = opts
            self.eye_isotropic = opts["eye_indirect_phase"] == "isotropic"
            self.eye_uniform = opts["eye_indirect_sampling"] == "uniform"
            self.brick = int(opts.get("majorant_brick", 0))
            self.residual = opts.get("majorant_transmittance", "ratio") == "residual"
            self._checked = False

        def _check_scene(self, scene):
            if self._checked:
                return
            for shape in scene.shapes():
                for medium in (shape.interior_medium(), shape.exterior_medium()):
                    if medium is None:
                        continue
                    if medium.is_homogeneous():
                        raise NotImplementedError(f"{NAME} tracks heterogeneous media only")
                    if medium.has_spectral_extinction():
                        raise NotImplementedError(f"{NAME} needs an achromatic sigma_t "
                                                  "(has_spectral_extinction=False)")
            if self.brick:
                self._build_majorants(scene)
            self._checked = True

        def _build_majorants(self, scene):
            """The brick majorant grid of the scene's one heterogeneous medium, read from its
            ``sigma_t`` grid (``mi.traverse``: ``sigma_t.data`` [z, y, x, 1], ``scale``) and
            placed in the medium's own box, probed with ``intersect_aabb`` from the centre of
            the shape that holds the medium (six axis rays)."""
            import numpy as np

            found = {}
            for shape in scene.shapes():
                for medium in (shape.interior_medium(), shape.exterior_medium()):
                    if medium is not None:
                        found.setdefault(id(medium), (medium, shape))
            if len(found) != 1:
                raise NotImplementedError(f"{NAME} majorant_brick needs exactly one medium, "
                                          f"found {len(found)}")
            (medium, shape), = found.values()
            params = mi.traverse(medium)
            sigma = np.array(params["sigma_t.data"], dtype=np.float64)
            scale = float(params["scale"]) if "scale" in params else 1.0
            bbox = shape.bbox()
            c = [0.5 * (bbox.min[i] + bbox.max[i]) for i in range(3)]
            dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                            dtype=np.float32)
            probe = mi.Ray3f(mi.Point3f(*[np.full(6, v, np.float32) for v in c]),
                             mi.Vector3f(*dirs.T))
            ok, _, maxt = medium.intersect_aabb(probe)
            maxt = np.array(maxt, dtype=np.float64)
            if not np.all(np.array(ok)) or not np.all(np.isfinite(maxt)):
                raise NotImplementedError(f"{NAME} majorant_brick: cannot find the medium's box")
            lo = np.array([c[0] - maxt[1], c[1] - maxt[3], c[2] - maxt[5]])
            hi = np.array([c[0] + maxt[0], c[1] + maxt[2], c[2] + maxt[4]])
            maj = brick_majorants(sigma, self.brick, scale)
            # float32 trilinear weights may overshoot a maximum by an ulp or so
            maj = np.where(maj > 0, maj * (1 + 1e-5), 0.0)
            # the residual ratio tracker's control: the brick minimum (a lower bound), shrunk
            # the same way so that σt − σc stays ≥ 0 and μ − σc bounds it
            if self.residual:
                ctl = brick_majorants(sigma, self.brick, scale, minimum=True) * (1 - 1e-5)
                self._ctl = mi.Float(ctl.astype(np.float32).ravel())
            nz, ny, nx = sigma.shape[:3]
            bz, by, bx = maj.shape
            self._maj = mi.Float(maj.astype(np.float32).ravel())
            self._nb = (bx, by, bz)
            self._lo = mi.ScalarPoint3f(*lo.tolist())
            self._hi = mi.ScalarPoint3f(*hi.tolist())
            # brick units per unit length along each axis
            self._to_brick = mi.ScalarVector3f(*(np.array([nx, ny, nz]) / (self.brick * (hi - lo))).tolist())
            self._medium = medium
            self._medium_ptr = mi.MediumPtr(medium)
            self.majorant_stats = {"bricks": [bx, by, bz], "empty": float(np.mean(maj == 0)),
                                   "global": float(maj.max()), "mean": float(maj.mean()),
                                   "box": [lo.tolist(), hi.tolist()]}

        def _dda_start(self, ray, tmax):
            """Amanatides & Woo set-up in brick units: (brick index, next crossing t per axis,
            t per brick per axis, step per axis, end of the walk). The walk ends at ``tmax``
            or where the ray leaves the medium's box, whichever comes first."""
            inv_d = dr.rcp(ray.d)
            t_lo, t_hi = (self._lo - ray.o) * inv_d, (self._hi - ray.o) * inv_d
            t_box = dr.min(dr.maximum(t_lo, t_hi))
            t_end = dr.minimum(tmax, t_box)
            t_end = dr.select(dr.isnan(t_end), 0.0, t_end)
            q0 = (ray.o - self._lo) * self._to_brick
            dq = ray.d * self._to_brick
            nb = mi.ScalarVector3i(*self._nb)
            idx = dr.clip(mi.Vector3i(dr.floor(q0)), 0, nb - 1)
            pos = dq > 0
            step = dr.select(pos, mi.Vector3i(1), mi.Vector3i(-1))
            inv = dr.rcp(dq)
            boundary = mi.Vector3f(idx) + dr.select(pos, mi.Vector3f(1.0), mi.Vector3f(0.0))
            nonzero = dq != 0
            t_next = dr.select(nonzero, (boundary - q0) * inv, mi.Vector3f(dr.inf))
            t_delta = dr.select(nonzero, dr.abs(inv), mi.Vector3f(dr.inf))
            return idx, t_next, t_delta, step, t_end

        def _majorant_at(self, idx, active, grid=None):
            nbx, nby, nbz = self._nb
            c = dr.clip(idx, 0, mi.ScalarVector3i(nbx - 1, nby - 1, nbz - 1))
            return dr.gather(mi.Float, self._maj if grid is None else grid,
                             c.x + nbx * (c.y + nby * c.z), active)

        def _sigma_t_at(self, ray, t, active):
            """σt of the medium at ray(t) (its heterogeneous medium's own evaluation)."""
            mei = dr.zeros(mi.MediumInteraction3f)
            mei.t = t
            mei.p = ray(t)
            mei.wi = -ray.d
            mei.sh_frame = mi.Frame3f(mei.wi)
            mei.time = ray.time
            mei.wavelengths = ray.wavelengths
            _, _, sigma_t = self._medium.get_scattering_coefficients(mei, active)
            return sigma_t[0]

        @staticmethod
        def _dda_advance(idx, t_next, t_delta, step, adv):
            """One DDA step across the nearest brick face on the lanes ``adv``."""
            ax = adv & (t_next.x <= t_next.y) & (t_next.x <= t_next.z)
            ay = adv & ~ax & (t_next.y <= t_next.z)
            az = adv & ~ax & ~ay
            idx = mi.Vector3i(dr.select(ax, idx.x + step.x, idx.x), dr.select(ay, idx.y + step.y, idx.y),
                              dr.select(az, idx.z + step.z, idx.z))
            t_next = mi.Vector3f(dr.select(ax, t_next.x + t_delta.x, t_next.x),
                                 dr.select(ay, t_next.y + t_delta.y, t_next.y),
                                 dr.select(az, t_next.z + t_delta.z, t_next.z))
            return idx, t_next

        @dr.syntax
        def _delta_track(self, ray, tmax, sampler, active):
            """Delta tracking over the brick majorants from ray(0) to ``tmax``: the distance to
            the first real collision, or inf where the ray gets through. In each brick the
            tentative collisions follow an exponential at the brick's majorant μ; crossing a
            face restarts it (memoryless); a tentative collision is real with probability
            σt(x)/μ (σt achromatic). Empty bricks (μ = 0) cost one step and no random number."""
            active = mi.Bool(active)
            idx, t_next, t_delta, step, t_end = self._dda_start(ray, tmax)
            t = mi.Float(0.0)
            t_hit = mi.Float(dr.inf)
            active &= t_end > 0.0
            while active:
                t_exit = dr.maximum(dr.minimum(dr.min(t_next), t_end), t)
                mu = self._majorant_at(idx, active)
                has = active & (mu > 0.0)
                t_c = t - dr.log(1.0 - sampler.next_1d(has)) / mu
                cand = has & (t_c < t_exit)
                sigma = self._sigma_t_at(ray, t_c, cand)
                real = cand & (sampler.next_1d(cand) * mu < sigma)
                t_hit[real] = t_c
                t[cand] = t_c
                active &= ~real
                adv = active & ~cand
                t[adv] = t_exit
                active &= ~(adv & (t_exit >= t_end))
                adv &= active
                idx, t_next = self._dda_advance(idx, t_next, t_delta, step, adv)
            return t_hit

        @dr.syntax
        def _ratio_track(self, ray, tmax, sampler, active):
            """Ratio tracking over the brick majorants from ray(0) to ``tmax``: the
            transmittance estimate ∏(1 − σt(x)/μ) over the tentative collisions.

            Residual (Novák et al. 2014, default): in each brick a constant control σc (the
            brick's lower bound) is taken out analytically, e^{−σc ℓ} over the brick's
            chord ℓ, and only the residual σt − σc is ratio-tracked against μ − σc; a brick
            of uniform density then costs no look-up at all."""
            active = mi.Bool(active)
            idx, t_next, t_delta, step, t_end = self._dda_start(ray, tmax)
            t = mi.Float(0.0)
            tr = mi.Float(1.0)
            active &= t_end > 0.0
            residual = self.residual
            while active:
                t_exit = dr.maximum(dr.minimum(dr.min(t_next), t_end), t)
                mu = self._majorant_at(idx, active)
                ctl = mi.Float(0.0)
                if dr.hint(residual, mode="scalar"):
                    ctl = dr.minimum(self._majorant_at(idx, active, self._ctl), mu)
                mu_r = mu - ctl
                has = active & (mu_r > 0.0)
                t_c = t - dr.log(1.0 - sampler.next_1d(has)) / mu_r
                cand = has & (t_c < t_exit)
                sigma = self._sigma_t_at(ray, t_c, cand)
                tr[cand] = tr * dr.maximum(1.0 - (sigma - ctl) / mu_r, 0.0)
                t_new = dr.select(cand, t_c, t_exit)
                if dr.hint(residual, mode="scalar"):
                    # the control's share of the stretch just travelled: e^{−σc Δt}
                    tr[active] = tr * dr.exp(-ctl * (t_new - t))
                t[active] = t_new
                # Russian roulette on small estimates: go on with probability tr/τ at weight τ
                roulette = cand & (tr < RR_TRANSMITTANCE)
                survive = sampler.next_1d(roulette) * RR_TRANSMITTANCE < tr
                tr[roulette] = dr.select(survive, RR_TRANSMITTANCE, 0.0)
                active &= ~(cand & (tr <= 0.0))
                adv = active & ~cand
                active &= ~(adv & (t_exit >= t_end))
                adv &= active
                idx, t_next = self._dda_advance(idx, t_next, t_delta, step, adv)
            return tr

        def _grid_interaction(self, ray, t, active):
            """The medium interaction at ray(t), as the medium's sample_interaction fills it."""
            mei = dr.zeros(mi.MediumInteraction3f)
            valid = active & dr.isfinite(t)
            mei.t = dr.select(valid, t, dr.inf)
            mei.p = ray(t)
            mei.wi = -ray.d
            mei.sh_frame = mi.Frame3f(mei.wi)
            mei.time = ray.time
            mei.wavelengths = ray.wavelengths
            mei.medium = dr.select(valid, self._medium_ptr, dr.zeros(mi.MediumPtr))
            sigma_s, sigma_n, sigma_t = self._medium.get_scattering_coefficients(mei, valid)
            mei.sigma_s, mei.sigma_t = sigma_s, sigma_t
            mei.sigma_n = mi.Spectrum(0.0)
            mei.combined_extinction = sigma_t
            return mei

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
            direct_scale = mi.Spectrum(1.0)    # p(θ)/(1/4π) of the depth-1 continuation (isotropic)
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
                    t_hit = self._delta_track(ray, si.t, sampler, active_medium)
                    mei = self._grid_interaction(ray, t_hit, active_medium)
                    escaped_medium = active_medium & ~mei.is_valid()
                    active_medium &= mei.is_valid()
                    act_scatter = mi.Bool(active_medium)
                else:
                    mei = medium.sample_interaction(ray, sampler.next_1d(active_medium), channel,
                                                    active_medium)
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
                    mei.sigma_t > 0, mei.sigma_s / dr.maximum(mei.sigma_t, 1e-30), 0.0)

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
                    ds.pdf, dr.select(ds.delta, 0.0, phase_pdf))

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
                emitter_pdf = scene.pdf_emitter_direction(last_scatter_event, ds_hit,
                                                          active_e & ~count_direct)
                weight = dr.select(count_direct, 1.0,
                                   mis_weight(last_scatter_direction_pdf, emitter_pdf))
                if dr.hint(eye_iso, mode="scalar"):
                    weight *= dr.select(depth == 1, direct_scale, 1.0)
                L[active_e] = L + throughput * weight * emitter.eval(si, active_e)

                active_surface &= si.is_valid()
                bsdf = si.bsdf(ray)
                bs, bsdf_weight = bsdf.sample(bsdf_ctx, si, sampler.next_1d(active_surface),
                                              sampler.next_2d(active_surface), active_surface)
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

        @dr.syntax
        def _sample_emitter(self, scene, sampler, mei, medium, channel, active):
            """One emitter sample from a medium vertex and its transmittance by ratio tracking."""
            active = mi.Bool(active)
            ds, emitter_val = scene.sample_emitter_direction(mei, sampler.next_2d(active), False,
                                                             active)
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
                    transmittance[active_medium] = transmittance * self._ratio_track(
                        ray, dr.minimum(si.t, remaining), sampler, active_medium)
                    escaped = mi.Bool(active_medium)
                    active_medium &= False
                    step_t = mi.Float(si.t)
                else:
                    m = medium.sample_interaction(ray, sampler.next_1d(active_medium), channel,
                                                  active_medium)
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
                    si, active_surface)
                ray[active_surface] = si.spawn_ray(mi.Vector3f(ray.d))
                needs_intersection |= active_surface

                active &= (active_medium | active_surface) & dr.any(transmittance != 0.0)
                total_dist[active] = total_dist + step_t
                transition = active_surface & si.is_medium_transition()
                medium[transition] = si.target_medium(ray.d)

            return emitter_val * transmittance, ds

        def to_string(self):
            return (f"VolumePathTracer[max_depth={self.max_depth}, rr_depth={self.rr_depth}, "
                    f"options={self.options}]")

    return VolumePathTracer


def register() -> type:
    """Register ``vl_volpath`` for the current Mitsuba variant (choosing one if none is set);
    returns the integrator class of that variant. Idempotent."""
    _choose_variant()
    import mitsuba as mi

    variant = mi.variant()
    if variant not in _classes:
        _classes[variant] = _make_class()
    if variant not in _registered:
        cls = _classes[variant]
        mi.register_integrator(NAME, lambda props: cls(props))
        _registered.add(variant)
    return _classes[variant]


def resolve(name: str, options: dict | None, variant: str) -> tuple[str, dict | None, str]:
    """``(integrator, options, why)`` that will run for a requested ``name``: ``"auto"`` is
    ``vl_volpath`` with ``majorant_brick`` = :data:`DEFAULT_MAJORANT_BRICK` (unless the
    options set it) on a JIT variant, and ``volpath`` on a scalar one; other names as given."""
    if name not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {name!r}")
    if name != "auto":
        return name, options, "requested"
    if variant.startswith("scalar"):
        if options:
            raise ValueError(f"integrator_options need {NAME}, which needs a JIT variant (not {variant})")
        return "volpath", None, f"auto: {variant} cannot run {NAME}"
    return NAME, {"majorant_brick": DEFAULT_MAJORANT_BRICK, **(options or {})}, \
        f"auto: {NAME} with {DEFAULT_MAJORANT_BRICK}³ brick majorants on {variant}"


def integrator_dict(name: str, max_depth: int, rr_depth: int, options: dict | None = None) -> dict:
    """The Mitsuba integrator dict for ``volpath`` or ``vl_volpath`` (with its switches)."""
    if name == "volpath":
        if options:
            raise ValueError("integrator_options need integrator='vl_volpath'")
        return {"type": "volpath", "max_depth": max_depth, "rr_depth": rr_depth,
                "hide_emitters": False}
    if name == NAME:
        import mitsuba as mi

        if mi.variant() is None or mi.variant().startswith("scalar"):
            raise ValueError(f"{NAME} needs a JIT variant (llvm_ad_rgb or cuda_ad_rgb), "
                             f"not {mi.variant()}")
        register()
        return {"type": NAME, "max_depth": max_depth, "rr_depth": rr_depth,
                "hide_emitters": False, **check_options(options)}
    raise ValueError(f"integrator must be 'volpath' or '{NAME}', got {name!r}")
