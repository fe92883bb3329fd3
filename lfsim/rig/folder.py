"""Hardware rig folders: what a prototype recorded, read behind the :class:`~lfsim.rig.Rig` protocol.

The format is described in :file:`FORMAT.md` and :file:`folder.schema.json` (next to this
module).  :class:`Recording` holds the validated ``rig.json`` and everything computed from
the frames (decoding, binning, calibration, captures, training light fields);
:class:`FolderRig` reads frames from files, :class:`MemoryRecording` from arrays (the
simulated rig uses it, so both go through the same code).  Nothing here writes into a rig
folder, and a rig folder is a sandbox: every path its ``rig.json`` names is relative and
resolves inside the folder (no absolute path, no ``..``, no symbolic link out; checked
without probing what lies outside), and only regular files are opened.

Decoding a frame
----------------
``DN = code`` for linear files, ``DN = white_level * curve^-1(code / (2**bit_depth - 1))`` for
developed (gamma/sRGB) files; then ``signal = (DN - dark) / ((white_level - black_level)
exposure gain)`` with ``dark`` the mean of the frame's dark set or the scalar black level.  The
signal is in radiance-equivalent units (white target radiance x weight); binning averages
``binning x binning`` raw pixels.
"""

from __future__ import annotations

import os

import numpy as np

from ..progress import progress_bar
from ..errors import LfsimError
from ..io.capture import Capture
from ..lightfield import Geometry, LightField
from ..optics.pixelwise import PixelwiseOperator
from . import calibrate as C
from ..sensor import FileCoding
from .schema import validate
from ..io.exr import read_image
from ..io import import_lightfield, read_lightfield
from ..data import read_json, regular_file
from ..output import plain_name
from ..optics import get_design
from ..optics.designs import design_from_dict

SPEC_FILE = "rig.json"
IMAGE_EXT = (".png", ".tif", ".tiff", ".exr")
#: minimum correlation between a pattern's calibrated weights and its nominal weights
MATCH_MIN = 0.3

#: the flat field's source radiance (calibration.white_radiance, in units of the white level per
#: unit exposure) that the scans' arithmetic carries: beyond, a transmission is 0 or inf
MIN_WHITE, MAX_WHITE = 1e-6, 1e6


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


def read_frame_file(path: str) -> tuple[np.ndarray, int | None]:
    """An image file as (H, W, C) code values and its bit depth (None for EXR floats)."""
    regular_file(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in IMAGE_EXT:
        raise LfsimError(f"{path}: unsupported image type {ext!r}; use PNG, TIFF or EXR")
    if ext == ".exr":
        img, _ = read_image(path)
        return img.astype(np.float64), None
    hdr = _png_header(path)
    if hdr is not None and hdr[0] == 16 and hdr[1] in (2, 6):
        raise LfsimError(f"{path}: 16-bit colour PNG cannot be read without loss here; store colour raw frames "
                         f"as EXR (code values) or 8-bit PNG")
    from PIL import Image

    try:
        with Image.open(path) as im:
            mode = im.mode
            a = np.asarray(im)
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


class Recording:
    """A validated ``rig.json`` with decoding, calibration, captures and training.

    Subclasses provide ``_load(rel) -> (codes (H, W, C), bit_depth or None)``.
    """

    where = "rig"

    def __init__(self, spec: dict, where: str = "rig.json"):
        validate(spec, where)
        self.spec = spec
        self._where = where
        self._calibration = None
        self._dark_cache: dict = {}
        self._pattern_cache: dict = {}
        self._check_spec()

    # -- basic properties ----------------------------------------------------------------
    @property
    def sensor(self) -> dict:
        return self.spec["sensor"]

    @property
    def views(self) -> int:
        return int(self.spec["views"])

    @property
    def binning(self) -> int:
        return int(self.spec["binning"])

    @property
    def raw_shape(self) -> tuple[int, int]:
        return int(self.sensor["height"]), int(self.sensor["width"])

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """Light field shape (V, U, H, W) at binned resolution."""
        H, W = self.raw_shape
        b = self.binning
        return self.views, self.views, H // b, W // b

    @property
    def channels(self) -> int:
        return int(self.sensor["channels"])

    @property
    def view_shift(self) -> int:
        return int(self.spec["mask"].get("view_shift", 1))

    @property
    def origin(self) -> tuple[int, int]:
        o = self.spec["mask"]["origin"]
        return int(o[0]), int(o[1])

    @property
    def spacing(self) -> tuple[int, int]:
        s = self.spec["mask"]["pinhole_spacing"]
        return int(s[0]), int(s[1])

    @property
    def white_level(self) -> float:
        return float(self.sensor["white_level"])

    @property
    def black_level(self) -> float:
        return float(self.sensor["black_level"])

    @property
    def encoding(self) -> str:
        return self.sensor.get("encoding", "linear")

    @property
    def code_max(self) -> int:
        return 2 ** int(self.sensor["bit_depth"]) - 1

    @property
    def white_radiance(self) -> float:
        return float(self.spec["calibration"].get("white_radiance", 1.0))

    def capture_names(self) -> list[str]:
        return list(self.spec.get("captures", {}))

    def training_names(self) -> list[str]:
        return list(self.spec.get("training", {}))

    def pattern_names(self) -> list[str]:
        return list(self.spec["patterns"])

    # -- semantic checks -----------------------------------------------------------------
    def _check_spec(self) -> None:
        w = self._where
        s = self.spec
        H, W = self.raw_shape
        b = self.binning
        if H % b or W % b:
            raise LfsimError(f"{w}: sensor {W}x{H} is not a whole number of {b}x{b} bins")
        if self.encoding == "linear" and self.white_level > self.code_max:
            raise LfsimError(f"{w}: white level {self.white_level:g} does not fit {self.sensor['bit_depth']}-bit files")
        if self.black_level >= self.white_level:
            raise LfsimError(f"{w}: black level {self.black_level:g} is not below the white level {self.white_level:g}")
        wr = s["calibration"].get("white_radiance", 1.0)
        if isinstance(wr, bool) or not isinstance(wr, (int, float)) or not (MIN_WHITE <= wr <= MAX_WHITE):
            raise LfsimError(f"{w}: calibration.white_radiance (the radiance of the flat field's source, in the "
                             f"white level's units) must be a number in [{MIN_WHITE:g}, {MAX_WHITE:g}], got {wr!r}")
        try:
            C.view_offsets(self.views, self.view_shift)
            C.check_spacing(self.views, self.view_shift, self.spacing)
        except LfsimError as e:
            raise LfsimError(f"{w}: {e}") from None
        Hm, Wm = s["mask"]["size"]
        if self.spacing[0] > Hm or self.spacing[1] > Wm:
            raise LfsimError(f"{w}: pinhole spacing {self.spacing} is larger than the {Hm}x{Wm} mask")
        # the footprint of every view must lie on the mask
        V, U, Hb, Wb = self.shape
        off = C.view_offsets(self.views, self.view_shift)
        r0, r1 = self.origin[0] + off.min(), self.origin[0] + Hb - 1 + off.max()
        c0, c1 = self.origin[1] + off.min(), self.origin[1] + Wb - 1 + off.max()
        if r0 < 0 or c0 < 0 or r1 >= Hm or c1 >= Wm:
            raise LfsimError(f"{w}: mask of {Hm}x{Wm} macropixels with origin {list(self.origin)} does not cover the "
                             f"sensor footprint (rows {r0}..{r1}, columns {c0}..{c1} needed)")
        if "open" in s["patterns"]:
            raise LfsimError(f"{w}: pattern name 'open' is reserved for the all-open mask; rename it")
        known = set(s["patterns"]) | {"open"}
        darks = s.get("darks", {})
        scans = s["calibration"]["scans"]
        for name in scans:
            if name not in known:
                raise LfsimError(f"{w}: calibration.scans has pattern {name!r}, which is not in patterns "
                                 f"({', '.join(sorted(known))})")
        for frames, where in self._all_frame_lists():
            for i, f in enumerate(frames):
                if "dark" in f and f["dark"] not in darks:
                    raise LfsimError(f"{w}: {where}[{i}] uses dark set {f['dark']!r}, which is not in darks")
                if "offset" in f and not (f["offset"][0] < self.spacing[0] and f["offset"][1] < self.spacing[1]):
                    raise LfsimError(f"{w}: {where}[{i}] has pinhole offset {f['offset']} outside the spacing "
                                     f"{list(self.spacing)}")
        for cname, cap in s.get("captures", {}).items():
            for i, shot in enumerate(cap["shots"]):
                p = shot["pattern"]
                if p not in known:
                    raise LfsimError(f"{w}: captures.{cname}.shots[{i}] shows pattern {p!r}, which is not in patterns")
                if p not in scans:
                    raise LfsimError(f"{w}: captures.{cname}.shots[{i}] shows pattern {p!r}, which has no calibration "
                                     f"scans (calibration.scans.{p} is missing)")
        if any("frames" in t for t in s.get("training", {}).values()) and "open" not in scans:
            raise LfsimError(f"{w}: training scans need the plain-pinhole flat field, but calibration.scans.open is "
                             f"missing")

    def _all_frame_lists(self):
        s = self.spec
        for name, frames in s["calibration"]["scans"].items():
            yield frames, f"calibration.scans.{name}"
        for name, cap in s.get("captures", {}).items():
            yield cap["shots"], f"captures.{name}.shots"
        for name, t in s.get("training", {}).items():
            if "frames" in t:
                yield t["frames"], f"training.{name}.frames"

    def referenced_files(self) -> list[str]:
        """Every file rig.json names (relative paths), frames and patterns."""
        s = self.spec
        out = list(s["patterns"].values())
        for d in s.get("darks", {}).values():
            out += d["files"]
        for frames, _ in self._all_frame_lists():
            out += [f["file"] for f in frames]
        for cap in s.get("captures", {}).values():
            if "truth" in cap:
                out.append(cap["truth"])
        return out

    # -- frames --------------------------------------------------------------------------
    def _load(self, rel: str) -> tuple[np.ndarray, int | None]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _describe(self, rel: str) -> str:
        return rel

    def codes(self, rel: str) -> np.ndarray:
        """A sensor frame's code values (H, W, C), checked against the sensor description."""
        a, bits = self._load(rel)
        H, W = self.raw_shape
        if a.shape[:2] != (H, W):
            raise LfsimError(f"{self._describe(rel)}: {a.shape[1]}x{a.shape[0]} pixels, {SPEC_FILE} says the sensor is "
                             f"{W}x{H}")
        if a.shape[2] != self.channels:
            raise LfsimError(f"{self._describe(rel)}: {a.shape[2]} channel(s), {SPEC_FILE} says {self.channels}")
        want = int(self.sensor["bit_depth"])
        if bits is not None and bits != want:
            raise LfsimError(f"{self._describe(rel)}: {bits}-bit image, {SPEC_FILE} says {want}-bit files")
        if not np.isfinite(a).all():
            raise LfsimError(f"{self._describe(rel)}: contains NaN or Inf")
        if a.min() < 0:
            raise LfsimError(f"{self._describe(rel)}: negative code values (min {a.min():g})")
        if self.encoding == "linear" and a.max() > self.white_level + 0.5:
            raise LfsimError(f"{self._describe(rel)}: values up to {a.max():g} exceed the white level "
                             f"{self.white_level:g} ({SPEC_FILE} bit depth or white_level wrong?)")
        return a

    @property
    def coding(self) -> FileCoding:
        """How this rig's files hold DN (:class:`lfsim.sensor.FileCoding`, the one place the
        simulated rig's forward model and this inverse share)."""
        return FileCoding(self.white_level, self.black_level, self.encoding, float(self.sensor.get("gamma", 2.2)),
                          int(self.sensor["bit_depth"]))

    def linear_dn(self, codes: np.ndarray) -> np.ndarray:
        return self.coding.decode(codes)

    def saturated(self, codes: np.ndarray) -> int:
        return self.coding.saturated(codes)

    def dark(self, name: str) -> np.ndarray:
        if name not in self._dark_cache:
            d = self.spec["darks"][name]
            frames = [self.linear_dn(self.codes(f)) for f in d["files"]]
            self._dark_cache[name] = np.mean(frames, axis=0)
        return self._dark_cache[name]

    def frame_signal(self, frame: dict) -> tuple[np.ndarray, int]:
        """A frame entry -> (signal (H, W, C) at raw resolution, saturated pixel count)."""
        codes = self.codes(frame["file"])
        dn = self.linear_dn(codes)
        sat = self.saturated(codes)
        exposure = float(frame["exposure"])
        gain = float(frame.get("gain", 1.0))
        if "dark" in frame:
            dset = self.spec["darks"][frame["dark"]]
            for key, val in (("exposure", exposure), ("gain", gain)):
                if key in dset and not np.isclose(dset[key], val, rtol=1e-6):
                    raise LfsimError(f"{self._describe(frame['file'])}: taken at {key} {val:g}, its dark set "
                                     f"{frame['dark']!r} at {dset[key]:g}")
            dark = self.dark(frame["dark"])
            diff = dn - dark
            if diff.mean() < -(0.5 + 3 * diff.std() / np.sqrt(diff.size)):
                raise LfsimError(f"dark set {frame['dark']!r} (mean {dark.mean():.1f} DN) is brighter than the signal "
                                 f"of {self._describe(frame['file'])} (mean {dn.mean():.1f} DN): dark frames taken "
                                 f"with light, or frames swapped?")
        else:
            dark = self.black_level
            if dn.mean() < self.black_level - 1.0:
                raise LfsimError(f"{self._describe(frame['file'])}: mean {dn.mean():.1f} DN lies below the black level "
                                 f"{self.black_level:g} ({SPEC_FILE} black_level wrong?)")
        return self.coding.signal(dn, dark, exposure, gain).astype(np.float32), sat

    def binned(self, frame: dict) -> tuple[np.ndarray, int]:
        sig, sat = self.frame_signal(frame)
        return bin_image(sig, self.binning), sat

    # -- patterns ------------------------------------------------------------------------
    def pattern(self, name: str) -> np.ndarray:
        """Displayed pattern ``name`` (Hm, Wm) of codes in [0, 1]."""
        if name in self._pattern_cache:
            return self._pattern_cache[name]
        Hm, Wm = self.spec["mask"]["size"]
        if name == "open":
            p = np.ones((Hm, Wm), np.float32)
        else:
            if name not in self.spec["patterns"]:
                raise LfsimError(f"unknown pattern {name!r}; {SPEC_FILE} has {', '.join(self.pattern_names())}")
            rel = self.spec["patterns"][name]
            a, bits = self._load(rel)
            if a.shape[:2] != (Hm, Wm):
                raise LfsimError(f"pattern {name!r} ({self._describe(rel)}) is {a.shape[1]}x{a.shape[0]} macropixels, "
                                 f"{SPEC_FILE} mask.size says {Wm}x{Hm}")
            if a.shape[2] != 1:
                a = a.mean(axis=2, keepdims=True)
            p = a[..., 0] / (2 ** bits - 1) if bits else a[..., 0]
            if p.min() < 0 or p.max() > 1:
                raise LfsimError(f"pattern {name!r} ({self._describe(rel)}): EXR values must lie in [0, 1], "
                                 f"found [{p.min():g}, {p.max():g}]")
            p = p.astype(np.float32)
        self._pattern_cache[name] = p
        return p

    def ideal_weights(self, name: str) -> np.ndarray:
        V, U, H, W = self.shape
        return C.nominal_weights(self.pattern(name), self.views, self.view_shift, self.origin, H, W)

    def ideal_operator(self, patterns: list[str] | str | None = None) -> PixelwiseOperator:
        """The nominal (ideal) operator of the displayed patterns: perfect alignment, no
        vignetting, no blur, linear LCoS."""
        if patterns is None:
            patterns = self.pattern_names()
        if isinstance(patterns, str):
            patterns = [patterns]
        w = np.stack([self.ideal_weights(p) for p in patterns])
        return PixelwiseOperator(w, None, "ideal " + "+".join(patterns))

    # -- calibration ---------------------------------------------------------------------
    def _scan_set(self, frames: list, what: str, check_saturation: bool) -> dict:
        """Binned scans {(a, b): (H, W, C)} of a list of pinhole frames, checked."""
        V, U, H, W = self.shape
        need = C.required_offsets(self.views, self.view_shift, self.origin, self.spacing, H, W)
        seen: dict = {}
        for i, f in enumerate(frames):
            key = (int(f["offset"][0]), int(f["offset"][1]))
            if key in seen:
                raise LfsimError(f"{what}: pinhole offset {list(key)} appears twice ({frames[seen[key]]['file']} and "
                                 f"{f['file']})")
            seen[key] = i
        missing = [k for k in need if k not in seen]
        if missing:
            raise LfsimError(f"{what}: {len(missing)} of {len(need)} pinhole scans missing (offsets "
                             f"{', '.join(str(list(k)) for k in missing[:6])}{' ...' if len(missing) > 6 else ''})")
        out, sats = {}, []
        for key in need:
            f = frames[seen[key]]
            img, sat = self.binned(f)
            out[key] = img
            sats.append((sat, f["file"]))
        if check_saturation:
            tol = float(self.sensor.get("saturation_tolerance", 1e-4))
            npx = self.raw_shape[0] * self.raw_shape[1] * self.channels
            bad = [(s, fn) for s, fn in sats if s > tol * npx]
            if bad:
                worst = max(bad)
                raise LfsimError(f"{what}: {len(bad)} of {len(sats)} frames saturated (more than {tol:.2%} of pixels "
                                 f"at the white level; worst {self._describe(worst[1])} with {worst[0]} pixels): "
                                 f"recapture them with a shorter exposure")
        return out

    def calibrate(self, progress: bool = False) -> C.Calibration:
        """Calibrate every scanned pattern (cached)."""
        if self._calibration is not None:
            return self._calibration
        scans = self.spec["calibration"]["scans"]
        V, U, H, W = self.shape
        weights, stats = {}, {}
        items = list(scans.items())
        if progress:
            items = progress_bar(items, desc="calibrate", unit="pattern", leave=False)
        nominal = {p: self.ideal_weights(p) for p in self.pattern_names()}
        for name, frames in items:
            what = f"calibration scans of pattern {name!r}"
            sc = self._scan_set(frames, what, check_saturation=True)
            ray = C.assemble(sc, self.views, self.view_shift, self.origin, self.spacing) / self.white_radiance
            gains = ray.mean(axis=(0, 1, 2, 3))
            w = ray.mean(axis=-1)
            neg = int((w < 0).sum())
            w = np.clip(w, 0, None)
            st = {"channel_means": [float(g) for g in gains], "clipped_negative": neg,
                  "mean_weight_x_views": float(w.mean() * V * U)}
            if name == "open":
                if w.mean() * V * U < 0.02:
                    raise LfsimError(f"{what}: the flat field is nearly black (mean transmission "
                                     f"{w.mean() * V * U:.3g} of calibration.white_radiance "
                                     f"{self.white_radiance:g}); white_radiance too large, pinholes closed or "
                                     "lens capped?")
                # the angular flat field: how much light each view brings; its centroid should sit
                # on the centre view (a whole-macropixel error in mask.origin moves it by a view)
                pv = w.mean(axis=(2, 3)) * V * U
                cy = float((pv.sum(axis=1) * np.arange(V)).sum() / pv.sum() - (V - 1) / 2)
                cx = float((pv.sum(axis=0) * np.arange(U)).sum() / pv.sum() - (U - 1) / 2)
                st["flat_per_view"] = np.round(pv, 4).tolist()
                st["flat_centroid_views"] = [cy, cx]
            else:
                corr = C.correlation(w, nominal[name])
                per_view = np.array([[C.correlation(w[v, u], nominal[name][v, u]) for u in range(U)]
                                     for v in range(V)])
                worst = np.unravel_index(int(np.argmin(per_view)), per_view.shape)
                others = {p: C.correlation(w, n) for p, n in nominal.items() if p != name}
                better = {p: c for p, c in others.items() if c > corr + 0.1}
                if corr < MATCH_MIN or per_view.min() < MATCH_MIN or better:
                    hint = (f"; pattern {max(better, key=better.get)!r} matches better "
                            f"({max(better.values()):.2f})") if better else self._origin_hint(name, sc, per_view.min())
                    raise LfsimError(f"{what} do not match the displayed pattern {self.spec['patterns'][name]} "
                                     f"(correlation {corr:.2f} with its nominal weights, worst view "
                                     f"{tuple(int(i) for i in worst)} {per_view.min():.2f}, needs >= {MATCH_MIN}{hint}): "
                                     f"wrong pattern file, scans or mask.origin?")
                st["correlation_with_nominal"] = corr
                st["worst_view_correlation"] = float(per_view.min())
            weights[name] = w
            stats[name] = st
        self._calibration = C.Calibration(weights, {
            "kind": "lfsim-rig-calibration", "views": self.views, "binning": self.binning,
            "origin": list(self.origin), "spacing": list(self.spacing), "view_shift": self.view_shift,
            "white_radiance": self.white_radiance, "source": self.where, "stats": stats,
            "pattern_hashes": {p: _hash(self.pattern(p)) for p in weights}})
        return self._calibration

    def _origin_hint(self, name: str, scans: dict, current: float) -> str:
        """Suggest a mask origin within 2 macropixels under which the scans match ``name``."""
        V, U, H, W = self.shape
        best = (current, None)
        for dy in range(-2, 3):
            for dx in range(-2, 3):
                o = (self.origin[0] + dy, self.origin[1] + dx)
                if (dy, dx) == (0, 0):
                    continue
                try:
                    nom = C.nominal_weights(self.pattern(name), self.views, self.view_shift, o, H, W)
                    ray = C.assemble(scans, self.views, self.view_shift, o, self.spacing).mean(axis=-1)
                except LfsimError:
                    continue
                score = min(C.correlation(ray[v, u], nom[v, u]) for v in range(V) for u in range(U))
                if score > best[0]:
                    best = (score, o)
        if best[1] is None or best[0] < MATCH_MIN:
            return ""
        return f"; with mask.origin {list(best[1])} they match (worst view {best[0]:.2f})"

    def use_calibration(self, cal: C.Calibration) -> None:
        """Use a saved calibration instead of calibrating from this folder's scans."""
        if tuple(cal.shape) != self.shape:
            raise LfsimError(f"calibration is for a {cal.shape} light field, this rig records {self.shape}")
        ours = {"binning": self.binning, "origin": list(self.origin), "spacing": list(self.spacing),
                "view_shift": self.view_shift}
        for k, v in ours.items():   # the geometry the weights were measured with must be this rig's
            if k in cal.meta and cal.meta[k] != v:
                raise LfsimError(f"calibration was made with {k} {cal.meta[k]}, this rig's {SPEC_FILE} says {v}")
        for p, h in cal.meta.get("pattern_hashes", {}).items():
            if p in self.pattern_names() + ["open"] and _hash(self.pattern(p)) != h:
                raise LfsimError(f"calibration was made with a different pattern {p!r} than {SPEC_FILE} shows")
        self._calibration = cal

    def calibrated_operator(self, design=None, patterns: list[str] | str | None = None) -> PixelwiseOperator:
        """The calibrated forward model of ``design``'s shots (the folder's patterns that realise
        it), of the named ``patterns``, or of every calibrated pattern."""
        cal = self.calibrate()
        if design is not None:
            patterns = self._patterns_for(design)
        if patterns is None:
            patterns = [p for p in self.pattern_names() if p in cal.weights]
        return cal.operator(patterns)

    def _patterns_for(self, design) -> list[str]:
        """The recording's patterns that realise ``design`` (its nominal operator must match)."""
        if isinstance(design, str):
            design = get_design(design)
        ideal = design.build(self.shape).weights
        out = []
        for k in range(ideal.shape[0]):
            hit = [p for p in self.pattern_names() if np.allclose(self.ideal_weights(p), ideal[k], atol=1e-3)]
            if not hit:
                raise LfsimError(f"{self.where}: no displayed pattern realises shot {k} of design {design.label()!r}")
            out.append(hit[0])
        return out

    # -- captures ------------------------------------------------------------------------
    def capture(self, design=None, scene: str | None = None, operator: str = "calibrated") -> Capture:
        """Recorded capture ``scene`` (a name in rig.json; the only one when not given) with the
        calibrated (or ``operator='ideal'``) forward model; with ``design``, only a capture whose
        shots show that design's patterns qualifies."""
        caps = self.spec.get("captures", {})
        if not caps:
            raise LfsimError(f"{self.where}: no captures recorded")
        if design is not None:
            pats = self._patterns_for(design)
            names = [n for n in caps if [s["pattern"] for s in caps[n]["shots"]] == pats]
            if scene is None and len(names) == 1:
                scene = names[0]
            elif scene is None or scene not in names:
                raise LfsimError(f"{self.where}: {len(names)} capture(s) taken through the design's patterns "
                                 f"{pats}{'' if scene is None else f', and {scene!r} is not one'}")
        name = scene
        if name is None:
            if len(caps) > 1:
                raise LfsimError(f"{self.where}: {len(caps)} captures ({', '.join(caps)}); name one")
            name = next(iter(caps))
        if name not in caps:
            raise LfsimError(f"{self.where}: no capture {name!r}; recorded: {', '.join(caps)}")
        shots = caps[name]["shots"]
        imgs, sats = [], []
        for i, sh in enumerate(shots):
            img, sat = self.binned(sh)
            imgs.append(img)
            sats.append(sat)
        patterns = [sh["pattern"] for sh in shots]
        if operator == "calibrated":
            op = self.calibrated_operator(patterns=patterns)
        elif operator == "ideal":
            op = self.ideal_operator(patterns)
        else:
            raise LfsimError(f"operator must be 'calibrated' or 'ideal', got {operator!r}")
        meta = {"source": "rig", "rig": self.where, "capture": name, "patterns": patterns, "forward_model": operator,
                "exposure": [float(sh["exposure"]) for sh in shots], "saturated_pixels": sats,
                "binning": self.binning, "design": self.spec.get("design")}
        return Capture(np.stack(imgs), op, meta)

    def truth(self, name: str) -> LightField | None:
        """The ground-truth light field of a capture or training scene, when recorded (simulations)."""
        entry = self.spec.get("captures", {}).get(name) or self.spec.get("training", {}).get(name)
        if not entry or "truth" not in entry:
            return None
        return self._truth(entry["truth"])

    def truth_of(self, cap: Capture) -> LightField | None:
        """The recorded ground truth of capture ``cap`` (from :meth:`capture`), checked against
        the light field the capture measures; None when none was recorded."""
        name = cap.meta["capture"]
        truth = self.truth(name)
        if truth is not None and truth.shape != cap.lf_shape:
            raise LfsimError(f"{self.where}: the recorded ground truth of capture {name!r} has shape {truth.shape}, "
                             f"its light field {cap.lf_shape}")
        return truth

    def _truth(self, rel: str) -> LightField:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- training ------------------------------------------------------------------------
    def training_lightfields(self, names: list[str] | None = None) -> list[LightField]:
        """Training light fields: pinhole scans divided by the flat field, or imported ones."""
        tr = self.spec.get("training", {})
        names = list(tr) if names is None else names
        out = []
        for name in names:
            if name not in tr:
                raise LfsimError(f"{self.where}: no training entry {name!r}; recorded: {', '.join(tr) or 'none'}")
            t = tr[name]
            if "lightfield" in t:
                out.append(self._import(name, t))
                continue
            flat = self.calibrate().flat()
            what = f"training scans {name!r}"
            sc = self._scan_set(t["frames"], what, check_saturation=False)
            ray = C.assemble(sc, self.views, self.view_shift, self.origin, self.spacing)
            floor = 0.02 * float(np.median(flat))
            ok = flat > floor
            data = np.where(ok[..., None], ray / np.maximum(flat, floor)[..., None], 0.0)
            geo = Geometry(source={"rig": self.where, "training": name, "method": "shifting-pinhole scans / flat field",
                                   "unlit_rays": int((~ok).sum())})
            out.append(LightField(np.clip(data, 0, None), geo))
        return out

    def _import(self, name: str, t: dict) -> LightField:
        path = t["lightfield"]
        if not os.path.isabs(path):
            path = os.path.join(self._base_dir(), path)
        if os.path.isdir(path):
            lf = import_lightfield(path, views=self.views, scale=t.get("scale"), srgb=t.get("srgb", True))
        else:
            lf = read_lightfield(path)
            if lf.V != self.views:
                lf = lf.crop_views(self.views)
            if t.get("scale") is not None and t["scale"] != 1:  # the same resampling as an imported folder
                lf = lf.resample(float(t["scale"]))
        return lf

    def _base_dir(self) -> str:
        return os.getcwd()


def _hash(a: np.ndarray) -> str:
    import hashlib

    return hashlib.sha1(np.ascontiguousarray(a, np.float32).tobytes()).hexdigest()[:16]


class FolderRig(Recording):
    """A rig folder recorded by hardware (or written by :meth:`SimulatedRig.write_folder`).

    Parameters
    ----------
    folder : str
        The folder holding ``rig.json``.
    calibration : str or Calibration, optional
        A saved calibration to use instead of calibrating from the folder's scans.

    Examples
    --------
    >>> rig = FolderRig("prototype-run/")                     # doctest: +SKIP
    >>> cap = rig.capture(scene="cards")                      # doctest: +SKIP
    >>> rig.calibrate().save("calibration.npz")               # doctest: +SKIP
    """

    def __init__(self, folder: str, calibration=None):
        self.folder = os.path.abspath(folder)
        if not os.path.isdir(folder):
            raise LfsimError(f"{folder}: no such rig folder")
        path = os.path.join(folder, SPEC_FILE)
        if not os.path.lexists(path):
            raise LfsimError(f"{folder}: not a rig folder (no {SPEC_FILE})")
        self.where = folder.rstrip("/")
        path = self._inside(SPEC_FILE)
        spec = read_json(path)
        super().__init__(spec, path)
        for kind in ("captures", "training"):
            for n in self.spec.get(kind, {}):
                plain_name(n, f"{path}: {kind} name")
        if self.spec.get("design") is not None:  # an lfsim design description must be one lfsim can build
            try:
                design_from_dict(self.spec["design"])
            except (LfsimError, TypeError, ValueError) as e:
                raise LfsimError(f"{path}: design: {e}") from None
        rels = self.referenced_files()
        rels += [t["lightfield"] for t in self.spec.get("training", {}).values() if "lightfield" in t]
        for r in rels:
            self._inside(r)  # every path first: nothing outside is looked at
        missing = [r for r in rels if not os.path.exists(os.path.join(self.folder, r))]
        if missing:
            raise LfsimError(f"{folder}: {len(missing)} file(s) named in {SPEC_FILE} do not exist (first: {missing[0]})")
        for r in self.referenced_files():
            regular_file(os.path.join(self.folder, r), os.path.join(self.where, r))
        if calibration is not None:
            self.use_calibration(calibration if isinstance(calibration, C.Calibration) else C.Calibration.load(calibration))

    def _inside(self, rel) -> str:
        """``rel`` joined onto the folder, refused unless it stays inside (nothing is probed
        outside: the answer is the same whether or not such a file exists)."""
        bad = (not isinstance(rel, str) or not rel or os.path.isabs(rel) or rel.startswith("~") or "\0" in rel
               or ".." in rel.replace("\\", "/").split("/"))
        if not bad:
            base = os.path.realpath(self.folder)
            real = os.path.realpath(os.path.join(base, rel))
            bad = os.path.commonpath([real, base]) != base
        if bad:
            raise LfsimError(f"{self.where}: {SPEC_FILE} names {str(rel)[:80]!r}: path escapes the rig folder "
                             f"(paths are relative and stay inside it)")
        return os.path.join(self.folder, rel)

    def _describe(self, rel: str) -> str:
        return os.path.join(self.where, rel)

    def _load(self, rel: str):
        return read_frame_file(self._inside(rel))

    def _truth(self, rel: str) -> LightField:
        return read_lightfield(self._inside(rel))

    def _import(self, name: str, t: dict) -> LightField:
        path = self._inside(t["lightfield"])
        if os.path.isdir(path):
            for n in os.listdir(path):   # a folder of views: its files stay inside too
                self._inside(os.path.join(t["lightfield"], n))
        else:
            regular_file(path)
        return Recording._import(self, name, {**t, "lightfield": path})

    def _base_dir(self) -> str:
        return self.folder


class MemoryRecording(Recording):
    """A recording held in memory: ``frames`` maps the relative paths of ``spec`` to arrays."""

    def __init__(self, spec: dict, frames: dict, truths: dict | None = None, where: str = "simulated rig"):
        self.frames = frames
        self.truths = truths or {}
        self.where = where
        super().__init__(spec, where)

    def _load(self, rel: str):
        if rel not in self.frames:
            raise LfsimError(f"{self.where}: no frame {rel}")
        a = np.asarray(self.frames[rel])
        bits = {np.dtype(np.uint8): 8, np.dtype(np.uint16): 16}.get(a.dtype)
        a = a.astype(np.float64)
        return (a[..., None] if a.ndim == 2 else a), bits

    def _truth(self, rel: str) -> LightField:
        return self.truths[rel]
