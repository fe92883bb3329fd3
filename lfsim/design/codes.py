"""Code models: free code blocks -> the per-position patch weights of a pixelwise design.

Every pixelwise design here has patch weights that are linear in each code block: a mask
tile enters through the design's own sheared-mask construction (which is linear in the
tile, including the blended weights of unaligned geometries), so the map ``tile -> weights``
is obtained *from the optics code itself* by building the design once per tile pixel (a
one-hot tile).  Nothing about the geometry is re-derived here.  Aperture codes multiply the
mask weights per view (dual layer) or replace them (coded aperture), so the dual layer's
weights are bilinear.  Patches are cut from the sheared masks by
:class:`lfsim.atoms.patches.LightFieldPatches`, whose adjoint gives the codes' gradient.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..atoms.patches import LightFieldPatches
from ..errors import LfsimError, check_memory
from ..optics.designs import CameraDesign, CodedAperture, DualLayer, MaskAtOffset
from ..optics.pixelwise import PixelwiseOperator, stack_shots
from .projection import check_feasible_tau, project_box_mean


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
            # every position's patch of a (V, U, H, W) mask image, rows (r = (py, px), v, u):
            # the stride-1 patches of the reference shape, of which the model uses ``positions``
            self._patches = LightFieldPatches(ref_shape, patch, 1)
            nx = self._patches.grid.shape[1]
            self._rows = self.positions[:, 0] * nx + self.positions[:, 1]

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

    def _mask_patches(self, codes, s):
        """(K, p*p, V, U): shot ``s``'s sheared mask cut at every position."""
        sh = self.shots[s]
        img = (np.asarray(codes[sh.mask_block], np.float64).ravel() @ sh.mask_basis).reshape(self.ref_shape)
        return self._patches.forward(img)[self._rows].reshape(self.K, self.p * self.p, self.V, self.U)

    def weights(self, codes: list[np.ndarray]) -> np.ndarray:
        V, U, p, K, S = self.V, self.U, self.p, self.K, self.S
        W = np.empty((K, S, p * p, V, U), np.float64)
        for s in range(S):
            a = self._aperture(codes, s)
            if self.shots[s].has_mask:
                m = self._mask_patches(codes, s)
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
                m = self._mask_patches(codes, s)
                g = gW[:, s]
                if ab is not None:
                    grads[ab] += (g * m).sum(axis=(0, 1))
                gm = g * (a[None, None] if a is not None else 1.0)
                gpatch = np.zeros((self._patches.grid.n_patches, self._patches.n))
                gpatch[self._rows] = gm.reshape(self.K, -1)  # the positions are distinct
                gimg = self._patches.adjoint(gpatch).ravel()  # the adjoint of the cut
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
               template: MaskAtOffset | None = None, positions="all", seed: int = 0) -> CodeModel:
    """Mask at an offset: one free tile per shot (or one tile shared by all shots when
    ``shared``, each shot then using the design's own shifted copy).

    ``dictionary_shape`` is the patch shape ``(p, p, V, U)``; ``template`` carries the geometry
    (shear, pitches; default: the catalogue's aligned mask); ``tau`` is the least mean
    transmission, or a pair ``(tau, tau_max)`` that caps it too (``(t, t)`` fixes it).
    ``positions``: ``'all'`` distinct patch positions, or a count drawn with ``seed``.
    """
    p, p2, V, U = _patch_shape(dictionary_shape)
    tau, tau_max = tau if isinstance(tau, (tuple, list)) and len(tau) == 2 else (tau, None)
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
