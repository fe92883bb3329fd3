"""Core subcommands: import, capture, designs, info, study, demo."""

from __future__ import annotations

import json
import os
import time

import numpy as np

from ..capture import simulate_capture
from ..errors import LfsimError
from . import add_force


def _grid(s: str | None):
    if s is None:
        return None
    try:
        v, u = s.lower().split("x")
        return int(v), int(u)
    except ValueError:
        raise LfsimError(f"--grid must look like 9x9, got {s!r}") from None


def describe_lightfield(lf) -> str:
    d = lf.data
    src = lf.geometry.source
    fmt = src.get("format") or src.get("scene") or "exr"
    return (f"{fmt}: {lf.V}x{lf.U} views of {lf.W}x{lf.H} px, {lf.C} channel(s), "
            f"linear values [{d.min():.4g}, {d.max():.4g}], mean {d.mean():.4g}")


# -- import ----------------------------------------------------------------------------
def cmd_import(a) -> int:
    from ..io import import_lightfield, write_lightfield
    from ..output import check

    check(a.output, force=a.force, inputs=[a.folder], kind="exr")
    t0 = time.perf_counter()
    lf = import_lightfield(a.folder, views=a.views, scale=a.scale, fmt=a.format, pattern=a.pattern,
                           grid=_grid(a.grid), index_base=a.index_base, srgb=not a.linear, progress=True)
    src = lf.geometry.source
    print(f"found {src['format']} layout: {src['grid'][0]}x{src['grid'][1]} views in {a.folder}")
    print(f"kept {describe_lightfield(lf)}")
    write_lightfield(a.output, lf, force=a.force, inputs=[a.folder])
    print(f"wrote {a.output} ({os.path.getsize(a.output) / 2**20:.1f} MiB) in {time.perf_counter() - t0:.1f} s")
    return 0


# -- capture ---------------------------------------------------------------------------
def _design_from_args(a):
    from ..optics import get_design

    tile = None
    if getattr(a, "mask", None):
        if not os.path.exists(a.mask):
            raise LfsimError(f"{a.mask}: no such mask file")
        try:
            z = np.load(a.mask)
            tile = z["tile"]
        except Exception as e:
            raise LfsimError(f"{a.mask}: not a mask file with a 'tile' array ({e})") from None
    over = {"shots": a.shots, "seed": a.seed}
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
    design = _design_from_args(a)
    sensor = sensor_from_args(a)
    t0 = time.perf_counter()
    if a.physical:
        from .. import render

        cap = render.render_capture(a.physical, design, views=a.views or 5, size=tuple(a.size) if a.size else None,
                                    spp=a.spp, seed=a.seed, sensor=sensor)
    else:
        if not a.lightfield:
            raise LfsimError("give a light field (EXR or folder) or --physical SCENE")
        from ..io import load_lightfield

        lf = load_lightfield(a.lightfield, views=a.views)
        print(f"light field {describe_lightfield(lf)}")
        cap = simulate_capture(lf, design, sensor, a.seed)
    cap.save(a.output, force=a.force, inputs=inputs)
    st = cap.stats()
    print(f"design {design.label()}: tau = {st['tau']:.3f}, {st['shots']} shot(s) of {st['size'][0]}x{st['size'][1]} px")
    print(f"sensor values [{st['min']:.4g}, {st['max']:.4g}], mean {st['mean']:.4g}; "
          f"saturated {100 * cap.meta.get('saturated_fraction', 0):.2f} %")
    print(f"wrote {a.output}/ in {time.perf_counter() - t0:.1f} s")
    return 0


# -- designs ---------------------------------------------------------------------------
def cmd_designs(a) -> int:
    from ..optics import CATALOGUE, DESCRIPTIONS

    print(f"{'design':16s} {'tau':>6s}  description")
    for name, d in CATALOGUE.items():
        print(f"{name:16s} {d.tau(views=a.views):6.3f}  {DESCRIPTIONS[name]}")
    for name in ("optimised", "custom"):
        print(f"{name:16s} {'-':>6s}  {DESCRIPTIONS[name]}")
    if a.json:
        from ..output import write_json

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
    if os.path.isdir(p):
        from ..io.importers import detect_layout

        fmt, mapping = detect_layout(p)
        V = max(v for v, _ in mapping) + 1
        U = max(u for _, u in mapping) + 1
        print(f"folder {p}: {fmt} layout, {V}x{U} views")
        return 0
    if p.endswith(".npz"):
        from ..data import regular_file

        regular_file(p)
        try:
            z = np.load(p, allow_pickle=False)
        except Exception as e:
            raise LfsimError(f"{p}: not a readable npz file ({type(e).__name__})") from None
        print(f"npz {p}:")
        for k in z.files:
            v = z[k]
            print(f"  {k}: {v.dtype} {v.shape}" + (f" = {v.item()!s:.120}" if v.ndim == 0 else ""))
        return 0
    from ..io.exr import _read_channels

    chans, meta = _read_channels(p)
    if meta.get("kind") == "lightfield":
        from ..io import read_lightfield

        lf = read_lightfield(p)
        print(f"light field {p}: {describe_lightfield(lf)}")
        print(f"  geometry {json.dumps(lf.geometry.to_dict())[:300]}")
    else:
        any_ch = next(iter(chans.values()))
        print(f"EXR image {p}: {any_ch.shape[1]}x{any_ch.shape[0]}, channels {sorted(chans)}")
    return 0


# -- study -----------------------------------------------------------------------------
def cmd_study(a) -> int:
    from ..study import load_studies, run_study

    if a.list or not a.name:
        studies = load_studies()
        for name, cls in sorted(studies.items()):
            print(f"{name:18s} {cls.description}" + (f"  [{cls.runtime}]" if cls.runtime else ""))
        return 0
    run_study(a.name, a.output, full=a.full, force=a.force)
    return 0


# -- demo ------------------------------------------------------------------------------
def cmd_demo(a) -> int:
    from ..demo import run_demo

    return run_demo(a.output, quick=a.quick, force=a.force)


def register(sub) -> None:
    p = sub.add_parser("import", help="import a folder of view images as an EXR light field")
    p.add_argument("folder")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--format", choices=["hci", "grid", "lytro", "stanford"])
    p.add_argument("--views", type=int, help="keep the central N x N views")
    p.add_argument("--scale", type=float, help="resample views by this factor")
    p.add_argument("--pattern", help="file pattern, e.g. 'view-{k:02d}.png' or 'img_{v}_{u}.png'")
    p.add_argument("--grid", help="view grid VxU for --pattern")
    p.add_argument("--index-base", type=int, default=0, choices=[0, 1])
    p.add_argument("--linear", action="store_true", help="files hold linear values (no sRGB decoding)")
    add_force(p)
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("capture", help="simulate a coded capture of a light field (or render one physically)")
    p.add_argument("lightfield", nargs="?", help="EXR light field or importable folder")
    p.add_argument("-o", "--output", required=True, help="capture folder")
    p.add_argument("--design", required=True)
    p.add_argument("--mask", help="mask.npz with a 'tile' (designs optimised/custom)")
    p.add_argument("--shots", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shear", type=float)
    p.add_argument("--tile", type=int)
    p.add_argument("--tau", type=float, help="transmission of random patterns")
    p.add_argument("--views", type=int)
    p.add_argument("--noise", type=float, default=0.0, help="Gaussian read noise (normalised units)")
    p.add_argument("--photons", type=float, help="photo-electrons at full well (Poisson noise)")
    p.add_argument("--bits", type=int, help="ADC bits")
    p.add_argument("--exposure", type=float, default=1.0)
    p.add_argument("--no-saturate", action="store_true")
    p.add_argument("--physical", metavar="SCENE", help="render the capture physically with Mitsuba")
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--size", type=int, nargs=2, metavar=("W", "H"))
    add_force(p, "replace an existing capture folder (one holding capture.json; nothing else)")
    p.set_defaults(func=cmd_capture)

    p = sub.add_parser("designs", help="list every camera design with its transmission tau")
    p.add_argument("--views", type=int, default=5)
    p.add_argument("--json")
    add_force(p)
    p.set_defaults(func=cmd_designs)

    p = sub.add_parser("info", help="describe a light field, image, capture folder or npz")
    p.add_argument("path")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("study", help="run a study (lfsim study --list)")
    p.add_argument("name", nargs="?")
    p.add_argument("-o", "--output")
    p.add_argument("--full", action="store_true", help="paper-size parameters")
    p.add_argument("--list", action="store_true")
    add_force(p, "run every cell again (a study folder is otherwise resumed)")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("demo", help="the main job on the embedded default scene")
    p.add_argument("-o", "--output", default="demo-out")
    p.add_argument("--quick", action="store_true", help="smaller sizes")
    add_force(p, "accepted for uniformity: the demo re-writes its own folder (one holding report.json) anyway")
    p.set_defaults(func=cmd_demo)
