"""Stiff and extreme cases: coherent dictionaries, blocked atoms, extreme lambda, K > m,
zero and saturated measurements.  No NaN may ever reach an output."""

import numpy as np
import pytest

from lfsim.sparse import sparse_code
from lfsim.sparse.ops import SharedMatrix

ALL = ["omp", "ormp", "lasso", "fista"]


def finite(r):
    return np.isfinite(r.codes.toarray()).all() and np.isfinite(r.stats.residual).all() and \
        np.isfinite(r.stats.objective).all()


@pytest.mark.parametrize("method", ALL)
def test_duplicate_and_near_parallel_atoms(rng, method):
    A = rng.standard_normal((30, 60)).astype(np.float32)
    A[:, 1] = A[:, 0]                       # exact duplicate
    A[:, 2] = A[:, 0] + 1e-6 * rng.standard_normal(30).astype(np.float32)  # near-parallel
    A[:, 3] = -2 * A[:, 0]                  # anti-parallel, other norm
    Y = np.stack([2 * A[:, 0] + A[:, 10], rng.standard_normal(30).astype(np.float32)])
    r = sparse_code(A, Y, method, sparsity=6, lam=0.05, max_iter=3000)
    assert finite(r)
    # the first signal is exactly 2 atoms (one of them duplicated 4 ways): fitted well
    assert r.stats.residual[0] < 0.05 * np.linalg.norm(Y[0])


@pytest.mark.parametrize("method", ALL)
def test_zero_columns_get_zero_codes(rng, method):
    A = rng.standard_normal((20, 40)).astype(np.float32)
    A[:, :10] = 0  # the mask blocks these atoms entirely
    op = SharedMatrix(A)
    assert not op.valid[:10].any() and op.valid[10:].all()
    Y = rng.standard_normal((5, 20)).astype(np.float32)
    r = sparse_code(A, Y, method, sparsity=5, lam=0.1)
    X = r.codes.toarray()
    assert finite(r) and not X[:, :10].any()


def test_all_zero_matrix_and_measurements(rng):
    Z = np.zeros((10, 20), np.float32)
    Y = rng.standard_normal((3, 10)).astype(np.float32)
    for method in ALL:
        r = sparse_code(Z, Y, method, sparsity=3, lam=0.1)
        assert finite(r) and r.codes.nnz == 0
        r = sparse_code(rng.standard_normal((10, 20)), np.zeros((3, 10)), method, sparsity=3, lam=0.1)
        assert finite(r) and r.codes.nnz == 0


@pytest.mark.parametrize("method", ["omp", "ormp", "lasso"])
def test_sparsity_larger_than_m_fits_exactly(rng, method):
    A = rng.standard_normal((12, 40)).astype(np.float32)
    Y = rng.standard_normal((6, 12)).astype(np.float32)
    r = sparse_code(A, Y, method, sparsity=50, lam=1e-9)
    assert finite(r)
    assert (r.stats.iterations <= (12 if method != "lasso" else 10 ** 6)).all()
    assert r.stats.residual.max() < 1e-3 * np.linalg.norm(Y, axis=1).max()
    assert (np.diff(r.codes.indptr) <= 12).all()  # at most m atoms


def test_lambda_extremes(rng):
    A = rng.standard_normal((20, 50)).astype(np.float32)
    Y = rng.standard_normal((4, 20)).astype(np.float32)
    for method in ("lasso", "fista"):
        big = sparse_code(A, Y, method, lam=1e6)
        assert big.codes.nnz == 0 and finite(big)
        tiny = sparse_code(A, Y, method, lam=0.0, max_iter=3000)
        assert finite(tiny)
    tiny = sparse_code(A, Y, "lasso", lam=0.0)
    assert tiny.stats.residual.max() < 1e-3 * np.linalg.norm(Y, axis=1).max()


def test_saturated_measurements(rng):
    A = np.abs(rng.standard_normal((20, 50))).astype(np.float32)
    Y = np.ones((4, 20), np.float32)  # every pixel clipped at the white level
    for method in ALL:
        r = sparse_code(A, Y, method, sparsity=5, lam=0.01)
        assert finite(r)
        assert r.stats.residual.max() < np.linalg.norm(Y[0])
