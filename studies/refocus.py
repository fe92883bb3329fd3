"""Synthetic refocus of reconstructed light fields (paper Sec. 6, Fig. 10).

Two light fields are captured with one coded image each (random mask at an offset) and
reconstructed (OMP, stride 1, median merge): the rendered ``cards`` scene (cards at 0.75,
1.0 and 1.4 m, background at 2.5 m; dictionary learned from rendered training planes over
the same depth range) and the held-out real light field HCI "antinous" (dictionary learned
from the real training light fields).  Each is refocused by shear-and-add at several
depths, next to the ground truth refocused the same way; PSNR per refocused photo.

    python studies/refocus.py              # or: lfsim study refocus [--full]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfsim.study import REAL_LIGHTFIELDS, Study, StudyConfig, register

CARD_DEPTHS = (0.75, 1.0, 1.4, 2.5)
HCI_DISPARITIES = (-0.5, 0.0, 0.5)
APERTURE = 0.05  # cards: larger than the scene default so refocus is visible at this size


@dataclass(frozen=True)
class RefocusConfig(StudyConfig):
    """The refocus study's settings at the default size (:func:`_config`)."""

    render: tuple[int, int] = (128, 72)  # (W, H) of the rendered cards
    spp: int = 16
    scale: float = 0.5
    size: tuple[int, int] = (96, 96)  # the real light field's crop
    patch: int = 5
    atoms: int = 1250
    coreset: int = 12000
    epochs: int = 6
    K: int = 8
    train_scenes: int = 8


def _config(full: bool) -> RefocusConfig:
    if full:
        return RefocusConfig(render=(240, 136), spp=64, size=(192, 192), patch=7, atoms=2450, coreset=30000, epochs=8,
                             K=10, train_scenes=16)
    return RefocusConfig()


def _cards_lf(c):
    from lfsim.study.kit import prepared
    from lfsim.render import render_lightfield

    lf = render_lightfield("cards", views=5, size=c.render, spp=c.spp, aperture=APERTURE)
    return prepared(lf.data), lf.geometry


def _targets(scene: str, c: RefocusConfig):
    """(label, disparity) pairs to refocus at."""
    if scene == "cards":
        from lfsim.render import camera, disparity, get_scene

        cam = camera(get_scene("cards"), views=5, size=c.render, aperture=APERTURE)
        return [(f"{z:g} m", float(disparity(cam, z))) for z in CARD_DEPTHS]
    return [(f"d={d:+g}", d) for d in HCI_DISPARITIES]


@register
class Refocus(Study):
    configure = staticmethod(_config)
    name = "refocus"
    description = "Synthetic refocus of light fields reconstructed from one coded image vs ground truth (Fig. 10)"
    paper_claim = ("A 4D light field reconstructed from a single coded projection shows parallax and allows "
                   "post-capture refocus by shearing and averaging the views (Fig. 10, qualitative).")
    runtime = "5 min cold on 2 cores shared with other jobs (renders, two dictionaries), about 1 min cached"
    data = ("rendered 'cards' (atoms from rendered 'training' scenes) and hci-antinous (atoms from "
            "illum-bikes_4_eslf, illum-IMG_0288_eslf, lytro1-img0001); without the real light fields only the "
            "rendered scene")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        c = _config(full)
        from lfsim.data import available

        scenes = ["cards"] + (["hci-antinous"] if available(["hci-antinous"])["hci-antinous"] else [])
        return [{"scene": s, "target": lab, "disparity": round(d, 4)} for s in scenes for lab, d in _targets(s, c)]

    def setup(self, ctx):
        ctx.shared["cfg"] = _config(ctx.full)
        ctx.shared["rec"] = {}

    def _pair(self, scene, ctx):
        """(ground truth, reconstruction), solved once per scene (kept in the output folder)."""
        from lfsim.pipeline import run
        from lfsim.study.kit import TEST, real_lightfield, rendered_dictionary, standard_dictionary
        from lfsim.lightfield import LightField
        from lfsim.optics import get_design

        c = ctx.shared["cfg"]
        if scene in ctx.shared["rec"]:
            return ctx.shared["rec"][scene]
        if scene == "cards":
            gt, geo = _cards_lf(c)
            D, _, _ = rendered_dictionary(c.render, APERTURE, 1.0, (0.75, 2.5), scenes=c.train_scenes,
                                          spp=c.spp, patch=c.patch, atoms=c.atoms, coreset=c.coreset,
                                          epochs=c.epochs, log=ctx.log)
        else:
            gt = real_lightfield(TEST, 5, c.scale, size=c.size).data
            D, _, _ = standard_dictionary(patch=c.patch, views=5, atoms=c.atoms, coreset=c.coreset,
                                          epochs=c.epochs, scale=0.25 if not ctx.full else c.scale, log=ctx.log)
        f = ctx.outdir / f"recon-{scene}.npy"
        if f.exists():
            rec = np.load(f)
            secs = float(np.load(ctx.outdir / f"recon-{scene}-seconds.npy"))
            flat = np.load(ctx.outdir / f"recon-{scene}-divided.npy")
        else:
            from lfsim.apps.undappling import divide_mask

            r = run(LightField(gt), get_design("random"), D, method="atoms", solver="omp",
                    sparsity=c.K, stride=1, merge="median", scored=False)
            rec, rep, cap = r.reconstruction.data, r.report, r.capture
            secs = rep["time_total_s"]
            flat = divide_mask(cap.images, cap.operator)
            np.save(f, rec)
            np.save(ctx.outdir / f"recon-{scene}-seconds.npy", np.array(secs))
            np.save(ctx.outdir / f"recon-{scene}-divided.npy", flat)
        ctx.shared["rec"][scene] = (gt, rec, secs, flat)
        return gt, rec, secs, flat

    def run_cell(self, cell, ctx):
        from lfsim.lightfield import refocus
        from lfsim.metrics import lf_scores, psnr, ssim

        gt, rec, secs, flat = self._pair(cell["scene"], ctx)
        a = refocus(gt, cell["disparity"])[..., 0]
        b = refocus(rec, cell["disparity"])[..., 0]
        bd = 5
        crop = (slice(bd, -bd), slice(bd, -bd))
        np.save(ctx.outdir / f"refocus-{cell['scene']}-{cell['target']}.npy", np.stack([a, b]))
        # no angular information: refocusing identical views gives the mask-divided image itself
        f2 = np.clip(flat[..., 0], 0, 1)
        return {"psnr_refocused": psnr(a[crop], b[crop]), "ssim_refocused": ssim(a[crop], b[crop]),
                "psnr_refocused_2d_baseline": psnr(a[crop], f2[crop]),
                "psnr_lightfield": lf_scores(gt, rec, border=bd)["psnr_rgb"], "border_px": bd,
                "reconstruct_seconds": secs}

    def finish(self, rows, ctx):
        from lfsim import viz

        out, figs = [], []
        for scene in ("cards", "hci-antinous"):
            rs = [r for r in rows if r["scene"] == scene]
            imgs, titles = [], []
            for r in rs:
                f = ctx.outdir / f"refocus-{scene}-{r['target']}.npy"
                if f.exists():
                    a, b = np.load(f)
                    imgs += [a, b]
                    titles += [f"truth, focus {r['target']}", f"reconstructed: {r['psnr_refocused']:.1f} dB"]
            if imgs:
                name = f"refocus_{scene}.png"
                viz.image_panels(ctx.outdir / name, imgs, titles, ncols=2, white=1.0,
                                 suptitle=f"{scene}: shear-and-add refocus, ground truth vs reconstruction")
                figs.append(name)
            f = ctx.outdir / f"recon-{scene}.npy"
            if f.exists() and rs:
                rec = np.load(f)
                gt = ctx.shared["rec"][scene][0] if scene in ctx.shared.get("rec", {}) else None
                if gt is not None:
                    viz.epis(ctx.outdir / f"refocus_epi_{scene}.png", [gt, rec], ["truth", "reconstructed"])
                    figs.append(f"refocus_epi_{scene}.png")
            if rs:
                lo = min(rs, key=lambda r: r["psnr_refocused"])
                out.append(f"{scene}: light field {rs[0]['psnr_lightfield']:.2f} dB; refocused photos "
                           + ", ".join(f"{r['target']} {r['psnr_refocused']:.2f} dB" for r in rs)
                           + f" (lowest {lo['psnr_refocused']:.2f} dB; "
                           f"{'agrees' if lo['psnr_refocused'] > 25 else 'differs'}: refocus "
                           f"{'matches' if lo['psnr_refocused'] > 25 else 'departs from'} the ground truth's "
                           f"at every depth, threshold 25 dB); without angular information (mask divided out): "
                           + ", ".join(f"{r['target']} {r.get('psnr_refocused_2d_baseline', float('nan')):.2f}" for r in rs)
                           + " dB.")
        if out:
            out.append(f"Figures: {', '.join(figs)}.")
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("refocus")
