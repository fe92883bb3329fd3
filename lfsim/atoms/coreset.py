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
    var = X.var(axis=1, dtype=np.float64)
    order = np.lexsort((np.arange(len(var)), -var))[:q]
    return (X[order], order) if return_index else X[order]
