"""An animated scene, one coded image per frame (paper Sec. 6, Fig. 12).

Every frame of the ``carousel`` scene is rendered, captured with one coded image (random
mask at an offset) and reconstructed (OMP, stride 1, median merge) with a dictionary
learned from rendered training planes over the carousel's depth range.  Written as image
sequences in ``frames/``: the coded sensor image, the reconstructed centre view, the
ground-truth centre view and the reconstructed view grid, per frame; PSNR per frame.

    python studies/animation.py            # or: lfsim study animation [--full]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfsim.study import Study, StudyConfig, register

APERTURE = 0.02  # the scene default: at most ~0.65 px per view step at 192 px wide
FOCUS = 1.1  # the carousel manifest's focal distance


@dataclass(frozen=True)
class AnimationConfig(StudyConfig):
    """The animation study's settings at the default size (:func:`_config`)."""

    frames: int = 8
    render: tuple[int, int] = (192, 108)  # (W, H) of the rendered frames
    spp: int = 16
    patch: int = 5
    atoms: int = 1250
    coreset: int = 12000
    epochs: int = 6
    K: int = 8
    train_scenes: int = 8


def _config(full: bool) -> AnimationConfig:
    if full:
        return AnimationConfig(render=(240, 136), spp=64, patch=7, atoms=2450, coreset=30000, epochs=8, K=10,
                               train_scenes=16)
    return AnimationConfig()


def _png(path, img, white=1.0):
    from PIL import Image

    from lfsim.viz import to_display

    a = to_display(img, white)
    Image.fromarray(np.round(np.clip(a, 0, 1) * 255).astype(np.uint8)).save(path)


@register
class Animation(Study):
    configure = staticmethod(_config)
    name = "animation"
    description = "Every frame of the animated carousel captured with one coded image and reconstructed (Fig. 12)"
    paper_claim = ("Dynamic events can be recovered because a 4D light field is reconstructed from a single 2D "
                   "sensor image per frame (Fig. 12, qualitative).")
    runtime = "3 min cold on 2 cores shared with other jobs (16 renders + dictionary learning), about 1 min cached"
    data = "rendered scenes only: learns from rendered 'training' scenes, tests on rendered 'carousel' frames"

    def grid(self, full):
        return [{"frame": k} for k in range(_config(full).frames)]

    def setup(self, ctx):
        from lfsim.study.kit import rendered_dictionary

        c = _config(ctx.full)
        ctx.shared["cfg"] = c
        D, _, _ = rendered_dictionary(c.render, APERTURE, FOCUS, (0.8, 2.2), scenes=c.train_scenes, spp=c.spp,
                                      patch=c.patch, atoms=c.atoms, coreset=c.coreset, epochs=c.epochs,
                                      log=ctx.log)
        ctx.shared["D"] = D

    def run_cell(self, cell, ctx):
        from lfsim.pipeline import run
        from lfsim.study.kit import prepared
        from lfsim.lightfield import LightField
        from lfsim.metrics import lf_scores
        from lfsim.optics import get_design
        from lfsim.render import render_lightfield

        c = ctx.shared["cfg"]
        k = cell["frame"]
        lf = render_lightfield("carousel", views=5, size=c.render, spp=c.spp, aperture=APERTURE, frame=k,
                               params={"frames": c.frames})
        gt = prepared(lf.data)
        r = run(LightField(gt), get_design("random"), ctx.shared["D"], method="atoms", solver="omp",
                sparsity=c.K, stride=1, merge="median", scored=False)
        rec, rep, cap = r.reconstruction.data, r.report, r.capture
        d = ctx.outdir / "frames"
        d.mkdir(exist_ok=True)
        tau = cap.operator.tau()
        _png(d / f"coded_{k:02d}.png", cap.images[0] / tau)
        _png(d / f"reconstructed_{k:02d}.png", rec[2, 2])
        _png(d / f"truth_{k:02d}.png", gt[2, 2])
        _png(d / f"views_{k:02d}.png", LightField(rec, check=False).view_grid(gap=2))
        s = lf_scores(gt, rec, border=c.patch)
        # baseline: the coded image with the mask divided out, as every view (no angular information)
        from lfsim.apps.undappling import divide_mask

        flat = np.broadcast_to(divide_mask(cap.images, cap.operator)[None, None], gt.shape)
        base = lf_scores(gt, np.clip(flat, 0, 1), border=c.patch)["psnr_rgb"]
        return {"psnr": s["psnr_rgb"], "psnr_baseline_2d": base, "psnr_worst_view": s["psnr_worst_view"], "ssim": s["ssim_y_mean_views"],
                "reconstruct_seconds": rep["time_total_s"], "border_px": c.patch}

    def finish(self, rows, ctx):
        from PIL import Image

        from lfsim import viz

        rows = sorted(rows, key=lambda r: r["frame"])
        d = ctx.outdir / "frames"
        imgs, titles = [], []
        for r in rows:
            for kind in ("coded", "reconstructed"):
                f = d / f"{kind}_{r['frame']:02d}.png"
                if f.exists():
                    from lfsim.colour import srgb_to_linear

                    imgs.append(srgb_to_linear(np.asarray(Image.open(f), np.float32) / 255.0))
                    titles.append(f"frame {r['frame']} {kind}" + (f": {r['psnr']:.1f} dB" if kind == "reconstructed" else ""))
        figs = []
        if imgs:
            viz.image_panels(ctx.outdir / "animation_frames.png", imgs, titles, ncols=4, white=1.0, size=1.8)
            figs.append("animation_frames.png")
        viz.line_plot(ctx.outdir / "animation_psnr.png", {"reconstruction": ([r["frame"] for r in rows],
                                                                            [r["psnr"] for r in rows])},
                      "frame", "PSNR (dB)", "Carousel, one coded image per frame")
        figs.append("animation_psnr.png")
        if not rows:
            return []
        p = [r["psnr"] for r in rows]
        b = [r.get("psnr_baseline_2d", float("nan")) for r in rows]
        return [f"{len(rows)} frames reconstructed from one coded image each: PSNR {min(p):.2f}-{max(p):.2f} dB "
                f"(mean {np.mean(p):.2f}; the mask-divided coded image as every view: mean {np.mean(b):.2f} dB), "
                f"{np.mean([r['reconstruct_seconds'] for r in rows]):.1f} s per frame; "
                f"{'agrees' if min(p) > 25 else 'differs'} with 'dynamic scenes recovered frame by frame' "
                f"(threshold 25 dB). Image sequences in frames/ (coded_*, reconstructed_*, truth_*, views_*). "
                f"Figures: {', '.join(figs)}."]


if __name__ == "__main__":
    from lfsim.study import main

    main("animation")
