"""The one capture -> reconstruct -> score loop, with the baselines every result stands beside.

Every caller that scores a reconstruction against a ground truth goes through here: ``lfsim
evaluate`` (:func:`evaluate`), the error-against-run-time runner (:func:`run_config`), the
studies (:func:`run`) and the demo (:func:`score`,
:func:`baselines`).

Baselines (:func:`baselines`): the *no-angle* photo (the mask divided out of the coded
image, copied to every view; :func:`lfsim.solve.no_angle`) and the *linear MMSE*
reconstruction with the dictionary's training second moments
(:func:`lfsim.solve.lmmse_reconstruct`).  Reports carry ``psnr_no_angle_y_mean_views``,
``gain_over_no_angle_db``, ``psnr_lmmse_y_mean_views``, ``gain_over_lmmse_db`` and the
angular scores (``angular_psnr_db``, ``angular_correlation``; see :mod:`lfsim.metrics`).

Scores come from :func:`lfsim.metrics.lf_scores` (linear values clipped to [0, 1]), with a
border of one patch width excluded unless stated otherwise.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .atoms.dictionary import Dictionary
from .atoms.training import resolve_dictionary
from .capture import simulate_capture
from .design.coherence import design_mu
from .errors import LfsimError
from .io import Capture, load_lightfield
from .lightfield import LightField
from .metrics import lf_scores
from .optics import CameraDesign, get_design
from .sensor import IDEAL, SensorModel
from .solve.baselines import no_angle
from .solve.lmmse import lmmse_reconstruct
from .solve.reconstruct import DEFAULT_METHOD, STRIDE, reconstruct


@dataclass
class Result:
    """One run of the loop: the capture, the reconstruction, the solver's report, the scores."""

    capture: Capture
    reconstruction: LightField
    report: dict
    scores: dict = field(default_factory=dict)
    time_capture_s: float = 0.0
    time_reconstruct_s: float = 0.0


def as_lightfield(lf) -> LightField:
    """A :class:`LightField` from a LightField, an array (V, U, H, W[, C]) or a path."""
    if isinstance(lf, LightField):
        return lf
    if isinstance(lf, np.ndarray):
        return LightField(lf)
    return load_lightfield(str(lf), views=None)


def as_design(design) -> CameraDesign:
    """A design from a catalogue name (its default settings) or a CameraDesign."""
    if isinstance(design, str):
        return get_design(design)
    if isinstance(design, CameraDesign):
        return design
    raise LfsimError(f"design must be a name or a CameraDesign, got {type(design).__name__}")


def score(reference, reconstruction, border: int = 0) -> dict:
    """:func:`lfsim.metrics.lf_scores` of a reconstruction against its ground truth."""
    return lf_scores(getattr(reference, "data", reference), getattr(reconstruction, "data", reconstruction),
                     border=int(border))


def baselines(capture, reference, prior: Dictionary | None, border: int, stride: int = 2,
              progress: bool = False) -> dict:
    """Scores of the no-angle and linear-MMSE baselines of ``capture`` against ``reference``
    (``progress``: say the size of a long linear MMSE before it starts).

    Returns ``{'no_angle': scores, 'lmmse': scores or None, 'lmmse_prior': str, 'time_lmmse_s'}``
    (``lmmse`` is None without a ``prior``)."""
    out = {"no_angle": score(reference, no_angle(capture.operator, capture.images), border)}
    if prior is None:
        return {**out, "lmmse": None, "lmmse_prior": None, "time_lmmse_s": 0.0}
    t0 = time.perf_counter()
    rec = lmmse_reconstruct(capture, prior, stride=stride, progress=progress)
    return {**out, "lmmse": score(reference, rec, border), "lmmse_prior": prior.moments_source,
            "time_lmmse_s": time.perf_counter() - t0}


def with_baselines(scores: dict, base: dict) -> dict:
    """``scores`` plus the flat baseline keys of the reports (see the module docstring)."""
    na = base["no_angle"]["psnr_y_mean_views"]
    lm = base["lmmse"]["psnr_y_mean_views"] if base.get("lmmse") else None
    r = scores["psnr_y_mean_views"]

    def gain(x):  # a gain between two infinite (or undefined) scores is not a number: None, never NaN
        return None if x is None or not np.isfinite(r - x) else float(r - x)

    out = {**scores, "psnr_no_angle_y_mean_views": na, "gain_over_no_angle_db": gain(na),
           "psnr_lmmse_y_mean_views": lm, "gain_over_lmmse_db": gain(lm),
           "angular_psnr_lmmse_db": base["lmmse"]["angular_psnr_db"] if base.get("lmmse") else None,
           "lmmse_prior": base.get("lmmse_prior")}
    return out


def verdict(scores: dict) -> str:
    """One line: the reconstruction against its baselines, saying plainly when it loses."""
    r = scores["psnr_y_mean_views"]
    na = scores["psnr_no_angle_y_mean_views"]
    lm = scores.get("psnr_lmmse_y_mean_views")

    def gain(x, y):
        return f"{x - y:+.2f} dB" if np.isfinite(x - y) else "gain not defined"

    parts = [f"{r:.2f} dB Y mean of views", f"no-angle baseline {na:.2f} dB ({gain(r, na)})"]
    if lm is not None:
        parts.append(f"linear MMSE {lm:.2f} dB ({gain(r, lm)})")
    ap, ac = scores.get("angular_psnr_db"), scores.get("angular_correlation")
    if ap is None or not np.isfinite(ap):
        parts.append("no angular detail to score (one view, or identical views)")
    else:
        parts.append(f"angular PSNR {ap:+.2f} dB, angular correlation {ac:.2f}")
    warn = "".join(f"; WARNING: {w}" for w in scores.get("warnings") or [])
    if not all(np.isfinite(x) for x in [r, na] + ([lm] if lm is not None else [])):
        return ", ".join(parts) + "; not comparable (a score is not finite)" + warn
    best = max([("no-angle", na)] + ([("linear MMSE", lm)] if lm is not None else []), key=lambda kv: kv[1])
    margin = 0.005  # a reconstruction that is its own baseline neither wins nor loses
    tail = (f"; below the {best[0]} baseline" if r < best[1] - margin
            else f"; level with the {best[0]} baseline" if r <= best[1] + margin
            else "; beats both baselines" if lm is not None else "; beats the no-angle baseline")
    return ", ".join(parts) + tail + warn


def run(lf, design, dictionary: Dictionary | None = None, sensor: SensorModel | None = None, seed: int = 0,
        border: int | None = None, scored: bool = True, **solve) -> Result:
    """The loop: capture ``lf`` with ``design`` (a name or a CameraDesign) through ``sensor`` (noiseless by default),
    reconstruct with ``dictionary`` (``solve``: the method and its options, see
    :func:`lfsim.solve.reconstruct`), and score with a border of ``border`` pixels (default:
    the dictionary's patch size, else 7) unless ``scored=False``."""
    L = as_lightfield(lf)
    t0 = time.perf_counter()
    cap = simulate_capture(L, as_design(design), sensor or IDEAL, seed=seed)
    t_cap = time.perf_counter() - t0
    t1 = time.perf_counter()
    rec, rep = reconstruct(cap, dictionary, **solve)
    t_rec = time.perf_counter() - t1
    rep = {**rep, "time_capture_s": t_cap}
    b = (dictionary.p if dictionary is not None else 7) if border is None else int(border)
    return Result(cap, rec, rep, score(L, rec, b) if scored else {}, t_cap, t_rec)


def evaluate(lightfield, design="random", dictionary="dct", sensor=0.0, *, seed: int = 0,
             border: int | None = None, with_lmmse: bool = True, **solve) -> Result:
    """Capture ``lightfield`` with ``design``, reconstruct with ``dictionary``, score.

    Parameters
    ----------
    lightfield : LightField, or a path (EXR or importable folder)
    design : str or CameraDesign
        A catalogue name (its default settings) or a design (:func:`lfsim.optics.get_design`).
    dictionary : Dictionary, a path to a dictionary file, or 'dct' | 'haar' | 'pca' | 'demo'
        A basis given by name is built at 7x7 px (other sizes:
        :func:`lfsim.atoms.training.resolve_dictionary`).
    sensor : SensorModel, or a float
        The sensor; a number is the Gaussian read noise (normalised units) of an ideal one.
    border : int
        Pixels excluded from the scores (default: the patch size).
    with_lmmse : bool
        Score the linear-MMSE baseline too (the no-angle baseline is always scored).
    solve
        ``method`` (one of :data:`lfsim.solve.reconstruct.RECONSTRUCTIONS`, default
        :data:`~lfsim.solve.reconstruct.DEFAULT_METHOD`, as on the command line) and the
        method's own options (``stride``; ``atoms``: ``solver``, ``sparsity``, ``lam``,
        ``merge``, ``scheduler``, ...; see :func:`lfsim.solve.reconstruct`); any other is refused.

    Returns
    -------
    Result
        ``capture``, ``reconstruction``, ``scores`` and ``report``: ``psnr_rgb,
        psnr_y_mean_views, psnr_worst_view, psnr_centre_view, ssim_y_mean_views,
        angular_psnr_db, angular_correlation, psnr_no_angle_y_mean_views,
        gain_over_no_angle_db, psnr_lmmse_y_mean_views, gain_over_lmmse_db, border_px,
        time_capture_s, time_reconstruct_s, patches, solver, design, tau, mu`` and more
        (flat/dark counts, solve statistics).
    """
    lf = as_lightfield(lightfield)
    V, U = lf.shape[:2]
    des = as_design(design)
    method = solve.setdefault("method", DEFAULT_METHOD)
    if isinstance(dictionary, Dictionary):
        D = dictionary
    else:
        D = resolve_dictionary(str(dictionary), (7, 7, V, U), sensor=(lf.H, lf.W))
    if D.views != (V, U):
        raise LfsimError(f"evaluate: dictionary has {D.views[0]}x{D.views[1]} views, the light field {V}x{U}")
    if isinstance(sensor, SensorModel):
        sens = sensor
    else:
        try:
            sens = SensorModel(read_noise=float(sensor))
        except (TypeError, ValueError):
            raise LfsimError(f"evaluate: sensor must be a SensorModel or a read noise, got {sensor!r}") from None
    r = run(lf, des, D, sens, seed=seed, border=border, **solve)
    cap, rep = r.capture, r.report
    stride = int(rep.get("stride", STRIDE))
    try:
        mu = design_mu(cap.operator, D.atoms, D.p, zero_columns="drop")
    except LfsimError:
        mu = float("nan")
    b = D.p if border is None else int(border)
    base = baselines(cap, lf, D if with_lmmse else None, b, stride=max(1, int(stride)),
                     progress=bool(solve.get("progress")))
    atoms = method.startswith("atoms")
    out = {**with_baselines(r.scores, base), "method": method, "time_lmmse_s": base["time_lmmse_s"],
           "time_capture_s": r.time_capture_s, "time_reconstruct_s": r.time_reconstruct_s,
           "patches": rep.get("patches"), "solver": rep.get("solver") if atoms else None, "design": des.label(),
           "design_config": des.to_dict(), "tau": cap.operator.tau(), "mu": mu,
           "dictionary": {"kind": D.meta.get("kind"), "patch": list(D.patch_shape), "atoms": D.d,
                          "moments": D.moments is not None, "sheared_prior": D.sheared is not None},
           "noise": sens.to_dict() if isinstance(sensor, SensorModel) else sens.read_noise, "stride": stride,
           "merge": rep.get("merge") if atoms else None, "sparsity": rep.get("sparsity"),
           "lam": rep.get("lam") if atoms else None,
           "flat": rep.get("flat"), "dark": rep.get("dark"), "solved": rep.get("solved"), "shots": rep["shots"],
           "solve": rep.get("solve"), "lightfield_shape": list(lf.shape),
           **({"disparity_px_per_view": rep["disparity_px_per_view"]} if "disparity_px_per_view" in rep else {})}
    return Result(cap, r.reconstruction, out, r.scores, r.time_capture_s, r.time_reconstruct_s)


def run_config(capture, reference, dictionary, method: str = "atoms", border: int | None = None,
               **options) -> dict:
    """Error against run time: reconstruct ``capture`` with one configuration (``method`` and
    its own ``options``, e.g. ``solver``, ``sparsity``, ``stride`` for ``atoms``; see
    :func:`lfsim.solve.reconstruct`) and score it against ``reference``.

    ``reference`` is the ground-truth light field (LightField or (V, U, H, W, C) array).
    Returns ``{'method', 'solver', 'stride', 'psnr', 'psnr_rgb', 'angular_psnr', 'seconds',
    'patches', ...}`` where ``psnr`` is the mean per-view luma PSNR (linear values in [0, 1])
    and ``seconds`` the wall time of the reconstruction.
    """
    atoms = method.startswith("atoms")
    t0 = time.perf_counter()
    rec, rep = reconstruct(capture, dictionary, method=method, **options)
    sec = time.perf_counter() - t0
    sc = score(reference, rec, dictionary.p if border is None else border)
    return {"method": method, "solver": rep.get("solver") if atoms else method, "stride": rep["stride"],
            "psnr": sc["psnr_y_mean_views"], "psnr_rgb": sc["psnr_rgb"], "ssim": sc["ssim_y_mean_views"],
            "angular_psnr": sc["angular_psnr_db"], "seconds": sec, "patches": rep.get("patches"),
            "flat": rep.get("flat"), "dark": rep.get("dark"),
            "iterations_mean": (rep.get("solve") or {}).get("iterations_mean"),
            "sparsity": rep.get("sparsity") if atoms else None, "lam": rep.get("lam") if atoms else None,
            "merge": rep.get("merge") if atoms else None}
