"""Are more shots better? (paper Sec. 4.4, Fig. 6)

Masks at an offset with 1, 2 and 5 shots, each shot a different pattern:

* random: an independent i.i.d. uniform tile per shot,
* broadband: MURA and sum-of-sinusoids tiles, cyclically shifted per shot (the catalogue's
  multi-shot rule for structured patterns),
* optimised: the shots' tiles optimised *jointly* for coherence (Eq. 8 with the stacked
  patch matrix of all shots).

Each capture is reconstructed from held-out light fields with the same learned dictionary
and OMP (the paper's method: atoms per patch = a quarter of the measurements, 6, 12, 31 for
1, 2, 5 shots of 5x5 pixels), stride 1, median merge; noiseless sensor; and with the
testbed's default reconstruction, beside the no-angle and linear-MMSE baselines of the same
capture and the angular PSNR.  Output: PSNR table and the Fig. 6 plot with the first shot's
tile of each pattern as insets.

    python studies/shots.py            # or: lfsim study shots [--full]

Default size: about 12 minutes on 2 cores (measured 12 min 10 s on a shared machine: 2 min
optimise the 5-shot tiles, the default reconstruction takes 4 / 10 / 41 s per cell at 1 / 2 /
5 shots); the dictionary is shared with ``designs``;
``--full`` uses 11x11x5x5 atoms, 5000 atoms, 128x128 crops and adds a read-noise level.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from lfsim.optics import CameraDesign
from lfsim.optics.designs import MaskPerShot
from lfsim.study import REAL_LIGHTFIELDS, Study, atomic_json, register, write_table
from lfsim.study.cells import (DesignsConfig, cached_codes, default_and_baselines, evaluate_design, load_dictionary,
                               provenance, test_lightfields, training_patches)
from lfsim.study.cells import config as designs_config

PATTERNS = ("random", "mura", "sos", "optimised")
SHOTS = (1, 2, 5)
LABELS = {"random": "random", "mura": "MURA (broadband)", "sos": "sum of sinusoids (broadband)",
          "optimised": "optimised (mu, joint)"}


def config(full: bool) -> DesignsConfig:
    """The designs study's configuration, with one noise level at the default size."""
    return dataclasses.replace(designs_config(full), noises=(0.0, 0.005) if full else (0.0,))


def build_design(pattern: str, shots: int, codes: dict) -> CameraDesign:
    from lfsim.optics import get_design

    if pattern == "optimised":
        return MaskPerShot(tiles=tuple(np.asarray(t).tolist() for t in codes[shots]))
    return get_design(pattern, shots=shots)


def pattern_tiles(pattern: str, shots: int, codes: dict) -> list[np.ndarray]:
    from lfsim.optics import get_design

    if pattern == "optimised":
        return [np.asarray(t) for t in codes[shots]]
    d = get_design(pattern, shots=shots)
    return [d.mask_tile(k) for k in range(shots)]


def optimised_tiles(c: DesignsConfig, D, folder: Path, log=print) -> dict:
    from lfsim import design as O

    A = np.asarray(D.atoms, np.float64)
    out = {}
    for S in SHOTS:
        def build(S=S):
            model = O.mask_model(D.patch_shape, tile=c.tile, tau=c.tau, shots=S)
            return O.optimise_codes(model, A, restarts=c.restarts, max_iter=c.iterations, seed=0,
                                    provenance=provenance(D))

        z = cached_codes(folder / f"optimised-{S}shots.npz", build, log)
        out[S] = list(z["tiles"]) if "tiles" in z else [z["tile"]]
    return out


@register
class Shots(Study):
    configure = staticmethod(config)
    name = "shots"
    description = "PSNR against the number of shots for random, broadband and optimised masks (Sec. 4.4, Fig. 6)"
    paper_claim = ("Quality rises with the number of shots for every code, with little gain from two to five; "
                   "optimised masks give single-shot quality that other patterns reach only with several shots; "
                   "more shots with optimised masks add little (Fig. 6).")
    runtime = "12 min at the default size on 2 cores (dictionary shared with designs)"
    data = ("as designs: rendered scenes plus hci-antinous, atoms from illum-bikes_4_eslf, illum-IMG_0288_eslf, "
            "lytro1-img0001; without the real light fields the hci-antinous cells are skipped and the atoms are "
            "learned from rendered 'training' scenes")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        c = config(full)
        return [{"pattern": pt, "shots": s, "scene": sc, "noise": nz}
                for nz in c.noises for sc in c.scenes for pt in PATTERNS for s in SHOTS]

    def setup(self, ctx):
        c = config(ctx.full)
        ctx.shared["cfg"] = c
        D, _ = load_dictionary(c, ctx.log)
        ctx.shared["D"] = D
        ctx.shared["lfs"] = test_lightfields(c, ctx.log)
        ctx.shared["X"] = training_patches(c)
        ctx.shared["codes"] = optimised_tiles(c, D, ctx.outdir / "codes", ctx.log)
        ctx.shared["mu"] = {}

    def run_cell(self, cell, ctx):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):  # small per-patch matrices: one BLAS thread is faster
            return self._run_cell(cell, ctx)

    def _run_cell(self, cell, ctx):
        from lfsim.design.coherence import design_mu

        c = ctx.shared["cfg"]
        D = ctx.shared["D"]
        lfs = ctx.shared["lfs"]
        if cell["scene"] not in lfs:
            return {"skipped": "scene unavailable"}
        lf = lfs[cell["scene"]]
        key = (cell["pattern"], cell["shots"])
        design = build_design(cell["pattern"], cell["shots"], ctx.shared["codes"])
        p = D.p
        if key not in ctx.shared["mu"]:
            n = max(64, 60 + p)
            ctx.shared["mu"][key] = design_mu(design.build((c.views, c.views, n, n)), D.atoms, p,
                                              max_patches=128, zero_columns="drop")
        rep, rec, cap = evaluate_design(lf, design, D, cell["noise"])
        out = {"label": LABELS[cell["pattern"]], "tau": rep["tau"], "mu": ctx.shared["mu"][key],
               "sparsity": rep["sparsity"], "psnr": rep["psnr_y_mean_views"], "psnr_worst_view": rep["psnr_worst_view"],
               "ssim": rep["ssim_y_mean_views"], "angular_psnr": rep["angular_psnr_db"],
               "solve_seconds": rep["time_reconstruct_s"]}
        out.update(default_and_baselines(lf, cap, D, ctx.shared["X"], cell["noise"]))
        return out

    def finish(self, rows, ctx):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from lfsim.design.maskfile import load_mask

        rows = [r for r in rows if "psnr" in r]
        if not rows:
            return ["no cells produced results"]
        noises = sorted({r["noise"] for r in rows})
        table = []
        for nz in noises:
            for pt in PATTERNS:
                for s in SHOTS:
                    rs = [r for r in rows if r["pattern"] == pt and r["shots"] == s and r["noise"] == nz]
                    if rs:
                        m = lambda k: float(np.mean([r[k] for r in rs])) if all(k in r for r in rs) \
                            else float("nan")  # noqa: E731
                        table.append({"pattern": pt, "shots": s, "noise": nz, "psnr": m("psnr"), "ssim": m("ssim"),
                                      "angular_psnr": m("angular_psnr"), "default_psnr": m("default_psnr"),
                                      "default_angular_psnr": m("default_angular_psnr"),
                                      "default_seconds": m("default_seconds"), "no_angle_psnr": m("no_angle_psnr"),
                                      "ridge_psnr": m("ridge_psnr"), "mu": rs[0]["mu"], "tau": rs[0]["tau"],
                                      "scenes": len(rs)})
        write_table(ctx.outdir / "summary.csv", table, list(table[0]))
        atomic_json(ctx.outdir / "summary.json", table)
        # tiles for the insets (first shot of each pattern, and the optimised tiles of each S)
        codes = {}
        for S in SHOTS:
            pth = ctx.outdir / "codes" / f"optimised-{S}shots.npz"
            if pth.exists():
                z = load_mask(str(pth))
                codes[S] = list(z["tiles"]) if "tiles" in z else [z["tile"]]
        for nz in noises:
            fig = plt.figure(figsize=(9.0, 7.6))
            ax = fig.add_axes([0.08, 0.45, 0.6, 0.5])
            for i, pt in enumerate(PATTERNS):
                ts = [t for t in table if t["pattern"] == pt and t["noise"] == nz]
                col = f"C{i}"
                ax.plot([t["shots"] for t in ts], [t["psnr"] for t in ts], "o-", color=col,
                        label=LABELS[pt] + ": OMP (paper)", lw=2.2 if pt == "optimised" else 1.4)
                ax.plot([t["shots"] for t in ts], [t["default_psnr"] for t in ts], "s--", color=col, lw=1.2,
                        label="  default reconstruction")
                ax.plot([t["shots"] for t in ts], [t["no_angle_psnr"] for t in ts], ":", color=col, lw=1.0,
                        label="  no-angle baseline")
            ax.set_xticks(SHOTS)
            ax.set_xlabel("number of shots")
            ax.set_ylabel("PSNR (dB, luma, mean of views and scenes)")
            ax.set_title("Multi-shot reconstruction (cf. Marwah et al. 2013, Fig. 6)"
                         + ("" if nz == 0 else f", read noise {nz:g}"), fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6, loc="upper left", ncol=2)
            # insets: the first shot's tile of each pattern, then the jointly optimised 5-shot tiles
            insets = [(LABELS[pt].split(" (")[0], pattern_tiles(pt, 1, codes)[0]) for pt in PATTERNS
                      if pt != "optimised" or 1 in codes]
            if 5 in codes:
                insets += [(f"optimised, 5 shots: #{k + 1}", t) for k, t in enumerate(codes[5])]
            for i, (title, tile) in enumerate(insets):
                col, row = i % 5, i // 5
                a = fig.add_axes([0.04 + col * 0.19, 0.2 - row * 0.18, 0.13, 0.13])
                a.imshow(np.asarray(tile), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
                a.set_xticks([])
                a.set_yticks([])
                a.set_title(title, fontsize=7)
            side = fig.add_axes([0.71, 0.42, 0.28, 0.52])
            side.axis("off")
            lines = ["PSNR (dB) at " + ", ".join(map(str, SHOTS)) + " shots", ""]
            for pt in PATTERNS:
                vals = [t for t in table if t["pattern"] == pt and t["noise"] == nz]
                lines.append(LABELS[pt].split(" (")[0])
                lines.append("   OMP      " + "  ".join(f"{t['psnr']:.2f}" for t in vals))
                lines.append("   default  " + "  ".join(f"{t['default_psnr']:.2f}" for t in vals))
                lines.append("   no-angle " + "  ".join(f"{t['no_angle_psnr']:.2f}" for t in vals))
                lines.append("   LMMSE    " + "  ".join(f"{t['ridge_psnr']:.2f}" for t in vals))
                lines.append("   tau " + "  ".join(f"{t['tau']:.2f}" for t in vals))
            side.text(0, 1, "\n".join(lines), va="top", family="monospace", fontsize=7)
            fig.savefig(ctx.outdir / ("fig6_shots.png" if nz == 0 else f"fig6_shots_noise{nz:g}.png"), dpi=130)
            plt.close(fig)
        return shots_findings(table)


def shots_findings(table: list[dict]) -> list[str]:
    from lfsim.solve.reconstruct import DEFAULTS

    out = []
    for nz in sorted({t["noise"] for t in table}):
        tag = "noiseless" if nz == 0 else f"read noise {nz:g}"
        ts = [t for t in table if t["noise"] == nz and np.isfinite(t.get("default_psnr", np.nan))]
        if ts:
            out.append(f"({tag}) default reconstruction ({DEFAULTS['method']}) beside the baselines, dB at "
                       + "/".join(map(str, SHOTS)) + " shots: " + "; ".join(
                           f"{pt}: " + " / ".join(f"{t['default_psnr']:.2f}" for t in ts if t["pattern"] == pt)
                           + " (no-angle " + " / ".join(f"{t['no_angle_psnr']:.2f}" for t in ts if t["pattern"] == pt)
                           + ", LMMSE " + " / ".join(f"{t['ridge_psnr']:.2f}" for t in ts if t["pattern"] == pt)
                           + ", angular " + " / ".join(f"{t['default_angular_psnr']:+.2f}" for t in ts
                                                       if t["pattern"] == pt) + ")"
                           for pt in PATTERNS if any(t["pattern"] == pt for t in ts)) + ".")
            wins = [t for t in ts if t["default_psnr"] > t["no_angle_psnr"]]
            out.append(f"({tag}) the default reconstruction beats the no-angle photo of the same capture in "
                       f"{len(wins)} of {len(ts)} pattern/shot cells; the paper's OMP does in "
                       f"{sum(t['psnr'] > t['no_angle_psnr'] for t in ts)}.")
        P = {(t["pattern"], t["shots"]): t["psnr"] for t in table if t["noise"] == nz}
        rising = {pt: all(P[(pt, a)] < P[(pt, b)] for a, b in zip(SHOTS, SHOTS[1:]) if (pt, a) in P and (pt, b) in P)
                  for pt in PATTERNS}
        out.append(("AGREES" if all(rising.values()) else "DIFFERS") + f" ({tag}): PSNR rises with shots for "
                   + ", ".join(f"{pt} {'yes' if ok else 'no'} (" + " / ".join(f"{P[(pt, s)]:.2f}" for s in SHOTS
                                                                          if (pt, s) in P) + " dB)"
                               for pt, ok in rising.items()))
        g12 = [P[(pt, 2)] - P[(pt, 1)] for pt in PATTERNS if (pt, 1) in P and (pt, 2) in P]
        g25 = [P[(pt, 5)] - P[(pt, 2)] for pt in PATTERNS if (pt, 2) in P and (pt, 5) in P]
        if g12 and g25:
            ok = np.mean(g25) < np.mean(g12)
            out.append(("AGREES" if ok else "DIFFERS") + f" ({tag}): mean gain 1->2 shots {np.mean(g12):+.2f} dB, "
                       f"2->5 shots {np.mean(g25):+.2f} dB (paper: the gain from two to five shots is rather low).")
        if ("optimised", 1) in P and ("random", 2) in P:
            ok = P[("optimised", 1)] >= P[("random", 2)]
            out.append(("AGREES" if ok else "DIFFERS") + f" ({tag}): optimised single shot {P[('optimised', 1)]:.2f} dB "
                       f"vs random with two shots {P[('random', 2)]:.2f} dB (paper: optimised single shot matches "
                       "multi-shot quality of other patterns).")
        if ("optimised", 1) in P and ("random", 1) in P:
            out.append(f"({tag}) single shot: optimised {P[('optimised', 1)]:.2f} dB, random {P[('random', 1)]:.2f} dB, "
                       f"MURA {P.get(('mura', 1), float('nan')):.2f} dB, SoS {P.get(('sos', 1), float('nan')):.2f} dB.")
        if ("optimised", 5) in P and ("optimised", 1) in P:
            d = P[("optimised", 5)] - P[("optimised", 1)]
            others = [P[(pt, 5)] - P[(pt, 1)] for pt in PATTERNS if pt != "optimised" and (pt, 5) in P and (pt, 1) in P]
            out.append(("AGREES" if d < 1.0 else "DIFFERS")
                       + f" ({tag}): optimised masks gain {d:+.2f} dB from 1 to 5 shots, the others "
                       f"{np.mean(others):+.2f} dB on average (paper: more shots with optimised masks do not "
                       "improve quality significantly; taken here as a gain below 1 dB).")
    return out


if __name__ == "__main__":
    from lfsim.study import main

    main("shots")
