"""Paper-size reconstruction benchmark (Marwah et al. 2013, Sec. 5.2 scale).

Sensor 480 x 270, 5 x 5 views, 11 x 11 patches, ~5,000 atoms, tiled random mask, stride 1,
one channel.  Measures, in one process:

* lfsim's batched OMP (K = 16) on every patch, end to end through ``reconstruct``
  (solve + median merge), with its peak memory (RSS high-water mark);
* the GEMM-bound floor of that algorithm: K GEMMs of (patches x m) x (m x d), timed on
  this machine at the same shapes;
* lfsim's ORMP the same way;
* SPAMS' OMP (forward selection, the same algorithm as ORMP) and scikit-learn's
  ``orthogonal_mp`` on a random sample of the same patches (same effective dictionaries),
  extrapolated to all patches (stated in the output), with their support agreement;
* optionally (``--lasso``) the exact-L1 homotopy path over all patches, with its GEMM floor
  (path steps x one ``(1 x m) x (m x d)`` product per patch).

The dictionary is a random unit-norm one by default (timing does not depend on the atoms;
``--dictionary`` takes a learned one).  Prints a table and writes JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

import numpy as np


def rss_peak_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--patch", type=int, default=11)
    ap.add_argument("--atoms", type=int, default=5000)
    ap.add_argument("--sparsity", type=int, default=16)
    ap.add_argument("--sample", type=int, default=300, help="patches for the reference solvers")
    ap.add_argument("--lasso", action="store_true", help="also time the exact-L1 path on all patches")
    ap.add_argument("--lam", type=float, default=0.05)
    ap.add_argument("--dictionary")
    ap.add_argument("--json")
    a = ap.parse_args(argv)

    from lfsim.atoms import Dictionary
    from lfsim.io import Capture
    from lfsim.optics import get_design
    from lfsim.solve import reconstruct
    from lfsim.sparse import sparse_code
    from lfsim.sparse.ops import SharedMatrix

    rng = np.random.default_rng(0)
    V = U = 5
    p, d = a.patch, a.atoms
    n = p * p * V * U
    if a.dictionary:
        D = Dictionary.load(a.dictionary)
    else:
        A0 = rng.standard_normal((n, d)).astype(np.float32)
        D = Dictionary(A0 / np.linalg.norm(A0, axis=0), (p, p, V, U), {"kind": "random"})
    # a smooth random light field with parallax (content does not change the greedy cost)
    H, W = a.height, a.width
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    lf = np.empty((V, U, H, W, 1), np.float32)
    for v in range(V):
        for u in range(U):
            lf[v, u, :, :, 0] = 0.5 + 0.25 * np.sin(0.07 * (xx + u - 2)) * np.cos(0.05 * (yy + v - 2)) \
                + 0.1 * np.sin(0.31 * xx + 0.2 * yy)
    op = get_design("random").build((V, U, H, W))
    cap = Capture(op.forward(lf), op, {"benchmark": "paper-size"})
    load = os.getloadavg()
    print(f"paper-size problem: sensor {W}x{H}, {V}x{U} views, {p}x{p} patches (n = {n}), {d} atoms, "
          f"K = {a.sparsity}, stride 1, one channel; cores {os.cpu_count()}, load average {load[0]:.1f}", flush=True)

    # -- lfsim OMP end to end ----------------------------------------------------------------
    t0 = time.perf_counter()
    rec, rep = reconstruct(cap, D, method="atoms", solver="omp", sparsity=a.sparsity, stride=1, merge="median", flat_tol=0)
    t_omp = time.perf_counter() - t0
    N = rep["patches"]
    mem = rss_peak_gib()
    print(f"lfsim omp: {N} patches, {rep['distinct_patch_matrices']} distinct patch matrices, "
          f"solve {rep['time_solve_s']:.1f} s + median merge {rep['time_merge_s']:.1f} s = {t_omp:.1f} s; "
          f"peak RSS {mem:.2f} GiB", flush=True)

    t0 = time.perf_counter()
    _, rep_o = reconstruct(cap, D, method="atoms", solver="ormp", sparsity=a.sparsity, stride=1, merge="median", flat_tol=0)
    t_ormp = time.perf_counter() - t0
    print(f"lfsim ormp: solve {rep_o['time_solve_s']:.1f} s + median merge {rep_o['time_merge_s']:.1f} s = "
          f"{t_ormp:.1f} s", flush=True)

    # -- GEMM floor at the same shapes -----------------------------------------------------------
    m = p * p
    A = rng.standard_normal((m, d)).astype(np.float32)
    R = rng.standard_normal((1024, m)).astype(np.float32)  # a full-size batch: the best rate
    R @ A
    reps = 5
    t = time.perf_counter()
    for _ in range(reps):
        R @ A
    g = (time.perf_counter() - t) / reps
    gflops = 2 * R.shape[0] * m * d / g / 1e9
    floor = a.sparsity * N * 2 * m * d / (gflops * 1e9)
    print(f"GEMM floor: {a.sparsity} x ({N} x {m}) x ({m} x {d}) at {gflops:.0f} GFLOP/s = {floor:.1f} s", flush=True)

    # -- reference solvers on a sample ------------------------------------------------------------
    from lfsim.atoms.patches import SensorPatches

    Y = SensorPatches(cap.images.shape[:3], p, 1).forward(cap.images)[..., 0]
    pos = np.stack(np.meshgrid(np.arange(H - p + 1), np.arange(W - p + 1), indexing="ij"), -1).reshape(-1, 2)
    key = (5, 5)
    members = np.nonzero((pos[:, 0] % 11 == key[0]) & (pos[:, 1] % 11 == key[1]))[0]
    same = rng.choice(members, min(a.sample, len(members)), replace=False)
    # one effective dictionary (as the batched solver would use), a sample of its patches
    y0, x0 = pos[same[0]]
    Phi = op.patch_matrix(int(y0), int(x0), p)
    Aeff = SharedMatrix(Phi @ D.atoms)
    extra = {}
    Ys = (Y[same] / np.linalg.norm(Y[same], axis=1, keepdims=True)).astype(np.float32)
    # SPAMS' omp is forward selection (ORMP): its supports are compared with lfsim's ormp
    ours = {k: sparse_code(Aeff, Ys, k, sparsity=a.sparsity) for k in ("omp", "ormp")}
    for name, same_as in (("spams-omp", "ormp"), ("sklearn-omp", "omp")):
        try:
            t = time.perf_counter()
            r = sparse_code(Aeff, Ys, name, sparsity=a.sparsity)
            per = (time.perf_counter() - t) / len(same)
            agree = float(np.mean([(set(r.codes[i].indices) == set(ours[same_as].codes[i].indices))
                                   for i in range(len(same))]))
            extra[name] = {"per_patch_s": per, "extrapolated_s": per * N, "sample": len(same),
                           "support_agreement": agree, "compared_with": same_as}
            print(f"{name}: {per * 1e6:.0f} us/patch on {len(same)} patches -> extrapolated {per * N:.0f} s "
                  f"for {N} patches ({per * N / t_omp:.1f}x lfsim omp); same support as lfsim {same_as} on "
                  f"{agree:.0%}", flush=True)
        except Exception as e:  # noqa: BLE001 - a missing optional solver is reported, not fatal
            extra[name] = {"error": str(e)}
            print(f"{name}: unavailable ({e})")
    res = {"problem": {"width": W, "height": H, "views": [V, U], "patch": p, "atoms": d, "sparsity": a.sparsity,
                       "patches": N, "distinct_patch_matrices": rep["distinct_patch_matrices"]},
           "cores": os.cpu_count(), "loadavg_start": load, "lfsim_omp_s": t_omp, "lfsim_omp_solve_s": rep["time_solve_s"],
           "lfsim_omp_merge_s": rep["time_merge_s"], "lfsim_ormp_s": t_ormp, "gemm_gflops": gflops, "gemm_floor_s": floor,
           "peak_rss_gib": mem, "reference": extra}
    def save():
        if a.json:
            from lfsim.data import json_default
            from lfsim.output import write_json

            write_json(a.json, res, default=json_default, force=True)  # its own report, re-written as it grows

    save()  # the OMP figures are kept even if the long L1 run is interrupted
    if a.lasso:
        t = time.perf_counter()
        rec2, rep2 = reconstruct(cap, D, method="atoms", solver="lasso", lam=a.lam, stride=1, merge="median", flat_tol=0)
        tl = time.perf_counter() - t
        res["lfsim_lasso_s"] = tl
        steps = rep2["solve"]["iterations_mean"]
        res["lasso_steps_mean"] = steps
        res["lasso_gemm_floor_s"] = steps * N * 2 * m * d / (gflops * 1e9)
        print(f"lfsim lasso (exact homotopy, lam {a.lam}): solve {rep2['time_solve_s']:.1f} s + median merge "
              f"{rep2['time_merge_s']:.1f} s = {tl:.1f} s, {steps:.1f} path steps per patch "
              f"(GEMM floor {res['lasso_gemm_floor_s']:.1f} s); not converged {rep2['solve']['not_converged']}; "
              f"peak RSS {rss_peak_gib():.2f} GiB", flush=True)
    res["loadavg_end"] = os.getloadavg()
    print("\n| solver | seconds (all patches) | vs lfsim omp |\n|---|---|---|")
    print(f"| lfsim omp (measured) | {t_omp:.1f} | 1.0x |")
    print(f"| GEMM floor (omp) | {floor:.1f} | {floor / t_omp:.2f}x |")
    print(f"| lfsim ormp (measured) | {t_ormp:.1f} | {t_ormp / t_omp:.1f}x |")
    for k, v in extra.items():
        if "extrapolated_s" in v:
            print(f"| {k} (extrapolated from {v['sample']} patches) | {v['extrapolated_s']:.0f} | "
                  f"{v['extrapolated_s'] / t_omp:.1f}x |")
    if "lfsim_lasso_s" in res:
        print(f"| lfsim lasso homotopy (measured) | {res['lfsim_lasso_s']:.1f} | {res['lfsim_lasso_s'] / t_omp:.1f}x |")
        print(f"| GEMM floor (lasso path) | {res['lasso_gemm_floor_s']:.1f} | "
              f"{res['lasso_gemm_floor_s'] / t_omp:.1f}x |")
    save()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
