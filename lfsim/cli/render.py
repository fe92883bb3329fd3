"""``lfsim render`` and ``lfsim show-setup``."""

from __future__ import annotations

import json
import time

from ..errors import LfsimError
from . import NONNEG, Number, PIXELS, SEED, VIEWS, add_force

#: the widest field of view the renderer takes, open bound (:func:`lfsim.render.core` refuses fov >= 179
#: degrees: beyond it the pinhole footprint tan(fov / 2) explodes); the parser states the same range
MAX_FOV = 179


def _params(pairs) -> dict:
    out = {}
    for item in pairs or []:
        if "=" not in item:
            raise LfsimError(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        if k.strip() in out:  # like a repeated option: which value was meant is not ours to guess
            raise LfsimError(f"--set {k.strip()} given more than once ({out[k.strip()]!r} and {v.strip()!r}); give it once")
        out[k.strip()] = v.strip()
    return out


def cmd_render(a) -> int:
    from ..io.exr import write_lightfield
    from ..output import check
    from ..render.core import render_lightfield
    from ..render.scenes import get_scene, scene_names

    if a.list and (a.scene or a.output):
        raise LfsimError("--list lists the scenes; give it alone, or a SCENE and -o without it")
    if a.list:
        for n in scene_names():
            sc = get_scene(n)
            needs = sc.needs
            print(f"{n:16s} {needs.get('channels', 3)}ch depth<={needs.get('max_depth')} "
                  f"frames={needs.get('frames', 1)}  {sc.manifest['description']}")
        return 0
    if not a.scene:
        raise LfsimError("give a SCENE (lfsim render --list shows them)")
    if not a.output:
        raise LfsimError("give the output file with -o lf.exr")
    if not a.output.lower().endswith(".exr"):
        raise LfsimError(f"output must be an .exr file, got {a.output!r}")
    t0 = time.perf_counter()
    params = _params(a.set)
    if a.all_frames and a.frame != 0:
        raise LfsimError("give --frame N or --all-frames, not both")
    if a.all_frames:
        sc = get_scene(a.scene)
        frames = list(range(sc.n_frames(sc.params(params))))
        stem = a.output[:-4]
        outputs = [f"{stem}_f{k:03d}.exr" for k in frames]
    else:
        frames, outputs = [a.frame], [a.output]
    for out in outputs:
        check(out, force=a.force, kind="exr")
    for frame, out in zip(frames, outputs):
        lf = render_lightfield(a.scene, views=a.views, size=tuple(a.size) if a.size else None, spp=a.spp,
                               focus=a.focus, aperture=a.aperture, fov=a.fov, frame=frame, params=params,
                               view_model=a.view_model, seed=a.seed, cache=not a.no_cache, progress=True)
        write_lightfield(out, lf, force=a.force)
        g = lf.geometry
        src = g.source
        how = "from the cache" if src.get("from_cache") else f"in {src.get('render_seconds', 0):.1f} s"
        print(f"rendered {a.scene} frame {src['frame']}: {lf.V}x{lf.U} {src['view_model']} views of {lf.W}x{lf.H}, "
              f"{lf.C} channel(s), {src['spp']} spp, max_depth {src['max_depth']}, {src['variant']} ({how})")
        print(f"wrote {out}")
    print(f"camera: focus {g.focus:g} m, aperture {g.aperture:g} m, pixel footprint {g.pixel_pitch:.4g} m "
          f"({time.perf_counter() - t0:.1f} s in all)")
    return 0


def cmd_show_setup(a) -> int:
    from ..output import check
    from ..viz.setup import show_setup

    if not a.output.lower().endswith(".png"):
        raise LfsimError(f"output must be a .png file, got {a.output!r}")
    check(a.output, force=a.force, kind="png")
    t0 = time.perf_counter()
    info = show_setup(a.scene, a.output, design=a.design, params=_params(a.set), frame=a.frame,
                      focus=a.focus, aperture=a.aperture, window=tuple(a.window), force=a.force)
    print(f"drew {a.scene}: {info['shapes']} shapes, {info['bundles']} ray bundles; camera {json.dumps(info['camera'])}")
    print(f"wrote {a.output} ({time.perf_counter() - t0:.1f} s)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("render", help="render a scene's light field with Mitsuba (all views in one pass)")
    p.add_argument("scene", nargs="?", help="scene name (--list shows them)")
    p.add_argument("-o", "--output", help="light field EXR to write")
    p.add_argument("--list", action="store_true", help="list the scenes and what each needs")
    p.add_argument("--views", type=VIEWS, help="views per side (default: the scene's, 5)")
    p.add_argument("--size", type=PIXELS, nargs=2, metavar=("W", "H"), help="pixels per view (default: the scene's)")
    p.add_argument("--spp", type=Number(int, 1, 2**20), default=64, help="samples per pixel and view (default: %(default)s)")
    p.add_argument("--focus", type=Number(float, 0.01, 1e4), help="focal plane distance in metres (default: the scene's)")
    p.add_argument("--aperture", type=Number(float, 0, 10, lo_open=True), help="aperture side in metres (default: the scene's)")
    p.add_argument("--fov", type=Number(float, 0, MAX_FOV, lo_open=True, hi_open=True), help="horizontal field of view in degrees (default: the scene's)")
    p.add_argument("--frame", type=NONNEG, default=0, help="frame of an animated scene (default: %(default)s)")
    p.add_argument("--all-frames", action="store_true", help="render every frame to OUTPUT_fNNN.exr")
    p.add_argument("--view-model", choices=("pinhole", "box"), default="pinhole",
                   help="pinhole views or box views integrating over their sub-aperture (default: %(default)s)")
    p.add_argument("--seed", type=SEED, default=0, help="sampler seed (default: %(default)s)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="scene parameter, repeatable (default: the scene's)")
    p.add_argument("--no-cache", action="store_true", help="render even when the cache has this render")
    add_force(p)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("show-setup", help="draw the camera, the scene and ray bundles off screen (pyvista)")
    p.add_argument("scene", help="scene name (lfsim render --list)")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.add_argument("--design", default="random", help="camera design whose mask plane is drawn (default: %(default)s)")
    p.add_argument("--focus", type=Number(float, 0.01, 1e4), help="focal plane distance in metres (default: the scene's)")
    p.add_argument("--aperture", type=Number(float, 0, 10, lo_open=True), help="aperture side in metres (default: the scene's)")
    p.add_argument("--frame", type=NONNEG, default=0, help="frame of an animated scene (default: %(default)s)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="scene parameter, repeatable (default: the scene's)")
    p.add_argument("--window", type=Number(int, 16, 8192), nargs=2, default=(1200, 800), metavar=("W", "H"),
                   help="image size in pixels (default: 1200 800)")
    add_force(p)
    p.set_defaults(func=cmd_show_setup)


__all__ = ["register", "cmd_render", "cmd_show_setup"]
