"""A rig's sensor frames: image files read as code values, decoded to linear signal.

``DN = code`` for linear files, ``DN = white_level * curve^-1(code / (2**bit_depth - 1))`` for
developed (gamma/sRGB) files (:class:`lfsim.sensor.FileCoding`); then ``signal = (DN - dark) /
((white_level - black_level) exposure gain)`` with ``dark`` the mean of the frame's dark set or
the scalar black level.  The signal is in radiance-equivalent units (white target radiance x
weight); binning averages ``binning x binning`` raw pixels.
"""

from __future__ import annotations

import os
from typing import Callable

import numpy as np

from ..data import regular_file
from ..errors import LfsimError
from ..io.exr import check_size, read_image
from ..io.importers import single_frame, view_shape
from ..sensor import FileCoding
from .spec import SPEC_FILE, RigSpec

IMAGE_EXT = (".png", ".tif", ".tiff", ".exr")


def bin_image(img: np.ndarray, b: int) -> np.ndarray:
    """Mean over ``b x b`` blocks of an (H, W, C) image (H, W multiples of b)."""
    if b == 1:
        return np.asarray(img, np.float32)
    H, W, Cc = img.shape
    return img.reshape(H // b, b, W // b, b, Cc).mean(axis=(1, 3)).astype(np.float32)


def _png_header(path: str) -> tuple[int, int] | None:
    """(bit depth, colour type) from a PNG's IHDR, or None for other files."""
    regular_file(path)
    with open(path, "rb") as f:
        head = f.read(26)
    if head[:8] != b"\x89PNG\r\n\x1a\n" or len(head) < 26:
        return None
    return head[24], head[25]


def read_frame_file(path: str, size: tuple[int, int] | None = None) -> tuple[np.ndarray, int | None]:
    """An image file as (H, W, C) code values and its bit depth (None for EXR floats); ``size``
    (H, W), the sensor's when known, is checked from the file's header before any pixel is
    decoded (a small compressed file can decode to gigabytes)."""
    regular_file(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in IMAGE_EXT:
        raise LfsimError(f"{path}: unsupported image type {ext!r}; use PNG, TIFF or EXR")
    what = ("a sensor frame", f"{SPEC_FILE}'s sensor")
    if ext == ".exr":
        img, _ = read_image(path, size=size, what=what)
        return img.astype(np.float64), None
    shape = view_shape(path)
    if shape is not None:
        check_size(path, shape[:2], size, what)
    hdr = _png_header(path)
    if hdr is not None and hdr[0] == 16 and hdr[1] in (2, 6):
        raise LfsimError(f"{path}: 16-bit colour PNG cannot be read without loss here; store colour raw frames "
                         f"as EXR (code values) or 8-bit PNG")
    from PIL import Image

    try:
        with Image.open(path) as im:
            single_frame(im, path)
            mode = im.mode
            a = np.asarray(im)
    except LfsimError:
        raise
    except Exception as e:
        raise LfsimError(f"{path}: unreadable image ({e})") from None
    if mode in ("L", "LA", "RGB", "RGBA", "P"):
        bits = 8
        if mode == "P":
            raise LfsimError(f"{path}: palette image; sensor frames must be greyscale or RGB")
    elif mode.startswith("I;16") or (mode == "I" and hdr is not None):
        bits = 16
    elif mode == "1":
        bits = 1
    else:
        raise LfsimError(f"{path}: unsupported image mode {mode!r} (use 8/16-bit greyscale or 8-bit RGB)")
    a = a.astype(np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.shape[-1] in (2, 4):
        a = a[..., :-1]
    return a, bits


class FrameDecoder:
    """The frames of a recording decoded as its ``rig.json`` (``spec``) describes them.

    ``load(rel) -> (codes (H, W, C), bit_depth or None)`` reads the frame at a path of
    rig.json; ``describe(rel)`` names it in errors.  Dark sets are averaged once, and no frame of
    a set may be brighter than a signal it is subtracted from.
    """

    def __init__(self, spec: RigSpec, load: Callable[..., tuple[np.ndarray, int | None]],
                 describe: Callable[[str], str]):
        self.spec = spec
        self.load = load
        self.describe = describe
        self._dark_cache: dict = {}

    def codes(self, rel: str) -> np.ndarray:
        """A sensor frame's code values (H, W, C), checked against the sensor description."""
        s = self.spec
        a, bits = self.load(rel, tuple(s.raw_shape))
        H, W = s.raw_shape
        if a.shape[:2] != (H, W):
            raise LfsimError(f"{self.describe(rel)}: {a.shape[1]}x{a.shape[0]} pixels, {SPEC_FILE} says the sensor is "
                             f"{W}x{H}")
        if a.shape[2] != s.channels:
            raise LfsimError(f"{self.describe(rel)}: {a.shape[2]} channel(s), {SPEC_FILE} says {s.channels}")
        want = int(s.sensor["bit_depth"])
        if bits is not None and bits != want:
            raise LfsimError(f"{self.describe(rel)}: {bits}-bit image, {SPEC_FILE} says {want}-bit files")
        if not np.isfinite(a).all():
            raise LfsimError(f"{self.describe(rel)}: contains NaN or Inf")
        if a.min() < 0:
            raise LfsimError(f"{self.describe(rel)}: negative code values (min {a.min():g})")
        if s.encoding == "linear" and a.max() > s.white_level + 0.5:
            raise LfsimError(f"{self.describe(rel)}: values up to {a.max():g} exceed the white level "
                             f"{s.white_level:g} ({SPEC_FILE} bit depth or white_level wrong?)")
        return a

    @property
    def coding(self) -> FileCoding:
        """How this rig's files hold DN (:class:`lfsim.sensor.FileCoding`, the one place the
        simulated rig's forward model and this inverse share)."""
        return self.spec.coding

    def linear_dn(self, codes: np.ndarray) -> np.ndarray:
        return self.coding.decode(codes)

    def saturated(self, codes: np.ndarray) -> int:
        return self.coding.saturated(codes)

    def dark(self, name: str) -> np.ndarray:
        """The mean DN (H, W, C) of dark set ``name``."""
        return self._dark(name)[0]

    def brightest_dark(self, name: str) -> tuple[str, float]:
        """The brightest frame of dark set ``name``: (file, mean DN)."""
        return self._dark(name)[1]

    def _dark(self, name: str):
        if name not in self._dark_cache:
            d = self.spec.data["darks"][name]
            frames = [self.linear_dn(self.codes(f)) for f in d["files"]]
            means = [float(f.mean()) for f in frames]
            k = int(np.argmax(means))
            self._dark_cache[name] = (np.mean(frames, axis=0), (d["files"][k], means[k]))
        return self._dark_cache[name]

    def frame_signal(self, frame: dict) -> tuple[np.ndarray, int]:
        """A frame entry -> (signal (H, W, C) at raw resolution, saturated pixel count)."""
        s = self.spec
        codes = self.codes(frame["file"])
        dn = self.linear_dn(codes)
        sat = self.saturated(codes)
        exposure = float(frame["exposure"])
        gain = float(frame.get("gain", 1.0))
        if "dark" in frame:
            dset = s.data["darks"][frame["dark"]]
            for key, val in (("exposure", exposure), ("gain", gain)):
                if key in dset and not np.isclose(dset[key], val, rtol=1e-6):
                    raise LfsimError(f"{self.describe(frame['file'])}: taken at {key} {val:g}, its dark set "
                                     f"{frame['dark']!r} at {dset[key]:g}")
            dark = self.dark(frame["dark"])
            diff = dn - dark
            tol = 0.5 + 3 * diff.std() / np.sqrt(diff.size)
            top_file, top = self.brightest_dark(frame["dark"])
            if dn.mean() - top < -tol:
                what = (f"dark set {frame['dark']!r} (mean {dark.mean():.1f} DN)" if diff.mean() < -tol
                        else f"a frame of dark set {frame['dark']!r}")
                raise LfsimError(f"{what} is brighter than the signal of {self.describe(frame['file'])} (mean "
                                 f"{dn.mean():.1f} DN; brightest dark frame {self.describe(top_file)}, mean {top:.1f} "
                                 f"DN): dark frames taken with light, or frames swapped?")
        else:
            dark = s.black_level
            if dn.mean() < s.black_level - 1.0:
                raise LfsimError(f"{self.describe(frame['file'])}: mean {dn.mean():.1f} DN lies below the black level "
                                 f"{s.black_level:g} ({SPEC_FILE} black_level wrong?)")
        return self.coding.signal(dn, dark, exposure, gain).astype(np.float32), sat

    def binned(self, frame: dict) -> tuple[np.ndarray, int]:
        """A frame entry -> (signal (H, W, C) at binned resolution, saturated pixel count)."""
        sig, sat = self.frame_signal(frame)
        return bin_image(sig, self.spec.binning), sat
