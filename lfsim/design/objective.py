"""The design objective: mean coherence ``mu_k = || I - G_k^T G_k ||_F`` over patch positions.

For a dictionary ``D`` of shape ``(n, d)`` whose atoms are light field patches
``(p, p, V, U)`` (flattened in C order) and a code model's patch matrices ``Phi_k(f)``,
``J(f) = mean_k mu_k(f)`` with ``G_k = Phi_k(f) D`` of unit columns (paper Eq. 8).  ``mu_k``
is evaluated at the ``m x m`` size: with unit columns ``mu_k^2 = ||G_k G_k^T||_F^2 - d`` (see
:mod:`lfsim.design.coherence`), so the ``d x d`` Gram matrix is never formed; the optimised
mask measured with :func:`lfsim.design.coherence.design_mu` on the built operator has the
same ``mu`` as the objective.

Gradient
--------
Analytic (reverse mode).  With ``R = Phi D`` (columns ``r_j``), ``c_j = ||r_j||``,
``G = R diag(1/c)``, ``M = G G^T``:  ``d mu / d G = 2 M G / mu``;
``d mu / d r_j = (g_j - G_j <G_j, g_j>) / c_j``; the weights' gradient is that contracted
with the dictionary rows of each pixel; the codes' gradient follows the (bi)linear map back
(:meth:`lfsim.design.codes.CodeModel.weights_vjp`).  Checked against central finite
differences in the tests.
"""

from __future__ import annotations

import math

import numpy as np
from threadpoolctl import threadpool_limits

from ..errors import LfsimError
from ..optics.pixelwise import PixelwiseOperator
from .codes import CodeModel
from .coherence import coherence


class Objective:
    """What the optimiser needs of an objective: ``_evaluate(codes, want_grad, per_position)``
    returning ``(value, gradient or None)`` or the per-position values; ``name`` says what the
    value is (results and mask files record it)."""

    name = "objective"

    def value(self, codes) -> float:
        return self._evaluate(codes, False)[0]

    def value_and_grad(self, codes):
        return self._evaluate(codes, True)

    def per_position(self, codes) -> np.ndarray:
        """The objective at every patch position (the objective is their mean)."""
        return self._evaluate(codes, False, per_position=True)

    def _evaluate(self, codes, want_grad, per_position=False):  # pragma: no cover - abstract
        raise NotImplementedError


class CoherenceObjective(Objective):
    """``J(codes) = mean_k mu_k`` for a :class:`CodeModel` and a dictionary ``(n, d)``.

    Parameters
    ----------
    model : CodeModel
    D : ndarray of shape (p*p*V*U, d)
        Atoms as columns, rows ordered (py, px, v, u).
    zero_columns : {'error', 'drop'}
        What to do with projected atoms of zero norm (a mask that blocks an atom's support
        entirely, or a zero atom): stop with a clear message, or leave them out of ``mu``
        (as :func:`lfsim.design.coherence.coherence` does).
    dtype : numpy dtype
        Precision of the large products (float64 for gradient checks, float32 for speed).
    """

    name = "mu"

    def __init__(self, model: CodeModel, D: np.ndarray, zero_columns: str = "error", dtype=np.float64):
        D = np.asarray(D)
        n = model.n_atoms_entries
        if D.ndim != 2 or D.shape[0] != n:
            raise LfsimError(f"dictionary has shape {D.shape}; patches {model.p}x{model.p}x{model.V}x{model.U} "
                             f"need atoms of length {n} as columns (n, d)")
        if not np.isfinite(D).all():
            raise LfsimError("dictionary contains NaN or Inf")
        if zero_columns not in ("error", "drop"):
            raise LfsimError(f"zero_columns must be 'error' or 'drop', got {zero_columns!r}")
        self.model = model
        self.dtype = np.dtype(dtype)
        pp, VU = model.p * model.p, model.V * model.U
        self.D3 = np.ascontiguousarray(np.asarray(D, self.dtype).reshape(pp, VU, D.shape[1]))  # (pp, VU, d)
        self.D3T = np.ascontiguousarray(self.D3.transpose(0, 2, 1))  # (pp, d, VU)
        self.d = D.shape[1]
        self.zero_columns = zero_columns
        zero_atoms = np.linalg.norm(np.asarray(D, np.float64), axis=0) == 0
        if zero_atoms.any() and zero_columns == "error":
            raise LfsimError(f"the dictionary has {int(zero_atoms.sum())} all-zero atoms: their projections have zero "
                             "norm for every mask; remove them or use zero_columns='drop' (--drop-zero)")
        self.n_evals = 0
        self.chunk_bytes = 64 * 2**20
        # the per-position products are small (m x d): one BLAS thread avoids the
        # oversubscription that makes them several times slower on a busy machine
        self.threads = 1 if model.S * model.p * model.p < 256 else None

    def _project(self, Wc):
        """Wc (Kc, S, pp, V, U) -> R (pp, Kc*S, d): one GEMM per patch pixel for a chunk of
        positions, so the dictionary is streamed once per chunk, not once per position."""
        Kc, S, pp = Wc.shape[:3]
        Wr = np.ascontiguousarray(Wc.reshape(Kc * S, pp, -1).transpose(1, 0, 2), dtype=self.dtype)  # (pp, Kc*S, VU)
        return np.matmul(Wr, self.D3)  # (pp, Kc*S, d)

    def _mu_k(self, R, want_grad):
        c = np.sqrt(np.einsum("ij,ij->j", R, R))
        cmax = float(c.max(initial=0.0))
        tiny = c <= 1e-10 * max(cmax, 1e-300)
        ntiny = int(tiny.sum())
        if ntiny:
            if self.zero_columns == "error" or ntiny == len(c):
                raise LfsimError(f"{ntiny} of {len(c)} projected atoms have zero norm (the code sees none of them: it "
                                 "blocks their support, or it is the same for every view -- an open mask, tau 1 -- and "
                                 "their views sum to zero); change tau or the tile, or use zero_columns='drop' "
                                 "(lfsim optimise-mask --drop-zero) to leave them out of mu")
        inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, c))
        G = R * inv
        M = G @ G.T
        d_eff = len(c) - ntiny
        mu2 = float(np.einsum("ij,ij->", M, M, dtype=np.float64)) - d_eff
        mu = math.sqrt(max(mu2, 0.0))
        if not want_grad:
            return mu, None
        if mu <= 0:
            return mu, np.zeros_like(R)
        gG = (2.0 / mu) * (M @ G)
        dot = np.einsum("ij,ij->j", G, gG)
        gR = (gG - G * dot) * inv
        return mu, gR

    def _evaluate(self, codes, want_grad, per_position=False):

        with threadpool_limits(self.threads):
            return self._evaluate_body(codes, want_grad, per_position)

    def _evaluate_body(self, codes, want_grad, per_position):
        self.n_evals += 1
        model = self.model
        W = model.weights(codes)
        K, S, pp = W.shape[:3]
        chunk = max(1, int(self.chunk_bytes // max(pp * S * self.d * self.dtype.itemsize, 1)))
        mus = np.empty(K)
        gW = np.zeros_like(W) if want_grad else None
        for k0 in range(0, K, chunk):
            k1 = min(K, k0 + chunk)
            Rc = self._project(W[k0:k1])  # (pp, Kc*S, d)
            gRc = np.empty_like(Rc) if want_grad else None
            for i in range(k1 - k0):
                R = Rc[:, i * S:(i + 1) * S].reshape(pp * S, self.d)
                mus[k0 + i], gR = self._mu_k(R, want_grad)
                if want_grad:
                    gRc[:, i * S:(i + 1) * S] = gR.reshape(pp, S, self.d)
            if want_grad:
                g = np.matmul(gRc, self.D3T)  # (pp, Kc*S, VU)
                gW[k0:k1] = g.reshape(pp, k1 - k0, S, model.V, model.U).transpose(1, 2, 0, 3, 4)
        if per_position:
            return mus
        J = float(mus.mean())
        if not want_grad:
            return J, None
        grads = model.weights_vjp(codes, gW / K)
        return J, grads


def codes_mu(model: CodeModel, D: np.ndarray, codes: list[np.ndarray], zero_columns: str = "error") -> float:
    """The objective (mean mu over the model's positions) of given codes."""
    return CoherenceObjective(model, D, zero_columns=zero_columns).value(codes)


def operator_mu(op: PixelwiseOperator, D: np.ndarray, patch: int, positions, zero_columns: str = "error") -> float:
    """Mean mu over patch positions of a built operator, by the definition's building blocks
    (``patch_matrix`` + :func:`coherence`); used to check the optimiser's objective."""
    return float(np.mean([coherence(op.patch_matrix(int(y), int(x), patch), D, zero_columns)
                          for y, x in positions]))
