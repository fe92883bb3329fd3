"""``lfsim rig ...``: simulate a prototype's folder, check it, calibrate, export training, reconstruct.

::

    lfsim rig simulate SCENE... -o FOLDER [--misalign DY,DX,ROT,SCALE --blur S --vignetting K ...]
    lfsim rig check FOLDER
    lfsim rig calibrate FOLDER -o calibration.npz
    lfsim rig training FOLDER -o DIR
    lfsim rig capture FOLDER -o capture/ [--capture NAME --ideal]
    lfsim rig reconstruct FOLDER dict.npz -o rec.exr [--capture NAME --ideal --calibration FILE]
    lfsim rig compare SCENE dict.npz [--misalign ... ] [--json report.json]

Outputs follow the output rule (:mod:`lfsim.output`): nothing is replaced without ``--force``,
and no output goes inside the rig folder (or any other input): a rig folder is only ever read.
Another command may add to a rig folder only what its rig.json can name, an image or a light
field; any other output inside one is refused, naming the folder.
"""

from __future__ import annotations

import json
import os
import time


from ..errors import LfsimError
from . import BITS, COUNT, FRACTION, NONNEG, NONNEG_REAL, Number, PIXELS, POSITIVE, SEED, SHOTS, TILE, VIEWS, add_force


def _refuse_existing(path: str, force: bool, inputs=(), kind: str | None = None, content: str | None = None) -> None:
    from ..output import check

    check(path, force=force, inputs=[i for i in inputs if i], kind=kind, content=content)


def _size(vals) -> tuple[int, int]:
    if len(vals) not in (1, 2):
        raise LfsimError(f"--size takes N (square) or W H, got {len(vals)} numbers")
    W, H = (int(v) for v in (vals * 2 if len(vals) == 1 else vals))
    return H, W


def _misalign(s: str | None) -> dict:
    if s is None:
        return {}
    try:
        parts = [float(x) for x in s.split(",")]
    except ValueError:
        raise LfsimError(f"--misalign must be DY,DX[,ROT_DEG[,SCALE]] numbers, got {s!r}") from None
    if len(parts) < 2 or len(parts) > 4:
        raise LfsimError(f"--misalign must be DY,DX[,ROT_DEG[,SCALE]], got {s!r}")
    if not all(abs(x) <= 100 for x in parts[:2]) or (len(parts) > 2 and abs(parts[2]) > 45) \
            or (len(parts) > 3 and not 0.5 <= parts[3] <= 2) or not all(x == x for x in parts):
        raise LfsimError(f"--misalign: shifts must lie in [-100, 100] macropixels, rotation in [-45, 45] deg, "
                         f"scale in [0.5, 2]; got {s!r}")
    out = {"shift": (parts[0], parts[1])}
    if len(parts) > 2:
        out["rotation"] = parts[2]
    if len(parts) > 3:
        out["scale"] = parts[3]
    return out


def _prototype(a):
    from ..rig.prototype import Prototype

    if a.gamma is not None and a.encoding != "gamma":
        raise LfsimError("--gamma is the exponent of --encoding gamma; give both (or neither)")
    base = Prototype.typical if a.preset == "typical" else Prototype.ideal
    kw = {"views": a.views, "binning": a.binning, "seed": a.seed, **_misalign(a.misalign)}
    for arg, key in (("blur", "blur"), ("vignetting", "vignetting"), ("angular_falloff", "angular_falloff"),
                     ("lcos_gamma", "lcos_gamma"), ("encoding", "encoding"), ("gamma", "gamma"), ("bits", "bits"),
                     ("file_bits", "file_bits"), ("black_level", "black_level"), ("full_well", "full_well"),
                     ("read_noise", "read_noise"), ("dsnu", "dsnu")):
        v = getattr(a, arg)
        if v is not None:
            kw[key] = v
    if a.full_well is not None and a.full_well <= 0:
        kw["full_well"] = None
    return base(**kw)


def _scene_name(src: str) -> str:
    name = os.path.basename(os.path.normpath(src))
    name = os.path.splitext(name)[0] if os.path.isfile(src) else name
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "scene"


def _refuse_idle_options(a, scenes=()) -> None:
    """Options the run would ignore are refused, as ``capture`` and ``reconstruct`` do: ``--lam``
    with a greedy solver, ``--spp`` when no scene is rendered (stored light fields are not)."""
    solver = getattr(a, "solver", None)
    if solver is not None and getattr(a, "lam", None) is not None:
        from ..sparse.coders import GREEDY

        if solver in GREEDY:
            raise LfsimError(f"--lam goes with the L1 solvers; {solver} takes --sparsity")
    if getattr(a, "spp", None) and scenes and all(os.path.exists(sc) for sc in scenes):
        raise LfsimError("--spp goes with rendered scenes; stored light fields are not rendered")


def cmd_simulate(a) -> int:
    from ..optics import get_design
    from ..rig.simulated import SimulatedRig

    _refuse_idle_options(a, a.scene)
    proto = _prototype(a)
    overrides = {"tile": a.tile, "shots": a.shots, "seed": a.design_seed}
    design = get_design(a.design, **overrides)
    rig = SimulatedRig(design, proto, size=_size(a.size), dark_frames=a.dark_frames,
                       calibration_exposure=a.calibration_exposure, seed=a.seed,
                       render_options={"spp": a.spp} if a.spp else None)
    caps = {}
    for s in a.scene:
        n = _scene_name(s)
        if n in caps:
            n = f"{n}_{len(caps)}"
        caps[n] = s
    train = {}
    for s in a.train or []:
        n = _scene_name(s)
        train[n if n not in train else f"{n}_{len(train)}"] = s
    from ..output import check

    inputs = [s for s in list(a.scene) + list(a.train or []) if os.path.exists(s)]
    check(a.output, force=a.force, inputs=inputs, folder="rig.json")
    t0 = time.perf_counter()
    print(f"prototype: {json.dumps({k: v for k, v in proto.to_dict().items()})}")
    print(f"design {design.label()}: {rig.shape[3]}x{rig.shape[2]} px light field, {rig.views}x{rig.views} views, "
          f"raw {rig.raw_shape[1]}x{rig.raw_shape[0]}, mask {rig.mask_size[1]}x{rig.mask_size[0]} macropixels")
    n, Cc = len(caps) + len(train), 3   # channels as at most: the scenes are not loaded yet
    print(f"recording: {rig.describe_cost(n, Cc, len(train))}")
    rig.check_memory(n, Cc, len(train))
    rec = rig.write_folder(a.output, caps, train, progress=True, force=a.force, inputs=inputs, checked=True)
    nfiles = len(rec.frames) + len(rec.truths)
    print(f"recorded {len(rec.spec['calibration']['scans'])} calibration scan sets, {len(caps)} capture(s), "
          f"{len(train)} training scan set(s): {nfiles} files in {a.output} ({time.perf_counter() - t0:.1f} s)")
    return 0


def cmd_check(a) -> int:
    from ..rig.folder import FolderRig

    rig = FolderRig(a.folder)
    V, U, H, W = rig.shape
    print(f"{a.folder}: {rig.sensor['width']}x{rig.sensor['height']} raw, binning {rig.binning} -> {W}x{H} px, "
          f"{V}x{U} views, patterns {', '.join(rig.pattern_names())}")
    cal, caps, training = rig.check(progress=True)
    for p, st in cal.meta["stats"].items():
        corr = st.get("correlation_with_nominal")
        print(f"  calibration {p}: mean transmission {st['mean_weight_x_views']:.3f}"
              + (f", correlation with the nominal pattern {corr:.3f} (worst view {st['worst_view_correlation']:.3f})"
                 if corr is not None else ""))
        if "flat_centroid_views" in st:
            cy, cx = st["flat_centroid_views"]
            print(f"  angular flat field centred {cy:+.2f}, {cx:+.2f} views off the centre view"
                  + ("  <- check mask.origin" if max(abs(cy), abs(cx)) > 0.5 else ""))
    for n, cap, truth in caps:
        print(f"  capture {n}: {cap.images.shape[0]} shot(s), saturated pixels {cap.meta['saturated_pixels']}"
              + (", ground truth recorded" if truth is not None else ""))
    for n, lf in training:
        print(f"  training {n}: {lf}")
    print("ok")
    return 0


def cmd_calibrate(a) -> int:
    from ..rig.folder import FolderRig

    _refuse_existing(a.output, a.force, [a.folder], "npz", "calibration")
    t0 = time.perf_counter()
    rig = FolderRig(a.folder)
    cal = rig.calibrate(progress=True)
    cal.save(a.output, force=a.force, inputs=[a.folder])
    V, U, H, W = cal.shape
    print(f"calibrated {len(cal.patterns)} pattern(s) of {a.folder} ({V}x{U} views, {W}x{H} px) in "
          f"{time.perf_counter() - t0:.1f} s")
    for p, st in cal.meta["stats"].items():
        corr = st.get("correlation_with_nominal")
        print(f"  {p}: mean transmission {st['mean_weight_x_views']:.3f}"
              + (f", correlation with the nominal pattern {corr:.3f}" if corr is not None else "")
              + (f", {st['clipped_negative']} negative weights clipped" if st["clipped_negative"] else ""))
    print(f"wrote {a.output}")
    return 0


def cmd_training(a) -> int:
    """The training light fields as one folder of ``NAME.exr`` files, written as every folder
    output is (:func:`lfsim.output.write_folder`): in a temporary beside it, renamed into place
    when whole, so an interruption leaves nothing; an existing one is replaced only with
    ``--force`` (its first light field is the folder's mark)."""
    from ..io import write_lightfield
    from ..output import check, plain_name, write_folder
    from ..rig.folder import FolderRig

    rig = FolderRig(a.folder, calibration=a.calibration)
    names = rig.training_names()
    if not names:
        raise LfsimError(f"{a.folder}: no training entries")
    inputs = [i for i in (a.folder, a.calibration) if i]
    files = [plain_name(n, "training name") + ".exr" for n in names]
    for f in files:   # each file by the rule of its kind (none inside a capture or rig folder), then the folder
        _refuse_existing(os.path.join(a.output, f), a.force, inputs, "exr")
    check(a.output, force=a.force, inputs=inputs, folder=files[0])   # before any work
    done = []

    def fill(tmp):
        for f, lf in zip(files, rig.training_lightfields()):
            write_lightfield(os.path.join(tmp, f), lf)
            done.append((f, lf))

    write_folder(a.output, fill, marker=files[0], force=a.force, inputs=inputs)
    for f, lf in done:
        print(f"wrote {os.path.join(a.output, f)}: {lf}")
    return 0


def cmd_reconstruct(a) -> int:
    if a.ideal and a.calibration:
        raise LfsimError("--ideal uses the nominal operator, --calibration a measured one: give one of them")
    from ..atoms import Dictionary
    from ..io import write_lightfield
    from ..solve import reconstruct
    from ..solve.reconstruct import solver_lam
    from ..rig.folder import FolderRig

    _refuse_idle_options(a)
    inputs = [a.folder, a.calibration, a.dictionary]
    _refuse_existing(a.output, a.force, inputs, "exr")
    rig = FolderRig(a.folder, calibration=a.calibration)
    cap = rig.capture(scene=a.capture, operator="ideal" if a.ideal else "calibrated")
    d = Dictionary.load(a.dictionary)
    truth = rig.truth_of(cap)   # before any work: nothing is written on a mismatch
    t0 = time.perf_counter()
    lf, report = reconstruct(cap, d, method="atoms", solver=a.solver, sparsity=a.sparsity, lam=solver_lam(a.solver, a.lam),
                             stride=a.stride,
                             merge=a.merge, progress=True)
    write_lightfield(a.output, lf, {"rig": os.path.abspath(a.folder), "capture": cap.meta["capture"],
                                    "forward_model": cap.meta["forward_model"]}, force=a.force,
                     inputs=[i for i in inputs if i])
    print(f"reconstructed {cap.meta['capture']} with the {cap.meta['forward_model']} operator in "
          f"{time.perf_counter() - t0:.1f} s -> {a.output}: {lf}")
    if truth is not None:
        from ..pipeline import baselines, score, verdict, with_baselines

        scores = with_baselines(score(truth, lf, d.p), baselines(cap, truth, d, d.p, stride=a.stride))
        print(f"against the recorded ground truth (border {d.p} px): {verdict(scores)}")
    return 0


def _rig_solver_args(p) -> None:
    from ..solve.reconstruct import LAM
    from ..sparse.coders import METHODS

    p.add_argument("--solver", default="omp", choices=METHODS, help="sparse coder (default: %(default)s)")
    p.add_argument("--sparsity", type=COUNT, default=16, help="atoms per patch, greedy solvers (default: %(default)s)")
    p.add_argument("--lam", type=POSITIVE, help=f"L1 weight relative to each patch, lasso/fista (default: {LAM:g}, as lfsim reconstruct)")
    p.add_argument("--stride", type=Number(int, 1, 64), default=1, help="patch stride in pixels (default: %(default)s)")
    p.add_argument("--merge", default="median", choices=["median", "mean"],
                   help="how overlapping patch estimates are merged (default: %(default)s)")


def _add_prototype_args(p) -> None:
    from ..rig.simulated import MAX_BINNING, MAX_DRIFT

    p.add_argument("--views", type=VIEWS, default=5, help="views per side (default: %(default)s)")
    p.add_argument("--binning", type=Number(int, 1, MAX_BINNING), default=4,
                   help=f"LCoS pixels per macropixel, 4 in the paper, at most {MAX_BINNING} (beyond, the "
                   "macropixel's optics are resolved already and a larger binning only lowers the binned noise, "
                   "as --read-noise does, at a cost growing as its square) (default: %(default)s)")
    p.add_argument("--preset", choices=["typical", "ideal"], default="typical",
                   help="starting non-idealities, typical: lfsim.rig.Prototype.typical (default: %(default)s)")
    p.add_argument("--misalign", help="mask misalignment DY,DX[,ROT_DEG[,SCALE]] in macropixels and degrees; the "
                   "rotation and scale may move the mask at most "
                   f"{MAX_DRIFT:g} macropixels where the outer views cross it at the sensor's corners (the most its "
                   "pinhole calibration takes; whole macropixels of shift are the recorded mask.origin) "
                   "(default: the preset's)")
    p.add_argument("--blur", type=Number(float, 0, 50), help="LCoS image blur sigma in LCoS pixels (default: the preset's)")
    p.add_argument("--vignetting", type=FRACTION, help="radial fall-off at the corner, 0..1 (default: the preset's)")
    p.add_argument("--angular-falloff", type=FRACTION, help="angle-dependent attenuation of outer views, 0..1 (default: the preset's)")
    p.add_argument("--lcos-gamma", type=Number(float, 0.05, 20), help="LCoS response exponent, 0.05..20 (default: the preset's)")
    p.add_argument("--encoding", choices=["linear", "gamma", "srgb"], help="file encoding (default: linear)")
    p.add_argument("--gamma", type=Number(float, 0.1, 10), help="exponent of --encoding gamma, 0.1..10 (default: 2.2)")
    p.add_argument("--bits", type=BITS, help="ADC bits (default: 12)")
    p.add_argument("--file-bits", type=int, choices=[8, 16], help="bit depth of the written files (default: 16)")
    p.add_argument("--black-level", type=NONNEG_REAL, help="linear DN without light (default: the preset's)")
    p.add_argument("--full-well", type=Number(float, 0, 1e12), help="electrons at the white level, at least 1; 0: no shot noise (default: the preset's)")
    p.add_argument("--read-noise", type=NONNEG_REAL, help="read noise in DN, at most the sensor's range (default: the preset's)")
    p.add_argument("--dsnu", type=NONNEG_REAL, help="fixed per-pixel dark offsets, DN rms, at most the sensor's range (default: the preset's)")


def cmd_capture(a) -> int:
    if a.ideal and a.calibration:
        raise LfsimError("--ideal uses the nominal operator, --calibration a measured one: give one of them")
    from ..rig.folder import FolderRig

    from ..output import check

    inputs = [i for i in (a.folder, a.calibration) if i]
    check(a.output, force=a.force, inputs=inputs, folder="capture.json")
    rig = FolderRig(a.folder, calibration=a.calibration)
    cap = rig.capture(scene=a.capture, operator="ideal" if a.ideal else "calibrated")
    cap.save(a.output, force=a.force, inputs=inputs)
    st = cap.stats()
    print(f"wrote {a.output}: capture {cap.meta['capture']}, {st['shots']} shot(s) {st['size'][0]}x{st['size'][1]}, "
          f"{cap.meta['forward_model']} operator, tau {st['tau']:.3f}")
    return 0


def cmd_compare(a) -> int:
    from ..atoms import Dictionary
    from ..rig.compare import compare, solver_reconstructor
    from ..solve.reconstruct import solver_lam

    _refuse_idle_options(a, [a.scene])
    if a.json:
        _refuse_existing(a.json, a.force, [a.dictionary, a.scene], "json")
    d = Dictionary.load(a.dictionary)
    rec = solver_reconstructor(d, method="atoms", solver=a.solver, sparsity=a.sparsity, lam=solver_lam(a.solver, a.lam),
                               stride=a.stride, merge=a.merge)
    proto = _prototype(a)
    report = compare(a.scene, rec, design=a.design, prototype=proto, size=_size(a.size), seed=a.seed,
                     border=a.border, render_options={"spp": a.spp} if a.spp else None, prior=d, stride=a.stride)
    print(f"PSNR (linear, border {a.border} px) beside the no-angle and linear-MMSE baselines of the same captures "
          f"and operator:")
    for k in ("calibrated", "ideal", "aligned", "aligned_calibrated"):
        r = report[k]
        print(f"{k:>19}: {r['verdict']}; RGB {r['psnr_rgb']:.2f} dB, worst view {r['psnr_worst_view']:.2f} dB, "
              f"model residual {r['model_residual']:.4f}, {r['seconds']:.1f} s")
    if a.json:
        from ..output import write_json

        write_json(a.json, report, indent=1, force=a.force)
        print(f"wrote {a.json}")
    return 0


def register(sub) -> None:
    rig = sub.add_parser("rig", help="hardware rig folders: simulate, check, calibrate, training, reconstruct")
    rs = rig.add_subparsers(dest="rig_command", metavar="RIG_COMMAND")
    rig.set_defaults(func=lambda a: (rig.print_help(), 1)[1])

    from ..rig.simulated import MAX_CALIBRATION_EXPOSURE, MIN_CALIBRATION_EXPOSURE, SATURATING_CALIBRATION_EXPOSURE

    p = rs.add_parser("simulate", help="record a hardware-format folder with a simulated, non-ideal prototype")
    p.add_argument("scene", nargs="+", help="scene name (rendered), light field EXR or importable folder")
    p.add_argument("-o", "--output", required=True, help="rig folder to create (must not exist or be empty)")
    p.add_argument("--design", default="random", help="mask-at-offset design (default: %(default)s)")
    p.add_argument("--tile", type=TILE, help="mask tile side in macropixels (default: the design's)")
    p.add_argument("--shots", type=SHOTS, help="coded shots per capture (default: the design's)")
    p.add_argument("--design-seed", type=SEED, help="seed of the design's random patterns (default: the design's)")
    p.add_argument("--size", type=PIXELS, nargs="+", default=[48, 48], metavar="N",
                   help="light field size W H after binning (default: 48 48)")
    _add_prototype_args(p)
    p.add_argument("--dark-frames", type=Number(int, 0, 1000), default=4, help="dark frames per set (default: %(default)s)")
    p.add_argument("--calibration-exposure", type=Number(float, MIN_CALIBRATION_EXPOSURE, MAX_CALIBRATION_EXPOSURE),
                   default=1.0, help=f"factor on the calibration scans' automatic exposure, {MIN_CALIBRATION_EXPOSURE:g} "
                   f"to {SATURATING_CALIBRATION_EXPOSURE:g} (below, noise buries the scans; above, their brightest "
                   f"0.1%% saturates and the folder is refused before it is recorded) (default: %(default)s)")
    p.add_argument("--train", nargs="*", action="extend", help="training sources to record as pinhole scans; "
                                                               "repeatable, the sources add up (default: none)")
    p.add_argument("--spp", type=Number(int, 1, 2**20), help="samples per pixel for rendered scenes (default: the renderer's)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the simulated noise (default: %(default)s)")
    add_force(p, "replace an existing rig folder (one holding rig.json; nothing else)")
    p.set_defaults(func=cmd_simulate)

    p = rs.add_parser("check", help="validate a rig folder: decode every frame, calibrate, read captures")
    p.add_argument("folder", help="rig folder (holding rig.json)")
    p.set_defaults(func=cmd_check)

    p = rs.add_parser("calibrate", help="measure the projection matrix from the pinhole scans")
    p.add_argument("folder", help="rig folder (holding rig.json)")
    p.add_argument("-o", "--output", required=True, help="calibration.npz")
    add_force(p)
    p.set_defaults(func=cmd_calibrate)

    p = rs.add_parser("training", help="write the folder's training light fields as EXR files")
    p.add_argument("folder", help="rig folder (holding rig.json)")
    p.add_argument("-o", "--output", required=True, help="output directory")
    p.add_argument("--calibration", help="a saved calibration.npz")
    add_force(p)
    p.set_defaults(func=cmd_training)

    p = rs.add_parser("capture", help="export a recorded capture as a capture folder (for lfsim reconstruct)")
    p.add_argument("folder", help="rig folder (holding rig.json)")
    p.add_argument("-o", "--output", required=True, help="capture folder to write")
    p.add_argument("--capture", help="capture name (needed when the folder has several)")
    p.add_argument("--calibration", help="a saved calibration.npz")
    p.add_argument("--ideal", action="store_true", help="attach the nominal operator instead")
    add_force(p)
    p.set_defaults(func=cmd_capture)

    p = rs.add_parser("compare", help="calibrated vs ideal vs aligned reconstructions of one simulated scene")
    p.add_argument("scene", help="scene name (rendered), light field EXR or importable folder")
    p.add_argument("dictionary", help="dict.npz")
    p.add_argument("--design", default="random", help="mask-at-offset design (default: %(default)s)")
    p.add_argument("--size", type=PIXELS, nargs="+", default=[48, 48], metavar="N",
                   help="light field size W H after binning (default: 48 48)")
    _add_prototype_args(p)
    _rig_solver_args(p)
    p.add_argument("--border", type=NONNEG, default=0, help="pixels excluded from the scores (default: %(default)s)")
    p.add_argument("--spp", type=Number(int, 1, 2**20), help="samples per pixel for rendered scenes (default: the renderer's)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the simulated noise (default: %(default)s)")
    p.add_argument("--json", help="write the report here (default: none)")
    add_force(p)
    p.set_defaults(func=cmd_compare)

    p = rs.add_parser("reconstruct", help="reconstruct a recorded capture with the calibrated operator")
    p.add_argument("folder", help="rig folder (holding rig.json)")
    p.add_argument("dictionary", help="dict.npz")
    p.add_argument("-o", "--output", required=True, help="rec.exr")
    p.add_argument("--capture", help="capture name (needed when the folder has several)")
    p.add_argument("--calibration", help="a saved calibration.npz (default: calibrate from the folder)")
    p.add_argument("--ideal", action="store_true", help="use the nominal operator instead (for comparison)")
    _rig_solver_args(p)
    add_force(p)
    p.set_defaults(func=cmd_reconstruct)
