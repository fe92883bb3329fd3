"""Rendering entry points: ground-truth light fields and physically simulated coded captures.

Both render the scene with Mitsuba through the sensors of :mod:`lfsim.render.sensors`, with
the ``box`` reconstruction filter (each sample lands only in its own pixel) and the
``stratified`` sampler when a pass's sample count is a square (``independent`` otherwise,
or on request).  Large renders run as several passes of equal sample count with different
seeds, averaged; progress is shown per pass.

One configuration drives both halves of the testbed: :func:`render_capture` reads the mask
tile, shear, mask pitch, aperture cell and aperture codes from the same
:class:`~lfsim.optics.designs.CameraDesign` whose ``build`` gives the discrete operator Phi,
and returns that operator with the images.

Physical layout of a mask design (metres, reported in the capture's metadata)
--------------------------------------------------------------------------------
The aperture cell is ``delta = A / U``; the design's ``aperture_cell`` (delta in sensor pixel
pitches, default ``q / s``) fixes the sensor pixel pitch ``p = delta / aperture_cell``; the
thin lens then sits at ``d_a = p F / p_f`` from the sensor (``p_f``: the pixel footprint on
the focal plane), the mask at ``d_l = s d_a`` with pitch ``q p``.  The ray from sensor point
``x`` to aperture point ``nu`` crosses the mask at ``xi = (1 - s) x + s nu``; divided by the
mask pitch this is ``px_step * x / p + view_shift * nu / delta`` mask pixels.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from ..progress import progress_bar
from ..errors import LfsimError
from ..lightfield import Geometry, LightField
from . import cache as C
from . import sensors as S
from .scenes import Scene, get_scene
from .setup import init
from ..optics.designs import CodedAperture, CodedLenslet, DualLayer, Lenslet, MaskAtOffset
from ..errors import check_array, check_memory
from ..optics.designs import CameraDesign, get_design
from ..io.capture import Capture

#: the widest horizontal field of view a camera may have (degrees, exclusive)
MAX_FOV = 179

def _pass_samples() -> int:
    """Samples (pixels x spp) rendered per pass, ``$LFSIM_PASS_SAMPLES`` or 2^26: bounds the
    memory of one Mitsuba launch."""
    v = os.environ.get("LFSIM_PASS_SAMPLES")
    if v is None:
        return 1 << 26
    try:
        n = int(v)
    except ValueError:
        n = 0
    if not 1 <= n <= 1 << 34:
        raise LfsimError(f"LFSIM_PASS_SAMPLES must be an integer in [1, 2^34], got {v!r}")
    return n



# -- validation ----------------------------------------------------------------------------

def _posint(name, v, lo=1):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) and not (isinstance(v, float) and v.is_integer()):
        raise LfsimError(f"{name} must be an integer >= {lo}, got {v!r}")
    if int(v) < lo:
        raise LfsimError(f"{name} must be an integer >= {lo}, got {v}")
    return int(v)


def _posfloat(name, v, why=""):
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise LfsimError(f"{name} must be a number, got {v!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise LfsimError(f"{name} must be > 0{why}, got {v}")
    return f


def camera(scene: Scene, *, views=None, size=None, focus=None, aperture=None, fov=None) -> dict:
    """The scene's default camera with overrides applied and checked."""
    cam = dict(scene.camera)
    if views is not None:
        cam["views"] = views
    if size is not None:
        cam["size"] = size
    if focus is not None:
        cam["focus"] = focus
    if aperture is not None:
        cam["aperture"] = aperture
    if fov is not None:
        cam["fov"] = fov
    V = _posint("views", cam["views"])
    sz = cam["size"]
    if np.ndim(sz) != 1 or len(sz) != 2:
        raise LfsimError(f"size must be two integers W H, got {sz!r}")
    W, H = _posint("width", sz[0]), _posint("height", sz[1])
    F = _posfloat("focus", cam["focus"], " (the focal plane must lie in front of the lens)")
    A = _posfloat("aperture", cam["aperture"])
    fv = _posfloat("fov", cam["fov"])
    if fv >= MAX_FOV:
        raise LfsimError(f"fov must lie in (0, {MAX_FOV}) degrees, got {fv}")
    pf = 2 * F * math.tan(math.radians(fv) / 2) / W
    rays = V * V * W * H   # one wavefront of one sample per ray at least, and the film
    if rays > 2**31 - 1:
        raise LfsimError(f"{V}x{V} views of {W}x{H} px are {rays} rays per sample, beyond the renderer's "
                         f"2^31 limit; render fewer views or pixels")
    check_memory(64.0 * rays, f"rendering {V}x{V} views of {W}x{H} px")
    return {"views": V, "size": [W, H], "focus": F, "aperture": A, "fov": fv, "footprint": pf}


def disparity(cam: dict, depth) -> np.ndarray:
    """Thin-lens disparity (pixels per view step) of points at ``depth`` for camera ``cam``:
    ``d = delta (F / z - 1) / p_f``, positive in front of the focal plane."""
    z = np.asarray(depth, np.float64)
    return (cam["aperture"] / cam["views"]) * (cam["focus"] / z - 1.0) / cam["footprint"]


def _to_world():
    import mitsuba as mi

    return mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, -1], up=[0, 1, 0])


def _passes(spp: int, pixels: int, sampler: str | None) -> tuple[int, int, str]:
    """(passes, spp per pass, sampler type)."""
    cap = max(1, _pass_samples() // max(pixels, 1))
    small = [d for d in range(1, math.isqrt(spp) + 1) if spp % d == 0]
    divs = [d for d in set(small + [spp // d for d in small]) if d <= cap] or [1]
    best = max(divs)
    squares = [d for d in divs if int(math.isqrt(d)) ** 2 == d]
    per = max(squares) if squares and max(squares) * 4 >= best else best
    kind = sampler or ("stratified" if int(math.isqrt(per)) ** 2 == per else "independent")
    if kind not in ("stratified", "independent"):
        raise LfsimError(f"sampler must be 'stratified' or 'independent', got {sampler!r}")
    return spp // per, per, kind


def _progress(total, desc, on):
    return progress_bar(total=total, desc=desc, unit="pass", disable=not on, leave=False)


def _scene_spec(scene: Scene, params: dict, frame: int) -> dict:
    import inspect

    try:
        src = inspect.getsource(scene.builder)
    except (OSError, TypeError):
        src = getattr(scene.builder, "__qualname__", repr(scene.builder))
    return {"scene": scene.name, "manifest": scene.manifest, "params": params, "frame": frame,
            "builder": C.hashlib.sha256(src.encode()).hexdigest()[:12]}


def _render_passes(mi_scene, sensors: list, spp: int, pixels: int, seed: int, sampler, desc, progress):
    """Average of passes for each sensor index; list of float64 arrays (H, W, C)."""
    import mitsuba as mi

    n, per, _ = _passes(spp, pixels, sampler)
    out = []
    with _progress(n * len(sensors), desc, progress) as bar:
        for si, sensor in enumerate(sensors):
            acc = None
            for k in range(n):
                img = mi.render(mi_scene, sensor=sensor, spp=per, seed=int(seed) * 7919 + si * 104729 + k)
                a = np.array(img, np.float64)
                acc = a if acc is None else acc + a
                bar.update(1)
            out.append(acc / n)
    return out


def _film(width, height, mono: bool) -> dict:
    return {"type": "hdrfilm", "width": int(width), "height": int(height), "rfilter": {"type": "box"},
            "pixel_format": "luminance" if mono else "rgb", "component_format": "float32"}


def _channels(img: np.ndarray, want: int) -> np.ndarray:
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[-1] == want:
        return img
    if want == 1:
        return (0.2126 * img[..., 0:1] + 0.7152 * img[..., 1:2] + 0.0722 * img[..., 2:3])
    return np.repeat(img[..., :1], 3, axis=-1)


def _load(scene: Scene, params, frame, sensors: dict, max_depth, pass_spp, sampler_kind):
    import mitsuba as mi

    objs = scene.build(params, frame)
    d = {"type": "scene", "integrator": {"type": "path", "max_depth": int(max_depth), "hide_emitters": False}}
    for name, sd in sensors.items():
        sd = dict(sd)
        sd["sampler"] = {"type": sampler_kind, "sample_count": int(pass_spp)}
        d[name] = sd
    d.update(objs)
    try:
        return mi.load_dict(d)
    except RuntimeError as e:
        raise LfsimError(f"scene {scene.name!r} failed to load: {str(e).splitlines()[-1]}") from None


def _common(scene, params, frame, spp, seed, max_depth):
    sc = get_scene(scene)
    p = sc.params(params)
    frame = _posint("frame", frame, lo=0)
    n = sc.n_frames(p)
    if frame >= n:
        raise LfsimError(f"scene {sc.name!r}: frame {frame} outside 0..{n - 1}")
    spp = _posint("spp", spp)
    seed = _posint("seed", seed, lo=0)
    md = int(sc.needs.get("max_depth", 8)) if max_depth is None else _posint("max_depth", max_depth)
    return sc, p, frame, spp, seed, md


# -- light fields --------------------------------------------------------------------------

def render_lightfield(scene, *, views=None, size=None, spp: int = 64, focus=None, aperture=None, fov=None,
                      frame: int = 0, params: dict | None = None, view_model: str = "pinhole", seed: int = 0,
                      sampler: str | None = None, max_depth: int | None = None, cache: bool = True,
                      progress: bool = False) -> LightField:
    """Render the ``views x views`` sub-aperture views of ``scene`` in one pass.

    Parameters
    ----------
    scene : str or Scene
        A scene of :func:`lfsim.render.scenes.scene_names` (or a :class:`Scene`).
    views : int
        Views per side (V = U); default from the scene's manifest.
    size : (W, H)
        Pixels per view.
    spp : int
        Samples per pixel (per view).
    focus, aperture, fov : float
        Focal plane distance (m), aperture side (m), horizontal field of view (deg).
    view_model : {'pinhole', 'box'}
        Pinhole views (one aperture point per cell) or box views (integrated over the cell).

    Returns
    -------
    LightField of shape (V, V, H, W, C), C = the scene's channels; ``geometry.pixel_pitch``
    is the pixel footprint on the focal plane.

    Notes
    -----
    View ``(v, u)`` of a point at depth ``z`` is shifted by ``-d (u - cu, v - cv)`` from the
    centre view with ``d = (A / V) (F / z - 1) / p_f`` (:func:`disparity`).
    """
    sc, p, frame, spp, seed, md = _common(scene, params, frame, spp, seed, max_depth)
    cam = camera(sc, views=views, size=size, focus=focus, aperture=aperture, fov=fov)
    if view_model not in ("pinhole", "box"):
        raise LfsimError(f"view_model must be 'pinhole' or 'box', got {view_model!r}")
    mono = int(sc.needs.get("channels", 3)) == 1
    st = init(mono=mono)
    V = cam["views"]
    W, H = cam["size"]
    C_ = 1 if mono else 3
    spec = {"kind": "lightfield", **_scene_spec(sc, p, frame), "camera": cam, "spp": spp, "seed": seed,
            "view_model": view_model, "sampler": sampler, "max_depth": md, "variant": st.variant}
    k = C.key(spec)
    dest = C.path("lightfield", sc.name, k, ".npz")
    source = {"scene": sc.name, "params": p, "frame": frame, "spp": spp, "seed": seed, "view_model": view_model,
              "views": V, "size": [W, H], "fov": cam["fov"], "max_depth": md, "variant": st.variant,
              "renderer": "mitsuba", "cache_key": k}
    geo = Geometry(focus=cam["focus"], aperture=cam["aperture"], pixel_pitch=cam["footprint"], source=source)
    if cache and os.path.exists(dest):
        hit = C.load_array(dest)
        if hit is not None and hit[0].shape == (V, V, H, W, C_):
            src = {**hit[1].get("source", source), "from_cache": True}
            return LightField(hit[0], Geometry(geo.focus, geo.aperture, geo.pixel_pitch, src), check=False)
    cfg = S.LightFieldConfig(W, H, (V, V), cam["focus"], cam["aperture"], cam["footprint"], _to_world(),
                             view_model=view_model)
    key = S.put_config(cfg)
    try:
        n, per, kind = _passes(spp, V * V * W * H, sampler)
        mi_scene = _load(sc, p, frame, {"sensor": {"type": "lfsim_lightfield", "config": key,
                                                   "film": _film(V * W, V * H, st.channels == 1)}}, md, per, kind)
        t0 = time.perf_counter()
        img = _render_passes(mi_scene, [0], spp, V * V * W * H, seed, sampler, f"render {sc.name}", progress)[0]
        elapsed = time.perf_counter() - t0
    finally:
        S.drop_config(key)
    img = _channels(img, C_)
    data = img.reshape(V, H, V, W, C_).transpose(0, 2, 1, 3, 4).astype(np.float32)
    data = np.ascontiguousarray(np.maximum(data, 0))
    source["render_seconds"] = round(elapsed, 3)
    if cache:
        C.save_array(dest, data, {"source": source})
    return LightField(data, geo, check=False)


# -- coded captures ------------------------------------------------------------------------

def _coded_configs(design, cam: dict, shape, aperture_model: str, lenslet_footprint: str) -> list:
    V, U, H, W = shape
    base = dict(width=W, height=H, views=(V, U), focus=cam["focus"], aperture=cam["aperture"],
                footprint=cam["footprint"], to_world=_to_world(), aperture_model=aperture_model)

    cfgs = []
    lay = design.physical_layout(cam)
    for k in range(design.shots):
        if isinstance(design, MaskAtOffset):
            tile = np.asarray(design.mask_tile(k, shape), np.float32)
            wrap = design.tile is not None
            ps, vs = lay["px_step"], lay["view_shift"]
            if wrap:
                off = (0, 0)
            else:  # the untiled mask starts at the smallest footprint coordinate, as in the design
                cmin = lambda n: min(vs * (i - (n - 1) / 2) for i in range(n))  # noqa: E731
                off = (-int(math.floor(round(cmin(V), 9))), -int(math.floor(round(cmin(U), 9))))
            code = design.aperture().code(V, U, k) if isinstance(design, DualLayer) else None
            cfgs.append(S.CodedConfig(**base, mask=tile, mask_wrap=wrap, mask_offset=off, px_step=ps,
                                      view_shift=vs, aperture_code=code))
        elif isinstance(design, CodedAperture):
            cfgs.append(S.CodedConfig(**base, aperture_code=design.code(V, U, k)))
        elif isinstance(design, Lenslet):
            pc = None
            if isinstance(design, CodedLenslet):
                # the pixel code is an attenuator on the sensor itself (s = 0)
                pc = design.build(shape).weights[k].sum(axis=(0, 1))
            cfgs.append(S.CodedConfig(**base, lenslet=True, lenslet_footprint=lenslet_footprint, pixel_code=pc))
        else:
            raise LfsimError(f"render_capture: no physical model for design kind {design.kind!r}")
    for c in cfgs:  # an attenuator transmits between nothing and everything
        for what, a in (("mask", c.mask), ("aperture code", c.aperture_code), ("pixel code", c.pixel_code)):
            if a is not None:
                check_array(a, f"{design.label()}: {what}", lo=0.0, hi=1.0)
    return cfgs


def render_capture(scene, design, *, views=None, size=None, spp: int = 64, seed: int = 0, focus=None,
                   aperture=None, fov=None, frame: int = 0, params: dict | None = None,
                   aperture_model: str = "points", lenslet_footprint: str = "pixel", sampler: str | None = None,
                   max_depth: int | None = None, cache: bool = True, progress: bool = False, sensor=None):
    """Physically render the sensor images of ``design`` looking at ``scene``.

    Every ray is weighted by the coded layers it crosses (the mask at ``xi = (1 - s) x + s nu``,
    the aperture code, the lenslet's cell selection); nothing goes through Phi.

    Parameters
    ----------
    scene : str or Scene
    design : CameraDesign or str
        A design object or catalogue name (:func:`lfsim.optics.designs.get_design`).
    aperture_model : {'points', 'open'}
        ``points``: the aperture is the grid of the V x U view points (pinhole views; the
        discrete model is exact for integer-aligned designs).  ``open``: the whole square
        aperture (box views; the discrete model is then an approximation).
    lenslet_footprint : {'pixel', 'lenslet'}
        Lenslet designs: each pixel records its own spatial footprint (the discrete model's
        view mosaic) or the whole lenslet's.

    Notes
    -----
    With the stratified sampler, ``spp = (k V)^2`` (25, 100, 400, ... for 5 x 5 views) puts
    the same number of samples in every aperture cell and converges fastest.

    Returns
    -------
    Capture
        ``images`` of shape (S, H, W, C), ``operator = design.build((V, V, H, W))``, and
        ``meta`` with the design, scene, settings and the physical layout.
    """

    if isinstance(design, str):
        design = get_design(design)
    if not isinstance(design, CameraDesign):
        raise LfsimError(f"render_capture: design must be a CameraDesign or a catalogue name, got {type(design).__name__}")
    sc, p, frame, spp, seed, md = _common(scene, params, frame, spp, seed, max_depth)
    cam = camera(sc, views=views, size=size, focus=focus, aperture=aperture, fov=fov)
    if aperture_model not in ("points", "open"):
        raise LfsimError(f"aperture_model must be 'points' or 'open', got {aperture_model!r}")
    if lenslet_footprint not in ("pixel", "lenslet"):
        raise LfsimError(f"lenslet_footprint must be 'pixel' or 'lenslet', got {lenslet_footprint!r}")
    V = cam["views"]
    W, H = cam["size"]
    shape = (V, V, H, W)
    op = design.build(shape)
    mono = int(sc.needs.get("channels", 3)) == 1
    st = init(mono=mono)
    C_ = 1 if mono else 3
    spec = {"kind": "capture", **_scene_spec(sc, p, frame), "camera": cam, "spp": spp, "seed": seed,
            "design": design.to_dict(), "aperture_model": aperture_model, "lenslet_footprint": lenslet_footprint,
            "sampler": sampler, "max_depth": md, "variant": st.variant}
    k = C.key(spec)
    dest = C.path("capture", sc.name, k, ".npz")
    meta = {"source": "physical", "renderer": "mitsuba", "scene": sc.name, "params": p, "frame": frame,
            "design": design.to_dict(), "spp": spp, "seed": seed, "aperture_model": aperture_model,
            "lenslet_footprint": lenslet_footprint, "camera": cam, "max_depth": md, "variant": st.variant,
            "layout": design.physical_layout(cam), "aligned": bool(getattr(design, "aligned", True)),
            "cache_key": k}
    if cache and os.path.exists(dest):
        hit = C.load_array(dest)
        if hit is not None and hit[0].shape == (design.shots, H, W, C_):
            return _finish(hit[0], op, {**hit[1].get("meta", meta), "from_cache": True}, sensor, seed)
    cfgs = _coded_configs(design, cam, shape, aperture_model, lenslet_footprint)
    keys = [S.put_config(c) for c in cfgs]
    try:
        n, per, kind = _passes(spp, W * H, sampler)
        sensors = {f"sensor{i:02d}": {"type": "lfsim_coded", "config": kk, "film": _film(W, H, st.channels == 1)}
                   for i, kk in enumerate(keys)}
        mi_scene = _load(sc, p, frame, sensors, md, per, kind)
        t0 = time.perf_counter()
        imgs = _render_passes(mi_scene, list(range(len(keys))), spp, W * H, seed, sampler,
                              f"capture {sc.name}", progress)
        meta["render_seconds"] = round(time.perf_counter() - t0, 3)
    finally:
        for kk in keys:
            S.drop_config(kk)
    images = np.stack([_channels(im, C_) for im in imgs]).astype(np.float32)
    images = np.maximum(images, 0)
    if cache:
        C.save_array(dest, images, {"meta": meta})
    return _finish(images, op, meta, sensor, seed)


def _finish(images, op, meta, sensor, seed):
    if sensor is not None:  # what the sensor clipped, counted on the recorded (noisy) signal
        images, clipped = sensor.record(images, np.random.default_rng(seed))
        meta = {**meta, "sensor": sensor.to_dict(), **clipped}
    return Capture(images, op, meta)
