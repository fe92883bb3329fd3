"""Dictionary overcompleteness (paper Sec. 4.2, Fig. 5).

Dictionaries of 0.5x, 1x, 2x, 5x and 10x overcompleteness are learned from real training
light fields, in "flatland" (2D light fields: 1D space x 1D angle, atoms of 20 pixels x 5
views as in the paper, taken as the horizontal EPIs of the central view row) and in 4D
(5x5 pixels x 5x5 views).  Each reconstructs a held-out light field from one coded
projection through a random mask at an offset (OMP, fixed sparsity), and the atoms' usage
when coding the training set is counted (the paper's histograms).

    python studies/overcompleteness.py     # or: lfsim study overcompleteness [--full]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lfsim.data import shown_name
from lfsim.study import REAL_LIGHTFIELDS, Study, StudyConfig, register

RATIOS = (0.5, 1, 2, 5, 10)


@dataclass(frozen=True)
class FlatlandConfig(StudyConfig):
    """The flatland case: atoms of ``px`` pixels x ``views`` views, tested on ``rows`` EPI rows."""

    px: int = 20
    views: int = 5
    scale: float = 0.5
    coreset: int = 12000
    rows: int = 48
    K: int = 4  # OMP atoms per patch, reconstructing
    Klearn: int = 4  # OMP atoms per patch, learning and counting usage


@dataclass(frozen=True)
class FourDConfig(StudyConfig):
    """The 4D case: ``patch x patch x views x views`` atoms, tested on a ``size`` crop."""

    patch: int = 5
    views: int = 5
    scale: float = 0.25
    coreset: int = 12000
    size: tuple[int, int] = (64, 64)
    K: int = 8
    Klearn: int = 6
    epochs: int = 6


@dataclass(frozen=True)
class OvercompletenessConfig(StudyConfig):
    """The overcompleteness study's settings at the default size (:func:`_config`), per case;
    recorded as ``{"flat": ..., "4d": ...}``."""

    flat: FlatlandConfig = field(default_factory=FlatlandConfig)
    four_d: FourDConfig = field(default_factory=FourDConfig, metadata={"key": "4d"})


def _config(full: bool) -> OvercompletenessConfig:
    if full:
        return OvercompletenessConfig(flat=FlatlandConfig(coreset=40000, rows=128),
                                      four_d=FourDConfig(patch=7, scale=0.5, coreset=40000, size=(128, 128), epochs=8))
    return OvercompletenessConfig()


# -- flatland ------------------------------------------------------------------------------
def epis(lf: np.ndarray) -> np.ndarray:
    """Horizontal EPIs of the central view row of (V, U, H, W, C): (H * C, U, W)."""
    V = lf.shape[0]
    e = lf[V // 2]  # (U, H, W, C)
    return np.ascontiguousarray(e.transpose(1, 3, 0, 2).reshape(-1, e.shape[0], e.shape[2]))


def flat_patches(E: np.ndarray, px: int, starts: np.ndarray | None = None, rows: np.ndarray | None = None) -> np.ndarray:
    """Flatland patches (N, px * U), rows ordered (x, u), from EPIs E (R, U, W)."""
    R, U, W = E.shape
    if starts is None:
        rr, ss = np.meshgrid(np.arange(R), np.arange(W - px + 1), indexing="ij")
        rows, starts = rr.ravel(), ss.ravel()
    ix = starts[:, None] + np.arange(px)[None, :]
    t = E[rows[:, None], :, ix]  # (N, px, U)
    return np.ascontiguousarray(t.reshape(len(rows), -1), np.float32)


def flat_mask(R: int, U: int, W: int) -> np.ndarray:
    """Per-row flatland mask weights (R, U, W): row r of the paper's random mask at an offset."""
    from lfsim.optics import get_design

    op = get_design("random").build((1, U, R, W))
    return op.weights[0, 0].transpose(1, 0, 2)  # (U, R, W) -> (R, U, W)


def flat_reconstruct(E: np.ndarray, D: np.ndarray, px: int, K: int) -> np.ndarray:
    """Code every flatland patch of the coded EPIs E (R, U, W) with OMP; mean merge."""
    from lfsim.sparse import PixelwiseBatch, sparse_code

    R, U, W = E.shape
    M = flat_mask(R, U, W)
    rr, ss = np.meshgrid(np.arange(R), np.arange(W - px + 1), indexing="ij")
    rows, starts = rr.ravel(), ss.ravel()
    ix = starts[:, None] + np.arange(px)[None, :]
    Wb = M[rows[:, None], :, ix]  # (N, px, U)
    L = flat_patches(E, px, starts, rows).reshape(-1, px, U)
    Y = (Wb * L).sum(-1)  # (N, px): the coded 1D sensor patch
    res = sparse_code(PixelwiseBatch(D, Wb[:, None]), Y.astype(np.float32), method="omp", sparsity=K)
    est = np.asarray(res.codes @ D.T, np.float32).reshape(-1, px, U)
    acc = np.zeros((R, U, W), np.float64)
    cnt = np.zeros((R, 1, W), np.float64)
    for i in range(px):
        np.add.at(acc, (rows, slice(None), starts + i), est[:, i, :])
        np.add.at(cnt, (rows, 0, starts + i), 1.0)
    return np.clip(acc / cnt, 0, None).astype(np.float32)


def usage(D: np.ndarray, X: np.ndarray, K: int) -> np.ndarray:
    """How often each atom is used when coding X (N, n) with K atoms (OMP)."""
    from lfsim.sparse import sparse_code

    res = sparse_code(D, X, method="omp", sparsity=K)
    return np.bincount(res.codes.tocsr().indices, minlength=D.shape[1])


@register
class Overcompleteness(Study):
    configure = staticmethod(_config)
    name = "overcompleteness"
    description = "Dictionary overcompleteness 0.5x-10x in flatland (2D) and 4D: reconstruction PSNR, atom usage (Fig. 5)"
    paper_claim = ("Reconstruction quality is best for 1-2x overcomplete dictionaries and drops below and above; "
                   "in 10x dictionaries most atoms are rarely used, while a 0.5x dictionary uses all atoms about "
                   "equally (Fig. 5).")
    runtime = "12 min cold on 2 cores shared with other jobs (ten dictionaries learned), about 2 min cached"
    data = ("learns from illum-bikes_4_eslf, illum-IMG_0288_eslf, lytro1-img0001, tests on held-out hci-antinous;"
            " rendered stand-ins where absent ('training' scenes for the training light fields, 'cards' for "
            "hci-antinous)")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        return [{"case": c, "overcompleteness": r} for c in ("flatland", "4d") for r in RATIOS]

    def setup(self, ctx):
        ctx.shared["cfg"] = _config(ctx.full)

    def _flat_data(self, ctx):
        from lfsim.study.kit import TEST, TRAIN, study_lightfield

        c = ctx.shared["cfg"].flat
        if "flat" not in ctx.shared:
            rng = np.random.default_rng(0)
            n = 10 * c.coreset
            parts = []
            for s in TRAIN:  # EPIs of different widths: sample patches light field by light field
                tr = epis(study_lightfield(s, c.views, c.scale).data)
                k = n // len(TRAIN)
                rows = rng.integers(0, tr.shape[0], k)
                starts = rng.integers(0, tr.shape[2] - c.px + 1, k)
                parts.append(flat_patches(tr, c.px, starts, rows))
            from lfsim.atoms.coreset import coreset

            X = coreset(np.concatenate(parts), c.coreset)
            te = epis(study_lightfield(TEST, c.views, c.scale).data)
            mid = te.shape[0] // 2
            sel = np.arange(mid - c.rows, mid + c.rows, 2)
            ctx.shared["flat"] = (X, te[sel])
        return ctx.shared["flat"]

    def run_cell(self, cell, ctx):
        import time

        from lfsim.study.kit import cached, dictionary_from_patches, standard_dictionary
        from lfsim.metrics import psnr

        cfg = ctx.shared["cfg"]
        r = cell["overcompleteness"]
        t0 = time.perf_counter()
        if cell["case"] == "flatland":
            c = cfg.flat
            X, E = self._flat_data(ctx)
            n = c.px * c.views
            d = int(round(r * n))
            key = {"case": "flatland", "px": c.px, "views": c.views, "atoms": d, "coreset": c.coreset,
                   "K": c.Klearn, "scale": c.scale}
            Dobj, learn_s, _ = cached("flatland", key, lambda: dictionary_from_patches(
                X, _flat_shape(c), d, c.Klearn, seed=0, epochs=10), ctx.log)
            D = Dobj.atoms
            t1 = time.perf_counter()
            rec = flat_reconstruct(E, D, c.px, c.K)
            q = psnr(E, rec)
            use = usage(D, X[:6000], c.Klearn)
            K = c.K
        else:
            c = cfg.four_d
            from lfsim.pipeline import run
            from lfsim.study.kit import TEST, study_lightfield
            from lfsim.optics import get_design

            n = c.patch ** 2 * c.views ** 2
            d = int(round(r * n))
            Dobj, learn_s, _ = standard_dictionary(patch=c.patch, views=c.views, atoms=d, coreset=c.coreset,
                                                   sparsity=c.Klearn, epochs=c.epochs, scale=c.scale, log=ctx.log)
            D = Dobj.atoms
            t1 = time.perf_counter()
            lf = study_lightfield(TEST, c.views, c.scale, size=c.size)
            r = run(lf, get_design("random"), Dobj, method="atoms", solver="omp", sparsity=c.K,
                    stride=1, merge="median", scored=False)
            rec, rep, _ = r.reconstruction.data, r.report, r.capture
            q = psnr(lf.data, rec)
            from lfsim.study.kit import TRAIN
            from lfsim.atoms.training import training_patches

            Xs = training_patches([study_lightfield(s, c.views, c.scale) for s in TRAIN], c.patch, 60000, 6000,
                                  np.random.default_rng(5))
            use = usage(D, Xs, c.Klearn)
            K = c.K
        tot = use.sum()
        share = use / max(tot, 1)
        return {"n": n, "atoms": d, "psnr": q, "sparsity": K, "learn_seconds": learn_s,
                "reconstruct_seconds": time.perf_counter() - t1,
                "unused_atoms_frac": float((use == 0).mean()),
                "rare_atoms_frac": float((share < 0.1 / d).mean()),
                "usage_gini": _gini(use), "usage": use.tolist(), "seconds": time.perf_counter() - t0}

    def finish(self, rows, ctx):
        from lfsim import viz

        out, figs = [], []
        for case in ("flatland", "4d"):
            rs = sorted([r for r in rows if r["case"] == case], key=lambda r: r["overcompleteness"])
            if not rs:
                continue
            viz.histograms(ctx.outdir / f"overcompleteness_usage_{case}.png",
                           {f"{r['overcompleteness']:g}x ({r['atoms']} atoms)": np.asarray(r["usage"]) for r in rs},
                           "times used", f"{case}: atom usage when coding training patches")
            figs.append(f"overcompleteness_usage_{case}.png")
            best = max(rs, key=lambda r: r["psnr"])
            ps = ", ".join(f"{r['overcompleteness']:g}x {r['psnr']:.2f} dB" for r in rs)
            peak_ok = best["overcompleteness"] in (1, 2)
            drop_hi = rs[-1]["psnr"] < best["psnr"]
            drop_lo = rs[0]["psnr"] < best["psnr"]
            verdict = "agrees" if peak_ok and drop_hi and drop_lo else ("partly agrees" if (drop_lo or drop_hi) else "differs")
            out.append(f"{case}: PSNR {ps}; best at {best['overcompleteness']:g}x ({verdict} with 'best at 1-2x, "
                       f"lower below and above').")
            lo, hi = rs[0], rs[-1]
            out.append(f"{case}: atoms used by less than a tenth of their fair share: {100 * lo['rare_atoms_frac']:.0f} % "
                       f"at {lo['overcompleteness']:g}x vs {100 * hi['rare_atoms_frac']:.0f} % at {hi['overcompleteness']:g}x "
                       f"(usage Gini {lo['usage_gini']:.2f} -> {hi['usage_gini']:.2f}; "
                       f"{'agrees' if hi['rare_atoms_frac'] > lo['rare_atoms_frac'] else 'differs'} with 'most 10x atoms rarely used').")
        series = {}
        for case in ("flatland", "4d"):
            rs = sorted([r for r in rows if r["case"] == case], key=lambda r: r["overcompleteness"])
            if rs:
                series[case] = ([r["overcompleteness"] for r in rs], [r["psnr"] for r in rs])
        if series:
            viz.line_plot(ctx.outdir / "overcompleteness_psnr.png", series, "overcompleteness d / n", "PSNR (dB)",
                          f"Reconstruction from one coded projection (held-out {shown_name('hci-antinous')})", logx=True)
            figs.insert(0, "overcompleteness_psnr.png")
        if out:
            out[-1] += f" Figures: {', '.join(figs)}."
        return out


def _flat_shape(c):
    """Flatland atoms stored with the (p, p, V, U) patch-shape convention of Dictionary files:
    (1, 1, px, U) would violate p == p, so a flatland atom of px x U is recorded as (1, 1, 1, px*U)."""
    return (1, 1, 1, c.px * c.views)


def _gini(use) -> float:
    u = np.sort(np.asarray(use, float))
    if u.sum() == 0:
        return 0.0
    n = len(u)
    return float((2 * np.arange(1, n + 1) - n - 1).dot(u) / (n * u.sum()))


if __name__ == "__main__":
    from lfsim.study import main

    main("overcompleteness")
