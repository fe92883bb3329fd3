"""The linear MMSE (ridge / Wiener) estimate of a light field patch from its coded sensor patch.

A sensor patch ``y = A x + e`` (``A`` a camera's patch matrix, m x n, see
:meth:`lfsim.optics.pixelwise.PixelwiseOperator.patch_matrix`; all shots) of a light field patch
``x`` with second moments ``Sigma`` and white noise of standard deviation ``sigma`` has the
estimate minimising the mean squared error

    x_hat = Sigma A^T K^-1 y,      K = A Sigma A^T + (sigma^2 + floor) I,

written here as ``x_hat = y @ H`` with the gain ``H = K^-1 A Sigma`` (m, n).  The ``floor``
keeps ``K`` invertible when the noise is zero; by default it is :data:`RIDGE_FLOOR` times the
mean diagonal of ``A Sigma A^T`` (relative to the signal in measurement units, so the estimate
does not depend on the units of the operator or of the moments).

It lives with the optics, the lowest layer both of its users may import: the patchwise
reconstruction (:func:`lfsim.solve.lmmse.ridge_reconstruct_lightfield`) and the task-driven
code objective (:mod:`lfsim.design.task`), which sit side by side in one layer and may not
import each other.
"""

from __future__ import annotations

import numpy as np

#: relative size of the regularising floor added to the measurement covariance's diagonal
RIDGE_FLOOR = 1e-12


def ridge_gain(A: np.ndarray, moments: np.ndarray, sigma: float, floor: float | None = None) -> np.ndarray:
    """The ridge / Wiener gain ``H = K^-1 A Sigma`` (m, n), ``x_hat = y @ H``.

    Parameters
    ----------
    A : ndarray of shape (m, n)
        Patch matrix (computed in float64).
    moments : ndarray of shape (n, n)
        Second moments ``Sigma`` of the light field patches.
    sigma : float
        Noise standard deviation, in the units of ``y``.
    floor : float, optional
        What is added to ``sigma^2`` on the diagonal of ``K``; default
        ``RIDGE_FLOOR * trace(A Sigma A^T) / m``.
    """
    A = np.asarray(A, np.float64)
    ASig = A @ np.asarray(moments, np.float64)
    K = ASig @ A.T
    if floor is None:
        floor = RIDGE_FLOOR * np.trace(K) / K.shape[0]
    K[np.diag_indices_from(K)] += sigma ** 2 + floor
    return np.linalg.solve(K, ASig)


def ridge_estimate(A: np.ndarray, Y: np.ndarray, moments: np.ndarray, sigma: float,
                   floor: float | None = None) -> np.ndarray:
    """Estimates ``x_hat`` (N, n) of sensor patches ``Y`` (N, m): ``Y @`` :func:`ridge_gain`."""
    return np.asarray(Y, np.float64) @ ridge_gain(A, moments, sigma, floor)
