"""4D light field patches and 2D sensor patches, as an operator pair with overlap-add adjoint.

A patch grid places windows of size ``p x p`` at a stride over an ``H x W`` image; the last
window of each axis is moved to ``H - p`` (``W - p``) so every pixel is covered.  A 4D
light field patch is the array ``l[v, u, y:y+p, x:x+p]`` rearranged to ``(p, p, V, U)``
and flattened in C order (the ordering of :meth:`PixelwiseOperator.patch_matrix`); a
sensor patch is ``i[s, y:y+p, x:x+p]`` flattened as ``(s, py, px)``.

Extraction ``E`` and overlap-add ``E^T`` are adjoint; merging overlapping estimates into
one light field is a separate, named step (:func:`merge_mean`, :func:`merge_median`).  The
median merge works in bands of output rows, so its memory is bounded by the band height,
not by the number of overlapping estimates of the whole image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import LfsimError, check_array
from .. import _kernels


def _positions(n: int, p: int, stride: int) -> np.ndarray:
    pos = list(range(0, n - p + 1, stride))
    if pos[-1] != n - p:
        pos.append(n - p)
    return np.asarray(pos, np.int64)


@dataclass(frozen=True)
class PatchGrid:
    """Windows of size ``p`` at ``stride`` over an ``H x W`` image (the last one flush)."""

    H: int
    W: int
    p: int
    stride: int = 1

    def __post_init__(self):
        for name in ("H", "W", "p", "stride"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise LfsimError(f"patch grid: {name} must be a positive integer, got {v}")
        if self.p > min(self.H, self.W):
            raise LfsimError(f"patch grid: patch size {self.p} is larger than the {self.W}x{self.H} image")
        if self.stride > self.p:
            raise LfsimError(f"patch grid: stride {self.stride} exceeds the patch size {self.p}; the pixels between "
                             f"windows would get no estimate (use a stride of at most {self.p})")

    @property
    def ys(self) -> np.ndarray:
        return _positions(self.H, self.p, self.stride)

    @property
    def xs(self) -> np.ndarray:
        return _positions(self.W, self.p, self.stride)

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.ys), len(self.xs)

    @property
    def n_patches(self) -> int:
        a, b = self.shape
        return a * b

    def positions(self) -> np.ndarray:
        """(N, 2) top-left corners (y, x), row-major over the grid."""
        Y, X = np.meshgrid(self.ys, self.xs, indexing="ij")
        return np.stack([Y.ravel(), X.ravel()], 1)

    def max_overlap(self) -> int:
        """Largest number of windows covering one pixel."""
        return int(self.counts().max())

    def counts(self) -> np.ndarray:
        """(H, W) number of windows covering each pixel."""
        cy = np.zeros(self.H, np.int32)
        cx = np.zeros(self.W, np.int32)
        for y in self.ys:
            cy[y:y + self.p] += 1
        for x in self.xs:
            cx[x:x + self.p] += 1
        return cy[:, None] * cx[None, :]


def _working(a, what, ndims) -> np.ndarray:
    """``a`` checked, as float32 -- or float64 when it is float64 (gradients, references)."""
    a = check_array(a, what, ndims, dtype=None)
    return a if a.dtype == np.float64 else a.astype(np.float32, copy=False)


def _lf4(lf) -> np.ndarray:
    a = _working(lf, "light field", (4, 5))
    return a if a.ndim == 5 else a[..., None]


class LightFieldPatches:
    """Extraction of 4D patches from light fields (V, U, H, W[, C]) and its adjoint.

    ``forward(lf)`` returns ``(N, p*p*V*U)`` (one channel) or ``(N, p*p*V*U, C)``;
    ``adjoint(patches)`` is overlap-add back to the light field.  Both work in float32, or
    in float64 for float64 input.
    """

    def __init__(self, lf_shape: tuple[int, int, int, int], p: int, stride: int = 1):
        V, U, H, W = (int(s) for s in lf_shape)
        self.V, self.U = V, U
        self.grid = PatchGrid(H, W, int(p), int(stride))
        self.n = int(p) * int(p) * V * U

    @property
    def lf_shape(self):
        return (self.V, self.U, self.grid.H, self.grid.W)

    def forward(self, lf) -> np.ndarray:
        a = _lf4(lf)
        if a.shape[:4] != self.lf_shape:
            raise LfsimError(f"patches: light field {a.shape[:4]} does not match {self.lf_shape}")
        p = self.grid.p
        ys, xs = self.grid.ys, self.grid.xs
        # (V, U, ny, p, nx, p, C) via fancy indexing on both spatial axes
        iy = (ys[:, None] + np.arange(p)[None, :])
        ix = (xs[:, None] + np.arange(p)[None, :])
        t = a[:, :, iy][:, :, :, :, ix]  # (V, U, ny, p, nx, p, C)
        t = t.transpose(2, 4, 3, 5, 0, 1, 6)  # (ny, nx, p, p, V, U, C)
        out = np.ascontiguousarray(t).reshape(-1, self.n, a.shape[-1])
        return out[..., 0] if np.ndim(lf) == 4 else out

    def adjoint(self, patches) -> np.ndarray:
        P = _working(patches, "patches", (2, 3))
        squeeze = P.ndim == 2
        if squeeze:
            P = P[..., None]
        N = self.grid.n_patches
        if P.shape[:2] != (N, self.n):
            raise LfsimError(f"patches: expected ({N}, {self.n}[, C]), got {P.shape}")
        p = self.grid.p
        ny, nx = self.grid.shape
        C = P.shape[-1]
        P = P.reshape(ny, nx, p, p, self.V, self.U, C)
        out = np.zeros(self.lf_shape + (C,), P.dtype)
        ys, xs = self.grid.ys, self.grid.xs
        for dy in range(p):
            for dx in range(p):
                # (ny, nx, V, U, C) -> out[:, :, ys+dy, xs+dx] (unique targets for a fixed offset)
                blk = P[:, :, dy, dx].transpose(2, 3, 0, 1, 4)
                out[:, :, (ys + dy)[:, None], (xs + dx)[None, :]] += blk
        return out[..., 0] if squeeze else out


def overlap_add(out: np.ndarray, patches: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> None:
    """``out`` (V, U, H, W, C) += the 4D patches (N, C, p*p*V*U) of *distinct* windows with
    top-left corners ``(ys[i], xs[i])`` (any subset of a grid, in any order): the adjoint of
    extraction for scattered windows, accumulated in place."""
    V, U = out.shape[:2]
    N, C, n = patches.shape
    p = int(round(np.sqrt(n // (V * U))))
    P = patches.reshape(N, C, p, p, V, U)
    for dy in range(p):
        for dx in range(p):
            out[:, :, ys + dy, xs + dx] += P[:, :, dy, dx].transpose(2, 3, 0, 1)  # targets unique per offset


class SensorPatches:
    """Extraction of sensor patches from images (S, H, W[, C]) -> (N, S*p*p[, C]) and adjoint."""

    def __init__(self, image_shape: tuple[int, int, int], p: int, stride: int = 1):
        S, H, W = (int(s) for s in image_shape)
        self.S = S
        self.grid = PatchGrid(H, W, int(p), int(stride))
        self.m = S * int(p) * int(p)

    def forward(self, images, rows: np.ndarray | None = None) -> np.ndarray:
        """Patches of all windows (or of the grid rows ``rows``)."""
        a = check_array(images, "sensor images", (3, 4))
        squeeze = a.ndim == 3
        if squeeze:
            a = a[..., None]
        if a.shape[:3] != (self.S, self.grid.H, self.grid.W):
            raise LfsimError(f"patches: images {a.shape[:3]} do not match {(self.S, self.grid.H, self.grid.W)}")
        p = self.grid.p
        ys = self.grid.ys if rows is None else self.grid.ys[rows]
        iy = ys[:, None] + np.arange(p)[None, :]
        ix = self.grid.xs[:, None] + np.arange(p)[None, :]
        t = a[:, iy][:, :, :, ix]  # (S, ny, p, nx, p, C)
        t = t.transpose(1, 3, 0, 2, 4, 5)  # (ny, nx, S, p, p, C)
        out = np.ascontiguousarray(t).reshape(-1, self.m, a.shape[-1])
        return out[..., 0] if squeeze else out

    def adjoint(self, patches) -> np.ndarray:
        P = _working(patches, "patches", (2, 3))
        squeeze = P.ndim == 2
        if squeeze:
            P = P[..., None]
        ny, nx = self.grid.shape
        p = self.grid.p
        if P.shape[:2] != (ny * nx, self.m):
            raise LfsimError(f"patches: expected ({ny * nx}, {self.m}[, C]), got {P.shape}")
        C = P.shape[-1]
        P = P.reshape(ny, nx, self.S, p, p, C)
        out = np.zeros((self.S, self.grid.H, self.grid.W, C), np.float32)
        ys, xs = self.grid.ys, self.grid.xs
        for dy in range(p):
            for dx in range(p):
                out[:, (ys + dy)[:, None], (xs + dx)[None, :]] += P[:, :, :, dy, dx].transpose(2, 0, 1, 3)
        return out[..., 0] if squeeze else out


# ---------------------------------------------------------------------------------------
# merges: overlapping 4D estimates -> one light field (single channel)
# ---------------------------------------------------------------------------------------
RowEstimates = Callable[[int], np.ndarray]
"""``row(i)`` returns the patch estimates of grid row ``i``: array (nx, p*p*V*U)."""


def merge_mean(row: RowEstimates, grid: PatchGrid, V: int, U: int) -> np.ndarray:
    """Average of all estimates of each ray: ``E^T(patches) / E^T(1)``; returns (V, U, H, W)."""
    p = grid.p
    ys, xs = grid.ys, grid.xs
    acc = np.zeros((V, U, grid.H, grid.W), np.float32)
    for i, y in enumerate(ys):
        P = np.asarray(row(i), np.float32).reshape(len(xs), p, p, V, U)
        for dy in range(p):
            for dx in range(p):
                acc[:, :, y + dy, xs + dx] += P[:, dy, dx].transpose(1, 2, 0)
    acc /= grid.counts()[None, None].astype(np.float32)
    return acc


def _covering(pos: np.ndarray, p: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """For every pixel 0..size-1, the first and last window (starting at ``pos``) covering it."""
    px = np.arange(size)
    lo = np.searchsorted(pos + p - 1, px, side="left")
    hi = np.searchsorted(pos, px, side="right") - 1
    return lo.astype(np.int64), hi.astype(np.int64)


def merge_median(row: RowEstimates, grid: PatchGrid, V: int, U: int, band: int = 8) -> np.ndarray:
    """Per-ray median of the overlapping estimates (the paper's merge); returns (V, U, H, W).

    Works in bands of ``band`` output rows: each grid row's estimates are computed once, in pixel order,
    into a ring of the rows that overlap the current band, so memory is about
    ``(band + p - 1) * p * W * (p / stride) * V * U`` floats, independent of the image
    height.  Each pixel's estimates are sorted by a branch-free sorting network applied to
    all its views at once (:func:`lfsim._kernels.median_band`), parallel over pixels.
    """

    VU = V * U
    H, W, p = grid.H, grid.W, grid.p
    ys, xs = grid.ys.astype(np.int64), grid.xs.astype(np.int64)
    nx = len(xs)
    band = max(1, int(band))
    i_lo, i_hi = _covering(ys, p, H)
    j_lo, j_hi = _covering(xs, p, W)
    bands = [(r0, min(H, r0 + band)) for r0 in range(0, H, band)]
    need = [(int(i_lo[r0]), int(i_hi[r1 - 1])) for r0, r1 in bands]
    nring = max(b - a + 1 for a, b in need)
    cx = int((j_hi - j_lo).max()) + 1  # most windows covering one column
    ring = np.empty((nring, p, W, cx, VU), np.float32)
    out = np.empty((V, U, H, W), np.float32)
    res = np.empty((band, W, VU), np.float32)
    maxc = (int((i_hi - i_lo).max()) + 1) * cx
    len_net = 1 << max(0, (maxc - 1).bit_length())
    net = _kernels.sorting_network(len_net)
    done = -1  # last grid row taken into the ring
    for (r0, r1), (a, b) in zip(bands, need):
        for i in range(max(a, done + 1), b + 1):
            P = np.ascontiguousarray(row(i), np.float32).reshape(nx, p, p, VU)
            _kernels.scatter_row(P, xs, j_lo, ring[i % nring])
        done = max(done, b)
        h = r1 - r0
        _kernels.median_band(ring, i_lo, i_hi, ys, j_lo, j_hi, r0, net, len_net, res[:h])
        out[:, :, r0:r1] = res[:h].reshape(h, W, V, U).transpose(2, 3, 0, 1)
    return out
