"""How measured weights are judged against nominal ones: the rule a rig calibration is accepted
by (:mod:`lfsim.rig.calibrate`), which a capture folder from a rig is held to as well
(:func:`lfsim.io.capture.check_design`): one statistic, one threshold, for every path.

Calibrated weights are the nominal (ideal) weights of what was displayed, as the real optics
make them: vignetting, blur, a misaligned or rescaled mask, the LCoS response.  They differ from
the nominal weights in scale and in detail, but follow them: they correlate with them overall and
in every view, better than with any other candidate, and pass on average at most all the light.
"""

from __future__ import annotations

import numpy as np

#: minimum correlation between a pattern's calibrated weights and its nominal weights
MATCH_MIN = 0.3

#: how much better another candidate (a pattern, a design's shot) must fit the measured weights
#: than the declared one before it is taken as what they show
BETTER_BY = 0.1

#: the largest mean transmission of a calibrated pattern: an attenuating mask passes at most all
#: the light (1), up to the white target's and the scans' uncertainty
MAX_TRANSMISSION = 1.05


def correlations(w: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The statistic a calibration is judged by: the correlation of each block of weights
    ``w`` (K, V, U, H, W) with each block of nominal weights ``nominal`` (J, V, U, H, W), over
    all rays (K, J) and per view (K, J, V, U).  Computed a view at a time in float64, so an
    operator is never copied whole."""
    w, nominal = np.asarray(w), np.asarray(nominal)
    K, V, U = w.shape[:3]
    J = nominal.shape[0]
    ma = w.reshape(K, -1).mean(axis=1, dtype=np.float64)
    mb = nominal.reshape(J, -1).mean(axis=1, dtype=np.float64)
    cov, va, vb = np.zeros((K, J)), np.zeros(K), np.zeros(J)
    per = np.zeros((K, J, V, U))
    for v in range(V):
        for u in range(U):
            a = w[:, v, u].reshape(K, -1).astype(np.float64)
            b = nominal[:, v, u].reshape(J, -1).astype(np.float64)
            n = a.shape[1]
            av, bv = a.mean(axis=1), b.mean(axis=1)
            a -= av[:, None]
            b -= bv[:, None]
            c, aa, bb = a @ b.T, (a * a).sum(axis=1), (b * b).sum(axis=1)
            den = np.sqrt(np.outer(aa, bb))
            per[:, :, v, u] = np.divide(c, den, out=np.zeros((K, J)), where=den > 0)
            # about the means over all rays: the view's own spread plus that of its mean
            cov += c + n * np.outer(av - ma, bv - mb)
            va += aa + n * (av - ma) ** 2
            vb += bb + n * (bv - mb) ** 2
    den = np.sqrt(np.outer(va, vb))
    return np.divide(cov, den, out=np.zeros((K, J)), where=den > 0), per


def matches_nominal(corr: float, per_view: np.ndarray, others: dict) -> tuple[bool, dict]:
    """The rule a calibration is accepted by: weights whose correlation with their nominal
    weights (``corr``, and ``per_view``, from :func:`correlations`) is at least
    :data:`MATCH_MIN` overall and in every view, and which no other candidate (``others``: name
    -> its overall correlation) fits by :data:`BETTER_BY` more.  Returns (accepted, the
    candidates that fit better)."""
    better = {p: c for p, c in others.items() if c > corr + BETTER_BY}
    return corr >= MATCH_MIN and float(np.min(per_view)) >= MATCH_MIN and not better, better
