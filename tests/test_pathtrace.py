"""The path-tracing peers and the temporal measures: known answers on synthetic data, the
denoiser's identity on flat light, and one line when the denoiser is missing."""

import sys

import numpy as np
import pytest

import approx
import scenes
from peers import pathtrace
from reports.measures import front, metrics, temporal
from reports.studies import pathpeers

RNG = np.random.default_rng(3)


def test_the_denoiser_leaves_constant_radiance_unchanged_within_one_percent():
    """Measured: OIDN 2.5 moves a flat image's mean by 0.02 % and 99 % of its pixels by < 1 %;
    the image's corner pixels by up to 4 % (its network's border handling), so the bound
    holds away from a 4-pixel border and for the mean."""
    for level in (0.05, 1.0, 20.0):
        flat = np.full((48, 64, 3), level, np.float32)
        out, seconds = pathtrace.denoise(flat)
        assert out.shape == flat.shape and seconds >= 0
        change = np.abs(out / level - 1)
        assert abs(out.mean() / level - 1) < 0.01, level
        assert change[4:-4, 4:-4].max() < 0.01, level
        assert np.percentile(change, 99) < 0.01, level


def test_repeatability_of_frames_with_known_noise_is_their_variance_in_relmse_units():
    ref = RNG.uniform(0.2, 1.0, (32, 32, 3))
    sigma, k = 0.05, 400
    frames = [ref + RNG.normal(0.0, sigma, ref.shape) for _ in range(k)]
    expected = float((sigma**2 / (ref * ref + metrics.EPS)).mean())
    # the sample variance (ddof 1) of k normal draws: relative sd √(2/(k−1)) per pixel,
    # averaged over 3072 pixels
    assert temporal.repeatability(frames, ref) == pytest.approx(
        expected, rel=5 * np.sqrt(2 / k / 3072)
    )
    assert temporal.repeatability([ref, ref.copy(), ref.copy()], ref) == 0.0


def test_orbit_flicker_knows_a_lag_from_a_constant_offset():
    ref = [np.full((8, 8, 3), v) for v in (0.2, 0.4, 0.6, 0.8)]
    assert temporal.orbit_flicker([r * 1.0 + 0.3 for r in ref], ref) == pytest.approx(
        0.0, abs=1e-15
    )
    lagging = [ref[0]] + ref[:-1]  # one frame late: no change, then the true changes late
    steps = [(0.0 - 0.2) ** 2 / (0.3**2 + metrics.EPS), (0.2 - 0.2) ** 2, (0.2 - 0.2) ** 2]
    assert temporal.orbit_flicker(lagging, ref) == pytest.approx(np.mean(steps), rel=1e-12)
    stderr = [np.full((8, 8, 3), 0.01)] * 4
    mids = (0.3, 0.5, 0.7)
    floor = np.mean([2e-4 / (m * m + metrics.EPS) for m in mids])
    assert temporal.orbit_noise_floor(ref, stderr) == pytest.approx(floor, rel=1e-12)


def test_the_best_scale_minimises_relmse():
    ref = RNG.uniform(0.2, 1.0, (16, 16, 3))
    test = 0.37 * ref * RNG.uniform(0.9, 1.1, ref.shape)
    s = temporal.best_scale(test, ref)
    at = pathpeers.relmse(s * test, ref)
    assert at <= min(pathpeers.relmse(f * s * test, ref) for f in (0.99, 1.01))
    assert temporal.best_scale(ref / 4, ref) == pytest.approx(4.0, rel=1e-12)


def test_the_front_keeps_only_what_nothing_beats_on_both():
    on = front.front({"a": [(1.0, 0.1), (2.0, 0.05)], "b": [(1.5, 0.2)], "c": [(0.5, 0.3)]})
    assert on == {"a": [0, 1], "b": [], "c": [0]}


def test_the_approximation_repeats_exactly():
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [16, 16]})
    with approx.Renderer(scene) as r:
        frames = [r.render(scene, slices=16).pixels for _ in range(3)]
    assert temporal.repeatability(frames, frames[0]) == 0.0


def test_a_missing_denoiser_is_one_line_and_leaves_the_raw_peer(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyoidn", None)  # import pyoidn → ImportError
    why = pathtrace.denoiser()
    assert why and "\n" not in why and "pyoidn" in why
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [12, 12]})
    ref = scenes.Image(np.full((12, 12, 3), 0.05, np.float32))
    monkeypatch.setattr(pathtrace, "SPP", (1,))
    out = pathpeers.of_scene(scene, ref, None, direct=None, frames=2)
    assert out[pathpeers.LABELS["denoised"]] == {"unavailable": why, "kind": "pathtrace"}
    assert out[pathpeers.LABELS["hybrid"]]["unavailable"] == why
    assert out[pathpeers.LABELS["raw"]]["relmse"] > 0


def test_the_hybrid_is_the_direct_term_plus_traced_higher_orders():
    scene = scenes.load("sphere-thin").with_({"camera.resolution": [12, 12]})
    tracer = pathtrace.PathTracer(scene)
    higher = tracer.higher(4, pathtrace.SEED)
    assert higher.pixels.min() >= 0.0 and higher.pixels.max() > 0
    direct = scenes.Image(np.full((12, 12, 3), 0.1, np.float32), {"frame_s": 0.25})
    hybrid = tracer.frame("hybrid", 4, 0, direct)
    denoised, _ = pathtrace.denoise(higher.pixels)
    assert np.allclose(hybrid.pixels, 0.1 + denoised, atol=1e-6)
    assert hybrid.approx_s == 0.25 and hybrid.frame_s > 0.25


def test_a_kept_renderer_frame_is_the_reference_render_of_that_seed():
    """reference.Renderer keeps the pass loaded; its frame is exactly what reference.render
    gives for one seed of the same value (the same pass, the same random numbers)."""
    import reference

    scene = scenes.load("sphere-thin").with_({"camera.resolution": [12, 12]})
    kept = reference.Renderer(scene)
    a = kept.frame("multiple", 4, seed=7)
    b = kept.frame("multiple", 4, seed=7)
    once = reference.render(scene, "multiple", spp=4, seeds=1, seed=7, cache=False)
    assert a.pixels.tobytes() == b.pixels.tobytes() == once.pixels.tobytes()
    assert set(kept.compile_s) == {("multiple", 4)}
