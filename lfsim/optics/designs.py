"""Camera designs of Marwah et al. 2013, Sec. 4.6 / Fig. 8, as named serialisable configurations.

Each design is a frozen dataclass; ``design.build((V, U, H, W))`` makes its
:class:`~lfsim.optics.pixelwise.PixelwiseOperator`.  The catalogue :data:`CATALOGUE` holds one
default instance per name; :func:`get_design` looks a name up and applies overrides.

Mask at an offset (paper Eq. 2-3)
---------------------------------
A mask at distance ``d_l`` in front of the sensor, aperture plane at ``d_a``, shear
``s = d_l / d_a``.  The ray from sensor point ``x`` to aperture point ``nu`` crosses the mask at
``xi = (1 - s) x + s nu``.  In units of mask pixels (pitch ``q``), with sensor pixel pitch
``p`` and aperture cell ``delta`` (the spacing of the views' aperture points):

* one sensor pixel step moves the footprint by ``px_step = (1 - s) p / q`` mask pixels,
* one view step moves it by ``view_shift = s delta / q`` mask pixels,

and pixel ``y`` of view row ``v`` covers mask interval ``[c, c + px_step)`` with
``c = px_step * y + view_shift * (v - cv)``.  The weight is the mean of the piecewise-constant
mask over that footprint (exact for point views).  When ``px_step = 1`` and ``view_shift``
is an integer the footprint is exactly one mask pixel ("integer-aligned"): the weight is a
lookup; otherwise neighbouring mask pixels are blended by their overlap.  ``s = 0`` gives
``view_shift = 0`` (all views of a pixel get the same weight: the mask on the sensor);
``s = 1`` gives ``px_step = 0`` (every pixel gets the same per-view weights: a coded aperture).

Parameters are in units of the sensor pixel pitch: ``mask_pitch = q / p`` (default ``1 - s``,
one mask pixel per pixel footprint) and ``aperture_cell = delta / p`` (default ``q / s``, one
mask pixel of shift per view step, the paper's prototype set-up, Sec. 5.1).

Normalisation: weights carry ``1 / (V U)``, so an open mask records the mean of the views
(the conventional photo) and ``tau`` is the fraction of the open camera's light that arrives.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import LfsimError, check_memory
from . import patterns as P
from .pixelwise import PixelwiseOperator, check_shots, stack_shots

#: the patterns whose transmission is a free parameter (the others have a fixed one)
RANDOM_PATTERNS = ("random", "random-binary")


def _check_shape(shape) -> tuple[int, int, int, int]:
    shape = tuple(int(s) for s in shape)
    if len(shape) == 5:
        shape = shape[:4]
    if len(shape) != 4 or min(shape) < 1:
        raise LfsimError(f"light field shape must be (V, U, H, W), got {shape}")
    return shape  # type: ignore[return-value]


def _overlap_matrix(c0: np.ndarray, width: float, size: int, wrap: bool, offset: int = 0) -> np.ndarray:
    """Rows: pixels; columns: mask pixels (mod ``size`` when ``wrap``); entries: the share
    of the footprint ``[c0, c0 + width)`` on each mask pixel (rows sum to 1)."""
    n = len(c0)
    A = np.zeros((n, size), np.float64)
    c0 = np.round(c0, 9)
    if width <= 1e-12:
        k = np.floor(c0).astype(int) + offset
        cols = k % size if wrap else k
        if not wrap and (cols.min() < 0 or cols.max() >= size):
            raise LfsimError("mask footprint falls outside the mask")
        A[np.arange(n), cols] = 1
        return A
    for i, c in enumerate(c0):
        k0, k1 = math.floor(c), math.ceil(round(c + width, 9))
        for k in range(k0, max(k1, k0 + 1)):
            ov = min(k + 1, c + width) - max(k, c)
            if ov > 1e-12:
                col = (k + offset) % size if wrap else k + offset
                if not 0 <= col < size:
                    raise LfsimError("mask footprint falls outside the mask")
                A[i, col] += ov / width
    return A


#: the most mask pixels one sensor pixel's footprint may span, and one view step may shift it by
#: (a finer mask is averaged over so many pixels that it is an open one; the model's matrices
#: grow with both)
MAX_FOOTPRINT = 64
MAX_VIEW_SHIFT = 4096


@dataclass(frozen=True)
class CameraDesign:
    """Base of every design: shots and seed, serialisation, tau."""

    kind: ClassVar[str] = "design"
    shots: int = 1
    seed: int = 0

    def __post_init__(self):
        if isinstance(self.shots, bool) or not isinstance(self.shots, (int, np.integer)) or self.shots < 1:
            raise LfsimError(f"{self.kind}: shots must be a positive integer, got {self.shots!r}")
        check_shots(int(self.shots), f"design {self.kind}")  # before any weights are built
        if (isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer))
                or not 0 <= self.seed < 2 ** 63):
            raise LfsimError(f"{self.kind}: seed must be an integer in [0, 2^63), got {self.seed!r}")

    def build(self, shape) -> PixelwiseOperator:
        shape = _check_shape(shape)
        return stack_shots([self._build_shot(shape, k) for k in range(self.shots)], self.label())

    def _build_shot(self, shape, k: int) -> PixelwiseOperator:  # pragma: no cover - abstract
        raise NotImplementedError

    def label(self) -> str:
        return self.kind + (f" x{self.shots}" if self.shots > 1 else "")

    def to_dict(self) -> dict:
        d = {"kind": self.kind}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = [list(r) if isinstance(r, tuple) else r for r in v]
            d[f.name] = v
        return d

    def replace(self, **kw) -> "CameraDesign":
        return dataclasses.replace(self, **kw)

    def physical_layout(self, cam: dict) -> dict:
        """Metres of the physical camera that realises this design with camera ``cam`` (a dict
        with ``aperture`` diameter, ``views`` per axis, ``footprint`` (one pixel's footprint on
        the focal plane) and ``focus`` distance): pixel pitch and aperture-sensor distance
        d_a; for a mask design also d_l = s d_a, the mask pitch and the per-view mask shift.
        The renderer reads the geometry from here."""
        delta = cam["aperture"] / cam["views"]
        return {"aperture_cell_m": delta, "footprint_m": cam["footprint"], "pixel_pitch_m": cam["footprint"],
                "d_a_m": cam["focus"]}

    def tau(self, views: int = 5) -> float:
        """Mean light transmission on a reference shape of two periods."""
        T = getattr(self, "tile", None)
        Ty, Tx = (11, 11) if T is None else ((T, T) if isinstance(T, int) else tuple(T))
        s = 2 * int(np.lcm(max(Ty, 1), views)), 2 * int(np.lcm(max(Tx, 1), views))
        check_memory(8.0 * views * views * s[0] * s[1], f"the transmission of {self.kind} for {views}x{views} views")
        return self.build((views, views, *s)).tau()


def _tile_tuple(t, kind: str = "mask"):
    """A tile period: None (untiled), a positive integer T or a pair (Ty, Tx); anything else is refused."""
    def one(x):
        if isinstance(x, bool) or not isinstance(x, (int, np.integer, float, np.floating)) or x != int(x) or x < 1:
            raise LfsimError(f"{kind}: tile must be None, a positive integer or two of them, got {t!r}")
        return int(x)

    if t is None:
        return None
    if isinstance(t, (list, tuple)):
        if len(t) != 2:
            raise LfsimError(f"{kind}: tile must be None, a positive integer or two of them, got {t!r}")
        return tuple(one(x) for x in t)
    return one(t)


def _pattern_tile(pattern: str, tile, transmission: float, rng, custom):
    return P.make_pattern(pattern, tile, tau=transmission, rng=rng,
                          tile=None if custom is None else np.asarray(custom, np.float32))


@dataclass(frozen=True)
class MaskAtOffset(CameraDesign):
    """Coded attenuation mask at shear ``s`` in front of the sensor (the paper's camera).

    Parameters
    ----------
    pattern : str
        random | random-binary | mura | ura | pinhole | sos | open | custom.
    tile : int, (int, int) or None
        Period T of the tiled pattern; ``None`` makes one untiled mask covering the sensor.
    transmission : float
        Target mean transmission of random patterns.
    shear : float
        ``s = d_l / d_a`` in [0, 1].
    mask_pitch, aperture_cell : float or None
        In sensor pixel pitches; see the module docstring.
    custom : tuple of tuples or None
        The user's tile for ``pattern='custom'`` (values in [0, 1]).
    """

    kind: ClassVar[str] = "mask"
    pattern: str = "random"
    tile: int | tuple | None = 11
    transmission: float = 0.5
    shear: float = 0.5
    mask_pitch: float | None = None
    aperture_cell: float | None = None
    custom: tuple | None = None

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "tile", _tile_tuple(self.tile, self.kind))
        if self.custom is not None:
            c = np.asarray(self.custom, np.float32)
            P.user_tile(c)
            object.__setattr__(self, "custom", tuple(tuple(float(v) for v in r) for r in c))
            object.__setattr__(self, "tile", c.shape if c.shape[0] != c.shape[1] else int(c.shape[0]))
        if not (0.0 <= self.shear <= 1.0):
            raise LfsimError(f"{self.kind}: shear s must lie in [0, 1], got {self.shear}")
        P.check_tau(self.transmission)
        if self.mask_pitch is not None and not self.mask_pitch > 0:
            raise LfsimError(f"{self.kind}: mask_pitch must be > 0, got {self.mask_pitch}")
        if self.shear == 1.0 and self.mask_pitch is None:
            object.__setattr__(self, "mask_pitch", 1.0)
        if self.aperture_cell is not None and not self.aperture_cell > 0:
            raise LfsimError(f"{self.kind}: aperture_cell must be > 0, got {self.aperture_cell}")
        if not (self.px_step <= MAX_FOOTPRINT and abs(self.view_shift) <= MAX_VIEW_SHIFT):
            raise LfsimError(f"{self.kind}: a pixel's footprint spans {self.px_step:.3g} mask pixels and a view step "
                             f"shifts it by {self.view_shift:.3g} (mask_pitch {self.mask_pitch}, aperture_cell "
                             f"{self.aperture_cell}); at most {MAX_FOOTPRINT} and {MAX_VIEW_SHIFT} are modelled")

    def label(self) -> str:
        base = self.pattern if self.kind == "mask" else self.kind
        return base + (f" x{self.shots}" if self.shots > 1 else "")

    @property
    def q(self) -> float:
        return self.mask_pitch if self.mask_pitch is not None else 1.0 - self.shear

    @property
    def px_step(self) -> float:
        return (1.0 - self.shear) / self.q

    @property
    def view_shift(self) -> float:
        if self.shear == 0:
            return 0.0
        if self.aperture_cell is None:  # s (q / s) / q, without forming q / s (it overflows for tiny s)
            return 1.0
        return self.shear * self.aperture_cell / self.q

    @property
    def aligned(self) -> bool:
        """True when the discrete model is an exact lookup: each pixel footprint is one whole
        mask pixel (``px_step = 1``) or a point (``px_step = 0``, mask in the aperture), and
        views shift by whole mask pixels."""
        step_ok = abs(self.px_step - 1) < 1e-9 or abs(self.px_step) < 1e-12
        return step_ok and abs(self.view_shift - round(self.view_shift)) < 1e-9

    def physical_layout(self, cam: dict) -> dict:
        delta = cam["aperture"] / cam["views"]
        pf, F = cam["footprint"], cam["focus"]
        out = {"aperture_cell_m": delta, "footprint_m": pf}
        s = float(self.shear)
        cell_px = (self.aperture_cell if self.aperture_cell is not None else self.q / s) if s > 0 else None
        p = delta / cell_px if cell_px else pf
        d_a = p * F / pf
        out.update({"shear": s, "pixel_pitch_m": p, "d_a_m": d_a, "d_l_m": s * d_a, "mask_pitch_m": self.q * p,
                    "px_step": (1 - s) * p / (self.q * p), "view_shift": s * delta / (self.q * p)})
        return out

    def mask_tile(self, k: int = 0, shape=None) -> np.ndarray:
        """The pattern used in shot ``k`` (the whole mask when untiled; needs ``shape``)."""
        rng = np.random.default_rng([self.seed, k])
        T = self.tile
        if T is None:
            if shape is None:
                raise LfsimError("untiled mask: give the light field shape")
            T = self._untiled_size(shape)
        tile = _pattern_tile(self.pattern, T, self.transmission, rng, self.custom)
        if k and self.pattern not in RANDOM_PATTERNS:
            # structured patterns: each further shot is the tile cyclically shifted
            Ty, Tx = tile.shape
            tile = np.roll(tile, (k * max(1, Ty // self.shots), k * max(1, Tx // self.shots)), axis=(0, 1))
        return tile

    def _coords(self, n_pix: int, n_views: int):
        cv = (n_views - 1) / 2
        ys = np.arange(n_pix) * self.px_step
        return [ys + self.view_shift * (v - cv) for v in range(n_views)]

    def _untiled_size(self, shape) -> tuple[int, int]:
        V, U, H, W = shape
        cy = np.concatenate(self._coords(H, V))
        cx = np.concatenate(self._coords(W, U))
        return (int(math.ceil(cy.max() + self.px_step)) - int(math.floor(cy.min())) + 1,
                int(math.ceil(cx.max() + self.px_step)) - int(math.floor(cx.min())) + 1)

    def sheared_masks(self, shape, k: int = 0) -> tuple[np.ndarray, tuple[int, int] | None]:
        """Per-view mask of shot ``k``: shape (V, U, H, W) in [0, 1], and its spatial period."""
        V, U, H, W = _check_shape(shape)
        tile = self.mask_tile(k, (V, U, H, W)).astype(np.float64)
        Ty, Tx = tile.shape
        wrap = self.tile is not None
        cys, cxs = self._coords(H, V), self._coords(W, U)
        oy = 0 if wrap else -int(math.floor(min(c.min() for c in cys)))
        ox = 0 if wrap else -int(math.floor(min(c.min() for c in cxs)))
        Ay = [_overlap_matrix(c, self.px_step, Ty, wrap, oy) for c in cys]
        Ax = [_overlap_matrix(c, self.px_step, Tx, wrap, ox) for c in cxs]
        M = np.empty((V, U, H, W), np.float32)
        for v in range(V):
            AF = Ay[v] @ tile
            for u in range(U):
                M[v, u] = AF @ Ax[u].T
        return M, self._period(Ty, Tx) if wrap else None

    def _period(self, Ty, Tx):
        if self.px_step < 1e-12:
            return (1, 1)
        py, px = Ty / self.px_step, Tx / self.px_step
        if abs(py - round(py)) < 1e-9 and abs(px - round(px)) < 1e-9:
            return (int(round(py)), int(round(px)))
        return None

    def _build_shot(self, shape, k):
        V, U = shape[:2]
        M, per = self.sheared_masks(shape, k)
        return PixelwiseOperator(M[None] / (V * U), per, self.label())


@dataclass(frozen=True)
class CodedAperture(CameraDesign):
    """A code in the aperture: one weight per view, the same at every pixel (Ashok & Neifeld
    2010; Liang et al. 2008).  Each shot uses a different code."""

    kind: ClassVar[str] = "coded-aperture"
    transmission: float = 0.5
    binary: bool = True
    codes: tuple | None = None  # (shots, V, U) explicit codes in [0, 1]

    def __post_init__(self):
        super().__post_init__()
        P.check_tau(self.transmission)
        if self.codes is not None:
            c = np.asarray(self.codes, np.float32)
            if c.ndim != 3 or c.shape[0] != self.shots:
                raise LfsimError(f"coded-aperture: codes must have shape (shots, V, U), got {c.shape}")
            for k, ck in enumerate(c):   # every shot lets light through (a shot of zeros records nothing)
                P.user_tile(ck, f"coded-aperture: the code of shot {k}")
            object.__setattr__(self, "codes", tuple(tuple(tuple(float(x) for x in r) for r in s) for s in c))

    def code(self, V: int, U: int, k: int) -> np.ndarray:
        if self.codes is not None:
            c = np.asarray(self.codes[k], np.float32)
            if c.shape != (V, U):
                raise LfsimError(f"coded-aperture: codes are {c.shape} but the light field has {V}x{U} views (the "
                                 f"codes are for {c.shape[0]}x{c.shape[1]} views: aperture codes hold one weight per "
                                 "view of the grid they were made for)")
            return c
        rng = np.random.default_rng([self.seed, k, 7])
        gen = P.random_binary if self.binary else P.random_uniform
        return gen((V, U), self.transmission, rng)

    def _build_shot(self, shape, k):
        V, U, H, W = shape
        a = self.code(V, U, k)
        w = np.broadcast_to(a[:, :, None, None] / (V * U), (V, U, H, W))
        return PixelwiseOperator(w[None], (1, 1), self.label())


@dataclass(frozen=True)
class Lenslet(CameraDesign):
    """Lenslet array with V x U pixels under each lenslet (Ng et al. 2005).

    Each sensor pixel records one ray: pixel (y, x) under its lenslet at offset
    ``(a, b) = (y mod V, x mod U)`` sees view ``(V-1-a, U-1-b)`` (the lenslet inverts) at its
    own position.  The capture is a pure re-indexing of the light field sampled on the
    lenslet grid (a "view mosaic"); :meth:`decode` undoes it.  All light arrives (tau = 1).
    Patches aligned or not, each pixel sees only its own position, so the model is
    pixelwise with period (V, U).
    """

    kind: ClassVar[str] = "lenslet"

    def __post_init__(self):
        super().__post_init__()
        if self.shots != 1:
            raise LfsimError("lenslet: a lenslet camera takes one shot")

    def onehot(self, shape) -> np.ndarray:
        V, U, H, W = shape
        w = np.zeros((V, U, H, W), np.float32)
        ys, xs = np.arange(H), np.arange(W)
        vy = V - 1 - ys % V
        ux = U - 1 - xs % U
        w[vy[:, None], ux[None, :], ys[:, None], xs[None, :]] = 1
        return w

    def _build_shot(self, shape, k):
        return PixelwiseOperator(self.onehot(shape)[None], (shape[0], shape[1]), self.label())

    @staticmethod
    def decode(image: np.ndarray, V: int, U: int) -> np.ndarray:
        """Sensor image (H, W[, C]) -> low-resolution light field (V, U, H//V, W//U[, C])."""
        img = np.asarray(image)
        squeeze = img.ndim == 2
        if squeeze:
            img = img[..., None]
        H, W = img.shape[:2]
        h, w = H // V, W // U
        if h == 0 or w == 0:
            raise LfsimError(f"lenslet decode: a {W}x{H} image holds no full {U}x{V} lenslet")
        t = img[:h * V, :w * U].reshape(h, V, w, U, -1).transpose(1, 3, 0, 2, 4)[::-1, ::-1]
        t = np.ascontiguousarray(t)
        return t[..., 0] if squeeze else t


@dataclass(frozen=True)
class CodedLenslet(Lenslet):
    """Lenslet array whose pixels (rays) are attenuated by a random code (Ashok & Neifeld 2010)."""

    kind: ClassVar[str] = "coded-lenslet"
    transmission: float = 0.5
    tile: int = 11

    def __post_init__(self):
        super().__post_init__()
        P.check_tau(self.transmission)

    def _build_shot(self, shape, k):
        V, U, H, W = shape
        code = P.random_binary(self.tile, self.transmission, np.random.default_rng([self.seed, k, 3]))
        f = np.tile(code, (H // self.tile + 1, W // self.tile + 1))[:H, :W]
        per = (int(np.lcm(V, self.tile)), int(np.lcm(U, self.tile)))
        return PixelwiseOperator((self.onehot(shape) * f)[None], per, self.label())


@dataclass(frozen=True)
class DualLayer(MaskAtOffset):
    """Coded aperture combined with a coded mask at an offset (Xu & Lam 2012)."""

    kind: ClassVar[str] = "dual-layer"
    pattern: str = "random-binary"
    aperture_transmission: float = 0.5
    aperture_codes: tuple | None = None  # (shots, V, U)

    def __post_init__(self):
        super().__post_init__()
        P.check_tau(self.aperture_transmission)
        if self.aperture_codes is not None:   # judged now (shape, values, light in every shot), not at build
            object.__setattr__(self, "aperture_codes", self.aperture().codes)

    def aperture(self) -> CodedAperture:
        return CodedAperture(shots=self.shots, seed=self.seed + 1000, transmission=self.aperture_transmission,
                             codes=self.aperture_codes)

    def _build_shot(self, shape, k):
        V, U = shape[:2]
        M, per = self.sheared_masks(shape, k)
        a = self.aperture().code(V, U, k)
        return PixelwiseOperator((M * a[:, :, None, None])[None] / (V * U), per, self.label())


@dataclass(frozen=True)
class IdealPerView(CameraDesign):
    """The reference ceiling: an independent random code for every pixel *and* every view,
    ``phi_j(x) = c_j(x mod T) / (V U)`` with ``c`` i.i.d. uniform of mean ``transmission``.

    No single attenuating layer can make it (a mask at an offset ties the views' codes together:
    view ``j`` sees the same mask shifted by ``s r_j``); it is what a physically unconstrained
    per-ray modulator offers, and what learned end-to-end methods such as the deep unrolling of
    Le Guludec and Guillemot (2022) assume.  Beside the ``random`` mask it shows what the
    shifted-mask constraint costs.  Tiled with period ``T x T`` (each shot its own codes), so a
    reconstruction meets ``T x T`` distinct patch matrices, like a tiled mask's.  Simulated
    only: it has no physical layout to render."""

    kind: ClassVar[str] = "ideal-per-view"
    transmission: float = 0.5
    tile: int = 11

    def __post_init__(self):
        super().__post_init__()
        P.check_tau(self.transmission)
        if int(self.tile) != self.tile or self.tile < 1:
            raise LfsimError(f"{self.kind}: tile must be a positive integer, got {self.tile}")

    #: no layer of real optics codes each view independently: simulated only
    physical = False

    def physical_layout(self, cam: dict) -> dict:
        raise LfsimError(f"{self.kind}: a per-ray code has no physical layout (one attenuating layer cannot "
                         "code each view independently); simulate it with 'lfsim capture'")

    def _build_shot(self, shape, k):
        V, U, H, W = shape
        T = int(self.tile)
        code = P.random_uniform((V * U * T, T), self.transmission, np.random.default_rng([self.seed, k, 11]))
        code = code.reshape(V, U, T, T)
        w = np.tile(code, (1, 1, H // T + 1, W // T + 1))[:, :, :H, :W] / (V * U)
        return PixelwiseOperator(np.ascontiguousarray(w, np.float32)[None], (T, T),
                                 self.label())


@dataclass(frozen=True)
class MaskPerShot(CameraDesign):
    """Masks at an offset with one given tile per shot (e.g. tiles optimised jointly for
    several shots, ``lfsim optimise-mask --shots N``): shot ``k`` is :class:`MaskAtOffset` with
    ``tiles[k]``; the number of shots is the number of tiles."""

    kind: ClassVar[str] = "mask-per-shot"
    tiles: tuple = ()
    shear: float = 0.5

    def __post_init__(self):
        tiles = tuple(tuple(tuple(float(v) for v in r) for r in P.user_tile(t)) for t in self.tiles)
        if not tiles:
            raise LfsimError(f"{self.kind}: needs at least one tile")
        object.__setattr__(self, "tiles", tiles)
        if self.shots not in (1, len(tiles)):
            raise LfsimError(f"{self.kind}: {len(tiles)} tile(s), one per shot, but shots = {self.shots}")
        object.__setattr__(self, "shots", len(tiles))
        super().__post_init__()
        if not (0.0 <= self.shear <= 1.0):
            raise LfsimError(f"{self.kind}: shear s must lie in [0, 1], got {self.shear}")

    def _build_shot(self, shape, k):
        return MaskAtOffset(pattern="custom", custom=self.tiles[k], shear=self.shear).build(shape)

    def label(self) -> str:
        return f"optimised x{self.shots}"


KINDS = {c.kind: c for c in (MaskAtOffset, CodedAperture, Lenslet, CodedLenslet, DualLayer, IdealPerView, MaskPerShot)}

#: one default instance per design name (the paper's Fig. 8 and the broadband codes of Fig. 6)
CATALOGUE: dict[str, CameraDesign] = {
    "open": MaskAtOffset(pattern="open", tile=1),
    "random": MaskAtOffset(pattern="random", tile=11, transmission=0.5),
    "random-binary": MaskAtOffset(pattern="random-binary", tile=11, transmission=0.5),
    "mura": MaskAtOffset(pattern="mura", tile=11),
    "ura": MaskAtOffset(pattern="ura", tile=(5, 7)),
    "pinhole": MaskAtOffset(pattern="pinhole", tile=5),
    "sos": MaskAtOffset(pattern="sos", tile=11),
    "coded-aperture": CodedAperture(),
    "lenslet": Lenslet(),
    "coded-lenslet": CodedLenslet(),
    "dual-layer": DualLayer(),
    "ideal-per-view": IdealPerView(),
}

DESCRIPTIONS = {
    "open": "conventional camera (open mask): the mean of the views",
    "random": "mask at offset, i.i.d. uniform random tile (T=11)",
    "random-binary": "mask at offset, binary random tile (T=11)",
    "mura": "mask at offset, MURA broadband tile (T=11)",
    "ura": "mask at offset, URA broadband tile (5x7)",
    "pinhole": "mask at offset, pinhole array (spacing 5)",
    "sos": "mask at offset, sum-of-sinusoids tile (T=11)",
    "coded-aperture": "random binary code in the aperture",
    "lenslet": "lenslet array, p_v x p_v pixels per lenslet",
    "coded-lenslet": "lenslet array with randomly coded pixels",
    "dual-layer": "coded aperture x random mask at offset (Xu & Lam 2012)",
    "ideal-per-view": "reference ceiling: independent random code per pixel and view (no physical layout)",
    "optimised": "mask at offset with an optimised tile (needs --mask mask.npz)",
    "custom": "mask at offset with a user tile (needs --mask FILE)",
}


def design_names() -> list[str]:
    return list(CATALOGUE) + ["optimised", "custom"]


def get_design(name: str, mask_tile: np.ndarray | None = None, **overrides) -> CameraDesign:
    """The catalogue design ``name`` with ``overrides`` applied (unknown names are an error).

    ``optimised`` and ``custom`` need ``mask_tile`` (a 2D array in [0, 1])."""
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if name in ("optimised", "custom"):
        if mask_tile is None:
            raise LfsimError(f"design {name!r} needs a mask tile (capture and evaluate take --mask mask.npz)")
        d: CameraDesign = MaskAtOffset(pattern="custom", custom=np.asarray(mask_tile).tolist())
    elif name in CATALOGUE:
        d = CATALOGUE[name]
    else:
        raise LfsimError(f"unknown design {name!r}; known: {', '.join(design_names())}")
    fields = {f.name for f in dataclasses.fields(d)}
    bad = set(overrides) - fields
    if bad:
        raise LfsimError(f"design {name!r} has no parameter(s) {sorted(bad)}; it has {sorted(fields)}")
    pattern = getattr(d, "pattern", None)
    if "transmission" in overrides and pattern is not None and pattern not in RANDOM_PATTERNS:
        raise LfsimError(f"design {name!r}: its {pattern} pattern has a fixed transmission; a transmission "
                         f"(--tau) applies to {', '.join(RANDOM_PATTERNS)} patterns")
    if "tile" in overrides and pattern in ("open", "custom"):
        raise LfsimError(f"design {name!r} has no tile to set" if pattern == "open"
                         else f"design {name!r}: the tile comes from the mask file")
    return dataclasses.replace(d, **overrides) if overrides else d



def design_from_dict(d: dict) -> CameraDesign:
    d = dict(d)
    kind = d.pop("kind", None)
    if kind not in KINDS:
        raise LfsimError(f"unknown design kind {kind!r}; known: {sorted(KINDS)}")
    cls = KINDS[kind]
    fields = {f.name for f in dataclasses.fields(cls)}
    bad = set(d) - fields
    if bad:
        raise LfsimError(f"design {kind!r}: unknown field(s) {sorted(bad)}")
    for key in ("custom", "codes", "aperture_codes", "tiles"):
        if d.get(key) is not None:
            d[key] = np.asarray(d[key]).tolist()
    return cls(**d)
