"""A tabulated phase of any length: the GL table the shader samples integrates to 1 (a
4096-value table was once resampled onto 512 texels and integrated to 8.01)."""

import math

import kniss_numpy
import numpy as np
import pytest

import approx
import scenes
from scenes.phase import Tabulated

TABLES = {
    "2": [0.0, 1.0],
    "512-spike": [0.0] * 511 + [1.0],
    "513-spike": [0.0] * 512 + [1.0],
    "4096-spike": [0.0] * 4095 + [1.0],
    "4096-comb": [float(i % 2) for i in range(4096)],
    "1000-random": list(np.random.default_rng(7).random(1000) + 1e-3),
}


def shader_samples(table: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """What approx/shaders/phase/tabulated.glsl reads: u = ((μ/2 + 1/2)(n − 1) + 1/2) / n in a
    texture of n texels (n = its width), GL_LINEAR between texel centres, clamp-to-edge."""
    n = len(table)
    u = ((np.clip(mu, -1.0, 1.0) * 0.5 + 0.5) * (n - 1) + 0.5) / n
    x = np.clip(u * n - 0.5, 0.0, n - 1.0)  # texel space: centre i at x = i
    i = np.minimum(np.floor(x).astype(int), n - 2)
    f = x - i
    return (1.0 - f) * table[i] + f * table[i + 1]


def shader_integral(table: np.ndarray) -> float:
    """2π ∫ p dμ of what the shader samples: a grid of 8 points per texel interval includes
    every knot, so the trapezoid rule is exact for the piecewise-linear lookup."""
    mu = np.linspace(-1.0, 1.0, 8 * (len(table) - 1) + 1)
    return 2.0 * math.pi * float(np.trapezoid(shader_samples(table.astype(np.float64), mu), mu))


@pytest.mark.parametrize("name", TABLES)
def test_the_gl_phase_table_integrates_to_one(name):
    phase = Tabulated(tuple(TABLES[name]))
    table = phase.gl_table()  # sized to the table (every GL holds 4096 texels)
    assert shader_integral(table) == pytest.approx(1.0, rel=1e-5)
    mu = np.linspace(-1.0, 1.0, 20001)  # and it is the function the reference renders
    np.testing.assert_allclose(
        shader_samples(table, mu), phase(mu), rtol=1e-5, atol=1e-6 * phase(mu).max()
    )


@pytest.mark.parametrize("name", ["4096-spike", "4096-comb", "513-spike"])
def test_a_table_longer_than_the_gl_allows_is_resampled_keeping_its_normalisation(name):
    table = Tabulated(tuple(TABLES[name])).gl_table(512)
    assert len(table) == 512
    assert shader_integral(table) == pytest.approx(1.0, rel=1e-5)


def test_a_4096_value_table_renders_as_the_numpy_oracle():
    """The 4096-value comb: the GL direct image is the oracle's (which evaluates the exact
    piecewise-linear p); the 512-texel resampling aliased the comb (the mean 1 % high)."""
    import test_approx

    comb = {"type": "tabulated", "values": TABLES["4096-comb"]}
    scene = scenes.load(test_approx.TINY).with_({"medium": {"phase": comb}})
    kw = dict(mode="direct", slices=9, light_resolution=16)
    glsl = approx.render(scene, **kw).pixels
    oracle = kniss_numpy.render(scene, **kw)
    assert oracle.max() > 0.01
    assert glsl.mean() == pytest.approx(oracle.mean(), rel=1e-3)
    assert np.abs(glsl - oracle).max() <= 1e-3 * np.abs(oracle).max()
