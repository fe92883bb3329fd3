"""Light field denoising by sparse coding (Marwah et al. 2013, Sec. 7.3; Elad & Aharon 2006).

Every overlapping ``p x p x V x U`` patch of the noisy light field is represented by the
fewest atoms whose residual falls below the noise level: OMP stops at
``||y - D alpha||_2 <= gain * sigma * sqrt(n)`` (``gain = 1.15`` as in Elad & Aharon), and the
overlapping estimates are averaged.  The 2D baseline does the same on each view separately
with a 2D dictionary of ``p x p`` image patches, so it cannot use the redundancy across
views.  ``sigma`` is the standard deviation of additive white noise in the light field's
units.
"""

from __future__ import annotations

import numpy as np

from ..atoms.patches import LightFieldPatches
from ..errors import LfsimError, check_array
from ..sparse.coders import sparse_code

#: OMP stops once the residual is this many noise standard deviations per entry
GAIN = 1.15


def _code_patches(Y: np.ndarray, D: np.ndarray, sigma: float, gain: float, max_atoms: int | None):
    n = D.shape[0]
    tol = float(gain * sigma * np.sqrt(n))
    K = int(max_atoms) if max_atoms is not None else max(1, n // 4)
    res = sparse_code(D, Y, method="omp", sparsity=K, residual_tol=tol)
    return np.asarray(res.codes @ D.T, np.float32), float(res.stats.iterations.mean()) if len(Y) else 0.0


def denoise_lightfield(noisy, D: np.ndarray, sigma: float, patch: int, stride: int = 1, gain: float = GAIN,
                       max_atoms: int | None = None) -> tuple[np.ndarray, dict]:
    """Denoise (V, U, H, W[, C]) with a 4D dictionary ``D`` (p p V U, d); returns (light field, info)."""
    a = check_array(noisy, "noisy light field", (4, 5))
    squeeze = a.ndim == 4
    if squeeze:
        a = a[..., None]
    if not (np.isfinite(sigma) and sigma >= 0):
        raise LfsimError(f"denoising: sigma must be finite and >= 0, got {sigma}")
    V, U, H, W, C = a.shape
    D = check_array(D, "dictionary", 2)
    ex = LightFieldPatches((V, U, H, W), patch, stride)
    if D.shape[0] != ex.n:
        raise LfsimError(f"denoising: dictionary rows {D.shape[0]} != patch size {patch}x{patch}x{V}x{U} = {ex.n}")
    ones = ex.adjoint(np.ones((ex.grid.n_patches, ex.n), np.float32))
    out = np.empty_like(a)
    atoms = []
    for c in range(C):
        est, k = _code_patches(ex.forward(a[..., c]), D, sigma, gain, max_atoms)
        out[..., c] = ex.adjoint(est) / ones
        atoms.append(k)
    info = {"atoms_per_patch": float(np.mean(atoms)), "patches": ex.grid.n_patches * C}
    return (out[..., 0] if squeeze else out), info


def denoise_views_2d(noisy, D2: np.ndarray, sigma: float, patch: int, stride: int = 1, gain: float = GAIN,
                     max_atoms: int | None = None) -> tuple[np.ndarray, dict]:
    """The 2D baseline: each view denoised on its own with a dictionary of p x p image patches
    (the 4D denoiser applied to every view and channel as a 1 x 1-view light field)."""
    a = check_array(noisy, "noisy light field", (4, 5))
    squeeze = a.ndim == 4
    if squeeze:
        a = a[..., None]
    V, U, H, W, C = a.shape
    views = np.ascontiguousarray(a.transpose(2, 3, 0, 1, 4)).reshape(1, 1, H, W, V * U * C)
    out, info = denoise_lightfield(views, D2, sigma, patch, stride, gain, max_atoms)
    out = out.reshape(H, W, V, U, C).transpose(2, 3, 0, 1, 4)
    return (out[..., 0] if squeeze else np.ascontiguousarray(out)), info


def add_noise(lf, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``lf + N(0, sigma^2)`` (not clipped, so sigma is exactly the noise level)."""
    a = np.asarray(lf, np.float32)
    return (a + rng.normal(0.0, sigma, a.shape)).astype(np.float32)
