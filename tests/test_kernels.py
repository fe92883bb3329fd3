"""Compiled loops: the sorting network sorts, the sparse decode is a CSR product."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp

from lfsim import _kernels


@pytest.mark.parametrize("n", [1, 2, 4, 8, 16])
def test_sorting_network_sorts_every_binary_input(n):
    # the 0-1 principle: a comparator network that sorts all 0/1 inputs sorts everything
    net = _kernels.sorting_network(n)
    for bits in itertools.product((0, 1), repeat=n):
        a = list(bits)
        for i, j in net:
            if a[i] > a[j]:
                a[i], a[j] = a[j], a[i]
        assert a == sorted(a)


def test_sorting_network_sorts_random_and_tied_keys(rng):
    for n in (32, 128):
        net = _kernels.sorting_network(n)
        assert (net[:, 0] < net[:, 1]).all()
        for _ in range(20):
            a = np.round(rng.standard_normal(n), 1)  # many ties
            for i, j in net:
                if a[i] > a[j]:
                    a[i], a[j] = a[j], a[i]
            assert (np.diff(a) >= 0).all()


def test_sorting_network_size_must_be_a_power_of_two():
    with pytest.raises(ValueError, match="power of two"):
        _kernels.sorting_network(12)


def test_csr_rows_dot_equals_sparse_product(rng):
    M = sp.random(40, 300, density=0.05, random_state=1, format="csr", dtype=np.float32)
    DT = rng.standard_normal((300, 57)).astype(np.float32)
    out = np.empty((15, 57), np.float32)
    _kernels.csr_rows_dot(M.indptr, M.indices, M.data, DT, 20, out)
    assert np.allclose(out, (M[20:35] @ DT), atol=1e-5)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_scale_evidence_is_the_log_sum_exp_of_the_scales(dtype):
    rng = np.random.default_rng(3)
    q = (rng.random((3, 7, 5)) * 400).astype(dtype)
    hl = (rng.standard_normal((3, 5)) * 30).astype(dtype)
    e = np.empty((3, 7), dtype)
    cond = np.full((30, 5), 9.0, np.float32)
    rows = np.full((3, 7), -1)
    rows[1, 2], rows[2, 6] = 4, 11
    _kernels.scale_evidence(q, hl, e, cond, rows)
    ld = -0.5 * q.astype(np.float64) - hl[:, None, :]
    ref = np.logaddexp.reduce(ld, axis=2)
    tol = 1e-4 if dtype == np.float32 else 1e-10
    assert np.allclose(e, ref, atol=tol * np.abs(ref).max())
    assert np.allclose(cond[4], ld[1, 2] - ref[1, 2], atol=1e-3) and np.allclose(cond[11], ld[2, 6] - ref[2, 6], atol=1e-3)
    untouched = np.ones(30, bool)
    untouched[[4, 11]] = False
    assert (cond[untouched] == 9.0).all()  # rows without a destination are not written
