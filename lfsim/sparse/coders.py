"""Batched sparse coding: OMP, ORMP, LASSO (exact homotopy and FISTA), reference solvers.

All solvers take a batch of measurements ``Y`` (B, m) and an effective dictionary (one
shared ``A`` or per-patch ``A_b``, see :mod:`lfsim.sparse.ops`) whose columns are
normalised to unit norm, and return codes in the *original* column units.

Problems solved (``a_j`` the normalised columns, ``x`` the normalised coefficients):

* ``omp`` / ``ormp``: greedy ``min ||y - A x||_2 s.t. ||x||_0 <= K`` (stop early when
  ``||y - A x||_2 <= residual_tol``, an absolute residual norm).  OMP picks ``argmax_j |a_j^T r|``; ORMP (optimised OMP, order
  recursive matching pursuit) picks ``argmax_j |a_j^T r| / ||P_perp a_j||``, the atom that
  most reduces the residual.  Both run in *residual form*: an orthonormal basis ``Q`` of
  the selected columns is kept per patch (classical Gram-Schmidt, twice, in one compiled
  loop per iteration), and each iteration costs one ``(B, m) x (m, d)`` GEMM for the
  whole batch.  No ``d x d`` Gram.
* ``lasso`` (paper Eq. 6 in its penalised form, BPDN):
  ``min_x 0.5 ||y - A x||_2^2 + lam ||x||_1`` by the exact homotopy (LARS with the lasso
  modification) path, batched: each step costs one GEMM ``(B, m) x (m, d)``; the
  per-patch bookkeeping (step lengths over the ``d`` atoms, bordered / downdated inverse
  Gram of the active set) runs in compiled loops (:mod:`lfsim._kernels`).  The final
  coefficients are the exact solution of the KKT system on the active set.
* ``fista``: the same problem by FISTA (Beck & Teboulle 2009), two GEMMs per iteration; a
  patch stops when its relative change ``||x_k - x_{k-1}|| / ||x_k||`` is below ``change_tol``.
* ``sklearn-omp``, ``sklearn-lars``, ``spams-omp``, ``spams-lasso``: reference solvers
  behind the same call (per signal, float64).  SPAMS' ``omp`` is forward selection, i.e.
  the reference for ``ormp`` (same supports, tested); scikit-learn's is the one for ``omp``.

Every solve reports per-patch iterations, residual norm and objective, and wall time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import LfsimError, check_array
from .. import _kernels as _k
from .ops import KeyedMatrices, PixelwiseBatch, SharedMatrix

METHODS = ("omp", "ormp", "lasso", "fista", "sklearn-omp", "sklearn-lars", "spams-omp", "spams-lasso")
GREEDY = ("omp", "ormp", "sklearn-omp", "spams-omp")
L1 = ("lasso", "fista", "sklearn-lars", "spams-lasso")
#: the solvers that stop a patch at a residual norm (``residual_tol``)
RESIDUAL_STOP = ("omp", "ormp", "spams-omp")


@dataclass
class SolveStats:
    """Per-patch statistics of one solve, plus its wall time."""

    method: str
    iterations: np.ndarray
    residual: np.ndarray
    objective: np.ndarray
    converged: np.ndarray
    time_s: float = 0.0

    @classmethod
    def empty(cls, method: str) -> "SolveStats":
        z = np.zeros(0)
        return cls(method, z.astype(np.int64), z, z, z.astype(bool), 0.0)

    def summary(self) -> dict:
        n = len(self.iterations)
        return {"method": self.method, "patches": n, "time_s": float(self.time_s),
                "iterations_mean": float(self.iterations.mean()) if n else 0.0,
                "iterations_max": int(self.iterations.max()) if n else 0,
                "residual_mean": float(self.residual.mean()) if n else 0.0,
                "objective_mean": float(self.objective.mean()) if n else 0.0,
                "not_converged": int((~self.converged).sum())}

    @staticmethod
    def concat(parts: list["SolveStats"], method: str | None = None) -> "SolveStats":
        parts = [p for p in parts if p is not None]
        if not parts:
            return SolveStats.empty(method or "none")
        return SolveStats(method or parts[0].method,
                          np.concatenate([p.iterations for p in parts]),
                          np.concatenate([p.residual for p in parts]),
                          np.concatenate([p.objective for p in parts]),
                          np.concatenate([p.converged for p in parts]),
                          float(sum(p.time_s for p in parts)))


@dataclass
class SparseResult:
    """Codes (B, d) as CSR in original column units, and the solve's statistics."""

    codes: sp.csr_matrix
    stats: SolveStats
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------
def _check_problem(op, Y, lam=None, name=""):
    """Measurements (N, m) matching the operator, and a finite lambda >= 0 when given."""
    Y = check_array(Y, "measurements", 2)
    if Y.shape[1] != op.m:
        raise LfsimError(f"measurements have {Y.shape[1]} entries per patch, the dictionary {op.m}")
    if lam is not None and not (np.isfinite(lam) and lam >= 0):
        raise LfsimError(f"{name}: lambda must be finite and >= 0, got {lam}")
    return Y


def _as_op(A):
    if isinstance(A, (SharedMatrix, PixelwiseBatch, KeyedMatrices)):
        return A
    return SharedMatrix(check_array(A, "effective dictionary", 2))


def _to_csr(idx: np.ndarray, val: np.ndarray, d: int) -> sp.csr_matrix:
    """(B, k) indices / values (0 = unused) -> CSR (B, d), duplicates summed."""
    B, k = idx.shape
    nz = val != 0
    counts = nz.sum(1)
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    M = sp.csr_matrix((val[nz].astype(np.float32), idx[nz].astype(np.int32), indptr), shape=(B, d))
    M.sum_duplicates()
    return M


def _solve_padded(G: np.ndarray, rhs: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Solve ``G[b,:n_b,:n_b] x = rhs[b,:n_b]`` for a batch; padding becomes the identity."""
    k = G.shape[1]
    if k == 0:
        return np.zeros_like(rhs)
    pad = np.arange(k)[None, :] >= n[:, None]  # (B, k)
    G = G.copy()
    G[pad[:, :, None] | pad[:, None, :]] = 0.0
    ii = np.arange(k)
    G[:, ii, ii] = np.where(pad, 1.0, G[:, ii, ii])
    r = np.where(pad, 0.0, rhs)
    return np.linalg.solve(G, r[..., None])[..., 0]


# ---------------------------------------------------------------------------------------
# greedy: OMP / ORMP in residual form
# ---------------------------------------------------------------------------------------
def greedy_codes(op, Y: np.ndarray, K: int, residual_tol: float = 0.0, ormp: bool = False):
    """Batched OMP (or ORMP) of ``Y`` (B, m) over the unit-norm columns of ``op``.

    The building block of :func:`omp` / :func:`ormp`, public for dictionary learning.

    Returns
    -------
    idx : ndarray (B, K) int64, selected columns (the first ``nsel[b]`` of row ``b`` are valid)
    coef : ndarray (B, K) float64, coefficients of the *normalised* columns
    nsel : ndarray (B,) int64, atoms selected per row
    residual_norm : ndarray (B,)
    residual : ndarray (B, m) float64, ``Y - A x``
    """
    B, m = Y.shape
    K = int(max(0, min(K, m)))
    R = Y.astype(np.float64)
    ynorm = np.linalg.norm(R, axis=1)
    Q = np.zeros((B, K, m))
    Rt = np.zeros((B, K, K))
    z = np.zeros((B, K))
    idx = np.zeros((B, K), np.int64)
    nsel = np.zeros(B, np.int64)
    active = ynorm > max(residual_tol, 0.0)
    active &= ynorm > 0
    q_out = np.empty((B, m))
    z_out = np.empty(B)
    if ormp:
        C = op.corr(Y.astype(np.float32))
        pn = op.valid_mask(B).astype(np.float32)
        S = np.empty_like(C)
        _k.ormp_downdate(np.arange(B), C, z_out, nsel, C, pn, S, False)  # initial scores only
    thr = 1e-7
    ok = np.empty(B, bool)
    hbuf = np.empty((B, 2 * max(K, 1)))
    for k in range(K):
        act = np.nonzero(active)[0]
        if act.size == 0:
            break
        full = act.size == B
        sel = slice(None) if full else act  # a view, not a copy, while every patch is active
        sop = op if full else op.sub(act)
        if ormp:
            Sa = S[sel]
            j = np.argmax(Sa, 1)
            best = np.sqrt(Sa[np.arange(act.size), j])
        else:
            Ca = sop.corr(R[sel].astype(np.float32))
            j = np.argmax(Ca, 1)
            j2 = np.argmin(Ca, 1)
            ra = np.arange(act.size)
            hi, lo = Ca[ra, j], -Ca[ra, j2]
            j = np.where(hi >= lo, j, j2)
            best = np.maximum(hi, lo)
        a = np.ascontiguousarray(sop.cols(j[:, None])[:, 0, :], np.float64)  # unit norm (or 0 if blocked)
        b = act.size
        _k.omp_update(act, a, j, best.astype(np.float64), k, Q, Rt, z, idx, R, nsel, active, ynorm, thr,
                      float(residual_tol), q_out[:b], z_out[:b], ok[:b], hbuf[:b])
        if ormp:
            okb = ok[:b]
            if not okb.any():
                continue
            rows = act[okb]
            qA = (sop if okb.all() else sop.sub(np.nonzero(okb)[0])).corr(q_out[:b][okb].astype(np.float32))
            _k.ormp_downdate(rows, qA, z_out[:b][okb], j[okb], C, pn, S, True)
    ii = np.arange(K)
    Rp = Rt.copy()
    pad = ii[None, :] >= nsel[:, None]
    Rp[:, ii, ii] = np.where(pad, 1.0, Rp[:, ii, ii])
    xn = np.linalg.solve(Rp, z[..., None])[..., 0] if K else z
    xn[pad] = 0.0
    res = np.linalg.norm(R, axis=1)
    return idx, xn, nsel, res, R


def omp(A, Y, sparsity: int, residual_tol: float = 0.0, ormp: bool = False, batch: int = 1024) -> SparseResult:
    """Batched OMP (or ORMP) in residual form.

    Parameters
    ----------
    A : ndarray (m, d) or an effective dictionary from :mod:`lfsim.sparse.ops`
    Y : ndarray (B, m)
    sparsity : int
        Maximum number of atoms K per patch (capped at m).
    residual_tol : float
        Stop a patch when its residual norm is ``<= residual_tol`` (absolute).
    """
    op = _as_op(A)
    Y = _check_problem(op, Y)
    if int(sparsity) != sparsity or sparsity < 0:
        raise LfsimError(f"sparsity must be a non-negative integer, got {sparsity}")
    t0 = time.perf_counter()
    B = Y.shape[0]
    parts_idx, parts_val, its, res = [], [], [], []
    for s in range(0, B, batch):
        rows = np.arange(s, min(B, s + batch))
        sop = op.sub(rows)
        idx, xn, nsel, r, _ = greedy_codes(sop, Y[rows], int(sparsity), float(residual_tol), ormp)
        scale = sop.col_scale(idx)
        parts_idx.append(idx)
        parts_val.append((xn * scale).astype(np.float32))
        its.append(nsel)
        res.append(r)
    K = max((p.shape[1] for p in parts_idx), default=0)
    idx = np.concatenate([np.pad(p, ((0, 0), (0, K - p.shape[1]))) for p in parts_idx]) if B else np.zeros((0, K), int)
    val = np.concatenate([np.pad(p, ((0, 0), (0, K - p.shape[1]))) for p in parts_val]) if B else np.zeros((0, K))
    res = np.concatenate(res) if B else np.zeros(0)
    its = np.concatenate(its) if B else np.zeros(0, int)
    codes = _to_csr(idx, val, op.d)
    # a greedy solve always terminates: K atoms, residual <= residual_tol, or no correlated atom left
    st = SolveStats("ormp" if ormp else "omp", its, res, 0.5 * res ** 2, np.ones(B, bool),
                    time.perf_counter() - t0)
    return SparseResult(codes, st)


# ---------------------------------------------------------------------------------------
# exact L1: batched homotopy (LARS with the lasso modification)
# ---------------------------------------------------------------------------------------
def _lars_chunk(op, Y: np.ndarray, lam: float, max_steps: int, kmax: int):
    B, m = Y.shape
    kmax = int(min(kmax, m))
    rowsB = np.arange(B)
    blocked = ~op.valid_mask(B)  # atoms that may not join: invalid, active or banned
    c = op.corr(Y.astype(np.float32))
    c[blocked] = 0.0
    ac = np.abs(c)
    j0 = np.argmax(ac, 1)
    lam_cur = ac[rowsB, j0].astype(np.float64)
    del ac
    kc = max(kmax, 1)
    idx = np.full((B, kc), -1, np.int64)
    x = np.zeros((B, kc))
    cols = np.zeros((B, kc, m), np.float32)  # active columns (exact: the operator's are float32)
    Gi = np.zeros((B, kc, kc))  # inverse Gram of the active columns, bordered / downdated
    nact = np.zeros(B, np.int64)
    steps = np.zeros(B, np.int64)
    converged = lam_cur <= lam
    done = converged.copy()
    start = np.nonzero(~done)[0]
    if start.size and kmax > 0:
        cols[start, 0] = op.sub(start).cols(j0[start, None])[:, 0]
        c0 = cols[start, 0].astype(np.float64)
        Gi[start, 0, 0] = 1.0 / np.maximum(np.einsum("bm,bm->b", c0, c0), 1e-30)
        idx[start, 0] = j0[start]
        blocked[start, j0[start]] = True
        nact[start] = 1
    elif kmax == 0:
        done[:] = True
    last_drop = np.full(B, -1, np.int64)
    w = np.zeros((B, kc))
    w_ok = np.zeros(B, bool)
    u = np.zeros((B, m))
    T = np.empty((B, op.d), np.float32)
    event = np.zeros(B, np.int64)
    for _ in range(max_steps):
        act = np.nonzero(~done)[0]
        b = act.size
        if b == 0:
            break
        _k.lars_direction(act, Gi, idx, c, cols, nact, w, w_ok, u[:b])
        a = op.sub(act).corr(u[:b].astype(np.float32))
        _k.lars_candidates(act, a, c, blocked, last_drop, lam_cur, T[:b])
        jj = np.argmin(T[:b], 1)
        _k.lars_step(act, a, c, lam_cur, float(lam), x, w, nact, T[np.arange(b), jj], last_drop, event[:b])
        steps[act] += 1
        ev = event[:b]
        fin = act[ev == 0]
        done[fin] = True
        converged[fin] = True
        done[act[ev == 3]] = True  # no event left: lam_cur cannot decrease further
        dr = np.nonzero(ev == 1)[0]
        if dr.size:
            _k.lars_drop(act[dr], idx, x, cols, Gi, nact, blocked, last_drop, w_ok)
        jr = np.nonzero(ev == 2)[0]
        if jr.size:
            newc = np.ascontiguousarray(op.sub(act[jr]).cols(jj[jr, None])[:, 0], np.float32)
            _k.lars_join(act[jr], jj[jr], newc, idx, x, cols, Gi, nact, blocked, done, kmax, c, w, w_ok)
    # exact coefficients on the final active set: A_S^T A_S x = A_S^T y - lam_end * sign
    lam_end = np.where(converged, lam, lam_cur)
    k = int(nact.max()) if B else 0
    Y64 = Y.astype(np.float64)
    if k:
        AS = cols[:, :k].astype(np.float64)
        G = np.matmul(AS, AS.transpose(0, 2, 1))
        sgn = np.sign(x[:, :k])
        sgn[idx[:, :k] < 0] = 0.0
        rhs = np.matmul(AS, Y64[:, :, None])[..., 0] - lam_end[:, None] * sgn
        xe = _solve_padded(G, rhs, nact)
        # keep the exact refit only where it preserves the signs of the path (it should)
        okr = np.all((np.sign(xe) == sgn) | (sgn == 0), axis=1)
        x[:, :k] = np.where(okr[:, None], xe, x[:, :k])
        x[:, :k][idx[:, :k] < 0] = 0.0
        r = Y64 - np.matmul(x[:, None, :k], AS)[:, 0]
    else:
        r = Y64
    res = np.linalg.norm(r, axis=1)
    obj = 0.5 * res ** 2 + lam * np.abs(x).sum(1)
    return np.maximum(idx, 0), np.where(idx >= 0, x, 0.0), steps, res, obj, converged


def lasso(A, Y, lam: float, max_steps: int | None = None, max_active: int | None = None,
          batch: int = 128) -> SparseResult:
    """Exact batched LASSO ``min 0.5||y - A x||^2 + lam ||x||_1`` by the homotopy path.

    ``lam`` is in the units of the normalised columns (``lam >= max|A^T y|`` gives 0).
    ``max_active`` caps the active set (default ``m``); ``max_steps`` caps path steps
    (default ``4 m + 50``).  Patches stopped by a cap are reported as not converged.
    ``batch`` patches share each step's GEMM; small batches keep the per-patch state
    (inverse Gram and active columns) in cache (128 was fastest at the paper size).
    """
    op = _as_op(A)
    Y = _check_problem(op, Y, lam, "lasso")
    ms = int(max_steps) if max_steps is not None else 4 * op.m + 50
    ka = int(max_active) if max_active is not None else op.m
    t0 = time.perf_counter()
    B = Y.shape[0]
    P = []
    for s in range(0, B, batch):
        rows = np.arange(s, min(B, s + batch))
        sop = op.sub(rows)
        idx, xn, steps, res, obj, conv = _lars_chunk(sop, Y[rows], float(lam), ms, ka)
        scale = sop.col_scale(idx)
        P.append((idx, (xn * scale).astype(np.float32), steps, res, obj, conv))
    K = max((p[0].shape[1] for p in P), default=0)
    cat = lambda i: np.concatenate([np.pad(p[i], ((0, 0), (0, K - p[i].shape[1]))) for p in P])  # noqa: E731
    if B:
        codes = _to_csr(cat(0), cat(1), op.d)
        st = SolveStats("lasso", *(np.concatenate([p[i] for p in P]) for i in (2, 3, 4, 5)),
                        time_s=time.perf_counter() - t0)
    else:
        codes = sp.csr_matrix((0, op.d), dtype=np.float32)
        st = SolveStats.empty("lasso")
    return SparseResult(codes, st)


# ---------------------------------------------------------------------------------------
# FISTA
# ---------------------------------------------------------------------------------------
def fista(A, Y, lam: float, max_iter: int = 300, change_tol: float = 1e-4, batch: int = 1024) -> SparseResult:
    """Batched FISTA for ``min 0.5||y - A x||^2 + lam ||x||_1`` (normalised columns).

    Stops a batch when every patch's relative change ``||x_k - x_{k-1}|| / ||x_k||`` is
    below ``change_tol`` or after ``max_iter`` iterations.
    """
    op = _as_op(A)
    Y = _check_problem(op, Y, lam, "fista")
    t0 = time.perf_counter()
    B = Y.shape[0]
    rows_codes, its_all, res_all, obj_all, conv_all = [], [], [], [], []
    for s in range(0, B, batch):
        rows = np.arange(s, min(B, s + batch))
        sop = op.sub(rows)
        y = Y[rows]
        b = len(rows)
        L = np.maximum(sop.lipschitz(b), 1e-12).astype(np.float32)[:, None]
        x = np.zeros((b, op.d), np.float32)
        zv = x.copy()
        t = 1.0
        its = np.full(b, max_iter, np.int64)
        conv = np.zeros(b, bool)
        thr = (np.float32(lam) / L).astype(np.float32)
        for it in range(max_iter):
            g = sop.corr(sop.matvec(zv) - y)
            v = zv - g / L
            xn = np.sign(v) * np.maximum(np.abs(v) - thr, 0.0)
            t1 = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
            zv = xn + np.float32((t - 1.0) / t1) * (xn - x)
            dx = np.linalg.norm(xn - x, axis=1)
            nx = np.linalg.norm(xn, axis=1)
            newly = ~conv & (dx <= change_tol * np.maximum(nx, 1e-30))
            its[newly] = it + 1
            conv |= newly
            x, t = xn, t1
            if conv.all():
                break
        x[~np.isfinite(x)] = 0.0
        r = y - sop.matvec(x)
        res = np.linalg.norm(r.astype(np.float64), axis=1)
        obj = 0.5 * res ** 2 + lam * np.abs(x).sum(1)
        rows_codes.append(sp.csr_matrix(x * sop.scale))
        its_all.append(its); res_all.append(res); obj_all.append(obj); conv_all.append(conv)
    codes = sp.vstack(rows_codes).tocsr() if rows_codes else sp.csr_matrix((0, op.d), dtype=np.float32)
    st = SolveStats("fista", *(np.concatenate(a) if a else np.zeros(0) for a in (its_all, res_all, obj_all)),
                    np.concatenate(conv_all) if conv_all else np.zeros(0, bool), time.perf_counter() - t0)
    return SparseResult(codes, st)


# ---------------------------------------------------------------------------------------
# reference solvers (per signal, float64)
# ---------------------------------------------------------------------------------------
def _dense_groups(op):
    """(rows, normalised A (m, d) float64, its column scale) for each distinct matrix."""
    if isinstance(op, SharedMatrix):
        yield np.arange(-1, 0), op.An.astype(np.float64), op.scale
    elif isinstance(op, KeyedMatrices):
        for k, g in op.groups():
            yield g, op.mats[k].An.astype(np.float64), op.mats[k].scale
    else:
        for b in range(op.B):
            s = op.sub(np.array([b]))
            yield np.array([b]), s.cols(np.arange(op.d)[None, :])[0].T.astype(np.float64), s.scale[0]


def _reference(method: str, op, Y: np.ndarray, sparsity: int, lam: float, residual_tol: float) -> SparseResult:
    t0 = time.perf_counter()
    B, m = Y.shape
    X = np.zeros((B, op.d))
    its = np.zeros(B, np.int64)
    if method.startswith("spams"):
        try:
            import spams
        except Exception as e:  # pragma: no cover - depends on the install
            raise LfsimError(f"{method}: SPAMS is not installed (pip install spams-bin): {e}") from None
    Xs = np.zeros((B, op.d))
    for g, A, scale in _dense_groups(op):
        if len(g) and g[0] < 0:
            g = np.arange(B)
        valid = np.linalg.norm(A, axis=0) > 0.5
        Av = np.asfortranarray(A[:, valid])
        Yg = Y[g].astype(np.float64)
        if method == "sklearn-omp":
            from sklearn.linear_model import orthogonal_mp
            K = max(1, min(int(sparsity), m, Av.shape[1]))
            Xg = np.atleast_2d(orthogonal_mp(Av, Yg.T, n_nonzero_coefs=K, precompute=False).T)
        elif method == "sklearn-lars":
            from sklearn.linear_model import LassoLars
            Xg = np.zeros((len(g), Av.shape[1]))
            for i, yy in enumerate(Yg):
                est = LassoLars(alpha=lam / m, fit_intercept=False, max_iter=4 * m + 50)
                est.fit(Av, yy)
                Xg[i] = est.coef_
        elif method == "spams-omp":
            K = max(1, min(int(sparsity), m, Av.shape[1]))
            Xg = spams.omp(np.asfortranarray(Yg.T), Av, L=K, eps=float(residual_tol) ** 2,
                           numThreads=-1).toarray().T if residual_tol else \
                spams.omp(np.asfortranarray(Yg.T), Av, L=K, numThreads=-1).toarray().T
        elif method == "spams-lasso":
            Xg = spams.lasso(np.asfortranarray(Yg.T), D=Av, lambda1=float(lam), mode=2,
                             numThreads=-1).toarray().T
        else:  # pragma: no cover
            raise LfsimError(f"unknown reference solver {method!r}")
        X[np.ix_(g, np.nonzero(valid)[0])] = Xg
        Xs[g] = X[g] * scale[None, :]
        its[g] = (Xg != 0).sum(1)
    R = Y - op.matvec(X.astype(np.float32))
    res = np.linalg.norm(R.astype(np.float64), axis=1)
    obj = 0.5 * res ** 2 + (lam * np.abs(X).sum(1) if method in L1 else 0.0)
    st = SolveStats(method, its, res, obj, np.ones(B, bool), time.perf_counter() - t0)
    return SparseResult(sp.csr_matrix(Xs.astype(np.float32)), st)


def sparse_code(A, Y, method: str = "omp", sparsity: int = 16, lam: float | None = None, residual_tol: float = 0.0,
                max_iter: int = 300, change_tol: float = 1e-4, batch: int | None = None) -> SparseResult:
    """Sparse codes of measurements ``Y`` (B, m) over ``A`` (m, d) by any of :data:`METHODS`.

    ``lam`` is required by the L1 methods; ``sparsity`` by the greedy ones.  ``residual_tol``
    is the absolute residual norm at which the greedy solvers stop a patch (0: after
    ``sparsity`` atoms); ``max_iter`` and ``change_tol`` (the relative change of the codes)
    stop FISTA.  A setting the chosen method does not use is refused.
    """
    if method not in METHODS:
        raise LfsimError(f"unknown solver {method!r}; known: {', '.join(METHODS)}")
    op = _as_op(A)
    Y = _check_problem(op, Y)
    if method in L1 and lam is None:
        raise LfsimError(f"solver {method!r} needs lam (the L1 weight)")
    if not (np.isfinite(residual_tol) and residual_tol >= 0):
        raise LfsimError(f"residual_tol must be finite and >= 0, got {residual_tol}")
    if residual_tol and method not in RESIDUAL_STOP:
        raise LfsimError(f"solver {method!r} has no residual stop (residual_tol applies to "
                         f"{', '.join(RESIDUAL_STOP)})")
    if not (np.isfinite(change_tol) and change_tol > 0):
        raise LfsimError(f"change_tol must be finite and > 0, got {change_tol}")
    kw = {} if batch is None else {"batch": int(batch)}
    if method in ("omp", "ormp"):
        return omp(op, Y, sparsity, residual_tol, ormp=method == "ormp", **kw)
    if method == "lasso":
        return lasso(op, Y, float(lam), **kw)
    if method == "fista":
        return fista(op, Y, float(lam), max_iter=max_iter, change_tol=change_tol, **kw)
    return _reference(method, op, Y, sparsity, float(lam or 0.0), residual_tol)
