"""An independent numpy implementation of the discrete half-angle slicing algorithm.

It shares with the GLSL renderer only the *definitions* of the discretisation — the slice
axis and spacing (the README, "The approximation"), where the light buffer is placed
(``light_projection``'s
matrix: a parameter, not part of the model) — and the shared vocabulary (classification,
phase functions, trilinear sampling). Everything else is recomputed here per pixel and per
texel from first principles: eye rays from the camera parameters, ray–plane intersections,
the light-buffer texel ↔ plane mapping, bilinear light-buffer lookups, the blur's Vogel taps,
opacities, and compositing. Tiny volumes and images only.

The indirect models (``indirect_model``) are written here from their definitions (the
README, "Indirect models"): ``paper`` carries a blurred transmittance T_i (starting at 1)
attenuated by τᵢσt; ``scattered`` carries the scattered light S (starting at 0) to which each
slice adds what the direct beam lost to scattering, T_d (1 − e^{−σt Δ}) ϖ; ``octaves`` carries
transmittances T_1..T_3 (starting at 1) attenuated by bⁱσt, seen at the eye with weight aⁱ
(times ϖⁱ with ``octave_albedo``)
and a phase whose mean cosine is scaled by cⁱ (HG: g cⁱ; others: cⁱ p + (1 − cⁱ)/4π);
``forward`` is ``scattered`` whose S is attenuated by τᵢσt(1 − ϖḡ) (ḡ the phase's mean
cosine: the similarity-reduced extinction) and seen with the phase of mean cosine c¹ḡ;
``learned`` leaves the buffer's indirect channels alone and sees ``scenes.field.in_scattered``
(φ̃·HG(ê·ω_o; ḡA)) of ``scenes.field.field_grid`` sampled trilinearly at the sample (ḡ = 0
without the phase).
Without a light buffer, ``unlit`` emits ϖ E p(θ) per sample (the direct term without shadows)
and ``gradient`` multiplies that by Blinn-Phong on the gradient with S = 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from approx.geometry import Slicing, light_projection
from scenes import field as learned_field
from scenes.indirect import INDIRECT_MODELS, parameters
from scenes.perturb import displace
from scenes.sampling import sample_trilinear
from scenes.stencil import light_frame, propagation
from scenes.transfer import classify_values

INV_4PI = 1.0 / (4.0 * math.pi)
GOLDEN = math.pi * (3.0 - math.sqrt(5.0))


@dataclass(frozen=True)
class Oracle:
    """One indirect model, from its definition. ``start``: the indirect channels' value before
    the first slice. ``light(blurred, prev, sigma_t, dl, albedo, indirect, m)``: the channels
    (n, n, 3) after a slice, from the blurred previous channels, the previous buffer
    (n, n, 4; alpha = T_d), σt (n, n), Δ (n, n), the sample's albedo and τᵢ colour (n, n, 3).
    ``eye(channels, albedo, cos_theta, m)``: the indirect transport (H, W, 3) the observer adds
    to p(θ)T_d. ``m``: the settings (``m.indirect_scale``, …), ``m.phase_fn`` and
    ``m.scaled_phase(cos_theta, c)`` (the phase with its mean cosine scaled by c). ``light``
    None: the buffer carries no blurred term (no taps, no margin for their reach, the channels
    left as they start)."""

    light: Callable | None
    eye: Callable
    start: float = 1.0


#: indirect model name → its :class:`Oracle` (one per entry of scenes.indirect.INDIRECT_MODELS).
ORACLES: dict[str, Oracle] = {}


def _attenuated(blurred, sigma_t, dl, tau):
    return blurred * np.exp(-tau * (sigma_t * dl)[..., None])


def _scattered_light(blurred, prev, sigma_t, dl, albedo, tau):
    """S ← blur(S) e^{−τσtΔ} + what the direct beam lost to scattering, T_d (1 − e^{−σtΔ}) ϖ."""
    lost = prev[..., 3] * (1 - np.exp(-sigma_t * dl))
    return _attenuated(blurred, sigma_t, dl, tau) + lost[..., None] * albedo


def _paper_eye(channels, albedo, cos_theta, m):
    """Tᵢ/4π; with ``slab = "exact"`` through the slab's integral per channel, Tᵢ falling as
    e^{−τᵢσtΔ s} across the slab like the direct light (``indirect/paper.glsl``)."""
    seen = channels * INV_4PI
    if m.slab != "exact":
        return seen
    tau = m.indirect_scale * m.indirect * m.tau_light[..., None]
    tau_eye = np.broadcast_to(m.tau_eye[..., None], tau.shape)
    return seen * slab_direct(tau_eye, tau, m.back)


ORACLES["paper"] = Oracle(
    light=lambda blurred, prev, sigma_t, dl, albedo, indirect, m: _attenuated(
        blurred, sigma_t, dl, m.indirect_scale * indirect
    ),
    eye=_paper_eye,
)
ORACLES["scattered"] = Oracle(
    light=lambda blurred, prev, sigma_t, dl, albedo, indirect, m: _scattered_light(
        blurred, prev, sigma_t, dl, albedo, m.indirect_scale * indirect
    ),
    eye=lambda channels, albedo, cos_theta, m: channels * INV_4PI,
    start=0.0,
)
ORACLES["forward"] = Oracle(
    light=lambda blurred, prev, sigma_t, dl, albedo, indirect, m: _scattered_light(
        blurred,
        prev,
        sigma_t,
        dl,
        albedo,
        m.indirect_scale * indirect * (1 - albedo * m.phase_fn.mean_cosine()),
    ),
    eye=lambda channels, albedo, cos_theta, m: (
        channels * m.scaled_phase(cos_theta, m.octave_c)[..., None]
    ),
    start=0.0,
)


def _octaves_eye(channels, albedo, cos_theta, m):
    out = 0.0
    for i in range(1, m.octaves):
        p_i = m.scaled_phase(cos_theta, m.octave_c**i)
        weight = (m.octave_a**i * p_i * channels[..., i - 1])[..., None]
        out = out + weight * (albedo**i if m.octave_albedo else 1.0)
    return out


ORACLES["octaves"] = Oracle(
    light=lambda blurred, prev, sigma_t, dl, albedo, indirect, m: _attenuated(
        blurred, sigma_t, dl, m.octave_b ** np.arange(1, 4)
    ),
    eye=_octaves_eye,
)


def _learned_eye(channels, albedo, cos_theta, m):
    """In-scattering from the learned field (scenes/field.py's numpy field, sampled
    trilinearly where the sample is): the HG-lobe closure ``scenes.field.in_scattered``."""
    if getattr(m, "field", None) is None:
        scene = m.scene
        grids = classify_values(scene.values, scene.transfer, scene.medium.density_scale)
        net = learned_field.load_network(m.learned_weights)
        g = scene.medium.phase.mean_cosine()
        m.field = learned_field.field_grid(
            grids.sigma_t,
            grids.albedo,
            g,
            scene.volume.extent,
            scene.light,
            net,
            m.field_resolution,
        )
    # (H, W, channel) and (H, W, channel, light-frame component), interpolated as log φ̃, Ẽ/φ̃
    phi, e = learned_field.sample_field(*m.field, m.tc)
    l = propagation(m.scene.light, m.world)
    t1, t2 = light_frame(l)
    dots = np.stack([np.sum(d * m.to_eye, -1) for d in (l, t1, t2)], -1)
    g = m.phase_fn.mean_cosine() if m.use_phase else 0.0
    e_dot = np.sum(e * dots[..., None, :], -1)
    return learned_field.in_scattered(phi, e_dot, np.linalg.norm(e, axis=-1), g)


#: learned: the light buffer carries the direct light only (no blur: its channels stay as they
#: start); the field does the rest.
ORACLES["learned"] = Oracle(light=None, eye=_learned_eye)


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def eye_rays(camera):
    """Ray origins and directions (H, W, 3) through pixel centres; row 0 is the top."""
    w, h = camera.resolution
    f = _unit(np.subtract(camera.target, camera.origin))
    r = _unit(np.cross(f, camera.up))
    u = np.cross(r, f)
    x = ((np.arange(w) + 0.5) / w) * 2 - 1
    y = 1 - ((np.arange(h) + 0.5) / h) * 2
    X, Y = np.meshgrid(x, y)
    aspect = w / h
    eye = np.asarray(camera.origin, dtype=np.float64)
    if camera.type == "perspective":
        t = math.tan(math.radians(camera.fov) / 2)
        d = f + (X * t * aspect)[..., None] * r + (Y * t)[..., None] * u
        return np.broadcast_to(eye, d.shape), _unit(d)
    o = (
        eye
        + (X * camera.height * aspect / 2)[..., None] * r
        + (Y * camera.height / 2)[..., None] * u
    )
    return o, np.broadcast_to(f, o.shape)


def bilinear(buffer, uv):
    """GL_LINEAR + CLAMP_TO_EDGE lookup of ``buffer[row, col, c]`` (row 0 = v near 0)."""
    n = buffer.shape[0]
    cx = np.clip(uv[..., 0] * n - 0.5, 0, n - 1)
    cy = np.clip(uv[..., 1] * n - 0.5, 0, n - 1)
    x0 = np.minimum(np.floor(cx).astype(int), n - 2)
    y0 = np.minimum(np.floor(cy).astype(int), n - 2)
    fx, fy = (cx - x0)[..., None], (cy - y0)[..., None]
    return (buffer[y0, x0] * (1 - fx) + buffer[y0, x0 + 1] * fx) * (1 - fy) + (
        buffer[y0 + 1, x0] * (1 - fx) + buffer[y0 + 1, x0 + 1] * fx
    ) * fy


def slab_direct(tau_eye, tau_light, back):
    """A slab's single scattering over α T_front (``slab = "exact"``): the slab between two
    planes, light entering at its light-side plane, the eye there too (under) or at the other
    plane (over, ``back``); s the fraction crossed from the light side,
    τ_e ∫₀¹ e^{−τ_l s} e^{−τ_e s} ds (under) or τ_e ∫₀¹ e^{−τ_l s} e^{−τ_e (1 − s)} ds (over),
    over α = 1 − e^{−τ_e} (1 where τ_e = 0)."""
    tau_eye = np.asarray(tau_eye, dtype=np.float64)
    tau_light = np.broadcast_to(tau_light, tau_eye.shape).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = -np.expm1(-tau_eye)
        if back:
            diff = tau_eye - tau_light
            exact = tau_eye * (np.exp(-tau_light) - np.exp(-tau_eye)) / diff
            equal = tau_eye * np.exp(-tau_eye)
            integral = np.where(np.abs(diff) > 1e-9, exact, equal)
        else:
            total = tau_eye + tau_light
            integral = tau_eye * -np.expm1(-total) / total
        return np.where(tau_eye > 0, integral / alpha, 1.0)


def render(
    scene,
    mode="full",
    slices=8,
    opacity="physical",
    slab="exact",
    light_resolution=16,
    blur_taps=4,
    blur_radius=0.25,
    phase=True,
    classification=None,
    perturb=0.0,
    perturb_frequency=4.0,
    perturb_seed=0,
    half_angle="auto",
    surface=True,
    blinn_phong=(0.1, 0.9, 0.3, 32.0),
    indirect_model="paper",
    **model_settings,
):
    """The image (H, W, 3) the slicing algorithm gives; ``model_settings``: the indirect
    models' settings (scenes.indirect.parameters(), their defaults where not given)."""
    unknown = set(model_settings) - set(parameters())
    if unknown:
        raise TypeError(f"unknown settings {sorted(unknown)}")
    oracle = ORACLES[indirect_model]
    assert indirect_model in INDIRECT_MODELS
    extent = np.asarray(scene.volume.extent, dtype=np.float64)
    half_extent = 0.5 * extent
    values = scene.values
    classification = classification or scene.transfer.classification
    grids = classify_values(values, scene.transfer, 1.0)  # extinction, unscaled
    density = scene.medium.density_scale
    phase_fn = scene.medium.phase
    light = scene.light

    def volume_coord(world):
        tc = world / extent + 0.5
        return displace(tc, perturb, perturb_frequency, perturb_seed) if perturb > 0 else tc

    def properties(tc):
        """(albedo (…, 3), extinction, indirect (…, 3)) at volume coordinates."""
        if classification == "pre":
            return (
                sample_trilinear(grids.albedo, tc),
                sample_trilinear(grids.sigma_t, tc),
                sample_trilinear(grids.indirect, tc),
            )
        props = scene.transfer.evaluate(sample_trilinear(values, tc))
        return props["albedo"], props["extinction"], props["indirect"]

    unlit = ("transmittance", "unlit", "gradient")  # no light buffer
    shaded = mode == "gradient" or (
        surface and any(p.surface > 0 for p in scene.transfer.points) and mode not in unlit
    )
    if shaded:
        # central differences with clamped neighbours, per world unit (as classify.comp)
        voxel = extent / np.array(values.shape[::-1], dtype=np.float64)  # (x, y, z) sizes
        gradient = np.zeros(values.shape + (3,))
        for c, axis in enumerate((2, 1, 0)):
            n = values.shape[axis]
            up = np.take(values, np.minimum(np.arange(n) + 1, n - 1), axis=axis)
            down = np.take(values, np.maximum(np.arange(n) - 1, 0), axis=axis)
            gradient[..., c] = (up - down) / (2 * voxel[c])

    def shading(tc, to_light, to_eye):
        """(1 − S) + S · Blinn-Phong(gradient); gradient mode: S = 1."""
        if mode == "gradient":
            S = 1.0
        elif classification == "pre":
            S = sample_trilinear(grids.surface, tc)
        else:
            S = scene.transfer.evaluate(sample_trilinear(values, tc))["surface"]
        g = sample_trilinear(gradient, tc)
        m = np.linalg.norm(g, axis=-1, keepdims=True)
        n = -g / np.maximum(m, 1e-30)
        n = np.where(np.sum(n * to_eye, -1, keepdims=True) < 0, -n, n)
        half = _unit(to_light + to_eye)
        ka, kd, ks, shininess = blinn_phong
        f = (
            ka
            + kd * np.maximum(np.sum(n * to_light, -1), 0)
            + ks * np.maximum(np.sum(n * half, -1), 0) ** shininess
        )
        f = np.where(m[..., 0] < 1e-6, 1.0, f)
        return (1 - S) + S * f

    def inside(world):
        return np.all(np.abs(world) <= half_extent, axis=-1)

    def light_dir(world):
        if light.type == "directional":
            return np.broadcast_to(_unit(light.direction), world.shape)
        return _unit(world - np.asarray(light.position))

    def irradiance(world):
        if light.type == "directional":
            return np.broadcast_to(np.asarray(light.irradiance, float), world.shape)
        r = world - np.asarray(light.position)
        return np.asarray(light.intensity, float) / np.sum(r * r, axis=-1, keepdims=True)

    # Slice axis and spacing: the definitions in the README ("The approximation").
    cam = scene.camera
    centre_view = (
        _unit(np.subtract(cam.target, cam.origin))
        if cam.type == "orthographic"
        else _unit(-np.asarray(cam.origin, dtype=float))
    )
    lit = mode not in unlit
    lc = (
        _unit(light.direction)
        if light.type == "directional"
        else _unit(-np.asarray(light.position, float))
    )
    back = lit and (float(centre_view @ lc) < 0 if half_angle == "auto" else half_angle == "back")
    h = centre_view if not lit else _unit(lc - centre_view if back else lc + centre_view)
    corners = (
        np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half_extent
    )
    s_min, s_max = (corners @ h).min(), (corners @ h).max()
    d = (s_max - s_min) / slices

    origins, dirs = eye_rays(cam)
    H, W = cam.resolution[1], cam.resolution[0]
    colour = np.zeros((H, W, 3))
    alpha_acc = np.zeros((H, W))

    n = light_resolution
    if lit:
        proj = light_projection(
            light,
            extent,
            Slicing(h, back, s_min, d, slices),
            (blur_radius if oracle.light is not None else 0.0) / math.sqrt(slices),
            n,
        )
        m = proj.matrix
        # (indirect channels, T_d), row = texel y. paper: T_i.rgb; scattered: S.rgb;
        # octaves: (T_1, T_2, T_3)
        buffer = np.ones((n, n, 4))
        buffer[..., :3] = oracle.start
        ty, tx = np.meshgrid(
            (np.arange(n) + 0.5) / n * 2 - 1, (np.arange(n) + 0.5) / n * 2 - 1, indexing="ij"
        )

    def scaled_phase(cos_theta, c):
        """The phase with its mean cosine scaled by c (HG: eccentricity g c)."""
        if not phase:
            return np.full(cos_theta.shape, INV_4PI)
        if phase_fn.type == "hg":
            gc = phase_fn.g * c
            return (1 - gc * gc) * INV_4PI / (1 + gc * gc - 2 * gc * cos_theta) ** 1.5
        return c * phase_fn(cos_theta) + (1 - c) * INV_4PI

    model = SimpleNamespace(
        **{**{k: f.default for k, f in parameters().items()}, **model_settings},
        phase_fn=phase_fn,
        scaled_phase=scaled_phase,
        scene=scene,
        use_phase=phase,
    )

    for k in range(slices):
        s = s_min + (k + 0.5) * d
        # ---- observer update
        cos_v = dirs @ h
        t = (s - np.sum(origins * h, axis=-1)) / cos_v
        p = origins + t[..., None] * dirs
        ok = inside(p) & (t > 0)
        tc = volume_coord(p)
        albedo, ext, indirect_colour = properties(tc)
        sigma_t = density * ext
        ds = d / np.abs(cos_v) if opacity == "physical" else d
        alpha = 1 - np.exp(-sigma_t * ds)
        if mode == "transmittance":
            c = np.zeros((H, W, 3))
        else:
            E = irradiance(p)
            cos_theta = np.sum(light_dir(p) * -dirs, axis=-1)
            pv = phase_fn(cos_theta) if phase else np.full((H, W), INV_4PI)
            if mode in ("unlit", "gradient"):  # the direct term without shadows
                c = alpha[..., None] * albedo * E * pv[..., None]
            else:
                clip = np.c_[p.reshape(-1, 3), np.ones(H * W)] @ m.T
                uv = (clip[:, :2] / clip[:, 3:4]) * 0.5 + 0.5
                lb = bilinear(buffer, uv).reshape(H, W, 4)
                transport = np.zeros((H, W, 3))
                cos_l = np.abs(np.sum(light_dir(p) * h, axis=-1))
                dl = d / cos_l if opacity == "physical" else d
                if mode in ("full", "direct"):
                    weight = slab_direct(sigma_t * ds, sigma_t * dl, back) if slab == "exact" else 1
                    transport += (pv * lb[..., 3] * weight)[..., None]
                if mode in ("full", "indirect"):
                    model.world, model.tc, model.to_eye = p, tc, -dirs  # where the sample is
                    model.tau_eye, model.tau_light = sigma_t * ds, sigma_t * dl  # its slab's
                    model.indirect, model.back, model.slab = indirect_colour, back, slab
                    transport = transport + oracle.eye(lb[..., :3], albedo, cos_theta, model)
                c = alpha[..., None] * albedo * E * transport
            if shaded:
                c = c * shading(tc, -light_dir(p), -dirs)[..., None]
        c[~ok], alpha[~ok] = 0, 0
        if back:  # over: src + dst (1 − src.a)
            colour = c + colour * (1 - alpha[..., None])
            alpha_acc = alpha + alpha_acc * (1 - alpha)
        else:  # under: src (1 − dst.a) + dst
            colour = colour + c * (1 - alpha_acc[..., None])
            alpha_acc = alpha_acc + alpha * (1 - alpha_acc)
        if not lit:
            continue
        # ---- light update: each texel's light ray meets plane k where (M0 − x M3)·X = 0 etc.
        A = np.zeros((n, n, 3, 3))
        b = np.zeros((n, n, 3))
        A[..., 0, :] = m[0, :3] - tx[..., None] * m[3, :3]
        b[..., 0] = -(m[0, 3] - tx * m[3, 3])
        A[..., 1, :] = m[1, :3] - ty[..., None] * m[3, :3]
        b[..., 1] = -(m[1, 3] - ty * m[3, 3])
        A[..., 2, :] = h
        b[..., 2] = s
        q = np.linalg.solve(A, b[..., None])[..., 0]
        upd = inside(q)
        albedo_q, ext, indirect = properties(volume_coord(q))
        sigma_t = density * ext
        dl = d / np.sum(light_dir(q) * h, axis=-1) if opacity == "physical" else d
        new = buffer.copy()
        new[..., 3] = buffer[..., 3] * np.exp(-sigma_t * dl)
        if mode in ("full", "indirect") and oracle.light is not None:
            w = (np.c_[q.reshape(-1, 3), np.ones(n * n)] @ m[3]).reshape(n, n)
            i = np.arange(blur_taps)
            r = blur_radius / math.sqrt(slices) * np.sqrt((i + 0.5) / blur_taps)
            phi = i * GOLDEN + k * GOLDEN * 0.5
            offsets = 0.5 * np.stack([r * np.cos(phi), r * np.sin(phi)], 1) / proj.half
            uv0 = np.stack([(tx + 1) / 2, (ty + 1) / 2], -1)
            blurred = sum(bilinear(buffer, uv0 + off / w[..., None])[..., :3] for off in offsets)
            blurred /= blur_taps
            new[..., :3] = oracle.light(blurred, buffer, sigma_t, dl, albedo_q, indirect, model)
        buffer = np.where(upd[..., None], new, buffer)

    if mode == "transmittance":
        return np.repeat((1 - alpha_acc)[..., None], 3, axis=2)
    return colour
