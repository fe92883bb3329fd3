"""Batched sparse solvers: planted truth, equality with reference solvers, LASSO optimality."""

import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.sparse import PixelwiseBatch, sparse_code
from lfsim.sparse.ops import KeyedMatrices, SharedMatrix


def planted(rng, m=60, d=200, B=200, k=5):
    A = rng.standard_normal((m, d)).astype(np.float32)
    X = np.zeros((B, d), np.float32)
    for b in range(B):
        X[b, rng.choice(d, k, replace=False)] = np.sign(rng.standard_normal(k)) * rng.uniform(1, 3, k)
    return A, X, X @ A.T


def kkt_violation(An, Y, Xn, lam):
    """max over j of the violation of |a_j^T r| <= lam (equality with sign on the support)."""
    C = (Y.astype(np.float64) - Xn.astype(np.float64) @ An.T.astype(np.float64)) @ An.astype(np.float64)
    off = np.where(Xn == 0, np.maximum(np.abs(C) - lam, 0), 0).max()
    on = np.where(Xn != 0, np.abs(C - lam * np.sign(Xn)), 0).max()
    return off, on


@pytest.mark.parametrize("method", ["omp", "ormp"])
def test_greedy_recovers_planted_codes_exactly(rng, method):
    A, X, Y = planted(rng)
    r = sparse_code(A, Y, method, sparsity=5)
    assert np.abs(r.codes.toarray() - X).max() < 1e-4 * np.abs(X).max()
    assert r.stats.residual.max() < 1e-4 * np.linalg.norm(Y, axis=1).max()
    assert (r.stats.iterations == 5).all()
    assert r.stats.time_s > 0


@pytest.mark.parametrize("method", ["lasso", "fista"])
def test_l1_recovers_planted_support(rng, method):
    A, X, Y = planted(rng, B=60, k=4)
    r = sparse_code(A, Y, method, lam=1e-2, max_iter=20000, **({"change_tol": 1e-7} if method == "fista" else {}))
    Xr = r.codes.toarray()
    # small lambda: the support is recovered and the values are biased by at most ~lam
    assert np.abs(Xr - X).max() < 1e-2 * np.abs(X).max()
    assert ((np.abs(Xr) > 1e-2) == (X != 0)).all()


def test_lasso_satisfies_kkt_conditions(rng):
    A, X, Y = planted(rng, m=40, d=120, B=80, k=12)  # not exactly recoverable: a real path
    Y = Y + 0.1 * rng.standard_normal(Y.shape).astype(np.float32)
    op = SharedMatrix(A)
    for lam in (0.05, 0.5, 3.0):
        r = sparse_code(A, Y, "lasso", lam=lam)
        Xn = r.codes.toarray() / op.scale  # normalised coefficients
        off, on = kkt_violation(op.An, Y, Xn, lam)
        assert off < 1e-3 * max(lam, 1) and on < 1e-3 * max(lam, 1), (lam, off, on)
        assert r.stats.converged.all()


def test_lasso_long_paths_with_drops_on_a_coherent_dictionary(rng):
    # pairs of near-parallel atoms and a small lambda: long paths (active sets beyond the
    # 16 atoms after which the direction is recomputed in full) with atoms leaving them
    A0 = rng.standard_normal((40, 100)).astype(np.float32)
    A = np.concatenate([A0, A0 + 0.05 * rng.standard_normal(A0.shape).astype(np.float32)], 1)
    Y = rng.standard_normal((60, 40)).astype(np.float32)
    op = SharedMatrix(A)
    lam = 0.02
    r = sparse_code(A, Y, "lasso", lam=lam)
    nnz = np.diff(r.codes.indptr)
    assert nnz.max() > 16 and (r.stats.iterations > nnz).any()  # drops happened
    off, on = kkt_violation(op.An, Y, r.codes.toarray() / op.scale, lam)
    assert off < 1e-3 and on < 1e-3, (off, on)
    ref = sparse_code(A, Y, "sklearn-lars", lam=lam)
    assert np.allclose(r.stats.objective, ref.stats.objective, rtol=1e-4)


def test_lasso_equals_reference_solvers(rng):
    A, X, Y = planted(rng, m=40, d=120, B=40, k=10)
    Y = Y + 0.05 * rng.standard_normal(Y.shape).astype(np.float32)
    ours = sparse_code(A, Y, "lasso", lam=0.3)
    ref = sparse_code(A, Y, "sklearn-lars", lam=0.3)
    # tolerance: float32 effective dictionary, coefficients of order 1
    assert np.abs(ours.codes.toarray() - ref.codes.toarray()).max() < 1e-3
    assert np.allclose(ours.stats.objective, ref.stats.objective, rtol=1e-4)
    fi = sparse_code(A, Y, "fista", lam=0.3, max_iter=20000, change_tol=1e-8)
    assert np.allclose(fi.stats.objective, ours.stats.objective, rtol=1e-3)
    assert (ours.stats.objective <= fi.stats.objective * (1 + 1e-5)).all()


def test_omp_equals_reference_solvers(rng):
    A = rng.standard_normal((50, 150)).astype(np.float32)
    Y = rng.standard_normal((40, 50)).astype(np.float32)  # dense signals: K steps of real choices
    ours = sparse_code(A, Y, "omp", sparsity=8).codes.toarray()
    sk = sparse_code(A, Y, "sklearn-omp", sparsity=8).codes.toarray()
    assert np.abs(ours - sk).max() < 1e-4  # same supports, float32 vs float64 coefficients


def test_spams_reference(rng):
    pytest.importorskip("spams")
    A, X, Y = planted(rng, B=30)
    assert np.abs(sparse_code(A, Y, "spams-omp", sparsity=5).codes.toarray() - X).max() < 1e-4
    a = sparse_code(A, Y, "spams-lasso", lam=0.2).codes.toarray()
    b = sparse_code(A, Y, "lasso", lam=0.2).codes.toarray()
    assert np.abs(a - b).max() < 1e-3


def test_spams_omp_is_ormp(rng):
    # SPAMS' ``omp`` is forward selection (ORMP): on dense signals it picks lfsim's ORMP
    # supports, not OMP's
    pytest.importorskip("spams")
    A = rng.standard_normal((50, 300)).astype(np.float32)
    A /= np.linalg.norm(A, axis=0)
    Y = rng.standard_normal((40, 50)).astype(np.float32)
    sup = {n: [set(sparse_code(A, Y, n, sparsity=8).codes[i].indices) for i in range(len(Y))]
           for n in ("spams-omp", "ormp", "omp")}
    assert sup["spams-omp"] == sup["ormp"]
    assert sup["spams-omp"] != sup["omp"]


def test_ormp_not_worse_than_omp_on_coherent_dictionary(rng):
    A = rng.standard_normal((30, 100)).astype(np.float32)
    A[:, 50:] = A[:, :50] + 0.3 * rng.standard_normal((30, 50)).astype(np.float32)
    Y = rng.standard_normal((100, 30)).astype(np.float32)
    o = sparse_code(A, Y, "omp", sparsity=6).stats.residual
    r = sparse_code(A, Y, "ormp", sparsity=6).stats.residual
    assert r.mean() <= o.mean() * 1.001


def pixelwise_dense(W, D):
    """Dense per-patch A_b = Phi_b D from (B, S, P, VU) weights (the definition)."""
    B, S, P, VU = W.shape
    out = []
    for b in range(B):
        Phi = np.zeros((S, P, P, VU), np.float32)
        for s in range(S):
            Phi[s, np.arange(P), np.arange(P)] = W[b, s]
        out.append(Phi.reshape(S * P, P * VU) @ D)
    return out


@pytest.mark.parametrize("method", ["omp", "ormp", "lasso", "fista"])
def test_untiled_batch_equals_per_patch_solves(rng, method):
    P, VU, d, B, S = 9, 4, 40, 12, 2
    D = rng.standard_normal((P * VU, d)).astype(np.float32)
    W = rng.random((B, S, P, VU)).astype(np.float32)
    W[0, :, :, 0] = 0  # some atoms see a partly opaque mask
    W[1] = 0           # a fully opaque patch: every projected atom is zero
    op = PixelwiseBatch(D, W)
    Y = rng.standard_normal((B, S * P)).astype(np.float32)
    Y[1] = 0
    kw = dict(sparsity=4, lam=0.3, max_iter=20000)
    r = sparse_code(op, Y, method, **kw).codes.toarray()
    dense = pixelwise_dense(W, D)
    for b in range(B):
        rb = sparse_code(dense[b], Y[b:b + 1], method, **kw).codes.toarray()[0]
        assert np.abs(r[b] - rb).max() < (1e-4 if method != "fista" else 1e-2), (method, b)
    assert not r[1].any()


def test_keyed_matrices_equal_separate_solves(rng):
    mats = [rng.standard_normal((20, 50)).astype(np.float32) for _ in range(3)]
    keys = rng.integers(0, 3, 30)
    Y = rng.standard_normal((30, 20)).astype(np.float32)
    op = KeyedMatrices([SharedMatrix(M) for M in mats], keys)
    for method in ("omp", "lasso"):
        r = sparse_code(op, Y, method, sparsity=4, lam=0.2).codes.toarray()
        for b in range(30):
            rb = sparse_code(mats[keys[b]], Y[b:b + 1], method, sparsity=4, lam=0.2).codes.toarray()[0]
            assert np.abs(r[b] - rb).max() < 1e-4


def test_bad_input_raises_clear_errors(rng):
    A = rng.standard_normal((10, 20)).astype(np.float32)
    Y = rng.standard_normal((3, 10)).astype(np.float32)
    with pytest.raises(LfsimError, match="unknown solver"):
        sparse_code(A, Y, "magic")
    with pytest.raises(LfsimError, match="needs lam"):
        sparse_code(A, Y, "lasso")
    with pytest.raises(LfsimError, match="entries per patch"):
        sparse_code(A, Y[:, :5], "omp")
    Yn = Y.copy()
    Yn[0, 0] = np.nan
    with pytest.raises(LfsimError, match="NaN"):
        sparse_code(A, Yn, "omp")
    with pytest.raises(LfsimError, match="lambda"):
        sparse_code(A, Y, "lasso", lam=-1)


def test_each_stopping_rule_has_one_name_and_is_refused_where_it_does_not_apply(rng):
    """``residual_tol`` is an absolute residual norm (greedy solvers stop there: every patch
    that needs fewer atoms ends at or below it); FISTA's ``change_tol`` is a relative change
    of its codes; a rule given to a solver that has no such stop is refused."""
    A, X, Y = planted(rng, k=8)
    target = 0.5 * float(np.linalg.norm(Y, axis=1).min())
    r = sparse_code(A, Y, "omp", sparsity=60, residual_tol=target)
    assert np.all(r.stats.residual <= target * (1 + 1e-5))
    assert r.stats.iterations.max() < 60  # it stopped early, at the residual
    loose = sparse_code(A, Y, "fista", lam=0.1, max_iter=5000, change_tol=1e-2)
    tight = sparse_code(A, Y, "fista", lam=0.1, max_iter=5000, change_tol=1e-7)
    assert loose.stats.iterations.mean() < tight.stats.iterations.mean()
    for method in ("lasso", "fista", "sklearn-omp"):
        with pytest.raises(LfsimError, match="no residual stop"):
            sparse_code(A, Y, method, sparsity=5, lam=0.1, residual_tol=0.1)
    with pytest.raises(LfsimError, match="change_tol"):
        sparse_code(A, Y, "fista", lam=0.1, change_tol=0)
