"""Disparity-aware reconstruction: the posterior mean under the sheared Gaussian scale mixture.

Each sensor patch ``y`` (all shots) of a per-pixel coded camera is
``y = Phi_p (mu 1 + f) + e`` with ``f ~ N(0, s^2 (Sigma_delta + rho I))`` for a class
``(delta, s^2)`` of :class:`~lfsim.atoms.sheared.ShearedPrior` and ``e ~ N(0, sigma^2 I)``.

1. The patch mean ``mu`` has a flat prior: it is projected out of ``y`` with
   ``Pi = I - q q^T`` (``q`` the normalised ``Phi_p 1``).
2. Per distinct patch matrix (a tiled mask has ``T x T``) and disparity, the projected
   covariance ``Pi Phi_p (Sigma_delta + rho I) Phi_p^T Pi = U diag(lambda) U^T`` is
   diagonalised once; every class's exact Gaussian evidence for every patch then costs
   ``O(m)``: ``log p(y | delta, s) = -1/2 sum_k [z_k^2 / (s^2 lambda_k + sigma^2) +
   log(s^2 lambda_k + sigma^2)]`` with ``z = U^T Pi y``.
3. The disparity evidence is pooled over the colour channels and neighbouring patches
   (depth is piecewise smooth) and tempered (overlapping windows see the same pixels).
4. Parallax only where it is: besides the prior's classes there is the photo's own hypothesis
   -- no parallax, ``delta = 0, rho -> 0`` -- and a single coded shot is always explained
   exactly by it, so the evidence for parallax rests on the texture statistics alone, which
   real textures break.  Decoys -- the no-angle image re-coded by the operator's own codes
   from elsewhere on the sensor, and turned or mirrored -- are captures of the same texture
   without parallax; a parallax test calibrated on them (:func:`_parallax_odds`: the log
   Bayes factor of parallax against the decoys', thresholded at the decoys' own null for a
   false-alarm rate ``alpha`` per image) decides between the photo and the parallax classes.
5. The estimate is the posterior mean over all classes (``mode='soft'``) or over the scales
   of the most probable disparity (``mode='map'``); each class contributes its Wiener
   estimate ``(Sigma_delta + rho I) Phi_p^T Pi U diag(s^2 / (s^2 lambda + sigma^2)) z``.
6. ``mu`` is fitted to the residual by least squares, overlapping patches are averaged, and
   the result is held to the data (:func:`lfsim.solve.baselines.hold_view_mean`): its view
   mean comes from the coded image, only its parallax from the prior.

A prior made from the capture (``sheared-capture``) takes its texture statistics from the
no-angle image and its residual level ``rho`` from the capture's own evidence
(:func:`_choose_rho`: the level of :data:`RHO_GRID` under which a sample of the windows is most
probable); a trained prior brings both.

Cost: about (distinct patch matrices) x (disparity classes) eigen-decompositions of
``m x m`` matrices plus batched products over patches.  An untiled (calibrated) operator has
one patch matrix per patch and costs proportionally more.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import uniform_filter
from threadpoolctl import threadpool_limits

from .. import _kernels
from ..atoms.patches import LightFieldPatches, PatchGrid, SensorPatches, overlap_add
from ..atoms.sheared import SCALE_UNIT, NoTexture, ShearedPrior, autocovariance, capture_prior, prior_lag, sheared_covariance
from ..errors import LfsimError, check_cost, check_memory, cpu_threads, small_pages
from ..optics.pixelwise import PixelwiseOperator
from . import tasks
from .baselines import hold_view_mean, no_angle, view_mean, view_mean_weights
from .lmmse import noise_sigma

MODES = ("soft", "map")
#: the residual of the no-parallax hypothesis (relative to the texture variance): all but zero
STILL_RHO = 1e-4
#: the least noise the evidence assumes, relative to the images' RMS
NOISE_FLOOR = 1e-3
#: fewer independent codes than this cannot calibrate the parallax test: the photo's hypothesis is kept
MIN_CODES = 3


def photo_noise_var(op, sigma: float) -> float:
    """Mean per-pixel variance of white sensor noise (std ``sigma``) in the no-angle image."""
    w, valid = view_mean_weights(op)
    return float(sigma ** 2 * (w.astype(np.float64) ** 2).sum(0)[valid].mean()) if valid.any() else 0.0


def adapt_prior(prior: ShearedPrior, op, images, weight: float = 1.0, noise_var: float = 0.0) -> ShearedPrior:
    """Empirical-Bayes texture statistics: blend (``weight`` in [0, 1]; 1 replaces) the trained
    autocovariance with that of the capture's own no-angle image (its noise floor
    ``noise_var`` removed).  Uses the measurement only."""
    if not 0 <= weight <= 1:
        raise LfsimError(f"sheared prior: adapt weight must lie in [0, 1], got {weight}")
    n = view_mean(op, images)[..., 0]
    if prior.lag > min(n.shape) - 1:  # a capture too small for the prior's lags keeps the trained R
        return prior
    Rn = autocovariance(n, prior.lag, float(prior.meta.get("highpass", prior.patch)), noise_var)
    R = (1 - weight) * prior.R + weight * Rn
    return prior.replace(R=R / R[prior.lag, prior.lag],
                         meta={**prior.meta, "adapted": float(weight), "blurred": weight > 0.5})


#: decoy codes lie at least this many pixels (in one axis, modulo the mask period) from the
#: capture's own code and from each other: a shifted mask's neighbouring pixels share cells
DECOY_SEPARATION = 3


def _decoy_keys(count, grid, key_of, ukeys, period, region: int = 0) -> list[np.ndarray]:
    """Up to ``count`` decoy key maps (one patch-matrix index per patch): the operator's code
    at an offset of the patch grid -- modulo the period for a tiled operator (the offset must
    then land on codes the grid has), or the grid rolled for an untiled one.  A rolled grid
    re-uses the grid's own codes, so its decoys are independent of each other (and of the
    capture's code) in the test's ``(2 region + 1)^2``-window regions only when the rolls lie a
    region apart, modulo the grid: nearer rolls made near-copies whose spread was no null (a
    16 px calibrated capture false-alarmed 5 dB below the photo)."""
    ny, nx = grid.shape
    YY, XX = np.meshgrid(grid.ys, grid.xs, indexing="ij")
    lookup = {tuple(k): i for i, k in enumerate(np.asarray(ukeys))} if period else None
    sep = DECOY_SEPARATION
    cands = sorted(((a, b) for a in range(0, 16) for b in range(-15, 16) if a > 0 or b > 0),
                   key=lambda ab: (max(abs(ab[0]), abs(ab[1])), ab))
    chosen, maps = [(0, 0)], []
    kk = max(2 * int(region) + 1, -(-sep // grid.stride))  # an untiled grid's rolls: a region apart, in windows
    for a, b in cands:
        dy, dx = a * grid.stride, b * grid.stride
        if period:
            dy, dx = dy % period[0], dx % period[1]

            def far(o):
                cy = min((dy - o[0]) % period[0], (o[0] - dy) % period[0])
                cx = min((dx - o[1]) % period[1], (o[1] - dx) % period[1])
                return max(cy, cx) >= sep
        else:
            if a >= ny or abs(b) >= nx:
                continue
            dy, dx = a, b % nx  # in windows, modulo the grid

            def far(o):
                cy = min((dy - o[0]) % ny, (o[0] - dy) % ny)
                cx = min((dx - o[1]) % nx, (o[1] - dx) % nx)
                return max(cy, cx) >= kk
        if not all(far(o) for o in chosen):
            continue
        if period:
            ks = [lookup.get(((y + dy) % period[0], (x + dx) % period[1])) for y, x in zip(YY.ravel(), XX.ravel())]
            if any(k is None for k in ks):
                continue
            maps.append(np.asarray(ks))
        else:
            maps.append(key_of[np.roll(np.arange(ny * nx).reshape(ny, nx), (-a, -b), axis=(0, 1)).ravel()])
        chosen.append((dy, dx))
        if count is not None and len(maps) == count:
            break
    return maps


def _decoy_plan(count: int, key_maps: list, key_of) -> list[tuple[np.ndarray, int]]:
    """``count`` decoys as (key map, texture transform) pairs: the photo under the other codes
    first, then the photo turned or mirrored (one of the 7 other symmetries of the square window)
    under its own code, then under the other codes."""
    plan = [(k, 0) for k in key_maps]
    plan += [(key_of, t) for t in range(1, 8)]
    plan += [(k, t) for t in range(1, 8) for k in key_maps]
    return plan[:count]


def _square_symmetries(win: np.ndarray) -> np.ndarray:
    """The 8 symmetries of square windows (..., p, p): (8, ..., p, p)."""
    out = []
    for t in range(8):
        w = np.rot90(win, t % 4, axes=(-2, -1))
        out.append(np.flip(w, -1) if t >= 4 else w)
    return np.stack(out)


def _parallax_odds(ev, evd, logp0, still: float, alpha: float, shape, region: int):
    """The class log posterior (N, nD) with the no-parallax hypothesis (the last class) decided
    by a test calibrated on decoys.

    A single coded shot is always explained exactly by "no parallax" (the no-angle image copied
    to every view reproduces it), so the evidence for parallax comes from the texture prior
    alone: the no-angle image of a sheared scene carries artefacts that follow the mask code.
    A texture the prior does not describe (sharp, aliased or high-contrast detail) can look
    like such an artefact, and then the evidence invents parallax.  A decoy re-codes the
    no-angle image with the operator's own patch matrices taken elsewhere on the sensor (or
    turned and mirrored under its own code): a capture of a scene *without* parallax, with the
    same texture, under an independent code.

    Per window, ``a = log sum_delta p(delta) e^ev(delta) - ev(still)`` (the log Bayes factor of
    parallax), averaged over ``(2 region + 1)^2`` windows; ``z = (a_obs - mean a_dec) / s`` with
    ``s`` the image-wide robust spread of the decoys about each other.  The same statistic of
    each decoy against the others is a sample of ``z`` without parallax, texture and code as
    they are; parallax is believed where ``z`` exceeds that null's ``1 - alpha / regions``
    quantile (``alpha`` the nominal chance of a false alarm in the image; see ShearedSettings), with a logistic ramp of about
    one unit of ``z`` and prior odds ``(1 - still) / still``.  (Normalising by each window's own
    decoy spread finds more parallax -- +2.8 against +1.8 dB on HCI at 128 px -- but its null is
    too noisy with the few codes a tile offers: one false alarm cost 2.5 dB on a Lytro Illum
    light field at 64 px; a spread per quarter of the windows, grouped by their decoys' mean,
    false-alarms there too (-0.7 dB) and finds no more on rendered planes.  The price of the
    image-wide scale is power: on rendered scenes whose every plane has parallax the null's
    tail is heavy and little parallax is found.)  Within the parallax hypothesis the classes
    keep their evidence and prior."""
    lpp = logp0[:-1] - np.logaddexp.reduce(logp0[:-1])
    par = ev[:, :-1] + lpp[None, :]
    lse = np.logaddexp.reduce(par, axis=1)
    a_obs = lse - ev[:, -1]
    a_dec = np.logaddexp.reduce(evd[:, :, :-1] + lpp[None, None, :], axis=2) - evd[:, :, -1]
    kk = 2 * int(region) + 1
    if region > 0:
        a_obs = uniform_filter(a_obs.reshape(shape), kk, mode="nearest").ravel()
        a_dec = np.stack([uniform_filter(a.reshape(shape), kk, mode="nearest").ravel() for a in a_dec])
    nd = a_dec.shape[0]

    def zscore(x, others):  # x (N,) against others (n, N)
        n = others.shape[0]
        mad = np.median(np.abs(np.diff(others, axis=0))) if n >= 2 else 0.0
        s = 1.4826 * mad / np.sqrt(2) * np.sqrt(1 + 1 / n)
        return (x - others.mean(0)) / np.maximum(s, 1e-9)

    z = zscore(a_obs, a_dec)
    null = np.concatenate([zscore(a_dec[t], np.delete(a_dec, t, axis=0)) for t in range(nd)])
    regions = max(1.0, a_obs.size / kk ** 2)
    zc = float(np.quantile(null, 1 - min(float(alpha) / regions, 0.5)))
    lo = 1.7 * (z - zc) + np.log1p(-still) - np.log(still)
    lp_par = -np.logaddexp(0.0, -lo)   # log sigmoid(lo)
    lp_still = -np.logaddexp(0.0, lo)
    out = np.empty_like(ev)
    out[:, :-1] = par - lse[:, None] + lp_par[:, None]
    out[:, -1] = lp_still
    return out, {"z": z, "z_critical": zc, "p_parallax": np.exp(lp_par)}


#: the batched products of both passes run in this precision; eigen-decompositions, the
#: projection of the patch mean and the evidence sums stay in float64 (the float32 result is
#: checked against float64 throughout in ``tests/solve/test_sheared.py``)
GEMM_DTYPE = np.float32
#: the eigenvectors of (patch matrix, class) pairs are kept between the passes up to this size:
#: every class with one or two shots; with more, the classes most windows prefer (the largest
#: summed log evidence), the others recomputed in pass 2
CACHE_BYTES = 256 * 2 ** 20
#: contributions below this fraction of a product's largest are dropped: they cannot change a
#: float32 result, and subnormal floats make every product they enter tens of times slower
_TINY = 1e-12
#: the residual levels a capture's own prior chooses from by its evidence (:func:`_choose_rho`),
#: the disparity classes and the number of patch matrices that evidence is taken on
RHO_GRID = (0.005, 0.01, 0.02, 0.04, 0.08, 0.16)
RHO_CLASSES = (-2.0, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 2.0)
RHO_KEYS = 24
#: per-key matrices processed together at most this size (many shots make them large)
CHUNK_BYTES = 256 * 2 ** 20
#: items (patches or decoys) per batched product: bounds the temporaries of one key chunk
ITEM_CHUNK = 4096


def _padded(keys: np.ndarray, K: int) -> np.ndarray:
    """Items grouped by patch matrix: index (K, G) into ``keys``' items, -1 where a group is short."""
    counts = np.bincount(keys, minlength=K)
    order = np.argsort(keys, kind="stable")
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    idx = np.full((K, max(int(counts.max(initial=0)), 1)), -1)
    kk = keys[order]
    idx[kk, np.arange(order.size) - start[kk]] = order
    return idx


class _Windows:
    """The capture's sensor windows on the patch grid, grouped by patch matrix (the operator's
    :meth:`patch_key`), with the per-key matrices every class needs.

    ``Y`` (N, C, m) the windows (all shots), ``Wk`` (K, S, P, J) the per-key ray weights
    (:meth:`patch_weights`), ``q`` (K, m) the normalised ``Phi_k 1`` that the patch mean is
    projected on, and -- optionally -- the decoys' windows of the no-angle image (a decoy is one
    re-coded by another key's ``Phi_k 1``: :meth:`decoy_windows`, :meth:`decoy_basis`)."""

    def __init__(self, op, im: np.ndarray, grid: PatchGrid, dtype):
        self.grid, self.dtype = grid, dtype
        p = grid.p
        S, H, W, C = im.shape
        V, U = op.ishape[:2]
        self.S, self.C, self.P, self.J, self.views, self.grid_hw = S, C, p * p, V * U, (V, U), (H, W)
        self.m, self.n = S * p * p, p * p * V * U
        YY, XX = np.meshgrid(grid.ys, grid.xs, indexing="ij")
        self.YY, self.XX = YY.ravel(), XX.ravel()
        self.N = self.YY.size
        index: dict = {}
        self.key_of = np.array([index.setdefault(op.patch_key(int(y), int(x)), len(index))
                                for y, x in zip(self.YY, self.XX)])
        self.ukeys = list(index)
        self.K = len(index)
        rep = np.zeros(self.K, int)
        rep[self.key_of[::-1]] = np.arange(self.N)[::-1]  # the first window of each key
        self.Wk = np.stack([op.patch_weights(int(self.YY[r]), int(self.XX[r]), p).reshape(S, self.P, self.J)
                            for r in rep]).astype(np.float64)
        self.W32 = self.Wk.astype(np.float32)
        self.Mk = self.Wk.sum(-1).reshape(self.K, self.m)  # Phi_k 1
        nrm = np.linalg.norm(self.Mk, axis=1, keepdims=True)
        if not (nrm > 0).all():
            raise LfsimError("sheared reconstruction: a patch receives no light through the mask")
        self.q = self.Mk / nrm
        self.Y = SensorPatches((S, H, W), p, grid.stride).forward(im).transpose(0, 2, 1).astype(np.float64)  # (N, C, m)
        self.dec_key = np.zeros(0, int)
        self.grid_period = getattr(op, "period", None)
        self.codes = self._periodic_codes(self.grid_period)

    def _periodic_codes(self, period):
        """For a tiled operator, the code of every mask position of one period, (S, Py Px, J),
        gathered from the per-key weights (key ``(ky, kx)``, pixel ``(i, j)`` sees position
        ``(ky + i, kx + j)`` modulo the period), with the index maps :meth:`stationary_A` needs;
        None for an untiled operator."""
        if period is None:
            return None
        Py, Px = period
        p = self.grid.p
        ky, kx = np.asarray(self.ukeys, int).T
        iy, ix = np.divmod(np.arange(self.P), p)
        self.aidx = ((ky[:, None] + iy[None]) % Py) * Px + (kx[:, None] + ix[None]) % Px  # (K, P)
        self.lidx = (iy[:, None] - iy[None] + p - 1) * (2 * p - 1) + (ix[:, None] - ix[None] + p - 1)  # (P, P)
        codes = np.full((self.S, Py * Px, self.J), np.nan)
        codes[:, self.aidx.ravel()] = self.Wk.transpose(1, 0, 2, 3).reshape(self.S, -1, self.J)
        if np.isnan(codes).any():  # a position no window of the grid sees: keep the general path
            return None
        return codes

    def stationary_A(self, Sd: np.ndarray, kidx: np.ndarray, Q: np.ndarray | None = None) -> np.ndarray:
        """``A = Phi_k Sigma Phi_k^T`` (k, m, m) of a *stationary* ``Sigma`` (a sheared class: its
        pixel blocks depend on the pixel lag only) and a tiled operator, in O(period x lags)
        instead of O(keys x pixels^2): ``A[(s, p), (t, q)] = c_s(a)^T B(p - q) c_t(a - (p - q))``
        with ``a`` the mask position of pixel ``p`` of key ``k``."""
        Q = self.lag_products(Sd) if Q is None else Q
        A = Q[:, :, self.lidx[None, :, :], self.aidx[kidx][:, :, None]]  # (S, S, k, P, P)
        return A.transpose(2, 0, 3, 1, 4).reshape(len(kidx), self.m, self.m)

    def lag_products(self, Sd: np.ndarray) -> np.ndarray:
        """``Q[s, t, lag, a] = c_s(a)^T B(lag) c_t(a - lag)`` (S, S, lags, positions) of
        :meth:`stationary_A`: once per class."""
        p, P, J = self.grid.p, self.P, self.J
        L = 2 * p - 1
        Sd4 = np.asarray(Sd, np.float64).reshape(P, J, P, J)
        ly, lx = np.divmod(np.arange(L * L), L)
        ly, lx = ly - (p - 1), lx - (p - 1)
        p0 = np.maximum(ly, 0) * p + np.maximum(lx, 0)  # a pixel pair at each lag, both in the window
        q0 = (np.maximum(ly, 0) - ly) * p + (np.maximum(lx, 0) - lx)
        B = Sd4[p0, :, q0, :]  # (L^2, J, J)
        Py_Px = self.codes.shape[1]
        Py, Px = self.grid_period
        ay, ax = np.divmod(np.arange(Py_Px), Px)
        shifted = ((ay[None] - ly[:, None]) % Py) * Px + (ax[None] - lx[:, None]) % Px  # (L^2, positions)
        X = np.matmul(self.codes[:, shifted], B.transpose(0, 2, 1)[None])  # (S, L^2, positions, J): B c(a - L)
        return np.einsum("saj,tlaj->stla", self.codes, X)  # (S, S, L^2, positions)

    def add_decoys(self, photo: np.ndarray, plan: list):
        """Decoys ``d N + i``: window ``i`` of the no-angle image, turned/mirrored by the plan's
        transform ``t``, under the plan's key map (:func:`_decoy_plan`)."""
        p = self.grid.p
        wins = sliding_window_view(photo.astype(np.float64), (p, p), axis=(0, 1))[self.YY, self.XX]  # (N, C, p, p)
        wins = wins.reshape(self.N, self.C, self.P)
        ts = sorted({t for _, t in plan})
        perm = _square_symmetries(np.arange(self.P).reshape(p, p)).reshape(8, self.P)  # each symmetry as a pixel permutation
        # kept in the products' precision: every class gathers from it
        self.cwin = np.concatenate([np.take(wins, perm[t], axis=2) for t in ts]).reshape(
            len(ts) * self.N, self.C * self.P).astype(self.dtype)
        slot = {t: i for i, t in enumerate(ts)}
        self.dec_t = np.array([slot[t] for _, t in plan], int)
        self.dec_key = np.concatenate([k for k, _ in plan]).astype(int)

    def decoy_windows(self, jdx: np.ndarray) -> np.ndarray:
        """The no-angle windows of decoys ``jdx`` (k, G) -- turned/mirrored by their transform --
        as (k, G, C, P) in the products' precision (zeros where ``jdx`` is -1): a decoy item is
        ``Pi Phi_k 1 * w``, so its projection on ``Pi U`` is ``w`` times :meth:`decoy_basis`."""
        k, G = jdx.shape
        j = np.maximum(jdx, 0)
        rows = self.dec_t[j // self.N] * self.N + j % self.N
        out = self.cwin[rows].reshape(k, G, self.C, self.P)
        out[jdx < 0] = 0.0
        return out

    def decoy_basis(self, PU: np.ndarray, kidx: np.ndarray) -> np.ndarray:
        """``B = E^T diag(Phi_k 1) Pi U`` (k, P, m): ``z = B^T w`` for a decoy window ``w`` (its
        pixels seen in every shot, ``E`` the S-fold copy) -- P rather than m = S P products per
        coefficient, and no m-long decoy items kept."""
        k = len(kidx)
        return (self.Mk[kidx].reshape(k, self.S, self.P, 1) * PU.reshape(k, self.S, self.P, self.m)).sum(1)

    def gather(self, idx: np.ndarray, kidx: np.ndarray) -> np.ndarray:
        """The windows ``idx`` (k, G) of keys ``kidx`` as (k, G, C, m) in the products' precision,
        the patch mean projected out (``Pi y``, in float64; zeros where ``idx`` is -1)."""
        k, G = idx.shape
        out = np.where((idx >= 0)[..., None, None], self.Y[np.maximum(idx, 0)], 0.0)  # (k, G, C, m)
        qk = self.q[kidx]
        out = out.reshape(k, G * self.C, self.m)
        out -= np.matmul(out, qk[:, :, None]) * qk[:, None, :]
        return out.reshape(k, G, self.C, self.m).astype(self.dtype)

    def cov_mats(self, Sd: np.ndarray, kidx: np.ndarray, with_A: bool = True):
        """For keys ``kidx``: ``T = Phi_k Sigma`` (P, k S, n: per pixel, :meth:`rows` orders it) and ``A = Phi_k Sigma Phi_k^T``
        (k, m, m, float64; None unless ``with_A``), ``Sigma`` given in :data:`GEMM_DTYPE`.  Only the rays of a pixel
        reach it, so ``T`` is one (S x J) by (J x n) product per pixel."""
        P, J, S, m, n = self.P, self.J, self.S, self.m, self.n
        Wc = self.W32[kidx]  # (k, S, P, J)
        k = Wc.shape[0]
        T = np.matmul(Wc.transpose(2, 0, 1, 3).reshape(P, k * S, J), Sd.reshape(P, J, n))  # (P, k S, n)
        if not with_A:
            return T, None
        A = np.einsum("aksqj,ktqj->ksatq", T.reshape(P, k, S, P, J), Wc).reshape(k, m, m).astype(np.float64)
        return T, 0.5 * (A + A.transpose(0, 2, 1))

    def image(self, f: np.ndarray, kidx: np.ndarray) -> np.ndarray:
        """``Phi_k f`` (k, G, m) of light field patches ``f`` (k, G, n) under keys ``kidx``: per
        pixel the J rays that reach it, m J products per patch (``A b`` for ``f = T^T b`` is m^2)."""
        k, G = f.shape[:2]
        Wc = self.W32[kidx].transpose(0, 2, 3, 1)  # (k, P, J, S)
        out = np.matmul(f.reshape(k, G, self.P, self.J).transpose(0, 2, 1, 3), Wc)  # (k, P, G, S)
        return out.transpose(0, 2, 3, 1).reshape(k, G, self.m)

    def rows(self, T: np.ndarray) -> np.ndarray:
        """``T`` of :meth:`cov_mats` as (k, m, n), rows (s, p)."""
        P, S = self.P, self.S
        k = T.shape[1] // S
        return np.ascontiguousarray(T.reshape(P, k, S, self.n).transpose(1, 2, 0, 3)).reshape(k, self.m, self.n)

    def eig(self, A: np.ndarray, kidx: np.ndarray):
        """``lam`` (k, m) and ``PU = Pi U`` (k, m, m) of ``Pi A Pi = U diag(lam) U^T``."""
        qk = self.q[kidx]  # Pi = I - q q^T is a rank-one update: Pi A Pi in O(m^2) per key
        Aq = np.einsum("kij,kj->ki", A, qk)
        qAq = np.einsum("ki,ki->k", qk, Aq)
        Ap = A - qk[:, :, None] * Aq[:, None, :] - Aq[:, :, None] * qk[:, None, :] \
            + qAq[:, None, None] * qk[:, :, None] * qk[:, None, :]
        lam, Uv = np.linalg.eigh(Ap)
        PU = Uv - qk[:, :, None] * np.einsum("ki,kij->kj", qk, Uv)[:, None, :]
        return np.maximum(lam, 0.0), PU


def _key_chunks(idx: np.ndarray, key_chunk: int, m: int, n: int, extra: int = 0):
    """Slices of the rows of a padded index (keys) with at most ``key_chunk`` keys, about
    :data:`ITEM_CHUNK` items (``extra`` more per key: decoys) and :data:`CHUNK_BYTES` of per-key
    matrices (``T``, ``A`` and its eigen-decomposition) each."""
    K, G = idx.shape
    G += int(extra)
    step = max(1, min(int(key_chunk), ITEM_CHUNK // max(G, 1), CHUNK_BYTES // _key_bytes(m, n)))
    for k0 in range(0, K, step):
        yield slice(k0, min(k0 + step, K))


def _key_bytes(m: int, n: int) -> int:
    """Working memory of one key's matrices in a chunk: ``T`` (twice, float32) and four m x m."""
    return 8 * m * n + 32 * m * m


@dataclass(frozen=True, eq=False)
class _Classes:
    """The mixture's classes: the texture autocovariance ``R`` (``blurred``: the no-angle image's
    view-average blur is undone per disparity), one disparity and residual level per class
    (``disp``, ``rhos``; an infinite disparity is the training moments' class, covariance
    ``trained``) and the contrast scales ``scales`` every class is mixed over."""

    R: np.ndarray
    disp: np.ndarray
    rhos: np.ndarray
    blurred: bool
    scales: np.ndarray
    trained: np.ndarray | None = None


class _ClassPasses:
    """The two passes for one class at a time -- the unit of parallel work (threads here, or Dask
    tasks: everything a pass needs travels with this object, results come back as values)."""

    def __init__(self, win, Yp, idx1, idxd, classes: _Classes, noise_var, key_chunk, cache):
        self.win, self.Yp, self.idx1, self.idxd = win, Yp, idx1, idxd
        self.R, self.disp, self.rhos, self.blurred = classes.R, classes.disp, classes.rhos, classes.blurred
        self.sc, self.trained = classes.scales, classes.trained
        self.noise_var, self.key_chunk, self.cache = noise_var, key_chunk, cache

    def covariance(self, di):  # Sigma_delta + rho I (float64)
        w = self.win
        if np.isinf(self.disp[di]):  # the training moments' class
            Sd = self.trained.copy()
        else:
            Sd = sheared_covariance(self.R, w.grid.p, *w.views, self.disp[di], deblur=self.blurred)
        Sd.flat[::w.n + 1] += self.rhos[di]
        return Sd

    def evidence(self, di):
        """Pass 1: the evidence of every window and decoy under class ``di``."""
        w, sc, noise_var = self.win, self.sc, self.noise_var
        N, C, m, nS, dtype = w.N, w.C, w.m, len(sc), w.dtype
        tc = time.perf_counter()
        with threadpool_limits(1):  # small products: more BLAS threads only contend with the other classes'
            Sd = self.covariance(di)
            stationary = w.codes is not None and np.isfinite(self.disp[di])  # the trained class is not
            Q = w.lag_products(Sd) if stationary else None
        Sd = None if stationary else Sd.astype(dtype)
        out = {"t_cov": time.perf_counter() - tc, "flop": 0.0, "ev": np.zeros((N, C)),
               "cond": np.zeros((N * C, nS), np.float32), "evdec": np.zeros(max(0, w.dec_key.size))}
        if stationary:  # the lag products: S positions x lags matrix-vector products of J x J, per shot pair
            L2, Na = (2 * w.grid.p - 1) ** 2, w.codes.shape[1]
            out["flop"] += 2.0 * w.S * L2 * Na * w.J * (w.J + w.S)
        if self.cache:
            out["lam"], out["PU"] = np.zeros((w.K, m)), np.zeros((w.K, m, m), dtype)
        idx, jdx = self.idx1, self.idxd
        with threadpool_limits(1):  # many small products: one BLAS thread each, classes in parallel
            for ks in _key_chunks(idx, self.key_chunk, w.m, w.n, jdx.shape[1]):
                kidx = np.arange(ks.start, ks.stop)
                A = w.stationary_A(None, kidx, Q) if stationary else w.cov_mats(Sd, kidx)[1]
                lam, PU = w.eig(A, kidx)
                if self.cache:
                    out["lam"][ks], out["PU"][ks] = lam, PU
                v = sc[None, :, None] * lam[:, None, :] + noise_var  # (k, nS, m)
                iv = (1.0 / v).transpose(0, 2, 1).astype(dtype)
                hld = (0.5 * np.log(v).sum(-1)).astype(dtype)
                ix = idx[ks]
                kk, G = ix.shape
                Z = np.matmul(self.Yp[ks].reshape(kk, G * C, m), PU.astype(dtype))  # z = U^T Pi y
                qf = np.matmul(np.square(Z, out=Z), iv)  # (k, G C, nS)
                e = np.empty((kk, G * C), dtype)
                real = ix >= 0
                rows = np.where(real[..., None], ix[..., None] * C + np.arange(C), -1).reshape(kk, G * C)
                _kernels.scale_evidence(qf, hld, e, out["cond"], rows)
                out["ev"][ix[real]] = e.reshape(kk, G, C)[real]
                out["flop"] += 2.0 * ix.size * C * m * (m + nS) + (10.0 * kk * m ** 3 if stationary else _mats_flop(w, kk))
                jx = jdx[ks]
                Gd = jx.shape[1]
                if not (jx >= 0).any():
                    continue
                B = w.decoy_basis(PU, kidx).astype(dtype)  # (k, P, m)
                Z = np.matmul(w.decoy_windows(jx).reshape(kk, Gd * C, w.P), B)  # the decoys' z, from P pixels
                qf = np.matmul(np.square(Z, out=Z), iv)
                e = np.empty((kk, Gd * C), dtype)
                _kernels.scale_evidence(qf, hld, e, out["cond"], np.full((kk, Gd * C), -1))
                dec = jx >= 0
                out["evdec"][jx[dec]] = e.reshape(kk, Gd, C)[dec].sum(-1)
                out["flop"] += 2.0 * jx.size * C * m * (w.P + nS)
        return out

    def estimate(self, di, sel, pd, cond, lam=None, PU=None):
        """Pass 2: class ``di``'s share of the posterior mean of the windows ``sel`` (posterior
        ``pd`` of the class, ``cond`` (len(sel), C, nS) of its scales; the eigenvectors of pass 1
        when kept): ``sum_s p (Sigma_delta + rho I) Phi^T Pi U diag(g_s) z`` and its image under Phi."""
        w, sc, noise_var = self.win, self.sc, self.noise_var
        C, m, n, nS, dtype = w.C, w.m, w.n, len(sc), w.dtype
        tc = time.perf_counter()
        with threadpool_limits(1):
            Sd = self.covariance(di).astype(dtype)
        t_cov, flop = time.perf_counter() - tc, 0.0
        pos = _padded(w.key_of[sel], w.K)  # positions in sel, grouped by key
        keys2 = np.flatnonzero((pos >= 0).any(1))
        pos = pos[keys2]
        acc = np.zeros(w.views + w.grid_hw + (C,), np.float32)  # the class's share, overlap-added
        pf_out = np.zeros((sel.size + 1, C, m))  # the last row takes the padding
        with threadpool_limits(1):
            for ks in _key_chunks(pos, self.key_chunk, w.m, w.n):
                kidx = keys2[ks]
                T, A = w.cov_mats(Sd, kidx, with_A=lam is None)  # A only for its eigenvectors
                lk, Pk = (lam[kidx], PU[kidx]) if lam is not None else w.eig(A, kidx)
                ps = pos[ks]
                kk, G = ps.shape
                ix = np.where(ps >= 0, sel[np.maximum(ps, 0)], -1)
                Z = np.matmul(w.gather(ix, kidx).reshape(kk, G * C, m), Pk.astype(dtype)).astype(np.float64)
                g = sc[None, :, None] / (sc[None, :, None] * lk[:, None, :] + noise_var)  # (k, nS, m)
                p0 = np.maximum(ps, 0)
                wts = (np.exp(cond[p0], dtype=np.float64) * pd[p0][:, :, None, None]).reshape(kk, G * C, nS)
                coef = Z * np.matmul(wts, g)  # (k, G C, m)
                coef[np.abs(coef) < _TINY * np.abs(coef).max(initial=0.0)] = 0.0  # no subnormal floats in the products
                b = np.matmul(coef, Pk.transpose(0, 2, 1))  # (k, G C, m): Pi U c, a sensor-patch vector
                dst = np.where(ps >= 0, ps, sel.size)
                f = np.matmul(b.astype(dtype), w.rows(T)).reshape(kk, G, C, n)  # T^T b
                ok = ps >= 0
                overlap_add(acc, f[ok], w.YY[ix[ok]], w.XX[ix[ok]])
                pf_out[dst] += w.image(f.reshape(kk, G * C, n), kidx).reshape(kk, G, C, m)  # Phi f (= A b)
                flop += 2.0 * ix.size * C * (m * n + 2 * m * m + m * w.J) + (
                    _mats_flop(w, kk) if lam is None else 2.0 * kk * w.S * w.P * w.J * w.n)
        return sel, acc, pf_out[:-1], flop, t_cov


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    mx = a.max(axis=axis, keepdims=True)
    return (np.log(np.exp(a - mx).sum(axis=axis, keepdims=True)) + mx).squeeze(axis)


def _mats_flop(win: "_Windows", k: int) -> float:
    """Arithmetic of :meth:`_Windows.cov_mats` and :meth:`_Windows.eig` for ``k`` keys."""
    return 2.0 * k * (win.S * win.P * win.J * win.n + win.m * win.m * win.J) + 10.0 * k * win.m ** 3


def _rho_flop(win: "_Windows", nS: int) -> float:
    """Arithmetic of :func:`_choose_rho`: per level and class, the eigen-decompositions of its
    patch matrices and the projection of their windows."""
    k = min(win.K, RHO_KEYS)
    items = win.N * k / max(win.K, 1)
    per = 10.0 * k * win.m ** 3 + 2.0 * items * win.C * win.m * (win.m + nS)
    return len(RHO_GRID) * len(RHO_CLASSES) * per + len(RHO_CLASSES) * _mats_flop(win, k)


def _choose_rho(win, prior: ShearedPrior, sc: np.ndarray, noise_var: float) -> tuple[float, np.ndarray]:
    """The residual level ``rho`` of :data:`RHO_GRID` under which the capture's windows are most
    probable: the exact log evidence, scales and disparity marginalised, of the observed windows
    of :data:`RHO_KEYS` patch matrices spread over the grid, under the prior's disparity classes
    nearest :data:`RHO_CLASSES` (uniform over them).  ``Sigma_delta + rho I`` gives
    ``A = Phi Sigma_delta Phi^T + rho Phi Phi^T``: one product per class, one eigen-decomposition
    per class, level and patch matrix.  Returns (rho, log evidence per level)."""
    p, (V, U), n, m, C = win.grid.p, win.views, win.n, win.m, win.C
    blurred = bool(prior.meta.get("blurred"))
    dsub = np.unique([prior.disparities[np.abs(prior.disparities - d).argmin()] for d in RHO_CLASSES])
    keys = np.unique(np.linspace(0, win.K - 1, min(win.K, RHO_KEYS)).round().astype(int))
    pos = _padded(win.key_of, win.K)[keys]  # the observed windows of those keys, (k, G)
    k, G = pos.shape
    Y = win.gather(pos, keys).reshape(k, G * C, m)  # in the products' precision, like the evidence pass
    AI = win.cov_mats(np.eye(n, dtype=win.dtype), keys)[1]  # Phi Phi^T
    skip, nocond = np.full((k, G * C), -1), np.zeros((1, len(sc)), np.float32)  # no scale posteriors are kept

    def one_class(j, d):  # (levels, k, G): the evidence of every level under disparity d
        out = np.zeros((len(RHO_GRID), k, G))
        Sd = sheared_covariance(prior.R, p, V, U, float(d), deblur=blurred)
        A0 = win.stationary_A(Sd, keys) if win.codes is not None else win.cov_mats(Sd.astype(win.dtype), keys)[1]
        e = np.empty((k, G * C), Y.dtype)
        for i, r in enumerate(RHO_GRID):
            lam, PU = win.eig(A0 + r * AI, keys)
            Z = np.matmul(Y, PU.astype(Y.dtype))  # (k, G C, m)
            v = sc[None, :, None] * lam[:, None, :] + noise_var  # (k, nS, m)
            qf = np.matmul(np.square(Z, out=Z), (1.0 / v).transpose(0, 2, 1).astype(Y.dtype))
            _kernels.scale_evidence(qf, (0.5 * np.log(v).sum(-1)).astype(Y.dtype), e, nocond, skip)
            out[i] = e.reshape(k, G, C).sum(-1)  # scales out, channels summed
        return out

    ev = np.zeros((len(RHO_GRID), len(dsub), k, G))
    with threadpool_limits(1):  # small products: one BLAS thread each, classes in parallel (set once)
        for j, e in tasks.run(one_class, list(enumerate(dsub)), None, cpu_threads()):
            ev[:, j] = e
    le = np.where(pos >= 0, np.logaddexp.reduce(ev, axis=1), 0.0).sum(axis=(1, 2))
    return float(RHO_GRID[int(np.argmax(le))]), le


def _hypotheses(prior: ShearedPrior, still: float, trained: bool = False):
    """The classes' disparities, residual variances and log prior: the prior's disparity
    classes, then (``trained``) the class of the training moments (disparity ``inf``: it has
    none of its own; the prior mass of one disparity class), then (``still > 0``) the photo's
    own hypothesis, ``delta = 0, rho -> 0`` -- always last."""
    nd0 = len(prior.disparities)
    if prior.log_prior is None:
        logp0 = np.full(nd0, -np.log(nd0))
    else:
        logp0 = prior.log_prior - np.logaddexp.reduce(prior.log_prior)
    disp, rhos = prior.disparities, np.full(nd0, prior.rho)
    if trained:
        logp0 = np.append(logp0 + np.log(nd0 / (nd0 + 1.0)), -np.log(nd0 + 1.0))
        disp, rhos = np.append(disp, np.inf), np.append(rhos, prior.rho)
    if still > 0:
        return np.append(disp, 0.0), np.append(rhos, STILL_RHO), np.append(logp0 + np.log1p(-still), np.log(still)), nd0
    return disp, rhos, logp0, nd0


def trained_class(moments: np.ndarray, patch: int, views: tuple[int, int], dict_patch: int) -> np.ndarray:
    """The covariance of the training moments' class: the second moments (n, n) of training
    patches of ``dict_patch`` px (rows (py, px, v, u)), cut to the centre ``patch`` px, the
    patch mean removed (the evidence projects it out anyway) and scaled to unit mean variance
    per ray, like the sheared classes (whose ``R(0) = 1``)."""
    V, U = views
    M = np.asarray(moments, np.float64)
    nd = dict_patch * dict_patch * V * U
    if M.shape != (nd, nd) or not np.isfinite(M).all():
        raise LfsimError(f"sheared reconstruction: training moments must be finite ({nd}, {nd}), got {M.shape}")
    if dict_patch < patch:
        raise LfsimError(f"sheared reconstruction: training moments of {dict_patch} px patches cannot serve {patch} px windows")
    o = (dict_patch - patch) // 2
    py, px, v, u = np.meshgrid(np.arange(patch) + o, np.arange(patch) + o, np.arange(V), np.arange(U), indexing="ij")
    idx = np.ravel_multi_index((py.ravel(), px.ravel(), v.ravel(), u.ravel()), (dict_patch, dict_patch, V, U))
    M = M[np.ix_(idx, idx)]
    n = M.shape[0]
    Mc = M - M.mean(0, keepdims=True) - M.mean(1, keepdims=True) + M.mean()
    level = float(np.trace(Mc)) / n
    if not level > 0:
        raise LfsimError("sheared reconstruction: the training moments have no variance beyond the patch mean")
    return 0.5 * (Mc + Mc.T) / level


@dataclass(frozen=True)
class ShearedSettings:
    """Everything :func:`reconstruct_sheared` can be told, checked at construction.

    Attributes
    ----------
    stride : int
        Patch stride.
    patch : int
        Window side of a prior made from the capture (a trained prior brings its own).
    mode : 'soft' or 'map'
    adapt : float
        Weight of the capture's own texture statistics in ``R`` (:func:`adapt_prior`).
    hold_mean : bool
        Hold the merged estimate to the data (see the module docstring).
    noise : float, optional
        Noise standard deviation in image units (default: from the capture's sensor,
        :func:`lfsim.solve.lmmse.noise_sigma`).
    pool : int
        Disparity evidence is summed over the colour channels and pooled over
        ``(2 pool + 1)^2`` neighbouring patches (of the patch grid) before the posterior is
        formed: depth is piecewise smooth, and one patch alone has fewer measurements than its
        sheared texture has unknowns.  0 = each patch alone.
    key_chunk : int
        Distinct patch matrices processed together (memory ~ key_chunk * n * m floats).
    min_weight : float
        A window's Wiener estimate of a class is left out where the class's posterior weight
        is below this in every channel (a scene pays only for the disparities it has).
    oracle_disparity : ndarray (H, W), optional
        Bounds only: force each patch to the class nearest this map at its centre.
    clip : bool
        Clip negative radiance to 0.
    still : float
        Prior probability of the no-parallax hypothesis (0 leaves it out, and the test).
    temper : float, optional
        Weight of the pooled evidence (default: each measurement counted once,
        ``(2 pool stride + p)^2 / ((2 pool + 1)^2 p^2)``).
    decoys : int
        Decoy captures that calibrate the parallax test (module docstring, step 4); 0 = no
        test, the raw evidence decides.  A grid or mask period too small for independent
        decoy codes, or a patch grid smaller than one ``region`` in either axis, keeps the
        photo's hypothesis.
    alpha : float
        Nominal false-alarm rate of the parallax test per image.  The threshold is an extreme
        quantile of the decoys' null, so with 16 decoys it sits near their largest value: held
        out, one decoy exceeds the others' threshold somewhere in 1 to 4 of 16 cases on the real
        light fields (64 and 128 px), so the rate a decoy meets is about 1 / (decoys + 1), not
        ``alpha``, once ``alpha`` is below it.
    region : int
        The test pools the parallax log Bayes factor over ``(2 region + 1)^2`` patches.
    precision : 'single' or 'double'
        Precision of the batched products (:data:`GEMM_DTYPE`); 'double' is the reference.
    scheduler : None, 'threads', 'sync', 'processes' or a ``dask.distributed`` address
        Where the classes' passes run (:mod:`lfsim.solve.tasks`): ``None`` on this process's
        cores; the result does not depend on it.
    rho : float, optional
        The non-Lambertian residual (per-ray variance relative to the texture's) of a prior made
        from the capture; default: chosen by the capture's own evidence from :data:`RHO_GRID`
        (:func:`_choose_rho`).  A trained prior brings its own.
    moments, moments_patch : ndarray (n, n) and int, optional
        Second moments of training patches of ``moments_patch`` px (default: the prior's
        patch; e.g. a dictionary's, :meth:`~lfsim.atoms.dictionary.Dictionary.second_moments`):
        one more class, whose covariance is theirs (:func:`trained_class`) -- what the linear
        MMSE knows, inside the same mixture and the same parallax test.
    progress : bool
        Print the size of the job and each pass's progress (long jobs: many shots, large sensors).
    """

    stride: int = 2
    patch: int = 7
    mode: str = "soft"
    adapt: float = 1.0
    hold_mean: bool = True
    noise: float | None = None
    key_chunk: int = 128
    min_weight: float = 1e-4
    oracle_disparity: np.ndarray | None = None
    clip: bool = True
    pool: int = 2
    still: float = 0.5
    temper: float | None = None
    decoys: int = 16
    alpha: float = 0.01
    region: int = 4
    precision: str = "single"
    rho: float | None = None
    scheduler: str | None = None
    moments: np.ndarray | None = None
    moments_patch: int | None = None
    progress: bool = False

    def __post_init__(self):
        mode, precision, still, alpha, decoys = self.mode, self.precision, self.still, self.alpha, self.decoys
        region, pool, temper, key_chunk, min_weight = self.region, self.pool, self.temper, self.key_chunk, self.min_weight
        stride, adapt = self.stride, self.adapt
        if (not isinstance(stride, (int, float, np.integer, np.floating)) or isinstance(stride, bool)
                or int(stride) != stride or stride < 1):
            raise LfsimError(f"sheared reconstruction: stride must be a positive integer, got {stride!r}")
        object.__setattr__(self, "stride", int(stride))
        if (not isinstance(self.patch, (int, np.integer)) or isinstance(self.patch, bool) or not 2 <= self.patch <= 64):
            raise LfsimError(f"sheared reconstruction: patch must be an integer in [2, 64], got {self.patch!r}")
        if not 0 <= adapt <= 1:
            raise LfsimError(f"sheared prior: adapt weight must lie in [0, 1], got {adapt}")
        if mode not in MODES:
            raise LfsimError(f"sheared reconstruction: mode must be one of {', '.join(MODES)}, got {mode!r}")
        if self.rho is not None and (isinstance(self.rho, bool) or not isinstance(self.rho, (int, float))
                                     or not 0 < self.rho <= 10):
            raise LfsimError(f"sheared reconstruction: rho must be a number in (0, 10] or None (chosen by the "
                             f"evidence), got {self.rho!r}")
        if precision not in ("single", "double"):
            raise LfsimError(f"sheared reconstruction: precision must be 'single' or 'double', got {precision!r}")
        if not (0 <= still < 1 and 0 < alpha < 1 and int(decoys) == decoys >= 0 and int(region) == region >= 0
                and int(pool) == pool >= 0 and (temper is None or 0 < temper <= 1)
                and int(key_chunk) == key_chunk >= 1 and 0 <= min_weight < 1):
            raise LfsimError(f"sheared reconstruction: needs 0 <= still < 1, 0 < alpha < 1, integers decoys, region, "
                             f"pool >= 0, key_chunk >= 1, 0 <= min_weight < 1 and 0 < temper <= 1; got still={still}, "
                             f"alpha={alpha}, decoys={decoys}, region={region}, pool={pool}, key_chunk={key_chunk}, "
                             f"min_weight={min_weight}, temper={temper}")


#: the names of :class:`ShearedSettings`' fields
SETTINGS = frozenset(f.name for f in dataclasses.fields(ShearedSettings))


@small_pages()
def reconstruct_sheared(capture, prior: ShearedPrior | None = None, settings: ShearedSettings | None = None,
                        **options):
    """Reconstruct a capture's light field with the sheared Gaussian scale mixture.

    Parameters
    ----------
    capture : Capture
        Sensor images (S, H, W, C) and a per-pixel operator (any number of shots).
    prior : ShearedPrior, optional
        Trained statistics (:func:`lfsim.atoms.sheared.train_sheared_prior`); without one, a
        prior is made from the capture alone (:func:`lfsim.atoms.sheared.capture_prior`).
    settings : ShearedSettings, optional
        The settings (default: :class:`ShearedSettings`'s); ``options`` override any of its
        fields by name.

    Returns
    -------
    lf : ndarray (V, U, H, W, C) float32
    info : dict
        ``disparity`` (grid rows, grid cols) posterior-mean disparity per patch,
        ``p_parallax`` (grid rows, grid cols) the posterior probability of parallax,
        ``positions``, timings per stage, the noise level and prior used, ``log_evidence``
        (the capture's log evidence under the prior's classes), ``gflop`` (the products'
        arithmetic, for the cost model of ``benchmarks/sheared_bench.py``).
    """
    t0 = time.perf_counter()
    bad = set(options) - SETTINGS
    if bad:
        raise LfsimError(f"sheared reconstruction: no setting(s) {', '.join(sorted(bad))}; known: {', '.join(sorted(SETTINGS))}")
    st = dataclasses.replace(settings or ShearedSettings(), **options) if options else (settings or ShearedSettings())
    stride, mode, adapt, hold_mean, noise, key_chunk = st.stride, st.mode, st.adapt, st.hold_mean, st.noise, st.key_chunk
    min_weight, oracle_disparity, clip, pool, still, temper = (st.min_weight, st.oracle_disparity, st.clip, st.pool,
                                                                st.still, st.temper)
    decoys, alpha, region, precision, scheduler = st.decoys, st.alpha, st.region, st.precision, st.scheduler
    moments, moments_patch, progress = st.moments, st.moments_patch, st.progress
    own_prior = prior is None
    if not own_prior and st.rho is not None:
        raise LfsimError("sheared reconstruction: rho sets the residual level of a prior made from the capture; "
                         f"a trained prior brings its own ({prior.rho:g}); drop rho, or use the capture's prior")
    if prior is not None and prior.meta.get("scale_unit", SCALE_UNIT) != SCALE_UNIT:
        raise LfsimError("sheared prior: its contrast scales are absolute (learned by an earlier lfsim), so the "
                         "result would depend on the capture's units; learn the prior again (lfsim learn ...)")
    op = capture.operator
    if getattr(op, "weights", None) is None:
        raise LfsimError(f"sheared reconstruction needs a per-pixel operator; {op.name!r} has no weights")
    dtype = GEMM_DTYPE if precision == "single" else np.float64
    im = np.asarray(capture.images, np.float32)
    # an operator in far-off units (transmission 1e-20 or 1e20) is brought to unit transmission
    # and the radiance scaled back at the end: the products then carry it in float32
    tau = op.tau()
    if not (np.isfinite(tau) and tau > 0):
        raise LfsimError(f"sheared reconstruction: the operator transmits no light (mean transmission {tau:g})")
    units = tau if not 1e-3 <= tau <= 1e3 else 1.0
    if units != 1.0:
        op = PixelwiseOperator(op.weights / np.float32(units), op.period, op.name)
    S, V, U, H, W = op.weights.shape
    C = im.shape[-1]
    sigma = noise_sigma(capture) if noise is None else float(noise)
    # work in units of the images' RMS (one number, undone at the end): the model is then the
    # same for normalised radiance and raw counts, and float32 products never see 1e-30 or 1e30
    gain = float(np.sqrt(np.mean(np.square(im, dtype=np.float64))))
    gain = gain if np.isfinite(gain) and gain > 0 else 1.0
    im = im / np.float32(gain) if gain != 1.0 else im
    sigma_in, sigma = sigma, sigma / gain
    nvar = photo_noise_var(op, sigma)
    photo = view_mean(op, im)  # the no-angle image: the capture prior's texture, and the decoys'
    try:
        if prior is None:
            prior = capture_prior(photo[..., 0], patch=int(st.patch), views=max(V, U), noise_var=nvar)
        elif adapt > 0:
            prior = adapt_prior(prior, op, im, adapt, nvar)
    except NoTexture:  # a flat capture (a white wall, a flat field): the photo is all there is
        rec = no_angle(op, im) * np.float32(gain / units)
        return (np.maximum(rec, 0.0) if clip else rec), {
            "noise_sigma": sigma_in, "textureless": True, "positions": None, "gflop": 0.0,
            "time_total_s": time.perf_counter() - t0}
    p = prior.patch
    if p > min(H, W):
        raise LfsimError(f"sheared reconstruction: patch {p} larger than the {W}x{H} sensor")
    need = prior_lag(p, max(V, U), prior.disparities)
    if prior.lag < need:
        raise LfsimError(f"sheared prior: R covers lags +-{prior.lag}; {p} px windows over {V}x{U} views with "
                         f"disparities up to +-{np.abs(prior.disparities).max():g} px/view need +-{need}")
    grid = PatchGrid(H, W, p, int(stride))
    win = _Windows(op, im, grid, dtype)
    N, K, m, n = win.N, win.K, win.m, win.n
    ny, nx = grid.shape
    # the scales are relative to the no-angle image's power: rec(a y) = a rec(y)
    power = float(np.mean(np.square(photo, dtype=np.float64)))
    sc = prior.scales * (power if np.isfinite(power) and power > 0 else 1.0)
    nS = len(sc)
    # the noise variance, with a floor: a model is never exact, and a noiseless capture would
    # otherwise make its evidence infinitely confident (NOISE_FLOOR of the images' RMS)
    noise_var = sigma ** 2 + (NOISE_FLOOR * float(np.sqrt(np.mean(np.square(im, dtype=np.float64))))) ** 2 + 1e-30
    Strained = None if moments is None else trained_class(moments, p, (V, U), int(moments_patch or p))
    disp, rhos, logp0, nd0 = _hypotheses(prior, still, Strained is not None)
    nD = len(disp)


    # decoys: the no-angle image re-coded by the operator's own patch matrices taken elsewhere;
    # their evidence calibrates the parallax test
    nd_dec = int(decoys) if still > 0 else 0
    untestable = False
    if nd_dec:
        dmaps = _decoy_keys(nd_dec, grid, win.key_of, win.ukeys, getattr(op, "period", None), int(region))
        # too small a grid or period for independent codes, or a grid smaller than one of the
        # test's regions (each decoy is then one number, and the null's spread is no estimate):
        # keep the photo's hypothesis
        untestable = len(dmaps) < MIN_CODES or min(ny, nx) < 2 * int(region) + 1
        plan = [] if untestable else _decoy_plan(nd_dec, dmaps, win.key_of)
        nd_dec = len(plan)
        if nd_dec:
            win.add_decoys(photo, plan)
    idx1 = _padded(win.key_of, K)  # the windows, grouped by patch matrix
    idxd = _padded(win.dec_key, K) if win.dec_key.size else np.full((K, 0), -1)  # the decoys, likewise
    isz = np.dtype(dtype).itemsize
    threads = cpu_threads()
    per_class = K * m * (m * isz + 8)  # one class's eigenvalues and vectors, kept for pass 2
    cache = min(nD, CACHE_BYTES // per_class)  # that many classes' are kept
    choose = own_prior and st.rho is None  # the residual level from the capture's evidence: its cost counts too
    est = (nD * (2.0 * C * (idx1.size * m * (m + nS) + idxd.size * m * (win.P + nS)) + _mats_flop(win, K))
           + (_rho_flop(win, nS) if choose else 0.0)) / 1e9
    check_cost(est, f"sheared reconstruction: the evidence alone ({S} shot(s) make {m} x {m} matrices for each of "
                    f"{K} patch matrices and {nD} classes)", "use fewer shots or a smaller sensor, or method no-angle")
    check_memory(idx1.size * C * m * isz + N * C * (nD * (nS * 4 + 8) + m * 8) + nd_dec * N * nD * 8
                 + (8 * N * C * win.P * 8 if nd_dec else 0)  # the decoys' windows, up to 8 transforms
                 + cache * per_class
                 + threads * (max(CHUNK_BYTES, _key_bytes(m, n)) + ITEM_CHUNK * C * (3 * m + nS + n) * 8)
                 + (16.0 + 4 * threads) * V * U * H * W * C, f"the sheared reconstruction of {W}x{H} px x {C} channels, "
                 f"{S} shot(s), {nD} classes")
    # the capture's own prior: its residual level from its own evidence (a small fraction of the
    # evidence pass, so after the job's cost and memory are known to be affordable), or as stated
    if progress:
        print(f"  {N} windows x {C} channel(s), {S} shot(s), {K} patch matrices of {m} x {n}, {nD} classes, "
              f"{nd_dec} decoys: about {est:.0f} GFLOP for the evidence"
              + (" and the residual level's" if choose else ""), flush=True)
    rho_evidence, t_rho = None, time.perf_counter()
    if own_prior:
        rho, rho_evidence = (st.rho, None) if not choose else _choose_rho(win, prior, sc, noise_var)
        if progress and choose:
            print(f"  residual level {rho:g} from the capture's evidence, {time.perf_counter() - t0:.1f} s", flush=True)
        prior = ShearedPrior(prior.R, prior.patch, prior.disparities, prior.scales, float(rho), prior.log_prior,
                             {**prior.meta, "rho_from": "stated" if st.rho is not None else "evidence"})
        disp, rhos, logp0, nd0 = _hypotheses(prior, still, Strained is not None)
    t_rho = time.perf_counter() - t_rho
    Yp = np.empty(idx1.shape + (C, m), dtype)  # every window, grouped by key: built in chunks
    for ks in _key_chunks(idx1, key_chunk, m, n):
        Yp[ks] = win.gather(idx1[ks], np.arange(ks.start, ks.stop))
    job = _ClassPasses(win, Yp, idx1, idxd, _Classes(prior.R, disp, rhos, bool(prior.meta.get("blurred")), sc, Strained),
                       noise_var, key_chunk, cache > 0)
    kept: dict = {}  # class -> (summed log evidence, eigenvalues, eigenvectors in the products' precision)
    ev = np.zeros((nD, N, C))  # log p(y_i | delta), the scales marginalised, per channel
    cond = np.zeros((nD, N * C, nS), np.float32)  # log p(s | delta, y_i), rows (window, channel)
    evdec = np.zeros((nd_dec * N, nD))
    flop = t_cov = 0.0
    # one BLAS thread per task, set once here: per-task limits of concurrent threads would undo
    # each other (the setting is process-wide)
    with threadpool_limits(1):
        for di, r in tasks.run(job.evidence, [(di,) for di in range(nD)], scheduler, threads):
            if progress and (di + 1) % max(1, nD // 4) == 0:
                print(f"  evidence: {di + 1}/{nD} classes, {time.perf_counter() - t0:.1f} s", flush=True)
            ev[di], cond[di], evdec[:, di] = r["ev"], r["cond"], r["evdec"]
            if cache:  # the classes of largest summed evidence (whatever order they arrive in)
                kept[di] = (float(r["ev"].sum()), r["lam"], r["PU"])
                if len(kept) > cache:
                    del kept[min(kept, key=lambda c: (kept[c][0], -c))]
            flop += r["flop"]
            t_cov += r["t_cov"]
    job.Yp = Yp = None  # pass 2 gathers its few windows itself
    t1 = time.perf_counter()

    # one disparity per window for all colour channels, and disparity is piecewise smooth: the
    # disparity evidence (scale marginalised) is summed over the channels and pooled over
    # (2 pool + 1)^2 neighbouring patches; each patch and channel keeps its own contrast posterior
    ev = ev.transpose(1, 2, 0)  # (N, C, nD)
    log_evidence = float(np.logaddexp.reduce(ev[..., :nd0] + (logp0[:nd0] - np.logaddexp.reduce(logp0[:nd0])),
                                             axis=2).sum())
    k = 2 * int(pool) + 1
    if temper is None:   # overlapping windows see the same pixels: count each measurement once
        temper = min(1.0, (2 * int(pool) * grid.stride + p) ** 2 / (k * k * p * p))

    def pooled(e):  # (N, C, nD) or channel-summed (N, nD) -> (N, nD): neighbours pooled, tempered
        e = e.sum(axis=1) if e.ndim == 3 else e
        if pool > 0:
            e = uniform_filter(e.reshape(ny, nx, nD), size=(k, k, 1), mode="nearest").reshape(N, nD) * k * k
        return float(temper) * e

    evp = pooled(ev)
    odds = None
    # the disparity posterior per window, (N, nD); the full posterior of (delta, s) for window i
    # and channel c is lpd[i, delta] + cond[delta, (i, c), s] (cond is normalised over s)
    if nd_dec:
        evd = np.stack([pooled(e) for e in evdec.reshape(nd_dec, N, nD)])
        lpd, odds = _parallax_odds(evp, evd, logp0, still, alpha, (ny, nx), region)
    elif untestable:
        lpd = np.where(np.arange(nD) == nD - 1, 0.0, -np.inf)[None, :].repeat(N, 0)
    else:
        lpd = evp + logp0[None, :]
    if oracle_disparity is not None:
        od = np.asarray(oracle_disparity)[win.YY + p // 2, win.XX + p // 2]
        force = np.abs(disp[None, :] - od[:, None]).argmin(1)
        lpd = np.where(np.arange(nD)[None, :] == force[:, None], 0.0, -np.inf)
    if mode == "map":
        lpd = np.where(np.arange(nD)[None, :] == lpd.argmax(1)[:, None], 0.0, -np.inf)
    pd = np.exp(lpd - lpd.max(1, keepdims=True))
    pd /= pd.sum(1, keepdims=True)  # (N, nD)
    t2 = time.perf_counter()

    # pass 2: the posterior mean, per window the sum over the classes it needs of
    # (Sigma_delta + rho I) Phi^T Pi U diag(g) z = (PU^T T)^T coef, and its image Phi f
    acc = np.zeros((V, U, H, W, C), np.float32)  # the overlap-added posterior means (less the window means)
    PhiF = np.zeros((N, C, m))
    todo = [(di, np.flatnonzero(pd[:, di] >= min_weight)) for di in range(nD)]
    todo = [(di, sel, pd[sel, di], cond[di].reshape(N, C, nS)[sel]) + (kept[di][1:] if di in kept else (None, None))
            for di, sel in todo if sel.size]
    with threadpool_limits(1):
        for _, (sel, a, pf, fl, tc) in tasks.run(job.estimate, todo, scheduler, threads):
            acc += a
            PhiF[sel] += pf
            flop += fl
            t_cov += tc
    t3 = time.perf_counter()
    # the patch mean by least squares on the residual, then the overlap average
    Mn = win.Mk[win.key_of]  # (N, m)
    mu = np.einsum("nm,ncm->nc", Mn, win.Y - PhiF) / (Mn ** 2).sum(1)[:, None]
    # each window's mean is a constant over its rays: overlap-added as one view, the same in all
    mimg = LightFieldPatches((1, 1, H, W), p, grid.stride).adjoint(
        np.broadcast_to(mu[:, None, :], (N, p * p, C)).astype(np.float32))
    rec = (acc + mimg) / grid.counts()[None, None, :, :, None].astype(np.float32)
    if hold_mean:
        rec = hold_view_mean(op, im, rec)
    if clip:
        np.maximum(rec, 0.0, out=rec)
    if gain != 1.0 or units != 1.0:
        rec *= np.float32(gain / units)
    if not np.isfinite(rec).all():
        raise LfsimError("sheared reconstruction: non-finite values produced" + (
            f" (the radiance, {gain / units:.3g} times the images' RMS over the operator's transmission, "
            "leaves float32's range)" if gain / units > 1e30 else ""))
    t4 = time.perf_counter()
    finite = np.isfinite(disp)
    info = {"disparity": (pd[:, finite] * disp[None, finite]).sum(1).reshape(grid.shape), "positions": (grid.ys, grid.xs),
            "noise_sigma": sigma_in, "distinct_patch_matrices": int(K), "classes": [int(nD), int(nS)],
            "pool": int(pool), "log_evidence": log_evidence, "parallax_test": None if odds is None else
            {"z_critical": odds["z_critical"], "p_parallax_mean": float(odds["p_parallax"].mean())},
            "p_parallax": None if odds is None else odds["p_parallax"].reshape(grid.shape),
            "prior": {"patch": int(prior.patch), "rho": float(prior.rho), "rho_from": prior.meta.get("rho_from", "prior"),
                      "rho_log_evidence": None if rho_evidence is None else dict(zip(RHO_GRID, rho_evidence.tolist())),
                      "learned_disparity_prior": prior.log_prior is not None,
                      "source": prior.meta.get("source", "training"), "adapted": float(adapt)},
            "classes_per_window": float((pd >= min_weight).sum() / N),
            "p_trained": None if Strained is None else float(pd[:, ~finite].sum() / N), "gflop": flop / 1e9, "threads": threads,
            "time_covariance_s": t_cov, "time_rho_s": t_rho, "time_evidence_s": t1 - t0 - t_rho, "time_posterior_s": t2 - t1,
            "time_estimate_s": t3 - t2, "time_merge_s": t4 - t3, "time_total_s": t4 - t0}
    return rec, info
