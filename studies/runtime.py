"""Reconstruction error against run time (Pareto front).

One held-out light field (HCI "antinous", luma, 5x5 views) captured with one coded image
(random mask at an offset) is reconstructed with many configurations, varying one factor
at a time around a base (OMP, K = 8, stride 1, 5x5 patches, 2x dictionary): solver and its
sparsity K or L1 weight lambda, patch stride, patch size and dictionary size.  Wall time is
the reconstruction's own (capture excluded), measured on this machine; the Pareto front
(no configuration both faster and better) is marked.

    python studies/runtime.py              # or: lfsim study runtime [--full]
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from lfsim.data import shown_name
from lfsim.study import REAL_LIGHTFIELDS, Study, StudyConfig, register


@dataclass(frozen=True)
class RuntimeConfig(StudyConfig):
    """The runtime study's settings at the default size (:func:`_config`)."""

    scale: float = 0.25
    size: tuple[int, int] = (64, 64)
    coreset: int = 12000
    epochs: int = 6


def _config(full: bool) -> RuntimeConfig:
    if full:
        return RuntimeConfig(scale=0.5, size=(128, 128), coreset=30000, epochs=8)
    return RuntimeConfig()


def _grid() -> list[dict]:
    base = {"solver": "omp", "sparsity": 8, "lam": None, "stride": 1, "patch": 5, "overcompleteness": 2}
    cells = []

    def add(group, **kw):
        c = {**base, **kw, "group": group}
        if c not in cells:
            cells.append(c)

    for K in (2, 4, 8, 16):
        add("omp K", sparsity=K)
    for K in (4, 8, 16):
        add("ormp K", solver="ormp", sparsity=K)
    for lam in (0.003, 0.01, 0.03, 0.1):
        add("lasso lambda", solver="lasso", sparsity=None, lam=lam)
    for lam in (0.01, 0.03):
        add("fista lambda", solver="fista", sparsity=None, lam=lam, stride=2)
    for s in (2, 3, 5):
        add("stride (omp)", stride=s)
        add("stride (lasso)", solver="lasso", sparsity=None, lam=0.01, stride=s)
    for p in (3, 7):
        add("patch size", patch=p, overcompleteness=1 if p == 7 else 2)
    for o in (0.5, 1, 5):
        add("dictionary size", overcompleteness=o)
    return cells


@register
class Runtime(Study):
    configure = staticmethod(_config)
    name = "runtime"
    description = "PSNR against wall time across solvers, K / lambda, stride, patch and dictionary size, Pareto front"
    paper_claim = ("Reconstruction solves many small independent problems; the paper's exact L1 homotopy took ~18 h "
                   "per colour light field on 8 cores. No error-vs-time trade-off is reported.")
    runtime = "about 1.5 min on 2 idle cores, learning its 5 dictionaries included"
    data = ("dictionaries from illum-bikes_4_eslf, illum-IMG_0288_eslf, lytro1-img0001, timed on hci-antinous; "
            "rendered stand-ins where absent ('training' scenes for the training light fields, 'cards' for "
            "hci-antinous)")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        return _grid()

    def setup(self, ctx):
        from lfsim.study.kit import TEST, study_lightfield

        c = _config(ctx.full)
        ctx.shared["cfg"] = c
        ctx.shared["test"] = study_lightfield(TEST, 5, c.scale, size=c.size)
        ctx.shared["dicts"] = {}

    def _dict(self, p, o, ctx):
        from lfsim.study.kit import standard_dictionary

        c = ctx.shared["cfg"]
        key = (p, o)
        if key not in ctx.shared["dicts"]:
            D, _, _ = standard_dictionary(patch=p, views=5, atoms=int(round(o * p * p * 25)), coreset=c.coreset,
                                          epochs=c.epochs, scale=c.scale, log=ctx.log)
            ctx.shared["dicts"][key] = D
        return ctx.shared["dicts"][key]

    def run_cell(self, cell, ctx):
        from lfsim.pipeline import run
        from lfsim.metrics import lf_scores
        from lfsim.optics import get_design

        D = self._dict(cell["patch"], cell["overcompleteness"], ctx)
        lf = ctx.shared["test"]
        kw = {"method": "atoms", "solver": cell["solver"], "stride": cell["stride"], "merge": "median"}
        if cell["sparsity"] is not None:
            kw["sparsity"] = cell["sparsity"]
        if cell["lam"] is not None:
            kw["lam"] = cell["lam"]
        r = run(lf, get_design("random"), D, **kw, scored=False)
        rec, rep, _ = r.reconstruction.data, r.report, r.capture
        s = lf_scores(lf.data, rec, border=7)
        return {"psnr": s["psnr_rgb"], "psnr_worst_view": s["psnr_worst_view"], "seconds": rep["time_total_s"],
                "seconds_solve": rep["time_solve_s"], "atoms": D.d, "patches": rep["patches"],
                "iterations_mean": rep["solve"]["iterations_mean"], "border_px": 7,
                "load_average": os.getloadavg()[0]}

    def finish(self, rows, ctx):
        from lfsim import viz

        def label(r):
            par = f"K={r['sparsity']}" if r["lam"] is None else f"lam={r['lam']:g}"
            return f"{r['solver']} {par} s{r['stride']} p{r['patch']} {r['overcompleteness']:g}x"

        t = [r["seconds"] for r in rows]
        q = [r["psnr"] for r in rows]
        viz.pareto_plot(ctx.outdir / "runtime_pareto.png", t, q, [r["group"] for r in rows],
                        title=f"Reconstruction PSNR against wall time (held-out {shown_name('hci-antinous')}, 64x64, "
                              f"{os.cpu_count()} cores)",
                        labels=[label(r) for r in rows])
        front = viz.pareto_front(t, q)
        out = ["Pareto front (fastest to best): " + "; ".join(f"{label(rows[i])}: {rows[i]['psnr']:.2f} dB in "
                                                           f"{rows[i]['seconds']:.2f} s" for i in front) + "."]
        best = max(rows, key=lambda r: r["psnr"])
        fast = min(rows, key=lambda r: r["seconds"])
        out.append(f"Best PSNR {best['psnr']:.2f} dB ({label(best)}, {best['seconds']:.1f} s); fastest "
                   f"{fast['seconds']:.2f} s ({label(fast)}, {fast['psnr']:.2f} dB).")
        g = {}
        for r in rows:
            g.setdefault(r["group"], []).append(r)
        for name in ("stride (omp)", "stride (lasso)"):
            rs = sorted(g.get(name, []), key=lambda r: r["stride"])
            base = next((r for r in rows if r["solver"] == rs[0]["solver"] and r["stride"] == 1 and r["patch"] == 5
                         and r["overcompleteness"] == 2 and (r["sparsity"] == 8 or r["lam"] == 0.01)), None) if rs else None
            if base:
                rs = [base] + rs
                out.append(f"{name}: " + ", ".join(f"stride {r['stride']} {r['psnr']:.2f} dB / {r['seconds']:.2f} s"
                                                    for r in rs))
        omp8 = next((r for r in rows if r["solver"] == "omp" and r["sparsity"] == 8 and r["stride"] == 1
                     and r["patch"] == 5 and r["overcompleteness"] == 2), None)
        las = next((r for r in rows if r["solver"] == "lasso" and r["lam"] == 0.01 and r["stride"] == 1), None)
        if omp8 and las:
            out.append(f"Exact L1 (lasso, lambda=0.01) vs OMP K=8 at stride 1: {las['psnr'] - omp8['psnr']:+.2f} dB for "
                       f"{las['seconds'] / max(omp8['seconds'], 1e-9):.1f}x the time (prior measurement on this kind of "
                       f"machine: L1 about +1 dB over OMP). Figure: runtime_pareto.png.")
        la = [r.get("load_average") for r in rows if r.get("load_average") is not None]
        if la:
            out.append(f"Machine: {os.cpu_count()} cores, load average {min(la):.1f}-{max(la):.1f} while the cells ran "
                       f"(timings are comparable only at similar load).")
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("runtime")
