"""Render benchmark: time, peak memory and noise of light field and physical capture renders.

Cases (each timed in its own process, so the peak resident memory is the case's own):

* a 5 x 5 light field of ``cards`` (direct-lit, max_depth 1) at 480 x 270 per view;
* a physically rendered 480 x 270 capture of ``cards`` through the ``random`` mask design
  (point aperture, and the whole aperture open);

each at 16, 64 and 256 spp, with the noise level: the relative RMS difference to a
high-spp reference (1024 spp for light fields, 4096 for captures; cached, so rendered once).

Usage::

    python benchmarks/render_bench.py [--spp 16 64 256] [--size 480 270] [--ref-spp 1024] [--json out.json]

Target on a 2-core machine: the 64-spp light field in under 30 s wall.  The 1-minute load
average is printed with each case: wall times are only comparable on an otherwise idle machine
(``cpu_s`` counts the render threads' CPU time).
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


def run_case(kind: str, spp: int, size, seed: int = 1) -> dict:
    from lfsim.render import render_capture, render_lightfield
    from lfsim.render.setup import init

    st = init()
    t0 = time.perf_counter()
    c0 = time.process_time()
    if kind == "lightfield":
        out = render_lightfield("cards", views=5, size=size, spp=spp, seed=seed, cache=False).data
    else:
        ap = "open" if kind == "capture-open" else "points"
        out = render_capture("cards", "random", views=5, size=size, spp=spp, seed=seed, aperture_model=ap,
                             cache=False).images
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    path = os.environ.get("LFSIM_BENCH_OUT")
    if path:
        np.save(path, out)
    return {"kind": kind, "spp": spp, "wall_s": wall, "cpu_s": cpu, "variant": st.variant, "threads": st.threads,
            "peak_rss_mb": _peak_rss_mb(), "load_avg_1min": os.getloadavg()[0]}


def _peak_rss_mb() -> float:
    """This process's peak resident memory (VmHWM; ru_maxrss survives exec on Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def reference(kind: str, spp: int, size) -> np.ndarray:
    from lfsim.render import render_capture, render_lightfield

    if kind == "lightfield":
        return render_lightfield("cards", views=5, size=size, spp=spp, seed=999).data
    ap = "open" if kind == "capture-open" else "points"
    return render_capture("cards", "random", views=5, size=size, spp=spp, seed=999, aperture_model=ap).images


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spp", type=int, nargs="+", default=[16, 64, 256])
    ap.add_argument("--size", type=int, nargs=2, default=[480, 270])
    ap.add_argument("--ref-spp", type=int, default=1024, help="light field reference spp (captures use 4x)")
    ap.add_argument("--kinds", nargs="+", default=["lightfield", "capture-points", "capture-open"])
    ap.add_argument("--json")
    ap.add_argument("--case", nargs=2, metavar=("KIND", "SPP"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    size = tuple(a.size)
    if a.case:
        print("BENCH " + json.dumps(run_case(a.case[0], int(a.case[1]), size)))
        return 0
    rows = []
    tmp = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"lfsim-bench-{os.getpid()}.npy")
    for kind in a.kinds:
        t0 = time.perf_counter()
        ref = reference(kind, a.ref_spp if kind == "lightfield" else 4 * a.ref_spp, size).astype(np.float64)
        print(f"reference {kind}: {time.perf_counter() - t0:.1f} s (cached after the first run)", flush=True)
        for spp in a.spp:
            env = dict(os.environ, LFSIM_BENCH_OUT=tmp)
            r = subprocess.run([sys.executable, __file__, "--case", kind, str(spp), "--size", *map(str, size)],
                               capture_output=True, text=True, env=env)
            line = [ln for ln in r.stdout.splitlines() if ln.startswith("BENCH ")]
            if r.returncode or not line:
                print(r.stderr[-2000:], file=sys.stderr)
                return 1
            row = json.loads(line[0][6:])
            img = np.load(tmp).astype(np.float64)
            row["rel_rms_noise"] = float(np.sqrt(np.mean((img - ref) ** 2)) / np.sqrt(np.mean(ref ** 2)))
            rows.append(row)
            print(f"{kind:15s} {spp:5d} spp  wall {row['wall_s']:7.2f} s  cpu {row['cpu_s']:7.2f} s  "
                  f"peak RSS {row['peak_rss_mb']:7.1f} MB  noise {100 * row['rel_rms_noise']:6.2f} %  "
                  f"(load {row['load_avg_1min']:.1f})", flush=True)
    if os.path.exists(tmp):
        os.remove(tmp)
    lf64 = [r for r in rows if r["kind"] == "lightfield" and r["spp"] == 64]
    if lf64:
        ok = lf64[0]["wall_s"] < 30
        print(f"target: 5x5 x {size[0]}x{size[1]} light field at 64 spp in {lf64[0]['wall_s']:.1f} s wall "
              f"({'meets' if ok else 'misses'} the 30 s target; {lf64[0]['threads']} threads, {lf64[0]['variant']})")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"size": size, "rows": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
