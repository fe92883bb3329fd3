import numpy as np
import pytest

from lfsim.atoms.bases import dct4
from lfsim.design import coherence, coherence_dense, design_mu
from lfsim.errors import LfsimError
from lfsim.optics import get_design


def test_dct_basis_is_orthonormal():
    D = dct4((3, 3, 2, 2)).astype(np.float64)
    assert np.allclose(D.T @ D, np.eye(36), atol=1e-6)


@pytest.mark.parametrize("name", ["random", "mura", "lenslet", "coded-aperture", "dual-layer"])
def test_fast_mu_equals_dense_definition(name, rng):
    op = get_design(name).build((5, 5, 12, 12))
    Phi = op.patch_matrix(2, 3, 3)
    D = dct4((3, 3, 5, 5))
    assert coherence(Phi, D) == pytest.approx(coherence_dense(Phi, D), rel=1e-9)
    Dr = rng.standard_normal((225, 400))
    assert coherence(Phi, Dr) == pytest.approx(coherence_dense(Phi, Dr), rel=1e-9)


def test_mu_zero_for_orthonormal_columns():
    G = np.linalg.qr(np.random.default_rng(0).standard_normal((20, 20)))[0]
    assert coherence(np.eye(20), G) < 1e-6  # sqrt of a difference of O(d) numbers


def test_zero_norm_columns_are_reported():
    Phi = np.zeros((4, 8))
    Phi[:, :4] = np.eye(4)
    with pytest.raises(LfsimError, match="zero norm"):
        coherence(Phi, np.eye(8))
    assert coherence(Phi, np.eye(8), zero_columns="drop") < 1e-12


def test_design_mu_orders_lenslet_worse_than_random():
    D = dct4((3, 3, 5, 5))
    mu = {n: design_mu(get_design(n).build((5, 5, 22, 22)), D, 3) for n in ("lenslet", "random")}
    assert mu["random"] < mu["lenslet"]
