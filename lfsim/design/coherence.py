"""The design metric mu = ||I - G^T G||_F, G = Phi_p D with normalised columns (paper Eq. 8).

Computed at the m x m size: with unit columns, ``||I - G^T G||_F^2 = ||G G^T||_F^2 - d``
(since ``||G^T G||_F = ||G G^T||_F`` and ``trace(G^T G) = d``), so the d x d matrix is never
formed.
"""

from __future__ import annotations

import numpy as np

from ..errors import LfsimError
from ..optics.pixelwise import PixelwiseOperator


def normalised_projection(Phi: np.ndarray, D: np.ndarray, zero_columns: str = "error") -> np.ndarray:
    """G = Phi D with unit-norm columns (float64)."""
    G = np.asarray(Phi, np.float64) @ np.asarray(D, np.float64)
    norms = np.linalg.norm(G, axis=0)
    tiny = norms <= 1e-12 * max(norms.max(initial=0.0), 1e-300)
    if tiny.any():
        if zero_columns == "error":
            raise LfsimError(f"mu: {int(tiny.sum())} of {G.shape[1]} projected atoms have zero norm "
                             "(the mask blocks them entirely); use zero_columns='drop' (lfsim optimise-mask --drop-zero) to ignore them")
        G, norms = G[:, ~tiny], norms[~tiny]
    return G / norms


def coherence(Phi: np.ndarray, D: np.ndarray, zero_columns: str = "error") -> float:
    """mu = ||I - G^T G||_F via the m x m Gram (fast)."""
    G = normalised_projection(Phi, D, zero_columns)
    gg = G @ G.T
    val = float(np.sum(gg * gg)) - G.shape[1]
    return float(np.sqrt(max(val, 0.0)))


def coherence_dense(Phi: np.ndarray, D: np.ndarray, zero_columns: str = "error") -> float:
    """mu by the definition (forms the d x d matrix; for tests and small d)."""
    G = normalised_projection(Phi, D, zero_columns)
    return float(np.linalg.norm(np.eye(G.shape[1]) - G.T @ G))


def design_mu(op: PixelwiseOperator, D: np.ndarray, patch: int, max_patches: int = 16,
              rng: np.random.Generator | None = None, zero_columns: str = "error") -> float:
    """Mean mu over the distinct patch matrices of ``op`` (sampled when there are many)."""
    H, W = op.ishape[2:]
    if patch > min(H, W):
        raise LfsimError(f"mu: patch {patch} larger than the {W}x{H} image")
    if D.shape[0] != patch * patch * op.ishape[0] * op.ishape[1]:
        raise LfsimError(f"mu: dictionary atoms have {D.shape[0]} entries, patch {patch}x{patch}x"
                         f"{op.ishape[0]}x{op.ishape[1]} needs {patch * patch * op.ishape[0] * op.ishape[1]}")
    keys = {}
    for y in range(H - patch + 1):
        for x in range(W - patch + 1):
            keys.setdefault(op.patch_key(y, x), (y, x))
            if len(keys) >= 4096:
                break
    pos = list(keys.values())
    rng = rng if rng is not None else np.random.default_rng(0)
    if len(pos) > max_patches:
        pos = [pos[i] for i in rng.choice(len(pos), max_patches, replace=False)]
    return float(np.mean([coherence(op.patch_matrix(y, x, patch), D, zero_columns) for y, x in pos]))
