"""The ridge / Wiener estimator is one function (:func:`lfsim.optics.wiener.ridge_gain`), used by
the patchwise reconstruction and the task-driven design objective, each with its own floor."""

import numpy as np
import pytest

from lfsim.design.task import ridge_reconstruct
from lfsim.optics import get_design
from lfsim.optics.wiener import RIDGE_FLOOR, ridge_estimate, ridge_gain
from lfsim.solve.lmmse import ridge_reconstruct_lightfield


@pytest.fixture(scope="module")
def X():
    rng = np.random.default_rng(4)
    return np.abs(rng.standard_normal((300, 36)) @ rng.standard_normal((36, 36))) * 0.05


def test_ridge_gain_is_the_wiener_formula(X):
    A = np.random.default_rng(1).random((8, 36))
    Sig = X.T @ X / len(X)
    sigma = 0.02
    K = A @ Sig @ A.T
    K += (sigma ** 2 + RIDGE_FLOOR * np.trace(K) / 8) * np.eye(8)
    np.testing.assert_allclose(ridge_gain(A, Sig, sigma), np.linalg.solve(K, A @ Sig), rtol=1e-10)
    H = Sig @ A.T @ np.linalg.inv(A @ Sig @ A.T + sigma ** 2 * np.eye(8))
    np.testing.assert_allclose(ridge_gain(A, Sig, sigma).T, H, rtol=1e-6, atol=1e-8 * np.abs(H).max())


def test_default_floor_is_unit_free(X):
    """Zero noise: the default floor scales with the measurements, so the estimate of a scaled
    operator is the same light field."""
    A = np.random.default_rng(2).random((8, 36))
    Sig = X.T @ X / len(X)
    Y = X[:5] @ A.T
    np.testing.assert_allclose(ridge_estimate(1e6 * A, 1e6 * Y, Sig, 0.0), ridge_estimate(A, Y, Sig, 0.0),
                               rtol=1e-6)


def test_task_estimate_is_the_shared_one_with_the_prior_relative_floor(X):
    A = np.random.default_rng(3).random((8, 36))
    Sig = X.T @ X / len(X)
    Y = X[:7] @ A.T
    got = ridge_reconstruct(A, Y, X, sigma=0.01)
    assert np.array_equal(got, ridge_estimate(A, Y, Sig, 0.01, floor=RIDGE_FLOOR * np.trace(Sig) / 36))


def test_lightfield_reconstruction_uses_the_shared_gain(X, rng):
    op = get_design("random", tile=4, shots=2).build((3, 3, 8, 8))
    lf = rng.random((3, 3, 8, 8, 1)).astype(np.float32)
    im = op.forward(lf)
    rec = ridge_reconstruct_lightfield(op, im, X, 2, sigma=0.01, stride=2)  # windows tile the image
    Sig = X.T @ X / len(X)
    for y0, x0 in ((0, 0), (2, 6), (6, 4)):
        A = op.patch_matrix(y0, x0, 2)
        y = im[:, y0:y0 + 2, x0:x0 + 2, 0].reshape(-1)
        est = (y.astype(np.float64) @ ridge_gain(A, Sig, 0.01)).astype(np.float32).reshape(2, 2, 3, 3)
        # each pixel lies in one window: the reconstruction there is that window's estimate
        np.testing.assert_array_equal(rec[:, :, y0:y0 + 2, x0:x0 + 2, 0], est.transpose(2, 3, 0, 1))
