"""Does a single coded shot recover parallax on light fields it was not trained on?

Leave-one-out over the real light fields that are present (``lfsim data``): each is captured
(random mask, s = 0.5, read noise 0.002, one shot, luma) at about 128 and 256 px on its
shorter side and reconstructed with priors learned from the *other* real light fields plus
two rendered ``training`` scenes (procedural textures only, so no test texture leaks in) at
the same pixel scale.  Rendered test scenes (other seeds, and ``cards``) with at least
1 px/view of disparity are scored with priors learned from all real light fields.

Every method is reported beside the no-angle baseline: Y-PSNR (mean of views, border 7 px),
the gain over no-angle, the angular PSNR and correlation, and its run time.  The oracle
bounds show where the limit lies: the linear MMSE with the test light field's *own* second
moments, and the sheared prior's posterior mean with the test's own best per-window
disparity.  Nothing is tuned on a test light field.

    python benchmarks/parallax_loo.py                  # both sizes, every method (~30 min)
    python benchmarks/parallax_loo.py --sizes 128 --no-atoms --json out.json
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lfsim.atoms import learn_dictionary
from lfsim.atoms.sheared import lambertian_fit
from lfsim.atoms.training import patch_moments
from lfsim.capture import simulate_capture
from lfsim.data import DATASETS, available
from lfsim.lightfield import LightField
from lfsim.optics import get_design
from lfsim.output import check, write_json
from lfsim.pipeline import score
from lfsim.sensor import SensorModel
from lfsim.solve import reconstruct
from lfsim.solve.baselines import no_angle
from lfsim.solve.sheared import reconstruct_sheared
from lfsim.study.kit import prepared, real_lightfield

BORDER = 7
METHODS = ("atoms", "atoms+mean", "lmmse", "sheared", "sheared-capture")


def scale_for(name: str, size: int) -> float:
    """The resampling that puts the shorter side of ``name`` at about ``size`` px."""
    short = {"hci-antinous": 512, "lytro1-img0001": 256, "illum-IMG_0288_eslf": 376, "illum-bikes_4_eslf": 376}[name]
    return size / short


def rendered(seed: int, size: int, disparity: float, scene: str = "training") -> np.ndarray:
    """A rendered luma light field whose planes span about +-``disparity`` px/view at ``size``."""
    from lfsim.render import render_lightfield

    aperture = 0.02 * disparity / (1.5 * size / 480)  # the scene states +-1.5 px/view at 480 px, aperture 0.02
    params = {"seed": seed, "real": False} if scene == "training" else {}
    lf = render_lightfield(scene, views=5, size=(size, size), spp=16, aperture=aperture, params=params)
    return prepared(lf.data)


def learn_prior(train: list, atoms: bool, seed: int = 0):
    """A prior file's content learned from ``train``: atoms (small), moments, sheared prior."""
    lfs = [LightField(a, check=False) for a in train]
    if atoms:
        return learn_dictionary(lfs, patch=7, views=5, atoms=1225, coreset_size=12_000, random_count=120_000,
                                sparsity=8, epochs=3, seed=seed)
    from lfsim.atoms import Dictionary
    from lfsim.atoms.bases import dct4
    from lfsim.atoms.sheared import train_sheared_prior

    return Dictionary(dct4((7, 7, 5, 5)), (7, 7, 5, 5), {"kind": "dct"}, patch_moments(lfs, 7, 50_000, seed),
                      train_sheared_prior(train, patch=7, seed=seed))


def evaluate_one(gt: np.ndarray, D, methods, oracle: bool) -> dict:
    cap = simulate_capture(LightField(gt, check=False), get_design("random", shear=0.5),
                           SensorModel(read_noise=0.002), seed=0)
    base = score(gt, no_angle(cap.operator, cap.images), BORDER)["psnr_y_mean_views"]
    out = {"no-angle": {"psnr": base, "gain": 0.0, "angular_psnr": 0.0, "angular_corr": 0.0, "seconds": 0.0}}

    def put(name, rec, sec):
        s = score(gt, rec, BORDER)
        out[name] = {"psnr": s["psnr_y_mean_views"], "gain": s["psnr_y_mean_views"] - base,
                     "angular_psnr": s["angular_psnr_db"], "angular_corr": s["angular_correlation"],
                     "seconds": round(sec, 2)}
        print(f"    {name:22s} {s['psnr_y_mean_views']:6.2f} dB  gain {out[name]['gain']:+6.2f}  angular "
              f"{s['angular_psnr_db']:+6.2f} dB / corr {s['angular_correlation']:+.2f}  {sec:6.1f} s", flush=True)

    for m in methods:
        if m.startswith("atoms") and D.meta.get("kind") != "learned":
            continue
        t0 = time.perf_counter()
        kw = {"solver": "omp", "sparsity": 8, "stride": 2} if m.startswith("atoms") else {"stride": 2}
        rec, _ = reconstruct(cap, D, method=m, **kw)
        put(m, rec.data, time.perf_counter() - t0)
    if oracle:
        from lfsim.atoms import Dictionary

        own = Dictionary(D.atoms, D.patch_shape, {}, patch_moments([gt], 7, 50_000, 0))
        t0 = time.perf_counter()
        rec, _ = reconstruct(cap, own, method="lmmse", stride=2)
        put("ORACLE lmmse own moments", rec.data, time.perf_counter() - t0)
        if D.sheared is not None:
            fit = lambertian_fit(gt, D.sheared.disparities, 7)
            t0 = time.perf_counter()
            rec, _ = reconstruct_sheared(cap, D.sheared, stride=2, oracle_disparity=fit["disparity"])
            put("ORACLE sheared own disparity", rec, time.perf_counter() - t0)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[128, 256], help="shorter side, px (default 128 256)")
    ap.add_argument("--no-atoms", action="store_true", help="skip learning 4D atoms per fold (the slow part)")
    ap.add_argument("--no-oracle", action="store_true", help="skip the oracle bounds")
    ap.add_argument("--no-rendered", action="store_true", help="skip the rendered test scenes")
    ap.add_argument("--json", help="write every number here")
    ap.add_argument("--force", action="store_true", help="replace an existing --json file")
    a = ap.parse_args(argv)
    if a.json:  # the output rule before any work (the file is rewritten after every light field)
        check(a.json, force=a.force, kind="json")
    names = [n for n, ok in available().items() if ok and n in DATASETS]
    methods = [m for m in METHODS if not (a.no_atoms and m.startswith("atoms"))]
    results = {"protocol": {"design": "random, s = 0.5", "noise": 0.002, "border": BORDER, "stride": 2,
                            "methods": methods}, "rows": []}
    if len(names) < 2:
        print(f"needs at least two real light fields for leave-one-out; present: {names or 'none'} "
              "(lfsim data); running the rendered scenes only")
    for size in a.sizes:
        lfs = {n: real_lightfield(n, 5, scale_for(n, size)).data for n in names}
        rtrain = [rendered(s, size, 1.5) for s in (0, 1)]
        folds = [(n, lfs[n], [lfs[k] for k in names if k != n] + rtrain) for n in names] if len(names) >= 2 else []
        if not a.no_rendered:
            allreal = list(lfs.values()) + rtrain
            folds += [(f"rendered-{s}-d{d:g}", rendered(s, size, d), allreal) for s, d in ((100, 1.0), (101, 2.0))]
            folds.append(("rendered-cards", rendered(0, size, 2.0, scene="cards"), allreal))
        for name, gt, train in folds:
            print(f"[{size} px] {name}: {gt.shape[3]}x{gt.shape[2]}, training on {len(train)} light fields", flush=True)
            t0 = time.perf_counter()
            D = learn_prior(train, atoms=not a.no_atoms)
            print(f"    prior learned in {time.perf_counter() - t0:.1f} s", flush=True)
            r = evaluate_one(gt, D, methods, oracle=not a.no_oracle)
            results["rows"].append({"size": size, "lightfield": name, "shape": list(gt.shape), "results": r})
            if a.json:
                write_json(a.json, results, default=float, force=True if results["rows"][1:] else a.force)
    # summary: per size, real light fields only
    print("\nsummary (real light fields; target: angular PSNR > 0 dB and gain >= +0.5 dB on at least 3 of 4)")
    for size in a.sizes:
        rows = [r for r in results["rows"] if r["size"] == size and not r["lightfield"].startswith("rendered")]
        for m in methods:
            vals = [r["results"][m] for r in rows if m in r["results"]]
            if not vals:
                continue
            ok = sum(v["gain"] >= 0.5 and v["angular_psnr"] > 0 for v in vals)
            print(f"  {size} px {m:16s} mean gain {np.mean([v['gain'] for v in vals]):+6.2f} dB, "
                  f"meets the target on {ok} of {len(vals)}")
        rr = [r for r in results["rows"] if r["size"] == size and r["lightfield"].startswith("rendered")]
        for m in methods:
            vals = [r["results"][m]["gain"] for r in rr if m in r["results"]]
            if vals:
                print(f"  {size} px rendered {m:16s} gains " + ", ".join(f"{v:+.2f}" for v in vals)
                      + " dB (target >= +3 dB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
