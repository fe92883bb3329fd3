"""Dictionaries: analytic bases, the file format, the learner's estimator API."""

import numpy as np
import pytest

from lfsim.atoms import Dictionary, DictionaryLearner, analytic_dictionary, dct4, haar4, pca_basis
from lfsim.atoms.bases import haar_matrix
from lfsim.atoms.learn import representation_error
from lfsim.errors import LfsimError


@pytest.mark.parametrize("basis", [dct4, haar4])
def test_analytic_bases_are_orthonormal(basis):
    B = basis((3, 3, 2, 5)).astype(np.float64)
    assert B.shape == (90, 90)
    assert np.allclose(B.T @ B, np.eye(90), atol=1e-5)


@pytest.mark.parametrize("n", [1, 2, 5, 8, 11])
def test_haar_1d(n):
    H = haar_matrix(n)
    assert np.allclose(H.T @ H, np.eye(n), atol=1e-12)
    assert np.allclose(H[:, 0], 1 / np.sqrt(n))
    if n > 1:
        assert np.allclose(H[:, 1:].sum(0), 0, atol=1e-12)  # zero-mean steps


def test_pca_basis_orders_energy(rng):
    X = rng.standard_normal((2000, 12)).astype(np.float32) * np.linspace(3, 0.1, 12).astype(np.float32)
    P = pca_basis(X).astype(np.float64)
    assert np.allclose(P.T @ P, np.eye(12), atol=1e-5)
    e = ((X @ P) ** 2).mean(0)
    assert (np.diff(e) <= 1e-6).all()


def test_dictionary_file_round_trip(tmp_path, rng):
    D = Dictionary(rng.standard_normal((3 * 3 * 2 * 2, 50)).astype(np.float32), (3, 3, 2, 2),
                   {"kind": "learned", "sources": ["a", "b"], "learner": {"sparsity": 4}})
    f = tmp_path / "d.npz"
    D.save(str(f))
    E = Dictionary.load(str(f))
    assert np.array_equal(D.atoms, E.atoms) and E.patch_shape == (3, 3, 2, 2)
    assert E.meta["sources"] == ["a", "b"] and abs(E.overcompleteness - 50 / 36) < 1e-12
    (tmp_path / "bad.npz").write_bytes(b"nonsense")
    with pytest.raises(LfsimError, match="not a dictionary"):
        Dictionary.load(str(tmp_path / "bad.npz"))
    with pytest.raises(LfsimError, match="rows"):
        Dictionary(np.zeros((10, 3)), (3, 3, 2, 2))
    with pytest.raises(LfsimError, match="no such"):
        Dictionary.load(str(tmp_path / "missing.npz"))


def test_analytic_dictionary_names():
    assert analytic_dictionary("dct", (3, 3, 2, 2)).d == 36
    assert analytic_dictionary("haar", (3, 3, 2, 2)).meta["kind"] == "haar"
    with pytest.raises(LfsimError, match="unknown analytic"):
        analytic_dictionary("wavelet9", (3, 3, 2, 2))


def planted(rng, n=40, d=80, N=3000, k=3):
    D0 = rng.standard_normal((n, d))
    D0 /= np.linalg.norm(D0, axis=0)
    X = np.zeros((N, d))
    for i in range(N):
        X[i, rng.choice(d, k, replace=False)] = rng.standard_normal(k)
    return D0, (X @ D0.T).astype(np.float32)


def test_learner_recovers_planted_dictionary(rng):
    D0, Y = planted(rng)
    est = DictionaryLearner(n_atoms=80, sparsity=3, n_iter=25, random_state=0).fit(Y)
    assert est.components_.shape == (80, 40)
    assert np.allclose(np.linalg.norm(est.components_, axis=1), 1, atol=1e-4)
    match = np.abs(D0.T @ est.atoms_).max(1)
    assert (match > 0.99).mean() > 0.8  # most atoms found (measured 0.9 here)
    assert est.error_[-1] < 0.5 * est.error_[0]
    assert all(b <= a * 1.05 for a, b in zip(est.error_, est.error_[1:]))


def test_learner_estimator_api(rng):
    from sklearn.base import clone

    _, Y = planted(rng, N=600)
    est = DictionaryLearner(n_atoms=60, sparsity=3, n_iter=3, random_state=1)
    assert clone(est).get_params() == est.get_params()
    a = est.fit(Y)
    assert a is est and est.n_iter_ == 3
    codes = est.transform(Y[:10])
    assert codes.shape == (10, 60) and ((codes != 0).sum(1) <= 3).all()
    b = DictionaryLearner(n_atoms=60, sparsity=3, n_iter=3, random_state=1).fit(Y)
    assert np.array_equal(a.atoms_, b.atoms_)  # random_state makes it deterministic
    pf = DictionaryLearner(n_atoms=60, sparsity=3, random_state=1)
    for i in range(3):
        pf.partial_fit(Y[i * 200:(i + 1) * 200])
    assert pf.n_iter_ == 3 and pf.components_.shape == (60, 40)
    assert pf.representation_error(Y) < 1.0
    with pytest.raises(LfsimError, match="features"):
        est.transform(Y[:, :10])
    with pytest.raises(LfsimError, match="n_atoms"):
        DictionaryLearner(n_atoms=0).fit(Y)


@pytest.mark.parametrize("overcomplete", [0.5, 2.0, 10.0])
def test_learner_any_overcompleteness(rng, overcomplete):
    Y = rng.standard_normal((300, 16)).astype(np.float32)
    d = int(16 * overcomplete)
    est = DictionaryLearner(n_atoms=d, sparsity=2, n_iter=2, random_state=0).fit(Y)
    assert est.atoms_.shape == (16, d) and np.isfinite(est.atoms_).all()


def test_representation_error_orthonormal_full_sparsity(rng):
    X = rng.standard_normal((50, 36)).astype(np.float32)
    assert representation_error(dct4((3, 3, 2, 2)), X, 36) < 1e-4


def test_sklearn_check_estimator():
    from sklearn.utils.estimator_checks import check_estimator

    res = check_estimator(DictionaryLearner(n_atoms=5, sparsity=2, n_iter=2, random_state=0), on_fail=None)
    failed = [(r["check_name"], str(r["exception"])[:100]) for r in res if r["status"] == "failed"]
    assert not failed, failed


def test_degenerate_atoms_are_refused(rng):
    from lfsim.atoms import Dictionary
    from lfsim.errors import LfsimError

    A = rng.standard_normal((3 * 3 * 2 * 2, 50)).astype(np.float32)
    A /= np.linalg.norm(A, axis=0)
    Dictionary(A, (3, 3, 2, 2))
    for i, v in ((7, 0.0), (3, 1e30)):
        B = A.copy()
        B[:, i] *= v
        with pytest.raises(LfsimError, match=f"degenerate.*atom {i}"):
            Dictionary(B, (3, 3, 2, 2))
    with pytest.raises(LfsimError, match="degenerate"):
        Dictionary(np.zeros_like(A), (3, 3, 2, 2))
