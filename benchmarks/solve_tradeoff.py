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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lightfield", default="hci-antinous")
    ap.add_argument("--scale", type=float, default=0.25)
    ap.add_argument("--dictionary", default="demo")
    ap.add_argument("--solvers", default="omp,ormp,lasso,fista")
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
    print("| solver | stride | PSNR Y (dB) | seconds | patches |\n|---|---|---|---|---|", flush=True)
    for solver in a.solvers.split(","):
        for s in strides:
            r = run_config(cap, lf, D, solver, s, sparsity=a.sparsity,
                           lam=a.lam if solver in ("lasso", "fista", "sklearn-lars", "spams-lasso") else None)
            rows.append(r)
            print(f"| {solver} | {s}{' (no overlap)' if s == D.p else ''} | {r['psnr']:.2f} | {r['seconds']:.1f} | "
                  f"{r['patches']} |", flush=True)
    if a.csv:
        with open(a.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if a.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for solver in a.solvers.split(","):
            rr = [r for r in rows if r["solver"] == solver]
            ax.plot([r["seconds"] for r in rr], [r["psnr"] for r in rr], "o-", label=solver)
            for r in rr:
                ax.annotate(str(r["stride"]), (r["seconds"], r["psnr"]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
        ax.set_xscale("log")
        ax.set_xlabel("reconstruction time (s)")
        ax.set_ylabel("PSNR, luma, mean of views (dB)")
        ax.set_title("error vs run time (labels: stride)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(a.plot, dpi=150)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
