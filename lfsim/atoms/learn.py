"""Dictionary learning with the scikit-learn estimator API.

:class:`DictionaryLearner` learns an overcomplete dictionary of light field atoms by
approximate K-SVD (Rubinstein, Zibulevsky & Elad 2008): alternate

1. sparse coding of every training patch with at most ``sparsity`` atoms, by the batched
   residual-form OMP of :mod:`lfsim.sparse` (one GEMM per OMP iteration for all
   patches, no Gram matrix), and
2. a sweep over the atoms: for atom ``j`` with users ``I`` and coefficients ``g``, the
   residual without it is ``E_I = Y_I - D X_I + g d_j^T``; one power step
   ``d_j = E_I^T g / ||E_I^T g||``, ``g = E_I d_j`` replaces both.  The residual matrix
   ``E`` is kept and updated, so the sweep costs ``O(sum_j |I_j| n)``.

Atoms nobody uses are replaced by the worst-represented training patch.
"""

from __future__ import annotations

import time

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin

from ..errors import LfsimError, check_array
from ..sparse import SharedMatrix, greedy_codes


def _code(D: np.ndarray, Y: np.ndarray, K: int, batch: int = 512):
    """OMP codes of ``Y`` (N, n) over unit-norm atoms ``D`` (n, d): idx, val (N, K), residual (N, n)."""
    op = SharedMatrix(D)
    N = Y.shape[0]
    K = min(K, D.shape[0])
    idx = np.zeros((N, K), np.int64)
    val = np.zeros((N, K), np.float32)
    E = np.empty_like(Y, dtype=np.float32)
    for s in range(0, N, batch):
        sl = slice(s, min(N, s + batch))
        i, x, _, _, R = greedy_codes(op, Y[sl], K, 0.0, False)
        kk = i.shape[1]
        idx[sl, :kk] = i
        val[sl, :kk] = x * op.scale[i]
        E[sl] = R
    return idx, val, E


class DictionaryLearner(TransformerMixin, BaseEstimator):
    """Overcomplete dictionary learning (approximate K-SVD with batched OMP).

    Parameters
    ----------
    n_atoms : int
        Number of atoms d (any overcompleteness d / n).
    sparsity : int
        Atoms per training patch in the coding step.
    n_iter : int
        Epochs (coding + atom sweep) of :meth:`fit`.
    batch_size : int
        Patches per OMP batch (memory only; the result does not depend on it).
    init : ndarray (n_features, k) or None
        Initial atoms (columns, e.g. an analytic basis); the remaining ``n_atoms - k``
        atoms start as random training patches.  ``None``: a constant atom plus random
        training patches.
    random_state : int, Generator or None
    verbose : int
        Print one line per epoch when > 0.

    Attributes
    ----------
    components_ : ndarray (n_atoms, n_features)
        Unit-norm atoms as rows (scikit-learn's convention); :attr:`atoms_` is the
        transpose (atoms as columns).
    error_ : list of float
        Relative representation error ``||Y - D X||_F / ||Y||_F`` after each epoch.
    n_iter_ : int
    """

    def __init__(self, n_atoms: int = 256, sparsity: int = 8, n_iter: int = 10, batch_size: int = 512,
                 init=None, random_state=None, verbose: int = 0):
        self.n_atoms = n_atoms
        self.init = init
        self.sparsity = sparsity
        self.n_iter = n_iter
        self.batch_size = batch_size
        self.random_state = random_state
        self.verbose = verbose

    # -- helpers -----------------------------------------------------------------------
    def _check_params(self):
        for name in ("n_atoms", "sparsity", "n_iter", "batch_size"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= (0 if name == "n_iter" else 1)):
                raise LfsimError(f"DictionaryLearner: {name} must be a positive integer, got {v!r}")

    def _validate(self, X, reset: bool):
        """scikit-learn's input validation (dense, finite, 2D, consistent features), as float32."""
        from sklearn.utils.validation import validate_data

        try:
            Xv = validate_data(self, X, reset=reset, dtype=[np.float64, np.float32], ensure_min_samples=1)
        except ValueError as e:
            raise LfsimError(str(e)) from None
        self._in_dtype = Xv.dtype
        return np.ascontiguousarray(Xv, dtype=np.float32)

    def _rng(self):
        rs = self.random_state
        return rs if isinstance(rs, np.random.Generator) else np.random.default_rng(rs)

    def _init(self, X, rng):
        N, n = X.shape
        d = int(self.n_atoms)
        D = np.empty((n, d), np.float32)
        if self.init is not None:
            I0 = check_array(self.init, "initial atoms", 2)
            if I0.shape[0] != n:
                raise LfsimError(f"initial atoms have {I0.shape[0]} rows, the patches {n} features")
            I0 = I0[:, :d]
            k0 = I0.shape[1]
            D[:, :k0] = I0 / np.maximum(np.linalg.norm(I0, axis=0), 1e-30)
        else:
            D[:, 0] = 1.0 / np.sqrt(n)
            k0 = 1
        norms = np.linalg.norm(X, axis=1)
        good = np.nonzero(norms > 1e-8 * max(norms.max(initial=0), 1e-30))[0]
        take = rng.permutation(good)[: d - k0]
        D[:, k0:k0 + len(take)] = (X[take] / norms[take, None]).T
        rest = d - k0 - len(take)
        if rest > 0:
            G = rng.standard_normal((n, rest)).astype(np.float32)
            D[:, k0 + len(take):] = G / np.linalg.norm(G, axis=0)
        return D

    def _epoch(self, X, D, rng):
        K = int(self.sparsity)
        idx, val, E = _code(D, X, K, int(self.batch_size))
        N, Kk = idx.shape
        d = D.shape[1]
        DT = np.ascontiguousarray(D.T)
        flat = idx.ravel()
        vflat = val.ravel()
        nzpos = np.nonzero(vflat != 0)[0]
        order = nzpos[np.argsort(flat[nzpos], kind="stable")]
        starts = np.searchsorted(flat[order], np.arange(d + 1))
        unused = []
        for j in rng.permutation(d):
            pos = order[starts[j]:starts[j + 1]]
            if pos.size == 0:
                unused.append(j)
                continue
            rows = pos // Kk
            g = vflat[pos].astype(np.float64)
            EI = E[rows].astype(np.float64) + g[:, None] * DT[j][None, :]
            dn = EI.T @ g
            nd = np.linalg.norm(dn)
            if not nd > 1e-12:
                continue
            dn /= nd
            gn = EI @ dn
            E[rows] = EI - gn[:, None] * dn[None, :]
            DT[j] = dn
            vflat[pos] = gn
        if unused:
            en = np.einsum("ij,ij->i", E, E)
            worst = np.argsort(-en)[: len(unused)]
            for j, i in zip(unused, worst):
                nrm = np.sqrt(en[i])
                if nrm > 1e-12:
                    DT[j] = E[i] / nrm
        self.unused_ = len(unused)
        err = float(np.sqrt(np.einsum("ij,ij->", E, E, dtype=np.float64) / max(np.einsum("ij,ij->", X, X, dtype=np.float64), 1e-300)))
        return np.ascontiguousarray(DT.T), err

    # -- estimator API -------------------------------------------------------------------
    def fit(self, X, y=None):
        """Learn ``n_atoms`` atoms from training patches ``X`` (N, n); returns self."""
        self._check_params()
        X = self._validate(X, reset=True)
        rng = self._rng()
        D = self._init(X, rng)
        self.error_ = []
        self.times_ = []
        t0 = time.perf_counter()
        for it in range(int(self.n_iter)):
            D, err = self._epoch(X, D, rng)
            self.error_.append(err)
            self.times_.append(time.perf_counter() - t0)
            if self.verbose:
                print(f"  epoch {it + 1}/{self.n_iter}: relative error {err:.4f}, "
                      f"{self.unused_} atoms replaced, {self.times_[-1]:.1f} s", flush=True)
        self.atoms_ = D
        self.n_iter_ = int(self.n_iter)
        self._rng_state = rng
        return self

    def partial_fit(self, X, y=None):
        """One epoch on the batch ``X`` (initialising from it on the first call); returns self."""
        self._check_params()
        first = not hasattr(self, "atoms_")
        X = self._validate(X, reset=first)
        if first:
            self._rng_state = self._rng()
            self.atoms_ = self._init(X, self._rng_state)
            self.error_ = []
            self.n_iter_ = 0
        D, err = self._epoch(X, self.atoms_, self._rng_state)
        self.atoms_ = D
        self.error_.append(err)
        self.n_iter_ += 1
        return self

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64", "float32"]
        return tags

    @property
    def components_(self) -> np.ndarray:
        if not hasattr(self, "atoms_"):
            from sklearn.exceptions import NotFittedError
            raise NotFittedError("DictionaryLearner is not fitted yet; call fit")
        return self.atoms_.T

    def transform(self, X, sparsity: int | None = None):
        """Dense codes (N, n_atoms) of ``X`` by OMP with ``sparsity`` atoms."""
        from sklearn.utils.validation import check_is_fitted
        check_is_fitted(self, "atoms_")
        X = self._validate(X, reset=False)
        idx, val, _ = _code(self.atoms_, X, int(sparsity or self.sparsity), int(self.batch_size))
        out = np.zeros((X.shape[0], self.atoms_.shape[1]), self._in_dtype)
        np.add.at(out, (np.repeat(np.arange(X.shape[0]), idx.shape[1]), idx.ravel()), val.ravel())
        return out

    def representation_error(self, X, sparsity: int | None = None) -> float:
        """Relative error ``||X - codes D^T||_F / ||X||_F`` with ``sparsity`` atoms."""
        from sklearn.utils.validation import check_is_fitted
        check_is_fitted(self, "atoms_")
        X = self._validate(X, reset=False)
        return representation_error(self.atoms_, X, int(sparsity or self.sparsity), int(self.batch_size))


def representation_error(D: np.ndarray, X: np.ndarray, sparsity: int, batch: int = 512) -> float:
    """Relative OMP representation error of patches ``X`` (N, n) over atoms ``D`` (n, d)."""
    D = check_array(D, "atoms", 2)
    X = check_array(X, "patches", 2)
    Dn = D / np.maximum(np.linalg.norm(D, axis=0), 1e-30)
    _, _, E = _code(Dn, X, int(sparsity), batch)
    return float(np.sqrt(np.einsum("ij,ij->", E, E, dtype=np.float64) / max(np.einsum("ij,ij->", X, X, dtype=np.float64), 1e-300)))
