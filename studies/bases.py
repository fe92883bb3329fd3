"""Compressibility of 4D light fields in DCT, Haar, PCA and learned atoms (paper Fig. 2, Fig. 14).

Two measurements on a held-out light field (HCI "antinous", luma, 5x5 views), with 5x5x5x5
patches: (1) PSNR against the number of coefficients kept per patch (best kappa-term
approximation: OMP, exact for the orthonormal bases), and (2) reconstruction from one coded
projection (random mask at an offset, OMP, stride 1, median merge) with each basis as the
dictionary.  PCA is learned from the same training patches as the atoms.

    python studies/bases.py               # or: lfsim study bases [--full]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfsim.study import REAL_LIGHTFIELDS, Study, StudyConfig, register

BASES = ("dct", "haar", "pca", "atoms")
KAPPAS = (1, 2, 4, 8, 16, 32, 64)


@dataclass(frozen=True)
class BasesConfig(StudyConfig):
    """The bases study's settings at the default size (:func:`_config`)."""

    patch: int = 5
    views: int = 5
    scale: float = 0.25
    size: tuple[int, int] = (64, 64)
    atoms: int = 1250
    coreset: int = 12000
    epochs: int = 6
    K: int = 8


def _config(full: bool) -> BasesConfig:
    if full:
        return BasesConfig(patch=7, scale=0.5, size=(128, 128), atoms=2450, coreset=30000, epochs=8, K=12)
    return BasesConfig()


@register
class Bases(Study):
    configure = staticmethod(_config)
    name = "bases"
    description = "Compressibility in DCT / Haar / PCA / learned atoms and single-shot reconstruction with each (Fig. 2, 14)"
    paper_claim = ("Light field atoms give better compression quality than DCT, Haar or PCA bases, and combined "
                   "with sparse coding give the best reconstruction from a single coded 2D projection (Fig. 2).")
    runtime = "3 min on 2 cores shared with other jobs (5x5x5x5 dictionary cached)"
    data = ("learns from illum-bikes_4_eslf, illum-IMG_0288_eslf, lytro1-img0001, tests on held-out hci-antinous;"
            " rendered stand-ins where absent ('training' scenes for the training light fields, 'cards' for "
            "hci-antinous)")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        return ([{"task": "compress", "basis": b, "kappa": k} for b in BASES for k in KAPPAS]
                + [{"task": "reconstruct", "basis": b, "kappa": 0} for b in BASES])

    def setup(self, ctx):
        from lfsim.study.kit import TEST, TRAIN, study_lightfield, standard_dictionary
        from lfsim.atoms.bases import dct4, haar4, pca_basis
        from lfsim.atoms.dictionary import Dictionary
        from lfsim.atoms.training import training_patches

        c = _config(ctx.full)
        p, V = c.patch, c.views
        ps = (p, p, V, V)
        ctx.shared["cfg"] = c
        ctx.shared["test"] = study_lightfield(TEST, V, c.scale, size=c.size)
        Dl, _, _ = standard_dictionary(patch=p, views=V, atoms=c.atoms, coreset=c.coreset, epochs=c.epochs,
                                       scale=c.scale, log=ctx.log)
        X = training_patches([study_lightfield(s, V, c.scale) for s in TRAIN], p, 10 * c.coreset, c.coreset,
                             np.random.default_rng(0))
        ctx.shared["D"] = {"dct": Dictionary(dct4(ps), ps, {"kind": "dct"}),
                           "haar": Dictionary(haar4(ps), ps, {"kind": "haar"}),
                           "pca": Dictionary(pca_basis(X), ps, {"kind": "pca"}), "atoms": Dl}

    def run_cell(self, cell, ctx):
        import time

        from lfsim.metrics import lf_scores

        c = ctx.shared["cfg"]
        D = ctx.shared["D"][cell["basis"]]
        lf = ctx.shared["test"]
        t0 = time.perf_counter()
        if cell["task"] == "compress":
            from lfsim.apps.compression import compress, decompress

            comp = compress(lf.data, D.atoms, c.patch, cell["kappa"], value_bits=32)
            rec = decompress(comp, D.atoms)
            extra = {"coefficients": comp.coefficients}
        else:
            from lfsim.pipeline import run
            from lfsim.optics import get_design

            r = run(lf, get_design("random"), D, method="atoms", solver="omp", sparsity=c.K,
                    stride=1, merge="median", scored=False)
            rec, rep, _ = r.reconstruction.data, r.report, r.capture
            np.save(ctx.outdir / f"rec-{cell['basis']}.npy", rec[2, 2, :, :, 0])
            extra = {"sparsity": c.K, "solve_seconds": rep["time_total_s"]}
        s = lf_scores(lf.data, rec)
        return {"psnr": s["psnr_rgb"], "ssim": s["ssim_y_mean_views"], "atoms": D.d, "seconds": time.perf_counter() - t0,
                **extra}

    def finish(self, rows, ctx):
        from lfsim import viz

        comp = [r for r in rows if r["task"] == "compress"]
        rec = {r["basis"]: r for r in rows if r["task"] == "reconstruct"}
        series = {b: ([r["kappa"] for r in comp if r["basis"] == b], [r["psnr"] for r in comp if r["basis"] == b])
                  for b in BASES}
        viz.line_plot(ctx.outdir / "bases_compressibility.png", series, "coefficients per 5x5x5x5 patch", "PSNR (dB)",
                      "Compressibility of a held-out light field", logx=True)
        figs = ["bases_compressibility.png"]
        imgs, titles = [], []
        if "test" in ctx.shared:
            imgs.append(ctx.shared["test"].data[2, 2, :, :, 0])
            titles.append("ground truth")
        for b in BASES:
            f = ctx.outdir / f"rec-{b}.npy"
            if f.exists() and b in rec:
                imgs.append(np.load(f))
                titles.append(f"{b}: {rec[b]['psnr']:.1f} dB")
        if imgs:
            viz.image_panels(ctx.outdir / "bases_reconstruction.png", imgs, titles,
                             suptitle="centre view reconstructed from one coded image", white=1.0)
            figs.append("bases_reconstruction.png")
        out = []
        get = {(r["basis"], r["kappa"]): r["psnr"] for r in comp}
        wins = [k for k in KAPPAS if all((b, k) in get for b in BASES)
                and get[("atoms", k)] >= max(get[(b, k)] for b in BASES if b != "atoms")]
        ks = [k for k in KAPPAS if all((b, k) in get for b in BASES)]
        out.append(f"Compression: atoms best of the four bases at {len(wins)} of {len(ks)} kappas "
                   f"({'agrees' if len(wins) == len(ks) else 'partly agrees' if wins else 'differs'}): "
                   + "; ".join(f"kappa={k}: " + ", ".join(f"{b} {get[(b, k)]:.2f}" for b in BASES) for k in ks) + " dB.")
        if len(rec) == len(BASES):
            best = max(rec.values(), key=lambda r: r["psnr"])
            out.append(f"Single-shot reconstruction (OMP, K={_config(ctx.full).K}): "
                       + ", ".join(f"{b} {rec[b]['psnr']:.2f} dB" for b in BASES)
                       + f"; best: {best['basis']} "
                       f"({'agrees' if best['basis'] == 'atoms' else 'differs'} with 'atoms perform best').")
        if out:
            out[-1] += f" Figures: {', '.join(figs)}."
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("bases")
