"""Optimised modulation codes (Marwah et al. 2013, Sec. 4.3, Eq. 8): the search.

Problem
-------
For a dictionary ``D`` (atoms as columns) and a code model whose patch matrices ``Phi_k(f)``
depend on free codes ``f`` (a mask tile, the tiles of several shots, aperture codes, or the
code pair of a dual-layer camera), solve::

    minimise    J(f) = mean_k mu_k(f),   mu_k = || I - G_k^T G_k ||_F,   G_k = Phi_k(f) D, unit columns
    subject to  0 <= f_i <= 1  and  mean(f_b) >= tau_b   for every code block b

where ``k`` runs over the distinct patch positions of the tiled design (``Py x Px`` of them
for a mask of period ``(Py, Px)``; one for a coded aperture).

The parts, one job each: the feasible set and its exact projection
(:mod:`lfsim.design.projection`), codes -> patch weights (:mod:`lfsim.design.codes`), the
objective and its analytic gradient (:mod:`lfsim.design.objective`; the task-driven
alternative in :mod:`lfsim.design.task`), the mask file (:mod:`lfsim.design.maskfile`), and
here the search.

Algorithm
---------
Spectral projected gradient (Barzilai-Borwein steps, Armijo backtracking along the
projection arc; Birgin, Martinez & Raydan 2000), seeded restarts, optional binarisation
(keep the largest ``ceil(tau N)`` values of each block, then greedy gradient-guided swaps)
with ``mu`` reported before and after.  Every iterate is projected, so the constraints hold
exactly after every step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import LfsimError
from ..optics.designs import CameraDesign
from ..optics.pixelwise import PixelwiseOperator
from .codes import CodeModel, aperture_model, dual_layer_model, mask_model
from .maskfile import save_mask
from .objective import CoherenceObjective
from .projection import check_feasible_tau


#: the most restarts a search takes (each one a full search, recorded in the result)
MAX_RESTARTS = 10000


@dataclass(frozen=True)
class SearchSettings:
    """How :func:`optimise_codes` searches, validated at construction.

    ``restarts`` seeded random starts (``numpy.random.default_rng([seed, r])``, the best is
    kept); at most ``max_iter`` iterations per restart, stopped after three in a row whose
    relative decrease of the objective is below ``rel_tol``; ``time_limit`` seconds bound the
    whole search (the restart running then stops there, and no further one starts);
    ``binary``: binarise the result (a printable mask) with up to ``swaps`` greedy swaps.
    ``zero_columns`` and ``dtype`` configure the default objective
    (:class:`~lfsim.design.objective.CoherenceObjective`).
    """

    restarts: int = 1
    seed: int = 0
    max_iter: int = 200
    rel_tol: float = 1e-5
    binary: bool = False
    swaps: int = 200
    time_limit: float | None = None
    zero_columns: str = "error"
    dtype: object = np.float64

    def __post_init__(self):
        for name, lo in (("restarts", 1), ("max_iter", 0), ("swaps", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise LfsimError(f"{name} must be an integer >= {lo}, got {v!r}")
        if self.restarts > MAX_RESTARTS:
            raise LfsimError(f"restarts must be at most {MAX_RESTARTS} (each is a full search; the best is kept), "
                             f"got {self.restarts}")
        if not (isinstance(self.rel_tol, (int, float)) and math.isfinite(self.rel_tol) and self.rel_tol >= 0):
            raise LfsimError(f"rel_tol must be a finite number >= 0, got {self.rel_tol!r}")
        if self.time_limit is not None and not (math.isfinite(float(self.time_limit)) and self.time_limit > 0):
            raise LfsimError(f"time_limit must be a positive number of seconds, got {self.time_limit!r}")
        if self.zero_columns not in ("error", "drop"):
            raise LfsimError(f"zero_columns must be 'error' or 'drop', got {self.zero_columns!r}")

    @classmethod
    def of(cls, settings: "SearchSettings | None", overrides: dict) -> "SearchSettings":
        """``settings`` (default: the defaults) with ``overrides`` by name; a name that is not a
        setting is refused."""
        names = {f.name for f in fields(cls)}
        bad = sorted(set(overrides) - names)
        if bad:
            raise LfsimError(f"optimise: unknown setting(s) {', '.join(bad)}; the settings are {', '.join(sorted(names))}")
        base = settings if settings is not None else cls()
        return cls(**{**{n: getattr(base, n) for n in names}, **overrides})


@dataclass
class OptimisationResult:
    """Codes found by :func:`optimise_codes` and how they were found.

    ``codes`` maps block names (``tile``, ``tile_0``..., ``aperture``...) to arrays in [0, 1];
    ``objective`` names what was minimised (``"mu"``, the mean coherence over the patch
    positions, Eq. 8; or another objective's :attr:`~lfsim.design.objective.Objective.name`,
    e.g. ``"task-mse"``); ``value`` is its value at the final codes, ``value_continuous``
    before binarisation, ``value_initial`` at the best restart's start; :attr:`mu` is
    ``value`` where the objective is the coherence (an error otherwise).
    ``history`` has one row per iteration of the best restart: iteration, value, step, seconds.
    """

    kind: str
    codes: dict
    tau: dict
    objective: str
    value: float
    value_initial: float
    value_continuous: float
    binary: bool
    history: list = field(default_factory=list)
    restarts: list = field(default_factory=list)
    seconds: float = 0.0
    note: str = ""
    provenance: dict = field(default_factory=dict)
    model: CodeModel | None = None

    @property
    def mu(self) -> float:
        """The mean coherence of the final codes (only when that is what was minimised)."""
        if self.objective != "mu":
            raise LfsimError(f"these codes minimised {self.objective!r}, not mu: read .value")
        return self.value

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
        return {"kind": self.kind, "objective": self.objective, "value": self.value,
                "value_initial": self.value_initial, "value_continuous": self.value_continuous,
                "binary": self.binary, "tau": self.tau, "transmission": self.transmission(),
                "iterations": len(self.history) - 1 if self.history else 0, "seconds": self.seconds,
                "restarts": self.restarts, "note": self.note}

    def save(self, path: str, force: bool = False, inputs=()) -> str:
        """Write the mask file (:func:`lfsim.design.maskfile.save_mask`)."""
        return save_mask(self, path, force=force, inputs=inputs)


def _inner(a, b):
    return float(sum(np.vdot(x, y) for x, y in zip(a, b)))


def _spg(obj: CoherenceObjective, x0, max_iter, tol, log, time_limit, t_start):
    """Spectral projected gradient with Armijo backtracking; every iterate is feasible."""
    model = obj.model
    x = model.project(x0)
    J, g = obj.value_and_grad(x)
    t0 = time.perf_counter()
    hist = [{"iteration": 0, "value": J, "step": 0.0, "seconds": 0.0}]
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
        hist.append({"iteration": it, "value": J, "step": lam * dnorm, "seconds": time.perf_counter() - t0})
        if log and (it % 10 == 0 or it == 1):
            log(f"  iter {it:4d}  {obj.name} {J:.5f}  step {lam * dnorm:.2e}")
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
    and one closed pixel, guided by the gradient, while the objective decreases.

    Returns (codes, the objective after thresholding, after the swaps)."""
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
        log(f"  binarised: {obj.name} {J0:.5f} after thresholding, {J:.5f} after swaps")
    return out, J0, J


def optimise_codes(model: CodeModel, D: np.ndarray, settings: SearchSettings | None = None, *,
                   init: list | None = None, objective=None, provenance: dict | None = None, log=None,
                   **overrides) -> OptimisationResult:
    """Minimise the mean ``mu`` of a code model's patch matrices over its codes (Eq. 8).

    Parameters
    ----------
    model : CodeModel
        From :func:`mask_model`, :func:`aperture_model` or :func:`dual_layer_model`.
    D : ndarray of shape (n, d)
        Dictionary atoms as columns.
    settings : SearchSettings, optional
        How to search (restarts, iterations, binarisation, ...); ``overrides`` replace its
        fields by name (``optimise_codes(model, D, restarts=3, binary=True)``).
    init : list of arrays, optional
        A start used as restart 0 (e.g. a random-binary tile), projected first.
    objective : object, optional
        Another differentiable objective of the same model (``value(codes)``,
        ``value_and_grad(codes)``, attribute ``model``), e.g.
        :class:`lfsim.design.task.RidgeTaskObjective`; ``D`` is then unused and the result's
        ``objective`` names it.

    Returns
    -------
    OptimisationResult
    """
    st = SearchSettings.of(settings, overrides)
    t_all = time.perf_counter()
    obj = objective if objective is not None else CoherenceObjective(model, D, zero_columns=st.zero_columns,
                                                                      dtype=st.dtype)
    if obj.model is not model:
        raise LfsimError("optimise_codes: the objective belongs to another code model")
    taus = {b.name: b.tau for b in model.blocks}
    if all(b.tau >= 1.0 for b in model.blocks):
        ones = [np.ones(b.shape) for b in model.blocks]
        J = obj.value(ones)
        return OptimisationResult(model.kind, {b.name: o for b, o in zip(model.blocks, ones)}, taus, obj.name,
                                  J, J, J, st.binary, [{"iteration": 0, "value": J, "step": 0.0, "seconds": 0.0}],
                                  [], time.perf_counter() - t_all,
                                  note=f"tau = 1 admits only the open mask: no coding is possible; {obj.name} of "
                                       f"the open mask is {J:.4f}", provenance=provenance or {}, model=model)
    best = None
    runs = []
    for r in range(st.restarts):
        rng = np.random.default_rng([st.seed, r])
        x0 = model.project([np.asarray(c, np.float64) for c in init]) if (init is not None and r == 0) \
            else model.random_codes(rng)
        J0 = obj.value(x0)
        t0 = time.perf_counter()
        x, J, hist = _spg(obj, x0, st.max_iter, st.rel_tol, log, st.time_limit, t_all)
        runs.append({"restart": r, "value_initial": J0, "value": J, "iterations": len(hist) - 1,
                     "seconds": time.perf_counter() - t0})
        if log:
            log(f"restart {r}: {obj.name} {J0:.5f} -> {J:.5f} in {len(hist) - 1} iterations, {time.perf_counter() - t0:.1f} s")
        if best is None or J < best[1]:
            best = (x, J, hist, J0)
        if st.time_limit is not None and time.perf_counter() - t_all > st.time_limit:
            if log and r + 1 < st.restarts:
                log(f"time limit of {st.time_limit:g} s reached after {r + 1} of {st.restarts} restarts")
            break
    x, J, hist, J0 = best
    Jc = J
    note = ""
    if st.binary:
        x, Jt, J = binarise(obj, x, swaps=st.swaps, log=log)
        note = f"binarised: {obj.name} {Jc:.5f} (continuous) -> {Jt:.5f} (thresholded) -> {J:.5f} (after swaps)"
    codes = {b.name: np.asarray(c, np.float64) for b, c in zip(model.blocks, x)}
    return OptimisationResult(model.kind, codes, taus, obj.name, float(J), float(J0), float(Jc), st.binary, hist, runs,
                              time.perf_counter() - t_all, note, provenance or {}, model)


def optimise_mask(D: np.ndarray, patch_shape, *, tau: float = 0.5, tile=11, shots: int = 1, positions="all",
                  **kw) -> OptimisationResult:
    """Optimise the tile(s) of a mask at an offset for dictionary ``D`` (paper Eq. 8): one tile
    per shot of the catalogue's aligned mask (``kw``: the search, see :func:`optimise_codes`;
    other geometries or a tile shared by the shots: :func:`~lfsim.design.codes.mask_model`).

    Examples
    --------
    >>> from lfsim.atoms.bases import dct4
    >>> D = dct4((3, 3, 3, 3))
    >>> res = optimise_mask(D, (3, 3, 3, 3), tau=0.5, tile=3, max_iter=20)
    >>> bool(res.mu <= res.value_initial) and bool(res.tile.mean() >= 0.5)
    True
    """
    tau = check_feasible_tau(tau)
    model = mask_model(patch_shape, tile=tile, tau=tau, shots=shots, positions=positions, seed=kw.get("seed", 0))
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
