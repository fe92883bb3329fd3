"""Coresets: keep the training patches of highest variance (Feigin et al. 2012).

Random patches of natural light fields are mostly flat; the dictionary is learned from the
``q`` patches with the largest variance, which carry the structure (edges, texture,
parallax).  Ties are broken by index, so the result is deterministic.
"""

from __future__ import annotations

import numpy as np

from ..errors import LfsimError, check_array


def coreset(patches, q: int, return_index: bool = False):
    """The ``q`` rows of ``patches`` (N, n) with the highest variance, in decreasing order."""
    X = check_array(patches, "training patches", 2)
    if int(q) != q or q < 1:
        raise LfsimError(f"coreset: size must be a positive integer, got {q}")
    q = min(int(q), X.shape[0])
    var = patch_variance(X)
    order = np.lexsort((np.arange(len(var)), -var))[:q]
    return (X[order], order) if return_index else X[order]


def patch_variance(X: np.ndarray) -> np.ndarray:
    """Variance of each row of ``X`` (N, n), float64 result from float32 sums."""
    n = X.shape[1]
    mu = X.mean(axis=1, dtype=np.float64)
    sq = np.einsum("ij,ij->i", X, X).astype(np.float64) / n
    return np.maximum(sq - mu * mu, 0.0)


class StreamingCoreset:
    """The ``q`` highest-variance patches of a stream of batches, in bounded memory."""

    def __init__(self, q: int):
        self.q = int(q)
        self.X = None
        self.var = None

    def add(self, batch: np.ndarray) -> None:
        v = patch_variance(batch)
        if self.X is None:
            X, var = batch, v
        else:
            X, var = np.concatenate([self.X, batch]), np.concatenate([self.var, v])
        if len(var) > self.q:
            keep = np.sort(np.argpartition(-var, self.q - 1)[: self.q])
            X, var = X[keep], var[keep]
        self.X, self.var = np.ascontiguousarray(X), var

    def result(self) -> np.ndarray:
        order = np.lexsort((np.arange(len(self.var)), -self.var))
        return self.X[order]
