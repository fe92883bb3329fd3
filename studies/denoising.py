"""Light field denoising with light field atoms (paper Sec. 7.3, Fig. 15).

A held-out light field (HCI "antinous", luma, 5x5 views) with additive Gaussian noise at
several levels is denoised by sparse coding of overlapping 5x5x5x5 patches (OMP stopped at
the noise level) with learned 4D atoms and with the 4D DCT, against a 2D per-view baseline
(each view alone, 5x5 image patches, learned 2D atoms and 2D DCT).

    python studies/denoising.py            # or: lfsim study denoising [--full]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfsim.data import shown_name
from lfsim.study import REAL_LIGHTFIELDS, Study, StudyConfig, register

SIGMAS = (0.02, 0.05, 0.1, 0.2)
METHODS = ("noisy", "2d-dct", "2d-atoms", "4d-dct", "4d-atoms")


@dataclass(frozen=True)
class DenoisingConfig(StudyConfig):
    """The denoising study's settings at the default size (:func:`_config`)."""

    patch: int = 5
    views: int = 5
    scale: float = 0.25
    size: tuple[int, int] = (80, 80)
    stride: int = 2
    atoms: int = 1250
    coreset: int = 12000
    epochs: int = 6


def _config(full: bool) -> DenoisingConfig:
    if full:
        return DenoisingConfig(patch=7, scale=0.5, size=(192, 192), stride=1, atoms=2450, coreset=30000, epochs=8)
    return DenoisingConfig()


@register
class Denoising(Study):
    configure = staticmethod(_config)
    name = "denoising"
    description = "4D light field denoising by sparse coding with atoms vs a 2D per-view baseline (Sec. 7.3, Fig. 15)"
    paper_claim = ("Sparse coding with 4D dictionaries removes noise from 4D light fields, a nonlinear 4D "
                   "denoising filter (Fig. 15, qualitative).")
    runtime = "5 min on 2 cores shared with other jobs (low-noise OMP needs many atoms; 4D dictionary cached)"
    data = ("learns from illum-bikes_4_eslf, illum-IMG_0288_eslf, lytro1-img0001, denoises held-out hci-antinous;"
            " rendered stand-ins where absent ('training' scenes for the training light fields, 'cards' for "
            "hci-antinous)")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        return [{"sigma": s, "method": m} for s in SIGMAS for m in METHODS]

    def setup(self, ctx):
        from lfsim.study.kit import TEST, TRAIN, cached, dictionary_from_patches, study_lightfield, standard_dictionary
        from lfsim.atoms.bases import dct4

        c = _config(ctx.full)
        p, V = c.patch, c.views
        ctx.shared["cfg"] = c
        ctx.shared["test"] = study_lightfield(TEST, V, c.scale, size=c.size).data
        D4, _, _ = standard_dictionary(patch=p, views=V, atoms=c.atoms, coreset=c.coreset, epochs=c.epochs,
                                       scale=c.scale, log=ctx.log)

        def build2d():
            from lfsim.atoms.training import training_patches

            lfs = [study_lightfield(s, V, c.scale) for s in TRAIN]
            views = [lf.data[v:v + 1, u:u + 1] for lf in lfs for v in range(V) for u in range(V)]
            X = training_patches(views, p, 60000, 8000, np.random.default_rng(1))
            return dictionary_from_patches(X, (p, p, 1, 1), 4 * p * p, 4, seed=1, epochs=8, sources=list(TRAIN))

        D2, _, _ = cached("learned2d", {"patch": p, "views": V, "scale": c.scale, "atoms": 4 * p * p}, build2d, ctx.log)
        ctx.shared["D"] = {"2d-dct": dct4((p, p, 1, 1)), "2d-atoms": D2.atoms,
                           "4d-dct": dct4((p, p, V, V)), "4d-atoms": D4.atoms}

    def run_cell(self, cell, ctx):
        import time

        from lfsim.apps.denoising import add_noise, denoise_lightfield, denoise_views_2d
        from lfsim.metrics import lf_scores

        c = ctx.shared["cfg"]
        lf = ctx.shared["test"]
        s = cell["sigma"]
        noisy = add_noise(lf, s, np.random.default_rng([7, int(round(s * 1000))]))
        t0 = time.perf_counter()
        info = {}
        m = cell["method"]
        if m == "noisy":
            out = noisy
        elif m.startswith("2d"):
            out, info = denoise_views_2d(noisy, ctx.shared["D"][m], s, c.patch, c.stride)
        else:
            out, info = denoise_lightfield(noisy, ctx.shared["D"][m], s, c.patch, c.stride)
        dt = time.perf_counter() - t0
        sc = lf_scores(lf, out)
        if s == 0.1:
            np.save(ctx.outdir / f"centre-{m}.npy", np.clip(out[2, 2, :, :, 0], 0, 1))
            np.save(ctx.outdir / f"epi-{m}.npy", np.clip(out[2, :, c.size[0] // 2, :, 0], 0, 1))
        return {"psnr": sc["psnr_rgb"], "psnr_y_mean_views": sc["psnr_y_mean_views"], "ssim": sc["ssim_y_mean_views"],
                "atoms_per_patch": info.get("atoms_per_patch", 0.0), "seconds": dt}

    def finish(self, rows, ctx):
        from lfsim import viz

        get = {(r["sigma"], r["method"]): r for r in rows}
        series = {m: ([s for s in SIGMAS if (s, m) in get], [get[(s, m)]["psnr"] for s in SIGMAS if (s, m) in get])
                  for m in METHODS}
        viz.line_plot(ctx.outdir / "denoising_psnr.png", series, "noise sigma", "PSNR (dB)",
                      f"Denoising a held-out light field ({shown_name('hci-antinous')}, luma)", logx=True)
        figs = ["denoising_psnr.png"]
        try:
            imgs = [ctx.shared["test"][2, 2, :, :, 0]] if "test" in ctx.shared else []
            if not imgs:
                from lfsim.study.kit import TEST, study_lightfield
                c = _config(ctx.full)
                imgs = [study_lightfield(TEST, c.views, c.scale, size=c.size).data[2, 2, :, :, 0]]
            imgs += [np.load(ctx.outdir / f"centre-{m}.npy") for m in METHODS]
            titles = ["clean"] + [f"{m}: {get[(0.1, m)]['psnr']:.1f} dB" for m in METHODS]
            viz.image_panels(ctx.outdir / "denoising_views.png", imgs, titles, ncols=3,
                             suptitle="centre view, sigma = 0.1", white=1.0)
            figs.append("denoising_views.png")
        except (FileNotFoundError, KeyError):
            pass
        out = []
        win4, win_atoms = 0, 0
        for s in SIGMAS:
            if not all((s, m) in get for m in METHODS):
                continue
            p = {m: get[(s, m)]["psnr"] for m in METHODS}
            best2 = max(p["2d-dct"], p["2d-atoms"])
            win4 += p["4d-atoms"] > best2
            win_atoms += p["4d-atoms"] > p["4d-dct"]
            out.append(f"sigma={s}: noisy {p['noisy']:.2f} dB -> 4D atoms {p['4d-atoms']:.2f} dB "
                       f"(gain {p['4d-atoms'] - p['noisy']:+.2f}), 4D DCT {p['4d-dct']:.2f}, "
                       f"2D atoms {p['2d-atoms']:.2f}, 2D DCT {p['2d-dct']:.2f} dB")
        n = len(out)
        verdict = "agrees" if win4 == n and n else ("partly agrees" if win4 else "differs")
        out.insert(0, f"4D atoms remove noise and beat the best 2D per-view baseline at {win4} of {n} noise levels "
                      f"({verdict}); 4D atoms beat the 4D DCT at {win_atoms} of {n}. Figures: {', '.join(figs)}.")
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("denoising")
