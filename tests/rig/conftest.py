import numpy as np
import pytest

from lfsim.atoms.bases import dct4
from lfsim.lightfield import LightField
from lfsim.metrics import psnr


def low_frequency_basis(p: int, views: int) -> np.ndarray:
    """4D DCT atoms (p, p, V, U) with spatial order <= 1 and angular order <= 1: (n, 9)."""
    D = dct4((p, p, views, views))
    cols = []
    for ky, kx in ((0, 0), (0, 1), (1, 0)):
        for kv, ku in ((0, 0), (0, 1), (1, 0)):
            cols.append(((ky * p + kx) * views + kv) * views + ku)
    return D[:, cols]


def planted_lightfield(shape, p: int, rng) -> LightField:
    """A light field whose every non-overlapping p x p patch lies in the low-frequency basis."""
    V, U, H, W = shape
    D = low_frequency_basis(p, V)
    n = p * p * V * U
    data = np.zeros((V, U, H, W), np.float32)
    for y in range(0, H, p):
        for x in range(0, W, p):
            c = np.empty(D.shape[1])
            c[0] = rng.uniform(0.25, 0.7) * np.sqrt(n)      # mean radiance 0.25 .. 0.7
            c[1:] = rng.normal(0, 0.03, D.shape[1] - 1) * c[0]
            patch = (D @ c).reshape(p, p, V, U).transpose(2, 3, 0, 1)
            data[:, :, y:y + p, x:x + p] = patch
    assert data.min() > 0
    return LightField(data[..., None])


def subspace_reconstruct(capture, p: int) -> np.ndarray:
    """Least squares in the low-frequency basis, per non-overlapping p x p patch."""
    op = capture.operator
    V, U, H, W = op.ishape
    D = low_frequency_basis(p, V)
    out = np.zeros((V, U, H, W, capture.images.shape[-1]), np.float32)
    for y in range(0, H - p + 1, p):
        for x in range(0, W - p + 1, p):
            A = op.patch_matrix(y, x, p) @ D
            b = capture.images[:, y:y + p, x:x + p].reshape(-1, capture.images.shape[-1])
            c, *_ = np.linalg.lstsq(A, b, rcond=None)
            out[:, :, y:y + p, x:x + p] = (D @ c).reshape(p, p, V, U, -1).transpose(2, 3, 0, 1, 4)
    return out


@pytest.fixture
def planted():
    return planted_lightfield


@pytest.fixture
def subspace():
    return subspace_reconstruct


@pytest.fixture
def score():
    return psnr
