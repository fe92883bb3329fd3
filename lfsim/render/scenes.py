"""The scene library: a manifest per scene (``scenes/<name>.json``) and the code that builds it.

A :class:`Scene` turns its parameters and a frame number into the Mitsuba objects of the
scene (a dict for ``mi.load_dict`` without sensor and integrator).  The camera looks along
``-z`` from the origin with ``+x`` to image-right and ``+y`` up; objects sit at ``z = -depth``.
Each manifest's ``needs`` tells the renderer what to simulate (``max_depth``, channels,
frames); see ``scenes/README.md``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import LfsimError
from . import textures as T

SCENE_DIR = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", "scenes"))

_BUILDERS: dict[str, Callable] = {}


def _builder(name):
    def deco(f):
        _BUILDERS[name] = f
        return f
    return deco


@dataclass
class Scene:
    """A named scene: manifest + builder ``build(params, frame) -> dict``."""

    name: str
    manifest: dict
    builder: Callable = field(repr=False)

    @property
    def needs(self) -> dict:
        return self.manifest["needs"]

    @property
    def camera(self) -> dict:
        return self.manifest["camera"]

    @property
    def frames(self) -> int:
        return int(self.needs.get("frames", 1))

    def params(self, overrides: dict | None = None) -> dict:
        """Defaults with ``overrides`` applied; unknown names and wrong types are errors."""
        p = dict(self.manifest.get("params", {}))
        for k, v in (overrides or {}).items():
            if k not in p:
                known = ", ".join(sorted(p)) or "none"
                raise LfsimError(f"scene {self.name!r} has no parameter {k!r} (parameters: {known})")
            p[k] = _coerce(self.name, k, v, p[k])
            lo_hi = self.manifest.get("ranges", {}).get(k)
            if lo_hi is not None:
                vals = p[k] if isinstance(p[k], list) else [p[k]]
                if not all(lo_hi[0] <= x <= lo_hi[1] for x in vals):
                    raise LfsimError(f"scene {self.name!r}: parameter {k} must lie in [{lo_hi[0]}, {lo_hi[1]}], "
                                     f"got {p[k]}")
                if isinstance(p[k], list) and vals != sorted(vals):
                    raise LfsimError(f"scene {self.name!r}: parameter {k} must be ascending, got {p[k]}")
        return p

    def n_frames(self, params: dict) -> int:
        return int(params.get("frames", self.frames))

    def build(self, params: dict, frame: int = 0) -> dict:
        n = self.n_frames(params)
        if int(frame) != frame or not 0 <= frame < n:
            raise LfsimError(f"scene {self.name!r}: frame {frame} outside 0..{n - 1}")
        return self.builder(params, int(frame), self)


def _coerce(scene, key, value, default):
    try:
        if isinstance(value, str) and not isinstance(default, str):
            value = json.loads(value)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError
            if not math.isfinite(value):  # json reads 1e400 as inf
                raise LfsimError(f"scene {scene!r}: parameter {key} must be finite, got {value!r}")
            if isinstance(default, int) and value != int(value):   # 1.5 frames is not an integer
                raise ValueError
            value = float(value) if isinstance(default, float) else int(value)
        elif isinstance(default, list):
            value = [float(x) for x in value]
            if len(value) != len(default):
                raise ValueError
    except (ValueError, TypeError):
        raise LfsimError(f"scene {scene!r}: parameter {key}={value!r} is not a valid {type(default).__name__}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise LfsimError(f"scene {scene!r}: parameter {key} must be finite")
    return value


def scene_names() -> list[str]:
    if not os.path.isdir(SCENE_DIR):
        return []
    return sorted(f[:-5] for f in os.listdir(SCENE_DIR) if f.endswith(".json") and f[:-5] in _BUILDERS)


def get_scene(name) -> Scene:
    """The scene ``name`` (or ``name`` itself when it is already a :class:`Scene`)."""
    if isinstance(name, Scene):
        return name
    path = os.path.join(SCENE_DIR, f"{name}.json")
    if name not in _BUILDERS or not os.path.exists(path):
        raise LfsimError(f"unknown scene {name!r}; known: {', '.join(scene_names())}")
    with open(path) as f:
        manifest = json.load(f)
    return Scene(name, manifest, _BUILDERS[name])


# -- building blocks ---------------------------------------------------------------------

def _mono() -> bool:
    import mitsuba as mi

    return mi.variant().endswith("_mono")


def bitmap(tex: np.ndarray, filter_type: str = "bilinear") -> dict:
    """A Mitsuba bitmap texture of linear values (row 0 = top of the texture in the image)."""
    import mitsuba as mi

    a = np.asarray(tex, np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if _mono():
        if a.shape[2] == 3:
            a = (0.2126 * a[..., :1] + 0.7152 * a[..., 1:2] + 0.0722 * a[..., 2:3])
    elif a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    # Mitsuba's rectangle maps texture row 0 to its bottom edge: flip so row 0 is on top
    return {"type": "bitmap", "data": mi.TensorXf(np.ascontiguousarray(a[::-1])), "raw": True,
            "filter_type": filter_type, "wrap_mode": "clamp"}


def card(depth: float, width: float, height: float, tex, cx: float = 0.0, cy: float = 0.0,
         angle: float = 0.0, scale: float = 1.0) -> dict:
    """An emissive textured rectangle facing the camera, centred at (cx, cy, -depth).
    ``tex`` is an (h, w[, c]) array or an RGB triple; ``angle`` rotates it in its plane (deg)."""
    import mitsuba as mi

    xf = (mi.ScalarTransform4f().translate([cx, cy, -depth]).rotate([0, 0, 1], angle)
          .scale([width / 2, height / 2, 1]))
    rad = {"type": "rgb", "value": list(map(float, tex))} if np.ndim(tex) == 1 else bitmap(tex)
    if scale != 1.0 and rad["type"] == "bitmap":
        rad = {"type": "bitmap", **{k: v for k, v in rad.items() if k != "type"}}
        rad["data"] = rad["data"] * scale
    return {"type": "rectangle", "to_world": xf, "emitter": {"type": "area", "radiance": rad}}


def half_extent(depth: float, fov_deg: float, aspect: float) -> tuple[float, float]:
    """Half width and half height of the default view at ``depth``."""
    hw = depth * math.tan(math.radians(fov_deg) / 2)
    return hw, hw / aspect


def _aspect(scene: Scene) -> float:
    W, H = scene.camera["size"]
    return W / H


def _background(scene: Scene, depth: float, tex, margin: float = 1.6) -> dict:
    hw, hh = half_extent(depth, scene.camera["fov"], _aspect(scene))
    return card(depth, 2 * hw * margin, 2 * hh * margin * 1.3, tex)


# -- scenes ------------------------------------------------------------------------------

@_builder("plane")
def _plane(p, frame, scene):
    z = float(p["distance"])
    if not z > 0:
        raise LfsimError(f"scene 'plane': distance must be > 0, got {z}")
    n = int(p["texels"])
    if p["texture"] == "sinusoids":
        tex = T.sinusoids((n, n), (float(p["period"]), float(p["period"]) * 1.25))
    elif p["texture"] == "noise":
        tex = T.noise((n, n), np.random.default_rng(int(p["seed"])), sigma=n / 400)
    else:
        raise LfsimError(f"scene 'plane': texture must be 'sinusoids' or 'noise', got {p['texture']!r}")
    hw, _ = half_extent(z, scene.camera["fov"], 1.0)
    side = 2 * hw * 1.5
    return {"plane": card(z, side, side, tex)}


@_builder("cards")
def _cards(p, frame, scene):
    rng = np.random.default_rng(11)
    fov, asp = scene.camera["fov"], _aspect(scene)
    bg, _ = T.real_or_noise("illum-bikes", rng)
    a, _ = T.real_or_noise("hci-antinous", rng)
    out = {"background": _background(scene, 2.5, bg)}
    hw, hh = half_extent(0.75, fov, asp)
    out["front"] = card(0.75, 0.9 * hh, 0.9 * hh, a, cx=-0.45 * hw, cy=-0.1 * hh, angle=4)
    hw, hh = half_extent(1.0, fov, asp)
    out["middle"] = card(1.0, 0.9 * hw, 0.55 * hh, T.text((256, 416), rng, lines=6), cx=0.25 * hw, cy=0.35 * hh, angle=-3)
    hw, hh = half_extent(1.4, fov, asp)
    out["back"] = card(1.4, 0.7 * hw, 0.8 * hh, T.noise((256, 256), rng, sigma=2.5), cx=0.45 * hw, cy=-0.45 * hh, angle=8)
    return out


@_builder("chart-at-depth")
def _chart(p, frame, scene):
    z = float(p["distance"])
    if not z > 0:
        raise LfsimError(f"scene 'chart-at-depth': distance must be > 0, got {z}")
    s = float(p["size"]) * z  # the chart subtends the same angle at every distance
    rng = np.random.default_rng(2)
    return {"chart": card(z, s, s, T.resolution_chart(1024)),
            "background": _background(scene, max(3.0, 1.5 * z), T.noise((256, 256), rng, sigma=3, colour=False) * 0.6)}


@_builder("occluded")
def _occluded(p, frame, scene):
    import mitsuba as mi

    rng = np.random.default_rng(int(p["seed"]))
    fov, asp = scene.camera["fov"], _aspect(scene)
    out = {"background": _background(scene, 1.6, T.text((512, 768), rng, lines=14))}
    sph, _ = T.real_or_noise("lytro1-img0001", rng)
    out["object"] = {"type": "sphere", "center": [0.02, -0.01, -1.1], "radius": 0.11,
                     "emitter": {"type": "area", "radiance": bitmap(sph)}}
    hw, hh = half_extent(0.75, fov, asp)
    n = int(p["leaves"])
    if n < 0:
        raise LfsimError("scene 'occluded': leaves must be >= 0")
    for i in range(n):
        z = rng.uniform(0.72, 0.80)
        cx = rng.uniform(-0.7, 0.9) * hw
        cy = rng.uniform(-1.0, 1.0) * hh
        # leaves gather in a bush around the right of the object
        if rng.random() < 0.45:
            cx = rng.normal(0.15 * hw, 0.25 * hw)
        r = rng.uniform(0.008, 0.02)
        xf = (mi.ScalarTransform4f().translate([cx, cy, -z]).rotate([0, 0, 1], rng.uniform(0, 180))
              .scale([r, r * rng.uniform(0.3, 0.6), 1]))
        out[f"leaf{i:03d}"] = {"type": "disk", "to_world": xf,
                               "emitter": {"type": "area", "radiance": {"type": "rgb", "value": T.leaf_colour(rng).tolist()}}}
    return out


@_builder("glass-and-gloss")
def _glass(p, frame, scene):
    import mitsuba as mi

    rng = np.random.default_rng(4)
    try:
        bg = T.real_centre_view("illum-0288")
    except LfsimError:
        bg = T.text((512, 768), rng, lines=10)
    out = {"background": _background(scene, 2.0, bg * 0.8)}
    out["glass"] = {"type": "sphere", "center": [-0.07, -0.03, -0.95], "radius": 0.07,
                    "bsdf": {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0}}
    out["gold"] = {"type": "sphere", "center": [0.1, -0.02, -1.15], "radius": 0.08,
                   "bsdf": {"type": "roughconductor", "material": "Au", "distribution": "ggx", "alpha": 0.12}}
    out["floor"] = {"type": "rectangle",
                    "to_world": mi.ScalarTransform4f().translate([0, -0.1, -1.2]).rotate([1, 0, 0], -90).scale([0.8, 0.8, 1]),
                    "bsdf": {"type": "diffuse", "reflectance": {"type": "checkerboard", "color0": 0.15, "color1": 0.6,
                                                                "to_uv": mi.ScalarTransform4f().scale([8, 8, 1])}}}
    out["light"] = {"type": "rectangle",
                    "to_world": mi.ScalarTransform4f().translate([0.2, 0.6, -0.8]).rotate([1, 0, 0], 90).scale([0.25, 0.25, 1]),
                    "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [6.0, 5.8, 5.4]}}}
    out["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": [0.08, 0.09, 0.11]}}
    return out


@_builder("carousel")
def _carousel(p, frame, scene):
    n = int(p["frames"])
    if n < 1:
        raise LfsimError("scene 'carousel': frames must be >= 1")
    rng = np.random.default_rng(int(p["seed"]))
    out = {"background": _background(scene, 2.2, T.text((512, 768), rng, lines=12) * 0.7)}
    centre, radius = 1.3, 0.35
    turn = 2 * math.pi * frame / (4 * n)
    for i in range(4):
        a = turn + i * math.pi / 2
        x, z = radius * math.sin(a), centre + radius * math.cos(a) * -1
        tex = T.noise((128, 128), rng, sigma=2) if i % 2 else T.text((128, 128), rng, lines=4)
        if i % 2:
            out[f"rider{i}"] = {"type": "sphere", "center": [x, -0.02, -z], "radius": 0.07,
                                "emitter": {"type": "area", "radiance": bitmap(tex)}}
        else:
            out[f"rider{i}"] = card(z, 0.14, 0.14, tex, cx=x, cy=0.03)
    return out


@_builder("training")
def _training(p, frame, scene):
    cam = scene.camera
    W, _ = cam["size"]
    F, A, V = float(cam["focus"]), float(cam["aperture"]), int(cam["views"])
    pf = 2 * F * math.tan(math.radians(cam["fov"]) / 2) / W
    delta = A / V
    dlo, dhi = sorted(float(d) for d in p["parallax"])
    if not (1 + dlo * pf / delta) > 0:
        raise LfsimError(f"scene 'training': parallax {dlo} puts a plane behind infinity for this camera")
    depth = lambda d: F / (1 + d * pf / delta)  # noqa: E731  (thin-lens disparity inverted)
    rng = np.random.default_rng([int(p["seed"]), 101])
    fov, asp = cam["fov"], _aspect(scene)
    zb = depth(dlo)
    real = [k for k in T.REAL] if p.get("real", True) else []
    out = {"background": _background(scene, zb, T.noise((256, 256), rng, sigma=rng.uniform(1, 4)))}
    n = int(p["planes"])
    if n < 0:
        raise LfsimError("scene 'training': planes must be >= 0")
    ds = np.sort(rng.uniform(dlo, dhi, n))  # far to near, so nearer planes are drawn on top
    for i, d in enumerate(ds):
        z = depth(d)
        hw, hh = half_extent(z, fov, asp)
        kind = rng.choice(["text", "noise", "real"] if real else ["text", "noise"])
        if kind == "text":
            tex = T.text((256, 384), rng, lines=int(rng.integers(3, 9)))
        elif kind == "noise":
            tex = T.noise((256, 256), rng, sigma=rng.uniform(0.8, 4))
        else:
            try:
                img = T.real_centre_view(str(rng.choice(real)), max_size=384)
                h, w = img.shape[:2]
                s = int(rng.integers(min(h, w) // 3, min(h, w)))
                y0, x0 = int(rng.integers(0, h - s + 1)), int(rng.integers(0, w - s + 1))
                tex = img[y0:y0 + s, x0:x0 + s]
            except LfsimError:
                tex = T.noise((256, 256), rng)
        w_ = rng.uniform(0.3, 0.9) * 2 * hw
        h_ = w_ * rng.uniform(0.5, 1.2)
        out[f"plane{i:02d}"] = card(z, w_, h_, tex, cx=rng.uniform(-0.8, 0.8) * hw, cy=rng.uniform(-0.8, 0.8) * hh,
                                    angle=rng.uniform(-30, 30))
    return out
