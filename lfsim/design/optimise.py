"""Optimised modulation codes (Marwah et al. 2013, Sec. 4.3, Eq. 8).

Problem
-------
For a dictionary ``D`` of shape ``(n, d)`` whose atoms are light field patches
``(p, p, V, U)`` (flattened in C order) and a camera whose patch matrix ``Phi(f)`` depends on
free codes ``f`` (a mask tile, the tiles of several shots, aperture codes, or the code pair
of a dual-layer camera), solve::

    minimise    J(f) = mean_k mu_k(f),   mu_k = || I - G_k^T G_k ||_F,   G_k = Phi_k(f) D, unit columns
    subject to  0 <= f_i <= 1  and  mean(f_b) >= tau_b   for every code block b

where ``k`` runs over the distinct patch positions of the tiled design (``Py x Px`` of them
for a mask of period ``(Py, Px)``; one for a coded aperture).  ``mu_k`` is evaluated at the
``m x m`` size: with unit columns ``mu_k^2 = ||G_k G_k^T||_F^2 - d`` (see
:mod:`lfsim.design.coherence`), so the ``d x d`` Gram matrix is never formed.

Parametrisation
---------------
Every pixelwise design here has patch weights that are linear in each code block: a mask
tile enters through the design's own sheared-mask construction (which is linear in the
tile, including the blended weights of unaligned geometries), so the map ``tile -> weights``
is obtained *from the optics code itself* by building the design once per tile pixel (a
one-hot tile).  Nothing about the geometry is re-derived here, and the optimised mask
measured with :func:`lfsim.design.coherence.design_mu` on the built operator has the same
``mu`` as the objective.  Aperture codes multiply the mask weights per view (dual layer)
or replace them (coded aperture), so the dual layer's weights are bilinear.

Gradient
--------
Analytic (reverse mode).  With ``R = Phi D`` (columns ``r_j``), ``c_j = ||r_j||``,
``G = R diag(1/c)``, ``M = G G^T``:  ``d mu / d G = 2 M G / mu``;
``d mu / d r_j = (g_j - G_j <G_j, g_j>) / c_j``; the weights' gradient is that contracted
with the dictionary rows of each pixel; the codes' gradient follows the (bi)linear map back.
It is checked against central finite differences in the tests.

Constraints and projection
--------------------------
:func:`project_box_mean` is the exact Euclidean projection onto
``{0 <= f <= 1, mean(f) >= tau}``: the clipped point when it is feasible, otherwise
``clip(f + lam, 0, 1)`` with the shift ``lam > 0`` found exactly on the piecewise-linear,
monotone ``mean(clip(f + lam))`` (sorted breakpoints), then nudged by whole ULP steps until
``mean >= tau`` holds in floating point.  Every iterate is projected, so the constraints hold
exactly after every step.

Algorithm
---------
Spectral projected gradient (Barzilai-Borwein steps, Armijo backtracking along the
projection arc; Birgin, Martinez & Raydan 2000), seeded restarts, optional binarisation
(keep the largest ``ceil(tau N)`` values of each block, then greedy gradient-guided swaps)
with ``mu`` reported before and after.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from ..data import json_default as _json_default, open_npz, regular_file
from ..output import write_npz
from ..errors import LfsimError, check_memory
from ..optics.designs import CameraDesign, CodedAperture, DualLayer, MaskAtOffset
from ..optics.pixelwise import PixelwiseOperator, stack_shots
from .coherence import coherence

# ---------------------------------------------------------------------------------------
# projection onto {0 <= f <= 1, mean(f) >= tau}
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# the code model: codes -> patch weights (linear in each block)
# ---------------------------------------------------------------------------------------


@dataclass
class Block:
    """One group of free codes with its own constraint: 0 <= x <= 1, tau <= mean(x) [<= tau_max]."""

    name: str
    shape: tuple
    tau: float
    tau_max: float | None = None


@dataclass(frozen=True, eq=False)
class Shot:
    """How the codes make one shot's weights: a mask (a tile block through its sheared-mask
    basis) and/or an aperture code (a free block, or fixed), multiplied per view."""

    mask_basis: np.ndarray | None = None  # (n_tile, V*U*H*W): the sheared mask of each one-hot tile pixel
    mask_block: int | None = None  # index of the tile block (with mask_basis)
    aperture_block: int | None = None  # index of the free aperture block
    aperture_fixed: np.ndarray | None = None  # fixed (V, U) aperture code when not free (None: no aperture)

    @property
    def has_mask(self) -> bool:
        return self.mask_basis is not None


def _onehot(shape, i) -> np.ndarray:
    e = np.zeros(int(np.prod(shape)), np.float32)
    e[i] = 1
    return e.reshape(shape)


class CodeModel:
    """Maps free code blocks to the per-position patch weights of a pixelwise design.

    ``weights(codes)`` returns an array of shape ``(K, S, p*p, V, U)``: for each of the ``K``
    patch positions, shot ``s`` and patch pixel ``r = (py, px)``, the weights of the ``V x U``
    views (including the design's ``1 / (V U)`` normalisation).  Build one with
    :func:`mask_model`, :func:`aperture_model` or :func:`dual_layer_model`; ``shots`` holds one
    :class:`Shot` per shot.
    """

    def __init__(self, kind: str, template: CameraDesign, blocks: list[Block], views: tuple[int, int], patch: int,
                 positions: np.ndarray, ref_shape: tuple | None, shots: list[Shot]):
        self.kind = kind
        self.template = template
        self.blocks = blocks
        self.V, self.U = views
        self.p = patch
        self.shots = list(shots)
        self.S = len(self.shots)
        self.positions = np.asarray(positions, int).reshape(-1, 2)
        self.ref_shape = ref_shape
        if ref_shape is not None:
            V, U, H, W = ref_shape
            p = patch
            vv, uu, py, px = np.meshgrid(np.arange(V), np.arange(U), np.arange(p), np.arange(p), indexing="ij")
            # flat index into (V, U, H, W) for each position, ordered (r=(py,px), v, u)
            base = ((vv * U + uu) * H + py) * W + px  # (V, U, p, p)
            base = base.transpose(2, 3, 0, 1).reshape(p * p, V, U)
            offs = self.positions[:, 0] * W + self.positions[:, 1]
            self._idx = base[None] + offs[:, None, None, None]  # (K, p*p, V, U)
            self._img_size = V * U * H * W

    @property
    def K(self) -> int:
        return len(self.positions)

    @property
    def n_atoms_entries(self) -> int:
        return self.p * self.p * self.V * self.U

    # -- codes ------------------------------------------------------------------------
    def project(self, codes: list[np.ndarray]) -> list[np.ndarray]:
        return [project_box_mean(c, b.tau, b.tau_max) for c, b in zip(codes, self.blocks)]

    def random_codes(self, rng: np.random.Generator) -> list[np.ndarray]:
        """Uniform random codes with mean about each block's tau, projected to feasibility."""
        out = []
        for b in self.blocks:
            lo, hi = max(0.0, 2 * b.tau - 1), min(1.0, 2 * b.tau)
            out.append(project_box_mean(rng.uniform(lo, hi, b.shape), b.tau, b.tau_max))
        return out

    def _aperture(self, codes, s):
        sh = self.shots[s]
        if sh.aperture_block is not None:
            return np.asarray(codes[sh.aperture_block], np.float64)
        return sh.aperture_fixed

    def _mask_img(self, codes, s):
        sh = self.shots[s]
        return np.asarray(codes[sh.mask_block], np.float64).ravel() @ sh.mask_basis  # (V*U*H*W,)

    def weights(self, codes: list[np.ndarray]) -> np.ndarray:
        V, U, p, K, S = self.V, self.U, self.p, self.K, self.S
        W = np.empty((K, S, p * p, V, U), np.float64)
        for s in range(S):
            a = self._aperture(codes, s)
            if self.shots[s].has_mask:
                m = self._mask_img(codes, s)[self._idx]  # (K, pp, V, U)
                W[:, s] = m * (a[None, None] if a is not None else 1.0)
            else:
                W[:, s] = a[None, None]
        return W / (V * U)

    def weights_vjp(self, codes: list[np.ndarray], gW: np.ndarray) -> list[np.ndarray]:
        """Gradient of ``<gW, weights(codes)>`` with respect to each code block."""
        V, U = self.V, self.U
        gW = np.asarray(gW, np.float64) / (V * U)
        grads = [np.zeros(b.shape, np.float64) for b in self.blocks]
        for s in range(self.S):
            sh = self.shots[s]
            a = self._aperture(codes, s)
            ab = sh.aperture_block
            if sh.has_mask:
                m = self._mask_img(codes, s)[self._idx]
                g = gW[:, s]
                if ab is not None:
                    grads[ab] += (g * m).sum(axis=(0, 1))
                gm = g * (a[None, None] if a is not None else 1.0)
                gimg = np.bincount(self._idx.ravel(), weights=gm.ravel(), minlength=self._img_size)
                bi = sh.mask_block
                grads[bi] += (sh.mask_basis @ gimg).reshape(self.blocks[bi].shape)
            elif ab is not None:
                grads[ab] += gW[:, s].sum(axis=(0, 1))
        return grads

    # -- designs ----------------------------------------------------------------------
    def designs(self, codes: list[np.ndarray]) -> list[CameraDesign]:
        """One single-shot design per shot (``operator`` stacks them)."""
        c = [np.asarray(x, np.float64) for x in codes]
        if self.kind == "mask":
            if self._shared_tile():
                return [self.template.replace(pattern="custom", custom=c[0].tolist(), shots=self.S)]
            return [self.template.replace(pattern="custom", custom=c[self.shots[s].mask_block].tolist(), shots=1)
                    for s in range(self.S)]
        if self.kind == "coded-aperture":
            codes3 = np.stack([self._aperture(c, s) for s in range(self.S)])
            return [CodedAperture(shots=self.S, codes=codes3.tolist(), transmission=self.template.transmission,
                                  seed=self.template.seed)]
        if self.kind == "dual-layer":
            codes3 = np.stack([self._aperture(c, s) for s in range(self.S)])
            return [self.template.replace(pattern="custom", custom=c[0].tolist(), shots=self.S,
                                          aperture_codes=codes3.tolist())]
        raise LfsimError(f"unknown code model kind {self.kind!r}")  # pragma: no cover

    def _shared_tile(self) -> bool:
        blocks = {sh.mask_block for sh in self.shots}
        return None not in blocks and len(blocks) == 1 and self.S > 1

    def operator(self, codes: list[np.ndarray], shape) -> PixelwiseOperator:
        return stack_shots([d.build(shape) for d in self.designs(codes)])


def _positions_for(period, p, positions, rng):
    """All distinct patch positions of a period (Py, Px), or a fixed seeded subset."""
    Py, Px = period
    allpos = np.array([(y, x) for y in range(Py) for x in range(Px)], int)
    if positions in (None, "all") or int(positions) >= len(allpos):
        return allpos
    k = int(positions)
    if k < 1:
        raise LfsimError(f"positions must be >= 1 or 'all', got {positions}")
    sel = np.sort(rng.choice(len(allpos), k, replace=False))
    return allpos[sel]


def _mask_basis(design: MaskAtOffset, shape, shot: int) -> np.ndarray:
    """Rows: the sheared mask (V*U*H*W) of a one-hot tile, one row per tile pixel."""
    T = design.tile
    Ty, Tx = (T, T) if isinstance(T, int) else tuple(T)
    rows = []
    for i in range(Ty * Tx):
        d = design.replace(pattern="custom", custom=_onehot((Ty, Tx), i).tolist())
        M, _ = d.sheared_masks(shape, shot)
        rows.append(M.astype(np.float64).ravel())
    return np.stack(rows)


def _ref_geometry(design: MaskAtOffset, views, p, positions, rng):
    """Reference light field shape covering every distinct patch position once."""
    V, U = views
    T = design.tile
    if T is None:
        raise LfsimError("mask optimisation needs a tiled mask (tile=T); an untiled mask has no finite code")
    Ty, Tx = (T, T) if isinstance(T, int) else tuple(T)
    # the period of the weights, from the design itself
    probe = design.replace(pattern="custom", custom=np.full((Ty, Tx), 0.5).tolist(), shots=1)
    per = probe.build((V, U, p, p)).period
    if per is None:
        # no integer period (unaligned geometry): a fixed seeded sample of positions on a larger shape
        Py, Px = 2 * Ty + 1, 2 * Tx + 1
        pos = _positions_for((Py, Px), p, positions if positions not in (None, "all") else 64, rng)
    else:
        Py, Px = per
        pos = _positions_for((Py, Px), p, positions, rng)
    H, W = int(pos[:, 0].max()) + p, int(pos[:, 1].max()) + p
    return (V, U, H, W), pos


def mask_model(dictionary_shape, tile=11, tau=0.5, shots: int = 1, shared: bool = False,
               template: MaskAtOffset | None = None, positions="all", seed: int = 0,
               tau_max: float | None = None) -> CodeModel:
    """Mask at an offset: one free tile per shot (or one tile shared by all shots when
    ``shared``, each shot then using the design's own shifted copy).

    ``dictionary_shape`` is the patch shape ``(p, p, V, U)``; ``template`` carries the geometry
    (shear, pitches; default: the catalogue's aligned mask); ``tau_max`` caps the mean
    transmission (``tau_max = tau`` fixes it).
    """
    p, p2, V, U = _patch_shape(dictionary_shape)
    tau = check_feasible_tau(tau)
    tpl = template if template is not None else MaskAtOffset(pattern="random", tile=tile)
    if not isinstance(tpl, MaskAtOffset) or isinstance(tpl, DualLayer):
        raise LfsimError("mask_model: template must be a MaskAtOffset design")
    tpl = tpl.replace(tile=tile, shots=1, custom=None, pattern="random")
    rng = np.random.default_rng([seed, 99])
    ref, pos = _ref_geometry(tpl, (V, U), p, positions, rng)
    Ty, Tx = (tpl.tile, tpl.tile) if isinstance(tpl.tile, int) else tuple(tpl.tile)
    check_memory(2 * 8.0 * Ty * Tx * float(np.prod(ref)) * (shots if shared else 1),
                 f"optimising a {Ty}x{Tx} mask tile for {p}x{p}x{V}x{U} atoms")
    if shared:
        tplS = tpl.replace(shots=shots)
        basis = [_mask_basis(tplS, ref, s) for s in range(shots)]
        blocks = [Block("tile", (Ty, Tx), tau, tau_max)]
        mblock = [0] * shots
    else:
        b0 = _mask_basis(tpl, ref, 0)
        basis = [b0] * shots
        blocks = [Block(f"tile_{s}" if shots > 1 else "tile", (Ty, Tx), tau, tau_max) for s in range(shots)]
        mblock = list(range(shots))
    ones = np.ones((V, U))
    return CodeModel("mask", tpl.replace(shots=shots if shared else 1), blocks, (V, U), p, pos, ref,
                     [Shot(mask_basis=basis[s], mask_block=mblock[s], aperture_fixed=ones) for s in range(shots)])


def aperture_model(dictionary_shape, tau=0.5, shots: int = 1) -> CodeModel:
    """Coded aperture: one free (V, U) code per shot; every pixel sees the same weights, so
    one patch position suffices."""
    p, _, V, U = _patch_shape(dictionary_shape)
    tau = check_feasible_tau(tau)
    blocks = [Block(f"aperture_{s}" if shots > 1 else "aperture", (V, U), tau) for s in range(shots)]
    return CodeModel("coded-aperture", CodedAperture(shots=shots, transmission=tau), blocks, (V, U), p,
                     np.zeros((1, 2), int), (V, U, p, p), [Shot(aperture_block=s) for s in range(shots)])


def dual_layer_model(dictionary_shape, tile=11, tau=0.5, aperture_tau=0.5, shots: int = 1,
                     template: DualLayer | None = None, positions="all", seed: int = 0) -> CodeModel:
    """Dual layer: a mask tile (shared by the shots as the design does it) and one aperture
    code per shot, optimised jointly.  Each layer keeps its own transmission constraint, so
    the camera's overall tau is about ``tau * aperture_tau``."""
    p, _, V, U = _patch_shape(dictionary_shape)
    tau = check_feasible_tau(tau)
    aperture_tau = check_feasible_tau(aperture_tau, "aperture tau")
    tpl = template if template is not None else DualLayer(tile=tile)
    tpl = tpl.replace(tile=tile, shots=shots, custom=None, pattern="random", aperture_codes=None,
                      transmission=tau, aperture_transmission=aperture_tau)
    rng = np.random.default_rng([seed, 99])
    ref, pos = _ref_geometry(tpl.replace(shots=1), (V, U), p, positions, rng)
    Ty, Tx = (tpl.tile, tpl.tile) if isinstance(tpl.tile, int) else tuple(tpl.tile)
    basis = [_mask_basis(tpl, ref, s) for s in range(shots)]
    blocks = [Block("tile", (Ty, Tx), tau)] + [Block(f"aperture_{s}" if shots > 1 else "aperture", (V, U),
                                                     aperture_tau) for s in range(shots)]
    return CodeModel("dual-layer", tpl, blocks, (V, U), p, pos, ref,
                     [Shot(mask_basis=basis[s], mask_block=0, aperture_block=1 + s) for s in range(shots)])


def _patch_shape(ps) -> tuple[int, int, int, int]:
    ps = tuple(int(x) for x in ps)
    if len(ps) != 4 or ps[0] != ps[1] or min(ps) < 1:
        raise LfsimError(f"patch shape must be (p, p, V, U), got {ps}")
    return ps  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------
# the objective: mean mu over positions, with its analytic gradient
# ---------------------------------------------------------------------------------------


class Objective:
    """What the optimiser needs of an objective: ``_evaluate(codes, want_grad, per_position)``
    returning ``(value, gradient or None)`` or the per-position values."""

    def value(self, codes) -> float:
        return self._evaluate(codes, False)[0]

    def value_and_grad(self, codes):
        return self._evaluate(codes, True)

    def per_position(self, codes) -> np.ndarray:
        """The objective at every patch position (the objective is their mean)."""
        return self._evaluate(codes, False, per_position=True)

    def _evaluate(self, codes, want_grad, per_position=False):  # pragma: no cover - abstract
        raise NotImplementedError


class CoherenceObjective(Objective):
    """``J(codes) = mean_k mu_k`` for a :class:`CodeModel` and a dictionary ``(n, d)``.

    Parameters
    ----------
    model : CodeModel
    D : ndarray of shape (p*p*V*U, d)
        Atoms as columns, rows ordered (py, px, v, u).
    zero_columns : {'error', 'drop'}
        What to do with projected atoms of zero norm (a mask that blocks an atom's support
        entirely, or a zero atom): stop with a clear message, or leave them out of ``mu``
        (as :func:`lfsim.design.coherence.coherence` does).
    dtype : numpy dtype
        Precision of the large products (float64 for gradient checks, float32 for speed).
    """

    def __init__(self, model: CodeModel, D: np.ndarray, zero_columns: str = "error", dtype=np.float64):
        D = np.asarray(D)
        n = model.n_atoms_entries
        if D.ndim != 2 or D.shape[0] != n:
            raise LfsimError(f"dictionary has shape {D.shape}; patches {model.p}x{model.p}x{model.V}x{model.U} "
                             f"need atoms of length {n} as columns (n, d)")
        if not np.isfinite(D).all():
            raise LfsimError("dictionary contains NaN or Inf")
        if zero_columns not in ("error", "drop"):
            raise LfsimError(f"zero_columns must be 'error' or 'drop', got {zero_columns!r}")
        self.model = model
        self.dtype = np.dtype(dtype)
        pp, VU = model.p * model.p, model.V * model.U
        self.D3 = np.ascontiguousarray(np.asarray(D, self.dtype).reshape(pp, VU, D.shape[1]))  # (pp, VU, d)
        self.D3T = np.ascontiguousarray(self.D3.transpose(0, 2, 1))  # (pp, d, VU)
        self.d = D.shape[1]
        self.zero_columns = zero_columns
        zero_atoms = np.linalg.norm(np.asarray(D, np.float64), axis=0) == 0
        if zero_atoms.any() and zero_columns == "error":
            raise LfsimError(f"the dictionary has {int(zero_atoms.sum())} all-zero atoms: their projections have zero "
                             "norm for every mask; remove them or use zero_columns='drop' (--drop-zero)")
        self.n_evals = 0
        self.chunk_bytes = 64 * 2**20
        # the per-position products are small (m x d): one BLAS thread avoids the
        # oversubscription that makes them several times slower on a busy machine
        self.threads = 1 if model.S * model.p * model.p < 256 else None

    def _project(self, Wc):
        """Wc (Kc, S, pp, V, U) -> R (pp, Kc*S, d): one GEMM per patch pixel for a chunk of
        positions, so the dictionary is streamed once per chunk, not once per position."""
        Kc, S, pp = Wc.shape[:3]
        Wr = np.ascontiguousarray(Wc.reshape(Kc * S, pp, -1).transpose(1, 0, 2), dtype=self.dtype)  # (pp, Kc*S, VU)
        return np.matmul(Wr, self.D3)  # (pp, Kc*S, d)

    def _mu_k(self, R, want_grad):
        c = np.sqrt(np.einsum("ij,ij->j", R, R))
        cmax = float(c.max(initial=0.0))
        tiny = c <= 1e-10 * max(cmax, 1e-300)
        ntiny = int(tiny.sum())
        if ntiny:
            if self.zero_columns == "error" or ntiny == len(c):
                raise LfsimError(f"{ntiny} of {len(c)} projected atoms have zero norm (the code sees none of them: it "
                                 "blocks their support, or it is the same for every view -- an open mask, tau 1 -- and "
                                 "their views sum to zero); change tau or the tile, or use zero_columns='drop' "
                                 "(lfsim optimise-mask --drop-zero) to leave them out of mu")
        inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, c))
        G = R * inv
        M = G @ G.T
        d_eff = len(c) - ntiny
        mu2 = float(np.einsum("ij,ij->", M, M, dtype=np.float64)) - d_eff
        mu = math.sqrt(max(mu2, 0.0))
        if not want_grad:
            return mu, None
        if mu <= 0:
            return mu, np.zeros_like(R)
        gG = (2.0 / mu) * (M @ G)
        dot = np.einsum("ij,ij->j", G, gG)
        gR = (gG - G * dot) * inv
        return mu, gR

    def _evaluate(self, codes, want_grad, per_position=False):

        with threadpool_limits(self.threads):
            return self._evaluate_body(codes, want_grad, per_position)

    def _evaluate_body(self, codes, want_grad, per_position):
        self.n_evals += 1
        model = self.model
        W = model.weights(codes)
        K, S, pp = W.shape[:3]
        chunk = max(1, int(self.chunk_bytes // max(pp * S * self.d * self.dtype.itemsize, 1)))
        mus = np.empty(K)
        gW = np.zeros_like(W) if want_grad else None
        for k0 in range(0, K, chunk):
            k1 = min(K, k0 + chunk)
            Rc = self._project(W[k0:k1])  # (pp, Kc*S, d)
            gRc = np.empty_like(Rc) if want_grad else None
            for i in range(k1 - k0):
                R = Rc[:, i * S:(i + 1) * S].reshape(pp * S, self.d)
                mus[k0 + i], gR = self._mu_k(R, want_grad)
                if want_grad:
                    gRc[:, i * S:(i + 1) * S] = gR.reshape(pp, S, self.d)
            if want_grad:
                g = np.matmul(gRc, self.D3T)  # (pp, Kc*S, VU)
                gW[k0:k1] = g.reshape(pp, k1 - k0, S, model.V, model.U).transpose(1, 2, 0, 3, 4)
        if per_position:
            return mus
        J = float(mus.mean())
        if not want_grad:
            return J, None
        grads = model.weights_vjp(codes, gW / K)
        return J, grads


# ---------------------------------------------------------------------------------------
# the optimiser
# ---------------------------------------------------------------------------------------


@dataclass
class OptimisationResult:
    """Codes found by :func:`optimise_codes` and how they were found.

    ``codes`` maps block names (``tile``, ``tile_0``..., ``aperture``...) to arrays in [0, 1];
    ``mu`` is the objective (mean ``mu`` over the patch positions) of the final codes,
    ``mu_continuous`` before binarisation, ``mu_initial`` at the best restart's start.
    ``history`` has one row per iteration of the best restart: iteration, mu, step, seconds.
    """

    kind: str
    codes: dict
    tau: dict
    mu: float
    mu_initial: float
    mu_continuous: float
    binary: bool
    history: list = field(default_factory=list)
    restarts: list = field(default_factory=list)
    seconds: float = 0.0
    note: str = ""
    provenance: dict = field(default_factory=dict)
    model: CodeModel | None = None

    @property
    def tile(self) -> np.ndarray | None:
        for k in ("tile", "tile_0"):
            if k in self.codes:
                return self.codes[k]
        return None

    def code_list(self) -> list[np.ndarray]:
        return [self.codes[b.name] for b in self.model.blocks]

    def designs(self) -> list[CameraDesign]:
        return self.model.designs(self.code_list())

    def operator(self, shape) -> PixelwiseOperator:
        return self.model.operator(self.code_list(), shape)

    def transmission(self) -> dict:
        return {k: float(np.mean(v)) for k, v in self.codes.items()}

    def summary(self) -> dict:
        return {"kind": self.kind, "mu": self.mu, "mu_initial": self.mu_initial, "mu_continuous": self.mu_continuous,
                "binary": self.binary, "tau": self.tau, "transmission": self.transmission(),
                "iterations": len(self.history) - 1 if self.history else 0, "seconds": self.seconds,
                "restarts": self.restarts, "note": self.note}

    def save(self, path: str, force: bool = False, inputs=()) -> str:
        """``mask.npz``: ``tile`` (first shot's tile, read by ``--design optimised --mask``),
        ``tiles`` (S, Ty, Tx) when several, ``aperture_codes`` (S, V, U) when any, ``tau``, ``mu``,
        ``mu_continuous``, ``history`` (rows: iteration, mu, step, seconds), ``meta`` (JSON:
        summary, patch geometry, dictionary provenance)."""
        if not str(path).endswith(".npz"):
            raise LfsimError(f"{path}: a mask file must end in .npz")
        arrays: dict = {}
        tiles = [self.codes[k] for k in sorted(self.codes) if k.startswith("tile")]
        aps = [self.codes[k] for k in sorted(self.codes) if k.startswith("aperture")]
        if tiles:
            arrays["tile"] = np.asarray(tiles[0], np.float32)
            if len(tiles) > 1:
                arrays["tiles"] = np.stack(tiles).astype(np.float32)
        if aps:
            arrays["aperture_codes"] = np.stack(aps).astype(np.float32)
        tau_min = min(self.tau.values()) if self.tau else float("nan")
        arrays["tau"] = np.float64(tau_min)
        arrays["mu"] = np.float64(self.mu)
        arrays["mu_continuous"] = np.float64(self.mu_continuous)
        arrays["mu_initial"] = np.float64(self.mu_initial)
        arrays["binary"] = np.bool_(self.binary)
        arrays["history"] = np.array([[h["iteration"], h["mu"], h["step"], h["seconds"]] for h in self.history],
                                     np.float64).reshape(-1, 4)
        m = self.model
        meta = {**self.summary(), "patch": [m.p, m.p, m.V, m.U] if m else None,
                "template": m.template.to_dict() if m else None, "provenance": self.provenance}
        arrays["meta"] = np.array(json.dumps(meta, default=_json_default))
        return write_npz(path, arrays, force=force, inputs=inputs)


def load_mask(path: str) -> dict:
    """Read a ``mask.npz``: arrays plus the decoded ``meta`` dict."""
    if not os.path.exists(path):
        raise LfsimError(f"{path}: no such mask file")
    regular_file(path)
    try:
        z = open_npz(path, "mask")
        out = {k: z[k] for k in z.files}
    except LfsimError:
        raise
    except Exception as e:
        raise LfsimError(f"{path}: unreadable mask file ({e})") from None
    if "tile" not in out and "aperture_codes" not in out:
        raise LfsimError(f"{path}: not a mask file (no 'tile' or 'aperture_codes')")
    for key, ndim in (("tile", (2,)), ("tiles", (3,)), ("aperture_codes", (2, 3))):
        if key in out and (out[key].ndim not in ndim or out[key].dtype.kind not in "fiub"):
            raise LfsimError(f"{path}: '{key}' must be a numeric array of {' or '.join(f'{d}' for d in ndim)} "
                             f"dimensions, got {out[key].dtype} of shape {out[key].shape}")
    if "meta" in out:
        try:
            meta = json.loads(str(out["meta"]))
        except (ValueError, RecursionError):
            raise LfsimError(f"{path}: its 'meta' entry is not JSON (or nested too deeply)") from None
        if not isinstance(meta, dict):
            raise LfsimError(f"{path}: its 'meta' entry is a JSON {type(meta).__name__}, not an object")
        out["meta"] = meta
    else:
        out["meta"] = {}
    return out


def _inner(a, b):
    return float(sum(np.vdot(x, y) for x, y in zip(a, b)))


def _spg(obj: CoherenceObjective, x0, max_iter, tol, log, time_limit, t_start):
    """Spectral projected gradient with Armijo backtracking; every iterate is feasible."""
    model = obj.model
    x = model.project(x0)
    J, g = obj.value_and_grad(x)
    t0 = time.perf_counter()
    hist = [{"iteration": 0, "mu": J, "step": 0.0, "seconds": 0.0}]
    gmax = max(float(np.abs(gi).max()) for gi in g)
    alpha = 0.1 / max(gmax, 1e-12)
    stall = 0
    for it in range(1, max_iter + 1):
        trial = model.project([xi - alpha * gi for xi, gi in zip(x, g)])
        dvec = [ti - xi for ti, xi in zip(trial, x)]
        dnorm = max(float(np.abs(di).max()) for di in dvec)
        if dnorm < 1e-12:
            break  # projected gradient vanishes: a stationary point
        slope = _inner(g, dvec)
        lam = 1.0
        while True:
            xn = model.project([xi + lam * di for xi, di in zip(x, dvec)])
            Jn = obj.value(xn)
            if Jn <= J + 1e-4 * lam * slope or lam < 1e-8:
                break
            lam *= 0.5
        if Jn > J:  # no decrease even for tiny steps: stationary to numerical precision
            break
        Jn, gn = obj.value_and_grad(xn)
        s = [a - b for a, b in zip(xn, x)]
        yv = [a - b for a, b in zip(gn, g)]
        sy, ss = _inner(s, yv), _inner(s, s)
        alpha = ss / sy if sy > 1e-300 else alpha * 2.0
        alpha = min(max(alpha, 1e-8 / max(gmax, 1e-12)), 1e8)
        rel = (J - Jn) / max(abs(J), 1e-300)
        x, J, g = xn, Jn, gn
        hist.append({"iteration": it, "mu": J, "step": lam * dnorm, "seconds": time.perf_counter() - t0})
        if log and (it % 10 == 0 or it == 1):
            log(f"  iter {it:4d}  mu {J:.5f}  step {lam * dnorm:.2e}")
        stall = stall + 1 if rel < tol else 0
        if stall >= 3:
            break
        if time_limit is not None and time.perf_counter() - t_start > time_limit:
            break
    return x, J, hist


def binarise(obj: CoherenceObjective, codes: list[np.ndarray], swaps: int = 200, candidates: int = 8,
             log=None) -> tuple[list[np.ndarray], float, float]:
    """Binary codes from continuous ones: keep the ``ceil(tau N)`` largest values of each block
    open (the fewest open pixels that satisfy ``mean >= tau``), then greedy swaps of one open
    and one closed pixel, guided by the gradient, while ``mu`` decreases.

    Returns (codes, mu after thresholding, mu after the swaps)."""
    model = obj.model
    out = []
    for c, b in zip(codes, model.blocks):
        flat = np.asarray(c, np.float64).ravel()
        k = int(math.ceil(b.tau * flat.size - 1e-9))
        k = min(max(k, 1), flat.size)
        if b.tau_max is not None and k / flat.size > b.tau_max + 1e-12:
            raise LfsimError(f"binarisation: no binary {b.name} of {flat.size} pixels has a mean in "
                             f"[{b.tau:g}, {b.tau_max:g}] (the nearest is {k}/{flat.size})")
        order = np.argsort(-flat, kind="stable")
        z = np.zeros_like(flat)
        z[order[:k]] = 1
        out.append(z.reshape(b.shape))
    J0 = obj.value(out)
    J = J0
    tried = 0
    while tried < swaps:
        _, g = obj.value_and_grad(out)
        improved = False
        for bi, (c, gb) in enumerate(zip(out, g)):
            flat, gf = c.ravel(), gb.ravel()
            on, off = np.flatnonzero(flat == 1), np.flatnonzero(flat == 0)
            if on.size == 0 or off.size == 0:
                continue
            # first-order change of closing i and opening j: -g_i + g_j; most negative first
            on_c = on[np.argsort(-gf[on])[:candidates]]
            off_c = off[np.argsort(gf[off])[:candidates]]
            pairs = sorted(((gf[j] - gf[i], i, j) for i in on_c for j in off_c))[:candidates]
            for _, i, j in pairs:
                tried += 1
                trial = [x.copy() for x in out]
                tf = trial[bi].ravel()
                tf[i], tf[j] = 0.0, 1.0
                trial[bi] = tf.reshape(c.shape)
                Jt = obj.value(trial)
                if Jt < J - 1e-12 * abs(J):
                    out, J, improved = trial, Jt, True
                    break
            if improved:
                break
        if not improved:
            break
    if log:
        log(f"  binarised: mu {J0:.5f} after thresholding, {J:.5f} after swaps")
    return out, J0, J


def optimise_codes(model: CodeModel, D: np.ndarray, *, restarts: int = 1, seed: int = 0, max_iter: int = 200,
                   tol: float = 1e-5, binary: bool = False, swaps: int = 200, init: list | None = None,
                   zero_columns: str = "error", dtype=np.float64, time_limit: float | None = None,
                   provenance: dict | None = None, objective=None, log=None) -> OptimisationResult:
    """Minimise the mean ``mu`` of a code model's patch matrices over its codes (Eq. 8).

    Parameters
    ----------
    model : CodeModel
        From :func:`mask_model`, :func:`aperture_model` or :func:`dual_layer_model`.
    D : ndarray of shape (n, d)
        Dictionary atoms as columns.
    restarts : int
        Seeded random starts (``numpy.random.default_rng([seed, r])``); the best is kept.
    init : list of arrays, optional
        A start used as restart 0 (e.g. a random-binary tile), projected first.
    binary : bool
        Binarise the result (printable mask) and report mu before and after.
    time_limit : float, optional
        Seconds per restart after which the iteration stops.
    objective : object, optional
        Another differentiable objective of the same model (``value(codes)``,
        ``value_and_grad(codes)``, attribute ``model``), e.g.
        :class:`lfsim.design.task.RidgeTaskObjective`; ``D`` is then unused and ``mu`` in the
        result holds that objective's value.

    Returns
    -------
    OptimisationResult
    """
    t_all = time.perf_counter()
    obj = objective if objective is not None else CoherenceObjective(model, D, zero_columns=zero_columns,
                                                                      dtype=dtype)
    if obj.model is not model:
        raise LfsimError("optimise_codes: the objective belongs to another code model")
    taus = {b.name: b.tau for b in model.blocks}
    if all(b.tau >= 1.0 for b in model.blocks):
        ones = [np.ones(b.shape) for b in model.blocks]
        mu = obj.value(ones)
        return OptimisationResult(model.kind, {b.name: o for b, o in zip(model.blocks, ones)}, taus, mu, mu, mu,
                                  binary, [{"iteration": 0, "mu": mu, "step": 0.0, "seconds": 0.0}], [],
                                  time.perf_counter() - t_all,
                                  note=f"tau = 1 admits only the open mask: no coding is possible; mu of the open "
                                       f"mask is {mu:.4f}", provenance=provenance or {}, model=model)
    if restarts < 1:
        raise LfsimError(f"restarts must be >= 1, got {restarts}")
    best = None
    runs = []
    for r in range(restarts):
        rng = np.random.default_rng([seed, r])
        x0 = model.project([np.asarray(c, np.float64) for c in init]) if (init is not None and r == 0) \
            else model.random_codes(rng)
        J0 = obj.value(x0)
        t0 = time.perf_counter()
        x, J, hist = _spg(obj, x0, max_iter, tol, log, time_limit, t0)
        runs.append({"restart": r, "mu_initial": J0, "mu": J, "iterations": len(hist) - 1,
                     "seconds": time.perf_counter() - t0})
        if log:
            log(f"restart {r}: mu {J0:.5f} -> {J:.5f} in {len(hist) - 1} iterations, {time.perf_counter() - t0:.1f} s")
        if best is None or J < best[1]:
            best = (x, J, hist, J0)
    x, J, hist, J0 = best
    Jc = J
    note = ""
    if binary:
        x, Jt, J = binarise(obj, x, swaps=swaps, log=log)
        note = f"binarised: mu {Jc:.5f} (continuous) -> {Jt:.5f} (thresholded) -> {J:.5f} (after swaps)"
    codes = {b.name: np.asarray(c, np.float64) for b, c in zip(model.blocks, x)}
    return OptimisationResult(model.kind, codes, taus, float(J), float(J0), float(Jc), binary, hist, runs,
                              time.perf_counter() - t_all, note, provenance or {}, model)


def optimise_mask(D: np.ndarray, patch_shape, *, tau: float = 0.5, tile=11, shots: int = 1, shared: bool = False,
                  template: MaskAtOffset | None = None, positions="all", **kw) -> OptimisationResult:
    """Optimise the tile(s) of a mask at an offset for dictionary ``D`` (paper Eq. 8).

    Examples
    --------
    >>> from lfsim.atoms.bases import dct4
    >>> D = dct4((3, 3, 3, 3))
    >>> res = optimise_mask(D, (3, 3, 3, 3), tau=0.5, tile=3, max_iter=20)
    >>> bool(res.mu <= res.mu_initial) and bool(res.tile.mean() >= 0.5)
    True
    """
    tau = check_feasible_tau(tau)
    model = mask_model(patch_shape, tile=tile, tau=tau, shots=shots, shared=shared, template=template,
                       positions=positions, seed=kw.get("seed", 0))
    return optimise_codes(model, D, **kw)


def optimise_aperture(D: np.ndarray, patch_shape, *, tau: float = 0.5, shots: int = 1, **kw) -> OptimisationResult:
    """Optimise the aperture codes of a (multi-shot) coded aperture camera."""
    return optimise_codes(aperture_model(patch_shape, tau=tau, shots=shots), D, **kw)


def optimise_dual_layer(D: np.ndarray, patch_shape, *, tau: float = 0.5, aperture_tau: float = 0.5, tile=11,
                        shots: int = 1, positions="all", **kw) -> OptimisationResult:
    """Optimise the code pair (mask tile, aperture code) of a dual-layer camera jointly."""
    model = dual_layer_model(patch_shape, tile=tile, tau=tau, aperture_tau=aperture_tau, shots=shots,
                             positions=positions, seed=kw.get("seed", 0))
    return optimise_codes(model, D, **kw)


def codes_mu(model: CodeModel, D: np.ndarray, codes: list[np.ndarray], zero_columns: str = "error") -> float:
    """The objective (mean mu over the model's positions) of given codes."""
    return CoherenceObjective(model, D, zero_columns=zero_columns).value(codes)


def operator_mu(op: PixelwiseOperator, D: np.ndarray, patch: int, positions, zero_columns: str = "error") -> float:
    """Mean mu over patch positions of a built operator, by the definition's building blocks
    (``patch_matrix`` + :func:`coherence`); used to check the optimiser's objective."""
    return float(np.mean([coherence(op.patch_matrix(int(y), int(x), patch), D, zero_columns)
                          for y, x in positions]))
