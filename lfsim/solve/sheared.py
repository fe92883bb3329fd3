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
   (depth is piecewise smooth); the estimate is the posterior mean over all classes (``mode='soft'``) or over the scales
   of the most probable disparity (``mode='map'``); each class contributes its Wiener
   estimate ``(Sigma_delta + rho I) Phi_p^T Pi U diag(s^2 / (s^2 lambda + sigma^2)) z``.
4. ``mu`` is fitted to the residual by least squares, overlapping patches are averaged, and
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
from ..atoms.sheared import ShearedPrior, autocovariance, capture_prior, sheared_covariance
from ..errors import LfsimError, available_memory
from .baselines import hold_view_mean, view_mean
from .lmmse import noise_sigma

MODES = ("soft", "map")


def adapt_prior(prior: ShearedPrior, op, images, weight: float = 1.0) -> ShearedPrior:
    """Empirical-Bayes texture statistics: blend (``weight`` in [0, 1]; 1 replaces) the trained
    autocovariance with that of the capture's own no-angle image.  Uses the measurement only."""
    if not 0 <= weight <= 1:
        raise LfsimError(f"sheared prior: adapt weight must lie in [0, 1], got {weight}")
    n = view_mean(op, images)[..., 0]
    if 2 * prior.lag + 1 > min(n.shape):  # a capture too small for the prior's lags keeps the trained R
        return prior
    Rn = autocovariance(n, prior.lag, float(prior.meta.get("highpass", prior.patch)))
    R = (1 - weight) * prior.R + weight * Rn
    return prior.replace(R=R / R[prior.lag, prior.lag], meta={**prior.meta, "adapted": float(weight)})


def reconstruct_sheared(capture, prior: ShearedPrior | None = None, stride: int = 2, mode: str = "soft",
                        adapt: float = 1.0, hold_mean: bool = True, noise: float | None = None,
                        key_chunk: int = 128, min_weight: float = 1e-4, oracle_disparity=None, clip: bool = True,
                        pool: int = 2):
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

    Returns
    -------
    lf : ndarray (V, U, H, W, C) float32
    info : dict
        ``disparity`` (grid rows, grid cols) posterior-mean disparity per patch,
        ``positions``, timings, the noise level and prior used.
    """
    t0 = time.perf_counter()
    if mode not in MODES:
        raise LfsimError(f"sheared reconstruction: mode must be one of {', '.join(MODES)}, got {mode!r}")
    op = capture.operator
    w = getattr(op, "weights", None)
    if w is None:
        raise LfsimError(f"sheared reconstruction needs a per-pixel operator; {op.name!r} has no weights")
    w = np.asarray(w, np.float32)
    im = np.asarray(capture.images, np.float32)
    S, V, U, H, W = w.shape
    C = im.shape[-1]
    if prior is None:
        prior = capture_prior(view_mean(op, im)[..., 0], views=V)
    elif adapt > 0:
        prior = adapt_prior(prior, op, im, adapt)
    p = prior.patch
    if p > min(H, W):
        raise LfsimError(f"sheared reconstruction: patch {p} larger than the {W}x{H} sensor")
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
    sigma = noise_sigma(capture) if noise is None else float(noise)
    tau = sigma ** 2 + 1e-12
    nD, nS = len(disp), len(sc)
    rho = prior.rho
    logp0 = np.zeros(nD) if prior.log_prior is None else prior.log_prior
    order = np.argsort(key_of, kind="stable")  # patches grouped by patch matrix
    bounds = np.searchsorted(key_of[order], np.arange(K_all + 1))
    groups = [order[bounds[k]:bounds[k + 1]] for k in range(K_all)]
    Wk32 = Wk.astype(np.float32)
    Wr = np.ascontiguousarray(Wk32.transpose(0, 2, 3, 1).reshape(K_all * P, J, S))  # per (key, pixel): J x S
    cache_bytes = nD * K_all * m * m * 4
    cache = cache_bytes <= 0.25 * available_memory()  # keep the eigenvectors between the passes when they fit
    PUc = np.zeros((nD, K_all, m, m), np.float32) if cache else None

    def covariance(delta):
        return sheared_covariance(prior.R, p, V, U, delta) + rho * np.eye(n)  # Sigma_delta + rho I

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

    # pass 1: the evidence of every class for every patch
    Zs = np.zeros((nD, Npt, m, C))
    lams = np.zeros((nD, K_all, m))
    logpost = np.zeros((Npt, C, nD, nS))
    with threadpool_limits(1):  # many small products: one BLAS thread each is fastest
        for di, dl in enumerate(disp):
            Sd = covariance(dl)
            for ks in chunks():
                lam, PU = key_mats(Sd, ks)
                lams[di, ks] = lam
                if cache:
                    PUc[di, ks] = PU
                for kk in range(ks.stop - ks.start):
                    pts = groups[ks.start + kk]
                    if pts.size:
                        Zs[di, pts] = np.einsum("nmc,mk->nkc", Y[pts], PU[kk])
            v = sc[None, None, :, None] * lams[di][key_of][:, None, None, :] + tau  # (N, 1, nS, m)
            logpost[:, :, di, :] = -0.5 * (np.einsum("nkc,nsk->ncs", Zs[di] ** 2, 1.0 / v[:, 0])
                                           + np.log(v[:, 0]).sum(-1)[:, None, :])
    # one disparity per window for all colour channels, and disparity is piecewise smooth: the
    # disparity evidence (scale marginalised) is summed over the channels and pooled over
    # (2 pool + 1)^2 neighbouring patches; each patch and channel keeps its own contrast posterior
    ny, nx = grid.shape
    ev = np.logaddexp.reduce(logpost, axis=3)  # (N, C, nD)
    cond = logpost - ev[..., None]  # log p(s | delta, y_i, channel)
    ev = ev.sum(axis=1, keepdims=True)
    if pool > 0:
        k = 2 * int(pool) + 1
        ev = uniform_filter(ev.reshape(ny, nx, nD), size=(k, k, 1), mode="nearest").reshape(Npt, 1, nD) * k * k
    logpost = cond + ev[..., None]
    logpost += logp0[None, None, :, None]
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
        Sd = covariance(dl)   # once per class: for the eigenvectors (when not cached) and the estimate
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
            "pool": int(pool), "prior": {"rho": float(rho), "learned_disparity_prior": prior.log_prior is not None,
                      "source": prior.meta.get("source", "training"), "adapted": float(adapt)},
            "time_evidence_s": t1 - t0, "time_total_s": time.perf_counter() - t0}
    return rec, info
