"""Per-pixel weighting operators: every design whose sensor pixel sums the rays of its own
spatial position, ``i_s(y, x) = sum_{v,u} w_s(v, u, y, x) l(v, u, y, x)`` (paper Eq. 3: each
submatrix Phi_j is diagonal).

Mask at an offset, coded aperture, dual layer, lenslet and coded lenslet are all of this
form; they differ only in how the weights are made (:mod:`lfsim.optics.designs`).  A
calibrated operator measured on a real rig is one too.
"""

from __future__ import annotations

import numpy as np

from ..errors import LfsimError
from .base import LinearOperator, check_stackable, stack_name


#: the most shots a camera takes, whatever says how many: a design's ``shots``, a mask file's
#: tiles or aperture codes, a capture folder's operator, a rig's capture (every one is a
#: :class:`PixelwiseOperator`, whose constructor holds this); the command line's ``--shots``
#: bound.  A reconstruction's cost grows with the shots (the linear MMSE and sheared methods
#: solve an (S p^2)-square system per patch matrix).
MAX_SHOTS = 64


def check_shots(shots: int, what: str) -> None:
    """Refuse more than :data:`MAX_SHOTS` shots, naming ``what`` has them."""
    if shots > MAX_SHOTS:
        raise LfsimError(f"{what}: {shots} shots, more than the {MAX_SHOTS} a camera takes in lfsim "
                         f"(a reconstruction's cost grows with the shots); use at most {MAX_SHOTS}")


class PixelwiseOperator(LinearOperator):
    """``i_s = sum_j w_{s,j} * l_j`` with weights of shape (S, V, U, H, W).

    Parameters
    ----------
    weights : ndarray of shape (S, V, U, H, W)
        Non-negative ray weights; an open conventional camera has ``w = 1 / (V U)``.
    period : (int, int) or None
        Spatial period of the weights, if any: ``w[..., y + Py, x] == w[..., y, x]``.  A
        tiled mask has ``Py x Px`` distinct patch matrices; ``None`` means every patch differs.
        A period larger than the sensor does not repeat within it and is stored as ``None``.
    name : str
    """

    def __init__(self, weights: np.ndarray, period: tuple[int, int] | None = None, name: str = "pixelwise"):
        w = np.asarray(weights)
        if w.ndim != 5:
            raise LfsimError(f"{name}: weights must have shape (S, V, U, H, W), got {w.shape}")
        if w.dtype.kind not in "biuf":
            raise LfsimError(f"{name}: weights must be real numbers, got {w.dtype}")
        if not np.isfinite(w).all():   # named before the cast, which would turn huge values into Inf
            raise LfsimError(f"{name}: weights contain NaN or Inf")
        if w.size and w.dtype.kind == "f" and float(np.abs(w).max()) > float(np.finfo(np.float32).max):
            raise LfsimError(f"{name}: weights reach {float(np.abs(w).max()):.3g}, beyond float32")
        w = w.astype(np.float32, copy=False)
        if w.size and w.min() < 0:
            raise LfsimError(f"{name}: weights must be >= 0 (an attenuator cannot add light), min {w.min():.3g}")
        S, V, U, H, W = w.shape
        check_shots(S, name)
        super().__init__((V, U, H, W), (S, H, W), name)
        self.weights = np.ascontiguousarray(w)
        per = None if period is None else (int(period[0]), int(period[1]))
        self.period = None if per is None or per[0] > H or per[1] > W else per

    def _forward(self, x):
        # x (V, U, H, W, C) -> (S, H, W, C)
        return np.einsum("svuhw,vuhwc->shwc", self.weights, x, optimize=True)

    def _adjoint(self, y):
        return np.einsum("svuhw,shwc->vuhwc", self.weights, y, optimize=True)

    def tau(self) -> float:
        return float(self.weights.sum(axis=(1, 2)).mean())

    # -- local patch matrices ------------------------------------------------------------
    def _check_patch(self, y: int, x: int, p: int):
        H, W = self.ishape[2:]
        if p < 1 or p > min(H, W):
            raise LfsimError(f"{self.name}: patch size {p} is larger than the {W}x{H} image")
        if not (0 <= y <= H - p and 0 <= x <= W - p):
            raise LfsimError(f"{self.name}: patch at ({y}, {x}) of size {p} leaves the {W}x{H} image")

    def patch_weights(self, y: int, x: int, p: int) -> np.ndarray:
        """Weights of the sensor patch with top-left (y, x) and size p: shape (S, p, p, V, U)."""
        self._check_patch(y, x, p)
        return np.ascontiguousarray(self.weights[:, :, :, y:y + p, x:x + p].transpose(0, 3, 4, 1, 2))

    def patch_matrix(self, y: int, x: int, p: int) -> np.ndarray:
        """Phi_p of shape (S p p, p p V U): sensor patch (s, py, px) from light field patch
        (py, px, v, u), both flattened in C order.  Equals the global operator restricted
        to the patch (each pixel sees only rays of its own position)."""
        w = self.patch_weights(y, x, p)  # (S, p, p, V, U)
        S, V, U = w.shape[0], w.shape[3], w.shape[4]
        n_ang = V * U
        out = np.zeros((S, p * p, p * p, n_ang), np.float32)
        idx = np.arange(p * p)
        out[:, idx, idx, :] = w.reshape(S, p * p, n_ang)
        return out.reshape(S * p * p, p * p * n_ang)

    def patch_key(self, y: int, x: int):
        """Hashable key: patches with equal keys have identical patch matrices."""
        if self.period is None:
            return (y, x)
        return (y % self.period[0], x % self.period[1])

    def distinct_patches(self, p: int, stride: int = 1) -> int:
        """How many distinct patch matrices a sliding window of size p and stride makes."""
        H, W = self.ishape[2:]
        keys = {self.patch_key(y, x) for y in range(0, H - p + 1, stride) for x in range(0, W - p + 1, stride)}
        return len(keys)

    def stack(self, other: "PixelwiseOperator", name: str | None = None) -> "PixelwiseOperator":
        """Shots of ``self`` followed by shots of ``other`` (same light field shape):
        :func:`stack_shots` of the two."""
        return stack_shots([self, other], name)


def stack_shots(ops, name: str | None = None) -> PixelwiseOperator:
    """The shots of several pixelwise operators, in order, as one operator (one multi-shot
    camera).

    The weights are concatenated along S; the period is the per-axis least common multiple of
    the operators' periods (``None`` when any has none, or when it exceeds the sensor); the
    name defaults to the operators' names joined by ``+``.  One operator gives an operator
    with its weights (shared, not copied) under ``name``.  Every multi-shot design is built
    this way (:meth:`lfsim.optics.designs.CameraDesign.build`)."""
    ops = check_stackable(ops)
    for o in ops:
        if not isinstance(o, PixelwiseOperator):
            raise LfsimError(f"stack: {o.name} is not a pixelwise operator (stack general operators with Stacked)")
    per = ops[0].period
    for o in ops[1:]:
        per = (int(np.lcm(per[0], o.period[0])), int(np.lcm(per[1], o.period[1]))) if per and o.period else None
    w = ops[0].weights if len(ops) == 1 else np.concatenate([o.weights for o in ops])
    return PixelwiseOperator(w, per, name or stack_name(ops))
