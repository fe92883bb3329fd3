"""A disparity-aware patch prior: the sheared Gaussian scale mixture (SGSM).

Inside a ``p x p`` window a light field is modelled as Lambertian with one disparity
``delta`` (pixels per view step), plus a small view-dependent residual::

    l_j(x) = mu + f_j(x),     f ~ N(0, s^2 (Sigma_delta + rho I)),
    Sigma_delta[(x, j), (y, k)] = R(x - y + delta (r_j - r_k)),

with ``r_j = (v - (V-1)/2, u - (U-1)/2)`` the view offset from the centre (``lightfield.centre_views``), ``R`` the normalised, stationary
autocovariance of the centre view's texture (local mean removed), ``s^2`` the window's
contrast (a scale mixture over a log grid), ``rho`` the relative non-Lambertian residual and
``mu`` the window mean (flat prior).  A class is one ``(delta, s^2)`` pair; the disparity
classes carry a prior ``p(delta)`` learned from training light fields (or uniform).

This is a Gaussian-mixture / piecewise-linear estimator in the sense of Yu, Sapiro and
Mallat (2012), with the mixture components indexed by depth: each component is the
covariance of a fronto-parallel texture sheared by one disparity.  The texture statistics
``R`` are scale-free to estimate -- they can come from the coded capture's own no-angle
image -- so the prior travels across pixel scales better than learned 4D atoms.

The reconstruction that uses it is :func:`lfsim.solve.sheared.reconstruct_sheared`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import as_strided
from scipy.ndimage import uniform_filter
from scipy.ndimage import shift as nd_shift

from ..errors import LfsimError, check_array
from ..lightfield import centre_views


def default_disparities(max_disparity: float = 3.0, step: float = 0.25, fine: float = 0.125,
                        fine_range: float = 1.0) -> np.ndarray:
    """Disparity classes (px per view step): ``step`` apart up to ``+-max_disparity``,
    ``fine`` apart within ``+-fine_range``."""
    a = np.arange(-max_disparity, max_disparity + 1e-9, step)
    b = np.arange(-fine_range, fine_range + 1e-9, fine)
    return np.unique(np.round(np.concatenate([a, b]), 6))


class NoTexture(LfsimError):
    """An image without texture above its noise floor: there are no texture statistics to
    estimate (and nothing for a texture prior to add to the image)."""


#: what a prior's contrast scales are relative to (recorded in its header)
SCALE_UNIT = "no-angle image power"
#: the units a prior's contrast scales may be in: relative to the capture's no-angle image power
#: (what lfsim learn writes), or absolute (an earlier lfsim's; the reconstruction refuses them,
#: asking for the prior to be learned again)
SCALE_UNITS = {SCALE_UNIT: "relative to the capture's no-angle image power, as lfsim learn writes",
               "absolute": "an earlier lfsim's absolute scales, which need the prior learned again"}


def default_scales(count: int = 21) -> np.ndarray:
    """Contrast variances ``s^2`` from 1e-5 to 1 times the no-angle image's power (mean
    square): a window's texture variance cannot exceed the image's power, and five decades
    below it reach the flattest textured window above a sensor's noise.  Four per decade: with
    three, the parallax found moved by 0.2 dB (HCI at 128 px) as the grid shifted by a tenth
    of a decade; with four and six it stays within 0.04 dB."""
    return np.geomspace(1e-5, 1.0, int(count))


#: the most negative eigenvalue (relative to ``R[L, L] = 1``) rounding may leave in a window's covariance
PSD_TOL = 1e-6


def window_min_eigenvalue(R: np.ndarray, patch: int) -> tuple[float, int]:
    """Smallest eigenvalue of the (w w) x (w w) covariance ``C[(y, x), (y', x')] = R[y - y', x - x']``
    of a ``w x w`` window of one view (``w = min(patch, L + 1)``), and ``w``.

    A true autocovariance gives a positive semi-definite matrix for every window whose lags it
    covers (every finite section of a positive-definite sequence is one).  A non-negative
    Fourier transform of the (2L+1)^2 lag window is *not* the test: the estimates of
    :func:`autocovariance` are exact autocovariances truncated to ``|lag| <= L``, and the
    truncation alone leaves negative lobes of 5-25 % of the peak in that transform (which is
    why :func:`_spectrum` clips it)."""
    L = (R.shape[0] - 1) // 2
    w = int(min(patch, L + 1))
    i = np.arange(w)
    dy = i[:, None, None, None] - i[None, None, :, None]
    dx = i[None, :, None, None] - i[None, None, None, :]
    C = R[L + dy, L + dx].reshape(w * w, w * w)
    return float(np.linalg.eigvalsh(0.5 * (C + C.T))[0]), w


@dataclass
class ShearedPrior:
    """Statistics of the sheared Gaussian scale mixture (see the module docstring).

    Attributes
    ----------
    R : ndarray of shape (2L+1, 2L+1)
        Normalised centre-view autocovariance (``R[L, L] = 1``), lags ``-L..L``.
    patch : int
    disparities : ndarray
        Disparity classes, pixels per view step.
    scales : ndarray
        Contrast variances ``s^2`` (uniform prior in log), relative to the power (mean square)
        of the capture's no-angle image (:data:`SCALE_UNIT`), so the model is the same for a
        capture in normalised radiance and one in raw counts.
    rho : float
        Per-ray non-Lambertian residual variance relative to ``s^2``.
    log_prior : ndarray or None
        Log prior over the disparity classes (None: uniform).
    meta : dict
        Provenance (training light fields, their scales and disparity range).
    """

    R: np.ndarray
    patch: int
    disparities: np.ndarray
    scales: np.ndarray
    rho: float
    log_prior: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.R = check_array(np.asarray(self.R, np.float64), "sheared prior R", 2)
        if self.R.shape[0] != self.R.shape[1] or self.R.shape[0] % 2 == 0:
            raise LfsimError(f"sheared prior: R must be square with odd side, got {self.R.shape}")
        L = (self.R.shape[0] - 1) // 2
        if not (abs(self.R[L, L] - 1.0) < 1e-6 and np.abs(self.R).max() <= 1.0 + 1e-6):
            raise LfsimError(f"sheared prior: R is not a normalised autocovariance (R at lag 0 is {self.R[L, L]:.6g}, "
                             f"must be 1, and |R| at most 1; max |R| {np.abs(self.R).max():.6g})")
        self.disparities = check_array(np.asarray(self.disparities, np.float64).ravel(), "sheared prior disparities")
        self.scales = check_array(np.asarray(self.scales, np.float64).ravel(), "sheared prior scales", nonneg=True)
        if self.disparities.size < 1 or self.scales.size < 1 or not (self.scales > 0).all():
            raise LfsimError("sheared prior: needs at least one disparity and positive scales")
        if self.scales.max() > MAX_CONTRAST_SCALE or self.scales.min() < 1.0 / MAX_CONTRAST_SCALE:
            raise LfsimError(f"sheared prior: contrast scales must lie in [{1 / MAX_CONTRAST_SCALE:g}, {MAX_CONTRAST_SCALE:g}] of the "
                             f"no-angle image's power, got {self.scales.min():.3g} to {self.scales.max():.3g}")
        if int(self.patch) != self.patch or self.patch < 2:
            raise LfsimError(f"sheared prior: patch must be an integer >= 2, got {self.patch}")
        self.patch = int(self.patch)
        lam, w = window_min_eigenvalue(self.R, self.patch)
        if lam < -PSD_TOL:
            raise LfsimError(f"sheared prior: R is not an autocovariance (not positive semi-definite: the covariance "
                             f"of a {w}x{w} window built from it has eigenvalue {lam:.4g} < 0)")
        if not (np.isfinite(self.rho) and self.rho >= 0):
            raise LfsimError(f"sheared prior: rho must be finite and >= 0, got {self.rho}")
        u = (self.meta or {}).get("scale_unit", SCALE_UNIT)  # a prior made in Python states none: the current unit
        if not isinstance(u, str) or u not in SCALE_UNITS:
            known = "; ".join(f"{k!r} ({v})" for k, v in SCALE_UNITS.items())
            raise LfsimError(f"sheared prior: its scale_unit is {str(u)[:60]!r}, not one lfsim knows: {known}")
        hp = self.meta.get("highpass")
        if hp is not None and not _valid_highpass(hp):
            raise LfsimError(f"sheared prior: highpass must be a width in pixels in (0, {MAX_HIGHPASS:g}] or inf "
                             f"(only the global mean removed), got {hp!r}")
        if self.log_prior is not None:
            lp = np.asarray(self.log_prior, np.float64).ravel()
            if lp.shape != self.disparities.shape:
                raise LfsimError(f"sheared prior: log_prior has shape {lp.shape}, expected {self.disparities.shape}")
            if np.isnan(lp).any():
                raise LfsimError(f"sheared prior: log_prior contains {int(np.isnan(lp).sum())} NaN value(s)")
            if not np.isfinite(lp).all():
                raise LfsimError("sheared prior: log_prior must be finite (a disparity ruled out entirely is "
                                 "a very negative number, not -inf)")
            self.log_prior = lp

    @property
    def lag(self) -> int:
        return (self.R.shape[0] - 1) // 2

    def replace(self, **kw) -> "ShearedPrior":
        return dataclasses.replace(self, **kw)

    def to_arrays(self, prefix: str = "sheared_") -> dict:
        """Arrays for a dictionary file (``rho``, ``patch`` and ``meta`` go in its header)."""
        out = {prefix + "R": self.R, prefix + "disparities": self.disparities, prefix + "scales": self.scales}
        if self.log_prior is not None:
            out[prefix + "log_prior"] = self.log_prior
        return out

    def header(self) -> dict:
        return {"patch": self.patch, "rho": float(self.rho), **self.meta}

    @classmethod
    def from_arrays(cls, z, header: dict, prefix: str = "sheared_") -> "ShearedPrior":
        if not isinstance(header, dict):
            raise LfsimError(f"sheared prior: its header is a JSON {type(header).__name__}, not an object")
        missing = [prefix + k for k in ("R", "disparities", "scales") if prefix + k not in z]
        if missing or "rho" not in header:
            raise LfsimError(f"sheared prior: missing {', '.join(missing + ([] if 'rho' in header else ['rho']))}")
        lp = z[prefix + "log_prior"] if prefix + "log_prior" in z else None
        meta = {k: v for k, v in header.items() if k not in ("patch", "rho")}
        meta.setdefault("scale_unit", "absolute")  # a file written before the scales were relative
        patch = header.get("patch")  # the constructor refuses 5.5 and < 2; int() here would truncate
        if isinstance(patch, bool) or not isinstance(patch, (int, float)):
            raise LfsimError(f"sheared prior: the header's patch must be an integer >= 2, got {patch!r}")
        return cls(z[prefix + "R"], patch, z[prefix + "disparities"], z[prefix + "scales"],
                   float(header["rho"]), lp, meta)


#: the widest range of contrast scales (relative to the no-angle image's power) a prior may hold
MAX_CONTRAST_SCALE = 1e12
#: the widest local-mean removal (px) a texture statistic takes; wider is the same as ``inf``
#: for any image lfsim reads, and its square would overflow
MAX_HIGHPASS = 1e6


def _valid_highpass(hp) -> bool:
    return (not isinstance(hp, bool) and isinstance(hp, (int, float, np.integer, np.floating))
            and hp > 0 and (hp <= MAX_HIGHPASS or hp == np.inf))


def autocovariance(img: np.ndarray, lag: int, highpass: float, noise_var: float = 0.0) -> np.ndarray:
    """Normalised autocovariance (2 lag + 1, 2 lag + 1) of a 2D image's texture, positive
    semi-definite by construction.

    The estimate is the inverse Fourier transform of a spectrum that is non-negative at every
    frequency: the Hann-tapered periodogram of the mean-removed image, zero-padded so that all
    lags ``-(N-1) .. N-1`` are linear (no periodic wrap), minus the white floor of the image's
    own noise (``noise_var``, per-pixel variance; what remains is clipped at zero, which keeps
    it a power spectrum), times ``|1 - G_hp|^2``, the removal of the local mean by a Gaussian of
    sigma ``highpass`` (the window mean has its own flat prior).  No sample autocovariance is
    truncated or clipped on the way, so no spurious fine-scale power appears: that power would
    be expected at full strength by the disparity-0 class and not by a sheared one, and would
    bias the evidence away from the focal plane.

    Parameters
    ----------
    img : ndarray of shape (H, W)
    lag : int
        Lags ``-lag .. lag`` are returned (``lag <= min(H, W) - 1``).
    highpass : float
        Sigma (px) of the local-mean removal; ``inf`` keeps only the global mean removed.
    noise_var : float
        Variance of white noise in ``img`` (subtracted from the periodogram).
    """
    x = np.asarray(img, np.float64)
    if x.ndim != 2:
        raise LfsimError(f"autocovariance: expected a 2D image, got shape {x.shape}")
    H, W = x.shape
    if not 0 <= lag <= min(H, W) - 1:
        raise LfsimError(f"autocovariance: lag {lag} needs an image of at least {lag + 1} px, got {W}x{H}")
    if not (_valid_highpass(highpass) and np.isfinite(noise_var) and noise_var >= 0):
        raise LfsimError(f"autocovariance: highpass must lie in (0, {MAX_HIGHPASS:g}] or be inf, and noise_var "
                         f"be finite and >= 0; got {highpass}, {noise_var}")
    taper = np.outer(np.hanning(H + 2)[1:-1], np.hanning(W + 2)[1:-1])
    x = (x - (taper * x).sum() / taper.sum()) * taper
    Ny, Nx = 2 * H - 1, 2 * W - 1
    P = np.abs(np.fft.rfft2(x, s=(Ny, Nx))) ** 2 / (taper ** 2).sum()
    P = np.maximum(P - float(noise_var), 0.0)
    ky = 2 * np.pi * np.fft.fftfreq(Ny)[:, None]
    kx = 2 * np.pi * np.fft.rfftfreq(Nx)[None, :]
    if np.isfinite(highpass):
        P *= (1.0 - np.exp(-0.5 * (ky ** 2 + kx ** 2) * float(highpass) ** 2)) ** 2
    ac = np.fft.fftshift(np.fft.irfft2(P, s=(Ny, Nx)))
    R = ac[H - 1 - lag:H + lag, W - 1 - lag:W + lag]
    R = 0.5 * (R + R[::-1, ::-1])
    if not R[lag, lag] > 1e-30 * max(float(np.abs(x).max()) ** 2, 1e-300):
        raise NoTexture("autocovariance: the image has no texture (zero variance after the local mean"
                         + (" and the noise floor)" if noise_var > 0 else ")"))
    return R / R[lag, lag]


#: the widest lag a texture autocovariance keeps (beyond it the high-passed texture has decayed)
MAX_LAG = 48


def prior_lag(patch: int, views: int, disparities) -> int:
    """Lags the autocovariance must cover for ``patch``, ``views`` and the disparity classes."""
    return int(patch - 1 + int(np.ceil((views - 1) * np.abs(np.asarray(disparities)).max())) + 2)


def fit_disparities(disparities, patch: int, views: int, side: int) -> np.ndarray:
    """The classes of ``disparities`` whose autocovariance lags fit an image of ``side`` px
    (``lag <= side - 1``); raises when not even disparity 0 fits."""
    d = np.asarray(disparities, np.float64)
    room = (side - 1) - (patch - 1) - 2
    if room < 0:
        raise LfsimError(f"sheared prior: a {side} px image is too small for {patch} px windows "
                         f"(needs at least {patch + 2} px)")
    return d[np.ceil((views - 1) * np.abs(d)) <= room]


def texture_lag(patch: int, views: int, disparities, side: int) -> int:
    """The lags a texture autocovariance keeps: what the classes need (:func:`prior_lag`), and at
    least :data:`MAX_LAG` where the image allows, so that its Fourier series (:func:`_spectrum`)
    neither truncates nor wraps a texture that has not decayed."""
    return int(min(side - 1, max(prior_lag(patch, views, disparities), MAX_LAG)))


#: regulariser of the view-average deblurring of a capture's texture spectrum
DEBLUR_EPS = 0.01


def view_blur(k: np.ndarray, delta: float, views: int) -> np.ndarray:
    """``B_delta(k) = mean_v exp(i k delta r_v)`` (real: the offsets are symmetric), the blur that
    averaging ``views`` views of a plane at disparity ``delta`` applies along one axis."""
    r = np.arange(views) - (views - 1) / 2
    return np.cos(np.outer(k, delta * r)).mean(axis=1)


def _spectrum(R: np.ndarray, delta: float | None = None, views: tuple[int, int] | None = None):
    """Non-negative Fourier weights of ``R`` on its (2L+1)^2 grid and their frequencies.

    With ``delta`` and ``views`` the weights are those of the *sharp* texture under the
    hypothesis that ``R`` was measured on the view average of a plane at disparity ``delta``
    (the no-angle image): ``S (|B|^2 + eps) / (|B|^4 + eps)`` with ``B`` the view-average blur
    (:func:`view_blur`, :data:`DEBLUR_EPS`), a regularised inverse of ``S |B|^2``."""
    N = R.shape[0]
    L = (N - 1) // 2
    S = np.real(np.fft.fft2(np.fft.ifftshift(R)))  # R is symmetric: a real spectrum
    S = np.maximum(S, 0.0)
    S = S / max(S.sum(), 1e-300) * R[L, L]  # the clipped series keeps R's value at lag 0
    k = 2 * np.pi * np.fft.fftfreq(N)
    if delta is not None and views is not None and delta != 0:
        B2 = np.outer(view_blur(k, delta, views[0]) ** 2, view_blur(k, delta, views[1]) ** 2)
        S = S * (B2 + DEBLUR_EPS) / (B2 * B2 + DEBLUR_EPS)
    return S, k, L


def sheared_covariance(R: np.ndarray, p: int, V: int, U: int, delta: float, deblur: bool = False) -> np.ndarray:
    """``Sigma_delta`` (n, n), ``n = p p V U``, rows ordered (py, px, v, u): the covariance of a
    texture with autocovariance ``R`` seen through ``V x U`` views at disparity ``delta``.

    The lag between samples ``(y, j)`` and ``(x, k)`` is ``y - x + delta (r_j - r_k)``: only
    ``(2V-1)(2U-1)`` view differences and ``(2p-1)^2`` pixel differences occur.  ``R`` is
    evaluated at those (fractional) lags by its Fourier series (non-negative weights, so every
    ``Sigma_delta`` is positive semi-definite by Bochner's theorem; plain spline interpolation
    is not, and a non-PSD covariance makes spurious near-zero-variance directions that the
    evidence then rewards).  ``deblur``: ``R`` was measured on the view average (a capture's
    no-angle image), so under disparity ``delta`` the texture is the sharper one of
    :func:`_spectrum`."""
    S, k, L = _spectrum(np.asarray(R, np.float64), delta if deblur else None, (V, U))
    dv = np.arange(-(V - 1), V, dtype=np.float64)
    du = np.arange(-(U - 1), U, dtype=np.float64)
    lag = np.arange(-(p - 1), p, dtype=np.float64)
    ly = (lag[None, :] + delta * dv[:, None]).ravel()  # (2V-1)(2p-1) vertical lags
    lx = (lag[None, :] + delta * du[:, None]).ravel()
    ay, ax = np.outer(ly, k), np.outer(lx, k)  # Re(e^{i ay} S e^{i ax}^T), in real products
    G = (np.cos(ay) @ S @ np.cos(ax).T - np.sin(ay) @ S @ np.sin(ax).T)
    G = G.reshape(2 * V - 1, 2 * p - 1, 2 * U - 1, 2 * p - 1).transpose(0, 2, 1, 3)
    # Sig[(py, px, v, u), (py', px', v', u')] = G[v - v', u - u', py - py', px - px'] (offset to
    # the table's centre): one strided view of the lag table, copied once
    G = 0.5 * (G + G[::-1, ::-1, ::-1, ::-1])  # even in the lag, to rounding: Sig is exactly symmetric
    s0, s1, s2, s3 = G.strides
    n = p * p * V * U
    Sig = as_strided(G[V - 1:, U - 1:, p - 1:, p - 1:], shape=(p, p, V, U, p, p, V, U),
                     strides=(s2, s3, s0, s1, -s2, -s3, -s0, -s1), writeable=False).reshape(n, n)
    return Sig


def lambertian_fit(lf, disparities, patch: int = 7) -> dict:
    """Fit ``l_j(x) = c(x + delta r_j)`` per ``patch x patch`` window to a known light field.

    Returns ``disparity`` (H, W), the best class per window centre; ``residual`` (H, W),
    the mean per-ray squared residual of that fit; ``local_var`` (H, W), the centre view's
    local variance; ``lf`` (V, U, H, W), the best one-depth re-projection per pixel (what a
    one-depth-per-window model can express at best).  Training statistics and oracle bounds
    only: it needs the ground truth.
    """
    a = np.asarray(lf, np.float64)
    if a.ndim == 5:
        a = a[..., 0]
    if a.ndim != 4:
        raise LfsimError(f"lambertian fit: expected a (V, U, H, W[, C]) light field, got shape {a.shape}")
    V, U, H, W = a.shape
    rv = np.arange(V) - (V - 1) / 2  # view offsets from the centre view of lightfield.py (half-integer for even grids)
    ru = np.arange(U) - (U - 1) / 2
    best = np.full((H, W), np.inf)
    bd = np.zeros((H, W))
    blf = a.copy()
    for dl in disparities:
        al = np.stack([[nd_shift(a[v, u], (dl * rv[v], dl * ru[u]), order=3, mode="nearest") for u in range(U)]
                       for v in range(V)])
        c = al.mean(axis=(0, 1))
        rec = np.stack([[nd_shift(c, (-dl * rv[v], -dl * ru[u]), order=3, mode="nearest") for u in range(U)]
                        for v in range(V)])
        res = uniform_filter(((a - rec) ** 2).mean(axis=(0, 1)), patch, mode="nearest")
        upd = res < best
        best[upd] = res[upd]
        bd[upd] = dl
        blf[:, :, upd] = rec[:, :, upd]
    cvs, cus = centre_views(V, U)
    cv = a[cvs][:, cus].mean(axis=(0, 1))  # the centre view (four for even grids)
    m = uniform_filter(cv, patch, mode="nearest")
    lv = np.maximum(uniform_filter(cv * cv, patch, mode="nearest") - m * m, 0)
    return {"disparity": bd, "residual": best, "local_var": lv, "lf": blf}


def train_sheared_prior(lightfields, patch: int = 7, disparities=None, scales=None, highpass: float | None = None,
                        rho: float | None = None, rho_sample: int = 4000, seed: int = 0,
                        learn_disparity_prior: bool = True, uniform_mix: float = 0.1,
                        sources: list | None = None, fit_size: int = 192) -> ShearedPrior:
    """Learn ``R``, ``rho`` and ``p(delta)`` from training light fields.

    Parameters
    ----------
    lightfields : sequence of LightField or ndarray (V, U, H, W[, C])
        Training light fields (luma or the first channel is used), ideally at the pixel
        scale(s) of the captures to be reconstructed.
    patch : int
    disparities : array-like, optional
        Disparity classes (default :func:`default_disparities`).
    scales : array-like, optional
        ``s^2`` grid relative to the capture's power (default :func:`default_scales`).
    highpass : float, optional
        Sigma of the local-mean removal before the autocovariance (default ``patch``).
    rho : float, optional
        Fix the non-Lambertian residual instead of learning it (median over windows of the
        one-depth fit's residual relative to the local variance).
    learn_disparity_prior : bool
        ``p(delta)`` from the per-window Lambertian fits (each light field weighted
        equally), mixed with a uniform prior of weight ``uniform_mix``; else uniform.
    seed : int
    fit_size : int
        ``rho`` and ``p(delta)`` come from one-depth fits on a random crop of at most this
        many pixels on a side per light field (the fits are the slow part).
    sources : list, optional
        Names recorded in the prior's provenance.
    """
    lfs = [np.asarray(getattr(lf, "data", lf), np.float32) for lf in lightfields]
    if not lfs:
        raise LfsimError("sheared prior: no training light fields")
    disp = default_disparities() if disparities is None else np.asarray(disparities, np.float64)
    sc = default_scales() if scales is None else np.asarray(scales, np.float64)
    V = lfs[0].shape[0]
    side = min(min(a.shape[2:4]) for a in lfs)
    disp = fit_disparities(disp, patch, V, side)
    L = texture_lag(patch, V, disp, side)
    hp = float(patch if highpass is None else highpass)
    Rs, rhos = [], []
    hist = np.zeros(len(disp))
    dmin, dmax = [], []
    rng = np.random.default_rng(seed)
    for a in lfs:
        if a.ndim == 5:
            a = a[..., 0]
        if a.ndim != 4:
            raise LfsimError(f"sheared prior: training light field has shape {a.shape}, expected (V, U, H, W[, C])")
        cvs, cus = centre_views(*a.shape[:2])
        # the centre view's texture (an even grid's four central views each: averaging the views
        # first would blur the texture)
        Rs.append(np.mean([autocovariance(a[v, u], L, hp) for v in cvs for u in cus], axis=0))
        if rho is None or learn_disparity_prior:
            H, W = a.shape[2:4]  # the per-window fits on a random crop of at most fit_size^2 px
            h, w = min(H, fit_size), min(W, fit_size)
            y0, x0 = int(rng.integers(0, H - h + 1)), int(rng.integers(0, W - w + 1))
            fit = lambertian_fit(a[:, :, y0:y0 + h, x0:x0 + w], disp, patch)
            ok = fit["local_var"] > 1e-5
            r = fit["residual"] / np.maximum(fit["local_var"], 1e-8)
            if ok.any():
                dmin.append(float(np.percentile(fit["disparity"][ok], 2)))
                dmax.append(float(np.percentile(fit["disparity"][ok], 98)))
            if learn_disparity_prior:
                idx = np.abs(disp[None, :] - fit["disparity"][ok][:, None]).argmin(1)
                hist += np.bincount(idx, minlength=len(disp)) / max(idx.size, 1)
            vals = r[ok]
            if vals.size:
                rhos.append(float(np.median(rng.choice(vals, min(rho_sample, vals.size), replace=False))))
    R = np.mean(Rs, axis=0)
    rho_v = float(rho if rho is not None else (np.median(rhos) if rhos else 0.01))
    logp = None
    if learn_disparity_prior and hist.sum() > 0:
        pr = hist / hist.sum()
        pr = (1 - uniform_mix) * pr + uniform_mix / len(disp)
        logp = np.log(pr)
    meta = {"scale_unit": SCALE_UNIT, "training_lightfields": len(lfs), "sources": list(sources or []), "highpass": hp,
            "disparity_range": [min(dmin), max(dmax)] if dmin else None,
            "learned_disparity_prior": bool(logp is not None)}
    return ShearedPrior(R, int(patch), disp, sc, rho_v, logp, meta)


def capture_prior(image: np.ndarray, patch: int = 7, views: int = 5, disparities=None, scales=None,
                  rho: float = 0.06, highpass: float | None = None, noise_var: float = 0.0) -> ShearedPrior:
    """A prior from one 2D image alone (the no-angle image of a capture): its own texture
    statistics (its noise floor ``noise_var`` removed; marked ``blurred``: the no-angle image
    is a view average, so each disparity class deblurs them, :func:`sheared_covariance`),
    uniform ``p(delta)`` and a stated ``rho``.  No training data; the pixel scale is the
    capture's own."""
    disp = default_disparities() if disparities is None else np.asarray(disparities, np.float64)
    side = min(np.shape(image))
    disp = fit_disparities(disp, patch, views, side)
    sc = default_scales() if scales is None else np.asarray(scales, np.float64)
    hp = float(patch if highpass is None else highpass)
    R = autocovariance(image, texture_lag(patch, views, disp, side), hp, noise_var)
    return ShearedPrior(R, int(patch), disp, sc, float(rho), None,
                        {"source": "capture", "highpass": hp, "blurred": True, "scale_unit": SCALE_UNIT})
