"""pyvista drawing of the optical set-up: camera (aperture, mask plane, sensor), the scene's
geometry and a few ray bundles, rendered off screen (EGL, no display needed).

The scene side is to scale (metres).  The sensor side is drawn schematically: the sensor
sits at ``L = 0.15 F`` behind the aperture (its real distance ``d_a`` is in the capture
metadata) with the mask at ``s L`` in front of it; the image on it is inverted as in a real
camera.  Each bundle is the set of rays from one sensor pixel through the view points of
the aperture, converging on the focal plane and continuing to the first surface they hit.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import LfsimError, check_memory
from ..output import write_file
from ..optics.designs import CameraDesign, MaskAtOffset, get_design
from ..render.core import camera
from ..render.scenes import get_scene
from ..render.setup import init


def _xf(obj) -> np.ndarray:
    t = obj.get("to_world")
    return np.eye(4) if t is None else np.array(t.matrix, np.float64).reshape(4, 4)


def _colour(obj) -> tuple[np.ndarray | None, tuple]:
    em = obj.get("emitter")
    if em is not None:
        rad = em["radiance"]
        if rad["type"] == "bitmap":
            a = np.array(rad["data"], np.float32)[::-1]
            a = np.repeat(a, 3, axis=2) if a.shape[2] == 1 else a
            disp = np.clip(a / max(float(np.percentile(a, 99)), 1e-6), 0, 1) ** (1 / 2.2)
            return (disp * 255).astype(np.uint8), tuple(disp.reshape(-1, 3).mean(0))
        v = np.clip(np.array(rad["value"], np.float64) / max(max(rad["value"]), 1e-6), 0, 1)
        return None, tuple(v)
    b = obj.get("bsdf", {})
    return None, {"dielectric": (0.7, 0.85, 1.0), "roughconductor": (0.85, 0.7, 0.3)}.get(b.get("type"), (0.6, 0.6, 0.6))


def _hit_distances(mi, mscene, O: np.ndarray, D: np.ndarray, miss: float) -> np.ndarray:
    """Distance along each ray (origins ``O``, directions ``D``) to the first surface, ``miss``
    where it hits nothing; one vectorised query, or ray by ray in a scalar variant."""
    if mi.variant().startswith("scalar"):
        out = []
        for o, d in zip(O, D):
            si = mscene.ray_intersect(mi.Ray3f(mi.Point3f(*map(float, o)), mi.Vector3f(*map(float, d))))
            out.append(float(si.t) if bool(si.is_valid()) else miss)
        return np.array(out, np.float64)
    ray = mi.Ray3f(mi.Point3f(*(mi.Float(O[:, i]) for i in range(3))), mi.Vector3f(*(mi.Float(D[:, i]) for i in range(3))))
    si = mscene.ray_intersect(ray)
    return np.where(np.array(si.is_valid(), bool), np.array(si.t, np.float64), miss)


def show_setup(scene, output: str, *, design="random", params=None, frame: int = 0, focus=None, aperture=None,
               window=(1200, 800), bundles: int = 5, force: bool = False) -> dict:
    """Draw ``scene`` and the camera to ``output`` (PNG); returns what was drawn."""
    if len(window) != 2 or not all(isinstance(w, (int, np.integer)) and 16 <= w <= 8192 for w in window):
        raise LfsimError(f"show-setup: window must be two integers in [16, 8192], got {tuple(window)}")
    check_memory(96.0 * window[0] * window[1], f"a {window[0]}x{window[1]} off-screen window")
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv
    sc = get_scene(scene)
    p = sc.params(params)
    d = get_design(design) if isinstance(design, str) else design
    if not isinstance(d, CameraDesign):
        raise LfsimError("show-setup: design must be a catalogue name or a CameraDesign")
    cam = camera(sc, focus=focus, aperture=aperture)
    init(mono=int(sc.needs.get("channels", 3)) == 1)
    objs = sc.build(p, frame)
    pv.OFF_SCREEN = True
    pl = pv.Plotter(off_screen=True, window_size=list(window))
    pl.set_background("white")
    n_shapes = 0
    for name, obj in objs.items():
        kind = obj.get("type")
        M = _xf(obj)
        tex, col = _colour(obj)
        if kind == "rectangle":
            mesh = pv.Plane(center=(0, 0, 0), direction=(0, 0, 1), i_size=2, j_size=2).transform(M, inplace=False)
        elif kind == "disk":
            mesh = pv.Disc(center=(0, 0, 0), inner=0, outer=1, normal=(0, 0, 1), c_res=24).transform(M, inplace=False)
        elif kind == "sphere":
            mesh = pv.Sphere(radius=float(obj["radius"]), center=tuple(obj["center"]))
        else:
            continue
        n_shapes += 1
        if tex is not None and kind == "rectangle":
            pl.add_mesh(mesh, texture=pv.numpy_to_texture(np.ascontiguousarray(tex)), opacity=0.95)
        else:
            pl.add_mesh(mesh, color=col, opacity=0.95 if kind != "sphere" or "bsdf" not in obj else 0.6,
                        smooth_shading=True)
    F, A, V = cam["focus"], cam["aperture"], cam["views"]
    W, H = cam["size"]
    pf = cam["footprint"]
    delta = A / V
    L = 0.15 * F
    s = float(d.shear) if isinstance(d, MaskAtOffset) else (1.0 if d.kind == "coded-aperture" else 0.0)
    # camera frame: looks along -z, aperture in z = 0, sensor at z = +L, mask at z = L (1 - s)
    hx, hy = W * pf / 2 * L / F, H * pf / 2 * L / F
    pl.add_mesh(pv.Plane(center=(0, 0, L), direction=(0, 0, 1), i_size=2 * hx, j_size=2 * hy), color=(0.2, 0.2, 0.25),
                opacity=0.8)
    if s > 0:
        mx, my = hx * (1 - s) + A / 2 * s, hy * (1 - s) + A / 2 * s
        pl.add_mesh(pv.Plane(center=(0, 0, L * (1 - s)), direction=(0, 0, 1), i_size=2 * mx, j_size=2 * my),
                    color=(0.9, 0.3, 0.2), opacity=0.35, show_edges=True)
    ap = pv.Plane(center=(0, 0, 0), direction=(0, 0, 1), i_size=A, j_size=A, i_resolution=V, j_resolution=V)
    pl.add_mesh(ap, color=(0.1, 0.6, 0.2), show_edges=True, opacity=0.6)
    hwf, hhf = W * pf / 2, H * pf / 2
    pl.add_mesh(pv.Plane(center=(0, 0, -F), direction=(0, 0, 1), i_size=2 * hwf, j_size=2 * hhf).extract_feature_edges(),
                color=(0.1, 0.3, 0.9), line_width=2)
    # labels: the small parts near the camera get theirs on a leader line, apart from each other
    marks = [((hx, -hy, L), f"sensor ({W}x{H} px)"), ((0.0, -6.0 * hy, 0.0), f"aperture, {V}x{V} views (A = {A:g} m)"),
             ((hwf, hhf, -F), f"focal plane (F = {F:g} m)")]
    leaders = [((0.0, -A / 2, 0.0), marks[1][0])]
    if s > 0:
        marks.insert(1, ((0.0, 3.5 * hy, L * (1 - s)), f"mask ({d.label()}, s = {s:g})"))
        leaders.append(((0.0, my, L * (1 - s)), marks[1][0]))
    for a0, a1 in leaders:
        pl.add_mesh(pv.Line(a0, a1), color="black", line_width=1)
    for at, text in marks:   # one actor each: VTK would drop labels that overlap within one
        pl.add_point_labels(np.array([at], float), [text], font_size=16, point_size=6, point_color="black",
                            text_color="black", shape_color="white", shape_opacity=0.8, always_visible=True)
    # ray bundles
    import mitsuba as mi

    mscene = mi.load_dict({"type": "scene", **objs})
    pts = [(0.5, 0.5), (0.15, 0.2), (0.85, 0.2), (0.15, 0.8), (0.85, 0.8)][:max(1, bundles)]
    cu = (V - 1) / 2
    origins, dirs, sensor_pts = [], [], []
    for fx, fy in pts:
        X = np.array([(fx - 0.5) * 2 * hwf, (0.5 - fy) * 2 * hhf, -F])  # focal-plane point (+x image-right)
        xs = np.array([-X[0] * L / F, -X[1] * L / F, L])                # inverted sensor point
        for v in (0, V - 1):
            for u in (0, V - 1):
                o = np.array([delta * (u - cu), -delta * (v - cu), 0.0])
                dvec = (X - o) / np.linalg.norm(X - o)
                origins.append(o)
                dirs.append(dvec)
                sensor_pts.append(xs)
    O = np.array(origins, np.float32)
    D = np.array(dirs, np.float32)
    ts = _hit_distances(mi, mscene, O, D, 1.3 * F)
    lines = []
    for o, dvec, xs, t in zip(O, D, sensor_pts, ts):
        lines.append((xs, o))
        lines.append((o, o + dvec * min(float(t), 4 * F)))
    seg = np.array([q for pair in lines for q in pair])
    cells = np.hstack([[2, 2 * i, 2 * i + 1] for i in range(len(lines))])
    pl.add_mesh(pv.PolyData(seg, lines=cells), color=(0.95, 0.6, 0.0), line_width=1.5)
    pl.camera_position = [(1.2 * F, 0.6 * F, 0.9 * F), (0, 0, -0.6 * F), (0, 1, 0)]
    pl.add_text(f"{sc.name}: F = {F:g} m, A = {A:g} m, {V}x{V} views, {d.label()} (s = {s:g})\n"
                f"grey: sensor, red: mask, green: aperture, blue: focal plane, orange: rays of the corner "
                f"views\n(sensor distance drawn at {L / F:g} F, not to scale)", font_size=10, color="black")
    write_file(output, lambda tmp: pl.screenshot(tmp), force=force, kind="png")
    pl.close()
    return {"shapes": n_shapes, "bundles": len(pts), "camera": {k: cam[k] for k in ("focus", "aperture", "views")},
            "layout": d.physical_layout(cam) if isinstance(d, MaskAtOffset) else {}}
