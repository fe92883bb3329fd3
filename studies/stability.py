"""Numerical stability on stiff and extreme cases.

The whole loop (capture, reconstruct, score) on a small held-out light field (HCI
"antinous", luma, 5x5 views) across extremes: shear s from 0 to 1, mask transmission tau
from 0.05 to 1, read noise from 0 to heavy, very dark, saturated and high-dynamic-range
scenes, lambda and K extremes, near-singular patch matrices (pinholes, mask on the sensor,
a mask that blocks almost everything), and invalid input.  For each case: whether the
result is finite, its PSNR next to the base case, and what the program told the user
(the error message, or the warnings raised).

    python studies/stability.py            # or: lfsim study stability [--full]
"""

from __future__ import annotations

import warnings

import numpy as np

from lfsim.data import shown_name
from lfsim.study import REAL_LIGHTFIELDS, Study, register


def _cases() -> list[dict]:
    c = [{"case": "base", "family": "base"}]
    c += [{"case": f"shear s={s:g}", "family": "shear", "shear": s} for s in (0.0, 0.05, 0.25, 0.75, 0.95, 1.0)]
    # with read noise, so that light efficiency matters (noise-free, a scaled mask is equivalent)
    c += [{"case": f"tau={t:g}, read noise 0.01", "family": "tau", "tau": t, "noise": 0.01}
          for t in (0.05, 0.15, 0.3, 0.5, 0.75, 1.0)]
    c += [{"case": f"read noise {n:g}", "family": "noise", "noise": n} for n in (0.001, 0.01, 0.05, 0.2, 1.0)]
    c += [{"case": "dark scene (x1e-3)", "family": "scene", "gain": 1e-3},
          {"case": "very dark scene (x1e-7)", "family": "scene", "gain": 1e-7},
          {"case": "saturated (exposure x8)", "family": "scene", "exposure": 8.0},
          {"case": "high dynamic range (x100 highlight)", "family": "scene", "hdr": 100.0},
          {"case": "all black scene", "family": "scene", "gain": 0.0}]
    c += [{"case": f"lasso lambda={l:g}", "family": "lambda", "solver": "lasso", "lam": l} for l in (0.0, 1e-6, 0.5, 10.0)]
    c += [{"case": f"fista lambda={l:g}", "family": "lambda", "solver": "fista", "lam": l} for l in (0.0, 10.0)]
    c += [{"case": f"omp K={k}", "family": "K", "sparsity": k} for k in (1, 25, 200)]
    c += [{"case": "pinhole mask (most rays blocked)", "family": "singular", "design": "pinhole"},
          {"case": "mask blocking 99.9 % (custom)", "family": "singular", "design": "nearly-opaque"},
          {"case": "coded aperture (rank <= 1 per pixel pattern)", "family": "singular", "design": "coded-aperture"},
          {"case": "open camera (no coding)", "family": "singular", "design": "open"}]
    c += [{"case": "NaN in the capture", "family": "invalid", "nan": True},
          {"case": "negative lambda", "family": "invalid", "solver": "lasso", "lam": -1.0},
          {"case": "tau = 0", "family": "invalid", "tau": 0.0},
          {"case": "shear s = 1.5", "family": "invalid", "shear": 1.5}]
    return c


@register
class Stability(Study):
    name = "stability"
    description = "Numerical stability across extremes: shear, tau, noise, dark/saturated/HDR scenes, lambda/K, singular masks"
    paper_claim = ("No claim in the paper; required behaviour: every case either gives a finite light field or stops "
                   "with a one-line reason, never NaN/Inf or a traceback.")
    runtime = "3.5 min on 2 cores shared with other jobs (dictionary cached)"
    data = ("dictionary from illum-bikes_4_eslf, illum-IMG_0288_eslf, lytro1-img0001, perturbed captures of "
            "hci-antinous; rendered stand-ins where absent ('training' scenes for the training light fields, "
            "'cards' for hci-antinous)")
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        return _cases()

    def setup(self, ctx):
        from lfsim.study.kit import TEST, study_lightfield, standard_dictionary

        size = (96, 96) if ctx.full else (48, 48)
        ctx.shared["test"] = study_lightfield(TEST, 5, 0.25, size=size)
        D, _, _ = standard_dictionary(patch=5, views=5, log=ctx.log)
        ctx.shared["D"] = D

    def run_cell(self, cell, ctx):
        import time

        from lfsim.capture import simulate_capture
        from lfsim.errors import LfsimError
        from lfsim.lightfield import LightField
        from lfsim.metrics import lf_scores
        from lfsim.optics import get_design
        from lfsim.sensor import SensorModel
        from lfsim.solve import reconstruct

        gt = ctx.shared["test"].data.copy()
        if "gain" in cell:
            gt = gt * cell["gain"]
        if "hdr" in cell:
            H, W = gt.shape[2:4]
            gt[:, :, H // 3:H // 2, W // 3:W // 2] *= cell["hdr"]
        status, message, finite, score, rel, t = "ok", "", None, None, None, 0.0
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                d = cell.get("design", "random")
                over = {}
                if "shear" in cell:
                    over["shear"] = cell["shear"]
                if "tau" in cell:
                    over["transmission"] = cell["tau"]
                if d == "nearly-opaque":
                    tile = np.zeros((11, 11), np.float32)
                    tile[5, 5] = 1.0
                    tile[0, 0] = 1e-3
                    design = get_design("custom", mask_tile=tile)
                else:
                    design = get_design(d, **over)
                sensor = SensorModel(read_noise=cell.get("noise", 0.0), exposure=cell.get("exposure", 1.0),
                                     saturate=True)
                cap = simulate_capture(LightField(gt, check=False), design, sensor, seed=0)
                if cell.get("nan"):
                    cap.images[0, 3, 3, 0] = np.nan
                kw = {"method": "atoms", "solver": cell.get("solver", "omp"), "stride": 1, "merge": "median"}
                if kw["solver"] == "omp":
                    kw["sparsity"] = cell.get("sparsity", 8)
                else:
                    kw["lam"] = cell["lam"]
                t0 = time.perf_counter()
                rec, rep = reconstruct(cap, ctx.shared["D"], **kw)
                t = time.perf_counter() - t0
                finite = bool(np.isfinite(rec.data).all())
                peak = max(float(gt.max()), 1e-30)
                ref = gt / peak
                out = rec.data / peak / (cell.get("exposure", 1.0) if False else 1.0)
                if finite:
                    score = lf_scores(np.clip(ref, 0, 1), np.clip(out, 0, 1), border=5)["psnr_rgb"]
                    err = float(np.linalg.norm(rec.data - gt) / max(np.linalg.norm(gt), 1e-30))
                    rel = err
                flat, dark = rep.get("flat", 0), rep.get("dark", 0)
                message = f"solved {rep.get('solved', 0)}, flat {flat}, dark {dark} patches"
                if rep.get("solve", {}).get("not_converged"):
                    message += f"; {rep['solve']['not_converged']} patches not converged"
            except LfsimError as e:
                status, message = "refused", f"LfsimError: {e}"
            except Exception as e:  # a crash is a finding, not a study failure
                status, message = "crashed", f"{type(e).__name__}: {e}"
        warn = "; ".join(sorted({str(w.message).splitlines()[0][:120] for w in caught}))
        return {"status": status, "finite": finite, "psnr": score, "relative_error": rel, "seconds": t,
                "message": message[:300], "warnings": warn[:300]}

    def finish(self, rows, ctx):
        from lfsim import viz

        base = next((r for r in rows if r["case"] == "base"), None)
        fams = {}
        for r in rows:
            fams.setdefault(r["family"], []).append(r)
        for fam, key, xl in (("shear", "shear", "shear s"), ("tau", "tau", "mask transmission tau"),
                             ("noise", "noise", "read noise (normalised)")):
            rs = [r for r in fams.get(fam, []) if r["psnr"] is not None]
            if rs:
                viz.line_plot(ctx.outdir / f"stability_{fam}.png", {"PSNR": ([r[key] for r in rs], [r["psnr"] for r in rs])},
                              xl, "PSNR (dB)", f"Stability: {fam}", logx=fam == "noise")
        out = []
        bad = [r for r in rows if r["status"] == "crashed" or r["finite"] is False]
        refused = [r for r in rows if r["status"] == "refused"]
        out.append(f"{len(rows)} cases: {sum(r['status'] == 'ok' for r in rows)} finished with finite output, "
                   f"{len(refused)} refused with a message, {len(bad)} crashed or produced NaN/Inf"
                   + (": " + ", ".join(r["case"] for r in bad) if bad else "") + ".")
        if base:
            out.append(f"Base (random mask, s=0.5, tau=0.5, no noise, OMP K=8, 48x48 held-out {shown_name('hci-antinous')}): "
                       f"{base['psnr']:.2f} dB.")
        for fam in ("shear", "tau", "noise", "scene", "lambda", "K", "singular"):
            rs = fams.get(fam, [])
            if rs:
                out.append(f"{fam}: " + "; ".join(
                    f"{r['case']}: " + (f"{r['psnr']:.2f} dB" if r["psnr"] is not None else r["status"])
                    + (f" [{r['warnings']}]" if r["warnings"] else "") for r in rs))
        for r in fams.get("invalid", []) + [r for r in rows if r["status"] != "ok" and r["family"] != "invalid"]:
            out.append(f"{r['case']}: {r['status']} - {r['message']}")
        figs = [f"stability_{f}.png" for f in ("shear", "tau", "noise") if (ctx.outdir / f"stability_{f}.png").exists()]
        out.append(f"Figures: {', '.join(figs)}.")
        return out


if __name__ == "__main__":
    from lfsim.study import main

    main("stability")
