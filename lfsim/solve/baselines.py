"""What a reconstruction must beat, and the step that holds any reconstruction to the data.

The *no-angle baseline* is the conventional photo a coded camera still contains: the mask's
projection ``P_s(x) = sum_j phi_sj(x)`` (the weights of sensor pixel ``x`` in shot ``s``,
summed over the views) is divided out of the coded images and the result is copied to every
view.  It is exact for a light field without parallax (``l_j = m`` for all views ``j``, so
``i_s = P_s m``), and with several shots it is the least-squares view mean
``m = sum_s P_s i_s / sum_s P_s^2``.  Pixels whose projection falls below ``rel_floor`` times
the mean carry almost no light; they are filled from their valid neighbours (normalised
Gaussian interpolation) rather than divided.

:func:`hold_view_mean` corrects any estimate ``l`` so that it explains the data exactly in
the view-mean direction: ``l + B (i - Phi l)``, ``B r = (sum_s P_s r_s / sum_s P_s^2)`` copied
to every view.  Because ``Phi (B r) = r`` wherever the projection is valid, the result
reproduces the coded images, and it equals ``n + N l`` with ``n`` the no-angle baseline and
``N = I - B Phi`` the projector onto the part of the light field the camera does not see
directly: the estimate's view mean comes from the data, only its parallax from the prior.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

from ..errors import LfsimError, check_array

#: projections below this fraction of the mean projection are treated as blocked
REL_FLOOR = 0.1


def mask_projection(op) -> np.ndarray:
    """``P_s(x) = sum_j phi_sj(x)`` of a pixelwise operator: (S, H, W)."""
    w = getattr(op, "weights", None)
    if w is None:
        raise LfsimError(f"operator {getattr(op, 'name', op)!r} has no per-pixel weights")
    return np.asarray(w, np.float64).sum(axis=(1, 2)).astype(np.float32)


def _images(op, images) -> np.ndarray:
    im = np.asarray(images, np.float32)
    if im.ndim == 3:
        im = im[..., None]
    if im.ndim != 4 or im.shape[:3] != tuple(op.oshape):
        raise LfsimError(f"sensor images have shape {im.shape}, the operator {op.name!r} makes {op.oshape} (+ C)")
    return check_array(im, "sensor images")


def view_mean_weights(op, rel_floor: float = REL_FLOOR) -> tuple[np.ndarray, np.ndarray]:
    """``(P_s / sum_s P_s^2, valid)``: (S, H, W) weights of the least-squares view mean and the
    (H, W) mask of pixels whose projection is at least ``rel_floor`` of the mean."""
    if not 0 <= rel_floor < 1:
        raise LfsimError(f"rel_floor must lie in [0, 1), got {rel_floor}")
    P = mask_projection(op).astype(np.float64)
    mean = float(P.mean()) if P.size else 0.0
    if not mean > 0:
        raise LfsimError(f"operator {op.name!r} blocks every pixel (its projection is zero everywhere)")
    q = (P * P).sum(axis=0)
    floor = max(rel_floor * mean, 1e-12 * mean)
    valid = np.sqrt(q / P.shape[0]) >= floor
    w = np.where(valid[None], P / np.where(q > 0, q, 1.0)[None], 0.0)
    return w.astype(np.float32), valid


def _fill(img: np.ndarray, valid: np.ndarray, sigma: float = 1.5) -> np.ndarray:
    """Invalid pixels of (H, W, C) ``img`` from a normalised Gaussian average of valid ones."""
    if valid.all():
        return img
    out = img.copy()
    m = valid.astype(np.float64)
    for s in (sigma, 4 * sigma, 16 * sigma):
        den = gaussian_filter(m, s)
        ok = (den > 1e-6) & ~valid
        for c in range(img.shape[-1]):
            num = gaussian_filter(img[..., c].astype(np.float64) * m, s)
            out[..., c] = np.where(ok, num / np.maximum(den, 1e-12), out[..., c])
        if (ok | valid).all():
            break
        valid = valid | ok
        m = valid.astype(np.float64)
    return out


def view_mean(op, images, rel_floor: float = REL_FLOOR) -> np.ndarray:
    """The least-squares view mean (H, W, C) of the coded ``images`` (S, H, W[, C])."""
    im = _images(op, images)
    w, valid = view_mean_weights(op, rel_floor)
    m = np.einsum("shw,shwc->hwc", w, im).astype(np.float32)
    return _fill(m, valid)


def no_angle(op, images, rel_floor: float = REL_FLOOR) -> np.ndarray:
    """The no-angle baseline (V, U, H, W, C): :func:`view_mean` copied to every view."""
    V, U = op.ishape[:2]
    m = view_mean(op, images, rel_floor)
    return np.broadcast_to(m, (V, U) + m.shape).astype(np.float32)  # a copy: writable even for one view


def hold_view_mean(op, images, lf, rel_floor: float = REL_FLOOR, strength: float = 1.0) -> np.ndarray:
    """``lf + strength * B (i - Phi lf)`` (see the module docstring): the estimate's view mean
    taken from the data.  ``strength = 1`` reproduces the coded images exactly on valid pixels."""
    im = _images(op, images)
    x = np.asarray(lf, np.float32)
    if x.ndim == 4:
        x = x[..., None]
    r = im - op.forward(x)
    w, valid = view_mean_weights(op, rel_floor)
    corr = np.einsum("shw,shwc->hwc", w, r) * valid[..., None]
    return (x + float(strength) * corr[None, None]).astype(np.float32)
