"""``lfsim demo``: the main job, end to end, on the embedded default scene.

1. render the ``cards`` scene's 5x5 light field with Mitsuba (ground truth, cached);
2. render the coded sensor image *physically*: every ray weighted by a random mask at shear
   s = 0.5 in front of the sensor (no Phi involved), plus a 12-bit sensor with read noise;
3. learn (first run, then cached) a dictionary of 7x7x5x5 light field atoms;
4. reconstruct the 4D light field from the one coded image with the default method (the
   disparity-aware sheared Gaussian scale mixture) and with the paper's atoms (OMP);
5. score both against the ground truth beside the baselines: the no-angle photo (the mask
   divided out of the coded image, copied to every view), the linear MMSE, and the 4D DCT
   under the same sparse solver, with angular scores;
6. write the ground truth, capture, reconstruction and a figure to the output folder.
"""

from __future__ import annotations

import os
import time

from .atoms.dictionary import Dictionary
from .atoms.training import analytic_dictionary, demo_dictionary, learn_dictionary
from .data import cache_dir
from .errors import LfsimError
from .output import check as check_output, claim_folder, write_json
from .io import write_lightfield
from .lightfield import Geometry, LightField
from .optics import get_design
from .pipeline import baselines, score, verdict, with_baselines
from .sensor import SensorModel
from .solve import no_angle, reconstruct
from .solve.reconstruct import DEFAULTS, describe_settings
from .viz.demo import demo_figure
from .render import render_capture, render_lightfield


def _dictionary(verbose=True):
    try:
        return demo_dictionary(verbose=verbose)
    except LfsimError:
        # the real light fields are not on this machine: learn from rendered training scenes

        path = cache_dir() / "dictionaries" / "demo-v2-rendered-7x7x5x5-1225-k8-c20000-e8-s0.npz"
        if path.is_file():
            return Dictionary.load(str(path))
        print(f"real light fields not found; learning atoms from rendered 'training' scenes (cached at {path})")
        lfs = [render_lightfield("training", size=(160, 120), spp=16, params={"seed": k}) for k in range(3)]
        D = learn_dictionary(lfs, patch=7, views=5, atoms=1225, coreset_size=20_000, random_count=200_000,
                             sparsity=8, epochs=8, seed=0, verbose=int(verbose))
        D.save(str(path), force=True)  # the cache's own file
        return D


#: what the demo writes; a folder with lfsim's stamp holding report.json, or nothing but these, is the
#: demo's own (an unstamped folder is the user's, whatever its files are called)
DEMO_FILES = ("groundtruth.exr", "capture", "reconstruction.exr", "demo.png", "report.json")


def run_demo(outdir: str = "demo-out", quick: bool = False, force: bool = False) -> int:
    """The main job; ``outdir`` must be new, empty or a demo folder, which is re-written in place."""
    check_output(outdir, folder="report.json", reuse=True, own=DEMO_FILES)
    claim_folder(outdir, "report.json")
    t_all = time.perf_counter()
    size = (160, 90) if quick else (240, 135)
    spp = 64
    t0 = time.perf_counter()
    gt = render_lightfield("cards", views=5, size=size, spp=spp, progress=True)
    t_render = time.perf_counter() - t0
    write_lightfield(os.path.join(outdir, "groundtruth.exr"), gt, force=True)
    print(f"1. ground truth: 'cards' scene, {gt.V}x{gt.U} views of {gt.W}x{gt.H} px at {spp} spp "
          f"in {t_render:.1f} s -> {outdir}/groundtruth.exr")

    design = get_design("random", shear=0.5)
    sensor = SensorModel(exposure=1.0 / max(float(gt.data.max()), 1e-6), read_noise=0.002, bits=12)
    t0 = time.perf_counter()
    cap = render_capture("cards", design, views=5, size=size, spp=4 * spp, seed=1, sensor=sensor, progress=True)
    t_cap = time.perf_counter() - t0
    cap.save(os.path.join(outdir, "capture"), force=True)
    print(f"2. coded capture rendered physically: mask at s = 0.5, {design.label()} tile {design.tile}, "
          f"tau = {cap.operator.tau():.3f}, 12-bit sensor, in {t_cap:.1f} s -> {outdir}/capture/")

    t0 = time.perf_counter()
    D = _dictionary()
    print(f"3. dictionary: {D.atoms.shape[1]} atoms of {'x'.join(map(str, D.patch_shape))} ready in {time.perf_counter() - t0:.1f} s")

    b = D.patch_shape[0]
    scores, recs, times = {}, {}, {}
    runs = (("default", D, {"method": DEFAULTS["method"], "stride": DEFAULTS["stride"]}),
            ("atoms", D, {"method": "atoms", "solver": "omp", "sparsity": 8, "stride": 1, "merge": "median"}),
            ("dct", analytic_dictionary("dct", D.patch_shape), {"method": "atoms", "solver": "omp", "sparsity": 8,
                                                                "stride": 1, "merge": "median"}))
    for name, dic, kw in runs:
        t0 = time.perf_counter()
        rec, rep = reconstruct(cap, dic, progress=True, **kw)
        times[name] = time.perf_counter() - t0
        recs[name] = rec.data
        scores[name] = {**score(gt.data, rec.data, border=b), "time_reconstruct_s": times[name], **kw}
    base = baselines(cap, gt, D, b, stride=DEFAULTS["stride"])
    recs["no-angle"] = no_angle(cap.operator, cap.images)
    scores["no-angle"], scores["lmmse"] = base["no_angle"], base["lmmse"]
    for name in ("default", "atoms", "dct"):
        scores[name] = with_baselines(scores[name], base)
    write_lightfield(os.path.join(outdir, "reconstruction.exr"), LightFieldLike(recs["default"], gt), force=True)
    print(f"4. reconstructed 5x5 views from one coded image with the default "
          f"{describe_settings(DEFAULTS['method'], DEFAULTS['stride'])} in {times['default']:.1f} s "
          f"-> {outdir}/reconstruction.exr; the paper's atoms (OMP K = 8, stride 1, median merge) in {times['atoms']:.1f} s")
    print(f"5. PSNR (linear, border {b} px), every result beside its baselines:")
    for name, label in (("default", DEFAULTS["method"]), ("atoms", "atoms (paper)"), ("dct", "4D DCT, same solver")):
        print(f"   {label:22s} {verdict(scores[name])}")
    print(f"   {'no-angle baseline':22s} {scores['no-angle']['psnr_y_mean_views']:.2f} dB (the mask divided out, "
          f"copied to every view); linear MMSE {scores['lmmse']['psnr_y_mean_views']:.2f} dB "
          f"(prior: {base['lmmse_prior']})")
    demo_figure(os.path.join(outdir, "demo.png"), gt.data, cap.images[0], recs, scores, DEFAULTS["method"], force=True)
    write_json(os.path.join(outdir, "report.json"),
               {"scene": "cards", "size": size, "design": design.to_dict(), "tau": cap.operator.tau(),
                "defaults": DEFAULTS, "scores": scores, "time_render_s": t_render, "time_capture_s": t_cap},
               default=float, force=True, manifest=True)
    print(f"6. figure {outdir}/demo.png, report {outdir}/report.json; demo finished in {time.perf_counter() - t_all:.1f} s")
    return 0


def LightFieldLike(data, like):
    src = dict(like.geometry.source)
    src["reconstructed"] = True
    return LightField(data, Geometry(like.geometry.focus, like.geometry.aperture, like.geometry.pixel_pitch, src))
