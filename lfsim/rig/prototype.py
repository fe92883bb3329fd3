"""A physical model of the LCoS prototype (Marwah et al. 2013, Sec. 5.1), non-idealities stated.

The prototype emulates a mask at an offset in front of the sensor with an LCoS imaged by relay
optics.  Blocks of ``binning x binning`` LCoS pixels are driven as one *macropixel*; the sensor
images are binned by the same factor ("resizing the sensor images accordingly"), so one binned
sensor pixel corresponds to one macropixel of the mask.

Geometry (units: LCoS pixels, which at nominal alignment equal raw sensor pixels)
-------------------------------------------------------------------------------------
Raw pixel ``(y', x')`` of view ``(v, u)`` nominally sees the LCoS at index coordinates::

    zeta_y = b * O_y + y' + b * d * (v - cv),      zeta_x likewise,

with ``b`` the binning, ``O`` the *origin* (the macropixel seen by the centre view of binned
pixel (0, 0)) and ``d`` the view shift in macropixels per view step (1 in the paper's set-up:
the disc images under a pinhole array "almost abut").  Binned pixel ``Y`` of view ``v``
therefore sees macropixel ``O_y + Y + d (v - cv)``: the integer-aligned ``MaskAtOffset``
model of :mod:`lfsim.optics.designs`.

Non-idealities
--------------
* misalignment: the LCoS image is rotated by ``rotation`` degrees and scaled by ``scale``
  about the centre of the sensor footprint, then shifted by ``shift`` macropixels;
* ``blur``: Gaussian blur (sigma, LCoS pixels) of the LCoS image on the sensor
  (the LCoS pixel "cannot be well resolved");
* ``lcos_gamma``: the LCoS response, transmission = code ** lcos_gamma;
* ``vignetting``: radial fall-off ``1 - vignetting * r**2`` (``r = 1`` at the image corner);
* ``angular_falloff``: angle-dependent attenuation, outer views lose up to this fraction
  toward the image edge they point to (barrel clipping);
* sensor: black level, per-pixel dark offsets (``dsnu``, DN), shot noise (``full_well``
  electrons at the white level), read noise (DN), ``bits``-bit ADC, and the file encoding
  (linear raw, or a developed ``gamma``/``srgb`` curve, in ``file_bits``-bit files).

Light field values are radiance; ``exposure`` maps radiance to the normalised signal
(1 = the white level above black).  Dark current is not modelled (dark frames do not depend
on the exposure here).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates

from ..errors import LfsimError
from ..sensor import RawSensor


#: the share of full scale :meth:`Prototype.auto_exposure` puts the brightest 0.1 % of an image's
#: pixels at (the 99.9th percentile)
EXPOSURE_TARGET = 0.8

#: the fields of :class:`Prototype` that describe its sensor (:class:`lfsim.sensor.RawSensor`)
SENSOR_FIELDS = ("bits", "black_level", "dsnu", "full_well", "read_noise", "encoding", "gamma", "file_bits", "seed")


@dataclass(frozen=True)
class Prototype:
    """Optics and sensor of a (simulated) LCoS prototype; see the module docstring.

    Parameters
    ----------
    views : int
        Angular resolution p_v (views per axis).
    binning : int
        LCoS pixels per macropixel side = raw sensor pixels per binned pixel side.
    view_shift : int
        Macropixels per view step (``d``).
    shift : (float, float)
        Mask shift (y, x) in macropixels.
    rotation : float
        Mask rotation in degrees (counter-clockwise in image coordinates).
    scale : float
        Mask magnification (1 = nominal).
    blur : float
        Gaussian sigma of the LCoS image on the sensor, in LCoS pixels.
    lcos_gamma : float
        LCoS response exponent (1 = linear).
    vignetting, angular_falloff : float
        Fractional losses at the image corner, see the module docstring.
    bits, black_level, dsnu, full_well, read_noise, encoding, gamma, file_bits, seed
        The raw-DN sensor (:data:`SENSOR_FIELDS`), described and validated by
        :class:`lfsim.sensor.RawSensor` (:attr:`sensor`); ``full_well`` is at least 1 electron.
    """

    views: int = 5
    binning: int = 4
    view_shift: int = 1
    shift: tuple = (0.0, 0.0)
    rotation: float = 0.0
    scale: float = 1.0
    blur: float = 0.0
    lcos_gamma: float = 1.0
    vignetting: float = 0.0
    angular_falloff: float = 0.0
    bits: int = 12
    black_level: float = 0.0
    dsnu: float = 0.0
    full_well: float | None = None
    read_noise: float = 0.0
    encoding: str = "linear"
    gamma: float = 2.2
    file_bits: int = 16
    seed: int = 0
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        sh = tuple(float(s) for s in (self.shift if np.ndim(self.shift) else (self.shift, self.shift)))
        object.__setattr__(self, "shift", sh)
        if len(sh) != 2 or not all(np.isfinite(sh)):
            raise LfsimError(f"prototype: shift must be two finite numbers (y, x), got {self.shift}")
        for name in ("views", "binning", "view_shift", "bits", "file_bits"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise LfsimError(f"prototype: {name} must be a positive integer, got {v}")
        if (self.view_shift * (self.views - 1)) % 2:
            raise LfsimError(f"prototype: view_shift {self.view_shift} x (views - 1) / 2 must be whole macropixels")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise LfsimError(f"prototype: scale must be > 0, got {self.scale}")
        for name in ("blur", "vignetting", "angular_falloff"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise LfsimError(f"prototype: {name} must be >= 0, got {v}")
        if self.vignetting >= 1 or self.angular_falloff >= 1:
            raise LfsimError("prototype: vignetting and angular_falloff must be < 1 (some light must arrive)")
        if not (np.isfinite(self.lcos_gamma) and 0.05 <= self.lcos_gamma <= 20):
            raise LfsimError(f"prototype: lcos_gamma must lie in [0.05, 20], got {self.lcos_gamma} (beyond, every "
                             "code but 0 and 1 is fully open or shut: the mask would be binary by accident)")
        try:
            object.__setattr__(self, "_sensor", RawSensor(**{k: getattr(self, k) for k in SENSOR_FIELDS}))
        except LfsimError as e:
            raise LfsimError(str(e).replace("sensor:", "prototype:", 1)) from None
        if self.full_well is not None and self.full_well < 1:
            raise LfsimError(f"prototype: full_well must be at least 1 electron at the white level (none: no shot "
                             f"noise), got {self.full_well:g}")

    # -- presets -------------------------------------------------------------------------
    @classmethod
    def ideal(cls, **kw) -> "Prototype":
        """Aligned, unblurred, unvignetted optics and a noiseless linear sensor."""
        return cls(**kw)

    @classmethod
    def typical(cls, **kw) -> "Prototype":
        """The stated non-ideal prototype used in the docs and tests.

        Mask shifted by (0.35, -0.25) macropixels, rotated 0.6 deg, scaled 1.01; LCoS image
        blurred with sigma 1.2 LCoS pixels; LCoS gamma 1.2; 35 % radial vignetting, 30 %
        angular fall-off; 12-bit sensor, black level 256 DN, dark offsets 4 DN rms, 20000 e-
        full well, read noise 3 DN, linear 16-bit files."""
        base = dict(shift=(0.35, -0.25), rotation=0.6, scale=1.01, blur=1.2, lcos_gamma=1.2,
                    vignetting=0.35, angular_falloff=0.3, bits=12, black_level=256.0, dsnu=4.0,
                    full_well=20000.0, read_noise=3.0)
        base.update(kw)
        return cls(**base)

    def replace(self, **kw) -> "Prototype":
        return dataclasses.replace(self, _cache={}, **kw)

    def aligned(self) -> "Prototype":
        """The same sensor with perfect optics (no misalignment, blur, gamma or vignetting)."""
        return self.replace(shift=(0.0, 0.0), rotation=0.0, scale=1.0, blur=0.0, lcos_gamma=1.0,
                            vignetting=0.0, angular_falloff=0.0)

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "_cache"}
        d["shift"] = list(self.shift)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Prototype":
        d = dict(d)
        known = {f.name for f in dataclasses.fields(cls)} - {"_cache"}
        bad = set(d) - known
        if bad:
            raise LfsimError(f"prototype: unknown parameter(s) {sorted(bad)}")
        if "shift" in d:
            d["shift"] = tuple(d["shift"])
        return cls(**d)

    # -- sensor levels -------------------------------------------------------------------
    @property
    def sensor(self) -> RawSensor:
        """The prototype's raw-DN sensor (:class:`lfsim.sensor.RawSensor`)."""
        return self._sensor

    @property
    def white_level(self) -> int:
        return self._sensor.white_level

    @property
    def code_max(self) -> int:
        return self._sensor.code_max

    @property
    def cv(self) -> float:
        return (self.views - 1) / 2

    def drift(self, H: int, W: int) -> float:
        """How far (macropixels, at most) the rotation and scale move the mask where the outermost
        views cross it at the corners of an ``H x W`` macropixel footprint: what no whole-macropixel
        origin takes up."""
        reach = math.sqrt(2) * self.view_shift * self.cv
        return (0.5 * math.hypot(H, W) + reach) * (abs(math.radians(self.rotation)) + abs(self.scale - 1))

    def margin(self, H: int, W: int) -> int:
        """Macropixels of LCoS needed around the sensor footprint (views, misalignment, blur)."""
        reach = self.view_shift * self.cv
        rad = 0.5 * math.hypot(H, W)
        mis = max(abs(self.shift[0]), abs(self.shift[1])) + rad * (abs(math.radians(self.rotation)) + abs(self.scale - 1))
        return int(math.ceil(reach + mis + 3 * self.blur / self.binning)) + 2

    # -- optics --------------------------------------------------------------------------
    def lcos_image(self, pattern: np.ndarray) -> np.ndarray:
        """Displayed macropixel codes (Hm, Wm) in [0, 1] -> LCoS transmission at LCoS-pixel
        resolution, blurred as seen on the sensor."""
        t = np.clip(np.asarray(pattern, np.float64), 0, 1) ** self.lcos_gamma
        b = self.binning
        img = np.repeat(np.repeat(t, b, axis=0), b, axis=1)
        if self.blur > 0:
            img = gaussian_filter(img, self.blur, mode="constant", cval=0.0)
        return img

    def _geometry(self, Hr: int, Wr: int, origin: tuple[int, int]):
        key = ("geo", Hr, Wr, tuple(origin))
        if key in self._cache:
            return self._cache[key]
        V = U = self.views
        b, d, cv = self.binning, self.view_shift, self.cv
        yy, xx = np.meshgrid(np.arange(Hr, dtype=np.float64), np.arange(Wr, dtype=np.float64), indexing="ij")
        cy, cx = b * origin[0] + (Hr - 1) / 2, b * origin[1] + (Wr - 1) / 2
        th = math.radians(self.rotation)
        c, s = self.scale * math.cos(th), self.scale * math.sin(th)
        coords = np.empty((2, V, U, Hr, Wr), np.float32)
        for v in range(V):
            zy = b * origin[0] + yy + b * d * (v - cv) - cy
            for u in range(U):
                zx = b * origin[1] + xx + b * d * (u - cv) - cx
                coords[0, v, u] = cy + c * zy - s * zx + b * self.shift[0]
                coords[1, v, u] = cx + s * zy + c * zx + b * self.shift[1]
        # vignetting: radial x angle-dependent
        R = math.hypot((Hr - 1) / 2, (Wr - 1) / 2) or 1.0
        ry, rx = (yy - (Hr - 1) / 2) / R, (xx - (Wr - 1) / 2) / R
        radial = 1 - self.vignetting * (ry ** 2 + rx ** 2)
        att = np.empty((V, U, Hr, Wr), np.float32)
        norm = max(cv, 1.0)
        for v in range(V):
            for u in range(U):
                dot = ry * (v - cv) / norm + rx * (u - cv) / norm
                att[v, u] = radial * (1 - self.angular_falloff * np.clip(dot, 0, None) / math.sqrt(2))
        self._cache.clear()
        self._cache[key] = (coords, att)
        return coords, att

    def ray_weights(self, pattern: np.ndarray, raw_shape: tuple[int, int], origin: tuple[int, int]) -> np.ndarray:
        """Raw-resolution ray weights (V, U, Hr, Wr) of the displayed ``pattern`` (Hm, Wm).

        ``w = attenuation * transmission(mask at the ray's crossing) / (V U)``: an open,
        aligned, unvignetted prototype records the mean of the views, as the ideal designs do.
        """
        Hr, Wr = raw_shape
        coords, att = self._geometry(Hr, Wr, origin)
        img = self.lcos_image(pattern)
        V = self.views
        samp = map_coordinates(img, coords.reshape(2, -1), order=1, mode="constant", cval=0.0).reshape(att.shape)
        return (att * samp / (V * V)).astype(np.float32)

    def optical_image(self, lf_raw: np.ndarray, pattern: np.ndarray, origin: tuple[int, int]) -> np.ndarray:
        """Noiseless sensor irradiance (Hr, Wr, C), radiance units, of a raw-resolution light
        field (V, U, Hr, Wr, C) through the displayed ``pattern``."""
        lf_raw = np.asarray(lf_raw, np.float32)
        V, U, Hr, Wr, C = lf_raw.shape
        if V != self.views or U != self.views:
            raise LfsimError(f"prototype: light field has {V}x{U} views, the prototype {self.views}x{self.views}")
        w = self.ray_weights(pattern, (Hr, Wr), origin)
        return np.einsum("vuhw,vuhwc->hwc", w, lf_raw, optimize=True)

    # -- sensor --------------------------------------------------------------------------
    def dark_offsets(self, raw_shape: tuple[int, int], channels: int) -> np.ndarray:
        """The sensor's fixed per-pixel dark offset (DN), from ``seed``."""
        return self._sensor.dark_offsets(raw_shape, channels)

    def record(self, irradiance: np.ndarray, exposure: float, rng: np.random.Generator) -> np.ndarray:
        """Sensor irradiance (Hr, Wr, C) -> file codes (uint8 or uint16), noise and all."""
        return self._sensor.record(irradiance, exposure, rng)

    def auto_exposure(self, irradiance: np.ndarray, target: float = EXPOSURE_TARGET) -> float:
        """Exposure putting the 99.9th percentile of ``irradiance`` at ``target`` of full scale."""
        hi = float(np.percentile(irradiance, 99.9))
        if not hi > 0:
            raise LfsimError("prototype: the image is black; nothing to expose for")
        return target / hi

    def weight_variance(self, weight: np.ndarray, exposure: float, white_radiance: float = 1.0,
                        dark_frames: int = 0) -> np.ndarray:
        """Predicted variance of a calibrated weight (binned) measured at ``exposure``.

        A binned weight is the mean of ``binning**2`` raw values ``(DN - dark) /
        ((white - black) exposure L)``; each raw DN has shot, read and quantisation noise, and
        the dark reference (the mean of ``dark_frames`` frames, or the exact black level when
        0) adds its own read and quantisation noise.  Valid for linear encoding."""
        rng_dn = self.white_level - self.black_level
        s = np.asarray(weight, np.float64) * white_radiance * exposure  # normalised signal
        var_dn = self._sensor.dn_variance(s, dark_frames)
        return var_dn / (rng_dn * exposure * white_radiance) ** 2 / self.binning ** 2
