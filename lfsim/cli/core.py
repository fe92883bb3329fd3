"""Core subcommands: import, capture, designs, info, study, demo."""

from __future__ import annotations

import json
import os
import time

import numpy as np

from ..capture import simulate_capture
from ..errors import LfsimError
from ..sensor import MAX_EXPOSURE, MIN_EXPOSURE
from . import BITS, FRACTION, NOISE, Number, PIXELS, SCALE, SEED, SHOTS, TILE, TRANSMISSION, VIEWS, add_force


def _grid(s: str | None):
    if s is None:
        return None
    try:
        v, u = s.lower().split("x")
        v, u = int(v), int(u)
    except ValueError:
        raise LfsimError(f"--grid must look like 9x9, got {s!r}") from None
    if not (1 <= v <= 64 and 1 <= u <= 64):
        raise LfsimError(f"--grid must be 1..64 views a side, got {s!r}")
    return v, u


IMPORT_FORMATS = ["hci", "grid", "lytro", "stanford"]


def add_import_args(p, scale: bool = True) -> None:
    """The options for reading a light field stored as a folder of view images, shared by every
    command that reads one (import, learn, capture, evaluate, info, reconstruct --truth); with
    ``scale`` also ``--scale``.  EXR light fields ignore them.  Read back by :func:`load_from_args`."""
    g = p.add_argument_group("folders of view images (ignored for EXR light fields)")
    g.add_argument("--format", choices=IMPORT_FORMATS,
                   help="insist on a known layout: " + ", ".join(IMPORT_FORMATS) + " (default: detected)")
    g.add_argument("--pattern", help="file pattern with a row-major index k or view row v and column u, "
                                     "e.g. 'view-{k:02d}.png' or 'TM_{v}_{u}.png' (default: a known layout)")
    g.add_argument("--grid", metavar="VxU", help="view grid for --pattern, e.g. 9x9 (default: from the file names)")
    g.add_argument("--index-base", type=int, choices=[0, 1],
                   help="first index in the file names for --pattern (default: from the file names)")
    g.add_argument("--linear", action="store_true",
                   help="files hold linear values (default: sRGB-encoded, decoded to linear)")
    if scale:
        g.add_argument("--scale", type=SCALE, help="resample every view by this factor (default: 1, as stored)")
    views = p.get_default("views")
    if isinstance(views, int) and not isinstance(views, bool):   # a command's own --views default, marked
        p.set_defaults(views=Default(views))


class Default(int):
    """An option's default value, told apart from the same value given on the command line: an
    error about it then describes the input and what is needed, not an option the user never
    gave (:func:`load_from_args`)."""


def import_options(a) -> dict:
    """The keyword arguments of :func:`lfsim.io.import_lightfield` given by :func:`add_import_args`."""
    return {"fmt": a.format, "pattern": a.pattern, "grid": _grid(a.grid), "index_base": a.index_base,
            "srgb": not a.linear}


def load_from_args(a, path, views: int | None = None, progress: bool = False):
    """The light field ``path`` (EXR or folder) read with the import options of ``a``; a grid
    without the central ``views x views`` views names ``--views`` only when the user gave it (a
    command's default is a :class:`Default`)."""
    from ..io import load_lightfield

    given = views is not None and not isinstance(views, Default)
    return load_lightfield(path, views=views, scale=getattr(a, "scale", None), progress=progress,
                           views_asked="--views" if given else None,
                           views_by=f"lfsim {getattr(a, 'command', None) or 'this command'}"
                           if views is not None and not given else None,
                           **import_options(a))


def describe_lightfield(lf) -> str:
    d = lf.data
    src = lf.geometry.source
    fmt = src.get("format") or src.get("scene") or "exr"
    return (f"{fmt}: {lf.V}x{lf.U} views of {lf.W}x{lf.H} px, {lf.C} channel(s), "
            f"linear values [{d.min():.4g}, {d.max():.4g}], mean {d.mean():.4g}")


# -- import ----------------------------------------------------------------------------
def cmd_import(a) -> int:
    from ..io import check_view_folder, import_lightfield, write_lightfield
    from ..output import check

    check(a.output, force=a.force, inputs=[a.folder], kind="exr")
    if not os.path.isdir(a.folder):
        raise LfsimError(f"{a.folder}: no such folder (lfsim import reads a folder of view images)")
    check_view_folder(a.folder)
    t0 = time.perf_counter()
    lf = import_lightfield(a.folder, views=a.views, scale=a.scale, progress=True, **import_options(a),
                           views_asked="--views")
    src = lf.geometry.source
    print(f"found {src['format']} layout: {src['grid'][0]}x{src['grid'][1]} views in {a.folder}")
    print(f"kept {describe_lightfield(lf)}")
    write_lightfield(a.output, lf, force=a.force, inputs=[a.folder])
    print(f"wrote {a.output} ({os.path.getsize(a.output) / 2**20:.1f} MiB) in {time.perf_counter() - t0:.1f} s")
    return 0


# -- capture ---------------------------------------------------------------------------
def add_design_args(p, required: bool = True) -> None:
    """The options that define a camera design (capture, evaluate)."""
    from ..optics import design_names

    names = list(design_names())
    p.add_argument("--design", required=required, default=None if required else "random",
                   metavar="NAME", help="camera design: " + ", ".join(names)
                   + ("" if required else " (default: %(default)s)") + "; `lfsim designs` describes them")
    p.add_argument("--mask", help="mask.npz with a 'tile' (from lfsim optimise-mask; designs optimised/custom)")
    p.add_argument("--shots", type=SHOTS, default=None,  # None: not given (a mask file's own count, else 1)
                   help="coded shots (default: 1, or as many as the --mask file holds)")
    p.add_argument("--shear", type=FRACTION,
                   help="mask shear s = d_l / d_a (default: the design's own); the mask pitch (1 - s) and aperture "
                        "cell (q / s) follow it, one mask pixel per pixel and per view step as in the paper's "
                        "prototype, so the discrete model is the same for every s in (0, 1): s sets the physical "
                        "geometry (recorded, and rendered)")
    p.add_argument("--tile", type=TILE, help="mask tile side in mask pixels (default: the design's own)")
    p.add_argument("--tau", type=TRANSMISSION, help="transmission of random patterns (default: the design's own)")


def design_from_args(a):
    """The design of ``--design`` and its options; an option the design would ignore is refused."""
    from ..optics import get_design

    tile = None
    if getattr(a, "mask", None):
        if a.design not in ("optimised", "custom"):
            raise LfsimError(f"--mask goes with --design optimised or custom, not {a.design!r}")
        from ..design.maskfile import load_mask
        from ..errors import check_array
        from ..optics.designs import CodedAperture, DualLayer
        from ..optics.patterns import user_tile

        z = load_mask(a.mask)
        if "tiles" in z and "aperture_codes" in z:   # lfsim writes one or the other: neither is dropped
            raise LfsimError(f"{a.mask}: holds both 'tiles' (one mask tile per shot) and 'aperture_codes'; a mask "
                             "file has one or the other (a dual layer's is one 'tile' and the aperture codes), so "
                             "one of them would be ignored (an edited file)")
        if "tiles" in z and "tile" in z and (z["tile"].shape != z["tiles"].shape[1:]
                                             or not np.array_equal(z["tile"], z["tiles"][0])):
            raise LfsimError(f"{a.mask}: its 'tile' {z['tile'].shape} is not the first of its 'tiles' "
                             f"{z['tiles'].shape} (lfsim writes the first shot's tile as both; an edited file)")
        if "tiles" in z and len(z["tiles"]) > 1:  # one tile per shot (jointly optimised)
            from ..optics.designs import MaskPerShot

            if a.shots is not None and a.shots != len(z["tiles"]):
                raise LfsimError(f"{a.mask}: holds {len(z['tiles'])} tiles, one per shot; --shots is {a.shots} "
                                 f"(drop --shots, or give --shots {len(z['tiles'])})")
            if a.tile is not None or a.tau is not None:
                raise LfsimError(f"{a.mask}: the tiles and their transmission come from the file; drop --tile/--tau")
            tiles = check_array(z["tiles"], f"{a.mask}: tiles", ndim=3, lo=0.0, hi=1.0)
            for k, t in enumerate(tiles):
                user_tile(t, f"{a.mask}: tile {k} of its 'tiles'")
            return MaskPerShot(tiles=tiles.tolist(), **({} if a.shear is None else {"shear": a.shear}))
        aps = check_array(z["aperture_codes"], f"{a.mask}: aperture codes", ndim=3, lo=0.0, hi=1.0) \
            if "aperture_codes" in z else None
        for k, code in enumerate(aps if aps is not None else ()):
            user_tile(code, f"{a.mask}: the aperture code of shot {k}")
        tile = user_tile(z["tile"], f"{a.mask}: tile") if "tile" in z else None
        if aps is not None:   # a coded aperture, or a dual layer (tile + aperture codes)
            if a.tile is not None or a.tau is not None:
                raise LfsimError(f"{a.mask}: the codes and their transmission come from the file; drop --tile/--tau")
            if a.shots is not None and a.shots != len(aps):
                raise LfsimError(f"{a.mask}: holds codes for {len(aps)} shot(s), --shots is {a.shots} "
                                 f"(drop --shots, or give --shots {len(aps)})")
            if tile is None:
                if a.shear is not None:
                    raise LfsimError(f"{a.mask}: holds coded-aperture codes only (no mask at an offset), so there is "
                                     f"no shear to set; drop --shear")
                return CodedAperture(codes=aps.tolist(), shots=len(aps))
            kw = {} if a.shear is None else {"shear": a.shear}
            return DualLayer(pattern="custom", custom=tile.tolist(), aperture_codes=aps.tolist(), shots=len(aps), **kw)
    if a.design == "open" and a.shear is not None:
        raise LfsimError("design 'open' has no mask, so no shear to set")
    over = {"shots": 1 if a.shots is None else a.shots, "seed": a.seed}
    if a.shear is not None:
        over["shear"] = a.shear
    if a.tile is not None:
        over["tile"] = a.tile
    if a.tau is not None:
        over["transmission"] = a.tau
    return get_design(a.design, mask_tile=tile, **over)


def sensor_from_args(a):
    from ..sensor import SensorModel

    return SensorModel(exposure=a.exposure, photons=a.photons, read_noise=a.noise or 0.0, bits=a.bits,
                       saturate=not a.no_saturate)


def cmd_capture(a) -> int:
    from ..output import check

    inputs = [a.lightfield, a.mask]
    check(a.output, force=a.force, inputs=inputs, folder="capture.json")
    if a.physical and a.lightfield:
        raise LfsimError(f"give a light field or --physical SCENE, not both ({a.lightfield} and {a.physical})")
    if not a.physical and (a.size is not None or a.spp != 64):
        raise LfsimError("--size and --spp set the physical render; they go with --physical SCENE")
    design = design_from_args(a)
    sensor = sensor_from_args(a)
    t0 = time.perf_counter()
    if a.physical:
        from .. import render

        cap = render.render_capture(a.physical, design, views=a.views or 5, size=tuple(a.size) if a.size else None,
                                    spp=a.spp, seed=a.seed, sensor=sensor)
    else:
        if not a.lightfield:
            raise LfsimError("give a light field (EXR or folder) or --physical SCENE")
        lf = load_from_args(a, a.lightfield, views=a.views)
        print(f"light field {describe_lightfield(lf)}")
        cap = simulate_capture(lf, design, sensor, a.seed)
    cap.save(a.output, force=a.force, inputs=inputs)
    st = cap.stats()
    print(f"design {design.label()}: tau = {st['tau']:.3f}, {st['shots']} shot(s) of {st['size'][0]}x{st['size'][1]} px")
    sat = 100 * cap.meta.get("saturated_fraction", 0)
    clips = (cap.meta.get("sensor") or {}).get("saturate", True)
    black = 100 * cap.meta.get("clipped_black_fraction", 0)
    print(f"sensor values [{st['min']:.4g}, {st['max']:.4g}], mean {st['mean']:.4g}; "
          + (f"saturated {sat:.2f} %" if clips else f"at or above the white level {sat:.2f} % (not clipped: --no-saturate)")
          + (f", clipped at black {black:.2f} %" if black else ""))
    print(f"wrote {a.output}/ in {time.perf_counter() - t0:.1f} s")
    return 0


# -- designs ---------------------------------------------------------------------------
def cmd_designs(a) -> int:
    from ..optics import CATALOGUE, DESCRIPTIONS
    from ..output import check, write_json

    if a.json:
        check(a.json, force=a.force, kind="json")
    print(f"{'design':16s} {'tau':>6s}  description")
    for name, d in CATALOGUE.items():
        print(f"{name:16s} {d.tau(views=a.views):6.3f}  {DESCRIPTIONS[name]}")
    for name in ("optimised", "custom"):
        print(f"{name:16s} {'-':>6s}  {DESCRIPTIONS[name]}")
    if a.json:
        rows = [{"design": n, "tau": d.tau(views=a.views), "config": d.to_dict()} for n, d in CATALOGUE.items()]
        write_json(a.json, rows, force=a.force)
    return 0


# -- info ------------------------------------------------------------------------------
def cmd_info(a) -> int:
    p = a.path
    if os.path.isdir(p) and os.path.exists(os.path.join(p, "capture.json")):
        from ..io import Capture

        cap = Capture.load(p)
        st = cap.stats()
        print(f"capture {p}: {st['shots']} shot(s), {st['size'][0]}x{st['size'][1]} px, {st['channels']} channel(s)")
        print(f"  operator {cap.operator.name}: light field {cap.operator.ishape}, tau {st['tau']:.3f}, "
              f"period {cap.operator.period}")
        print(f"  values [{st['min']:.4g}, {st['max']:.4g}], mean {st['mean']:.4g}")
        d = cap.meta.get("design")
        if d:
            print(f"  design {json.dumps(d)[:200]}")
        return 0
    if os.path.isdir(p) and os.path.exists(os.path.join(p, "rig.json")):
        from ..rig.folder import FolderRig

        rig = FolderRig(p)  # the spec is checked on load
        V, U, H, W = rig.shape
        print(f"rig folder {p}: {rig.sensor['width']}x{rig.sensor['height']} raw, binning {rig.binning} -> "
              f"{W}x{H} px, {V}x{U} views; patterns {', '.join(rig.pattern_names()) or 'none'}; captures "
              f"{', '.join(rig.capture_names()) or 'none'}; training {', '.join(rig.training_names()) or 'none'} "
              f"(`lfsim rig check {p}` decodes and calibrates it)")
        return 0
    if os.path.isdir(p):
        from ..io import check_view_folder
        from ..io.importers import folder_layout, read_png

        check_view_folder(p)
        o = import_options(a)
        fmt, mapping, (V, U) = folder_layout(p, o["fmt"], o["pattern"], o["grid"], o["index_base"])
        first = mapping[(0, 0)]
        img = read_png(os.path.join(p, first), srgb=o["srgb"])
        print(f"folder {p}: {fmt} layout, {V}x{U} views of {img.shape[1]}x{img.shape[0]} px, {img.shape[2]} channel(s) "
              f"(view (0, 0): {first}, view ({V - 1}, {U - 1}): {mapping[(V - 1, U - 1)]})")
        return 0
    if p.endswith(".npz"):
        from ..data import open_npz

        z = open_npz(p)
        print(f"npz {p}:")
        for k in z.files:
            try:
                v = z[k]
            except ValueError:  # object arrays would need pickle, which lfsim never loads
                print(f"  {k}: object array (not read: it would need pickle)")
                continue
            except Exception as e:
                raise LfsimError(f"{p}: entry {k!r} is not readable ({type(e).__name__})") from None
            print(f"  {k}: {v.dtype} {v.shape}" + (f" = {v.item()!s:.120}" if v.ndim == 0 else ""))
        return 0
    from ..io.exr import _header

    meta, (H, W), names = _header(p)   # what the file is, before any pixel is decoded
    if meta.get("kind") == "lightfield":
        from ..io import read_lightfield

        lf = read_lightfield(p)
        print(f"light field {p}: {describe_lightfield(lf)}")
        print(f"  geometry {json.dumps(lf.geometry.to_dict())[:300]}")
    else:
        shown = ", ".join(names[:6]) + (", ..." if len(names) > 6 else "")
        print(f"EXR image {p}: {W}x{H} px, {len(names)} channel(s) ({shown})")
    return 0


# -- study -----------------------------------------------------------------------------
def cmd_study(a) -> int:
    from ..study import load_studies, run_study
    from ..study.runner import studies_dir, unknown_study

    studies = load_studies()
    if a.name and a.name not in studies:
        raise unknown_study(a.name, studies)
    if not a.name and (a.force or a.full or a.output):
        raise LfsimError("--force, --full and -o go with a study name (lfsim study NAME ...)")
    if a.list or not a.name:
        if not studies:
            print(f"no studies: {studies_dir()} holds no study scripts")
        for name, cls in sorted(studies.items()):
            print(f"{name:18s} {cls.description}")
            print(f"{'':18s}   data: {cls.data}" + (f"; run time: {cls.runtime}" if cls.runtime else ""))
        return 0
    run_study(a.name, a.output, full=a.full, force=a.force)
    return 0


# -- demo ------------------------------------------------------------------------------
def cmd_demo(a) -> int:
    from ..demo import run_demo

    return run_demo(a.output, quick=a.quick, force=a.force)


def register(sub) -> None:
    from . import COMMANDS

    p = sub.add_parser("import", help=COMMANDS["import"][1])
    p.add_argument("folder", help="folder of view images (a known layout, or give --pattern)")
    p.add_argument("-o", "--output", required=True, help="light field file to write (EXR)")
    p.add_argument("--views", type=VIEWS, help="keep the central N x N views (default: all)")
    add_import_args(p)
    add_force(p)
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("capture", help=COMMANDS["capture"][1])
    p.add_argument("lightfield", nargs="?", help="EXR light field or importable folder (or give --physical SCENE)")
    p.add_argument("-o", "--output", required=True, help="capture folder to write")
    add_design_args(p)
    p.add_argument("--seed", type=SEED, default=0, help="seed of the sensor noise and random masks (default: %(default)s)")
    p.add_argument("--views", type=VIEWS, help="keep the central N x N views (default: all; 5 with --physical)")
    p.add_argument("--noise", type=NOISE, default=0.0,
                   help="Gaussian read noise, normalised units (default: %(default)s)")
    p.add_argument("--photons", type=Number(float, 1, 1e15), help="photo-electrons at full well (at least 1), adds Poisson noise (default: none)")
    p.add_argument("--bits", type=BITS, help="ADC bits (default: no quantisation)")
    p.add_argument("--exposure", type=Number(float, MIN_EXPOSURE, MAX_EXPOSURE), default=1.0,
                   help="exposure multiplier (default: %(default)s)")
    p.add_argument("--no-saturate", action="store_true", help="do not clip at full well (default: clip)")
    p.add_argument("--physical", metavar="SCENE", help="render the capture physically with Mitsuba (default: apply "
                                                       "the design's operator to the light field)")
    p.add_argument("--spp", type=Number(int, 1, 2**20), default=64, help="samples per pixel with --physical (default: %(default)s)")
    p.add_argument("--size", type=PIXELS, nargs=2, metavar=("W", "H"),
                   help="sensor size with --physical (default: the scene's)")
    add_import_args(p)
    add_force(p, "replace an existing capture folder (one holding capture.json; nothing else)")
    p.set_defaults(func=cmd_capture)

    p = sub.add_parser("designs", help=COMMANDS["designs"][1])
    p.add_argument("--views", type=VIEWS, default=5, help="views per side the transmission is computed for "
                                                        "(default: %(default)s)")
    p.add_argument("--json", metavar="FILE", help="also write the designs and their configurations (default: none)")
    add_force(p)
    p.set_defaults(func=cmd_designs)

    p = sub.add_parser("info", help=COMMANDS["info"][1])
    p.add_argument("path", help="EXR file, capture folder, folder of view images or .npz file")
    add_import_args(p, scale=False)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("study", help=COMMANDS["study"][1])
    p.add_argument("name", nargs="?", help="study name (default: list the studies)")
    p.add_argument("-o", "--output", help="study folder (default: results/NAME)")
    p.add_argument("--full", action="store_true", help="paper-size parameters (default: the quick size)")
    p.add_argument("--list", action="store_true", help="list the studies, their data and run times")
    add_force(p, "run every cell again (a study folder is otherwise resumed)")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("demo", help=COMMANDS["demo"][1])
    p.add_argument("-o", "--output", default="demo-out", help="demo folder (default: %(default)s)")
    p.add_argument("--quick", action="store_true", help="smaller sizes (default: the full demo)")
    add_force(p, "accepted for uniformity: the demo re-writes its own folder (one holding report.json) anyway")
    p.set_defaults(func=cmd_demo)
