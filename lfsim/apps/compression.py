"""Light field compression with kappa coefficients per 4D patch (Marwah et al. 2013, Sec. 7.2).

The light field is cut into distinct (non-overlapping) ``p x p x V x U`` patches; each is
represented by at most ``kappa`` atoms of a dictionary (paper Eq. 10,
``min ||l - D alpha||_2 s.t. ||alpha||_0 <= kappa``, solved greedily by OMP, which for an
orthonormal basis such as the DCT is exactly the best kappa-term approximation).  Where the
image size is not a multiple of ``p`` the last patch of a row or column is moved flush with
the border and the overlapping pixels are averaged.

Size accounting
---------------
Each kept coefficient stores its value quantised to ``value_bits`` (16 = IEEE half
precision; the reconstruction uses the quantised values) and its atom index in
``ceil(log2 d)`` bits.  ``bits_per_ray = sum over patches (n_kept * (value_bits +
index_bits)) / (V U H W)``, per colour channel; an 8-bit raw light field costs 8 bits per ray.
No entropy coding is applied, so these are upper bounds on what a real codec would need.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..atoms.patches import LightFieldPatches
from ..errors import LfsimError, check_array
from ..sparse.coders import sparse_code


@dataclass
class Compressed:
    """Codes of one light field: per channel a CSR matrix (patches x atoms)."""

    codes: list
    lf_shape: tuple
    patch: int
    kappa: int
    n_atoms: int
    value_bits: int

    @property
    def coefficients(self) -> int:
        return int(sum(c.nnz for c in self.codes))

    @property
    def index_bits(self) -> int:
        return max(1, math.ceil(math.log2(max(self.n_atoms, 2))))

    @property
    def bits(self) -> int:
        return self.coefficients * (self.value_bits + self.index_bits)

    @property
    def bits_per_ray(self) -> float:
        V, U, H, W = self.lf_shape[:4]
        C = len(self.codes)
        return self.bits / float(V * U * H * W * C)


def _quantise(vals: np.ndarray, bits: int) -> np.ndarray:
    if bits >= 32:
        return vals.astype(np.float32)
    if bits == 16:
        return vals.astype(np.float16).astype(np.float32)
    raise LfsimError(f"compression: value_bits must be 16 or 32, got {bits}")


def compress(lf, D: np.ndarray, patch: int, kappa: int, value_bits: int = 16, method: str = "omp") -> Compressed:
    """Codes of ``lf`` (V, U, H, W[, C]) with at most ``kappa`` atoms of ``D`` (n, d) per patch.

    ``D``'s rows are ordered like :class:`~lfsim.atoms.patches.LightFieldPatches` patches,
    ``(p, p, V, U)`` in C order; columns need not be normalised.
    """

    a = check_array(lf, "light field", (4, 5))
    if a.ndim == 4:
        a = a[..., None]
    D = check_array(D, "dictionary", 2)
    V, U, H, W, C = a.shape
    n = patch * patch * V * U
    if D.shape[0] != n:
        raise LfsimError(f"compression: dictionary rows {D.shape[0]} != patch size {patch}x{patch}x{V}x{U} = {n}")
    if int(kappa) != kappa or kappa < 0:
        raise LfsimError(f"compression: kappa must be a non-negative integer, got {kappa}")
    ex = LightFieldPatches((V, U, H, W), patch, stride=patch)
    codes = []
    for c in range(C):
        Y = ex.forward(a[..., c])
        res = sparse_code(D, Y, method=method, sparsity=int(kappa))
        cs = res.codes.tocsr()
        cs.data = _quantise(cs.data, value_bits)
        cs.eliminate_zeros()
        codes.append(cs)
    return Compressed(codes, (V, U, H, W, C), int(patch), int(kappa), int(D.shape[1]), int(value_bits))


def decompress(comp: Compressed, D: np.ndarray) -> np.ndarray:
    """The light field (V, U, H, W, C) from its codes (overlaps at the borders averaged)."""
    V, U, H, W, C = comp.lf_shape
    ex = LightFieldPatches((V, U, H, W), comp.patch, stride=comp.patch)
    D = np.asarray(D, np.float32)
    ones = ex.adjoint(np.ones((ex.grid.n_patches, ex.n), np.float32))
    out = np.empty((V, U, H, W, C), np.float32)
    for c in range(C):
        P = np.asarray(comp.codes[c] @ D.T, np.float32)
        out[..., c] = ex.adjoint(P) / ones
    return out
