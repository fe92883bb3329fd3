"""``lfsim reconstruct`` and ``lfsim evaluate``."""

from __future__ import annotations

import json
import os

from ..errors import LfsimError
from ..output import write_json
from . import add_force
from ..sparse.coders import METHODS


def _solver_args(p):
    p.add_argument("--solver", default="omp", choices=METHODS)
    p.add_argument("--sparsity", type=int, default=16, help="atoms per patch (greedy solvers)")
    p.add_argument("--lam", type=float, help="L1 weight relative to each patch (lasso, fista...)")
    p.add_argument("--tol", type=float, default=0.0, help="relative residual for early stopping")
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--merge", default="median", choices=["median", "mean"])
    p.add_argument("--max-iter", type=int, default=300, help="FISTA iterations")
    p.add_argument("--scheduler", help="Dask: 'threads', 'processes' or a dask.distributed address")


def _check_outputs(a, inputs) -> None:
    """The output rule (:mod:`lfsim.output`) for -o and --json, before any work."""
    from ..output import check

    if getattr(a, "output", None):
        check(a.output, force=a.force, inputs=inputs, kind="exr")
    if a.json:
        check(a.json, force=a.force, inputs=inputs, kind="json")


def _dictionary(spec: str, patch: int, views):
    from ..atoms.training import resolve_dictionary

    return resolve_dictionary(spec, (patch, patch) + tuple(views))


def cmd_reconstruct(a) -> int:
    from ..io import Capture, write_lightfield
    from ..solve.reconstruct import reconstruct

    _check_outputs(a, [a.capture, a.dictionary])
    cap = Capture.load(a.capture)
    D = _dictionary(a.dictionary, a.patch, cap.operator.ishape[:2])
    lam = a.lam if a.lam is not None else (0.02 if a.solver not in ("omp", "ormp", "sklearn-omp", "spams-omp") else None)
    print(f"capture {a.capture}: {cap.images.shape[0]} shot(s) of {cap.images.shape[2]}x{cap.images.shape[1]} px, "
          f"{cap.images.shape[3]} channel(s); dictionary {D}", flush=True)
    lf, rep = reconstruct(cap, D, solver=a.solver, sparsity=a.sparsity, lam=lam, tol=a.tol, stride=a.stride,
                          merge=a.merge, max_iter=a.max_iter, scheduler=a.scheduler, progress=True)
    write_lightfield(a.output, lf, force=a.force, inputs=[a.capture, a.dictionary])
    print(f"{rep['patches']} patches ({rep['solved']} solved, {rep['flat']} flat, {rep['dark']} dark) with {a.solver}, "
          f"solve {rep['time_solve_s']:.1f} s + merge ({a.merge}) {rep['time_merge_s']:.1f} s; wrote {a.output}")
    if a.json:
        write_json(a.json, rep, default=float, force=a.force)
    return 0


def cmd_evaluate(a) -> int:
    from ..pipeline import evaluate

    if not os.path.exists(a.lightfield):
        raise LfsimError(f"{a.lightfield}: no such light field (EXR file or folder)")
    _check_outputs(a, [a.lightfield, a.dictionary])
    from ..atoms.training import load_lightfield
    lf = load_lightfield(a.lightfield, views=a.views, scale=a.scale)
    lam = a.lam if a.lam is not None else (0.02 if a.solver not in ("omp", "ormp", "sklearn-omp", "spams-omp") else None)
    rep, rec = evaluate(lf, design=a.design, dictionary=a.dictionary, noise=a.noise, solver=a.solver,
                        sparsity=a.sparsity, lam=lam, stride=a.stride, merge=a.merge, seed=a.seed, border=a.border,
                        scheduler=a.scheduler, patch=a.patch, tol=a.tol, max_iter=a.max_iter)
    print(f"{a.design} + {rep['dictionary']['kind']} ({rep['solver']}, stride {a.stride}): "
          f"PSNR {rep['psnr_y_mean_views']:.2f} dB (Y, mean of views), RGB {rep['psnr_rgb']:.2f} dB, "
          f"worst view {rep['psnr_worst_view']:.2f} dB, SSIM {rep['ssim_y_mean_views']:.4f}; "
          f"tau {rep['tau']:.3f}, mu {rep['mu']:.1f}; reconstruct {rep['time_reconstruct_s']:.1f} s")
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
    p.add_argument("--patch", type=int, default=7, help="patch size of an analytic basis")
    p.add_argument("--json", help="write the reconstruction report")
    add_force(p)
    _solver_args(p)
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("evaluate", help="capture, reconstruct and score a ground-truth light field")
    p.add_argument("lightfield", metavar="LF_OR_DIR")
    p.add_argument("--design", default="random")
    p.add_argument("--dictionary", default="dct", help="dictionary .npz, or dct | haar | pca | demo")
    p.add_argument("--patch", type=int, default=7, help="patch size of an analytic basis")
    p.add_argument("--views", type=int, default=5)
    p.add_argument("--scale", type=float, help="resample the light field first")
    p.add_argument("--noise", type=float, default=0.0, help="Gaussian read noise (normalised units)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--border", type=int, help="pixels excluded from the scores (default: patch size)")
    p.add_argument("--json", help="write the report")
    p.add_argument("-o", "--output", help="also write the reconstruction (EXR)")
    add_force(p)
    _solver_args(p)
    p.set_defaults(func=cmd_evaluate)
