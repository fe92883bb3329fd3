"""The whole loop on a ground-truth light field: capture, reconstruct, score.

Scores come from :func:`lfsim.metrics.lf_scores` (linear values clipped to [0, 1]), with a
border of one patch width excluded unless stated otherwise.
"""

from __future__ import annotations

import time


from ..atoms.dictionary import Dictionary
from ..errors import LfsimError


def evaluate(lightfield, design="random", dictionary="dct", noise: float = 0.0, sensor=None, solver: str = "omp",
             sparsity: int = 16, lam: float | None = None, stride: int = 1, merge: str = "median", seed: int = 0,
             border: int | None = None, scheduler: str | None = None, patch: int = 7, mask_tile=None, design_overrides=None,
             **solve_kw) -> tuple[dict, object]:
    """Capture ``lightfield`` with ``design``, reconstruct with ``dictionary``, score.

    Parameters
    ----------
    lightfield : LightField, or a path (EXR or importable folder)
    design : str or CameraDesign
    dictionary : Dictionary, a path to a dictionary file, or 'dct' | 'haar' | 'pca' | 'demo'
    patch : int
        Patch size of an analytic basis given by name.
    noise : float
        Gaussian read noise (normalised units) when ``sensor`` is not given.
    border : int
        Pixels excluded from the scores (default: the patch size).

    Returns
    -------
    report : dict
        ``psnr_rgb, psnr_y_mean_views, psnr_worst_view, psnr_centre_view, ssim_y_mean_views,
        border_px, time_capture_s, time_reconstruct_s, patches, solver, design, tau, mu`` and
        more (flat/dark counts, solve statistics).
    reconstruction : LightField
    """
    from ..atoms.training import load_lightfield, resolve_dictionary
    from ..commands import simulate_capture
    from ..design.coherence import design_mu
    from ..metrics import lf_scores
    from ..optics import CameraDesign, get_design
    from ..sensor import SensorModel
    from .reconstruct import reconstruct

    lf = load_lightfield(str(lightfield), views=None) if not hasattr(lightfield, "data") else lightfield
    V, U = lf.shape[:2]
    if isinstance(design, str):
        des = get_design(design, mask_tile=mask_tile, **(design_overrides or {}))
    elif isinstance(design, CameraDesign):
        des = design
    else:
        raise LfsimError(f"evaluate: design must be a name or a CameraDesign, got {type(design).__name__}")
    if isinstance(dictionary, Dictionary):
        D = dictionary
    else:
        D = resolve_dictionary(str(dictionary), (int(patch), int(patch), V, U))
    if D.views != (V, U):
        raise LfsimError(f"evaluate: dictionary has {D.views[0]}x{D.views[1]} views, the light field {V}x{U}")
    sens = sensor if sensor is not None else SensorModel(read_noise=float(noise))
    t0 = time.perf_counter()
    cap = simulate_capture(lf, des, sens, seed=seed)
    t_cap = time.perf_counter() - t0
    t1 = time.perf_counter()
    rec, rep = reconstruct(cap, D, solver=solver, sparsity=sparsity, lam=lam, stride=stride, merge=merge,
                           scheduler=scheduler, **solve_kw)
    t_rec = time.perf_counter() - t1
    b = D.p if border is None else int(border)
    scores = lf_scores(lf.data, rec.data, border=b)
    try:
        mu = design_mu(cap.operator, D.atoms, D.p, zero_columns="drop")
    except LfsimError:
        mu = float("nan")
    out = {**scores, "time_capture_s": t_cap, "time_reconstruct_s": t_rec, "patches": rep["patches"],
           "solver": solver, "design": des.label(), "design_config": des.to_dict(), "tau": cap.operator.tau(),
           "mu": mu, "dictionary": {"kind": D.meta.get("kind"), "patch": list(D.patch_shape), "atoms": D.d},
           "noise": float(noise) if sensor is None else sens.to_dict(), "stride": int(stride), "merge": merge,
           "sparsity": rep["sparsity"], "lam": lam, "flat": rep["flat"], "dark": rep["dark"], "solved": rep["solved"],
           "shots": rep["shots"], "solve": rep["solve"], "lightfield_shape": list(lf.shape)}
    return out, rec
