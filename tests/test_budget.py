"""The error budget: its lines add up, each isolates what its name says, noise floors are honest."""

import numpy as np
import pytest

import scenes
from reports.measures import budget, metrics
from reports.studies import compare

SMALL = {"camera.resolution": [24, 24]}


def _budget(name, changes=None, **kw):
    scene = scenes.load(name).with_({**SMALL, **(changes or {})})
    return compare.run(
        scene, {"slices": 32, "supersample": 2}, spp=64, seeds=8, budget=True, progress=False, **kw
    )


@pytest.fixture(scope="module")
def thin():
    return _budget("sphere-thin")


def _image(pixels, stderr=None):
    return scenes.Image(pixels, {}, {} if stderr is None else {"stderr": stderr})


def test_the_lines_add_up_to_the_total_energy_error():
    """An identity of the definitions, so any images show it: the four parts telescope to
    A − R, whatever the renders were."""
    rng = np.random.default_rng(7)
    shape = (16, 16, 3)
    ref = rng.uniform(0.2, 1.0, shape)
    images = {
        "reference": _image(ref, np.full(shape, 0.01)),
        "reference_iso": _image(ref * 0.97, np.full(shape, 0.01)),
        "approx": _image(ref * 1.2 + 0.01),
        "approx_1spp": _image(ref * 1.25),
        "approx_fine": _image(ref * 1.15),
        "unscattered": _image(ref * 0.3),
    }
    b = budget.compute(images)
    a, r = images["approx"].pixels, images["reference"].pixels
    parts = sum(b[p]["energy"] for p in budget.PARTS)
    # exact in real numbers; the images are float32, whose rounding (~6e-8 of each value)
    # the differences of the lines carry
    assert parts == pytest.approx(b["total"]["energy"], abs=1e-6)
    assert b["sum_of_lines"]["energy"] == parts
    assert b["total"]["energy"] == pytest.approx((a.mean() - r.mean()) / r.mean(), rel=1e-5)
    assert b["total"]["relmse"] == pytest.approx(
        metrics.compare(a, r, images["reference"].stderr)["relmse"]["value"], rel=1e-5
    )


def test_with_an_isotropic_phase_the_phase_line_vanishes_and_the_unscattered_line_is_the_direct_term(  # noqa: E501
    thin,
):
    b = thin.budget
    assert abs(b["phase"]["energy"]) <= 4 * b["phase"]["energy_noise"] + 1e-12
    # sphere-thin is isotropic: the light counted twice is exactly the direct term's energy
    direct = thin.rows["direct"].approx.pixels.mean() / thin.rows["full"].reference.pixels.mean()
    assert b["unscattered"]["energy"] == pytest.approx(direct, rel=1e-5)
    assert b["dominant"] == "unscattered"


def test_forward_scattering_makes_the_phase_line_negative():
    """HG g = 0.9, back-lit: forward-peaked indirect light reaches the eye far more than 1/4π
    says, so the reference with the paper's phase assumption is darker than the exact one."""
    b = _budget("sphere-forward-hg", {"volume.resolution": 32}).budget
    assert b["phase"]["energy"] < -5 * b["phase"]["energy_noise"]
    assert b["phase"]["energy"] < -0.05


def test_a_line_of_pure_noise_scores_its_noise_floor():
    rng = np.random.default_rng(1)
    ref = rng.uniform(0.2, 1.0, (64, 64, 3))
    se = np.full_like(ref, 0.05)
    noisy = ref + rng.standard_normal(ref.shape) * 0.05
    line = budget.line(noisy, ref, ref, se, None)
    assert line["relmse"] == pytest.approx(line["relmse_noise"], rel=0.05)
    assert abs(line["energy"]) < 4 * line["energy_noise"]
    assert line["energy_noise"] == pytest.approx(0.05 / 64 / ref.mean() / np.sqrt(3), rel=1e-9)


def test_every_budget_line_has_a_title_and_the_parts_are_lines():
    assert tuple(budget.TITLES) == budget.LINES
    assert set(budget.PARTS) < set(budget.LINES) and "total" not in budget.PARTS
