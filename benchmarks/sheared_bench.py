"""Cost model of the default reconstruction (``sheared-capture``): time per stage, arithmetic,
the GEMM-bound floor measured in the same run, peak memory, and the paper's OMP beside it.

Cases (all 5x5 views, random mask at s = 0.5, read noise 0.002, RGB, stride 2):

* ``demo``   - the demo's own physically rendered capture (240x135, ``demo-out/capture`` when
  ``make demo`` has run; else the cached ``cards`` render captured by simulation);
* ``hci128``, ``hci256`` - the HCI light field (``lfsim data``) resampled to 128 / 256 px;
* ``paper``  - the paper's sensor size, 480x270 (HCI at full scale, centre crop);

each with 1, 2 and 5 shots (``--shots``).  Every case runs in its own process, so the peak
resident memory (RSS high-water mark) is the case's own.  The floor is the case's arithmetic
(products counted by the reconstruction itself, ``info['gflop']``) at the rate of one large
float32 GEMM on all cores, measured in the same run; the ratio is the wall time over it.

    python benchmarks/sheared_bench.py                        # every case (~10 min on 2 cores)
    python benchmarks/sheared_bench.py --cases hci128 --shots 1,5 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

CASES = ("demo", "hci128", "hci256", "paper")


def gemm_rate(size: int = 2048, reps: int = 3) -> float:
    """GFLOP/s of one float32 (size x size) GEMM on all cores (the best of ``reps``)."""
    a = np.random.default_rng(0).random((size, size), np.float32)
    a @ a
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - t)
    return 2.0 * size ** 3 / best / 1e9


def make_capture(case: str, shots: int):
    from lfsim.capture import simulate_capture
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel
    from lfsim.study.kit import real_lightfield

    design = get_design("random", shear=0.5, shots=shots)
    if case == "demo":
        from lfsim.io import Capture

        if shots == 1 and os.path.isfile(os.path.join("demo-out", "capture", "capture.json")):
            return Capture.load(os.path.join("demo-out", "capture")), "demo-out/capture (rendered)"
        from lfsim.render import render_lightfield

        gt = render_lightfield("cards", views=5, size=(240, 135), spp=64)
        sensor = SensorModel(exposure=1.0 / max(float(gt.data.max()), 1e-6), read_noise=0.002, bits=12)
        return simulate_capture(gt, design, sensor, seed=1), "cards render, simulated capture"
    if case in ("hci128", "hci256"):
        lf = real_lightfield("hci-antinous", 5, int(case[3:]) / 512, mono=False)
    elif case == "paper":
        lf = real_lightfield("hci-antinous", 5, 1.0, mono=False, size=(270, 480))
    else:
        raise SystemExit(f"unknown case {case!r}; one of {', '.join(CASES)}")
    return simulate_capture(lf, design, SensorModel(read_noise=0.002), seed=0), "hci-antinous, simulated"


def one(case: str, shots: int, omp: bool) -> dict:
    """One case in this process: the default, then (``omp``) the paper's OMP."""
    from lfsim.atoms.training import demo_dictionary
    from lfsim.solve import reconstruct
    from lfsim.solve.reconstruct import DEFAULTS

    cap, source = make_capture(case, shots)
    S, H, W, C = np.asarray(cap.images).shape
    t0 = time.perf_counter()
    _, rep = reconstruct(cap, None, method=DEFAULTS["method"], stride=DEFAULTS["stride"])
    t_def = time.perf_counter() - t0
    rss_def = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    out = {"case": case, "shots": shots, "size": [W, H], "channels": C, "source": source, "time_s": t_def,
           "gflop": rep.get("gflop"), "peak_rss_gib": rss_def,
           "stages_s": {k[5:-2]: rep[k] for k in rep if k.startswith("time_") and k.endswith("_s")
                        and k not in ("time_solve_s", "time_merge_s", "time_total_s")},
           "classes_per_window": rep.get("classes_per_window"), "threads": rep.get("threads")}
    if omp:
        D = demo_dictionary(verbose=False)
        t0 = time.perf_counter()
        reconstruct(cap, D, method="atoms", solver="omp", sparsity=DEFAULTS["sparsity"], stride=DEFAULTS["stride"])
        out["time_omp_s"] = time.perf_counter() - t0
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--shots", default="1,2,5")
    ap.add_argument("--no-omp", action="store_true", help="leave out the paper's OMP")
    ap.add_argument("--json")
    ap.add_argument("--one", nargs=2, metavar=("CASE", "SHOTS"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one:
        print(json.dumps(one(a.one[0], int(a.one[1]), not a.no_omp)))
        return 0
    rate = gemm_rate()
    print(f"GEMM floor rate: {rate:.0f} GFLOP/s (float32 2048^2, all cores)\n")
    print(f"{'case':8s} {'shots':>5s} {'size':>9s} {'default':>9s} {'GFLOP':>7s} {'floor':>7s} {'ratio':>6s} "
          f"{'peak RSS':>9s} {'OMP':>8s}  stages (s)")
    rows = []
    for case in a.cases.split(","):
        for shots in (int(s) for s in a.shots.split(",")):
            cmd = [sys.executable, __file__, "--one", case, str(shots)] + (["--no-omp"] if a.no_omp else [])
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode:
                print(f"{case:8s} {shots:5d}  failed: {(r.stderr or r.stdout).strip().splitlines()[-1]}")
                continue
            row = json.loads(r.stdout.strip().splitlines()[-1])
            row["floor_s"] = row["gflop"] / rate
            row["ratio"] = row["time_s"] / row["floor_s"]
            rows.append(row)
            st = ", ".join(f"{k} {v:.2f}" for k, v in row["stages_s"].items())
            omp = f"{row['time_omp_s']:7.1f}s" if "time_omp_s" in row else "      -"
            print(f"{case:8s} {shots:5d} {row['size'][0]:>4d}x{row['size'][1]:<4d} {row['time_s']:8.1f}s "
                  f"{row['gflop']:7.1f} {row['floor_s']:6.2f}s {row['ratio']:6.1f} {row['peak_rss_gib']:7.2f}GiB "
                  f"{omp}  {st}", flush=True)
    if a.json:
        from lfsim.output import write_json

        write_json(a.json, {"gemm_gflops": rate, "rows": rows}, force=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
