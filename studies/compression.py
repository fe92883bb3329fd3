"""Light field compression with kappa coefficients per 9x9x5x5 patch (paper Sec. 7.2, Fig. 14).

A held-out light field (HCI "antinous", luma, 5x5 views) is cut into distinct 9x9x5x5
patches, each kept with at most kappa coefficients (paper Eq. 10, OMP) in learned light
field atoms or in the 4D DCT.  Reported: PSNR against kappa and against bits per ray
(16-bit values + atom indices, no entropy coding; raw 8-bit light fields cost 8 bits/ray).

    python studies/compression.py            # or: lfsim study compression [--full]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfsim.data import shown_name
from lfsim.study import REAL_LIGHTFIELDS, Study, StudyConfig, register

KAPPAS = (1, 2, 4, 8, 16, 32, 64)


@dataclass(frozen=True)
class CompressionConfig(StudyConfig):
    """The compression study's settings at the default size (:func:`_config`)."""

    patch: int = 9
    views: int = 5
    scale: float = 0.25
    size: tuple[int, int] = (126, 126)
    atoms: int = 2025
    coreset: int = 8000
    epochs: int = 5
    sparsity: int = 8


def _config(full: bool) -> CompressionConfig:
    if full:
        return CompressionConfig(scale=0.5, size=(252, 252), atoms=3400, coreset=50000, epochs=10, sparsity=12)
    return CompressionConfig()


@register
class Compression(Study):
    configure = staticmethod(_config)
    name = "compression"
    description = "4D light field compression: kappa coefficients per 9x9x5x5 patch, atoms vs DCT (Sec. 7.2, Fig. 14)"
    paper_claim = ("Light field atoms allow high image quality with a low number of coefficients; "
                   "atoms achieve a higher quality than DCT coefficients (Fig. 14).")
    runtime = "3.5 min cold on 2 cores shared with other jobs (2.6 min learning the 9x9x5x5 dictionary), under 1 min with it cached"
    data = ("learns from illum-bikes_4_eslf, illum-IMG_0288_eslf, lytro1-img0001, compresses held-out "
            "hci-antinous; rendered stand-ins where absent ('training' scenes for the training light fields, "
            "'cards' for hci-antinous)")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        return [{"basis": b, "kappa": k} for b in ("dct", "atoms") for k in KAPPAS]

    def setup(self, ctx):
        from lfsim.study.kit import TEST, study_lightfield, standard_dictionary
        from lfsim.atoms.bases import dct4

        c = _config(ctx.full)
        ctx.shared["cfg"] = c
        ctx.shared["test"] = study_lightfield(TEST, c.views, c.scale, size=c.size)
        D, secs, hit = standard_dictionary(patch=c.patch, views=c.views, atoms=c.atoms, coreset=c.coreset,
                                           sparsity=c.sparsity, epochs=c.epochs, scale=c.scale, log=ctx.log)
        ctx.shared["D"] = {"atoms": D.atoms, "dct": dct4((c.patch, c.patch, c.views, c.views))}
        ctx.shared["learn_seconds"] = secs

    def run_cell(self, cell, ctx):
        import time

        from lfsim.apps.compression import compress, decompress
        from lfsim.metrics import lf_scores

        lf = ctx.shared["test"].data
        D = ctx.shared["D"][cell["basis"]]
        c = ctx.shared["cfg"]
        t0 = time.perf_counter()
        comp = compress(lf, D, patch=c.patch, kappa=cell["kappa"])
        rec = decompress(comp, D)
        dt = time.perf_counter() - t0
        s = lf_scores(lf, rec)
        out = {"psnr": s["psnr_rgb"], "psnr_y_mean_views": s["psnr_y_mean_views"], "ssim": s["ssim_y_mean_views"],
               "bits_per_ray": comp.bits_per_ray, "coefficients": comp.coefficients,
               "compression_vs_8bit": 8.0 / comp.bits_per_ray if comp.bits_per_ray else float("inf"),
               "atoms": int(D.shape[1]), "seconds": dt}
        if cell["kappa"] == 8:
            np.save(ctx.outdir / f"rec-{cell['basis']}-k8.npy", rec[2, 2, :, :, 0])
        return out

    def finish(self, rows, ctx):
        from lfsim import viz
        from lfsim.study.kit import TEST, study_lightfield

        c = _config(ctx.full)
        by = {b: sorted([r for r in rows if r["basis"] == b], key=lambda r: r["kappa"]) for b in ("dct", "atoms")}
        viz.line_plot(ctx.outdir / "compression_psnr_kappa.png",
                      {("light field atoms" if b == "atoms" else "4D DCT"): ([r["kappa"] for r in v], [r["psnr"] for r in v])
                       for b, v in by.items()}, "coefficients per 9x9x5x5 patch (kappa)", "PSNR (dB)",
                      f"Compression of a held-out light field ({shown_name('hci-antinous')}, luma)", logx=True)
        viz.line_plot(ctx.outdir / "compression_psnr_bits.png",
                      {("light field atoms" if b == "atoms" else "4D DCT"): ([r["bits_per_ray"] for r in v], [r["psnr"] for r in v])
                       for b, v in by.items()}, "bits per ray (16-bit values + indices)", "PSNR (dB)",
                      "Rate-distortion", logx=True)
        figs = ["compression_psnr_kappa.png", "compression_psnr_bits.png"]
        try:
            lf = study_lightfield(TEST, c.views, c.scale, size=c.size).data
            imgs = [lf[2, 2, :, :, 0]] + [np.load(ctx.outdir / f"rec-{b}-k8.npy") for b in ("dct", "atoms")]
            p8 = {b: next(r["psnr"] for r in by[b] if r["kappa"] == 8) for b in by}
            viz.image_panels(ctx.outdir / "compression_views.png", imgs,
                             ["original (centre view)", f"DCT, kappa=8: {p8['dct']:.1f} dB",
                              f"atoms, kappa=8: {p8['atoms']:.1f} dB"])
            figs.append("compression_views.png")
        except (FileNotFoundError, StopIteration):
            pass
        out = []
        gains = {k: next(r["psnr"] for r in by["atoms"] if r["kappa"] == k) - next(r["psnr"] for r in by["dct"] if r["kappa"] == k)
                 for k in KAPPAS if any(r["kappa"] == k for r in by["atoms"]) and any(r["kappa"] == k for r in by["dct"])}
        wins = [k for k, g in gains.items() if g > 0]
        verdict = "agrees" if len(wins) >= len(gains) - 1 else ("partly agrees" if wins else "differs")
        out.append(f"Atoms vs DCT at equal kappa ({verdict}): atoms - DCT = "
                   + ", ".join(f"{g:+.2f} dB at kappa={k}" for k, g in gains.items())
                   + f"; atoms better at {len(wins)} of {len(gains)} kappas.")
        for b in ("atoms", "dct"):
            v = by[b]
            if v:
                out.append(f"{'Atoms' if b == 'atoms' else 'DCT'}: " + ", ".join(
                    f"kappa={r['kappa']} -> {r['psnr']:.2f} dB at {r['bits_per_ray']:.3f} bits/ray" for r in v))
        rising = all(all(b2["psnr"] >= b1["psnr"] - 0.05 for b1, b2 in zip(v, v[1:])) for v in by.values())
        out.append(f"PSNR rises with kappa for both bases: {'yes' if rising else 'no'} "
                   f"(dictionary {c.patch}x{c.patch}x{c.views}x{c.views}, "
                   f"{by['atoms'][0]['atoms'] if by['atoms'] else '?'} atoms learned on {', '.join(['3 real light fields'])}, "
                   f"tested on held-out {TEST}). Figures: {', '.join(figs)}.")
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("compression")
