"""reports.studies.fit: the fit never ends worse than it starts, keeps train and test apart, and
writes a preset that the settings schema reads back."""

import tomllib

import pytest

from reports.studies import fit
from scenes.settings import APPROX, validate

SMALL = dict(size=16, spp=16, seeds=2)


def test_fit_improves_on_its_start_and_saves_a_valid_preset(tmp_path):
    """Nelder–Mead keeps its best vertex and x0 is one: the fitted mean relMSE on the training
    scene is ≤ the starting one (exactly, the same renders). The saved preset is valid."""
    result = fit.fit(
        "paper",
        train=("sphere-low-albedo",),
        test=("sphere-thin",),
        max_evaluations=6,
        fixed={"slices": 32, "light_resolution": 32},
        **SMALL,
    )
    s = result.summary()
    assert set(s["train"]) == {"sphere-low-albedo"} and set(s["test"]) == {"sphere-thin"}
    assert s["mean_train"] <= s["initial_mean_train"]
    assert s["evaluations"] <= 6 + 2  # scipy may overshoot maxfev by a simplex step
    path = fit.save_preset("unit-test", result, tmp_path)
    table = tomllib.loads(path.read_text())["approx"]
    assert validate(APPROX, table)["indirect_model"] == "paper" and table["slices"] == 32
    assert table["indirect_scale"] == pytest.approx(result.params["indirect_scale"])


def test_train_and_test_must_be_disjoint():
    with pytest.raises(ValueError, match="share"):
        fit.fit("paper", train=("sphere-thin",), test=("sphere-thin",), **SMALL)
