"""A task-driven code objective: reconstruction error on training light fields.

Eq. 8 of the paper scores a mask by the coherence of the projected dictionary, a proxy for
reconstruction quality.  Here the mask is scored by the reconstruction error itself, for the
reconstruction that can be differentiated exactly and in closed form: the linear
minimum-mean-square-error (ridge / Wiener) estimate of each light field patch from its coded
sensor patch.

Model
-----
Training patches ``x`` (columns of ``X``, shape (n, N), rows ordered (py, px, v, u)) with
second-moment matrix ``Sigma = X X^T / N``; a sensor patch ``y = A x + e`` with the design's
patch matrix ``A = Phi_k(f)`` (m x n) and white sensor noise of standard deviation ``sigma``.
The ridge estimate ``x_hat = Sigma A^T (A Sigma A^T + sigma^2 I)^-1 y`` has mean squared
error, averaged over the training patches and the noise,

    E(f) = [tr Sigma - tr(K^-1 A Sigma^2 A^T)] / n,      K = A Sigma A^T + sigma^2 I,

which is exactly the training-set error of that estimator (not a bound).  With the truncated
eigen-factor ``Sigma ~ F F^T`` (``F = U_r S_r``, ``r`` leading components) the work is at the
``m x r`` size: ``P = A F``, ``Q = F^T F = S_r^2``,
``E = [tr Q - tr(K^-1 P Q P^T)] / n`` with ``K = P P^T + sigma^2 I``, and

    dE/dP = -(2/n) (Z Q - Z Q P^T Z),    Z = K^-1 P,

which flows back to the codes through the same (bi)linear code model as the coherence
objective (:class:`lfsim.design.optimise.CodeModel`).  The objective is averaged over the
model's patch positions.  Being a linear estimator it rewards light (higher transmission
lowers the noise's share) and captures second-order statistics only; the held-out comparison
with the coherence-optimised mask uses the project's sparse solver as well.
"""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits
from scipy.linalg import cho_factor, cho_solve

from ..errors import LfsimError
from ..optics.wiener import RIDGE_FLOOR, ridge_estimate
from .codes import CodeModel
from .objective import Objective
from .optimise import optimise_codes


class RidgeTaskObjective(Objective):
    """Mean training-set MSE of the ridge reconstruction through the code model's cameras.

    Parameters
    ----------
    model : CodeModel
    X : ndarray of shape (N, n) or (n, N)
        Training patches (the orientation is found from ``n = p*p*V*U``).
    sigma : float
        Sensor noise standard deviation, in the units of the sensor image (radiance with the
        designs' ``1 / (V U)`` normalisation: an open camera records the mean of the views).
    rank : int, optional
        Number of leading eigen-components of ``Sigma`` kept (default: all that carry
        energy above 1e-10 of the largest).
    """

    name = "task-mse"

    def __init__(self, model: CodeModel, X: np.ndarray, sigma: float = 0.01, rank: int | None = None):
        X = np.asarray(X, np.float64)
        n = model.n_atoms_entries
        if X.ndim != 2 or n not in X.shape:
            raise LfsimError(f"training patches have shape {X.shape}; patches {model.p}x{model.p}x{model.V}x"
                             f"{model.U} have {n} entries")
        if X.shape[1] != n:
            X = X.T
        if X.shape[0] < 2:
            raise LfsimError("task objective: need at least 2 training patches")
        if not np.isfinite(X).all():
            raise LfsimError("task objective: training patches contain NaN or Inf")
        if not (np.isfinite(sigma) and sigma >= 0):
            raise LfsimError(f"task objective: sigma must be >= 0, got {sigma}")
        self.model = model
        self.n = n
        self.N = X.shape[0]
        # eigen-factor of the second-moment matrix Sigma = X^T X / N (n x n; cheaper than an SVD of X)
        Sig = X.T @ X / self.N
        evals, evecs = np.linalg.eigh(Sig)
        order = np.argsort(evals)[::-1]
        evals, evecs = np.clip(evals[order], 0.0, None), evecs[:, order]
        s = np.sqrt(evals)
        keep = s > 1e-5 * s[0] if s.size and s[0] > 0 else np.zeros_like(s, bool)
        if rank is not None:
            keep[int(rank):] = False
        if not keep.any():
            raise LfsimError("task objective: the training patches are all zero")
        s, U = s[keep], evecs[:, keep]  # U (n, r)
        self.F = U * s  # (n, r)
        self.q = s ** 2  # diag of Q = F^T F
        self.trace = float(np.sum(X * X) / self.N)  # tr Sigma (all components)
        pp, VU = model.p * model.p, model.V * model.U
        r = self.F.shape[1]
        self.F3 = np.ascontiguousarray(self.F.reshape(pp, VU, r))
        self.F3T = np.ascontiguousarray(self.F3.transpose(0, 2, 1))
        # sigma^2 plus a tiny ridge keeps K invertible when the noise is zero (relative to the
        # largest eigenvalue of Sigma here: one constant for all codes, so the gradient below is exact)
        self.sigma2 = float(sigma) ** 2 + RIDGE_FLOOR * float(self.q.max())
        self.sigma = float(sigma)
        self.n_evals = 0

    @property
    def rank(self) -> int:
        return self.F.shape[1]

    def psnr(self, codes) -> float:
        """The objective as a PSNR (peak 1) of the training patches."""
        return float(10 * np.log10(1.0 / max(self.value(codes), 1e-300)))

    def _evaluate(self, codes, want_grad, per_position=False):

        with threadpool_limits(1):  # small per-position products: avoid BLAS oversubscription
            return self._evaluate_body(codes, want_grad, per_position)

    def _evaluate_body(self, codes, want_grad, per_position):
        self.n_evals += 1
        model = self.model
        W = model.weights(codes)  # (K, S, pp, V, U)
        K, S, pp = W.shape[:3]
        r = self.F.shape[1]
        Wr = W.reshape(K * S, pp, -1).transpose(1, 0, 2)  # (pp, K*S, VU)
        Pall = np.matmul(Wr, self.F3)  # (pp, K*S, r)
        errs = np.empty(K)
        gP = np.empty_like(Pall) if want_grad else None
        q = self.q
        for k in range(K):
            P = Pall[:, k * S:(k + 1) * S].reshape(pp * S, r)
            Kmat = P @ P.T  # A Sigma A^T
            Kmat[np.diag_indices_from(Kmat)] += self.sigma2
            try:
                cf = cho_factor(Kmat, lower=True, check_finite=False)
            except np.linalg.LinAlgError:
                raise LfsimError("task objective: the measurement covariance is singular (give sigma > 0)") from None
            Z = cho_solve(cf, P, check_finite=False)  # K^-1 P, (m, r)
            ZQ = Z * q
            errs[k] = (self.trace - float(np.einsum("ij,ij->", ZQ, P))) / self.n
            if want_grad:
                # dE/dP = -(2/n) (Z Q - Z Q P^T Z), evaluated at the m x m size
                g = -(2.0 / self.n) * (ZQ - (ZQ @ P.T) @ Z)
                gP[:, k * S:(k + 1) * S] = g.reshape(pp, S, r)
        if per_position:
            return errs
        E = float(errs.mean())
        if not want_grad:
            return E, None
        gW = np.matmul(gP, self.F3T)  # (pp, K*S, VU)
        gW = gW.reshape(pp, K, S, model.V, model.U).transpose(1, 2, 0, 3, 4) / K
        return E, model.weights_vjp(codes, gW)


def ridge_reconstruct(A: np.ndarray, Y: np.ndarray, X_train: np.ndarray, sigma: float = 0.01) -> np.ndarray:
    """The linear MMSE estimate the task objective scores: ``x_hat = Sigma A^T K^-1 y``
    (:func:`lfsim.optics.wiener.ridge_estimate` with the training patches' second moments).

    ``A`` (m, n), ``Y`` (N, m) sensor patches, ``X_train`` (N_train, n) -> (N, n).  Its floor
    is relative to the prior's mean diagonal, ``RIDGE_FLOOR tr(Sigma) / n`` (the patchwise
    reconstruction's default is relative to the measurements', ``tr(A Sigma A^T) / m``)."""
    X = np.asarray(X_train, np.float64)
    Sig = X.T @ X / X.shape[0]
    return ridge_estimate(A, Y, Sig, sigma, floor=RIDGE_FLOOR * np.trace(Sig) / Sig.shape[0])


def optimise_task(model: CodeModel, X: np.ndarray, sigma: float = 0.01, rank: int | None = None, **kw):
    """Codes minimising the training-set ridge reconstruction error (same optimiser, projection,
    restarts and binarisation as :func:`lfsim.design.optimise.optimise_codes`).  The
    result's ``mu`` field holds the MSE; compute the codes' coherence separately."""
    obj = RidgeTaskObjective(model, X, sigma=sigma, rank=rank)
    return optimise_codes(model, None, objective=obj, **kw)
