"""``lfsim demo``: the main job, end to end, on the embedded default scene.

1. render the ``cards`` scene's 5x5 light field with Mitsuba (ground truth, cached);
2. render the coded sensor image *physically*: every ray weighted by a random mask at shear
   s = 0.5 in front of the sensor (no Phi involved), plus a 12-bit sensor with read noise;
3. learn (first run, then cached) a dictionary of 7x7x5x5 light field atoms;
4. reconstruct the 4D light field from the one coded image, patch by patch (OMP);
5. score it against the ground truth, beside the 4D DCT under the same solver and the
   no-angle baseline (the mask divided out of the coded image, copied to every view);
6. write the ground truth, capture, reconstruction and a figure to the output folder.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from .apps.undappling import divide_mask
from .atoms.dictionary import Dictionary
from .atoms.training import analytic_dictionary, demo_dictionary, learn_dictionary
from .data import cache_dir
from .errors import LfsimError
from .output import check as check_output, write_json
from .io import write_lightfield
from .lightfield import Geometry, LightField
from .optics import get_design
from .pipeline import score
from .sensor import SensorModel
from .solve import reconstruct
from .viz.demo import demo_figure
from .render import render_lightfield
from .render import render_capture, render_lightfield


def _dictionary(verbose=True):
    try:
        return demo_dictionary(verbose=verbose)
    except LfsimError:
        # the real light fields are not on this machine: learn from rendered training scenes

        path = cache_dir() / "dictionaries" / "demo-rendered-7x7x5x5-1225-k8-c20000-e8-s0.npz"
        if path.is_file():
            return Dictionary.load(str(path))
        print(f"real light fields not found; learning atoms from rendered 'training' scenes (cached at {path})")
        lfs = [render_lightfield("training", size=(160, 120), spp=16, params={"seed": k}) for k in range(3)]
        D = learn_dictionary(lfs, patch=7, views=5, atoms=1225, coreset_size=20_000, random_count=200_000,
                             sparsity=8, epochs=8, seed=0, verbose=int(verbose))
        D.save(str(path), force=True)  # the cache's own file
        return D


#: what the demo writes; a folder holding report.json or nothing but these is the demo's own
DEMO_FILES = ("groundtruth.exr", "capture", "reconstruction.exr", "demo.png", "report.json")


def run_demo(outdir: str = "demo-out", quick: bool = False, force: bool = False) -> int:
    """The main job; ``outdir`` must be new, empty or a demo folder, which is re-written in place."""
    check_output(outdir, folder="report.json", reuse=True, own=DEMO_FILES)
    os.makedirs(outdir, exist_ok=True)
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

    scores, recs, times = {}, {}, {}
    for name, dic in (("atoms", D), ("dct", analytic_dictionary("dct", D.patch_shape))):
        t0 = time.perf_counter()
        rec, rep = reconstruct(cap, dic, solver="omp", sparsity=8, stride=1, merge="median", progress=True)
        times[name] = time.perf_counter() - t0
        recs[name] = rec.data
        scores[name] = score(gt.data, rec.data, border=D.patch_shape[0])
        scores[name]["time_reconstruct_s"] = times[name]
        scores[name]["patches"] = rep.get("patches") if isinstance(rep, dict) else None
    # the no-angle baseline: the mask divided out of the coded image, copied to every view
    photo = divide_mask(cap.images[0], cap.operator)
    scores["no-angle"] = score(gt.data, np.broadcast_to(photo, gt.data.shape), border=D.patch_shape[0])
    write_lightfield(os.path.join(outdir, "reconstruction.exr"), LightFieldLike(recs["atoms"], gt), force=True)
    s = scores["atoms"]
    print(f"4. reconstructed 5x5 views from one coded image with OMP (K = 8, stride 1, median merge) in "
          f"{times['atoms']:.1f} s -> {outdir}/reconstruction.exr")
    print(f"5. PSNR (linear, border {s['border_px']} px): {s['psnr_y_mean_views']:.2f} dB Y mean of views, "
          f"{s['psnr_rgb']:.2f} dB RGB, worst view {s['psnr_worst_view']:.2f} dB, SSIM {s['ssim_y_mean_views']:.3f}; "
          f"4D DCT under the same solver: {scores['dct']['psnr_y_mean_views']:.2f} dB; "
          f"no-angle baseline (mask divided out, copied to every view): {scores['no-angle']['psnr_y_mean_views']:.2f} dB")
    demo_figure(os.path.join(outdir, "demo.png"), gt.data, cap.images[0], recs["atoms"], recs["dct"], scores, force=True)
    write_json(os.path.join(outdir, "report.json"),
               {"scene": "cards", "size": size, "design": design.to_dict(), "tau": cap.operator.tau(),
                "scores": scores, "time_render_s": t_render, "time_capture_s": t_cap}, force=True)
    print(f"6. figure {outdir}/demo.png, report {outdir}/report.json; demo finished in {time.perf_counter() - t_all:.1f} s")
    return 0


def LightFieldLike(data, like):
    src = dict(like.geometry.source)
    src["reconstructed"] = True
    return LightField(data, Geometry(like.geometry.focus, like.geometry.aperture, like.geometry.pixel_pitch, src))
