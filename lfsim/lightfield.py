"""The light field type.

Conventions (the one place they are written down)
-------------------------------------------------
Array layout
    A light field is an array of shape ``(V, U, H, W, C)``: ``V`` view rows (aperture y,
    top to bottom), ``U`` view columns (aperture x, left to right), ``H x W`` pixels,
    ``C`` channels (1 or 3).  View ``(0, 0)`` is the top-left view as seen on the sensor's
    image; the centre view is ``((V - 1) / 2, (U - 1) / 2)`` (integer for odd grids).
Values
    Linear radiance, ``float32``, arbitrary but consistent units.  Display encoding (sRGB)
    exists only at the edges (PNG import/export, figures).
Sensor images
    ``(H, W, C)`` for one shot, ``(S, H, W, C)`` for ``S`` shots.
Disparity
    In pixels per view step.  Positive disparity moves content *left/up* in views to the
    *right/below* the centre (the HCI benchmark's convention): with disparity ``d``,
    ``view[v, u](x, y) = centre(x + d (u - cu), y + d (v - cv))``.  Content on the focal
    plane has ``d = 0``.
Geometry (metres)
    Two-plane parameterisation as in Marwah et al. 2013, Sec. 3.1: ``x`` on the sensor plane,
    ``nu`` on the aperture plane at distance ``d_a`` from the sensor.  A mask at distance
    ``d_l`` in front of the sensor has shear ``s = d_l / d_a`` and a ray (x, nu) crosses it at
    ``xi = (1 - s) x + s nu``.  (Note: ``d_a`` is the aperture plane's *distance*, as in the
    paper; the aperture *diameter* is ``Geometry.aperture``.)
Randomness
    Always passed in (``rng`` or ``seed``), never global.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from .errors import LfsimError, check_array, check_memory


@dataclass(frozen=True)
class Geometry:
    """Camera geometry and provenance of a light field.

    Attributes
    ----------
    focus : float or None
        Focal plane distance (m).
    aperture : float or None
        Aperture diameter (m).
    pixel_pitch : float or None
        Sensor pixel pitch (m), or the pixel's footprint on the focal plane for renders.
    source : dict
        Where the data came from (scene + settings, or the import source).
    """

    focus: float | None = None
    aperture: float | None = None
    pixel_pitch: float | None = None
    source: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("focus", "aperture", "pixel_pitch"):
            v = getattr(self, name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(v) or v <= 0:
                raise LfsimError(f"geometry: {name} must be a positive number of metres or null, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not isinstance(self.source, dict):
            raise LfsimError(f"geometry: source must be an object, got {type(self.source).__name__}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> "Geometry":
        d = dict(d or {})
        known = {f.name for f in dataclasses.fields(cls)}
        extra = {k: v for k, v in d.items() if k not in known}
        kw = {k: v for k, v in d.items() if k in known}
        if extra:
            kw.setdefault("source", {})
            kw["source"] = {**kw["source"], **extra}
        return cls(**kw)


#: the largest resampling factor of a light field's views (the importers and the command line use it too)
MAX_SCALE = 16
#: the fewest pixels a side a resampled view keeps (less is no image to reconstruct or score)
MIN_SIDE = 2


def centre_views(V: int, U: int) -> tuple[list[int], list[int]]:
    """The view rows and columns that make the centre view ``((V - 1) / 2, (U - 1) / 2)``: one
    each for odd grids, the two central ones for even grids (the one definition lfsim uses)."""
    return sorted({(V - 1) // 2, V // 2}), sorted({(U - 1) // 2, U // 2})


class LightField:
    """A 4D light field with ``C`` colour channels.

    Parameters
    ----------
    data : array_like of shape (V, U, H, W, C) or (V, U, H, W)
        Linear radiance; a 4D array gets one channel.
    geometry : Geometry, optional

    Examples
    --------
    >>> import numpy as np
    >>> lf = LightField(np.ones((5, 5, 8, 8, 3)))
    >>> lf.centre_view().shape
    (8, 8, 3)
    """

    def __init__(self, data, geometry: Geometry | None = None, *, check: bool = True):
        arr = check_array(data, "light field", ndim=(4, 5), nonneg=check, finite=check) if check \
            else np.asarray(data, np.float32)
        if arr.ndim == 4:
            arr = arr[..., None]
        if arr.shape[-1] not in (1, 3):
            raise LfsimError(f"light field: expected 1 or 3 channels in the last axis, got shape {arr.shape}")
        if min(arr.shape[:4]) < 1:
            raise LfsimError(f"light field: empty axis in shape {arr.shape}")
        self.data = np.ascontiguousarray(arr, dtype=np.float32)
        self.geometry = geometry or Geometry()

    # -- shape ---------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int, int, int]:
        return self.data.shape  # type: ignore[return-value]

    V = property(lambda self: self.data.shape[0])
    U = property(lambda self: self.data.shape[1])
    H = property(lambda self: self.data.shape[2])
    W = property(lambda self: self.data.shape[3])
    C = property(lambda self: self.data.shape[4])

    @property
    def centre_index(self) -> tuple[float, float]:
        return ((self.V - 1) / 2, (self.U - 1) / 2)

    def __repr__(self) -> str:
        return f"LightField(views={self.V}x{self.U}, size={self.W}x{self.H}, channels={self.C})"

    # -- views ---------------------------------------------------------------------------
    def view(self, v: int, u: int) -> np.ndarray:
        """View ``(v, u)``, shape (H, W, C)."""
        if not (0 <= v < self.V and 0 <= u < self.U):
            raise LfsimError(f"view ({v}, {u}) outside the {self.V}x{self.U} view grid")
        return self.data[v, u]

    def centre_view(self) -> np.ndarray:
        """The centre view (H, W, C); for even grids the mean of the four central views."""
        vs, us = centre_views(self.V, self.U)
        return self.data[vs][:, us].mean(axis=(0, 1))

    def view_grid(self, gap: int = 0) -> np.ndarray:
        """All views tiled as one image (V*H + gaps, U*W + gaps, C), top-left view first."""
        V, U, H, W, C = self.shape
        out = np.zeros((V * H + (V - 1) * gap, U * W + (U - 1) * gap, C), np.float32)
        for v in range(V):
            for u in range(U):
                out[v * (H + gap):v * (H + gap) + H, u * (W + gap):u * (W + gap) + W] = self.data[v, u]
        return out

    def epi(self, *, row: int | None = None, col: int | None = None) -> np.ndarray:
        """Epipolar image.

        ``row=y`` gives the horizontal EPI through pixel row ``y`` of the centre view row:
        shape (U, W, C).  ``col=x`` gives the vertical EPI through pixel column ``x`` of the
        centre view column: shape (V, H, C).
        """
        if (row is None) == (col is None):
            raise LfsimError("epi: give exactly one of row= or col=")
        cv, cu = (int(round(c)) for c in self.centre_index)
        if row is not None:
            if not 0 <= row < self.H:
                raise LfsimError(f"epi: row {row} outside 0..{self.H - 1}")
            return self.data[cv, :, row]
        if not 0 <= col < self.W:
            raise LfsimError(f"epi: col {col} outside 0..{self.W - 1}")
        return self.data[:, cu, :, col]

    # -- refocus -------------------------------------------------------------------------
    def refocus(self, disparity: float) -> np.ndarray:
        """Shear-and-add refocus: the photo focused where the disparity is ``disparity``.

        Each view is resampled at ``x - d (u - cu), y - d (v - cv)`` (bilinear, edges
        clamped) and the views are averaged.  ``refocus(0)`` is the synthetic
        full-aperture photo.

        Returns
        -------
        ndarray of shape (H, W, C)
        """
        return refocus(self.data, disparity)

    def photo(self) -> np.ndarray:
        """Synthetic full-aperture photo (the mean of the views), shape (H, W, C)."""
        return self.data.mean(axis=(0, 1))

    # -- helpers -------------------------------------------------------------------------
    def crop_views(self, n: int, where: str = "", asked: str | None = None, by: str | None = None
                   ) -> "LightField":
        """Central ``n x n`` views (:func:`central_views` judges the grid; ``where``, ``asked``
        and ``by`` go to its message)."""
        v0, u0 = central_views(self.V, self.U, n, where, asked, by)
        return LightField(self.data[v0:v0 + n, u0:u0 + n], self.geometry, check=False)

    def resample(self, scale: float) -> "LightField":
        """Every view resampled by ``scale`` (box filter); the pixel pitch grows by 1 / scale,
        disparities in pixels shrink by ``scale``."""
        if not (np.isfinite(scale) and 0 < scale <= MAX_SCALE):
            raise LfsimError(f"resample: scale must lie in (0, {MAX_SCALE:g}], got {scale}")
        V, U, H, W = self.shape[:4]
        check_resample(H, W, scale, "resample")
        check_memory(2.0 * self.data.nbytes * scale * scale, f"resampling a {V}x{U}-view light field by {scale:g}")
        data = np.stack([np.stack([resize_image(self.data[v, u], scale) for u in range(U)]) for v in range(V)])
        g = self.geometry
        src = {**g.source, "resampled": float(scale) * float(g.source.get("resampled", 1.0))}
        pitch = g.pixel_pitch / scale if g.pixel_pitch else g.pixel_pitch
        return LightField(data, Geometry(g.focus, g.aperture, pitch, src), check=False)

    def with_data(self, data) -> "LightField":
        return LightField(data, self.geometry)

    def metadata(self) -> dict:
        return {"shape": list(self.shape), "geometry": self.geometry.to_dict()}

    def to_json(self) -> str:
        return json.dumps(self.metadata())


def central_views(V: int, U: int, n: int, where: str = "", asked: str | None = None,
                  by: str | None = None) -> tuple[int, int]:
    """The first view ``(v0, u0)`` of the central ``n x n`` views of a ``V x U`` view grid.

    A grid with fewer than ``n`` views a side is refused with a message that describes the grid
    and what is needed; ``where`` (a file or folder) opens it.  ``asked`` names the option that
    asked for ``n`` views when the user gave it (``"--views"``): only then is an option named,
    with the largest value the grid allows.  ``by`` names who reads ``n`` views by default
    (``"lfsim evaluate"``), so that a default is not blamed on an option nobody gave."""
    n = int(n)
    if 1 <= n <= min(V, U):
        return (V - n) // 2, (U - n) // 2
    head = f"{where}: " if where else ""
    grid = f"a {V}x{U} view grid ({V} row{'s' * (V != 1)} of {U} view{'s' * (U != 1)})"
    if asked:
        raise LfsimError(f"{head}{asked} {n} asks for the central {n}x{n} views, but the light field has {grid}; "
                         f"{asked} {min(V, U)} at most")
    if by:
        raise LfsimError(f"{head}{grid}, too small for the central {n}x{n} views {by} reads by default: at least "
                         f"{n} views a side are needed")
    raise LfsimError(f"{head}{grid} has no central {n}x{n} views: at least {n} views a side are needed")


def check_resample(H: int, W: int, scale: float, what: str) -> None:
    """Refuse a resampling that leaves fewer than :data:`MIN_SIDE` pixels a side."""
    if min(H, W) * scale < MIN_SIDE:
        raise LfsimError(f"{what}: scale {scale:g} leaves {W * scale:.3g}x{H * scale:.3g} px of the {W}x{H} px "
                         f"views; at least {MIN_SIDE} px a side (scale >= {MIN_SIDE / min(H, W):.3g})")


def resize_image(img: np.ndarray, scale: float) -> np.ndarray:
    """An (H, W, C) image resampled by ``scale`` with a box filter (PIL), float32."""
    from PIL import Image

    H, W = img.shape[:2]
    h, w = max(1, int(round(H * scale))), max(1, int(round(W * scale)))
    chans = [np.asarray(Image.fromarray(np.ascontiguousarray(img[..., c], np.float32), mode="F")
                        .resize((w, h), Image.Resampling.BOX)) for c in range(img.shape[2])]
    return np.stack(chans, axis=-1).astype(np.float32)


def _shift_bilinear(img: np.ndarray, dy: float, dx: float) -> np.ndarray:
    """Sample ``img`` (H, W, C) at ``(y + dy, x + dx)``, bilinear, edges clamped."""
    H, W = img.shape[:2]
    ys = np.clip(np.arange(H) + dy, 0, H - 1)
    xs = np.clip(np.arange(W) + dx, 0, W - 1)
    y0 = np.floor(ys).astype(int)
    x0 = np.floor(xs).astype(int)
    y1 = np.minimum(y0 + 1, H - 1)
    x1 = np.minimum(x0 + 1, W - 1)
    wy = (ys - y0)[:, None, None].astype(np.float32)
    wx = (xs - x0)[None, :, None].astype(np.float32)
    top = img[y0][:, x0] * (1 - wx) + img[y0][:, x1] * wx
    bot = img[y1][:, x0] * (1 - wx) + img[y1][:, x1] * wx
    return top * (1 - wy) + bot * wy


def refocus(data: np.ndarray, disparity: float) -> np.ndarray:
    """Shear-and-add refocus of a (V, U, H, W, C) array; see :meth:`LightField.refocus`."""
    data = np.asarray(data, np.float32)
    if data.ndim == 4:
        data = data[..., None]
    if data.ndim != 5:
        raise LfsimError(f"refocus: expected a (V, U, H, W, C) array, got shape {data.shape}")
    if not np.isfinite(disparity):
        raise LfsimError(f"refocus: disparity must be finite, got {disparity}")
    V, U = data.shape[:2]
    cv, cu = (V - 1) / 2, (U - 1) / 2
    acc = np.zeros(data.shape[2:], np.float64)
    for v in range(V):
        for u in range(U):
            acc += _shift_bilinear(data[v, u], -disparity * (v - cv), -disparity * (u - cu))
    return (acc / (V * U)).astype(np.float32)
