"""How do light field camera designs compare? (paper Sec. 4.6, Fig. 8; Sec. 4.3)

Every design of the catalogue (lenslet, coded lenslet, coded aperture, URA, MURA, pinhole,
sum-of-sinusoids, random, random binary, dual layer, open) and the optimised ones (mask tile
optimised for coherence, Eq. 8, continuous and binarised; mask tile optimised for the
training-set reconstruction error of a ridge solver, :mod:`lfsim.design.task`; optimised
coded-aperture codes; optimised dual-layer code pair) is scored by

* tau: mean light transmission of the built operator,
* mu = ||I - G^T G||_F, mean over the distinct patch matrices (the same learned dictionary
  for every design),
* single-shot reconstruction PSNR on held-out light fields (the real HCI "antinous", never
  used for learning, and two rendered scenes), with the same dictionary and the same
  sparse solver (batched OMP, stride 1, median merge) for every design; also by the
  linear ridge solver; the lenslet camera also by plain (cubic) upsampling of its
  low-resolution views.

Captures are simulated noiselessly and with Gaussian read noise, so light efficiency shows.

    python studies/designs.py            # or: lfsim study designs [--full]

Default size (5x5x5x5 atoms, 1250 atoms, 64x64 crops): 2 minutes on 2 free cores (measured
2 min 3 s; 6 min 45 s on a busy machine), plus learning the dictionary and rendering the two
scenes once (about 80 s and 6 s, cached); ``--full`` uses 11x11x5x5
atoms, 5000 atoms and 128x128 crops (the paper's atom size; hours, dominated by learning).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from lfsim.study import REAL_LIGHTFIELDS, Study, atomic_json, register, write_table
from lfsim.study.cells import (DesignsConfig, cached_codes, config, default_and_baselines, evaluate_design,
                               load_dictionary, provenance, score, test_lightfields, training_patches)

#: τ ≥ 0.5 single-shot designs the paper compares its masks with
DESIGNS = ("lenslet", "coded-lenslet", "coded-aperture", "coded-aperture-opt", "ura", "mura", "pinhole", "sos",
           "random", "random-binary", "optimised", "optimised-binary", "optimised-task", "dual-layer",
           "dual-layer-opt", "open")
OPTIMISED = ("optimised", "optimised-binary", "optimised-task", "coded-aperture-opt", "dual-layer-opt")
LABELS = {
    "lenslet": "lenslet", "coded-lenslet": "coded lenslet", "coded-aperture": "coded aperture",
    "coded-aperture-opt": "coded aperture (opt.)", "ura": "URA mask", "mura": "MURA mask", "pinhole": "pinholes",
    "sos": "sum of sinusoids", "random": "random mask", "random-binary": "random binary mask",
    "optimised": "optimised mask (mu)", "optimised-binary": "optimised mask (mu, binary)",
    "optimised-task": "optimised mask (task)", "dual-layer": "dual layer", "dual-layer-opt": "dual layer (opt.)",
    "open": "open (no code)",
}


def lenslet_upsample(images: np.ndarray, V: int, U: int, H: int, W: int) -> np.ndarray:
    """Plain upsampling of a lenslet capture: decode the V x U low-resolution views and
    interpolate each (cubic spline) at full resolution, respecting where under its lenslet
    each view was sampled (view (v, u) at pixel offset (V-1-v, U-1-u))."""
    from scipy.ndimage import map_coordinates

    from lfsim.optics import Lenslet

    low = Lenslet.decode(images[0], V, U)  # (V, U, h, w, C)
    out = np.empty((V, U, H, W, low.shape[-1]), np.float32)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    for v in range(V):
        for u in range(U):
            cy = (yy - (V - 1 - v)) / V
            cx = (xx - (U - 1 - u)) / U
            for ch in range(low.shape[-1]):
                out[v, u, :, :, ch] = map_coordinates(low[v, u, :, :, ch].astype(np.float64), [cy, cx], order=3,
                                                      mode="nearest")
    return np.clip(out, 0, None)


# ---------------------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------------------

@register
class Designs(Study):
    configure = staticmethod(config)
    name = "designs"
    description = "tau, mu and single-shot PSNR of light field camera designs (Sec. 4.6, Fig. 8)"
    paper_claim = ("Lenslets have the best transmission but the worst mu; random and optimised masks have the best "
                   "mu of all designs with tau >= 0.5; the dual layer has a lower mu but far less light (about 25 %); "
                   "optimised masks give the best reconstructions (Fig. 6, 8).")
    runtime = "2 min at the default size on 2 free cores, 7 min on a busy one (+ dictionary learning ~80 s, cached)"
    data = ("rendered 'cards' and 'occluded' plus hci-antinous, atoms from illum-bikes_4_eslf, "
            "illum-IMG_0288_eslf, lytro1-img0001; without the real light fields the hci-antinous cells are "
            "skipped and the atoms are learned from rendered 'training' scenes")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        c = config(full)
        return [{"design": d, "scene": s, "noise": nz} for nz in c.noises for s in c.scenes for d in DESIGNS]

    # -- setup: dictionary, light fields, optimised codes ------------------------------
    def setup(self, ctx):
        c = config(ctx.full)
        ctx.shared["cfg"] = c
        D, secs = load_dictionary(c, ctx.log)
        ctx.shared["D"] = D
        ctx.shared["lfs"] = test_lightfields(c, ctx.log)
        ctx.shared["X"] = training_patches(c)
        ctx.shared["codes"] = optimised_codes(c, D, ctx.shared["X"], ctx.outdir / "codes", ctx.log)
        ctx.shared["mu"] = {}
        random_seed_check(c, D, ctx.shared["codes"], ctx.outdir / "random_masks_mu.json", ctx.log)

    def run_cell(self, cell, ctx):
        from threadpoolctl import threadpool_limits

        # the per-patch matrices are small: one BLAS thread is faster than two fighting
        with threadpool_limits(1):
            return self._run_cell(cell, ctx)

    def _run_cell(self, cell, ctx):
        from lfsim.design.coherence import design_mu

        c = ctx.shared["cfg"]
        D = ctx.shared["D"]
        lfs = ctx.shared["lfs"]
        name = cell["design"]
        if cell["scene"] not in lfs:
            return {"skipped": "scene unavailable"}
        lf = lfs[cell["scene"]]
        shape = lf.shape[:4]
        design = build_design(name, ctx.shared["codes"])
        p = D.p
        if name not in ctx.shared["mu"]:
            t0 = time.perf_counter()
            n = max(64, 60 + p)
            op_mu = design.build((c.views, c.views, n, n))
            ctx.shared["mu"][name] = (design_mu(op_mu, D.atoms, p, max_patches=128, zero_columns="drop"),
                                      time.perf_counter() - t0)
        mu, mu_s = ctx.shared["mu"][name]
        rep, rec, cap = evaluate_design(lf, design, D, cell["noise"])
        out = {"label": LABELS[name], "tau": rep["tau"], "mu": mu, "shots": rep["shots"], "sparsity": rep["sparsity"],
               "psnr": rep["psnr_y_mean_views"], "psnr_worst_view": rep["psnr_worst_view"],
               "psnr_centre_view": rep["psnr_centre_view"], "ssim": rep["ssim_y_mean_views"],
               "solve_seconds": rep["time_reconstruct_s"], "mu_seconds": mu_s}
        out.update(default_and_baselines(lf, cap, D, ctx.shared["X"], cell["noise"]))
        if name == "lenslet":
            up = lenslet_upsample(cap.images, shape[0], shape[1], shape[2], shape[3])
            out.update({"upsample_" + k: v for k, v in score(lf, up, p).items()})
        if name == "open":  # the conventional photo copied to every view: no angular information at all
            rep_lf = np.broadcast_to(cap.images[0][None, None] * 1.0, lf.shape)
            out.update({"replicate_" + k: v for k, v in score(lf, np.ascontiguousarray(rep_lf), p).items()})
        if cell["scene"] == c.scenes[0] and cell["noise"] == 0:
            np.save(ctx.outdir / f"centre-{name}.npy", rec[shape[0] // 2, shape[1] // 2, :, :, 0])
        return out

    def finish(self, rows, ctx):
        return finish_designs(rows, ctx)


# ---------------------------------------------------------------------------------------
# optimised codes and operators
# ---------------------------------------------------------------------------------------

def optimised_codes(c: DesignsConfig, D, X: np.ndarray, folder: Path, log=print) -> dict:
    """Optimised codes of the study (cached as mask files in ``folder``)."""
    from lfsim import design as O
    from lfsim.design.task import RidgeTaskObjective

    ps = D.patch_shape
    A = np.asarray(D.atoms, np.float64)
    kw = {"restarts": c.restarts, "max_iter": c.iterations, "seed": 0}
    tau, T = c.tau, c.tile
    sigma = max(c.noises)
    out = {}

    def mask_opt(binary):
        return O.optimise_codes(O.mask_model(ps, tile=T, tau=tau), A, binary=binary, swaps=c.swaps,
                                provenance=provenance(D), **kw)

    out["optimised"] = cached_codes(folder / "optimised.npz", lambda: mask_opt(False), log)
    out["optimised-binary"] = cached_codes(folder / "optimised-binary.npz", lambda: mask_opt(True), log)

    def task_opt():
        # fixed transmission (tau <= mean <= tau): the linear estimator's error alone would
        # favour the open mask (more light), which codes nothing
        model = O.mask_model(ps, tile=T, tau=(tau, tau))
        obj = RidgeTaskObjective(model, X, sigma=sigma)
        return O.optimise_codes(model, None, objective=obj, provenance={**provenance(D), "objective": "ridge MSE",
                                                                         "sigma": sigma, "training": len(X)}, **kw)

    out["optimised-task"] = cached_codes(folder / "optimised-task.npz", task_opt, log)
    out["coded-aperture-opt"] = cached_codes(
        folder / "coded-aperture-opt.npz",
        lambda: O.optimise_codes(O.aperture_model(ps, tau=tau), A, provenance=provenance(D), **kw), log)
    out["dual-layer-opt"] = cached_codes(
        folder / "dual-layer-opt.npz",
        lambda: O.optimise_codes(O.dual_layer_model(ps, tile=T, tau=tau, aperture_tau=0.5), A,
                                 provenance=provenance(D), **kw), log)
    return out


def random_seed_check(c: DesignsConfig, D, codes: dict, path: Path, log=print, seeds: int = 20) -> dict:
    """mu (the optimiser's objective: mean over all distinct patch positions) of the optimised
    tiles and of ``seeds`` random tiles of the same tau: i.i.d. uniform tiles made feasible by
    the projection, and binary tiles with ceil(tau N) open pixels."""
    from lfsim import design as O
    from lfsim.optics import patterns

    if path.exists():
        return json.loads(path.read_text())
    model = O.mask_model(D.patch_shape, tile=c.tile, tau=c.tau)
    obj = O.CoherenceObjective(model, np.asarray(D.atoms, np.float64))
    T = c.tile
    k = int(np.ceil(c.tau * T * T))
    uni = [obj.value([O.project_box_mean(np.random.default_rng([s, 5]).uniform(0, 1, (T, T)), c.tau)])
           for s in range(seeds)]
    binr = [obj.value([patterns.random_binary(T, k / (T * T), np.random.default_rng([s, 6]))]) for s in range(seeds)]
    from lfsim.design.coherence import coherence

    out = {"seeds": seeds, "random_uniform": uni, "random_binary": binr,
           "mu_identity": coherence(np.eye(D.n), np.asarray(D.atoms, np.float64)),
           "optimised": obj.value([np.asarray(codes["optimised"]["tile"], np.float64)]),
           "optimised_binary": obj.value([np.asarray(codes["optimised-binary"]["tile"], np.float64)])}
    atomic_json(path, out)
    log(f"  mu over all patch positions: optimised {out['optimised']:.3f}, binary {out['optimised_binary']:.3f}; "
        f"{seeds} random uniform min {min(uni):.3f}, binary min {min(binr):.3f}")
    return out


def build_design(name: str, codes: dict):
    """The single-shot :class:`CameraDesign` of a study design name."""
    from lfsim.optics import CodedAperture, DualLayer, get_design

    if name in ("optimised", "optimised-binary", "optimised-task"):
        return get_design("optimised", mask_tile=codes[name]["tile"])
    if name == "coded-aperture-opt":
        return CodedAperture(codes=codes[name]["aperture_codes"].tolist())
    if name == "dual-layer-opt":
        z = codes[name]
        return DualLayer(pattern="custom", custom=z["tile"].tolist(), aperture_codes=z["aperture_codes"].tolist())
    return get_design(name)


def design_tile(name: str, codes: dict, c: DesignsConfig) -> np.ndarray | None:
    """The 2D code shown for a design in figures (mask tile or aperture code)."""
    from lfsim.optics import get_design

    if name in ("optimised", "optimised-binary", "optimised-task", "dual-layer-opt"):
        return np.asarray(codes[name]["tile"])
    if name == "coded-aperture-opt":
        return np.asarray(codes[name]["aperture_codes"][0])
    d = get_design(name)
    if hasattr(d, "mask_tile") and getattr(d, "tile", None) is not None:
        return d.mask_tile(0)
    if name == "coded-aperture":
        return d.code(c.views, c.views, 0)
    return None


# ---------------------------------------------------------------------------------------
# tables, figures, findings
# ---------------------------------------------------------------------------------------

def _mean(vals):
    v = [x for x in vals if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else float("nan")


def summarise(rows: list[dict]) -> list[dict]:
    """One row per design: tau, mu, and PSNR averaged over the scenes, per noise level."""
    out = []
    noises = sorted({r["noise"] for r in rows})
    for d in DESIGNS:
        rs = [r for r in rows if r["design"] == d and "psnr" in r]
        if not rs:
            continue
        s = {"design": d, "label": LABELS[d], "tau": rs[0]["tau"], "mu": rs[0]["mu"]}
        for nz in noises:
            rn = [r for r in rs if r["noise"] == nz]
            tag = "noiseless" if nz == 0 else f"noise{nz:g}"
            s[f"psnr_{tag}"] = _mean([r["psnr"] for r in rn])
            s[f"ridge_psnr_{tag}"] = _mean([r.get("ridge_psnr") for r in rn])
            if d == "lenslet":
                s[f"upsample_psnr_{tag}"] = _mean([r.get("upsample_psnr") for r in rn])
            if d == "open":
                s[f"replicate_psnr_{tag}"] = _mean([r.get("replicate_psnr") for r in rn])
        out.append(s)
    return out


def finish_designs(rows, ctx):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = config(ctx.full)
    summ = summarise(rows)
    if not summ:
        return ["no cells produced results"]
    keys = list(dict.fromkeys(k for s in summ for k in s))
    write_table(ctx.outdir / "summary.csv", summ, keys)
    codes = {}
    for name in OPTIMISED:
        pth = ctx.outdir / "codes" / f"{name}.npz"
        if pth.exists():
            from lfsim.design.maskfile import load_mask

            codes[name] = load_mask(str(pth))
    rpath = ctx.outdir / "random_masks_mu.json"
    rand = json.loads(rpath.read_text()) if rpath.exists() else None
    opt_info = {k: {kk: v["meta"].get(kk) for kk in ("objective", "value", "value_initial", "value_continuous",
                                                      "seconds", "iterations", "transmission", "note")}
                for k, v in codes.items()}
    atomic_json(ctx.outdir / "summary.json", {"config": c.to_dict(), "designs": summ, "optimisation": opt_info})
    by = {s["design"]: s for s in summ}

    # Fig. 8: tau-mu scatter
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    for s in summ:
        opt = s["design"] in OPTIMISED
        ax.scatter(s["tau"], s["mu"], s=60 if opt else 40, marker="*" if opt else "o",
                   color="tab:red" if opt else "tab:blue", zorder=3)
        ax.annotate(s["label"], (s["tau"], s["mu"]), fontsize=7, xytext=(4, 3), textcoords="offset points")
    ax.axvline(0.5, color="0.7", ls="--", lw=0.8)
    rpath = ctx.outdir / "random_masks_mu.json"
    if rpath.exists() and "mu_identity" in json.loads(rpath.read_text()):
        floor = json.loads(rpath.read_text())["mu_identity"]
        ax.axhline(floor, color="tab:green", ls=":", lw=1)
        ax.annotate("dictionary floor (Phi = I)", (0.02, floor), fontsize=7, color="tab:green",
                    xytext=(0, 3), textcoords="offset points")
    ax.set_xlabel("light transmission tau (higher is better)")
    ax.set_ylabel("mu = ||I - G^T G||_F (lower is better)")
    ax.set_title(f"Camera designs, {c.patch}x{c.patch}x{c.views}x{c.views} atoms "
                 f"(cf. Marwah et al. 2013, Fig. 8)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(ctx.outdir / "fig8_tau_mu.png", dpi=130)
    plt.close(fig)

    # PSNR bar chart
    tags = [k[5:] for k in summ[0] if k.startswith("psnr_")]
    fig, ax = plt.subplots(figsize=(11, 4.8))
    xs = np.arange(len(summ))
    wbar = 0.8 / max(len(tags), 1)
    for i, t in enumerate(tags):
        ax.bar(xs + (i - (len(tags) - 1) / 2) * wbar, [s[f"psnr_{t}"] for s in summ], wbar, label=f"OMP, {t}")
    if "lenslet" in by:
        for i, t in enumerate(tags):
            v = by["lenslet"].get(f"upsample_psnr_{t}")
            if v is not None:
                j = [s["design"] for s in summ].index("lenslet")
                ax.scatter(j + (i - (len(tags) - 1) / 2) * wbar, v, marker="v", color="k", zorder=4,
                           label="lenslet, upsampling" if i == 0 else None)
    if "open" in by:
        for i, t in enumerate(tags):
            v = by["open"].get(f"replicate_psnr_{t}")
            if v is not None and v == v:
                ax.axhline(v, color=f"C{i}", ls="--", lw=1, label=f"photo copied to all views, {t}")
    ax.set_xticks(xs, [s["label"] for s in summ], rotation=40, ha="right", fontsize=8)
    ax.set_ylabel("PSNR (dB, luma, mean of views and scenes)")
    lo = min(s[f"psnr_{t}"] for s in summ for t in tags)
    ax.set_ylim(max(0, lo - 3), None)
    ax.legend(fontsize=7, loc="lower right", framealpha=0.9)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("Single-shot reconstruction on held-out light fields (same dictionary and solver)")
    fig.tight_layout()
    fig.savefig(ctx.outdir / "psnr_bars.png", dpi=130)
    plt.close(fig)
    return findings(summ, opt_info, rand) + default_findings(rows)


def default_findings(rows: list[dict]) -> list[str]:
    """Every design under the default reconstruction beside its no-angle photo and the paper's OMP."""
    from lfsim.solve.reconstruct import DEFAULTS

    out = []
    for nz in sorted({r["noise"] for r in rows if "default_psnr" in r}):
        rs = [r for r in rows if r.get("noise") == nz and "default_psnr" in r]
        parts = []
        for d in DESIGNS:
            dd = [r for r in rs if r["design"] == d]
            if dd:
                m = lambda k: float(np.mean([r[k] for r in dd]))  # noqa: E731
                parts.append(f"{LABELS[d]} {m('default_psnr'):.2f} ({m('default_psnr') - m('no_angle_psnr'):+.2f} vs "
                             f"no-angle, OMP {m('psnr'):.2f})")
        out.append(f"default reconstruction ({DEFAULTS['method']}), read noise {nz:g}, dB mean over scenes: "
                   + "; ".join(parts) + ".")
    return out


def findings(summ: list[dict], opt_info: dict, rand: dict | None = None) -> list[str]:
    by = {s["design"]: s for s in summ}
    f = []
    if rand:
        lo = min(min(rand["random_uniform"]), min(rand["random_binary"]))
        ok = rand["optimised"] < lo
        f.append(("AGREES" if ok else "DIFFERS") + f": the optimised tile's mu {rand['optimised']:.3f} (binarised "
                 f"{rand['optimised_binary']:.3f}) vs {rand['seeds']} random tiles of the same tau: uniform min "
                 f"{min(rand['random_uniform']):.3f} / mean {np.mean(rand['random_uniform']):.3f}, binary min "
                 f"{min(rand['random_binary']):.3f} / mean {np.mean(rand['random_binary']):.3f} (paper: optimised "
                 "codes lower mu than random ones).")
        if "mu_identity" in rand:
            f.append(f"floor: mu of the dictionary itself (Phi = I, every ray measured) is {rand['mu_identity']:.3f}; the "
                     f"designs' mu ({min(s['mu'] for s in summ):.2f} to {max(s['mu'] for s in summ):.2f}) differ only "
                     "in the part above it, so the design differences in mu are a few per cent at most.")

    def fmt(d):
        s = by[d]
        return f"{d} (tau {s['tau']:.2f}, mu {s['mu']:.2f})"

    hi_tau = max(summ, key=lambda s: s["tau"])["tau"]
    worst = max(summ, key=lambda s: s["mu"])
    if "lenslet" in by:
        ok_tau = by["lenslet"]["tau"] >= hi_tau - 1e-4  # float32 weights: 1 - 1e-7 counts as 1
        ok_mu = worst["design"] == "lenslet"
        f.append(("AGREES" if ok_tau and ok_mu else "DIFFERS") + f": lenslet has the highest tau "
                 f"({by['lenslet']['tau']:.2f}{'' if ok_tau else ', not the highest'}) and "
                 + ("the worst mu" if ok_mu else f"not the worst mu (worst: {fmt(worst['design'])})")
                 + f"; {fmt('lenslet')}.")
    half = [s for s in summ if s["tau"] >= 0.5 - 1e-6 and s["design"] != "open"]
    if half:
        ranked = sorted(half, key=lambda s: s["mu"])
        top = [s["design"] for s in ranked[:3]]
        ok = all(d in ("random", "random-binary", "optimised", "optimised-binary", "optimised-task") for d in top[:2])
        f.append(("AGREES" if ok else "DIFFERS") + ": best mu among tau >= 0.5 designs: "
                 + ", ".join(fmt(d) for d in top) + " (paper: random and optimised masks).")
    if "dual-layer" in by and half:
        best_half = min(s["mu"] for s in half)
        dl = by["dual-layer"]
        ok = dl["mu"] < best_half and dl["tau"] < 0.5
        f.append(("AGREES" if ok else "DIFFERS") + f": dual layer {fmt('dual-layer')} vs best tau >= 0.5 mu "
                 f"{best_half:.2f} (paper: lower mu, tau about 0.25).")
    for tag in [k[5:] for k in summ[0] if k.startswith("psnr_")]:
        cand = [s for s in half if np.isfinite(s[f"psnr_{tag}"])]
        if not cand:
            continue
        best = max(cand, key=lambda s: s[f"psnr_{tag}"])
        optd = [s for s in cand if s["design"] in ("optimised", "optimised-binary")]
        bo = max(optd, key=lambda s: s[f"psnr_{tag}"]) if optd else None
        ok = best["design"] in ("optimised", "optimised-binary")
        msg = (f"best single-shot PSNR ({tag}) among tau >= 0.5 designs: {best['design']} "
               f"{best[f'psnr_{tag}']:.2f} dB")
        if bo is not None and not ok:
            msg += f"; optimised (mu) {bo[f'psnr_{tag}']:.2f} dB"
        if "random" in by:
            msg += f"; random {by['random'][f'psnr_{tag}']:.2f} dB"
        f.append(("AGREES" if ok else "DIFFERS") + ": " + msg + " (paper: the optimised mask).")
        if "optimised-task" in by and "optimised" in by:
            t, o = by["optimised-task"], by["optimised"]
            f.append(f"task-driven vs coherence-optimised mask ({tag}, held-out): OMP {t[f'psnr_{tag}']:.2f} vs "
                     f"{o[f'psnr_{tag}']:.2f} dB, ridge {t[f'ridge_psnr_{tag}']:.2f} vs {o[f'ridge_psnr_{tag}']:.2f} "
                     f"dB; mu {t['mu']:.2f} vs {o['mu']:.2f}, tau {t['tau']:.2f} vs {o['tau']:.2f}.")
        if "lenslet" in by and by["lenslet"].get(f"upsample_psnr_{tag}") is not None:
            lz = by["lenslet"]
            f.append(f"lenslet ({tag}): sparse reconstruction {lz[f'psnr_{tag}']:.2f} dB, plain upsampling "
                     f"{lz[f'upsample_psnr_{tag}']:.2f} dB.")
    if "open" in by:
        o = by["open"]
        f.append(f"reference: open camera (no angular code) {fmt('open')}; its PSNR ("
                 + ", ".join(f"{k[5:]} {v:.2f} dB" for k, v in o.items() if k.startswith("psnr_"))
                 + ") is what the dictionary prior alone recovers from a conventional photo; the photo copied to "
                 "every view scores " + ", ".join(f"{k[15:]} {v:.2f} dB" for k, v in o.items()
                                                 if k.startswith("replicate_psnr_") and v == v) + ".")
        half_codes = [s for s in summ if s["tau"] >= 0.5 - 1e-6 and s["design"] not in ("open", "lenslet")]
        for tag in [k[5:] for k in summ[0] if k.startswith("psnr_")]:
            if half_codes:
                b = max(half_codes, key=lambda s: s[f"psnr_{tag}"])
                gain = b[f"psnr_{tag}"] - o[f"psnr_{tag}"]
                f.append(f"angular coding gain ({tag}): best coded design {b['design']} is {gain:+.2f} dB over the open "
                         "camera" + (" -- the held-out scenes' parallax is not recovered beyond the prior at this atom "
                                     "size (m = p^2 measurements per patch)" if gain < 0.5 else "") + ".")
    for k, v in opt_info.items():
        if v.get("value") is not None:
            f.append(f"optimisation {k}: {v['objective']} {v['value_initial']:.4g} -> {v['value']:.4g} in "
                     f"{v['seconds']:.1f} s"
                     + (f" ({v['note']})" if v.get("note") else ""))
    return f


if __name__ == "__main__":
    from lfsim.study import main

    main("designs")
