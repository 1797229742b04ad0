"""Local majorants for ``vl_volpath``: a brick grid over the medium and the trackers on it.

A :class:`BrickGrid` holds, per brick of B³ voxels of the medium's σt grid, the maximum σt
over the brick dilated by one voxel (:func:`reference.integrators.brick_majorants`), and for
residual ratio tracking the minimum likewise. Both trackers walk the bricks along a ray with
a 3D DDA (Amanatides & Woo 1987): in each brick the tentative collisions follow an
exponential at that brick's majorant μ, and crossing a face restarts it (memoryless); an
empty brick (μ = 0) costs one DDA step and no random number.

Imports Dr.Jit and Mitsuba at module level: import it only once a variant is chosen.

References
----------
Amanatides, J. and Woo, A. 1987. A fast voxel traversal algorithm for ray tracing.
Eurographics.
Novák, J., Selle, A. and Jarosz, W. 2014. Residual ratio tracking for estimating
attenuation in participating media. ACM TOG 33(6).
Kutz, P., Habel, R., Li, Y. K. and Novák, J. 2017. Spectral and decomposition tracking for
rendering heterogeneous volumes. ACM TOG 36(4).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from . import NAME, brick_majorants

#: Ratio tracking with brick majorants: Russian roulette below this transmittance estimate.
RR_TRANSMITTANCE = 0.05
#: Non-zero majorants are raised (and controls lowered) by this relative margin against
#: float32 rounding of the trilinear weights, which may overshoot a maximum by an ulp or so.
MARGIN = 1e-5
_AXES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float32
)


def find_medium(scene) -> tuple:
    """``(medium, shape)``: the scene's one medium and the first shape that bounds it;
    NotImplementedError unless there is exactly one."""
    found = {}
    for shape in scene.shapes():
        for medium in (shape.interior_medium(), shape.exterior_medium()):
            if medium is not None:
                found.setdefault(id(medium), (medium, shape))
    if len(found) != 1:
        raise NotImplementedError(
            f"{NAME} majorant_brick needs exactly one medium, found {len(found)}"
        )
    ((medium, shape),) = found.values()
    return medium, shape


def medium_box(medium, shape) -> tuple[np.ndarray, np.ndarray]:
    """The medium's own box ``(lo, hi)`` in world units, probed with ``intersect_aabb``
    from the centre of ``shape`` (six axis rays)."""
    bbox = shape.bbox()
    c = [0.5 * (bbox.min[i] + bbox.max[i]) for i in range(3)]
    probe = mi.Ray3f(mi.Point3f(*[np.full(6, v, np.float32) for v in c]), mi.Vector3f(*_AXES.T))
    ok, _, maxt = medium.intersect_aabb(probe)
    maxt = np.array(maxt, dtype=np.float64)
    if not np.all(np.array(ok)) or not np.all(np.isfinite(maxt)):
        raise NotImplementedError(f"{NAME} majorant_brick: cannot find the medium's box")
    lo = np.array([c[0] - maxt[1], c[1] - maxt[3], c[2] - maxt[5]])
    hi = np.array([c[0] + maxt[0], c[1] + maxt[2], c[2] + maxt[4]])
    return lo, hi


class BrickGrid:
    """Brick majorants of one heterogeneous medium, and delta / ratio tracking over them.

    Parameters
    ----------
    medium : mitsuba.Medium
        The scene's one ``heterogeneous`` medium (σt achromatic).
    shape : mitsuba.Shape
        A shape bounding it (its bbox centre starts the box probe, :func:`medium_box`).
    brick : int
        Brick edge B in voxels of the medium's σt grid.
    residual : bool
        Also build the per-brick control σc (the dilated minimum) for residual ratio
        tracking (Novák et al. 2014).

    Notes
    -----
    The σt grid is read once (``mi.traverse``: ``sigma_t.data`` ``[z, y, x, 1]`` times
    ``scale``); the grid is not rebuilt if it is changed through ``mi.traverse`` afterwards.
    """

    def __init__(self, medium, shape, brick: int, residual: bool):
        params = mi.traverse(medium)
        sigma = np.array(params["sigma_t.data"], dtype=np.float64)
        scale = float(params["scale"]) if "scale" in params else 1.0
        lo, hi = medium_box(medium, shape)
        maj = brick_majorants(sigma, brick, scale)
        maj = np.where(maj > 0, maj * (1 + MARGIN), 0.0)
        # the control is shrunk the same way so that σt − σc stays ≥ 0 and μ − σc bounds it
        self.ctl = None
        if residual:
            ctl = brick_majorants(sigma, brick, scale, minimum=True) * (1 - MARGIN)
            self.ctl = mi.Float(ctl.astype(np.float32).ravel())
        self.residual = residual
        nz, ny, nx = sigma.shape[:3]
        bz, by, bx = maj.shape
        self.maj = mi.Float(maj.astype(np.float32).ravel())
        self.nb = (bx, by, bz)
        self.lo = mi.ScalarPoint3f(*lo.tolist())
        self.hi = mi.ScalarPoint3f(*hi.tolist())
        # brick units per unit length along each axis
        self.to_brick = mi.ScalarVector3f(*(np.array([nx, ny, nz]) / (brick * (hi - lo))).tolist())
        self.medium = medium
        self.medium_ptr = mi.MediumPtr(medium)
        self.stats = {
            "bricks": [bx, by, bz],
            "empty": float(np.mean(maj == 0)),
            "global": float(maj.max()),
            "mean": float(maj.mean()),
            "box": [lo.tolist(), hi.tolist()],
        }

    @classmethod
    def of_scene(cls, scene, brick: int, residual: bool) -> BrickGrid:
        """The grid of ``scene``'s one medium (:func:`find_medium`)."""
        medium, shape = find_medium(scene)
        return cls(medium, shape, brick, residual)

    def dda_start(self, ray, tmax):
        """Amanatides & Woo set-up in brick units: (brick index, next crossing t per axis,
        t per brick per axis, step per axis, end of the walk). The walk ends at ``tmax``
        or where the ray leaves the medium's box, whichever comes first."""
        inv_d = dr.rcp(ray.d)
        t_lo, t_hi = (self.lo - ray.o) * inv_d, (self.hi - ray.o) * inv_d
        t_box = dr.min(dr.maximum(t_lo, t_hi))
        t_end = dr.minimum(tmax, t_box)
        t_end = dr.select(dr.isnan(t_end), 0.0, t_end)
        q0 = (ray.o - self.lo) * self.to_brick
        dq = ray.d * self.to_brick
        nb = mi.ScalarVector3i(*self.nb)
        idx = dr.clip(mi.Vector3i(dr.floor(q0)), 0, nb - 1)
        pos = dq > 0
        step = dr.select(pos, mi.Vector3i(1), mi.Vector3i(-1))
        inv = dr.rcp(dq)
        boundary = mi.Vector3f(idx) + dr.select(pos, mi.Vector3f(1.0), mi.Vector3f(0.0))
        nonzero = dq != 0
        t_next = dr.select(nonzero, (boundary - q0) * inv, mi.Vector3f(dr.inf))
        t_delta = dr.select(nonzero, dr.abs(inv), mi.Vector3f(dr.inf))
        return idx, t_next, t_delta, step, t_end

    def majorant_at(self, idx, active, grid=None):
        """The majorant (or, with ``grid=self.ctl``, the control) of brick ``idx``."""
        nbx, nby, nbz = self.nb
        c = dr.clip(idx, 0, mi.ScalarVector3i(nbx - 1, nby - 1, nbz - 1))
        return dr.gather(
            mi.Float, self.maj if grid is None else grid, c.x + nbx * (c.y + nby * c.z), active
        )

    def _interaction(self, ray, t):
        mei = dr.zeros(mi.MediumInteraction3f)
        mei.t = t
        mei.p = ray(t)
        mei.wi = -ray.d
        mei.sh_frame = mi.Frame3f(mei.wi)
        mei.time = ray.time
        mei.wavelengths = ray.wavelengths
        return mei

    def sigma_t_at(self, ray, t, active):
        """σt of the medium at ray(t) (its heterogeneous medium's own evaluation)."""
        mei = self._interaction(ray, t)
        _, _, sigma_t = self.medium.get_scattering_coefficients(mei, active)
        return sigma_t[0]

    def interaction(self, ray, t, active):
        """The medium interaction at ray(t), as the medium's ``sample_interaction`` fills
        it (a real collision: ``sigma_n`` 0); invalid where ``t`` is not finite."""
        valid = active & dr.isfinite(t)
        mei = self._interaction(ray, t)
        mei.t = dr.select(valid, t, dr.inf)
        mei.medium = dr.select(valid, self.medium_ptr, dr.zeros(mi.MediumPtr))
        sigma_s, sigma_n, sigma_t = self.medium.get_scattering_coefficients(mei, valid)
        mei.sigma_s, mei.sigma_t = sigma_s, sigma_t
        mei.sigma_n = mi.Spectrum(0.0)
        mei.combined_extinction = sigma_t
        return mei

    @staticmethod
    def dda_advance(idx, t_next, t_delta, step, adv):
        """One DDA step across the nearest brick face on the lanes ``adv``."""
        ax = adv & (t_next.x <= t_next.y) & (t_next.x <= t_next.z)
        ay = adv & ~ax & (t_next.y <= t_next.z)
        az = adv & ~ax & ~ay
        idx = mi.Vector3i(
            dr.select(ax, idx.x + step.x, idx.x),
            dr.select(ay, idx.y + step.y, idx.y),
            dr.select(az, idx.z + step.z, idx.z),
        )
        t_next = mi.Vector3f(
            dr.select(ax, t_next.x + t_delta.x, t_next.x),
            dr.select(ay, t_next.y + t_delta.y, t_next.y),
            dr.select(az, t_next.z + t_delta.z, t_next.z),
        )
        return idx, t_next

    @dr.syntax
    def delta_track(self, ray, tmax, sampler, active):
        """Delta tracking over the brick majorants from ray(0) to ``tmax``: the distance to
        the first real collision, or inf where the ray gets through. A tentative collision
        is real with probability σt(x)/μ (σt achromatic)."""
        active = mi.Bool(active)
        idx, t_next, t_delta, step, t_end = self.dda_start(ray, tmax)
        t = mi.Float(0.0)
        t_hit = mi.Float(dr.inf)
        active &= t_end > 0.0
        while active:
            t_exit = dr.maximum(dr.minimum(dr.min(t_next), t_end), t)
            mu = self.majorant_at(idx, active)
            has = active & (mu > 0.0)
            t_c = t - dr.log(1.0 - sampler.next_1d(has)) / mu
            cand = has & (t_c < t_exit)
            sigma = self.sigma_t_at(ray, t_c, cand)
            real = cand & (sampler.next_1d(cand) * mu < sigma)
            t_hit[real] = t_c
            t[cand] = t_c
            active &= ~real
            adv = active & ~cand
            t[adv] = t_exit
            active &= ~(adv & (t_exit >= t_end))
            adv &= active
            idx, t_next = self.dda_advance(idx, t_next, t_delta, step, adv)
        return t_hit

    @dr.syntax
    def ratio_track(self, ray, tmax, sampler, active):
        """Ratio tracking over the brick majorants from ray(0) to ``tmax``: the
        transmittance estimate ∏(1 − σt(x)/μ) over the tentative collisions, with Russian
        roulette once it falls below :data:`RR_TRANSMITTANCE` (unbiased).

        With the grid's ``residual`` switch (not the default): residual ratio tracking
        (Novák et al. 2014) — in each brick a constant control σc (the brick's lower bound)
        is taken out analytically, e^{−σc ℓ} over each stretch ℓ, and only the residual
        σt − σc is ratio-tracked against μ − σc; a uniform brick costs no look-up."""
        active = mi.Bool(active)
        idx, t_next, t_delta, step, t_end = self.dda_start(ray, tmax)
        t = mi.Float(0.0)
        tr = mi.Float(1.0)
        active &= t_end > 0.0
        residual = self.residual
        while active:
            t_exit = dr.maximum(dr.minimum(dr.min(t_next), t_end), t)
            mu = self.majorant_at(idx, active)
            ctl = mi.Float(0.0)
            if dr.hint(residual, mode="scalar"):
                ctl = dr.minimum(self.majorant_at(idx, active, self.ctl), mu)
            mu_r = mu - ctl
            has = active & (mu_r > 0.0)
            t_c = t - dr.log(1.0 - sampler.next_1d(has)) / mu_r
            cand = has & (t_c < t_exit)
            sigma = self.sigma_t_at(ray, t_c, cand)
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
            idx, t_next = self.dda_advance(idx, t_next, t_delta, step, adv)
        return tr
