"""``lfsim reconstruct`` and ``lfsim evaluate``."""

from __future__ import annotations

import os

from ..errors import LfsimError
from ..output import write_json
from . import COUNT, ITERATIONS, NOISE, NONNEG, Number, PATCH, SCALE, SEED, VIEWS, add_force
from .core import add_import_args
from ..sparse.coders import GREEDY, METHODS


#: the defaults of the sparse-coding options beyond the shared DEFAULTS (solver, sparsity, merge)
_CODING = {"lam": None, "tol": 0.0, "max_iter": 300, "scheduler": None}


def _coding_defaults() -> dict:
    """Every sparse-coding option (they apply to the atoms methods only) and its default."""
    from ..solve.reconstruct import DEFAULTS

    return {**{k: DEFAULTS[k] for k in ("solver", "sparsity", "merge")}, **_CODING}


def _solver_args(p):
    from ..solve.reconstruct import DEFAULTS, RECONSTRUCTIONS

    p.add_argument("--method", default=DEFAULTS["method"], choices=RECONSTRUCTIONS,
                   help="reconstruction: the paper's sparse coding over atoms (atoms; atoms+mean holds its view "
                        "mean to the data), the disparity-aware sheared Gaussian scale mixture (sheared: the "
                        "dictionary file's trained prior; sheared-capture: a prior from the capture alone), "
                        "linear MMSE (lmmse), or the no-angle baseline itself (default: %(default)s)")
    p.add_argument("--stride", type=Number(int, 1, 64), default=DEFAULTS["stride"], help="patch stride in pixels (default: %(default)s)")
    g = p.add_argument_group("sparse coding (methods atoms, atoms+mean)")
    g.add_argument("--solver", default=DEFAULTS["solver"], choices=METHODS, help="sparse coder (default: %(default)s)")
    g.add_argument("--sparsity", type=COUNT, default=DEFAULTS["sparsity"],
                   help="atoms per patch, greedy solvers (default: %(default)s)")
    g.add_argument("--lam", type=Number(float, 0, 1, lo_open=True),
                   help="L1 weight relative to each patch's norm, lasso/fista; below 1 (from 1 on every code is zero; "
                        "default: 0.02)")
    g.add_argument("--tol", type=Number(float, 0, 1, hi_open=True), default=_CODING["tol"], help="relative residual at which a greedy solver stops a patch (omp, ormp, spams-omp; default: %(default)s)")
    g.add_argument("--merge", default=DEFAULTS["merge"], choices=["median", "mean"],
                   help="how overlapping patch estimates are merged (default: %(default)s)")
    g.add_argument("--max-iter", type=ITERATIONS, default=_CODING["max_iter"],
                   help="FISTA iterations, at most 10000 (default: %(default)s)")
    g.add_argument("--scheduler", help="Dask: 'threads', 'processes' or a dask.distributed address (default: in-process)")


def _lam(a):
    from ..solve.reconstruct import solver_lam

    return solver_lam(a.solver, a.lam)


def _solve_kw(a, scored: bool = True) -> dict:
    """The sparse coder's settings of the atoms methods; an option the chosen method or solver
    would ignore (differing from its default) is refused.  ``scored``: the linear-MMSE baseline
    is computed (``evaluate``, ``reconstruct --truth``), so the patch options reach it even
    when the method itself has no patches."""
    from ..solve.reconstruct import DEFAULTS

    if a.method == "no-angle" and not scored:   # the photo divides the mask out pixel by pixel: no patches
        given = [o for o, v in (("--stride", a.stride != DEFAULTS["stride"]), ("--patch", a.patch is not None)) if v]
        if given:
            one = len(given) == 1
            it, s_ = ("it", "s") if one else ("them", "")
            raise LfsimError(f"{' and '.join(given)} set{s_} the patches of a reconstruction; method 'no-angle' has "
                             f"none (it divides the mask out pixel by pixel), so it would ignore {it}: drop {it} "
                             f"(with --truth {it} set{s_} the linear-MMSE baseline's)")
    if not a.method.startswith("atoms"):
        sheared = a.method in ("sheared", "sheared-capture")  # its classes run on Dask too
        given = [k for k, v in _coding_defaults().items() if getattr(a, k) != v and not (sheared and k == "scheduler")]
        if given:
            what = ("runs the atoms and sheared methods on Dask" if given[0] == "scheduler"
                    else "sets the sparse coder of the atoms methods")
            raise LfsimError(f"--{given[0].replace('_', '-')} {what}; method {a.method!r} does not use it")
        return {"scheduler": a.scheduler} if sheared and a.scheduler is not None else {}
    if a.solver in GREEDY and (a.lam is not None or a.max_iter != _CODING["max_iter"]):
        raise LfsimError(f"--lam and --max-iter go with the L1 solvers; {a.solver} takes --sparsity")
    return {"solver": a.solver, "sparsity": a.sparsity, "lam": _lam(a), "tol": a.tol, "merge": a.merge,
            "max_iter": a.max_iter, "scheduler": a.scheduler}


def _print_scores(rep: dict) -> None:
    from ..pipeline import verdict

    print(f"PSNR (linear, border {rep['border_px']} px): {verdict(rep)}")
    print(f"  RGB {rep['psnr_rgb']:.2f} dB, worst view {rep['psnr_worst_view']:.2f} dB, "
          f"centre view {rep['psnr_centre_view']:.2f} dB, SSIM {rep['ssim_y_mean_views']:.4f}")


def _check_outputs(a, inputs) -> None:
    """The output rule (:mod:`lfsim.output`) for -o and --json, before any work."""
    from ..output import check

    if getattr(a, "output", None):
        check(a.output, force=a.force, inputs=inputs, kind="exr")
    if a.json:
        check(a.json, force=a.force, inputs=inputs, kind="json")


#: the patch side of an analytic basis and of sheared-capture's windows unless --patch is given
PATCH_DEFAULT = 7


def _dictionary(a, views, sensor, kw: dict):
    """The dictionary of ``a.dictionary`` for a light field of ``views`` (V, U) on a ``sensor``
    (H, W): an analytic basis of ``--patch`` px (default :data:`PATCH_DEFAULT`), or a file,
    which brings its own patch size (a different ``--patch`` is refused); patches that do not
    fit the sensor are refused before a basis is built or a file's atoms read.  ``--patch`` is
    also the window of ``sheared-capture`` (set in ``kw``)."""
    from ..atoms.training import ANALYTIC, resolve_dictionary

    p = PATCH_DEFAULT if a.patch is None else a.patch
    D = resolve_dictionary(a.dictionary, (p, p) + tuple(views), sensor=tuple(sensor))
    if a.dictionary not in ANALYTIC and a.patch is not None and a.patch != D.p and a.method != "sheared-capture":
        raise LfsimError(f"--patch {a.patch}: {a.dictionary} brings its own {D.p} px patches; drop --patch "
                         f"(it sets the size of an analytic basis and the windows of sheared-capture)")
    if a.method == "sheared-capture" and a.patch is not None:
        kw["patch"] = a.patch
    return D


def _check_border(border: int, H: int, W: int) -> None:
    """The scores' border must leave some of each view: checked before the work, not after."""
    if 2 * border >= min(H, W):
        raise LfsimError(f"--border {border} leaves nothing of a {W}x{H} view (the default border is the patch "
                         "size); give a smaller --border")


def cmd_reconstruct(a) -> int:
    from ..io import Capture, write_lightfield
    from ..pipeline import baselines, score, with_baselines
    from ..solve.reconstruct import describe_settings, reconstruct

    if not a.truth:  # the scoring and light-field reading options only act on --truth
        given = [o for o, v in (("--border", a.border), ("--scale", a.scale), ("--format", a.format),
                                ("--pattern", a.pattern), ("--grid", a.grid), ("--index-base", a.index_base),
                                ("--linear", a.linear or None)) if v is not None]
        if given:
            raise LfsimError(f"{', '.join(given)} go(es) with --truth (scoring the result against a ground truth); "
                             f"drop it or give --truth")
    _check_outputs(a, [a.capture, a.dictionary] + ([a.truth] if a.truth else []))
    kw = _solve_kw(a, scored=bool(a.truth))
    cap = Capture.load(a.capture)
    D = _dictionary(a, cap.operator.ishape[:2], cap.images.shape[1:3], kw)
    gt = None
    if a.truth:  # read and checked before any work, so a bad --truth writes nothing
        from .core import load_from_args

        gt = load_from_args(a, a.truth)
        if gt.shape != cap.lf_shape:
            raise LfsimError(f"{a.truth}: ground truth has shape {gt.shape}, the capture's light field {cap.lf_shape}")
        _check_border(D.p if a.border is None else a.border, gt.H, gt.W)
    print(f"capture {a.capture}: {cap.images.shape[0]} shot(s) of {cap.images.shape[2]}x{cap.images.shape[1]} px, "
          f"{cap.images.shape[3]} channel(s); dictionary {D}", flush=True)
    print(describe_settings(a.method, a.stride, a.solver, a.sparsity, a.merge, _lam(a)), flush=True)
    lf, rep = reconstruct(cap, D, stride=a.stride, method=a.method, progress=True, **kw)
    scores = None
    if gt is not None:
        b = D.p if a.border is None else a.border
        scores = with_baselines(score(gt, lf, b), baselines(cap, gt, D, b, stride=a.stride, progress=True))
    write_lightfield(a.output, lf, force=a.force, inputs=[a.capture, a.dictionary])
    if a.method.startswith("atoms"):
        print(f"{rep['patches']} patches ({rep['solved']} solved, {rep['flat']} flat, {rep['dark']} dark) with "
              f"{a.solver}, solve {rep['time_solve_s']:.1f} s + merge ({a.merge}) {rep['time_merge_s']:.1f} s; "
              f"wrote {a.output}")
    else:
        print(f"reconstructed in {rep['time_total_s']:.1f} s; wrote {a.output}")
    if scores is not None:
        _print_scores(scores)
        rep = {**rep, "scores": scores}
    if a.json:
        write_json(a.json, rep, default=float, force=a.force)
    return 0


def cmd_evaluate(a) -> int:
    from ..pipeline import evaluate

    if not os.path.exists(a.lightfield):
        raise LfsimError(f"{a.lightfield}: no such light field (EXR file or folder)")
    _check_outputs(a, [a.lightfield, a.dictionary])
    kw = _solve_kw(a)
    from ..solve.reconstruct import describe_settings
    from .core import design_from_args, load_from_args

    lf = load_from_args(a, a.lightfield, views=a.views)

    design = design_from_args(a)
    print(f"light field {a.lightfield}: {lf.V}x{lf.U} views of {lf.W}x{lf.H} px; design {design.label()}, "
          f"read noise {a.noise:g}; dictionary {a.dictionary}", flush=True)
    print(describe_settings(a.method, a.stride, a.solver, a.sparsity, a.merge, _lam(a)), flush=True)
    D = _dictionary(a, (lf.V, lf.U), (lf.H, lf.W), kw)
    _check_border(D.p if a.border is None else a.border, lf.H, lf.W)
    res = evaluate(lf, design=design, dictionary=D, sensor=a.noise, stride=a.stride, seed=a.seed,
                   border=a.border, method=a.method, progress=True, **kw)
    rep, rec = res.report, res.reconstruction
    _print_scores(rep)
    print(f"  tau {rep['tau']:.3f}, mu {rep['mu']:.1f}; reconstruct {rep['time_reconstruct_s']:.1f} s, "
          f"linear MMSE {rep['time_lmmse_s']:.1f} s")
    if a.json:
        write_json(a.json, rep, default=float, force=a.force)
        print(f"wrote {a.json}")
    if a.output:
        from ..io import write_lightfield
        write_lightfield(a.output, rec, force=a.force, inputs=[a.lightfield, a.dictionary])
    return 0


def register(sub) -> None:
    p = sub.add_parser("reconstruct", help="reconstruct a light field from a capture folder")
    p.add_argument("capture")
    p.add_argument("dictionary", help="dictionary .npz, or dct | haar | pca | demo")
    p.add_argument("-o", "--output", required=True, help="reconstructed light field (EXR)")
    p.add_argument("--patch", type=PATCH, help="patch side in pixels of an analytic basis and of sheared-capture's "
                                                "windows (default: 7; a dictionary file brings its own)")
    p.add_argument("--truth", metavar="LF", help="ground-truth light field (EXR or folder): score the result beside "
                                                 "the no-angle and linear-MMSE baselines")
    p.add_argument("--border", type=NONNEG, help="pixels excluded from the scores with --truth (default: patch size)")
    p.add_argument("--json", help="write the reconstruction report")
    add_force(p)
    _solver_args(p)
    add_import_args(p)  # for --truth
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("evaluate", help="capture, reconstruct and score a ground-truth light field")
    p.add_argument("lightfield", metavar="LF_OR_DIR")
    from .core import add_design_args

    add_design_args(p, required=False)
    p.add_argument("--dictionary", default="dct",
                   help="dictionary .npz, or dct | haar | pca | demo (default: %(default)s)")
    p.add_argument("--patch", type=PATCH, help="patch side in pixels of an analytic basis and of sheared-capture's "
                                                "windows (default: 7; a dictionary file brings its own)")
    p.add_argument("--views", type=VIEWS, default=5, help="keep the central N x N views (default: %(default)s)")
    p.add_argument("--scale", type=SCALE, help="resample the light field first (default: as stored)")
    p.add_argument("--noise", type=NOISE, default=0.0, help="Gaussian read noise, normalised units (default: %(default)s)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the noise and random masks (default: %(default)s)")
    p.add_argument("--border", type=NONNEG, help="pixels excluded from the scores (default: patch size)")
    p.add_argument("--json", help="write the report")
    p.add_argument("-o", "--output", help="also write the reconstruction (EXR)")
    add_force(p)
    _solver_args(p)
    add_import_args(p, scale=False)
    p.set_defaults(func=cmd_evaluate)
