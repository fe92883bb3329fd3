"""Error against run time: PSNR vs seconds for every solver and stride on one capture.

The capture: a shared real light field (HCI 'antinous', central 5 x 5 views, resampled),
random tiled mask, no noise.  The dictionary: the cached demo dictionary (learned on other
light fields) unless ``--dictionary`` is given.  Writes a table (Markdown on stdout, CSV
with ``--csv``) and a plot (``--plot``).  Each cell is one call of
:func:`lfsim.pipeline.run_config`.
"""

from __future__ import annotations

import argparse
import csv
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lightfield", default="hci-antinous")
    ap.add_argument("--scale", type=float, default=0.25)
    ap.add_argument("--dictionary", default="demo")
    ap.add_argument("--solvers", default="omp,ormp,lasso,fista", help="sparse coders of the paper's method")
    ap.add_argument("--methods", default="sheared-capture,lmmse",
                    help="other reconstructions, each at the same strides (the no-angle photo is always printed)")
    ap.add_argument("--strides", default="1,2,3,4,p", help="'p' = no overlap")
    ap.add_argument("--sparsity", type=int, default=8)
    ap.add_argument("--lam", type=float, default=0.02)
    ap.add_argument("--channels", type=int, default=3, help="1 = green only (faster)")
    ap.add_argument("--csv")
    ap.add_argument("--plot")
    a = ap.parse_args(argv)

    from lfsim.atoms.training import load_lightfield, resolve_dictionary
    from lfsim.capture import simulate_capture
    from lfsim.data import shared_lightfield
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel
    from lfsim.pipeline import run_config

    lf = load_lightfield(str(shared_lightfield(a.lightfield)), views=5, scale=a.scale)
    if a.channels == 1 and lf.shape[-1] == 3:
        lf = LightField(lf.data[..., 1:2], lf.geometry)
    D = resolve_dictionary(a.dictionary, (7, 7, 5, 5))
    cap = simulate_capture(lf, get_design("random"), SensorModel(), seed=0)
    strides = [D.p if s == "p" else int(s) for s in a.strides.split(",")]
    rows = []
    print(f"capture: {a.lightfield} at scale {a.scale}, {lf.shape}; dictionary {D}")
    from lfsim.pipeline import score
    from lfsim.solve import no_angle

    t0 = time.perf_counter()
    na = score(lf, no_angle(cap.operator, cap.images), D.p)
    print(f"no-angle photo: {na['psnr_y_mean_views']:.2f} dB in {time.perf_counter() - t0:.3f} s")
    print("| method | stride | PSNR Y (dB) | gain over no-angle | angular PSNR (dB) | seconds |\n"
          "|---|---|---|---|---|---|", flush=True)
    configs = [("atoms", s) for s in a.solvers.split(",") if s] + [(m, m) for m in a.methods.split(",") if m]
    for method, solver in configs:
        for s in strides:
            kw = {"stride": s}
            if method == "atoms":
                kw.update(solver=solver, sparsity=a.sparsity, merge="median",
                          lam=a.lam if solver in ("lasso", "fista", "sklearn-lars", "spams-lasso") else None)
            r = run_config(cap, lf, D, method, **kw)
            r["gain_over_no_angle"] = r["psnr"] - na["psnr_y_mean_views"]
            rows.append(r)
            name = f"atoms, {solver}" if method == "atoms" else method
            print(f"| {name} | {s}{' (no overlap)' if s == D.p else ''} | {r['psnr']:.2f} | "
                  f"{r['gain_over_no_angle']:+.2f} | {r['angular_psnr']:+.2f} | {r['seconds']:.1f} |", flush=True)
    if a.csv:
        with open(a.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if a.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        for _, solver in configs:
            rr = [r for r in rows if r["solver"] == solver]
            ax.plot([r["seconds"] for r in rr], [r["psnr"] for r in rr], "o-",
                    label=solver if solver in a.methods.split(",") else f"atoms ({solver})")
            for r in rr:
                ax.annotate(str(r["stride"]), (r["seconds"], r["psnr"]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
        ax.axhline(na["psnr_y_mean_views"], color="k", ls="--", lw=1, label="no-angle photo")
        ax.set_xscale("log")
        ax.set_xlabel("reconstruction time (s)")
        ax.set_ylabel("PSNR, luma, mean of views (dB)")
        ax.set_title("error vs run time, one coded shot (labels: stride)", fontsize=10)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(a.plot, dpi=150)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
