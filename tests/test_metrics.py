"""Metrics against known values."""

import math

import numpy as np
import pytest

from reports.measures import metrics
from reports.measures.metrics import METRICS, compare


@pytest.fixture
def images():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0.05, 0.8, (32, 40, 3))
    return ref, rng


def test_identical_images_score_perfectly(images):
    ref, _ = images
    result = compare(ref, ref)
    for name in ("rmse", "relmse", "smape", "mae", "max_abs", "bias", "ciede2000", "flip"):
        assert result[name]["value"] == 0.0, name
    assert result["ssim"]["value"] == pytest.approx(1.0)
    assert result["psnr"]["value"] == math.inf


def test_a_known_offset_gives_the_known_linear_errors(images):
    ref, _ = images
    result = compare(ref + 0.1, ref)
    assert result["rmse"]["value"] == pytest.approx(0.1)
    assert result["mae"]["value"] == pytest.approx(0.1)
    assert result["bias"]["value"] == pytest.approx(0.1)
    assert result["max_abs"]["value"] == pytest.approx(0.1)
    assert result["relmse"]["value"] == pytest.approx(np.mean(0.01 / (ref**2 + 0.01)))
    assert result["smape"]["value"] == pytest.approx(np.mean(0.1 / (2 * ref + 0.1 + 0.01)))


def test_psnr_of_a_known_display_error():
    ref = np.full((16, 16, 3), 0.2)
    test = ref.copy()
    test[:8] = 0.0  # half the pixels black
    result = compare(test, ref, exposure=1.0)
    import colour

    d = float(colour.cctf_encoding(0.2, function="sRGB"))
    assert result["psnr"]["value"] == pytest.approx(10 * math.log10(1.0 / (0.5 * d * d)))


@pytest.mark.parametrize(
    "lab1, lab2, expected",
    [
        ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),  # Sharma, Wu & Dalal (2005), pair 7
        ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),  # pair 17
        ((50.0, 2.5, 0.0), (50.0, 3.1736, 0.5854), 1.0000),  # pair 13
    ],
)
def test_sharma_ciede2000_pairs_through_the_linear_pipeline(lab1, lab2, expected):
    """Sharma's CIEDE2000 test pairs (in the sRGB gamut), reached from linear sRGB."""
    import colour

    cs = colour.RGB_COLOURSPACES["sRGB"]
    rgbs = [
        colour.XYZ_to_RGB(
            colour.Lab_to_XYZ(np.array(lab), cs.whitepoint), cs, apply_cctf_encoding=False
        )
        for lab in (lab1, lab2)
    ]
    assert min(rgbs[0].min(), rgbs[1].min()) >= 0.0
    a, b = (np.broadcast_to(rgb, (8, 8, 3)) for rgb in rgbs)
    value = METRICS["ciede2000"].fn(a, b, None, {"exposure": 1.0})
    # the published values have 4 decimals; sRGB's IEC matrices (4 decimals) cost ~2e-4 more
    assert value == pytest.approx(expected, abs=5e-4, rel=1e-4)


def test_flip_of_identical_hdr_images_is_zero_and_grows_with_error(images):
    ref, _ = images
    flip_range = metrics.flip_exposure(ref * 5)
    assert compare(ref * 5, ref * 5, flip_range=flip_range)["flip"]["value"] == 0.0
    small = compare(ref * 5 * 1.05, ref * 5, flip_range=flip_range)["flip"]["value"]
    large = compare(ref * 5 * 1.5, ref * 5, flip_range=flip_range)["flip"]["value"]
    assert 0.0 < small < large


def test_masked_metrics_read_only_the_mask(images):
    ref, _ = images
    test = ref.copy()
    test[:16] += 0.2
    mask = np.zeros(ref.shape[:2], bool)
    mask[16:] = True
    result = compare(test, ref, mask=mask)
    assert result["rmse"]["masked"] == 0.0
    assert result["rmse"]["value"] == pytest.approx(0.2 / math.sqrt(2))


def test_reference_noise_is_propagated_and_flagged(images):
    ref, rng = images
    stderr = np.full_like(ref, 0.01)
    good = compare(ref + 0.1, ref, stderr)  # error far above the noise
    assert good["rmse"]["noise_floor"] == pytest.approx(0.01, rel=0.05)
    assert not good["rmse"]["noisy"] and not good["flip"]["noisy"]
    close = compare(ref + 0.012, ref, stderr)  # error comparable to the noise
    assert close["rmse"]["noisy"] and close["relmse"]["noisy"]
    assert good["bias"]["noise_floor"] == pytest.approx(0.01 / math.sqrt(ref.size))
