"""Analytic bases for 4D light field patches (p, p, V, U), flattened in C order."""

from __future__ import annotations

import numpy as np
from scipy.fft import dct
from ..errors import LfsimError, check_array


def dct_matrix(n: int) -> np.ndarray:
    """Orthonormal DCT-II matrix (n, n): rows are basis vectors."""
    return dct(np.eye(n), norm="ortho", axis=0).T.astype(np.float64).T


def dct4(patch_shape: tuple[int, ...]) -> np.ndarray:
    """Orthonormal separable DCT basis of a patch shape, atoms as columns: (n, n)."""
    M = np.ones((1, 1))
    for n in patch_shape:
        M = np.kron(M, dct_matrix(int(n)).T)  # columns: 1D atoms
    return M.astype(np.float32)


def haar_matrix(n: int) -> np.ndarray:
    """Orthonormal Haar basis of length ``n`` (any n >= 1), atoms as columns (n, n).

    The constant vector plus, for every node of a binary split of ``[0, n)`` (halves of
    sizes ``floor(k/2)`` and ``ceil(k/2)``), the zero-mean, unit-norm step that is positive on
    the left half and negative on the right.  For powers of two this is the usual Haar
    wavelet basis.
    """
    n = int(n)
    cols = [np.full(n, 1.0 / np.sqrt(n))]

    def split(a: int, b: int):
        k = b - a
        if k < 2:
            return
        h = a + k // 2
        nl, nr = h - a, b - h
        v = np.zeros(n)
        v[a:h] = 1.0 / nl
        v[h:b] = -1.0 / nr
        cols.append(v / np.linalg.norm(v))
        split(a, h)
        split(h, b)

    split(0, n)
    return np.stack(cols, 1)


def haar4(patch_shape: tuple[int, ...]) -> np.ndarray:
    """Separable orthonormal Haar basis of a patch shape, atoms as columns: (n, n)."""
    M = np.ones((1, 1))
    for n in patch_shape:
        M = np.kron(M, haar_matrix(int(n)))
    return M.astype(np.float32)


def pca_basis(patches: np.ndarray) -> np.ndarray:
    """Principal directions of training patches (N, n), atoms as columns (n, n).

    The second-moment matrix is *not* centred, so the basis represents patches without a
    separate mean (its first atom is close to the constant patch); columns are sorted by
    decreasing energy.
    """

    X = check_array(patches, "training patches", 2).astype(np.float64)
    if X.shape[0] < 2:
        raise LfsimError("pca: needs at least 2 training patches")
    M = X.T @ X / X.shape[0]
    w, V = np.linalg.eigh(M)
    V = V[:, ::-1]
    # deterministic sign: largest-magnitude entry positive
    s = np.sign(V[np.argmax(np.abs(V), 0), np.arange(V.shape[1])])
    return (V * np.where(s == 0, 1, s)).astype(np.float32)


ANALYTIC = ("dct", "haar", "pca")
