"""The feasible set of a code block and its exact projection: ``{0 <= f <= 1, tau <= mean(f) [<= tau_max]}``.

:func:`project_box_mean` is the exact Euclidean projection: the clipped point when it is
feasible, otherwise ``clip(f + lam, 0, 1)`` with the shift ``lam > 0`` found exactly on the
piecewise-linear, monotone ``mean(clip(f + lam))`` (sorted breakpoints), then nudged by whole
ULP steps until ``mean >= tau`` holds in floating point.  The optimiser projects every
iterate, so the constraints hold exactly after every step.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import LfsimError


def check_feasible_tau(tau: float, what: str = "tau") -> float:
    """``tau`` must lie in (0, 1]: mean(f) >= tau > 1 has no solution with f <= 1, and a
    mask with tau <= 0 may block all light (nothing is recorded)."""
    try:
        t = float(tau)
    except (TypeError, ValueError):
        raise LfsimError(f"{what} must be a number, got {tau!r}") from None
    if not math.isfinite(t):
        raise LfsimError(f"{what} must be finite, got {tau}")
    if t > 1:
        raise LfsimError(f"{what} = {t:g} is infeasible: a mask's mean transmission cannot exceed 1 "
                         "(0 <= f <= 1)")
    if t <= 0:
        raise LfsimError(f"{what} = {t:g} is infeasible as a design target: it admits the all-black mask, "
                         "which records nothing; give tau in (0, 1]")
    return t


def project_box_mean(f: np.ndarray, tau: float, tau_max: float | None = None) -> np.ndarray:
    """Exact Euclidean projection of ``f`` onto ``{0 <= x <= 1, mean(x) >= tau}`` (float64).

    With ``tau_max`` the set is ``{0 <= x <= 1, tau <= mean(x) <= tau_max}`` (``tau_max = tau``
    fixes the transmission); the upper side is the same problem for ``1 - x`` and is held
    to float rounding (1e-12), the lower side exactly.

    The set is a box cut by a half-space; its projection is ``clip(f + lam, 0, 1)`` with
    ``lam = 0`` if that is feasible, else the unique ``lam > 0`` with
    ``mean(clip(f + lam, 0, 1)) = tau`` (KKT conditions).  The mean of the clipped shift is
    piecewise linear and non-decreasing in ``lam`` with breakpoints ``-f_i`` and ``1 - f_i``; the
    root is found on the right segment in closed form.  Afterwards ``mean >= tau`` is
    enforced in floating point by nudging ``lam`` upwards.
    """
    tau = check_feasible_tau(tau)
    x = np.asarray(f, np.float64)
    if not np.isfinite(x).all():
        raise LfsimError("projection: the code contains NaN or Inf")
    shape = x.shape
    x = x.ravel()
    if x.size == 0:
        raise LfsimError("projection: empty code")
    if tau_max is not None:
        tmax = float(tau_max)
        if not (np.isfinite(tmax) and tau <= tmax <= 1.0):
            raise LfsimError(f"projection: tau_max must lie in [tau, 1] = [{tau:g}, 1], got {tau_max}")
        if tmax < 1.0 and np.clip(x, 0.0, 1.0).mean() > tmax:
            # shift down: the lower-bound projection of the complement
            x = 1.0 - _raise_mean(1.0 - x, 1.0 - tmax)
    return _raise_mean(x, tau).reshape(shape)


def _raise_mean(x: np.ndarray, tau: float) -> np.ndarray:
    """Projection of a flat ``x`` onto ``{0 <= y <= 1, mean(y) >= tau}`` (see above)."""
    n = x.size
    y = np.clip(x, 0.0, 1.0)
    if y.mean() >= tau:
        return y
    if tau >= 1.0:
        return np.ones(n)
    target = tau * n

    def total(lam):
        return float(np.clip(x + lam, 0.0, 1.0).sum())

    # breakpoints of the piecewise-linear, non-decreasing sum(clip(x + lam)); the last one
    # (lam = 1 - min x) opens every entry, so the root lies at or before it
    bps = np.unique(np.concatenate([-x, 1.0 - x]))
    bps = bps[bps > 0]
    sums = np.clip(x[None, :] + bps[:, None], 0.0, 1.0).sum(axis=1)
    j = int(np.searchsorted(sums, target, side="left"))
    j = min(j, len(bps) - 1)
    lo = float(bps[j - 1]) if j > 0 else 0.0
    hi = float(bps[j])
    # on (lo, hi) the sum is linear with slope = number of entries strictly inside (0, 1)
    mid = 0.5 * (lo + hi)
    slope = int(np.count_nonzero((x + mid > 0.0) & (x + mid < 1.0)))
    lam = lo + (target - total(lo)) / slope if slope > 0 else hi
    lam = min(max(lam, lo), hi)
    y = np.clip(x + lam, 0.0, 1.0)
    # float rounding: nudge until the constraint holds exactly as evaluated in float64
    # (steps of at least one ulp of the values, doubling)
    step = 1e-16
    for _ in range(200):
        if y.mean() >= tau:
            break
        free = max(int(np.count_nonzero(y < 1.0)), 1)
        step = max(step * 2.0, (target - y.sum()) / free)
        lam = lam + step
        y = np.clip(x + lam, 0.0, 1.0)
    if y.mean() < tau:  # pragma: no cover - the loop above converges in a few steps
        raise LfsimError(f"projection: could not reach mean >= {tau} (got {y.mean()!r})")
    return y
