"""Mask pattern generators: one period ("tile") of a 2D attenuation pattern in [0, 1].

Every generator returns a float32 array of shape (Ty, Tx); the optics tiles it with that
period.  Randomness comes in as ``rng``.
"""

from __future__ import annotations

import numpy as np

from ..errors import LfsimError, check_array


def _tile_shape(T) -> tuple[int, int]:
    Ty, Tx = (T, T) if np.isscalar(T) else tuple(T)
    if int(Ty) != Ty or int(Tx) != Tx or Ty < 1 or Tx < 1:
        raise LfsimError(f"tile period must be positive integers, got {T}")
    if max(Ty, Tx) > MAX_TILE:
        raise LfsimError(f"tile period {Ty}x{Tx}: at most {MAX_TILE} mask pixels a side")
    return int(Ty), int(Tx)


#: the largest mask tile side (mask pixels): a tile repeats across the sensor, so a larger one
#: would exceed any sensor lfsim simulates
MAX_TILE = 8192


def check_tau(tau: float) -> float:
    if not (np.isfinite(tau) and 1e-3 <= tau <= 1):
        raise LfsimError(f"transmission tau must lie in [0.001, 1], got {tau}")
    return float(tau)


def random_uniform(T, tau: float, rng: np.random.Generator) -> np.ndarray:
    """i.i.d. uniform values with mean ``tau``: U[max(0, 2 tau - 1), min(1, 2 tau)]."""
    tau = check_tau(tau)
    lo, hi = max(0.0, 2 * tau - 1), min(1.0, 2 * tau)
    return rng.uniform(lo, hi, _tile_shape(T)).astype(np.float32)


def random_binary(T, tau: float, rng: np.random.Generator) -> np.ndarray:
    """Binary pattern with exactly ``round(tau * Ty * Tx)`` open pixels (at least one); a
    transmission the whole pixels cannot come within a factor of two of is refused."""
    tau = check_tau(tau)
    Ty, Tx = _tile_shape(T)
    N = Ty * Tx
    k = max(1, int(round(tau * N)))
    if not 0.5 <= (k / N) / tau <= 2.0:
        raise LfsimError(f"a binary {Ty}x{Tx} code opens whole pixels: transmission {tau:g} would become {k}/{N} = "
                         f"{k / N:.3g}; ask for at least {1 / (2 * N):.3g}, or use a larger code")
    flat = np.zeros(Ty * Tx, np.float32)
    flat[rng.permutation(Ty * Tx)[:k]] = 1
    return flat.reshape(Ty, Tx)


def _is_prime(n: int) -> bool:
    return n >= 2 and all(n % k for k in range(2, int(n ** 0.5) + 1))


def _legendre(p: int) -> np.ndarray:
    """C[i] = +1 if i is a non-zero quadratic residue mod p, else -1 (C[0] = -1)."""
    c = -np.ones(p, int)
    c[np.unique((np.arange(1, p) ** 2) % p)] = 1
    c[0] = -1
    return c


def mura(p: int) -> np.ndarray:
    """Modified uniformly redundant array of prime size ``p`` (Gottesman & Fenimore 1989)."""
    if not _is_prime(int(p)):
        raise LfsimError(f"MURA needs a prime size, got {p}")
    p = int(p)
    c = _legendre(p)
    a = (np.outer(c, c) == 1).astype(np.float32)
    a[0, :] = 0
    a[1:, 0] = 1
    return a


def ura(r: int, s: int | None = None) -> np.ndarray:
    """Uniformly redundant array of size r x s with twin primes s = r + 2 (Fenimore & Cannon)."""
    s = r + 2 if s is None else s
    if not (_is_prime(r) and _is_prime(s) and s - r == 2):
        raise LfsimError(f"URA needs twin primes (r, r + 2), got ({r}, {s})")
    cr, cs = _legendre(r), _legendre(s)
    a = (np.outer(cr, cs) == 1).astype(np.float32)
    a[0, :] = 0
    a[1:, 0] = 1
    return a


def pinhole(T) -> np.ndarray:
    """One open pixel per period (a pinhole array with spacing T)."""
    Ty, Tx = _tile_shape(T)
    a = np.zeros((Ty, Tx), np.float32)
    a[Ty // 2, Tx // 2] = 1
    return a


def sum_of_sinusoids(T, harmonics: int | None = None) -> np.ndarray:
    """Separable sum-of-sinusoids tile (Veeraraghavan et al. 2007), scaled to [0, 1].

    ``g(t) = sum_{k=0..K} cos(2 pi k t / T)`` with ``K = max(1, (T - 1) // 4)`` equal-amplitude
    harmonics, mapped to [0, 1]; the 2D tile is ``g(y) g(x)``.  (With the full
    ``K = (T - 1) / 2`` harmonics the pattern sampled at T points degenerates to a pinhole.)
    """
    Ty, Tx = _tile_shape(T)

    def g(n):
        K = max(1, (n - 1) // 4) if harmonics is None else int(harmonics)
        t = np.arange(n)
        v = sum(np.cos(2 * np.pi * k * t / n) for k in range(K + 1))
        v = np.asarray(v, float)
        return (v - v.min()) / max(v.max() - v.min(), 1e-12) if n > 1 else np.ones(1)

    return np.outer(g(Ty), g(Tx)).astype(np.float32)


def open_mask(T=1) -> np.ndarray:
    return np.ones(_tile_shape(T), np.float32)


def user_tile(tile, what: str = "mask tile") -> np.ndarray:
    """A user-supplied tile; values must lie in [0, 1].  NaN or Inf is named before any check of
    the values' range (:func:`~lfsim.errors.check_array`); ``what`` names the tile in errors (a
    file's ``"mask.npz: tile"``)."""
    a = check_array(tile, what, ndim=2, lo=0.0, hi=1.0)
    if a.size == 0:
        raise LfsimError(f"{what} is empty")
    if max(a.shape) > MAX_TILE:
        raise LfsimError(f"{what} is {a.shape[0]}x{a.shape[1]}; at most {MAX_TILE} mask pixels a side")
    if not a.max() > 0:
        raise LfsimError(f"{what} lets no light through (all {a.size} values are 0: transmission tau = 0)")
    faint = (a > 0) & (a < MIN_OPEN)
    if faint.any():
        raise LfsimError(f"{what}: {int(faint.sum())} value(s) between 0 and {MIN_OPEN:g} (smallest "
                         f"{float(a[faint].min()):.3g}); a mask pixel is opaque (0) or lets through at least "
                         f"{MIN_OPEN:g} of the light (less cannot be measured, and decoding divides by it)")
    return a


#: the least transmission of a mask pixel that is not opaque
MIN_OPEN = 1e-6


def make_pattern(kind: str, T, *, tau: float = 0.5, rng: np.random.Generator | None = None,
                 tile=None) -> np.ndarray:
    """Dispatch by name: random | random-binary | mura | ura | pinhole | sos | open | custom."""
    rng = rng if rng is not None else np.random.default_rng(0)
    if kind == "random":
        return random_uniform(T, tau, rng)
    if kind == "random-binary":
        return random_binary(T, tau, rng)
    if kind == "mura":
        return mura(_tile_shape(T)[0])
    if kind == "ura":
        Ty, Tx = _tile_shape(T)
        return ura(Ty, Tx if Tx != Ty else None)
    if kind == "pinhole":
        return pinhole(T)
    if kind == "sos":
        return sum_of_sinusoids(T)
    if kind == "open":
        return open_mask(T)
    if kind == "custom":
        if tile is None:
            raise LfsimError("pattern 'custom' needs a tile (e.g. --mask mask.npz)")
        return user_tile(tile)
    raise LfsimError(f"unknown mask pattern {kind!r}; known: random, random-binary, mura, ura, pinhole, sos, open, custom")
