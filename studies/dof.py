"""Depth of field of the compressive camera vs a lenslet camera (paper Sec. 4.5, Fig. 7).

A planar resolution chart (scene ``chart-at-depth``) is rendered at distances around the
focal plane (1 m) for three aperture diameters.  The dictionary is learned from rendered
``training`` scenes (random textured planes) seen through the *middle* aperture only, with
planes spanning the chart's distance range, i.e. parallax up to the training range.  The
compressive camera (random mask at an offset, one shot, OMP) is compared with a lenslet
camera on the same sensor (5x5 pixels per lenslet, views upsampled bilinearly to full
resolution).  With the larger aperture, parallax exceeds the training range.

Geometry: disparities are reported in pixels per view step; the aperture sizes are chosen
so the training aperture gives at most ``TRAIN_DISPARITY`` px at the nearest distance.

    python studies/dof.py                  # or: lfsim study dof [--full]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfsim.study import Study, StudyConfig, register

DISTANCES = (0.7, 0.8, 0.9, 1.0, 1.15, 1.35, 1.6)
APERTURES = (0.5, 1.0, 2.0)  # multiples of the training aperture
TRAIN_DISPARITY = 1.0
FOCUS = 1.0


@dataclass(frozen=True)
class DepthOfFieldConfig(StudyConfig):
    """The depth-of-field study's settings at the default size (:func:`_config`)."""

    size: int = 80
    spp: int = 16
    train_scenes: int = 12
    patch: int = 5
    atoms: int = 1250
    coreset: int = 12000
    K: int = 8
    epochs: int = 6


def _config(full: bool) -> DepthOfFieldConfig:
    if full:
        return DepthOfFieldConfig(size=130, spp=64, train_scenes=16, patch=7, atoms=2450, coreset=30000, K=10, epochs=8)
    return DepthOfFieldConfig()


def _camera(c):
    from lfsim.render import camera, get_scene

    cam = camera(get_scene("chart-at-depth"), views=5, size=(c.size, c.size), focus=FOCUS)
    a_train = 5 * cam["footprint"] * TRAIN_DISPARITY / (FOCUS / min(DISTANCES) - 1)
    return cam, a_train


def _mono(a):
    from lfsim.study.kit import to_luma

    return to_luma(a)


def lenslet_views(lf: np.ndarray) -> np.ndarray:
    """Capture (V, U, H, W, C) with a lenslet array on the same sensor, decode the V x U views
    at H/V x W/U lenslets and upsample them bilinearly back to H x W (lenslet centres at
    pixel ``V i + (V - 1) / 2``)."""
    from scipy.ndimage import map_coordinates

    from lfsim.optics import get_design
    from lfsim.optics.designs import Lenslet

    V, U, H, W, C = lf.shape
    op = get_design("lenslet").build(lf.shape)
    img = op.forward(lf)[0]
    low = Lenslet.decode(img, V, U)  # (V, U, h, w, C)
    h, w = low.shape[2:4]
    yy = (np.arange(H) - (V - 1) / 2) / V
    xx = (np.arange(W) - (U - 1) / 2) / U
    Y, X = np.meshgrid(np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1), indexing="ij")
    out = np.empty_like(lf)
    for v in range(V):
        for u in range(U):
            for ch in range(C):
                out[v, u, :, :, ch] = map_coordinates(low[v, u, :, :, ch], [Y, X], order=1, mode="nearest")
    return out


@register
class DepthOfField(Study):
    configure = staticmethod(_config)
    name = "dof"
    description = "Depth of field: PSNR vs chart distance for 3 apertures, compressive vs lenslet (Sec. 4.5, Fig. 7)"
    paper_claim = ("The compressive camera preserves most of the image resolution at the focal plane, unlike a lenslet "
                   "array; quality decreases with distance to the focal plane, and drops when parallax exceeds that "
                   "of the training data (Fig. 7, green plot).")
    runtime = "10 min cold on 2 cores shared with other jobs (33 renders + dictionary learning), about 1 min cached"
    data = "rendered scenes only: learns from rendered 'training' scenes, tests on rendered 'chart-at-depth' renders"

    def grid(self, full):
        return [{"aperture": a, "distance": z} for a in APERTURES for z in DISTANCES]

    def setup(self, ctx):
        from lfsim.study.kit import rendered_dictionary

        c = _config(ctx.full)
        cam, a_train = _camera(c)
        ctx.shared.update(cfg=c, cam=cam, a_train=a_train)
        D, _, _ = rendered_dictionary((c.size, c.size), a_train, FOCUS, (min(DISTANCES), max(DISTANCES)),
                                      scenes=c.train_scenes, spp=c.spp, patch=c.patch, atoms=c.atoms,
                                      coreset=c.coreset, epochs=c.epochs, log=ctx.log)
        ctx.shared["D"] = D

    def run_cell(self, cell, ctx):
        import time

        from lfsim.pipeline import run
        from lfsim.metrics import lf_scores
        from lfsim.optics import get_design
        from lfsim.render import disparity, render_lightfield

        c, cam = ctx.shared["cfg"], ctx.shared["cam"]
        A = cell["aperture"] * ctx.shared["a_train"]
        lf = render_lightfield("chart-at-depth", views=5, size=(c.size, c.size), spp=c.spp, focus=FOCUS,
                               aperture=A, params={"distance": cell["distance"]})
        gt = _mono(lf.data)
        gt = gt / max(float(gt.max()), 1e-6) * 0.9
        t0 = time.perf_counter()
        r = run(gt, get_design("random"), ctx.shared["D"], method="atoms", solver="omp",
                sparsity=c.K, stride=1, merge="median", scored=False)
        rec, rep, cap = r.reconstruction.data, r.report, r.capture
        t_rec = time.perf_counter() - t0
        # the testbed's default reconstruction of the same capture
        from lfsim.solve import reconstruct
        from lfsim.solve.reconstruct import DEFAULTS

        t0 = time.perf_counter()
        drec, _ = reconstruct(cap, ctx.shared["D"], method=DEFAULTS["method"], stride=DEFAULTS["stride"])
        t_def = time.perf_counter() - t0
        # no angular information: the coded image with the mask divided out, as every view
        from lfsim.apps.undappling import divide_mask

        flat = np.clip(np.broadcast_to(divide_mask(cap.images, cap.operator)[None, None], gt.shape), 0, 1)
        len_lf = lenslet_views(gt)
        b = c.patch
        sc, sl = lf_scores(gt, rec, border=b), lf_scores(gt, len_lf, border=b)
        s2 = lf_scores(gt, flat, border=b)
        sd = lf_scores(gt, drec.data, border=b)
        d = float(abs(disparity({**cam, "aperture": A}, cell["distance"])))
        tag = f"a{cell['aperture']:g}-z{cell['distance']:g}"
        np.save(ctx.outdir / f"centre-{tag}.npy", np.stack([gt[2, 2, :, :, 0], rec[2, 2, :, :, 0], len_lf[2, 2, :, :, 0]]))
        return {"aperture_m": A, "disparity_px": d, "in_training_range": bool(d <= TRAIN_DISPARITY + 1e-6),
                "psnr_compressive": sc["psnr_rgb"], "psnr_lenslet": sl["psnr_rgb"],
                "psnr_2d_baseline": s2["psnr_rgb"], "psnr_default": sd["psnr_rgb"],
                "angular_psnr_default": sd["angular_psnr_db"], "default_seconds": t_def,
                "ssim_compressive": sc["ssim_y_mean_views"], "ssim_lenslet": sl["ssim_y_mean_views"],
                "border_px": b, "reconstruct_seconds": t_rec}

    def finish(self, rows, ctx):
        from lfsim import viz

        out, figs = [], []
        series = {}
        for a in APERTURES:
            rs = [r for r in rows if r["aperture"] == a]
            if rs:
                lab = "training aperture" if a == 1 else f"{a:g}x training aperture"
                series[f"compressive, {lab}"] = ([r["distance"] for r in rs], [r["psnr_compressive"] for r in rs])
        ls = [r for r in rows if r["aperture"] == 1.0]
        if ls:
            series["lenslet (upsampled), training aperture"] = ([r["distance"] for r in ls], [r["psnr_lenslet"] for r in ls])
            if all("psnr_2d_baseline" in r for r in ls):
                series["no angle: mask divided out, every view"] = ([r["distance"] for r in ls],
                                                                   [r["psnr_2d_baseline"] for r in ls])
            if all("psnr_default" in r for r in ls):
                series["default reconstruction (sheared-capture), training aperture"] = (
                    [r["distance"] for r in ls], [r["psnr_default"] for r in ls])
        viz.line_plot(ctx.outdir / "dof_psnr.png", series, "chart distance (m), focal plane at 1 m", "PSNR (dB)",
                      "Depth of field (dictionary trained at the middle aperture)", vlines=[FOCUS])
        figs.append("dof_psnr.png")
        get = {(r["aperture"], r["distance"]): r for r in rows}
        panel, titles = [], []
        if (1.0, FOCUS) in get and (ctx.outdir / "centre-a1-z1.npy").exists():
            g = np.load(ctx.outdir / "centre-a1-z1.npy")
            r0 = get[(1.0, FOCUS)]
            panel += [g[0], g[2], g[1]]
            titles += ["ground truth, 1 m", f"lenslet, 1 m: {r0['psnr_lenslet']:.1f} dB",
                       f"compressive, 1 m: {r0['psnr_compressive']:.1f} dB"]
            for z in (0.8, 0.7):
                f = ctx.outdir / f"centre-a1-z{z:g}.npy"
                if f.exists() and (1.0, z) in get:
                    panel.append(np.load(f)[1])
                    titles.append(f"compressive, {z:g} m: {get[(1.0, z)]['psnr_compressive']:.1f} dB")
            viz.image_panels(ctx.outdir / "dof_views.png", panel, titles, white=1.0, suptitle="centre views")
            figs.append("dof_views.png")
        if (1.0, FOCUS) in get:
            r0 = get[(1.0, FOCUS)]
            better = r0["psnr_compressive"] > r0["psnr_lenslet"]
            out.append(f"At the focal plane: compressive {r0['psnr_compressive']:.2f} dB vs lenslet "
                       f"{r0['psnr_lenslet']:.2f} dB ({'agrees' if better else 'differs'}: "
                       f"{'compressive keeps more resolution' if better else 'lenslet is not worse'}).")
        for a in APERTURES:
            rs = sorted([r for r in rows if r["aperture"] == a], key=lambda r: r["distance"])
            if rs and (a, FOCUS) in get:
                far = min(rs, key=lambda r: r["psnr_compressive"])
                out.append(f"Aperture {a:g}x ({get[(a, FOCUS)]['aperture_m'] * 100:.1f} cm): PSNR "
                           + ", ".join(f"{r['distance']:g} m {r['psnr_compressive']:.1f}" for r in rs)
                           + f" dB; max disparity {max(r['disparity_px'] for r in rs):.2f} px/view; "
                           f"worst at {far['distance']:g} m.")
        near = [z for z in DISTANCES if z != FOCUS and all((a, z) in get for a in APERTURES)]
        if near:
            gap = [get[(1.0, z)]["psnr_compressive"] - get[(2.0, z)]["psnr_compressive"] for z in near]
            out_of = [z for z in near if not get[(2.0, z)]["in_training_range"]]
            drop = np.mean([get[(1.0, z)]["psnr_compressive"] - get[(2.0, z)]["psnr_compressive"] for z in out_of]) if out_of else 0
            dec = all(get[(1.0, FOCUS)]["psnr_compressive"] >= get[(1.0, z)]["psnr_compressive"] for z in near)
            out.append(f"Quality decreases away from the focal plane at the training aperture: {'yes' if dec else 'no'} "
                       f"({'agrees' if dec else 'differs'}).")
            if all("psnr_2d_baseline" in get[(1.0, z)] for z in near):
                gain = [get[(1.0, z)]["psnr_compressive"] - get[(1.0, z)]["psnr_2d_baseline"] for z in near]
                out.append("Against a reconstruction without angular information (mask divided out, used as every "
                           "view), training aperture: " + ", ".join(f"{z:g} m {g:+.1f}" for z, g in zip(near, gain))
                           + " dB (beyond the paper: how much parallax the reconstruction actually recovers).")
            out.append(f"Parallax beyond the training range (2x aperture, {len(out_of)} distances with disparity > "
                       f"{TRAIN_DISPARITY:g} px): mean drop vs the training aperture {drop:.2f} dB "
                       f"({'agrees' if drop > 0.5 else 'differs'} with 'a drop when parallax exceeds the training data'); "
                       f"per distance " + ", ".join(f"{z:g} m {g:+.1f}" for z, g in zip(near, gap))
                       + f" dB. Figures: {', '.join(figs)}.")
        ls2 = sorted([r for r in rows if r["aperture"] == 1.0 and "psnr_default" in r], key=lambda r: r["distance"])
        if ls2:
            out.append("Default reconstruction (sheared-capture), training aperture, PSNR vs no-angle photo: " + ", ".join(
                f"{r['distance']:g} m {r['psnr_default']:.2f} / {r['psnr_2d_baseline']:.2f}" for r in ls2) + " dB.")
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("dof")
