"""The baselines every reconstruction stands beside, and the step that holds an estimate to the data."""

import numpy as np
import pytest

from lfsim.capture import simulate_capture
from lfsim.errors import LfsimError
from lfsim.lightfield import LightField
from lfsim.metrics import lf_scores
from lfsim.optics import CATALOGUE, get_design
from lfsim.sensor import IDEAL
from lfsim.solve import hold_view_mean, no_angle, view_mean
from lfsim.solve.baselines import mask_projection

SHAPE = (5, 5, 30, 34, 1)
DESIGNS = [n for n in CATALOGUE if n not in ("lenslet", "coded-lenslet")]


def _flat_lf(rng):
    """A light field without parallax: every view the same image."""
    m = rng.uniform(0.1, 0.9, SHAPE[2:]).astype(np.float32)
    return np.ascontiguousarray(np.broadcast_to(m, SHAPE), np.float32)


@pytest.mark.parametrize("name", DESIGNS)
@pytest.mark.parametrize("shots", [1, 3])
def test_no_angle_is_exact_without_parallax(name, shots, rng):
    d = get_design(name, shots=shots)
    lf = _flat_lf(rng)
    cap = simulate_capture(LightField(lf), d, IDEAL)
    P = mask_projection(cap.operator)
    valid = np.sqrt((P.astype(np.float64) ** 2).mean(0)) >= 0.1 * P.mean()
    est = no_angle(cap.operator, cap.images)
    assert est.shape == lf.shape
    assert np.allclose(est[:, :, valid], lf[:, :, valid], atol=2e-5)


def test_no_angle_copies_the_view_mean_of_an_open_camera(rng):
    lf = rng.uniform(0, 1, SHAPE).astype(np.float32)
    cap = simulate_capture(LightField(lf), get_design("open"), IDEAL)
    est = no_angle(cap.operator, cap.images)
    assert np.allclose(est, lf.mean(axis=(0, 1), keepdims=True), atol=1e-5)


def test_blocked_pixels_are_filled_not_zeroed(rng):
    lf = _flat_lf(rng) * 0 + 0.5
    cap = simulate_capture(LightField(lf), get_design("pinhole"), IDEAL)
    m = view_mean(cap.operator, cap.images)
    assert np.isfinite(m).all() and m.min() > 0.2


@pytest.mark.parametrize("name", ["random", "mura", "coded-aperture", "dual-layer"])
@pytest.mark.parametrize("shots", [1, 2])
def test_hold_view_mean_reproduces_the_data_and_keeps_parallax(name, shots, rng):
    d = get_design(name, shots=shots)
    truth = rng.uniform(0.1, 0.9, SHAPE).astype(np.float32)
    cap = simulate_capture(LightField(truth), d, IDEAL)
    guess = truth + rng.normal(0, 0.05, SHAPE).astype(np.float32)
    held = hold_view_mean(cap.operator, cap.images, guess)
    P = mask_projection(cap.operator)
    valid = np.sqrt((P.astype(np.float64) ** 2).mean(0)) >= 0.1 * P.mean()
    # the correction is constant over views: the guess's parallax is kept exactly
    dv = (held - guess)
    assert np.allclose(dv, dv[:1, :1], atol=1e-6)
    r = (cap.images - cap.operator.forward(held))[..., 0]
    if shots == 1:  # one measurement per pixel: reproduced exactly
        assert np.abs(r[:, valid]).max() < 1e-4
    else:  # least squares in the view-mean direction: the residual is orthogonal to P
        assert np.abs((P * r).sum(0)[valid]).max() < 1e-4
    # the truth is a fixed point
    assert np.allclose(hold_view_mean(cap.operator, cap.images, truth), truth, atol=1e-5)


def test_hold_view_mean_of_a_constant_guess_is_the_no_angle_baseline(rng):
    truth = rng.uniform(0.1, 0.9, SHAPE).astype(np.float32)
    cap = simulate_capture(LightField(truth), get_design("random"), IDEAL)
    held = hold_view_mean(cap.operator, cap.images, np.zeros(SHAPE, np.float32))
    assert np.allclose(held, no_angle(cap.operator, cap.images), atol=1e-5)


def test_no_angle_scores_zero_angular_psnr(rng):
    truth = rng.uniform(0.1, 0.9, SHAPE).astype(np.float32)
    cap = simulate_capture(LightField(truth), get_design("random"), IDEAL)
    s = lf_scores(truth, no_angle(cap.operator, cap.images))
    assert s["angular_psnr_db"] == pytest.approx(0.0, abs=1e-9) and s["angular_correlation"] == 0.0


def test_bad_images_are_named(rng):
    cap = simulate_capture(LightField(_flat_lf(rng)), get_design("random"), IDEAL)
    with pytest.raises(LfsimError, match="sensor images"):
        no_angle(cap.operator, cap.images[:, :5])
    bad = cap.images.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(LfsimError, match="NaN|finite"):
        no_angle(cap.operator, bad)
