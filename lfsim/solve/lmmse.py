"""Linear MMSE (ridge / Wiener) reconstruction of a light field, patch by patch.

Each sensor patch ``y = A x + e`` (all shots) is mapped by ``x_hat = Sigma A^T (A Sigma A^T +
sigma^2 I)^-1 y``, the estimator that minimises the mean squared error over patches with
second moments ``Sigma`` (here: of training patches) and white noise of standard deviation
``sigma``: :func:`lfsim.optics.wiener.ridge_gain`, the estimator the task-driven mask
objective scores (:mod:`lfsim.design.task`).  One estimator per distinct patch matrix (a tiled
mask has few).
"""

from __future__ import annotations

import numpy as np

from ..atoms.patches import PatchGrid, SensorPatches, merge_mean
from ..errors import LfsimError, check_cost
from ..progress import progress_bar
from ..optics.wiener import ridge_gain
from ..sensor import MAX_EXPOSURE, MAX_READ_NOISE, MIN_EXPOSURE
from .baselines import view_mean


def ridge_reconstruct_lightfield(op, images: np.ndarray, X_train: np.ndarray | None, p: int, sigma: float = 0.01,
                                 stride: int = 1, moments: np.ndarray | None = None, progress: bool = False) -> np.ndarray:
    """Patchwise linear MMSE reconstruction of a light field from sensor images.

    Each sensor patch (all shots) is mapped by the estimator ``Sigma A_k^T K_k^-1`` of its
    patch matrix (one per distinct patch key, :meth:`PixelwiseOperator.patch_key`) and the
    overlapping 4D estimates are averaged (:func:`lfsim.atoms.patches.merge_mean`).

    Parameters
    ----------
    op : PixelwiseOperator
    images : ndarray of shape (S, H, W) or (S, H, W, C)
    X_train : ndarray of shape (N, p*p*V*U), or None with ``moments``
        Training patches (their second moments are the prior).
    moments : ndarray of shape (p*p*V*U, p*p*V*U), optional
        The second moments themselves (instead of ``X_train``).
    p, sigma, stride : patch size, noise standard deviation, patch stride
    progress : bool
        Say the size of a long job (over 100 GFLOP) before it starts; a job over
        :data:`lfsim.errors.MAX_GFLOP` is refused whatever this says.

    Returns
    -------
    ndarray of shape (V, U, H, W, C)
    """
    im = np.asarray(images, np.float32)
    if im.ndim == 3:
        im = im[..., None]
    S, H, W, C = im.shape
    if (S, H, W) != tuple(op.oshape):
        raise LfsimError(f"ridge reconstruction: images {im.shape[:3]} do not match the operator {op.oshape}")
    V, U = op.ishape[:2]
    n = p * p * V * U
    if moments is not None:
        Sig = np.asarray(moments, np.float64)
        if Sig.shape != (n, n):
            raise LfsimError(f"ridge reconstruction: second moments must be ({n}, {n}), got {Sig.shape}")
    else:
        X = np.asarray(X_train, np.float64)
        if X.ndim != 2 or X.shape[1] != n:
            raise LfsimError(f"ridge reconstruction: training patches must be (N, {n}), got {X.shape}")
        Sig = X.T @ X / X.shape[0]
    grid = PatchGrid(H, W, int(p), int(stride))
    sp = SensorPatches((S, H, W), p, stride)
    Y = sp.forward(im)  # (N, S*p*p, C)
    ys, xs = grid.ys, grid.xs
    ny, nx = len(ys), len(xs)
    YY, XX = np.meshgrid(ys, xs, indexing="ij")
    keys = [op.patch_key(int(y), int(x)) for y, x in zip(YY.ravel(), XX.ravel())]
    groups: dict = {}
    for i, k in enumerate(keys):
        groups.setdefault(k, []).append(i)
    m = S * p * p
    gflop = len(groups) * (2.0 * m * n * n + 4.0 * m * m * n + 2.0 * m ** 3 / 3) / 1e9 \
        + 2.0 * ny * nx * C * m * n / 1e9
    check_cost(gflop, f"linear MMSE of {S} shot(s): one {m} x {m} system for each of {len(groups)} patch matrices",
               "use fewer shots, a smaller patch or a smaller sensor, or method no-angle")
    if progress and gflop >= 100:
        print(f"  linear MMSE: {len(groups)} patch matrices of {m} x {n} ({S} shot(s)), about {gflop:.0f} GFLOP",
              flush=True)
    est = np.empty((ny * nx, n, C), np.float32)
    for k, idx in progress_bar(groups.items(), desc="linear MMSE", unit="patch matrix", leave=False,
                               disable=gflop < 100):
        i0 = idx[0]
        A = op.patch_matrix(int(YY.flat[i0]), int(XX.flat[i0]), p)
        # the noise, and the default floor relative to the signal in measurement units (so the
        # estimate does not depend on the units of the operator or of the moments)
        Hk = ridge_gain(A, Sig, sigma)  # (m, n): x_hat = Hk^T y
        idx = np.asarray(idx)
        for c in range(C):
            est[idx, :, c] = (Y[idx, :, c].astype(np.float64) @ Hk).astype(np.float32)
    out = np.empty((V, U, H, W, C), np.float32)
    for c in range(C):
        def row(i, c=c):
            return est[i * nx:(i + 1) * nx, :, c]

        out[..., c] = merge_mean(row, grid, V, U)
    return out


#: a capture's images hold their sensor's noise, so their RMS is at least about 0.7 of its
#: standard deviation (noise clipped at zero); a stated noise this many times the images' RMS
#: cannot be in them: the sensor metadata does not describe the images' units
NOISE_OVER_IMAGES = 100.0


def noise_sigma(capture, floor: float = 1e-3) -> float:
    """Standard deviation of the sensor noise in the capture's radiance units, from its
    sensor metadata (read noise, shot noise at the mean signal, quantisation), at least
    ``floor`` times the mean image (a model-error allowance).

    The stated noise is absolute (units of the white level, divided by the exposure): it
    scales with the images only when the metadata does (images ``x a`` with exposure ``/ a``
    reconstruct to ``x a``).  Images far below the noise their metadata states (more than
    :data:`NOISE_OVER_IMAGES` times their RMS: rescaled without their exposure) are refused,
    naming the read noise, rather than reconstructed to zero."""
    sens = (capture.meta or {}).get("sensor") or {}
    try:
        exp = float(sens.get("exposure") or 1.0)
        rn = float(sens.get("read_noise") or 0.0)
    except (TypeError, ValueError):
        raise LfsimError(f"capture: sensor exposure / read_noise are not numbers ({sens.get('exposure')!r}, "
                         f"{sens.get('read_noise')!r})") from None
    if not (np.isfinite(exp) and MIN_EXPOSURE <= exp <= MAX_EXPOSURE and np.isfinite(rn) and 0 <= rn <= MAX_READ_NOISE):
        raise LfsimError(f"capture: sensor exposure {exp:g} or read_noise {rn:g} out of range "
                         f"([{MIN_EXPOSURE:g}, {MAX_EXPOSURE:g}] and [0, {MAX_READ_NOISE:g}])")
    var = rn ** 2
    if sens.get("bits"):
        var += (1.0 / (2 ** int(sens["bits"]) - 1)) ** 2 / 12
    mean = float(np.mean(capture.images))
    if sens.get("photons"):
        var += mean * exp / float(sens["photons"])
    rms = float(np.sqrt(np.mean(np.square(capture.images, dtype=np.float64))))
    stated = rn / exp   # the read noise alone, in the images' units
    if rms > 0 and stated > NOISE_OVER_IMAGES * rms:
        raise LfsimError(f"capture: its sensor metadata states a read noise of {rn:g} of the white level at exposure "
                         f"{exp:g} ({stated:.3g} in the images' units), {stated / rms:.3g} times the images' RMS "
                         f"({rms:.3g}): images holding that noise cannot be so faint, so they are not in the units the "
                         f"metadata says (rescaled without their exposure?); give the sensor's exposure for these "
                         f"images (capture.json sensor.exposure), or a read noise of 0")
    return float(max(np.sqrt(var) / exp, floor * mean))


def lmmse_reconstruct(capture, prior, stride: int = 1, sigma: float | None = None, progress: bool = False) -> np.ndarray:
    """The linear-MMSE baseline of a capture: :func:`ridge_reconstruct_lightfield` with the
    second moments of ``prior`` (a :class:`~lfsim.atoms.dictionary.Dictionary`, see
    :meth:`~lfsim.atoms.dictionary.Dictionary.second_moments`) at its patch size and the
    capture's noise level (:func:`noise_sigma`).  Returns (V, U, H, W, C)."""
    S, how = prior.second_moments()
    s = noise_sigma(capture) if sigma is None else float(sigma)
    return ridge_reconstruct_lightfield(capture.operator, capture.images, None, prior.p, sigma=s, stride=stride,
                                        moments=S * capture_scale(capture, S) ** 2, progress=progress)


def capture_scale(capture, moments) -> float:
    """The capture's radiance scale relative to a prior's: RMS of its no-angle image over the
    prior's RMS ray (``sqrt(trace / n)`` of its second moments).  Moments learned on normalised
    light fields are scaled by its square, so that the estimate is scale-equivariant
    (``rec(a y) = a rec(y)`` up to the sensor's absolute noise): a rig delivering raw counts
    gets the same reconstruction, in counts, as one delivering normalised radiance."""
    m = view_mean(capture.operator, capture.images)
    level = float(np.sqrt(np.mean(np.square(m, dtype=np.float64))))
    prior_level = float(np.sqrt(np.trace(moments) / moments.shape[0]))
    if not (level > 0 and prior_level > 0 and np.isfinite(level)):
        return 1.0
    return level / prior_level
