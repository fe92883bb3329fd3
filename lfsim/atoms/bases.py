"""Analytic bases for 4D light field patches (p, p, V, U), flattened in C order."""

from __future__ import annotations

import numpy as np
from scipy.fft import dct


def dct_matrix(n: int) -> np.ndarray:
    """Orthonormal DCT-II matrix (n, n): rows are basis vectors."""
    return dct(np.eye(n), norm="ortho", axis=0).T.astype(np.float64).T


def dct4(patch_shape: tuple[int, ...]) -> np.ndarray:
    """Orthonormal separable DCT basis of a patch shape, atoms as columns: (n, n)."""
    M = np.ones((1, 1))
    for n in patch_shape:
        M = np.kron(M, dct_matrix(int(n)).T)  # columns: 1D atoms
    return M.astype(np.float32)
