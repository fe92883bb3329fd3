"""Where does a coded camera beat a conventional photo?  The break-even map.

For each design (lenslet, coded aperture, URA, MURA, random mask, optimised mask, dual layer,
the ``ideal-per-view`` reference ceiling -- an independent code per pixel and view, what no
single shifted mask can do -- and open), 1, 2 and 5 shots, and scenes with controlled parallax -- rendered ``training`` scenes
(procedural textures) whose planes span +-D px per view step, D = 0, 0.5, 1, 2, 3, and the
real light fields (held out: every prior here is learned from rendered scenes only) -- the
capture is reconstructed by every method that applies:

* ``sheared-capture``: the disparity-aware sheared Gaussian scale mixture with a prior from
  the capture alone, for every shot count;
* ``lmmse``: linear MMSE with second moments of the rendered training scenes;
* ``atoms`` (``--full`` only; it loses to the no-angle photo everywhere in the leave-one-out
  benchmark): the paper's sparse coding (OMP, K = a quarter of the measurements) over atoms
  learned from the same scenes;

and, for the random mask and the ideal per-view code, the ORACLE bound of the default (its
posterior with the truth's own per-window disparity; never counted as a best), all scored
beside two baselines: the design's own *no-angle* image (the mask divided out,
copied to every view) and the *conventional photo* (an open camera under the same sensor:
the exact view mean plus its read noise).  Reported: the gain in Y-PSNR over each, the
angular PSNR, and which reconstruction did best.  ``findings.md`` says, per design, from
which disparity on its best reconstruction beats the conventional photo.

    python studies/breakeven.py            # or: lfsim study breakeven [--full]

Default size: 48 x 48 px rendered scenes at D = 0, 1, 2, 3 and the real light fields (64 px
crops, one shot), 7x7 windows, stride 3, read noise 0.002 -- about 50 minutes on 2 shared
cores (the prior and the optimised masks are learned once, a few minutes, cached);
``--full`` uses 128 x 128 px, D = 0, 0.5, 1, 2, 3, stride 2, every shot count on the real
light fields at two scales, and adds the paper's atoms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfsim.study import Study, StudyConfig, register

DESIGNS = ("lenslet", "coded-aperture", "ura", "mura", "random", "optimised", "dual-layer", "ideal-per-view", "open")
SHOTS = (1, 2, 5)
DISPARITIES = (0.0, 0.5, 1.0, 2.0, 3.0)
LABELS = {"lenslet": "lenslet", "coded-aperture": "coded aperture", "ura": "URA mask", "mura": "MURA mask",
          "random": "random mask", "optimised": "optimised mask", "dual-layer": "dual layer",
          "ideal-per-view": "ideal per-view code (reference ceiling)", "open": "open (no code)"}
NOISE = 0.002
#: designs also scored with the ORACLE sheared bound (the truth's own per-window disparity):
#: what finding the parallax would be worth under the shifted mask and without its constraint
ORACLE_DESIGNS = ("random", "ideal-per-view")
#: a design "beats the conventional photo" when a reconstruction (not its own no-angle image) gains this much
WIN_DB = 0.5


@dataclass(frozen=True)
class BreakEvenConfig(StudyConfig):
    """The break-even study's settings at the default size (:func:`config`)."""

    size: int = 48
    real_sizes: tuple[int, ...] = (64,)  # px: each real light field resampled to this short side, then cropped to size
    patch: int = 7
    atoms: int = 1225
    coreset: int = 12000
    epochs: int = 3
    train_scenes: int = 3
    spp: int = 16
    methods: tuple[str, ...] = ("sheared-capture", "lmmse")
    stride: int = 3
    disparities: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0)


def config(full: bool) -> BreakEvenConfig:
    if full:
        return BreakEvenConfig(size=128, real_sizes=(128, 256), coreset=16000, epochs=4, train_scenes=4,
                               methods=("sheared-capture", "lmmse", "atoms"), stride=2, disparities=DISPARITIES)
    return BreakEvenConfig()


def _luma(a: np.ndarray) -> np.ndarray:
    from lfsim.study.kit import prepared

    return prepared(a)


def rendered(seed: int, size: int, disparity: float) -> np.ndarray:
    """A rendered luma light field whose planes span +-``disparity`` px/view at ``size`` px."""
    from lfsim.render import render_lightfield

    # the scene states +-1.5 px/view at its 480 px manifest size and 2 cm aperture; disparity
    # is linear in the aperture, so the aperture sets the parallax (a pinhole-like 1e-6 for 0)
    aperture = max(0.02 * disparity / (1.5 * size / 480), 1e-6)
    lf = render_lightfield("training", views=5, size=(size, size), spp=16, aperture=aperture,
                           params={"seed": seed, "real": False})
    return _luma(lf.data)


def scenes(c: BreakEvenConfig) -> dict:
    out = {f"rendered d={d:g}": ("rendered", d, None) for d in c.disparities}
    from lfsim.data import available

    for name, ok in available().items():
        if ok:
            for s in c.real_sizes:
                out[f"{name} @{s}px"] = ("real", name, s)
    return out


def load_scene(spec, c: BreakEvenConfig) -> np.ndarray:
    kind, a, b = spec
    size = c.size
    if kind == "rendered":
        return rendered(300 + int(10 * a), size, a)
    from lfsim.study.kit import real_lightfield

    short = {"hci-antinous": 512, "lytro1-img0001": 256, "illum-IMG_0288_eslf": 376, "illum-bikes_4_eslf": 376}[a]
    return real_lightfield(a, 5, b / short, size=(size, size)).data


def prior(c: BreakEvenConfig, log=print):
    """Atoms, moments and sheared prior learned from rendered scenes spanning +-3 px/view (cached)."""
    from lfsim.atoms import learn_dictionary
    from lfsim.lightfield import LightField
    from lfsim.study.kit import cached

    cfg = {k: getattr(c, k) for k in ("size", "patch", "atoms", "coreset", "epochs", "train_scenes")}

    def build():
        lfs = [LightField(rendered(s, c.size, d), check=False)
               for s in range(c.train_scenes) for d in (1.0, 3.0)]
        return learn_dictionary(lfs, patch=c.patch, views=5, atoms=c.atoms, coreset_size=c.coreset,
                                random_count=10 * c.coreset, sparsity=8, epochs=c.epochs, seed=0)

    D, _, _ = cached("breakeven", cfg, build, log)
    return D


def optimised_codes(D, folder, log=print) -> dict:
    """Mask tiles optimised for coherence (Eq. 8) with the study's atoms, per shot count (cached)."""
    from lfsim import design as O
    from lfsim.design.maskfile import load_mask

    out = {}
    for S in SHOTS:
        path = folder / f"optimised-{S}shots.npz"
        if not path.exists():
            model = O.mask_model(D.patch_shape, tile=11, tau=0.5, shots=S)
            res = O.optimise_codes(model, np.asarray(D.atoms, np.float64), restarts=2, max_iter=100, seed=0)
            path.parent.mkdir(parents=True, exist_ok=True)
            res.save(str(path), force=True)
            log(f"  optimised {S}-shot mask: mu {res.value_initial:.4g} -> {res.mu:.4g}")
        z = load_mask(str(path))
        out[S] = list(z["tiles"]) if "tiles" in z else [z["tile"]]
    return out


def build_design(name: str, shots: int, codes: dict):
    from lfsim.optics import get_design

    if name == "optimised":
        from lfsim.optics.designs import MaskPerShot

        return MaskPerShot(tiles=tuple(np.asarray(t).tolist() for t in codes[shots]))
    return get_design(name, shots=shots)


@register
class BreakEven(Study):
    configure = staticmethod(config)
    name = "breakeven"
    description = "gain over the no-angle photo against disparity, per design and shot count (the break-even map)"
    paper_claim = ("Coded light field cameras recover the light field from one coded shot (Sec. 4); this study asks "
                   "from which parallax on a coded design beats a conventional photo.")
    runtime = "about 50 min at the default size on 2 shared cores (+5 min once for the prior and optimised masks)"
    data = "rendered scenes (always); the real light fields when present (lfsim data)"

    def grid(self, full):
        c = config(full)
        out = []
        for sc, spec in scenes(c).items():
            for d in DESIGNS:
                for s in SHOTS:
                    if d in ("lenslet", "open") and s > 1:  # a lenslet or open camera gains nothing from repeats
                        continue
                    if spec[0] == "real" and s > 1 and not full:  # real light fields: single shot by default
                        continue
                    out.append({"design": d, "shots": s, "scene": sc})
        return out

    def setup(self, ctx):
        c = config(ctx.full)
        ctx.shared["cfg"] = c
        ctx.shared["D"] = prior(c, ctx.log)
        ctx.shared["codes"] = optimised_codes(ctx.shared["D"], ctx.outdir / "codes", ctx.log)
        ctx.shared["scenes"] = {}

    def run_cell(self, cell, ctx):
        import time

        from lfsim.capture import simulate_capture
        from lfsim.lightfield import LightField
        from lfsim.pipeline import score
        from lfsim.sensor import SensorModel
        from lfsim.solve import no_angle, reconstruct

        c = ctx.shared["cfg"]
        if cell["scene"] not in ctx.shared["scenes"]:
            ctx.shared["scenes"][cell["scene"]] = load_scene(scenes(c)[cell["scene"]], c)
        gt = ctx.shared["scenes"][cell["scene"]]
        D = ctx.shared["D"]
        b = D.p
        sensor = SensorModel(read_noise=NOISE)
        design = build_design(cell["design"], cell["shots"], ctx.shared["codes"])
        cap = simulate_capture(LightField(gt, check=False), design, sensor, seed=1)
        na = score(gt, no_angle(cap.operator, cap.images), b)["psnr_y_mean_views"]
        # the conventional photo: an open camera, same sensor (the view mean plus read noise)
        rng = np.random.default_rng(1)
        photo = gt.mean(axis=(0, 1)) + rng.normal(0, NOISE, gt.shape[2:]).astype(np.float32)
        conv = score(gt, np.broadcast_to(photo, gt.shape), b)["psnr_y_mean_views"]
        out = {"label": LABELS[cell["design"]], "tau": cap.operator.tau(), "psnr_no_angle": na,
               "psnr_conventional": conv}
        methods = list(c.methods)
        best = ("no-angle", na, 0.0)
        for m in methods:
            kw = {"stride": c.stride}
            if m == "atoms":
                kw.update(solver="omp", sparsity=max(2, cell["shots"] * b * b // 4), merge="median")
            t0 = time.perf_counter()
            rec, _ = reconstruct(cap, D, method=m, **kw)
            s = score(gt, rec, b)
            out[f"psnr_{m}"] = s["psnr_y_mean_views"]
            out[f"angular_psnr_{m}"] = s["angular_psnr_db"]
            out[f"seconds_{m}"] = round(time.perf_counter() - t0, 2)
            if s["psnr_y_mean_views"] > best[1]:
                best = (m, s["psnr_y_mean_views"], s["angular_psnr_db"])
        if cell["design"] in ORACLE_DESIGNS:  # bounds, never a "best": they use the truth
            from lfsim.atoms.sheared import default_disparities, lambertian_fit

            fit = lambertian_fit(gt, default_disparities(), b)
            t0 = time.perf_counter()
            rec, _ = reconstruct(cap, None, method="sheared-capture", stride=c.stride,
                                 oracle_disparity=fit["disparity"])
            s = score(gt, rec, b)
            out.update({"psnr_oracle_sheared": s["psnr_y_mean_views"], "angular_psnr_oracle_sheared":
                        s["angular_psnr_db"], "seconds_oracle_sheared": round(time.perf_counter() - t0, 2)})
        out.update({"best": best[0], "psnr_best": best[1], "angular_psnr_best": best[2],
                    "gain_over_no_angle": best[1] - na, "gain_over_conventional": best[1] - conv})
        return out

    def finish(self, rows, ctx):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        rows = [r for r in rows if "psnr_best" in r]
        if not rows:
            return ["no cells produced results"]
        rend = [r for r in rows if r["scene"].startswith("rendered")]
        disp = lambda r: float(r["scene"].split("=")[1])  # noqa: E731
        fig, axes = plt.subplots(1, len(SHOTS), figsize=(5.2 * len(SHOTS), 4.6), sharey=True)
        for ax, S in zip(np.atleast_1d(axes), SHOTS):
            for d in DESIGNS:
                rs = sorted([r for r in rend if r["design"] == d and r["shots"] == S], key=disp)
                if rs:
                    ax.plot([disp(r) for r in rs], [r["gain_over_conventional"] for r in rs], "o-", label=LABELS[d],
                            color=f"C{DESIGNS.index(d)}", lw=2.2 if d in ("random", "optimised") else 1.3)
            ax.axhline(0, color="k", lw=0.8)
            ax.set_xlabel("scene disparity range +-D (px per view step)")
            ax.set_title(f"{S} shot{'s' if S > 1 else ''}: best reconstruction vs conventional photo", fontsize=9)
            ax.grid(alpha=0.3)
        np.atleast_1d(axes)[0].set_ylabel("gain in Y-PSNR over the conventional photo (dB)")
        np.atleast_1d(axes)[0].legend(fontsize=7)
        fig.suptitle("Break-even map: each point a different rendered scene (procedural planes spanning +-D px/view)",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(ctx.outdir / "breakeven_gain.png", dpi=110)
        plt.close(fig)
        out = []
        for d in DESIGNS:
            for S in SHOTS:
                rs = sorted([r for r in rend if r["design"] == d and r["shots"] == S], key=disp)
                if not rs:
                    continue
                wins = [disp(r) for r in rs if r["gain_over_conventional"] >= WIN_DB and r["best"] != "no-angle"]
                g = ", ".join(f"D={disp(r):g}: {r['gain_over_conventional']:+.2f} ({r['best']})" for r in rs)
                where = (f"beats the conventional photo by >= {WIN_DB} dB from D = {min(wins):g} px/view"
                         if wins else f"never beats the conventional photo by {WIN_DB} dB")
                out.append(f"{LABELS[d]}, {S} shot(s): {where}; gain over the photo by disparity {g} dB.")
        for d in ORACLE_DESIGNS:  # the default beside what the true disparity would give it
            for S in SHOTS:
                rs = sorted([r for r in rows if r["design"] == d and r["shots"] == S and "psnr_oracle_sheared" in r
                             and "psnr_sheared-capture" in r], key=lambda r: r["scene"])
                if rs:
                    g = "; ".join(f"{r['scene']}: {r['psnr_sheared-capture'] - r['psnr_no_angle']:+.2f} / "
                                  f"{r['psnr_oracle_sheared'] - r['psnr_no_angle']:+.2f}" for r in rs)
                    out.append(f"{LABELS[d]}, {S} shot(s), default / ORACLE sheared (true disparity), gain over "
                               f"its own no-angle image, dB: {g}.")
        real = [r for r in rows if not r["scene"].startswith("rendered")]
        for r in sorted(real, key=lambda r: (r["scene"], r["design"], r["shots"])):
            if r["shots"] == 1:
                out.append(f"{r['scene']}, {LABELS[r['design']]}: best {r['best']} {r['psnr_best']:.2f} dB vs "
                           f"conventional photo {r['psnr_conventional']:.2f} dB ({r['gain_over_conventional']:+.2f}), "
                           f"own no-angle {r['psnr_no_angle']:.2f} dB, angular {r['angular_psnr_best']:+.2f} dB.")
        if not real:
            out.append("no real light fields on this machine (lfsim data): the map is from rendered scenes only.")
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("breakeven")
