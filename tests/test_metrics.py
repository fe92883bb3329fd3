"""Scores against reference values: PSNR of known errors, SSIM against a direct implementation,
luma weights, which view is the centre, borders, angular scores."""

import numpy as np
import pytest
from scipy.signal import convolve2d

from lfsim.errors import LfsimError
from lfsim.metrics import angular_scores, lf_scores, luma, psnr, ssim


def _ssim_reference(x, y):
    """SSIM written out: explicit truncated Gaussian kernel (sigma 1.5, radius ceil(3.5 sigma)),
    symmetric padding, Wang et al. constants, data range 1."""
    s = 1.5
    r = int(3.5 * s + 0.5)
    g = np.exp(-0.5 * (np.arange(-r, r + 1) / s) ** 2)
    k = np.outer(g, g) / g.sum() ** 2
    f = lambda z: convolve2d(np.pad(z, r, mode="symmetric"), k, mode="valid")  # noqa: E731
    mx, my = f(x), f(y)
    vx, vy, cxy = f(x * x) - mx ** 2, f(y * y) - my ** 2, f(x * y) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    return float((((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx ** 2 + my ** 2 + c1) * (vx + vy + c2))).mean())


def test_psnr_of_known_errors(rng):
    a = rng.uniform(0.2, 0.8, (40, 50))
    assert psnr(a, a) == float("inf")
    assert psnr(a, a + 0.1) == pytest.approx(20.0, abs=1e-9)          # MSE 0.01
    assert psnr(a, a - 0.01) == pytest.approx(40.0, abs=1e-9)
    assert psnr(a, a + 0.1, peak=2.0) == pytest.approx(20 + 20 * np.log10(2), abs=1e-9)
    n = rng.normal(0, 0.02, a.shape)
    assert psnr(a, a + n) == pytest.approx(-10 * np.log10(np.mean(n ** 2)), abs=1e-9)


def test_values_are_clipped_to_unit_range():
    a = np.full((8, 8), 0.5)
    assert psnr(a * 0 + 1.0, a * 0 + 3.0) == float("inf")  # both clip to 1
    assert psnr(a, a * 0 - 1.0) == pytest.approx(10 * np.log10(1 / 0.25))


def test_ssim_matches_a_direct_implementation(rng):
    x = rng.uniform(0, 1, (33, 29))
    y = np.clip(x + rng.normal(0, 0.1, x.shape), 0, 1)
    assert ssim(x, x) == pytest.approx(1.0, abs=1e-12)
    assert ssim(x, y) == pytest.approx(_ssim_reference(x, y), abs=1e-6)
    z = np.roll(x, 3, axis=1)
    assert ssim(x, z) == pytest.approx(_ssim_reference(x, z), abs=1e-6)
    assert ssim(x, z) < ssim(x, y) < 1


def test_luma_weights():
    px = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    assert np.allclose(luma(px), [0.299, 0.587, 0.114])
    assert luma(np.ones((2, 2, 1))).shape == (2, 2)
    with pytest.raises(LfsimError, match="channels"):
        luma(np.ones((2, 2, 2)))


def test_lf_scores_centre_worst_and_border(rng):
    V, U, H, W = 5, 3, 24, 20
    a = rng.uniform(0.2, 0.8, (V, U, H, W, 1)).astype(np.float32)
    b = a.copy()
    err = np.linspace(0.01, 0.05, V * U).reshape(V, U)  # a distinct error per view
    b += err[:, :, None, None, None].astype(np.float32)
    s = lf_scores(a, b)
    assert s["psnr_centre_view"] == pytest.approx(20 * np.log10(1 / err[2, 1]), abs=1e-3)
    assert s["psnr_worst_view"] == pytest.approx(20 * np.log10(1 / err.max()), abs=1e-3)
    assert s["psnr_y_mean_views"] == pytest.approx(np.mean(20 * np.log10(1 / err)), abs=1e-3)
    assert s["border_px"] == 0
    # a border excludes exactly that many pixels on every side
    c = a.copy()
    c[:, :, :3] += 0.3
    c[:, :, -3:] += 0.3
    c[:, :, :, :3] += 0.3
    c[:, :, :, -3:] += 0.3
    assert lf_scores(a, c, border=3)["psnr_rgb"] == float("inf")
    assert lf_scores(a, c, border=2)["psnr_rgb"] < 30
    with pytest.raises(LfsimError, match="border"):
        lf_scores(a, b, border=10)


def test_angular_scores(rng):
    V, U, H, W = 5, 5, 16, 16
    a = rng.uniform(0.2, 0.8, (V, U, H, W))
    mean = np.broadcast_to(a.mean((0, 1)), a.shape)
    assert angular_scores(a, mean)["angular_psnr_db"] == pytest.approx(0.0, abs=1e-12)
    assert angular_scores(a, mean)["angular_correlation"] == pytest.approx(0.0, abs=1e-9)
    half = mean + 0.5 * (a - mean)
    assert angular_scores(a, half)["angular_psnr_db"] == pytest.approx(20 * np.log10(2), abs=1e-9)
    assert angular_scores(a, half)["angular_correlation"] == pytest.approx(1.0, abs=1e-12)
    wrong = mean - (a - mean) * 0.1
    assert angular_scores(a, wrong)["angular_correlation"] == pytest.approx(-1.0, abs=1e-12)
    assert angular_scores(a, wrong)["angular_psnr_db"] < 0
    assert angular_scores(a, a)["angular_psnr_db"] == float("inf")


def test_bad_inputs():
    with pytest.raises(LfsimError, match="shapes differ"):
        psnr(np.zeros((3, 3)), np.zeros((3, 4)))
    with pytest.raises(LfsimError, match="NaN"):
        psnr(np.zeros((3, 3)), np.full((3, 3), np.nan))
    with pytest.raises(LfsimError, match="V, U, H, W, C"):
        lf_scores(np.zeros((3, 3, 4, 4)), np.zeros((3, 3, 4, 4)))


def test_angular_psnr_of_invented_parallax_on_a_flat_truth_is_minus_infinity():
    from lfsim.metrics import angular_scores

    flat = np.full((3, 3, 8, 8), 0.5)
    wobbly = flat.copy()
    wobbly[0, 0] += 0.1
    assert angular_scores(flat, wobbly)["angular_psnr_db"] == float("-inf")
    assert angular_scores(flat, flat)["angular_psnr_db"] == float("inf")


def test_the_centre_view_score_is_the_middle_view():
    from lfsim.metrics import lf_scores

    rng = np.random.default_rng(0)
    a = rng.uniform(0.2, 0.8, (5, 5, 16, 16, 1)).astype(np.float32)
    b = a.copy()
    b[2, 2] += 0.01 * rng.standard_normal((16, 16, 1)).astype(np.float32)
    s = lf_scores(a, b, border=0)
    assert np.isfinite(s["psnr_centre_view"]) and s["psnr_centre_view"] < 60
    b2 = a.copy()
    b2[1, 1] += 0.01
    assert lf_scores(a, b2, border=0)["psnr_centre_view"] == float("inf")
