"""Error against run time: one (solver, stride) configuration on a fixed capture."""

from __future__ import annotations

import time

from ..metrics import lf_scores


def run_config(capture, reference, dictionary, solver: str, stride: int, sparsity: int = 16,
               lam: float | None = None, merge: str = "median", border: int | None = None, **kw) -> dict:
    """Reconstruct ``capture`` with one configuration and score it against ``reference``.

    ``reference`` is the ground-truth light field (LightField or (V, U, H, W, C) array).
    Returns ``{'solver', 'stride', 'psnr', 'psnr_rgb', 'seconds', 'patches', ...}`` where
    ``psnr`` is the mean per-view luma PSNR (linear values in [0, 1]) and ``seconds`` the
    wall time of the reconstruction.
    """
    from .reconstruct import reconstruct

    ref = getattr(reference, "data", reference)
    t0 = time.perf_counter()
    rec, rep = reconstruct(capture, dictionary, solver=solver, sparsity=sparsity, lam=lam, stride=stride,
                           merge=merge, **kw)
    sec = time.perf_counter() - t0
    sc = lf_scores(ref, rec.data, border=dictionary.p if border is None else border)
    return {"solver": solver, "stride": int(stride), "psnr": sc["psnr_y_mean_views"], "psnr_rgb": sc["psnr_rgb"],
            "ssim": sc["ssim_y_mean_views"], "seconds": sec, "patches": rep["patches"], "flat": rep["flat"],
            "dark": rep["dark"], "iterations_mean": rep["solve"]["iterations_mean"], "sparsity": sparsity,
            "lam": lam, "merge": merge}
