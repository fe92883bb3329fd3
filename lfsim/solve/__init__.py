"""Patchwise sparse coding and light field reconstruction."""

from .ops import PixelwiseBatch, SharedMatrix
from .sparse import METHODS, SolveStats, SparseResult, fista, lasso, omp, sparse_code
from .reconstruct import reconstruct
from ..atoms.training import demo_dictionary

__all__ = ["PixelwiseBatch", "SharedMatrix", "METHODS", "SolveStats", "SparseResult", "fista", "lasso", "omp",
           "sparse_code", "reconstruct", "demo_dictionary"]
