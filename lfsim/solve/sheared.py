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

Cost: about (distinct patch matrices) x (disparity classes) eigen-decompositions of
``m x m`` matrices plus batched products over patches.  An untiled (calibrated) operator has
one patch matrix per patch and costs proportionally more.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import uniform_filter
from threadpoolctl import threadpool_limits

from ..atoms.patches import PatchGrid
from ..atoms.sheared import ShearedPrior, autocovariance, capture_prior, prior_lag, sheared_covariance
from ..errors import LfsimError, available_memory
from .baselines import hold_view_mean, view_mean, view_mean_weights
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


def _decoy_keys(count, grid, key_of, ukeys, period) -> list[np.ndarray]:
    """Up to ``count`` decoy key maps (one patch-matrix index per patch): the operator's code
    at an offset of the patch grid -- modulo the period for a tiled operator (the offset must
    then land on codes the grid has), or the grid rolled for an untiled one."""
    ny, nx = grid.shape
    YY, XX = np.meshgrid(grid.ys, grid.xs, indexing="ij")
    lookup = {tuple(k): i for i, k in enumerate(np.asarray(ukeys))} if period else None
    sep = DECOY_SEPARATION
    cands = sorted(((a, b) for a in range(0, 16) for b in range(-15, 16) if a > 0 or b > 0),
                   key=lambda ab: (max(abs(ab[0]), abs(ab[1])), ab))
    chosen, maps = [(0, 0)], []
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

            def far(o):
                return max(abs(dy - o[0]), abs(dx - o[1])) >= sep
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
    quantile (``alpha`` the chance of a false alarm in the image), with a logistic ramp of about
    one unit of ``z`` and prior odds ``(1 - still) / still``.  (Normalising by each window's own
    decoy spread finds more parallax -- +2.8 against +1.8 dB on HCI at 128 px -- but its null is
    too noisy with the few codes a tile offers: one false alarm cost 2.5 dB on a Lytro Illum
    light field at 64 px.  The price of the image-wide scale is power: on rendered scenes whose
    every plane has parallax the null's tail is heavy and little parallax is found.)  Within the parallax hypothesis the classes keep their evidence and
    prior."""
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


def reconstruct_sheared(capture, prior: ShearedPrior | None = None, stride: int = 2, mode: str = "soft",
                        adapt: float = 1.0, hold_mean: bool = True, noise: float | None = None,
                        key_chunk: int = 128, min_weight: float = 1e-4, oracle_disparity=None, clip: bool = True,
                        pool: int = 2, still: float = 0.5, temper: float | None = None,
                        decoys: int = 16, alpha: float = 0.01, region: int = 4):
    """Reconstruct a capture's light field with the sheared Gaussian scale mixture.

    Parameters
    ----------
    capture : Capture
        Sensor images (S, H, W, C) and a per-pixel operator (any number of shots).
    prior : ShearedPrior, optional
        Trained statistics (:func:`lfsim.atoms.sheared.train_sheared_prior`); without one, a
        prior is made from the capture alone (:func:`lfsim.atoms.sheared.capture_prior`).
    stride : int
        Patch stride.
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
        Disparity classes whose posterior never exceeds this skip the second pass.
    oracle_disparity : ndarray (H, W), optional
        Bounds only: force each patch to the class nearest this map at its centre.
    still : float
        Prior probability of the no-parallax hypothesis (0 leaves it out, and the test).
    temper : float, optional
        Weight of the pooled evidence (default: each measurement counted once,
        ``(2 pool stride + p)^2 / ((2 pool + 1)^2 p^2)``).
    decoys : int
        Decoy captures that calibrate the parallax test (module docstring, step 4); 0 = no
        test, the raw evidence decides.  A grid or mask period too small for independent
        decoy codes keeps the photo's hypothesis.
    alpha : float
        False-alarm rate of the parallax test per image.
    region : int
        The test pools the parallax log Bayes factor over ``(2 region + 1)^2`` patches.

    Returns
    -------
    lf : ndarray (V, U, H, W, C) float32
    info : dict
        ``disparity`` (grid rows, grid cols) posterior-mean disparity per patch,
        ``p_parallax`` (grid rows, grid cols) the posterior probability of parallax,
        ``positions``, timings, the noise level and prior used, ``log_evidence`` (the
        capture's log evidence under the prior's classes).
    """
    t0 = time.perf_counter()
    if mode not in MODES:
        raise LfsimError(f"sheared reconstruction: mode must be one of {', '.join(MODES)}, got {mode!r}")
    if not (0 <= still < 1 and 0 < alpha < 1 and int(decoys) == decoys >= 0 and int(region) == region >= 0
            and int(pool) == pool >= 0 and (temper is None or 0 < temper <= 1)):
        raise LfsimError(f"sheared reconstruction: needs 0 <= still < 1, 0 < alpha < 1, integers decoys, region, "
                         f"pool >= 0 and 0 < temper <= 1; got still={still}, alpha={alpha}, decoys={decoys}, "
                         f"region={region}, pool={pool}, temper={temper}")
    op = capture.operator
    w = getattr(op, "weights", None)
    if w is None:
        raise LfsimError(f"sheared reconstruction needs a per-pixel operator; {op.name!r} has no weights")
    w = np.asarray(w, np.float32)
    im = np.asarray(capture.images, np.float32)
    S, V, U, H, W = w.shape
    C = im.shape[-1]
    sigma = noise_sigma(capture) if noise is None else float(noise)
    nvar = photo_noise_var(op, sigma)
    photo = view_mean(op, im)  # the no-angle image: the capture prior's texture, and the decoys'
    if prior is None:
        prior = capture_prior(photo[..., 0], views=V, noise_var=nvar)
    elif adapt > 0:
        prior = adapt_prior(prior, op, im, adapt, nvar)
    p = prior.patch
    if p > min(H, W):
        raise LfsimError(f"sheared reconstruction: patch {p} larger than the {W}x{H} sensor")
    need = prior_lag(p, max(V, U), prior.disparities)
    if prior.lag < need:
        raise LfsimError(f"sheared prior: R covers lags +-{prior.lag}; {p} px windows over {V}x{U} views with "
                         f"disparities up to +-{np.abs(prior.disparities).max():g} px/view need +-{need}")
    grid = PatchGrid(H, W, p, int(stride))
    P, J = p * p, V * U
    n, m = P * J, S * P
    YY, XX = np.meshgrid(grid.ys, grid.xs, indexing="ij")
    YY, XX = YY.ravel(), XX.ravel()
    Npt = YY.size
    per = getattr(op, "period", None)
    kyx = np.stack([YY % per[0], XX % per[1]], 1) if per else np.stack([YY, XX], 1)
    ukeys, key_of = np.unique(kyx, axis=0, return_inverse=True)
    key_of = key_of.ravel()
    K_all = len(ukeys)
    rep = np.zeros(K_all, int)
    rep[key_of[::-1]] = np.arange(Npt)[::-1]  # first patch of each key
    win = sliding_window_view(im, (p, p), axis=(1, 2))  # (S, H-p+1, W-p+1, C, p, p)
    Y = win[:, YY, XX].transpose(1, 0, 3, 4, 2).reshape(Npt, m, C).astype(np.float64)
    wt = w.transpose(0, 3, 4, 1, 2)  # (S, H, W, V, U)
    Wk = np.stack([wt[:, YY[r]:YY[r] + p, XX[r]:XX[r] + p].reshape(S, P, J) for r in rep]).astype(np.float64)
    Mk = Wk.sum(-1).reshape(K_all, m)  # Phi_p 1
    nrm = np.linalg.norm(Mk, axis=1, keepdims=True)
    if not (nrm > 0).all():
        raise LfsimError("sheared reconstruction: a patch receives no light through the mask")
    q = Mk / nrm
    disp, sc = prior.disparities, prior.scales
    # the noise variance, with a floor: a model is never exact, and a noiseless capture would
    # otherwise make its evidence infinitely confident (NOISE_FLOOR of the images' RMS)
    tau = sigma ** 2 + (NOISE_FLOOR * float(np.sqrt(np.mean(np.square(im, dtype=np.float64))))) ** 2 + 1e-30
    rho = prior.rho
    # the hypotheses: the prior's disparity classes (with its rho), and the photo's own
    # hypothesis -- no parallax at all (delta = 0, rho -> 0) -- with prior probability ``still``
    nd0 = len(prior.disparities)
    logp0 = np.zeros(nd0) if prior.log_prior is None else prior.log_prior - np.logaddexp.reduce(prior.log_prior)
    logp0 = logp0 - (np.log(nd0) if prior.log_prior is None else 0.0)
    if still > 0:
        disp = np.append(prior.disparities, 0.0)
        rhos = np.append(np.full(nd0, rho), STILL_RHO)
        logp0 = np.append(logp0 + np.log1p(-still), np.log(still))
    else:
        disp, rhos = prior.disparities, np.full(nd0, rho)
    nD, nS = len(disp), len(sc)
    order = np.argsort(key_of, kind="stable")  # patches grouped by patch matrix
    bounds = np.searchsorted(key_of[order], np.arange(K_all + 1))
    groups = [order[bounds[k]:bounds[k + 1]] for k in range(K_all)]
    Wk32 = Wk.astype(np.float32)
    Wr = np.ascontiguousarray(Wk32.transpose(0, 2, 3, 1).reshape(K_all * P, J, S))  # per (key, pixel): J x S
    cache_bytes = nD * K_all * m * m * 4
    cache = cache_bytes <= 0.25 * available_memory()  # keep the eigenvectors between the passes when they fit
    PUc = np.zeros((nD, K_all, m, m), np.float32) if cache else None

    def covariance(di):
        return sheared_covariance(prior.R, p, V, U, disp[di], deblur=bool(prior.meta.get("blurred"))) \
            + rhos[di] * np.eye(n)  # Sigma_delta + rho I

    def key_mats(Sd, ks):
        """Eigen-decompositions of Pi Phi_k (Sigma_delta + rho I) Phi_k^T Pi for keys ``ks``."""
        Wc = Wk32[ks]  # (K, S, P, J); the products in single precision (half the memory traffic)
        K = Wc.shape[0]
        T1 = np.matmul(Wc.transpose(2, 0, 1, 3).reshape(P, K * S, J), Sd.astype(np.float32).reshape(P, J, n))
        T1 = T1.reshape(P, K, S, P, J).transpose(1, 3, 2, 0, 4).reshape(K * P, S * P, J)  # (K P_y, S P_x, J)
        A = np.matmul(T1, Wr[ks.start * P:ks.stop * P])  # (K P_y, S P_x, S_t)
        A = A.reshape(K, P, S, P, S).transpose(0, 2, 3, 4, 1).reshape(K, m, m).astype(np.float64)
        A = 0.5 * (A + A.transpose(0, 2, 1))
        qk = q[ks]  # Pi = I - q q^T is a rank-one update: Pi A Pi in O(m^2) per key, not two m^3 products
        Aq = np.einsum("kij,kj->ki", A, qk)
        qAq = np.einsum("ki,ki->k", qk, Aq)
        Ap = A - qk[:, :, None] * Aq[:, None, :] - Aq[:, :, None] * qk[:, None, :] \
            + qAq[:, None, None] * qk[:, :, None] * qk[:, None, :]
        lam, Uv = np.linalg.eigh(Ap)
        return np.maximum(lam, 0.0), Uv - qk[:, :, None] * np.einsum("ki,kij->kj", qk, Uv)[:, None, :]

    def chunks():
        for k0 in range(0, K_all, key_chunk):
            yield slice(k0, min(k0 + key_chunk, K_all))

    # decoys: the no-angle image re-coded by the operator's own patch matrices taken elsewhere
    # (the patch grid rolled by a few patches); their evidence calibrates the parallax test
    ny, nx = grid.shape
    nd_dec = int(decoys) if still > 0 else 0
    untestable = False
    if nd_dec:
        cwin = _square_symmetries(sliding_window_view(photo.astype(np.float64), (p, p), axis=(0, 1))[YY, XX])  # (8, N, C, p, p)
        cwin = np.ascontiguousarray(cwin.reshape(8 * Npt, C, P))
        dmaps = _decoy_keys(nd_dec, grid, key_of, ukeys, per)  # never more codes than decoys
        untestable = len(dmaps) < MIN_CODES  # too small a grid or period: keep the photo's hypothesis
        plan = [] if untestable else _decoy_plan(nd_dec, dmaps, key_of)
        nd_dec = len(plan)
    if nd_dec:
        dec_key = np.concatenate([k for k, _ in plan])
        dec_win = np.concatenate([t * Npt + np.arange(Npt) for _, t in plan])  # rows of cwin
        dorder = np.argsort(dec_key, kind="stable")
        dbounds = np.searchsorted(dec_key[dorder], np.arange(K_all + 1))
        evdec = np.zeros((nd_dec * Npt, nD))
    # pass 1: the evidence of every class for every patch (and every decoy)
    Zs = np.zeros((nD, Npt, m, C))
    lams = np.zeros((nD, K_all, m))
    logpost = np.zeros((Npt, C, nD, nS))
    with threadpool_limits(1):  # many small products: one BLAS thread each is fastest
        for di, dl in enumerate(disp):
            Sd = covariance(di)
            for ks in chunks():
                lam, PU = key_mats(Sd, ks)
                lams[di, ks] = lam
                if cache:
                    PUc[di, ks] = PU
                for kk in range(ks.stop - ks.start):
                    pts = groups[ks.start + kk]
                    if pts.size:
                        Zs[di, pts] = np.einsum("nmc,mk->nkc", Y[pts], PU[kk])
                    if nd_dec:
                        dp = dorder[dbounds[ks.start + kk]:dbounds[ks.start + kk + 1]]
                        if dp.size:  # z = U^T Pi (Phi_k 1 * photo window), one product per key
                            G = np.einsum("sp,spk->pk", Mk[ks.start + kk].reshape(S, P), PU[kk].reshape(S, P, m))
                            zd = np.matmul(cwin[dec_win[dp]], G)  # (n, C, m)
                            vd = sc[:, None] * lam[kk][None, :] + tau  # (nS, m)
                            ld = -0.5 * (np.matmul(zd ** 2, (1.0 / vd).T) + np.log(vd).sum(-1))  # (n, C, nS)
                            evdec[dp, di] = np.logaddexp.reduce(ld, axis=2).sum(1)
            v = sc[None, None, :, None] * lams[di][key_of][:, None, None, :] + tau  # (N, 1, nS, m)
            logpost[:, :, di, :] = -0.5 * (np.einsum("nkc,nsk->ncs", Zs[di] ** 2, 1.0 / v[:, 0])
                                           + np.log(v[:, 0]).sum(-1)[:, None, :])
    # one disparity per window for all colour channels, and disparity is piecewise smooth: the
    # disparity evidence (scale marginalised) is summed over the channels and pooled over
    # (2 pool + 1)^2 neighbouring patches; each patch and channel keeps its own contrast posterior
    ev = np.logaddexp.reduce(logpost, axis=3)  # (N, C, nD)
    log_evidence = float(np.logaddexp.reduce(ev[..., :nd0] + (logp0[:nd0] - np.logaddexp.reduce(logp0[:nd0])),
                                             axis=2).sum())
    cond = logpost - ev[..., None]  # log p(s | delta, y_i, channel)
    k = 2 * int(pool) + 1
    if temper is None:   # overlapping windows see the same pixels: count each measurement once
        temper = min(1.0, (2 * int(pool) * grid.stride + p) ** 2 / (k * k * P))

    def pooled(e):  # (N, C, nD) or channel-summed (N, nD) -> (N, nD): neighbours pooled, tempered
        e = e.sum(axis=1) if e.ndim == 3 else e
        if pool > 0:
            e = uniform_filter(e.reshape(ny, nx, nD), size=(k, k, 1), mode="nearest").reshape(Npt, nD) * k * k
        return float(temper) * e

    ev = pooled(ev)
    odds = None
    if nd_dec:
        evd = np.stack([pooled(e) for e in evdec.reshape(nd_dec, Npt, nD)])
        logpost_d, odds = _parallax_odds(ev, evd, logp0, still, alpha, (ny, nx), region)
        logpost = cond + logpost_d[:, None, :, None]
    elif untestable:
        logpost = cond + np.where(np.arange(nD) == nD - 1, 0.0, -np.inf)[None, None, :, None]
    else:
        logpost = cond + (ev + logp0[None, :])[:, None, :, None]
    if oracle_disparity is not None:
        od = np.asarray(oracle_disparity)[YY + p // 2, XX + p // 2]
        force = np.abs(disp[None, :] - od[:, None]).argmin(1)
        mask = np.full((Npt, nD), -np.inf)
        mask[np.arange(Npt), force] = 0.0
        logpost = logpost + mask[:, None, :, None]
    if mode == "map":
        ev = np.logaddexp.reduce(logpost, axis=3)
        best = ev.argmax(2)
        mask = np.full(ev.shape, -np.inf)
        np.put_along_axis(mask, best[..., None], 0.0, axis=2)
        logpost = logpost + mask[..., None]
    logpost -= logpost.max(axis=(2, 3), keepdims=True)
    post = np.exp(logpost)
    post /= post.sum(axis=(2, 3), keepdims=True)  # (N, C, nD, nS)
    pdisp = post.sum(3)
    t1 = time.perf_counter()

    # pass 2: the posterior mean, sum over classes of (Sigma_delta + rho I) Phi^T Pi U diag(g) z
    F = np.zeros((Npt, n, C))
    Wn = Wk[key_of]  # (N, S, P, J)
    for di, dl in enumerate(disp):
        if pdisp[:, :, di].max() < min_weight:
            continue
        gain = sc[None, None, :] / (sc[None, None, :] * lams[di][key_of][:, :, None] + tau)  # (N, m, nS)
        coef = np.einsum("nkc,ncs,nks->nkc", Zs[di], post[:, :, di, :], gain)  # (N, m, C)
        b = np.empty_like(coef)
        Sd = covariance(di)   # once per class: for the eigenvectors (when not cached) and the estimate
        with threadpool_limits(1):
            for ks in chunks():
                PU = PUc[di, ks] if cache else key_mats(Sd, ks)[1]
                for kk in range(ks.stop - ks.start):
                    pts = groups[ks.start + kk]
                    if pts.size:
                        b[pts] = np.einsum("mk,nkc->nmc", PU[kk], coef[pts])
        u = np.einsum("nspj,nspc->npjc", Wn, b.reshape(Npt, S, P, C)).reshape(Npt, n, C)  # Phi^T b
        F += np.einsum("ij,njc->nic", Sd, u, optimize=True)
    # the patch mean by least squares on the residual, then the overlap average
    Fr = F.reshape(Npt, P, J, C)
    PhiF = np.einsum("nspj,npjc->nspc", Wk[key_of], Fr).reshape(Npt, m, C)
    Mn = Mk[key_of]
    mu = np.einsum("nm,nmc->nc", Mn, Y - PhiF) / (Mn ** 2).sum(1)[:, None]
    est = (Fr + mu[:, None, None, :]).reshape(Npt, p, p, V, U, C)
    acc = np.zeros((V, U, H, W, C))
    cnt = np.zeros((H, W))
    for i in range(p):
        for j in range(p):
            acc[:, :, YY + i, XX + j] += est[:, i, j].transpose(1, 2, 0, 3)  # positions are distinct
            cnt[YY + i, XX + j] += 1.0
    rec = (acc / cnt[None, None, :, :, None]).astype(np.float32)
    if hold_mean:
        rec = hold_view_mean(op, im, rec)
    if clip:
        np.maximum(rec, 0.0, out=rec)
    if not np.isfinite(rec).all():
        raise LfsimError("sheared reconstruction: non-finite values produced")
    info = {"disparity": (pdisp[:, 0] * disp[None, :]).sum(1).reshape(grid.shape), "positions": (grid.ys, grid.xs),
            "noise_sigma": sigma, "distinct_patch_matrices": int(K_all), "classes": [int(nD), int(nS)],
            "pool": int(pool), "log_evidence": log_evidence, "parallax_test": None if odds is None else
            {"z_critical": odds["z_critical"], "p_parallax_mean": float(odds["p_parallax"].mean())},
            "p_parallax": None if odds is None else odds["p_parallax"].reshape(grid.shape), "prior": {"rho": float(rho), "learned_disparity_prior": prior.log_prior is not None,
                      "source": prior.meta.get("source", "training"), "adapted": float(adapt)},
            "time_evidence_s": t1 - t0, "time_total_s": time.perf_counter() - t0}
    return rec, info
