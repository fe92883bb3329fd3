"""Image and light field quality metrics, computed the way peers report them.

All scores take linear values, clip them to [0, 1] (data range 1) and compute on those
linear values.  Luma is BT.601 ``Y = 0.299 R + 0.587 G + 0.114 B``.  SSIM uses Gaussian
weights (sigma = 1.5, truncated at 3.5 sigma), no sample-covariance correction, data range 1
(Wang et al. 2004 constants K1 = 0.01, K2 = 0.03).  A border of ``border`` pixels is
excluded from every score and reported.

Angular scores measure the parallax a reconstruction recovers.  With luma ``Y`` and the
angular detail ``d = Y - mean_views(Y)`` (what no conventional photo has),
``angular_psnr_db = 10 log10(|d|^2 / |d_rec - d|^2)`` (0 dB for any reconstruction that
copies one image to every view, > 0 dB when the parallax is partly right) and
``angular_correlation = <d_rec, d> / (|d_rec| |d|)`` (0 when ``d_rec = 0``).
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np
from scipy.ndimage import gaussian_filter

from .errors import LfsimError
from .lightfield import centre_views


def _pair(ref, test):
    a = np.asarray(ref, np.float64)
    b = np.asarray(test, np.float64)
    if a.shape != b.shape:
        raise LfsimError(f"metrics: shapes differ, reference {a.shape} vs test {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise LfsimError("metrics: NaN or Inf in the compared data")
    return np.clip(a, 0, 1), np.clip(b, 0, 1)


def psnr(ref, test, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB over all entries (after clipping to [0, 1])."""
    a, b = _pair(ref, test)
    mse = float(np.mean((a - b) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(peak ** 2 / mse)


def luma(img) -> np.ndarray:
    """BT.601 luma of (..., 3) data; (..., 1) data is returned without its channel axis."""
    x = np.asarray(img)
    if x.shape[-1] == 1:
        return x[..., 0]
    if x.shape[-1] != 3:
        raise LfsimError(f"luma: expected 1 or 3 channels, got shape {x.shape}")
    return x[..., 0] * 0.299 + x[..., 1] * 0.587 + x[..., 2] * 0.114


def ssim(a, b) -> float:
    """Mean SSIM of two 2D images (Gaussian window, sigma 1.5, data range 1)."""
    x, y = _pair(a, b)
    if x.ndim != 2:
        raise LfsimError(f"ssim: expected 2D images, got shape {x.shape}")
    C1, C2 = 0.01 ** 2, 0.03 ** 2
    f = lambda z: gaussian_filter(z, 1.5, truncate=3.5)  # noqa: E731
    mx, my = f(x), f(y)
    sxx = f(x * x) - mx * mx
    syy = f(y * y) - my * my
    sxy = f(x * y) - mx * my
    s = ((2 * mx * my + C1) * (2 * sxy + C2)) / ((mx * mx + my * my + C1) * (sxx + syy + C2))
    return float(s.mean())


def lf_scores(ref, rec, border: int = 0) -> dict:
    """Scores of a reconstructed light field (V, U, H, W, C) against the reference.

    Returns ``psnr_rgb`` (whole light field, all channels), ``psnr_y_mean_views`` (mean over
    views of per-view luma PSNR), ``psnr_worst_view``, ``psnr_centre_view`` (luma),
    ``ssim_y_mean_views``, ``angular_psnr_db``, ``angular_correlation`` (see the module
    docstring), ``border_px``, the ``scored_range`` [0, 1] (values are clipped to it), the shares
    of the reference and the reconstruction outside it and ``warnings`` (in words) when either
    share exceeds :data:`RANGE_TOLERANCE` -- a score of clipped values says nothing of what
    was clipped -- or when the reference peaks below :data:`DIM_PEAK`.
    """
    a = np.asarray(ref, np.float32)
    b = np.asarray(rec, np.float32)
    if a.shape != b.shape or a.ndim != 5:
        raise LfsimError(f"lf_scores: expected two equal (V, U, H, W, C) arrays, got {a.shape} and {b.shape}")
    V, U, H, W, _ = a.shape
    if 2 * border >= min(H, W):
        raise LfsimError(f"lf_scores: border {border} leaves nothing of a {W}x{H} view")
    sl = (slice(None), slice(None), slice(border, H - border or None), slice(border, W - border or None))
    a, b = a[sl], b[sl]
    ya, yb = luma(a), luma(b)
    per = np.array([[psnr(ya[v, u], yb[v, u]) for u in range(U)] for v in range(V)])
    ss = np.array([[ssim(ya[v, u], yb[v, u]) for u in range(U)] for v in range(V)])
    cvs, cus = centre_views(V, U)
    finite = per[np.isfinite(per)]
    out_ref, out_rec = _outside(a), _outside(b)
    warnings = []
    if out_ref > RANGE_TOLERANCE:
        warnings.append(f"{100 * out_ref:.2f} % of the reference lies outside the scored range [0, 1] (min "
                        f"{float(a.min()):.3g}, max {float(a.max()):.3g}): the scores compare clipped values")
    if out_rec > RANGE_TOLERANCE:
        warnings.append(f"{100 * out_rec:.2f} % of the reconstruction lies outside the scored range [0, 1] "
                        f"(min {float(b.min()):.3g}, max {float(b.max()):.3g}): the scores compare clipped values")
    peak = float(np.max(np.abs(a), initial=0.0)) if np.isfinite(a).all() else None
    if peak is not None and peak < DIM_PEAK:
        warnings.append(f"the reference peaks at {peak:.3g}, far below the scored range [0, 1]: PSNR is relative to "
                        f"a peak of 1, so it measures the reference's dimness, not the reconstruction (scale the "
                        f"light field to [0, 1] first)")
    return {
        "psnr_rgb": psnr(a, b),
        "psnr_y_mean_views": float(finite.mean()) if finite.size else float("inf"),
        "psnr_worst_view": float(per.min()),
        "psnr_centre_view": float(np.mean(per[cvs][:, cus])),
        "ssim_y_mean_views": float(ss.mean()),
        **angular_scores(ya, yb),
        "border_px": int(border),
        "scored_range": [0.0, 1.0],
        "reference_outside_range": out_ref,
        "reconstruction_outside_range": out_rec,
        "warnings": warnings,
    }


#: the share of values outside the scored range [0, 1] above which a score warns
RANGE_TOLERANCE = 1e-3
#: a reference peaking below this (60 dB under the scored range's peak) is too dim to be scored
#: relative to a peak of 1: the scores warn
DIM_PEAK = 1e-3


def _outside(x: np.ndarray) -> float:
    """Share of ``x`` outside [0, 1] (beyond float rounding); NaN counts as outside."""
    x = np.asarray(x)
    return float((~((x >= -1e-6) & (x <= 1 + 1e-6))).mean()) if x.size else 0.0


def angular_scores(ya, yb) -> dict:
    """``angular_psnr_db`` and ``angular_correlation`` of luma light fields (V, U, H, W)
    (values clipped to [0, 1], as for PSNR)."""
    a, b = _pair(ya, yb)
    if a.ndim != 4:
        raise LfsimError(f"angular scores: expected (V, U, H, W) luma, got shape {a.shape}")
    d = a - a.mean(axis=(0, 1))
    e = b - b.mean(axis=(0, 1))
    dd, ee = float(np.vdot(d, d)), float(np.vdot(e, e))
    err = float(np.vdot(e - d, e - d))
    if dd == 0:
        apsnr = float("inf") if err == 0 else float("-inf")
    else:
        apsnr = float("inf") if err == 0 else float(10 * np.log10(dd / err))
    corr = float(np.vdot(d, e) / np.sqrt(dd * ee)) if dd > 0 and ee > 0 else 0.0
    return {"angular_psnr_db": apsnr, "angular_correlation": corr}


@contextmanager
def timer(record: dict, key: str):
    """Store the wall time of the block in ``record[key]`` (seconds)."""
    t0 = time.perf_counter()
    try:
        yield
    finally:
        record[key] = time.perf_counter() - t0
