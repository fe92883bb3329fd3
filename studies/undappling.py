""""Undappling": a conventional photo from a mask-coded image (paper Sec. 7.1, Fig. 13).

The coded image is divided by the known projection of the mask (c_i = 1 / sum_j phi_ij,
safe where the sum is small), then the remaining pattern of out-of-focus regions is
cleaned with a coupled 2D dictionary (D_dap, D_undap) learned from real training light
fields projected with and without the mask (Yang et al. 2012): the real training light
fields for the held-out real light field, rendered training planes over the same depth
range and camera for the rendered ``cards`` scene.  Scored: PSNR of the recovered
conventional photo (the mean of the views).

    python studies/undappling.py            # or: lfsim study undappling [--full]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfsim.study import REAL_LIGHTFIELDS, Study, StudyConfig, register

DESIGNS = ("random", "random-binary")
SCENES = ("hci-antinous", "cards")
_TRAIN = ("illum-bikes_4_eslf", "illum-IMG_0288_eslf", "lytro1-img0001")  # lfsim.study.kit.TRAIN
APERTURE = 0.08  # cards: larger than the scene default, so the cards off the focal plane dapple


@dataclass(frozen=True)
class UndapplingConfig(StudyConfig):
    """The undappling study's settings at the default size (:func:`_config`)."""

    scale: float = 0.5
    size: tuple[int, int] = (128, 128)  # the real light field's crop
    render: tuple[int, int] = (128, 96)  # (W, H) of the rendered cards
    spp: int = 16
    patch: int = 8
    atoms: int = 256
    sparsity: int = 6
    pairs: int = 20000  # training pairs of the coupled dictionary
    read_noise: float = 0.003


def _config(full: bool) -> UndapplingConfig:
    if full:
        return UndapplingConfig(size=(192, 192), render=(240, 180), spp=64, atoms=512, pairs=60000)
    return UndapplingConfig()


def _test_lf(scene: str, c: UndapplingConfig):
    from lfsim.study.kit import prepared, real_lightfield

    if scene == "cards":
        from lfsim.render import render_lightfield

        # a larger aperture than the scene's default, so the cards off the focal plane dapple
        lf = render_lightfield("cards", views=5, size=c.render, spp=c.spp, aperture=APERTURE)
        return prepared(lf.data)
    return real_lightfield(scene, 5, c.scale, size=c.size).data


@register
class Undappling(Study):
    configure = staticmethod(_config)
    name = "undappling"
    description = "Conventional photo from a coded image: divide the mask out, clean with a coupled 2D dictionary (Sec. 7.1, Fig. 13)"
    paper_claim = ("The known projection of the mask can be divided out; remaining noise patterns in out-of-focus "
                   "regions are further reduced using a coupled dictionary method (Fig. 13, qualitative).")
    runtime = "4.5 min cold on 2 cores shared with other jobs (renders, coupled dictionaries), under 1 min cached"
    data = ("rendered 'cards' (coupled atoms from rendered 'training' scenes) and hci-antinous (from "
            "illum-bikes_4_eslf, illum-IMG_0288_eslf, lytro1-img0001); without the real light fields only the "
            "rendered scene")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        from lfsim.data import available

        have = available(["hci-antinous", *_TRAIN])
        scenes = [s for s in SCENES if s == "cards" or all(have.values())]  # the real scene needs the real training
        return [{"scene": s, "design": d} for s in scenes for d in DESIGNS]

    def setup(self, ctx):
        ctx.shared["cfg"] = _config(ctx.full)
        ctx.shared["coupled"] = {}

    def _coupled(self, design_name, scene, ctx):
        from lfsim.study.kit import TRAIN, real_lightfield
        from lfsim.apps.undappling import CoupledDictionary, training_pairs
        from lfsim.optics import get_design
        from lfsim.study import cache_dir

        c = ctx.shared["cfg"]
        train = "rendered" if scene == "cards" else "real"
        if (design_name, train) in ctx.shared["coupled"]:
            return ctx.shared["coupled"][(design_name, train)]
        rs = f"-w{c.render[0]}x{c.render[1]}-spp{c.spp}" if train == "rendered" else ""
        key = f"residual-balanced-{train}{rs}-{design_name}-p{c.patch}-a{c.atoms}-k{c.sparsity}-n{c.pairs}-s{c.scale}"
        path = cache_dir() / "undappling" / f"coupled-{key}.npz"
        if path.exists():
            cd = CoupledDictionary.from_arrays(np.load(path))
        else:
            import time

            t0 = time.perf_counter()
            if train == "rendered":
                from lfsim.study.kit import rendered_training

                lfs = rendered_training(c.render, APERTURE, 1.0, (0.75, 2.5), scenes=8, spp=c.spp)
            else:
                lfs = [real_lightfield(s, 5, c.scale) for s in TRAIN]
            Xd, Xu = training_pairs(lfs, get_design(design_name), c.patch, max_pairs=c.pairs,
                                    rng=np.random.default_rng(0))
            cd = CoupledDictionary(c.patch, c.atoms, c.sparsity).fit(Xd, Xu)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(".tmp-" + path.name)
            np.savez(tmp, **cd.to_arrays())
            tmp.replace(path)
            ctx.log(f"  learned coupled dictionary for {design_name} from {len(Xd)} pairs in "
                    f"{time.perf_counter() - t0:.1f} s")
        ctx.shared["coupled"][(design_name, train)] = cd
        return cd

    def run_cell(self, cell, ctx):
        import time

        from lfsim.apps.undappling import divide_mask, safe_inverse, mask_projection
        from lfsim.capture import simulate_capture
        from lfsim.lightfield import LightField
        from lfsim.metrics import psnr, ssim
        from lfsim.optics import get_design
        from lfsim.sensor import SensorModel

        c = ctx.shared["cfg"]
        lf = _test_lf(cell["scene"], c)
        design = get_design(cell["design"])
        cap = simulate_capture(LightField(lf), design, SensorModel(read_noise=c.read_noise), seed=0)
        op = cap.operator
        truth = lf.mean(axis=(0, 1))[..., 0]
        coded = cap.images[0, :, :, 0]
        tau = op.tau()
        _, valid = safe_inverse(mask_projection(op)[0])
        t0 = time.perf_counter()
        step1 = divide_mask(cap.images, op)[..., 0]
        t1 = time.perf_counter() - t0
        cd = self._coupled(cell["design"], cell["scene"], ctx)
        t0 = time.perf_counter()
        step2 = cd.transform_image(step1, stride=2)
        t2 = time.perf_counter() - t0
        tag = f"{cell['scene']}-{cell['design']}"
        np.save(ctx.outdir / f"img-{tag}.npy", np.stack([truth, coded / max(tau, 1e-6), step1, step2]))
        return {"tau": tau, "blocked_fraction": float(1 - valid.mean()),
                "psnr_coded_over_tau": psnr(truth, coded / tau), "psnr_divided": psnr(truth, step1),
                "psnr_coupled": psnr(truth, step2), "ssim_divided": ssim(truth, step1), "ssim_coupled": ssim(truth, step2),
                "gain_coupled_db": psnr(truth, step2) - psnr(truth, step1), "seconds_divide": t1, "seconds_coupled": t2}

    def finish(self, rows, ctx):
        from lfsim import viz

        figs = []
        for r in rows:
            tag = f"{r['scene']}-{r['design']}"
            f = ctx.outdir / f"img-{tag}.npy"
            if r["design"] == "random" and f.exists():
                imgs = np.load(f)
                name = f"undappling_{r['scene']}.png"
                viz.image_panels(ctx.outdir / name, list(imgs),
                                 ["conventional photo (truth)", f"coded / tau: {r['psnr_coded_over_tau']:.1f} dB",
                                  f"mask divided out: {r['psnr_divided']:.1f} dB",
                                  f"+ coupled dictionary: {r['psnr_coupled']:.1f} dB"], white=1.0)
                figs.append(name)
        out = []
        ok1 = sum(r["psnr_divided"] > r["psnr_coded_over_tau"] for r in rows)
        ok2 = sum(r["psnr_coupled"] > r["psnr_divided"] + 0.1 for r in rows)
        out.append(f"Dividing the mask projection out improves on the raw coded image in {ok1} of {len(rows)} cases "
                   f"({'agrees' if ok1 == len(rows) else 'partly agrees' if ok1 else 'differs'}).")
        out.append(f"The coupled dictionary further improves PSNR (by > 0.1 dB) in {ok2} of {len(rows)} cases "
                   f"({'agrees' if ok2 == len(rows) else 'partly agrees' if ok2 else 'differs'}): " + "; ".join(
                       f"{r['scene']}/{r['design']}: {r['psnr_coded_over_tau']:.2f} -> {r['psnr_divided']:.2f} -> "
                       f"{r['psnr_coupled']:.2f} dB ({r['gain_coupled_db']:+.2f})" for r in rows))
        bl = max((r["blocked_fraction"] for r in rows), default=0)
        out.append(f"Pixels treated as blocked (projection below 10 % of its mean): at most {100 * bl:.2f} %; "
                   f"c stays finite everywhere. Figures: {', '.join(figs)}.")
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("undappling")
