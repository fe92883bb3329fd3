"""A rig's sensor frames: image files read as code values, decoded to linear signal.

``DN = code`` for linear files, ``DN = white_level * curve^-1(code / (2**bit_depth - 1))`` for
developed (gamma/sRGB) files (:class:`lfsim.sensor.FileCoding`); then ``signal = (DN - dark) /
((white_level - black_level) exposure gain)`` with ``dark`` the mean of the frame's dark set or
the scalar black level.  The signal is in radiance-equivalent units (white target radiance x
weight); binning averages ``binning x binning`` raw pixels.

A dark reference is what the sensor reads without light, so no frame reads below it beyond noise:
a dark set (its mean, or its brightest frame) under which more than :data:`DARK_SHARE` of a
frame's pixels fall by more than :meth:`FrameDecoder.dark_noise` is refused, naming its brightest
frame.  A frame whose mean lies below the black level, where its dark set does not, is refused
naming the frame.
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

#: the most of a frame's pixels that may read below its dark reference by more than the noise
#: allows (:meth:`FrameDecoder.dark_noise`): sound frames of the simulated prototype have none
#: there, at its extreme settings too (a pixel of no light goes 5 sigma below its dark reference
#: once in millions); a dark set 150 DN over the sensor's dark level takes 3 to 15 % of the pixels
#: of a random mask pattern's pinhole scans below it, 500 DN 7 to 34 %.  A frame with no pixel
#: darker than the offset (a white target's open scans, a bright scene) cannot show it
DARK_SHARE = 0.01
#: the least the dark noise is taken to be, as a share of the sensor's range (white - black level):
#: dark frames that show no noise (constant, or quantised to one code) still allow this much
DARK_NOISE_FLOOR = 0.01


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


def _spread(d: np.ndarray) -> float:
    """A Gaussian's sigma from the median absolute value of zero-mean differences ``d``."""
    return float(1.4826 * np.median(np.abs(d))) if d.size else 0.0


def dark_noise(frames: list) -> float:
    """The noise (DN rms) of one pixel that a dark set's frames show, the one a frame subtracted
    from it keeps: with two frames or more, from the difference of consecutive frames (read noise
    and quantisation; the fixed pattern cancels, as it does in the subtraction), the quietest pair
    taken (a frame taken with light raises only its own pairs); from a single frame, from its
    neighbouring pixels (an upper bound: the fixed pattern is in it)."""
    if len(frames) > 1:
        return min(_spread(np.asarray(a, np.float64) - b) / np.sqrt(2.0) for a, b in zip(frames, frames[1:]))
    a = np.asarray(frames[0], np.float64)
    return _spread(np.diff(a, axis=1) if a.shape[1] > 1 else np.diff(a, axis=0)) / np.sqrt(2.0)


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
        return self._dark(name)["mean"]

    def brightest_dark(self, name: str) -> tuple[str, float]:
        """The brightest frame of dark set ``name``: (file, mean DN)."""
        d = self._dark(name)
        return d["top_file"], d["top_mean"]

    def dark_noise(self, name: str, frames: int) -> float:
        """How far (DN) a pixel of no light may read below a dark reference averaged over
        ``frames`` frames of set ``name``: 5 sigma of the difference, at least
        :data:`DARK_NOISE_FLOOR` of the sensor's range, plus one file code's step at the dark level
        (a developed 8-bit file steps several DN there).  Sigma is the noise that does not cancel
        in the subtraction, read off the set (:func:`dark_noise`)."""
        d = self._dark(name)
        s = self.spec
        return (max(5.0 * d["sigma"] * float(np.sqrt(1.0 + 1.0 / frames)),
                    DARK_NOISE_FLOOR * (s.white_level - s.black_level)) + d["step"])

    def _dark(self, name: str) -> dict:
        if name not in self._dark_cache:
            d = self.spec.data["darks"][name]
            frames = [self.linear_dn(self.codes(f)) for f in d["files"]]
            means = [float(f.mean()) for f in frames]
            k = int(np.argmax(means))
            mean = np.mean(frames, axis=0)
            step = 1.0
            if self.coding.encoding != "linear":   # one code's step in DN at the dark level
                level = np.clip(np.array([float(mean.mean())]), 0, self.coding.white_level)
                code = np.clip(self.coding.encode(level), 0, self.coding.code_max - 1)
                step = float(self.coding.decode(code + 1)[0] - self.coding.decode(code)[0])
            self._dark_cache[name] = {"mean": mean, "top": frames[k], "top_file": d["files"][k], "top_mean": means[k],
                                      "frames": len(frames), "sigma": dark_noise(frames),
                                      "step": step}
        return self._dark_cache[name]

    def _check_dark(self, frame: dict, dn: np.ndarray) -> None:
        """Refuse a dark set brighter than the frame it is subtracted from: more than
        :data:`DARK_SHARE` of the frame's pixels below the set's mean, or below its brightest
        frame, by more than :meth:`dark_noise`.  Dark frames taken with light (one of them or all),
        offset over the sensor's dark level, or exchanged with signal frames, took those pixels'
        signal below zero (clipped to black rays in a calibration) and the rest of the frame's
        signal down by as much."""
        name = frame["dark"]
        d = self._dark(name)
        top_file, top = d["top_file"], d["top_mean"]
        for ref, n, what in ((d["mean"], d["frames"], f"dark set {name!r} (mean {float(d['mean'].mean()):.1f} DN)"),
                             (d["top"], 1, f"a frame of dark set {name!r}")):
            tol = self.dark_noise(name, n)
            share = float(np.mean(dn - ref < -tol))
            if share > DARK_SHARE:
                raise LfsimError(f"{what} is brighter than the signal of {self.describe(frame['file'])} in "
                                 f"{share:.0%} of its pixels (by more than the {tol:.0f} DN its noise allows; the "
                                 f"frame's mean {dn.mean():.1f} DN; brightest dark frame {self.describe(top_file)}, "
                                 f"mean {top:.1f} DN): dark frames taken with light or offset over the dark level, "
                                 f"or frames swapped?")

    def lit_level(self, frame: dict, binned: np.ndarray) -> float:
        """How far a frame's brightest binned pixels (the top 1 %) rise above its dark reference,
        as a share of the sensor's range (white - black level): the exposure the frame was
        taken at does not enter (the simulated prototype exposes the top 0.1 % of its raw pixels
        to 0.8)."""
        return float(np.percentile(binned, 99)) * float(frame["exposure"]) * float(frame.get("gain", 1.0))

    def frame_signal(self, frame: dict) -> tuple[np.ndarray, int]:
        """A frame entry -> (signal (H, W, C) at raw resolution, saturated pixel count)."""
        s = self.spec
        codes = self.codes(frame["file"])
        dn = self.linear_dn(codes)
        sat = self.saturated(codes)
        exposure = float(frame["exposure"])
        gain = float(frame.get("gain", 1.0))
        dark = s.black_level
        if "dark" in frame:
            dset = s.data["darks"][frame["dark"]]
            for key, val in (("exposure", exposure), ("gain", gain)):
                if key in dset and not np.isclose(dset[key], val, rtol=1e-6):
                    raise LfsimError(f"{self.describe(frame['file'])}: taken at {key} {val:g}, its dark set "
                                     f"{frame['dark']!r} at {dset[key]:g}")
            dark = self.dark(frame["dark"])
        if dn.mean() < s.black_level - 1.0 and float(np.mean(dark)) >= s.black_level - 1.0:
            raise LfsimError(f"{self.describe(frame['file'])}: mean {dn.mean():.1f} DN lies below the black level "
                             f"{s.black_level:g} ({SPEC_FILE} black_level wrong, or a frame of no signal?)")
        if "dark" in frame:
            self._check_dark(frame, dn)
        return self.coding.signal(dn, dark, exposure, gain).astype(np.float32), sat

    def binned(self, frame: dict) -> tuple[np.ndarray, int]:
        """A frame entry -> (signal (H, W, C) at binned resolution, saturated pixel count)."""
        sig, sat = self.frame_signal(frame)
        return bin_image(sig, self.spec.binning), sat
