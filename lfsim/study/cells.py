"""The camera-design studies' shared kit (``designs`` and ``shots``): one configuration, the
held-out light fields and training patches, the cached dictionary and optimised codes, and one
cell's capture -> reconstruction -> scores beside the baselines.

Every cell is scored the same way (:func:`score`, a border of one patch): the paper's method
(:func:`evaluate_design`: OMP with a quarter of the measurements as atoms per patch, stride 1,
median merge), the testbed's default and the baselines of the same capture
(:func:`default_and_baselines`: the no-angle photo and the ridge LMMSE with training patches).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atoms.training import training_patches as _training_patches
from ..data import available
from ..design.maskfile import load_mask
from ..lightfield import Geometry, LightField
from ..metrics import lf_scores, luma
from ..pipeline import evaluate
from ..render import render_lightfield
from ..solve import no_angle, reconstruct
from ..solve.lmmse import ridge_reconstruct_lightfield
from ..solve.reconstruct import DEFAULTS
from .kit import TEST, TRAIN, prepared, real_lightfield, standard_dictionary, study_lightfield
from .runner import StudyConfig


@dataclass(frozen=True)
class DesignsConfig(StudyConfig):
    """The designs and shots studies' settings (:func:`config` gives the default and the paper's
    sizes; ``dataclasses.replace`` derives another)."""

    patch: int = 5
    views: int = 5
    atoms: int | None = None  # None: the learner's default for the patch size
    coreset: int = 12000
    scale: float = 0.25
    size: int = 64
    render_size: int = 96
    epochs: int = 6
    dict_sparsity: int = 6
    tile: int = 11
    tau: float = 0.5
    restarts: int = 3
    iterations: int = 150
    train_patches: int = 20000
    noises: tuple = (0.0, 0.005)
    spp: int = 16
    swaps: int = 40
    scenes: tuple = ("hci-antinous", "cards", "occluded")


def config(full: bool) -> DesignsConfig:
    """The default size, or the paper's (``full``: 11x11x5x5 atoms, 5000 of them, 128 px crops)."""
    if full:
        return DesignsConfig(patch=11, atoms=5000, coreset=50000, scale=0.5, size=128, render_size=192, epochs=10,
                             dict_sparsity=8, train_patches=40000, spp=64, swaps=200)
    return DesignsConfig()


def provenance(D) -> dict:
    """What a saved mask file records of the dictionary it was optimised for."""
    return {"dictionary": {"patch_shape": list(D.patch_shape), "atoms": D.d, **{k: v for k, v in D.meta.items()
                                                                                 if k != "relative_error"}}}


def sparsity_for(m: int) -> int:
    """OMP atoms per patch: a quarter of the measurements (6 for one 5x5 shot)."""
    return max(2, m // 4)


def load_dictionary(c: DesignsConfig, log=print):
    """The studies' learned dictionary (cached) and the seconds it took."""
    D, secs, _ = standard_dictionary(patch=c.patch, views=c.views, atoms=c.atoms, coreset=c.coreset,
                                     sparsity=c.dict_sparsity, epochs=c.epochs, scale=c.scale, log=log)
    return D, secs


def test_lightfields(c: DesignsConfig, log=print) -> dict:
    """Held-out light fields (V, U, size, size, 1) by scene name: luma, prepared as every study
    prepares them (:func:`lfsim.study.kit.prepared`).  A scene that cannot be had (the real one
    absent, a machine without a working renderer) is skipped with a line in the log."""
    out = {}
    s = c.size
    for name in c.scenes:
        if name == TEST:
            if available([TEST])[TEST]:
                out[name] = real_lightfield(TEST, c.views, c.scale, size=(s, s)).data
            else:
                log(f"  real light field {TEST!r} absent; its cells are skipped")
            continue
        try:
            lf = render_lightfield(name, views=c.views, size=(c.render_size, c.render_size), spp=c.spp)
        except Exception as e:  # a machine without a working Mitsuba still runs the real scene
            log(f"  rendered scene {name!r} unavailable ({type(e).__name__}: {e}); skipped")
            continue
        a = luma(lf.data)[..., None] if lf.data.shape[-1] == 3 else lf.data
        y0, x0 = (a.shape[2] - s) // 2, (a.shape[3] - s) // 2
        out[name] = prepared(np.ascontiguousarray(a[:, :, y0:y0 + s, x0:x0 + s]), mono=False)
    return out


def training_patches(c: DesignsConfig, n: int | None = None, seed: int = 1) -> np.ndarray:
    """Random (not coreset) training patches from the dictionary's training light fields."""
    lfs = [study_lightfield(s, c.views, c.scale) for s in TRAIN]
    return _training_patches(lfs, c.patch, int(n or c.train_patches), None,
                             np.random.default_rng(seed)).astype(np.float64)


def cached_codes(path: Path, build, log=print) -> dict:
    """Optimised codes kept as a mask file in the study folder (so a study resumes): read it when
    there, else ``build()`` an :class:`~lfsim.design.optimise.OptimisationResult` and save it."""
    if path.exists():
        return load_mask(str(path))
    t0 = time.perf_counter()
    res = build()
    path.parent.mkdir(parents=True, exist_ok=True)
    res.save(str(path), force=True)  # the cache's own file
    log(f"  {path.stem}: {res.note + '; ' if res.note else ''}{res.objective} {res.value_initial:.5g} -> {res.value:.5g} "
        f"in {time.perf_counter() - t0:.1f} s")
    return load_mask(str(path))


def evaluate_design(lf: np.ndarray, design, D, noise: float, seed: int = 7):
    """Capture, reconstruct with the paper's method and score with the testbed's loop
    (:func:`lfsim.pipeline.evaluate`).  Returns (report, reconstruction (V, U, H, W, C), capture)."""
    L = LightField(lf, Geometry(source={"study": "designs/shots"}), check=False)
    K = sparsity_for(design.shots * D.p * D.p)
    r = evaluate(L, design=design, dictionary=D, sensor=float(noise), method="atoms", sparsity=K, stride=1,
                 merge="median", seed=seed, with_lmmse=False)  # the ridge below uses training patches
    return r.report, r.reconstruction.data, r.capture


def default_and_baselines(lf, cap, D, X, noise: float) -> dict:
    """The testbed's default reconstruction of ``cap`` and the baselines of the same capture
    (no-angle photo, ridge LMMSE with training patches ``X``), scored with a border of one
    patch: ``default_*``, ``no_angle_*``, ``ridge_*`` and their seconds."""
    p = D.p
    out = {}
    t0 = time.perf_counter()
    dr, _ = reconstruct(cap, D, method=DEFAULTS["method"], stride=DEFAULTS["stride"])
    out.update({"default_" + k: v for k, v in score(lf, dr.data, p).items()})
    out["default_seconds"] = time.perf_counter() - t0
    out.update({"no_angle_" + k: v for k, v in score(lf, no_angle(cap.operator, cap.images), p).items()})
    t0 = time.perf_counter()
    rr = ridge_reconstruct_lightfield(cap.operator, cap.images, X, p, sigma=max(float(noise), 1e-3))
    out.update({"ridge_" + k: v for k, v in score(lf, rr, p).items()})
    out["ridge_seconds"] = time.perf_counter() - t0
    return out


def score(lf, rec, border) -> dict:
    """The cell's scores: ``psnr`` (luma, mean of views), worst and centre view, SSIM, angular PSNR."""
    s = lf_scores(lf, rec, border=border)
    return {"psnr": s["psnr_y_mean_views"], "psnr_worst_view": s["psnr_worst_view"],
            "psnr_centre_view": s["psnr_centre_view"], "ssim": s["ssim_y_mean_views"],
            "angular_psnr": s["angular_psnr_db"]}
