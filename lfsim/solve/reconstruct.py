"""Reconstruction of a :class:`~lfsim.io.Capture`: one entry point, several methods.

:func:`reconstruct` takes a capture and a prior (a :class:`~lfsim.atoms.dictionary.Dictionary`
file holds atoms, training moments and the disparity-aware prior) and a ``method``:

* ``atoms`` - the paper's method, patchwise sparse coding over light field atoms (below);
* ``atoms+mean`` - the same, then held to the data in the view-mean direction
  (:func:`lfsim.solve.baselines.hold_view_mean`);
* ``sheared`` - the posterior mean under the sheared Gaussian scale mixture
  (:mod:`lfsim.solve.sheared`), with the dictionary's trained prior;
* ``sheared-capture`` - the same with a prior made from the capture alone (no training data);
* ``lmmse`` - the linear MMSE estimate with the dictionary's training moments
  (:mod:`lfsim.solve.lmmse`);
* ``no-angle`` - the baseline itself (the mask divided out, copied to every view).

Every method is a :class:`Reconstructor` subclass in :data:`REGISTRY`, configured and checked
when made (:func:`make_reconstructor`; its fields' defaults are *the* defaults, shared with the
command line through :data:`DEFAULTS`), and returns ``(LightField, report)``; the report names
the method and its times.  A new method is one subclass and one :func:`register` line.

The paper's method (Sec. 3.3)
-----------------------------

For every sensor patch ``y_b`` (all shots, one colour channel) at a stride, find sparse
codes ``x_b`` with ``y_b ~ Phi_b D x_b`` and take ``D x_b`` as the 4D patch estimate; the
overlapping estimates are merged by the median (the paper's choice) or the mean.

* Patches with equal patch keys share ``Phi_b`` (a tiled mask has T x T of them): their
  effective dictionary ``A = Phi D`` is built once and all of them are coded in one batch.
  Untiled or calibrated operators (every ``Phi_b`` distinct) use
  :class:`~lfsim.sparse.ops.PixelwiseBatch`, still one GEMM per iteration per batch.
* Each ``y_b`` is divided by its norm before the solve (and the codes multiplied back), so
  ``tol`` (greedy solvers) is a *relative* residual ``||y - A x|| / ||y||`` and ``lam`` is relative to the
  patch's own scale.
* Flat patches (``y`` proportional to ``Phi 1`` within ``flat_tol``) are solved in closed
  form as a constant light field patch; dark patches (``max|y| <= dark_level``) are zero.
  Both are counted and skip the sparse solve.
* The grid is cut into tiles of grid rows; tiles are solved independently, in-process or
  as Dask tasks (local threads, or a ``dask.distributed`` scheduler address), with the
  same tiles either way, so both paths give the same result.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np
from threadpoolctl import threadpool_limits
import scipy.sparse as sp

from .. import _kernels
from ..atoms.dictionary import Dictionary
from ..atoms.patches import PatchGrid, SensorPatches, merge_mean, merge_median
from ..errors import LfsimError
from ..sparse.ops import KeyedMatrices, PixelwiseBatch, SharedMatrix
from ..sparse.coders import GREEDY, L1, METHODS, RESIDUAL_STOP, SolveStats, sparse_code
from ..io.capture import Capture
from ..lightfield import Geometry, LightField
from .baselines import hold_view_mean, no_angle
from .lmmse import lmmse_reconstruct
from .sheared import SETTINGS, ShearedSettings, reconstruct_sheared
from .tasks import compute

MERGES = ("median", "mean")


@dataclass
class _Problem:
    """Everything a tile solve needs (shared by all tiles)."""

    weights: np.ndarray      # (S, V, U, H, W)
    period: tuple | None
    D: np.ndarray            # (n, d)
    p: int
    grid: PatchGrid
    solver: str
    sparsity: int
    lam: float | None
    tol: float
    flat_tol: float
    dark_level: float
    batch: int
    max_iter: int
    shared_ops: dict | None = None   # key -> index into mats / tvecs (tiled operators)
    mats: list | None = None
    tvecs: list | None = None

    @property
    def S(self):
        return self.weights.shape[0]

    @property
    def VU(self):
        return self.weights.shape[1] * self.weights.shape[2]

    def key(self, y: int, x: int):
        if self.period is None:
            return None
        return (int(y) % self.period[0], int(x) % self.period[1])

    def patch_w(self, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """(B, S, P, VU) ray weights of the patches at (ys, xs)."""
        p = self.p
        ar = np.arange(p)
        iy = ys[:, None, None] + ar[None, :, None]
        ix = xs[:, None, None] + ar[None, None, :]
        w = self.weights[:, :, :, iy, ix]  # (S, V, U, B, p, p)
        S, V, U = w.shape[:3]
        return np.ascontiguousarray(w.transpose(3, 0, 4, 5, 1, 2)).reshape(len(ys), S, p * p, V * U)

    def shared_op(self, key, y, x) -> int:
        """Index of the shared effective dictionary of ``key`` (built on first use)."""
        if key not in self.shared_ops:
            w = self.patch_w(np.array([y]), np.array([x]))[0]  # (S, P, VU)
            Dr = self.D.reshape(self.p * self.p, self.VU, -1)
            A = np.einsum("spa,pad->spd", w, Dr, optimize=True).reshape(self.S * self.p * self.p, -1)
            self.shared_ops[key] = len(self.mats)
            self.mats.append(SharedMatrix(A))
            self.tvecs.append(w.sum(-1).reshape(-1))
        return self.shared_ops[key]


def _closed_form(pb: _Problem, Yg: np.ndarray, t: np.ndarray):
    """Flat values (NaN = not flat) and kinds (0 solve, 1 flat, 2 dark) of rows ``Yg`` (B, m)."""
    B = Yg.shape[0]
    flat = np.full(B, np.nan, np.float32)
    kind = np.zeros(B, np.int8)
    Y64 = Yg.astype(np.float64)
    yn = np.linalg.norm(Y64, axis=1)
    dark = np.abs(Yg).max(axis=1) <= pb.dark_level if B else np.zeros(0, bool)
    tt = t.astype(np.float64)
    tn2 = np.einsum("bm,bm->b", tt, tt)
    c = np.einsum("bm,bm->b", tt, Y64) / np.where(tn2 > 0, tn2, 1.0)
    res = np.linalg.norm(Y64 - c[:, None] * tt, axis=1)
    isflat = ~dark & (tn2 > 0) & (c >= 0) & (res <= pb.flat_tol * yn)
    flat[dark] = 0.0
    kind[dark] = 2
    flat[isflat] = c[isflat]
    kind[isflat] = 1
    return flat, kind, yn


def _solve_rows(pb: _Problem, op, Yg: np.ndarray, yn: np.ndarray, solve: np.ndarray, B: int):
    """Sparse codes (CSR (B, d), original units) of rows ``solve`` of ``Yg``, and stats."""
    d = pb.D.shape[1]
    if solve.size == 0:
        return sp.csr_matrix((B, d), dtype=np.float32), None
    s_op = op.sub(solve)
    Ys = (Yg[solve] / yn[solve, None]).astype(np.float32)
    r = sparse_code(s_op, Ys, pb.solver, sparsity=pb.sparsity, lam=pb.lam, residual_tol=pb.tol, max_iter=pb.max_iter,
                    batch=pb.batch if pb.solver in ("omp", "ormp", "fista") else None)
    cs = r.codes.tocsr()
    cs = sp.csr_matrix((cs.data * np.repeat(yn[solve], np.diff(cs.indptr)).astype(np.float32),
                        (np.repeat(solve, np.diff(cs.indptr)), cs.indices)), shape=(B, d), dtype=np.float32)
    st = r.stats
    st.residual = st.residual * yn[solve]  # back to measurement units
    st.objective = st.objective * yn[solve] ** 2 if pb.solver in GREEDY else st.objective
    return cs, st


class ChannelCodes(NamedTuple):
    """One channel of a tile: the sparse codes of its patches (CSR, rows in grid order), the
    closed-form value of each flat patch (NaN where solved), the patch kind (0 solved, 1 flat,
    2 dark) and the solver's statistics."""

    codes: sp.csr_matrix
    flat: np.ndarray
    kind: np.ndarray
    stats: SolveStats


class TileResult(NamedTuple):
    """Grid rows ``[r0, r1)`` solved: one :class:`ChannelCodes` per colour channel, and the seconds taken."""

    r0: int
    r1: int
    channels: list
    seconds: float


def _solve_tile(pb: _Problem, images: np.ndarray, r0: int, r1: int) -> TileResult:
    """Solve grid rows [r0, r1) for every channel. ``images`` (S, H, W, C)."""
    t0 = time.perf_counter()
    grid = pb.grid
    xs = grid.xs
    nx = len(xs)
    rows = np.arange(r0, r1)
    Y = SensorPatches(images.shape[:3], grid.p, grid.stride).forward(images, rows=rows)  # (Nt, m, C)
    Nt, m, C = Y.shape
    py = np.repeat(grid.ys[rows], nx)
    px = np.tile(xs, len(rows))
    d = pb.D.shape[1]
    per_key = False
    if pb.period is not None:
        kid = np.array([pb.shared_ops[pb.key(y, x)] for y, x in zip(py, px)], np.int64)
        order = np.argsort(kid, kind="stable")
        cut = np.nonzero(np.diff(kid[order]))[0] + 1
        groups = np.split(order, cut)
        # large groups: one shared matrix per group (whole-group GEMMs); small ones: one keyed batch
        per_key = np.median([len(g) for g in groups]) >= 256
        chunks = groups if per_key else [order]
        order = np.concatenate(chunks)
    else:
        order = np.arange(Nt)
        chunks = [order[s:s + pb.batch] for s in range(0, Nt, pb.batch)]
    inv = np.empty(Nt, np.int64)
    inv[order] = np.arange(Nt)
    out = []
    ops = []
    for g in chunks:
        if pb.period is not None and per_key:
            k = int(kid[g[0]])
            ops.append((pb.mats[k], np.broadcast_to(pb.tvecs[k], (len(g), len(pb.tvecs[k])))))
        elif pb.period is not None:
            ops.append((KeyedMatrices(pb.mats, kid[g]), np.stack(pb.tvecs)[kid[g]]))
        else:
            w = pb.patch_w(py[g], px[g])
            ops.append((PixelwiseBatch(pb.D, w), w.sum(-1).reshape(len(g), -1)))
    for ch in range(C):
        parts, flats, kinds, stats = [], [], [], []
        for g, (op, t) in zip(chunks, ops):
            Yg = Y[g, :, ch]
            flat, kind, yn = _closed_form(pb, Yg, t)
            codes, st = _solve_rows(pb, op, Yg, yn, np.nonzero(kind == 0)[0], len(g))
            parts.append(codes)
            flats.append(flat)
            kinds.append(kind)
            stats.append(st)
        codes = (sp.vstack(parts).tocsr() if len(parts) > 1 else parts[0])[inv] if parts else \
            sp.csr_matrix((0, d), dtype=np.float32)
        out.append(ChannelCodes(codes, np.concatenate(flats)[inv], np.concatenate(kinds)[inv],
                                SolveStats.concat(stats, pb.solver)))
    return TileResult(r0, r1, out, time.perf_counter() - t0)


#: the L1 weight of the lasso solvers, relative to each patch's norm, when none is given
LAM = 0.02


def solver_lam(solver: str, lam: float | None) -> float | None:
    """``lam`` when given, else the solver's own: :data:`LAM` for the L1 solvers, None for the greedy ones;
    an L1 solver's is checked (:func:`check_lam`)."""
    lam = lam if lam is not None or solver in GREEDY else LAM
    if solver in L1:
        check_lam(solver, lam)
    return lam


def check_lam(solver: str, lam) -> None:
    """The L1 weight of ``solver``, relative to each patch's norm, must lie in [0, 1): each patch
    (and so ``|A^T y|`` over unit columns) has norm 1 when coded, so from ``lam = 1`` on every code
    is zero and the reconstruction would be a black light field."""
    if lam is None or not (isinstance(lam, (int, float, np.integer, np.floating)) and np.isfinite(lam) and lam >= 0):
        raise LfsimError(f"solver {solver!r} needs lam in [0, 1) (relative to each patch's norm), got {lam}")
    if lam >= 1:
        raise LfsimError(f"solver {solver!r}: lam {lam:g} is relative to each patch's norm: from 1 on every code is "
                         f"zero and the light field would be black; give lam below 1 (default {LAM})")


def _check_settings(solver, sparsity, lam, tol, stride, merge):
    if solver not in METHODS:
        raise LfsimError(f"unknown solver {solver!r}; known: {', '.join(METHODS)}")
    if merge not in MERGES:
        raise LfsimError(f"unknown merge {merge!r}; known: {', '.join(MERGES)}")
    if int(stride) != stride or stride < 1:
        raise LfsimError(f"stride must be a positive integer, got {stride}")
    if solver in GREEDY and (int(sparsity) != sparsity or sparsity < 1):
        raise LfsimError(f"sparsity must be a positive integer, got {sparsity}")
    if solver in L1:
        check_lam(solver, lam)
    if not (np.isfinite(tol) and tol >= 0):
        raise LfsimError(f"tol must be finite and >= 0, got {tol}")
    if tol and solver not in RESIDUAL_STOP:
        raise LfsimError(f"tol (the relative residual at which a greedy solver stops) does not apply to solver "
                         f"{solver!r}; it applies to {', '.join(RESIDUAL_STOP)}")


#: patch stride of every method unless set (the one default all methods share)
STRIDE = 2
#: the sheared methods' own options: :class:`lfsim.solve.sheared.ShearedSettings` beyond the
#: settings every method has
_SHEARED_OPTIONS = SETTINGS - {"stride", "clip", "progress"}


def _finish(capture, method: str, stride: int, data: np.ndarray, clip: bool, t0: float, info: dict | None = None):
    """The report and light field of a one-pass method (everything but the atoms)."""
    info = info or {}
    data = np.ascontiguousarray(data, np.float32)
    if clip:  # radiance is non-negative (a linear estimate can undershoot); every method returns a fresh array
        np.maximum(data, 0.0, out=data)
    images = capture.images
    dt = time.perf_counter() - t0
    report = {"method": method, "stride": int(stride), "time_total_s": dt, "time_solve_s": dt, "time_merge_s": 0.0,
              "shots": int(images.shape[0]), "channels": int(images.shape[-1]),
              **{k: v for k, v in info.items() if k not in ("disparity", "positions", "p_parallax")}}
    if "disparity" in info:
        d = info["disparity"]
        if info.get("p_parallax") is not None:
            report["parallax_fraction"] = float((info["p_parallax"] > 0.5).mean())
        report["disparity_px_per_view"] = {"median": float(np.median(d)), "p2": float(np.percentile(d, 2)),
                                           "p98": float(np.percentile(d, 98))}
    geo = Geometry(source={"reconstruction": {"method": method, "stride": int(stride)},
                           "capture": capture.meta.get("source")})
    return LightField(data, geo, check=clip), report


def _check_views(dictionary, op):
    if dictionary is not None and dictionary.views != tuple(op.ishape[:2]):
        raise LfsimError(f"reconstruct: dictionary has {dictionary.views[0]}x{dictionary.views[1]} views, "
                         f"the capture {op.ishape[0]}x{op.ishape[1]}")


@dataclass(frozen=True)
class Reconstructor:
    """One reconstruction method, configured at construction (its own options only, checked
    there); :meth:`reconstruct` maps a capture to ``(LightField, report)``.  Subclasses are
    registered by name in :data:`REGISTRY` (:func:`register`); their field defaults are *the*
    defaults, for the Python API and the command line alike."""

    dictionary: Dictionary | None = None
    stride: int = STRIDE
    clip: bool = True
    progress: bool = False

    #: does the method need a dictionary (atoms, training moments or a trained prior)?
    needs_dictionary = False
    name = ""

    def __post_init__(self):
        s = self.stride
        if not isinstance(s, (int, float, np.integer, np.floating)) or int(s) != s or s < 1:
            raise LfsimError(f"stride must be a positive integer, got {s}")
        object.__setattr__(self, "stride", int(s))
        if self.dictionary is not None and not isinstance(self.dictionary, Dictionary):
            raise LfsimError("reconstruct: expected a Dictionary")
        if self.needs_dictionary and self.dictionary is None:
            raise LfsimError(f"reconstruct: method {self.name!r} needs a dictionary ({self.needs_dictionary})")

    def reconstruct(self, capture) -> tuple[LightField, dict]:
        raise NotImplementedError


@dataclass(frozen=True)
class NoAngle(Reconstructor):
    """The baseline itself: the mask divided out, copied to every view."""

    name = "no-angle"

    def reconstruct(self, capture):
        t0 = time.perf_counter()
        return _finish(capture, self.name, self.stride, no_angle(capture.operator, np.asarray(capture.images, np.float32)),
                       self.clip, t0)


@dataclass(frozen=True)
class Lmmse(Reconstructor):
    """The linear MMSE estimate with the dictionary's training moments (:mod:`lfsim.solve.lmmse`)."""

    name = "lmmse"
    needs_dictionary = "its training moments"

    def reconstruct(self, capture):
        t0 = time.perf_counter()
        _check_views(self.dictionary, capture.operator)
        return _finish(capture, self.name, self.stride, lmmse_reconstruct(capture, self.dictionary, stride=self.stride,
                                                                          progress=self.progress),
                       self.clip, t0)


@dataclass(frozen=True)
class ShearedCapture(Reconstructor):
    """The posterior mean under the sheared Gaussian scale mixture (:mod:`lfsim.solve.sheared`)
    with a prior made from the capture alone; ``options`` are the fields of
    :class:`~lfsim.solve.sheared.ShearedSettings` (checked here, as ``settings``;
    ``moments=True`` takes the dictionary's training moments as one more class)."""

    options: dict = field(default_factory=dict)
    settings: ShearedSettings | None = field(default=None, init=False, repr=False, compare=False)  # from options
    name = "sheared-capture"

    def __post_init__(self):
        super().__post_init__()
        bad = set(self.options) - _SHEARED_OPTIONS
        if bad:
            raise LfsimError(f"reconstruct: method {self.name!r} takes no option(s) {', '.join(sorted(bad))}")
        opts = dict(self.options)
        if opts.get("moments") is True:  # the dictionary's training moments as one more class (opt-in)
            if self.dictionary is None or self.dictionary.moments is None:
                raise LfsimError("reconstruct: moments=True needs a dictionary file with training moments")
            opts.update(moments=self.dictionary.second_moments()[0], moments_patch=self.dictionary.p)
        object.__setattr__(self, "settings", ShearedSettings(stride=self.stride, clip=self.clip,
                                                             progress=self.progress, **opts))  # checked here

    def prior(self):
        return None

    def reconstruct(self, capture):
        t0 = time.perf_counter()
        _check_views(self.dictionary if self.name == "sheared" else None, capture.operator)
        prior = self.prior()
        if self.progress:
            print(f"  sheared Gaussian scale mixture, stride {self.stride}, prior "
                  f"{'from the capture' if prior is None else 'trained'}"
                  f"{' + the training moments as a class' if self.settings.moments is not None else ''}", flush=True)
        data, info = reconstruct_sheared(capture, prior, self.settings)
        return _finish(capture, self.name, self.stride, data, self.clip, t0, info)


@dataclass(frozen=True)
class Sheared(ShearedCapture):
    """:class:`ShearedCapture` with the dictionary file's trained sheared prior."""

    name = "sheared"
    needs_dictionary = "a file with a sheared prior: lfsim learn writes one; 'sheared-capture' needs none"

    def __post_init__(self):
        super().__post_init__()
        if self.dictionary.sheared is None:
            raise LfsimError("reconstruct: method 'sheared' needs a dictionary file with a sheared prior "
                             "(lfsim learn writes one); 'sheared-capture' needs none")

    def prior(self):
        return self.dictionary.sheared


@dataclass(frozen=True)
class Atoms(Reconstructor):
    """The paper's method: patchwise sparse coding over light field atoms (module docstring).

    ``solver`` one of :data:`lfsim.sparse.METHODS`; ``sparsity`` atoms per patch (greedy
    solvers); ``lam`` the L1 weight of the lasso solvers relative to each patch's norm; ``tol``
    the relative residual ``||y - A x|| / ||y||`` at which the greedy solvers stop; ``merge`` 'median' or 'mean';
    ``flat_tol``, ``dark_level`` the closed-form shortcuts (0 disables flat detection except for
    exactly flat patches); ``tile_patches`` patches per tile (the unit of Dask parallelism);
    ``scheduler`` None (in-process), 'threads', 'sync', 'processes' or a ``dask.distributed``
    address -- results do not depend on it; ``batch`` patches per solver call; ``max_iter``
    FISTA iterations; ``hold_mean`` holds the estimate to the data in the view-mean direction
    (method ``atoms+mean``)."""

    solver: str = "omp"
    sparsity: int = 8
    lam: float | None = None
    tol: float = 0.0
    merge: str = "median"
    flat_tol: float = 1e-4
    dark_level: float = 0.0
    tile_patches: int | None = None
    scheduler: str | None = None
    batch: int = 1024
    max_iter: int = 300
    hold_mean: bool = False
    name = "atoms"
    needs_dictionary = "its atoms"

    def __post_init__(self):
        super().__post_init__()
        _check_settings(self.solver, self.sparsity, self.lam, self.tol, self.stride, self.merge)

    def reconstruct(self, capture):
        return _reconstruct_atoms(self, capture)


@dataclass(frozen=True)
class AtomsMean(Atoms):
    hold_mean: bool = True
    name = "atoms+mean"


#: reconstruction methods by name (see the module docstring); a new method is a
#: :class:`Reconstructor` subclass and one :func:`register` line
REGISTRY: dict[str, type] = {}


def register(cls: type) -> type:
    REGISTRY[cls.name] = cls
    return cls


for _cls in (Atoms, AtomsMean, Sheared, ShearedCapture, Lmmse, NoAngle):
    register(_cls)
RECONSTRUCTIONS = tuple(REGISTRY)
#: the best measured default of the Python API, ``lfsim reconstruct`` / ``evaluate`` and the demo
#: (README, "Parallax")
DEFAULT_METHOD = "sheared-capture"
_ATOMS = {f.name: f.default for f in fields(Atoms)}
#: the defaults, read from the reconstructors (shown by the command line's help)
DEFAULTS = {"method": DEFAULT_METHOD, "stride": STRIDE, **{k: _ATOMS[k] for k in ("solver", "sparsity", "merge")}}


def make_reconstructor(method: str = DEFAULT_METHOD, dictionary: Dictionary | None = None, **options) -> Reconstructor:
    """The configured reconstructor of ``method`` (:data:`REGISTRY`); options it does not take
    are refused by name."""
    if method not in REGISTRY:
        raise LfsimError(f"reconstruct: unknown method {method!r}; known: {', '.join(RECONSTRUCTIONS)}")
    cls = REGISTRY[method]
    names = {f.name for f in fields(cls)}
    if "options" in names:  # the sheared methods: everything beyond the common fields is theirs
        common = {f.name for f in fields(Reconstructor)} - {"dictionary"}
        return cls(dictionary=dictionary, options={k: v for k, v in options.items() if k not in common},
                   **{k: v for k, v in options.items() if k in common})
    bad = (set(options) - names) | ({"dictionary"} & set(options))
    if bad:
        raise LfsimError(f"reconstruct: method {method!r} takes no option(s) {', '.join(sorted(bad))}")
    return cls(dictionary=dictionary, **options)


def describe_settings(method: str, stride: int, solver: str | None = None, sparsity: int | None = None,
                      merge: str | None = None, lam: float | None = None) -> str:
    """The settings a reconstruction used, in words (printed by every command)."""
    if method.startswith("atoms"):
        how = f"{solver}" + (f" K = {sparsity}" if solver in GREEDY else f" lam = {lam}") + f", {merge} merge"
        return f"method {method} ({how}, stride {stride})"
    return f"method {method} (stride {stride})"


def reconstruct(capture, dictionary: Dictionary | None = None, *, method: str = DEFAULT_METHOD, **options):
    """Reconstruct the light field of a capture with ``method`` (one of :data:`RECONSTRUCTIONS`,
    default :data:`DEFAULT_METHOD`); returns ``(LightField, report)``.

    ``options`` are the method's own (its :class:`Reconstructor` fields: ``stride``, ``clip``,
    ``progress`` for all; :class:`Atoms` the sparse-coding settings; :class:`ShearedCapture`
    the fields of :class:`lfsim.solve.sheared.ShearedSettings`); any other is refused by name.
    ``dictionary`` holds atoms, training moments and a trained sheared prior, as the method
    needs (``sheared-capture`` and ``no-angle`` need none)."""
    if not isinstance(capture, Capture):
        raise LfsimError("reconstruct: expected a Capture")
    return make_reconstructor(method, dictionary, **options).reconstruct(capture)


def _reconstruct_atoms(cfg: Atoms, capture):
    """:class:`Atoms`' reconstruction (the module docstring)."""
    dictionary, solver, sparsity, lam, tol = cfg.dictionary, cfg.solver, cfg.sparsity, cfg.lam, cfg.tol
    stride, merge, scheduler, batch, tile_patches = cfg.stride, cfg.merge, cfg.scheduler, cfg.batch, cfg.tile_patches
    progress, clip, method = cfg.progress, cfg.clip, cfg.name
    op = capture.operator
    images = np.asarray(capture.images, np.float32)
    if not np.isfinite(images).all():
        raise LfsimError(f"reconstruct: capture contains {int((~np.isfinite(images)).sum())} NaN/Inf values")
    S, H, W, C = images.shape
    V, U = op.ishape[:2]
    p = dictionary.p
    if dictionary.views != (V, U):
        raise LfsimError(f"reconstruct: dictionary has {dictionary.views[0]}x{dictionary.views[1]} views, "
                         f"the capture {V}x{U}")
    if p > min(H, W):
        raise LfsimError(f"reconstruct: patch {p} larger than the {W}x{H} sensor")
    if solver in GREEDY and sparsity > min(dictionary.d, S * p * p):
        raise LfsimError(f"reconstruct: sparsity K = {sparsity} is more than a patch carries ({S * p * p} measurements, "
                         f"{dictionary.d} atoms): at most {min(dictionary.d, S * p * p)}")
    grid = PatchGrid(H, W, p, int(stride))
    D = dictionary.atoms
    pb = _Problem(op.weights, op.period, D, p, grid, solver, int(sparsity), None if lam is None else float(lam),
                  float(tol), float(cfg.flat_tol), float(cfg.dark_level), int(batch), int(cfg.max_iter), {}, [], [])
    ny, nx = grid.shape
    if tile_patches is None:  # at most 128k patches per tile, and at least 2 tiles per core for small jobs
        tile_patches = min(131072, max(256, grid.n_patches // (2 * (os.cpu_count() or 1))))
    tr = max(1, int(math.ceil(tile_patches / nx)))
    tiles = [(r, min(ny, r + tr)) for r in range(0, ny, tr)]
    t0 = time.perf_counter()
    if pb.period is not None:  # build the shared effective dictionaries once, before the tiles
        first = {}
        for y in grid.ys:
            for x in grid.xs:
                first.setdefault(pb.key(y, x), (int(y), int(x)))
        for k, (y, x) in first.items():
            pb.shared_op(k, y, x)
    t_setup = time.perf_counter() - t0
    # Small per-key batches make small GEMMs, for which multi-threaded BLAS only adds
    # synchronisation: then BLAS runs single-threaded and the tiles run in parallel threads.
    per_key = grid.n_patches / max(1, len(pb.shared_ops) if pb.period is not None else grid.n_patches / batch)
    small = per_key < 512 * len(tiles) and len(tiles) > 1

    with threadpool_limits(limits=1 if small else None, user_api="blas"):
        if scheduler is None:
            if small:
                from concurrent.futures import ThreadPoolExecutor
                with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as ex:
                    results = list(ex.map(lambda ab: _kernels.one_thread(_solve_tile, pb, images, ab[0], ab[1]),
                                          tiles))
            else:
                results = []
                for i, (a, b) in enumerate(tiles):
                    results.append(_solve_tile(pb, images, a, b))
                    if progress:
                        print(f"  tile {i + 1}/{len(tiles)}: grid rows {a}-{b - 1} in {results[-1].seconds:.1f} s",
                              flush=True)
        else:
            results = _run_dask(pb, images, tiles, scheduler)
    t_solve = time.perf_counter() - t0
    # merge, channel by channel
    t1 = time.perf_counter()
    DT = np.ascontiguousarray(D.T)
    data = np.empty((V, U, H, W, C), np.float32)
    counts = {"solved": 0, "flat": 0, "dark": 0}
    stats_all = []
    for ch in range(C):
        part = [r.channels[ch] for r in results]
        codes = sp.vstack([c.codes for c in part]).tocsr()
        flat = np.concatenate([c.flat for c in part])
        kind = np.concatenate([c.kind for c in part])
        stats_all.append(SolveStats.concat([c.stats for c in part], solver))
        for name, k in (("solved", 0), ("flat", 1), ("dark", 2)):
            counts[name] += int((kind == k).sum())

        def row_patches(i, codes=codes, flat=flat):
            sl = slice(i * nx, (i + 1) * nx)
            P = np.empty((nx, DT.shape[1]), np.float32)
            _kernels.csr_rows_dot(codes.indptr, codes.indices, codes.data, DT, i * nx, P)
            f = flat[sl]
            fm = ~np.isnan(f)
            if fm.any():
                P[fm] = f[fm, None]
            return P

        if merge == "median":
            est = merge_median(row_patches, grid, V, U)
        else:
            est = merge_mean(row_patches, grid, V, U)
        data[..., ch] = est
    bad = ~np.isfinite(data)
    if bad.any():  # cannot happen with finite inputs; never let NaN reach an output
        raise LfsimError(f"reconstruct: {int(bad.sum())} non-finite values produced (solver {solver})")
    if cfg.hold_mean:
        data = hold_view_mean(op, images, data)
    if clip:
        np.maximum(data, 0.0, out=data)
    t_merge = time.perf_counter() - t1
    st = SolveStats.concat(stats_all, solver)
    report = {
        "method": method, "solver": solver, "sparsity": int(sparsity) if solver in GREEDY else None, "lam": lam, "tol": tol,
        "stride": int(stride), "merge": merge, "patch": list(dictionary.patch_shape), "atoms": dictionary.d,
        "patches": int(grid.n_patches * C), "patches_per_channel": int(grid.n_patches), "channels": int(C),
        "shots": int(S), "distinct_patch_matrices": (len(pb.shared_ops) if pb.period is not None else int(grid.n_patches)),
        **counts, "tiles": len(tiles), "scheduler": scheduler or "in-process",
        "time_setup_s": t_setup, "time_solve_s": t_solve, "time_merge_s": t_merge,
        "time_total_s": t_solve + t_merge, "solve": st.summary(),
    }
    geo = Geometry(source={"reconstruction": {k: report[k] for k in ("solver", "stride", "merge", "patch", "atoms")},
                           "capture": capture.meta.get("source")})
    return LightField(data, geo, check=clip), report  # unclipped estimates may undershoot zero (finite: checked)


def _run_dask(pb: _Problem, images: np.ndarray, tiles, scheduler: str):
    import dask

    return compute([dask.delayed(_kernels.one_thread, pure=False)(_solve_tile, pb, images, a, b) for a, b in tiles],
                   scheduler)
