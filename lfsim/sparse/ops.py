"""Batched effective dictionaries ``A_b = Phi_b D`` with unit-norm columns.

A solver sees a batch of ``B`` patches, each with measurements ``y_b`` (length ``m``) and
an effective dictionary ``A_b`` (``m x d``).  Two forms:

* :class:`SharedMatrix` - every patch of the batch shares one ``A`` (a tiled mask: all
  patches with the same patch key).  Correlations of the whole batch are one GEMM
  ``R A`` of shape ``(B, m) x (m, d)``.
* :class:`PixelwiseBatch` - every patch has its own ``Phi_b`` (an untiled or calibrated
  mask).  Because each sensor pixel of a pixelwise design sums only the rays of its own
  position, ``A_b^T r = D^T (Phi_b^T r)``: one GEMM ``(B, n) x (n, d)`` per iteration, with
  no per-patch ``A_b`` stored and no per-patch Gram matrix.

Columns are normalised (``a_j / ||a_j||``); columns the mask blocks entirely (norm 0) are
marked invalid and behave as zero columns.  Solvers work in normalised coefficients;
``scale`` maps them back (``x = x_normalised * scale``).
"""

from __future__ import annotations

import numpy as np

from ..errors import LfsimError

#: columns whose norm is below this fraction of the largest are treated as blocked
ZERO_COLUMN_RTOL = 1e-6


def _inv_norms(norms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = norms.max(axis=-1, keepdims=True) if norms.size else norms
    valid = norms > ZERO_COLUMN_RTOL * np.maximum(ref, 1e-30)
    scale = np.where(valid, 1.0 / np.where(valid, norms, 1.0), 0.0).astype(np.float32)
    return scale, valid


class SharedMatrix:
    """One effective dictionary ``A`` (m, d) for every patch of a batch."""

    shared = True

    def __init__(self, A: np.ndarray):
        A = np.asarray(A, np.float32)
        if A.ndim != 2:
            raise LfsimError(f"effective dictionary must be (m, d), got {A.shape}")
        if not np.isfinite(A).all():
            raise LfsimError("effective dictionary contains NaN or Inf")
        norms = np.sqrt(np.einsum("ij,ij->j", A.astype(np.float64), A.astype(np.float64)))
        self.scale, self.valid = _inv_norms(norms)
        self.An = np.ascontiguousarray(A * self.scale[None, :])
        self.m, self.d = A.shape
        self._L = None

    def sub(self, rows) -> "SharedMatrix":
        return self

    def corr(self, R: np.ndarray) -> np.ndarray:
        """(B, m) -> (B, d): ``A_n^T r`` for each row."""
        return R @ self.An

    def cols(self, idx: np.ndarray) -> np.ndarray:
        """(B, k) indices -> (B, k, m) normalised columns."""
        return np.moveaxis(self.An[:, idx], 0, -1)

    def matvec(self, X: np.ndarray) -> np.ndarray:
        """(B, d) normalised coefficients -> (B, m)."""
        return X @ self.An.T

    def col_scale(self, idx: np.ndarray) -> np.ndarray:
        return self.scale[idx]

    def valid_mask(self, B: int) -> np.ndarray:
        return np.broadcast_to(self.valid, (B, self.d))

    def lipschitz(self, B: int) -> np.ndarray:
        """Squared spectral norm of ``A_n`` (per row, all equal)."""
        if self._L is None:
            g = self.An.astype(np.float64) @ self.An.T.astype(np.float64)
            self._L = float(np.linalg.eigvalsh(g)[-1]) if g.size else 0.0
        return np.full(B, self._L)


class PixelwiseBatch:
    """Per-patch pixelwise patch matrices ``Phi_b`` with a shared dictionary ``D``.

    Parameters
    ----------
    D : ndarray (n, d)
        Dictionary, rows ordered (py, px, v, u).
    weights : ndarray (B, S, P, VU)
        Ray weights of each patch: sensor entry (s, i) of patch b is
        ``sum_a weights[b, s, i, a] * l[i, a]`` (``P = p*p`` pixels, ``VU`` views).
    """

    shared = False

    def __init__(self, D: np.ndarray, weights: np.ndarray, scale=None, valid=None):
        D = np.asarray(D, np.float32)
        W = np.asarray(weights, np.float32)
        if W.ndim != 4:
            raise LfsimError(f"pixelwise batch weights must be (B, S, P, VU), got {W.shape}")
        B, S, P, VU = W.shape
        if D.shape[0] != P * VU:
            raise LfsimError(f"dictionary has {D.shape[0]} rows, patch weights need {P * VU}")
        self.D = D
        self.Dr = D.reshape(P, VU, D.shape[1])
        self.W = W
        self.B, self.S, self.P, self.VU = B, S, P, VU
        self.m, self.d = S * P, D.shape[1]
        if scale is None:
            norms = np.sqrt(self._norms2())
            scale, valid = _inv_norms(norms)
        self.scale, self.valid = scale, valid

    def _norms2(self) -> np.ndarray:
        out = np.zeros((self.B, self.d), np.float64)
        for s in range(self.S):
            for i in range(self.P):
                t = self.W[:, s, i, :] @ self.Dr[i]  # (B, d)
                out += t.astype(np.float64) ** 2
        return out

    def sub(self, rows) -> "PixelwiseBatch":
        return PixelwiseBatch(self.D, self.W[rows], self.scale[rows], self.valid[rows])

    def corr(self, R: np.ndarray) -> np.ndarray:
        Rr = R.reshape(-1, self.S, self.P)
        Z = np.einsum("bspa,bsp->bpa", self.W, Rr, optimize=True).reshape(len(R), -1)
        return (Z @ self.D) * self.scale

    def cols(self, idx: np.ndarray) -> np.ndarray:
        B, k = idx.shape
        Dsel = self.D.T[idx].reshape(B, k, self.P, self.VU)  # (B, k, P, VU)
        c = np.einsum("bspa,bkpa->bksp", self.W, Dsel, optimize=True).reshape(B, k, self.m)
        return c * np.take_along_axis(self.scale, idx, 1)[..., None]

    def matvec(self, X: np.ndarray) -> np.ndarray:
        Z = ((X * self.scale) @ self.D.T).reshape(len(X), self.P, self.VU)
        return np.einsum("bspa,bpa->bsp", self.W, Z, optimize=True).reshape(len(X), self.m)

    def col_scale(self, idx: np.ndarray) -> np.ndarray:
        return np.take_along_axis(self.scale, idx, 1)

    def valid_mask(self, B: int) -> np.ndarray:
        return self.valid

    def lipschitz(self, B: int, iters: int = 30, rng=None) -> np.ndarray:
        """Squared spectral norm of each ``A_b`` by power iteration (5 % safety margin)."""
        rng = rng if rng is not None else np.random.default_rng(0)
        x = rng.standard_normal((self.B, self.m)).astype(np.float32)
        lam = np.zeros(self.B)
        for _ in range(iters):
            z = self.matvec(self.corr(x))  # (A A^T) x
            nz = np.linalg.norm(z, axis=1)
            lam = nz / np.maximum(np.linalg.norm(x, axis=1), 1e-30)
            x = z / np.maximum(nz, 1e-30)[:, None]
        return lam * 1.05


class KeyedMatrices:
    """A batch whose rows use one of a few shared effective dictionaries.

    ``mats[k]`` is the :class:`SharedMatrix` of patch key ``k``; ``keys[b]`` the key of row
    ``b``.  Correlations are one GEMM per key present in the batch (rows sorted by key give
    few, large GEMMs), so a tiled mask with many keys and few patches per key is coded in
    one solver loop.
    """

    shared = False

    def __init__(self, mats: list, keys: np.ndarray):
        self.mats = mats
        self.keys = np.asarray(keys, np.int64)
        self.m, self.d = mats[0].m, mats[0].d
        self.B = len(self.keys)
        order = np.argsort(self.keys, kind="stable")
        ks = self.keys[order]
        cut = np.nonzero(np.diff(ks))[0] + 1
        self._groups = [(int(self.keys[g[0]]), g) for g in (order[s] for s in np.split(np.arange(self.B), cut)) if len(g)] \
            if self.B else []

    def groups(self):
        """(key, rows) pairs."""
        return self._groups

    def sub(self, rows) -> "KeyedMatrices":
        return KeyedMatrices(self.mats, self.keys[rows])

    def corr(self, R):
        out = np.empty((len(R), self.d), np.float32)
        for k, g in self._groups:
            out[g] = R[g] @ self.mats[k].An
        return out

    def cols(self, idx):
        out = np.empty(idx.shape + (self.m,), np.float32)
        for k, g in self._groups:
            out[g] = np.moveaxis(self.mats[k].An[:, idx[g]], 0, -1)
        return out

    def matvec(self, X):
        out = np.empty((len(X), self.m), np.float32)
        for k, g in self._groups:
            out[g] = X[g] @ self.mats[k].An.T
        return out

    def col_scale(self, idx):
        out = np.empty(idx.shape, np.float32)
        for k, g in self._groups:
            out[g] = self.mats[k].scale[idx[g]]
        return out

    @property
    def scale(self):
        out = np.empty((self.B, self.d), np.float32)
        for k, g in self._groups:
            out[g] = self.mats[k].scale
        return out

    def valid_mask(self, B: int):
        out = np.empty((self.B, self.d), bool)
        for k, g in self._groups:
            out[g] = self.mats[k].valid
        return out

    def lipschitz(self, B: int):
        out = np.empty(self.B)
        for k, g in self._groups:
            out[g] = self.mats[k].lipschitz(1)[0]
        return out
