"""Batched sparse coders and the effective-dictionary operators they run on.

Used below reconstruction (dictionary learning in :mod:`lfsim.atoms`, the applications) and
by it (:mod:`lfsim.solve`).  :mod:`~lfsim.sparse.ops` holds the batched operators (one
shared matrix, keyed matrices of a tiled mask, per-pixel batches); :mod:`~lfsim.sparse.coders`
the solvers (OMP, ORMP, exact homotopy LASSO, FISTA, reference solvers).
"""

from .ops import KeyedMatrices, PixelwiseBatch, SharedMatrix
from .coders import METHODS, SolveStats, SparseResult, fista, greedy_codes, lasso, omp, sparse_code

__all__ = ["KeyedMatrices", "PixelwiseBatch", "SharedMatrix", "METHODS", "SolveStats", "SparseResult", "fista",
           "greedy_codes", "lasso", "omp", "sparse_code"]
