"""Python ``mi.Sensor`` plugins: the light field camera and the coded capture cameras.

Camera frame (shared by every sensor here)
------------------------------------------
The camera sits at ``to_world``'s origin and looks along its local ``+z``; Mitsuba's local
``+x`` is image-left and ``+y`` image-up.  The square aperture of side ``A`` (the
``Geometry.aperture``) lies in the plane ``z = 0`` and is split into ``V x U`` cells of side
``delta = A / U``; view ``(v, u)`` owns the cell centred on aperture coordinates
``t = (v - cv, u - cu)`` (in cells; ``u`` grows to image-right, ``v`` downwards).  Pixel
``(y, x)`` (continuous coordinates, pixel ``x`` covers ``[x, x + 1)``) looks at the point
``((W/2 - x) p_f, (H/2 - y) p_f, F)`` of the focal plane at distance ``F``, where ``p_f`` is the
pixel's footprint on the focal plane.  Every ray starts at its aperture point and passes
through its focal-plane point, so all views share the focal plane (a thin lens focused at
``F``), and a point at depth ``z`` has disparity ``d = delta (F / z - 1) / p_f`` pixels per view
step (positive in front of the focal plane, the sign of :mod:`lfsim.lightfield`).

Light field sensor (``lfsim_lightfield``)
    A film of ``V x U`` tiles of ``W x H`` pixels; tile ``(v, u)`` is view ``(v, u)``.  Pinhole
    views put the aperture point at the cell centre; box views spread it uniformly over the
    cell (the view integrates over its aperture cell).

Coded capture sensor (``lfsim_coded``)
    One ``W x H`` sensor image.  Each sample draws a pixel point ``x`` and an aperture point
    ``nu`` (``aperture="points"``: the centre of a uniformly chosen cell, a camera whose
    aperture is a grid of pinholes; ``aperture="open"``: uniform over the whole aperture) and
    is weighted by the transmission of every coded layer it crosses:

    * the mask at shear ``s``: the ray crosses it at ``xi = (1 - s) x + s nu``; in mask pixels
      ``c = px_step * x_pixels + view_shift * t`` (see :mod:`lfsim.optics.designs`), and the
      weight is the mask pixel containing ``c`` (tiled masks wrap);
    * the aperture code (coded aperture, dual layer): the code of the cell containing ``nu``;
    * a lenslet array: each pixel under a lenslet receives only the aperture cell its
      offset maps to (``(V-1-y mod V, U-1-x mod U)``), times the pixel code of a coded lenslet.

    The mean over the aperture makes an open camera record the mean of its views.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

_CONFIGS: dict[str, object] = {}
_COUNTER = itertools.count()


@dataclass
class CameraConfig:
    """Geometry shared by the sensors (metres; see the module docstring)."""

    width: int
    height: int
    views: tuple[int, int]        # (V, U)
    focus: float                  # F
    aperture: float               # A, side of the square aperture
    footprint: float              # p_f, pixel footprint on the focal plane
    to_world: object = None       # mi.ScalarTransform4f or None

    @property
    def cell(self) -> float:
        return self.aperture / self.views[1]


@dataclass
class LightFieldConfig(CameraConfig):
    view_model: str = "pinhole"   # pinhole | box


@dataclass
class CodedConfig(CameraConfig):
    aperture_model: str = "points"            # points | open
    mask: np.ndarray | None = None            # (My, Mx) mask pixels in [0, 1]
    mask_wrap: bool = True
    mask_offset: tuple[int, int] = (0, 0)     # added to floor(c) before the lookup
    px_step: float = 1.0
    view_shift: float = 0.0
    aperture_code: np.ndarray | None = None   # (V, U) in [0, 1]
    lenslet: bool = False
    lenslet_footprint: str = "pixel"          # pixel | lenslet
    pixel_code: np.ndarray | None = None      # (H, W) per-pixel attenuation


def put_config(cfg) -> str:
    key = f"cfg{next(_COUNTER)}"
    _CONFIGS[key] = cfg
    return key


def drop_config(key: str) -> None:
    _CONFIGS.pop(key, None)


def register() -> None:
    """Register the plugins for the current Mitsuba variant (call after ``mi.set_variant``)."""
    import drjit as dr
    import mitsuba as mi

    class _Base(mi.Sensor):
        def __init__(self, props):
            super().__init__(props)
            self.cfg = _CONFIGS[props["config"]]
            self.m_needs_sample_3 = True
            c = self.cfg
            self.cu = (c.views[1] - 1) / 2.0
            self.cv = (c.views[0] - 1) / 2.0
            self.xf = mi.Transform4f(mi.ScalarTransform4f() if c.to_world is None else c.to_world)

        def _ray(self, time, wav, x, y, tv, tu):
            c = self.cfg
            pf, d = c.footprint, c.cell
            o = mi.Point3f(-d * tu, -d * tv, 0.0)
            p = mi.Point3f((0.5 * c.width - x) * pf, (0.5 * c.height - y) * pf, c.focus)
            o_w = self.xf @ o
            d_w = dr.normalize(self.xf @ mi.Vector3f(p - o))
            return mi.Ray3f(o_w, d_w, time, wav)

        def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
            ray, w = self.sample_ray(time, sample1, sample2, sample3, active)
            return mi.RayDifferential3f(ray), w

        def _wavelengths(self, sample1, active):
            return self.sample_wavelengths(dr.zeros(mi.SurfaceInteraction3f), sample1, active)

        def traverse(self, callback):
            pass

        def parameters_changed(self, keys):
            pass

    class LightFieldSensor(_Base):
        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            c = self.cfg
            V, U = c.views
            wav, ww = self._wavelengths(sample1, active)
            fx = sample2.x * (U * c.width)
            fy = sample2.y * (V * c.height)
            u = dr.clip(dr.floor(fx / c.width), 0, U - 1)
            v = dr.clip(dr.floor(fy / c.height), 0, V - 1)
            x = fx - u * c.width
            y = fy - v * c.height
            tu, tv = u - self.cu, v - self.cv
            if c.view_model == "box":
                tu = tu + (sample3.x - 0.5)
                tv = tv + (sample3.y - 0.5)
            return self._ray(time, wav, x, y, tv, tu), ww

        def to_string(self):
            return f"LightFieldSensor[{self.cfg.views}, {self.cfg.width}x{self.cfg.height}]"

    class CodedSensor(_Base):
        def __init__(self, props):
            super().__init__(props)
            c = self.cfg
            self.scalar = mi.variant().startswith("scalar")
            if c.mask is not None:
                m = np.asarray(c.mask, np.float32)
                self.my, self.mx = m.shape
                self.mask = self._buffer(m)
            if c.aperture_code is not None:
                self.code = self._buffer(c.aperture_code)
            if c.pixel_code is not None:
                self.pcode = self._buffer(c.pixel_code)

        def _buffer(self, a):
            flat = np.ascontiguousarray(np.asarray(a, np.float32).ravel())
            return flat if self.scalar else mi.Float(flat)

        def _lookup(self, buf, index, active):
            if self.scalar:  # one ray at a time
                return float(buf[int(index)])
            return dr.gather(mi.Float, buf, mi.UInt32(index), active)

        def _mask_index(self, coord, n, offset):
            k = mi.Int32(dr.floor(coord)) + offset
            if self.cfg.mask_wrap:
                k = k % n
                k = dr.select(k < 0, k + n, k)
            else:
                k = dr.clip(k, 0, n - 1)
            return k

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            c = self.cfg
            V, U = c.views
            wav, ww = self._wavelengths(sample1, active)
            x = sample2.x * c.width
            y = sample2.y * c.height
            ix = dr.clip(dr.floor(x), 0, c.width - 1)
            iy = dr.clip(dr.floor(y), 0, c.height - 1)
            if c.lenslet:
                # the pixel's offset under its lenslet selects the aperture cell (inverted)
                u = (U - 1) - (mi.Int32(ix) % U)
                v = (V - 1) - (mi.Int32(iy) % V)
                u, v = mi.Float(u), mi.Float(v)
                if c.lenslet_footprint == "lenslet":
                    x = dr.floor(ix / U) * U + (x - ix) * U
                    y = dr.floor(iy / V) * V + (y - iy) * V
            else:
                u = dr.clip(dr.floor(sample3.x * U), 0, U - 1)
                v = dr.clip(dr.floor(sample3.y * V), 0, V - 1)
            tu, tv = u - self.cu, v - self.cv
            if c.aperture_model == "open":
                if c.lenslet:
                    tu = tu + (sample3.x - 0.5)
                    tv = tv + (sample3.y - 0.5)
                else:
                    tu = sample3.x * U - 0.5 * U
                    tv = sample3.y * V - 0.5 * V
            w = mi.Float(1.0)
            if c.mask is not None:
                # mask plane crossing xi = (1 - s) x + s nu, in mask pixels
                ky = self._mask_index(c.px_step * y + c.view_shift * tv, self.my, c.mask_offset[0])
                kx = self._mask_index(c.px_step * x + c.view_shift * tu, self.mx, c.mask_offset[1])
                w = w * self._lookup(self.mask, ky * self.mx + kx, active)
            if c.aperture_code is not None:
                w = w * self._lookup(self.code, mi.Int32(v) * U + mi.Int32(u), active)
            if c.pixel_code is not None:
                w = w * self._lookup(self.pcode, mi.Int32(iy) * c.width + mi.Int32(ix), active)
            return self._ray(time, wav, x, y, tv, tu), ww * w

        def to_string(self):
            return f"CodedSensor[{self.cfg.views}, {self.cfg.width}x{self.cfg.height}]"

    mi.register_sensor("lfsim_lightfield", lambda props: LightFieldSensor(props))
    mi.register_sensor("lfsim_coded", lambda props: CodedSensor(props))
