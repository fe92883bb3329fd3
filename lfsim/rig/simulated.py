"""A simulated prototype that records what hardware would: a hardware-format rig folder.

:class:`SimulatedRig` takes a camera design (a tiled mask at an offset), a
:class:`~lfsim.rig.prototype.Prototype` (optics and sensor with their non-idealities) and
ground-truth light fields at raw sensor resolution (a rendered scene, an imported real light
field, or any :class:`~lfsim.lightfield.LightField`).  It displays the design's pattern on the
simulated LCoS, records pinhole calibration scans of a white target, coded captures and pinhole
training scans through the prototype's optics and sensor, and hands the frames to the same
:class:`~lfsim.rig.folder.Recording` code that reads hardware folders, in memory or written to
disk (:meth:`SimulatedRig.write_folder`).
"""

from __future__ import annotations

import copy
import json
import os
import zlib

import numpy as np

from ..progress import progress_bar
from ..errors import LfsimError, _gib, check_memory
from ..lightfield import LightField
from ..optics.designs import MaskAtOffset
from ..optics.pixelwise import PixelwiseOperator
from . import calibrate as C
from .folder import MemoryRecording
from .schema import SPEC_FILE
from .prototype import EXPOSURE_TARGET, Prototype
from ..io.exr import write_image
from ..io import write_lightfield
from ..optics import get_design
from ..io import load_lightfield
from ..render import render_lightfield
from ..output import check as check_output, write_folder

PATTERN_BITS = 16


def _resize_views(data: np.ndarray, H: int, W: int) -> np.ndarray:
    """Centre-crop every view to the aspect ratio H:W, then area-resample to H x W."""
    from PIL import Image

    V, U, h, w, Cc = data.shape
    if (h, w) == (H, W):
        return data
    if h * W > w * H:   # too tall
        hh = int(round(w * H / W))
        y0 = (h - hh) // 2
        data, h = data[:, :, y0:y0 + hh], hh
    elif h * W < w * H:
        ww = int(round(h * W / H))
        x0 = (w - ww) // 2
        data, w = data[:, :, :, x0:x0 + ww], ww
    if (h, w) == (H, W):
        return np.ascontiguousarray(data)
    out = np.empty((V, U, H, W, Cc), np.float32)
    for v in range(V):
        for u in range(U):
            for c in range(Cc):
                im = Image.fromarray(np.ascontiguousarray(data[v, u, :, :, c], np.float32), mode="F")
                out[v, u, :, :, c] = np.asarray(im.resize((W, H), Image.Resampling.BOX))
    return out


def bin_lightfield(data: np.ndarray, b: int) -> np.ndarray:
    """Average ``b x b`` pixel blocks of every view: (V, U, H b, W b, C) -> (V, U, H, W, C)."""
    V, U, H, W, Cc = data.shape
    return data.reshape(V, U, H // b, b, W // b, b, Cc).mean(axis=(3, 5)).astype(np.float32)


#: the largest factor on the calibration exposure (beyond it the frames' own exposures leave the sensor's range)
MAX_CALIBRATION_EXPOSURE = 1e6
#: the smallest: the scans' brightest pixels then reach 0.8 of this of full scale, a few percent
#: (below, a 12-bit sensor's noise and quantisation bury the weights of the darker rays)
MIN_CALIBRATION_EXPOSURE = 0.05
#: the factor beyond which the calibration scans saturate: the automatic exposure puts their brightest
#: 0.1 % at :data:`~lfsim.rig.prototype.EXPOSURE_TARGET` of full scale, so above 1 / EXPOSURE_TARGET
#: that 0.1 % (more than the 0.01 % of a frame's pixels the rig check lets saturate) lies beyond the
#: white level.  A recording with such scans is refused before it is made (:meth:`SimulatedRig.write_folder`
#: with ``checked``); :meth:`SimulatedRig.record` still makes one, to test the check on
SATURATING_CALIBRATION_EXPOSURE = 1 / EXPOSURE_TARGET

#: the most a misaligned mask's rotation and scale may move it where the outer views cross it at
#: the corners of the sensor footprint, in macropixels (:meth:`Prototype.drift`), for its pinhole calibration to match the
#: displayed pattern (whole macropixels of shift are the mask's origin, :attr:`SimulatedRig.origin`)
MAX_DRIFT = 2.5

#: the largest square size tried for the smallest one an untiled design's calibration can check
MAX_SEARCH_SIZE = 64

#: the largest binning the simulated prototype takes from the command line: at 16 LCoS pixels per
#: macropixel its sub-macropixel optics (a blur, a fractional misalignment) are resolved to a
#: sixteenth of a macropixel, and averaging more raw pixels only lowers the binned noise, as a
#: smaller read noise or a larger full well does; the work and memory grow as the binning squared
#: (24x24 px, 5 views: 1.3 GB and a minute at 32, over 5 GB at 64)
MAX_BINNING = 16

#: working memory of a simulation per raw pixel and ray (V^2 Hr Wr): the optics' sampling
#: coordinates, attenuation and weights (float32 and float64 temporaries), measured 36-40 bytes
RAY_BYTES = 40


class SimulatedRig:
    """A simulated LCoS prototype behind the :class:`~lfsim.rig.Rig` protocol.

    Parameters
    ----------
    design : CameraDesign or str
        A mask-at-offset design with integer alignment (``px_step = 1`` and a whole view
        shift equal to the prototype's).
    prototype : Prototype, optional
        Optics and sensor (default: ideal).
    size : (int, int)
        Binned sensor size (H, W), i.e. the light field's spatial resolution; raw frames are
        ``binning`` times larger.  Every view must see two mask values at least (the calibration
        correlates each view with its displayed pattern).
    training : sequence of scenes, optional
        Training sources for :meth:`training_lightfields` (see :meth:`scene_lightfield`).
    white_radiance : float
        Radiance of the calibration target.
    dark_frames : int
        Dark frames recorded per exposure (0: use the black level).
    calibration_exposure : float
        Factor on the automatic exposure of the calibration scans (above
        :data:`SATURATING_CALIBRATION_EXPOSURE`, 1.25, it saturates them).
    seed : int
        Seed of all sensor noise.
    """

    def __init__(self, design="random", prototype: Prototype | None = None, size=(32, 32), training=(),
                 white_radiance: float = 1.0, dark_frames: int = 4, calibration_exposure: float = 1.0,
                 seed: int = 0, render_options: dict | None = None):

        self.design = get_design(design) if isinstance(design, str) else design
        self.prototype = prototype or Prototype.ideal()
        self.size = (int(size[0]), int(size[1]))
        self.training = list(training)
        self.white_radiance = float(white_radiance)
        self.dark_frames = int(dark_frames)
        self.calibration_exposure = float(calibration_exposure)
        self.seed = int(seed)
        self.render_options = dict(render_options or {})
        self._check()
        self._cal_cache: dict = {}
        self._scene_cache: dict = {}

    # -- set-up --------------------------------------------------------------------------
    def _check(self):
        d, p = self.design, self.prototype
        if not isinstance(d, MaskAtOffset) or type(d) is not MaskAtOffset:
            raise LfsimError(f"simulated rig: the LCoS prototype emulates a mask at an offset; design "
                             f"{getattr(d, 'kind', d)!r} is not one")
        if not d.aligned:
            raise LfsimError(f"simulated rig: design {d.label()!r} is not integer-aligned (px_step {d.px_step:g}, "
                             f"view shift {d.view_shift:g}); the prototype bins to one macropixel per pixel")
        if int(round(d.view_shift)) != p.view_shift:
            raise LfsimError(f"simulated rig: design shifts {d.view_shift:g} mask pixels per view, the prototype "
                             f"{p.view_shift}")
        if min(self.size) < 1:
            raise LfsimError(f"simulated rig: size must be positive, got {self.size}")
        if not self.white_radiance > 0:
            raise LfsimError("simulated rig: white_radiance must be > 0")
        if not (np.isfinite(self.calibration_exposure)
                and MIN_CALIBRATION_EXPOSURE <= self.calibration_exposure <= MAX_CALIBRATION_EXPOSURE):
            raise LfsimError(f"simulated rig: calibration_exposure (a factor on the calibration frames' automatic "
                             f"exposure) must lie in [{MIN_CALIBRATION_EXPOSURE:g}, {MAX_CALIBRATION_EXPOSURE:g}], got "
                             f"{self.calibration_exposure:g} (below, the scans' signal is lost in the sensor's noise "
                             f"and quantisation)")
        drift = p.drift(*self.size)
        if drift > MAX_DRIFT:
            raise LfsimError(f"simulated rig: the mask's rotation ({p.rotation:g} deg) and scale ({p.scale:g}) move it by "
                             f"up to {drift:.2f} macropixels where the outer views cross it at the corners of a "
                             f"{self.size[1]}x{self.size[0]} px light field, more than the {MAX_DRIFT:g} its pinhole "
                             f"calibration can take (the scans credit each pinhole's light to the view nominally under it); a smaller rotation, scale nearer 1 or a "
                             f"smaller size")
        self.spacing = (p.view_shift * (p.views - 1) + 1,) * 2
        C.check_spacing(p.views, p.view_shift, self.spacing)
        self.check_memory()
        one = self._single_valued_view()
        if one is not None:
            H, W = self.size
            n, last = self._smallest_checkable_size()
            smallest = (f"the smallest square size at which every view sees two is {n}x{n}" if n else
                        f"no square size up to {last} gives every view two")
            raise LfsimError(f"simulated rig: a {W}x{H} px light field is too small for the calibration it records: "
                             f"view {one[1]} of pattern {one[0]} sees one mask value over its pixels, and calibration "
                             f"correlates every view's weights with the displayed pattern, which needs two values; "
                             f"{smallest}")

    def working_memory(self, scenes: int = 0, channels: int = 1, training: int = 0) -> float:
        """Bytes a recording of ``scenes`` light fields (``training`` of them scanned through
        pinholes, the rest captured) with ``channels`` channels needs, estimated before anything
        is allocated: the optics' per-ray arrays (:data:`RAY_BYTES` per raw pixel and ray), the
        white target and every scene at raw resolution (float32), and every frame recorded (at
        most float32)."""
        V = self.views
        Hr, Wr = self.raw_shape
        rays = float(V * V * Hr * Wr)
        offsets = len(C.required_offsets(V, self.prototype.view_shift, self.origin, self.spacing, *self.size))
        shots = self.design.shots
        frames = (shots + 1) * offsets + (scenes - training) * shots + training * offsets
        frames += self.dark_frames * (shots + 1 + scenes)   # a dark set per exposure at most
        return rays * (RAY_BYTES + 4.0 * channels * (scenes + 1)) + 4.0 * frames * Hr * Wr * channels

    def describe_cost(self, scenes: int = 0, channels: int = 1, training: int = 0) -> str:
        """The raw sensor and the working memory of a recording, in words."""
        Hr, Wr = self.raw_shape
        return (f"raw sensor {Wr}x{Hr} px ({self.size[1]}x{self.size[0]} px binned {self.prototype.binning}x), "
                f"about {_gib(self.working_memory(scenes, channels, training))} of working memory")

    def check_memory(self, scenes: int = 0, channels: int = 1, training: int = 0) -> None:
        """Refuse a recording whose working memory (:meth:`working_memory`) does not fit."""
        Hr, Wr = self.raw_shape
        V = self.views
        check_memory(self.working_memory(scenes, channels, training),
                     f"simulated rig: recording {f'{scenes} scene(s) and ' if scenes else ''}its calibration at "
                     f"binning {self.prototype.binning} ({self.size[1]}x{self.size[0]} px binned) on {Wr}x{Hr} raw px "
                     f"and {V}x{V} views")

    def _smallest_checkable_size(self) -> tuple[int | None, int]:
        """(the smallest square size at which no view sees a single mask value, or None; the largest
        size tried): up to the design's tile, which a view of that size sees whole."""
        d = self.design
        last = int(max([2] + np.atleast_1d(MAX_SEARCH_SIZE if d.tile is None else d.tile).tolist()))
        trial = copy.copy(self)
        for n in range(2, last + 1):
            trial.size = (n, n)
            if trial._single_valued_view() is None:
                return n, last
        return None, last

    def _single_valued_view(self):
        """The first (pattern, view) whose nominal weights take one value over the light field, or None."""
        V, U, H, W = self.shape
        for name, pat in self.patterns().items():
            w = C.nominal_weights(pat, V, self.prototype.view_shift, self.origin, H, W).reshape(V, U, -1)
            one = np.argwhere(w.max(axis=-1) == w.min(axis=-1))
            if len(one):
                return name, (int(one[0][0]), int(one[0][1]))
        return None

    @property
    def views(self) -> int:
        return self.prototype.views

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return (self.views, self.views) + self.size

    @property
    def raw_shape(self) -> tuple[int, int]:
        b = self.prototype.binning
        return self.size[0] * b, self.size[1] * b

    @property
    def margin(self) -> int:
        return max(self.prototype.margin(*self.size), self.spacing[0])

    @property
    def lcos_origin(self) -> tuple[int, int]:
        """Where the optics place the displayed mask before its misalignment: macropixel
        ``(margin, margin)`` (:meth:`Prototype.optical_image`)."""
        return self.margin, self.margin

    @property
    def origin(self) -> tuple[int, int]:
        """The ``mask.origin`` the rig records: the macropixel the centre view of binned pixel (0, 0)
        crosses, with the prototype's shift to the nearest whole macropixel (as a rig's operator
        finds it from its scans: whole macropixels of shift are the mask's origin, the rest is what
        calibration measures).  The patterns are displayed about it, so the sensor sees the design."""
        return tuple(m + int(np.floor(sh + 0.5)) for m, sh in zip(self.lcos_origin, self.prototype.shift))

    @property
    def mask_size(self) -> tuple[int, int]:
        m = self.margin
        return self.size[0] + 2 * m, self.size[1] + 2 * m

    def pattern_names(self) -> list[str]:
        return [f"mask_{k:02d}" for k in range(self.design.shots)]

    def patterns(self) -> dict:
        """Displayed patterns {name: (Hm, Wm) codes in [0, 1]}, quantised as stored (16-bit)."""
        d = self.design
        Hm, Wm = self.mask_size
        O = self.origin
        out = {}
        for k, name in enumerate(self.pattern_names()):
            if d.tile is None:
                V = self.views
                full = d.mask_tile(k, self.shape)
                off = int(round(d.view_shift * (V - 1) / 2))
                disp = np.full((Hm, Wm), 0.5, np.float32)
                ys = np.arange(Hm) - O[0] + off
                xs = np.arange(Wm) - O[1] + off
                okx = (xs >= 0) & (xs < full.shape[1])
                oky = (ys >= 0) & (ys < full.shape[0])
                disp[np.ix_(oky, okx)] = full[np.ix_(ys[oky], xs[okx])]
            else:
                tile = d.mask_tile(k)
                Ty, Tx = tile.shape
                rows = (np.arange(Hm) - O[0]) % Ty
                cols = (np.arange(Wm) - O[1]) % Tx
                disp = tile[np.ix_(rows, cols)]
            q = 2 ** PATTERN_BITS - 1
            out[name] = (np.round(np.clip(disp, 0, 1) * q) / q).astype(np.float32)
        return out

    def ideal_operator(self, design=None) -> PixelwiseOperator:
        """The design's ideal operator at the rig's light field shape."""
        return self._design(design).build(self.shape)

    def _design(self, design):
        if design is None:
            return self.design

        d = get_design(design) if isinstance(design, str) else design
        if d != self.design:
            raise LfsimError(f"simulated rig was built for design {self.design.label()!r}; make another SimulatedRig "
                             f"for {d.label()!r}")
        return d

    # -- scenes --------------------------------------------------------------------------
    def scene_lightfield(self, scene) -> LightField:
        """Ground truth at raw resolution (V, U, H b, W b, C).

        ``scene`` is a :class:`LightField` (views cropped to the prototype's, views resized to
        the raw size; one at binned size is repeated over each macropixel), a light field EXR
        or folder (imported), or the name of a scene in :mod:`lfsim.render`.
        """
        if isinstance(scene, str) and scene in self._scene_cache:
            return self._scene_cache[scene]
        Hr, Wr = self.raw_shape
        if isinstance(scene, LightField):
            lf = scene
        elif isinstance(scene, str) and (os.path.exists(scene) or os.sep in scene or os.path.splitext(scene)[1]):
            # a path (what exists, or has a folder or an extension; scene names have neither): a
            # missing one is named as such, not as an unknown scene
            lf = load_lightfield(scene, views=self.views if os.path.isdir(scene) else None)
        elif isinstance(scene, str):
            lf = self._render(scene)
        else:
            raise LfsimError(f"simulated rig: cannot use {type(scene).__name__} as a scene")
        if lf.V < self.views or lf.U < self.views:
            raise LfsimError(f"simulated rig: scene has {lf.V}x{lf.U} views, the prototype needs {self.views}x{self.views}")
        if lf.V != self.views or lf.U != self.views:
            lf = lf.crop_views(self.views)
        data = lf.data
        b = self.prototype.binning
        if data.shape[2:4] == self.size and b > 1:
            data = np.repeat(np.repeat(data, b, axis=2), b, axis=3)
        else:
            data = _resize_views(data, Hr, Wr)
        out = LightField(np.clip(data, 0, None), lf.geometry, check=False)
        if isinstance(scene, str):
            if len(self._scene_cache) >= 8:
                self._scene_cache.pop(next(iter(self._scene_cache)))
            self._scene_cache[scene] = out
        return out

    def _render(self, name: str) -> LightField:
        Hr, Wr = self.raw_shape
        opts = {"views": self.views, "size": (Wr, Hr), **self.render_options}
        return render_lightfield(name, **opts)

    def truth(self, scene) -> LightField:
        """The ground truth at binned (light field) resolution."""
        lf = self.scene_lightfield(scene)
        return LightField(bin_lightfield(lf.data, self.prototype.binning), lf.geometry, check=False)

    # -- recording -----------------------------------------------------------------------
    def _rng(self, *key) -> np.random.Generator:
        return np.random.default_rng([self.seed] + [zlib.crc32(str(k).encode()) for k in key])

    def _exposure(self, irr: list) -> float:
        """One exposure for a set of frames, set by the brightest (some scans may be black)."""
        hi = [float(np.percentile(i, 99.9)) for i in irr]
        return self.prototype.auto_exposure(irr[int(np.argmax(hi))])

    def _pinholes(self, a: int, b: int) -> np.ndarray:
        Hm, Wm = self.mask_size
        Py, Px = self.spacing
        return ((np.arange(Hm)[:, None] % Py == a) & (np.arange(Wm)[None, :] % Px == b)).astype(np.float32)

    def _scan(self, lf_raw: np.ndarray, pattern: np.ndarray, folder: str, rng, factor: float = 1.0):
        """Pinhole scans of ``lf_raw`` through ``pattern`` -> (frame entries, frames, exposure)."""
        V, U, H, W = self.shape
        offsets = C.required_offsets(self.views, self.prototype.view_shift, self.origin, self.spacing, H, W)
        irr = {k: self.prototype.optical_image(lf_raw, pattern * self._pinholes(*k), self.lcos_origin) for k in offsets}
        t = self._exposure(list(irr.values())) * factor
        entries, frames = [], {}
        for (a, b), im in irr.items():
            rel = f"{folder}/pin_{a}_{b}{self._ext(im.shape[2])}"
            frames[rel] = self.prototype.record(im, t, rng)
            entries.append({"file": rel, "exposure": t, "offset": [a, b]})
        return entries, frames, t

    def _ext(self, channels: int) -> str:
        return ".exr" if (channels == 3 and self.prototype.file_bits == 16) else ".png"

    def _calibration_part(self, channels: int) -> tuple[dict, dict]:
        """Calibration scans (cached): (calibration section, frames)."""
        if channels in self._cal_cache:
            return self._cal_cache[channels]
        Hr, Wr = self.raw_shape
        white = np.full((self.views, self.views, Hr, Wr, channels), self.white_radiance, np.float32)
        scans, frames = {}, {}
        pats = {**self.patterns(), "open": np.ones(self.mask_size, np.float32)}
        for name, pat in pats.items():
            entries, fr, t = self._scan(white, pat, f"calibration/{name}", self._rng("calibration", name),
                                        self.calibration_exposure)
            scans[name] = entries
            frames.update(fr)
        part = ({"white_radiance": self.white_radiance, "scans": scans}, frames)
        self._cal_cache[channels] = part
        return part

    def record(self, captures: dict | None = None, training: dict | None = None, *, channels: int | None = None,
               progress: bool = False) -> MemoryRecording:
        """Record calibration scans, ``captures`` {name: scene} and ``training`` {name: scene}.

        Returns the in-memory recording (the same reader as a hardware folder)."""
        captures = dict(captures or {})
        training = dict(training or {})
        # before any scene is loaded at raw resolution: as three channels unless told
        self.check_memory(len(captures) + len(training), channels or 3, len(training))
        lfs = {("c", n): self.scene_lightfield(s) for n, s in captures.items()}
        lfs.update({("t", n): self.scene_lightfield(s) for n, s in training.items()})
        chans = {lf.C for lf in lfs.values()}
        if len(chans) > 1:
            raise LfsimError(f"simulated rig: scenes mix 1- and 3-channel light fields ({sorted(chans)})")
        Cc = channels or (chans.pop() if chans else 1)
        p = self.prototype
        Hr, Wr = self.raw_shape
        pats = self.patterns()
        frames = {f"masks/{n}.png": np.round(v * (2 ** PATTERN_BITS - 1)).astype(np.uint16) for n, v in pats.items()}
        cal, cal_frames = self._calibration_part(Cc)
        frames.update(cal_frames)
        spec = {
            "format": "lfsim-rig", "version": 1,
            "sensor": {"width": Wr, "height": Hr, "channels": Cc, "bit_depth": p.file_bits,
                       "white_level": p.white_level, "black_level": p.black_level, "encoding": p.encoding,
                       "gamma": p.gamma},
            "binning": p.binning, "views": p.views,
            "mask": {"size": list(self.mask_size), "origin": list(self.origin), "view_shift": p.view_shift,
                     "pinhole_spacing": list(self.spacing)},
            "patterns": {n: f"masks/{n}.png" for n in pats},
            "design": self.design.to_dict(),
            "calibration": json.loads(json.dumps(cal)),
            "captures": {}, "training": {}, "darks": {},
            "prototype": p.to_dict(),
            "notes": "simulated by lfsim.rig.SimulatedRig",
        }
        truths = {}
        items = list(lfs.items())
        if progress:
            items = progress_bar(items, desc="record", unit="scene", leave=False)
        for (kind, name), lf in items:
            truth_rel = f"truth/{name}.exr"
            truths[truth_rel] = LightField(bin_lightfield(lf.data, p.binning), lf.geometry, check=False)
            if kind == "c":
                rng = self._rng("capture", name)
                irr = [p.optical_image(lf.data, pats[n], self.lcos_origin) for n in self.pattern_names()]
                t = self._exposure(irr)
                shots = []
                for k, (n, im) in enumerate(zip(self.pattern_names(), irr)):
                    rel = f"captures/{name}/shot_{k:02d}{self._ext(Cc)}"
                    frames[rel] = p.record(im, t, rng)
                    shots.append({"file": rel, "exposure": t, "pattern": n})
                spec["captures"][name] = {"shots": shots, "truth": truth_rel}
            else:
                entries, fr, t = self._scan(lf.data, np.ones(self.mask_size, np.float32), f"training/{name}",
                                            self._rng("training", name))
                frames.update(fr)
                spec["training"][name] = {"frames": entries, "truth": truth_rel}
        # dark frames: one set per exposure
        if self.dark_frames:
            exposures = {}
            for frames_list, _ in _frame_lists(spec):
                for f in frames_list:
                    key = f"{f['exposure']:.9g}"
                    name = exposures.setdefault(key, f"dark_{len(exposures):02d}")
                    f["dark"] = name
            for key, name in exposures.items():
                rng = self._rng("dark", name)
                files = []
                for j in range(self.dark_frames):
                    rel = f"darks/{name}/frame_{j:02d}{self._ext(Cc)}"
                    frames[rel] = p.record(np.zeros((Hr, Wr, Cc)), float(key), rng)
                    files.append(rel)
                spec["darks"][name] = {"files": files, "exposure": float(key)}
        for k in ("captures", "training", "darks"):
            if not spec[k]:
                del spec[k]
        return MemoryRecording(spec, frames, truths)

    # -- writing a hardware folder -------------------------------------------------------
    def write_folder(self, folder: str, captures: dict | None = None, training: dict | None = None,
                     progress: bool = False, *, force: bool = False, inputs=(), checked: bool = False) -> MemoryRecording:
        """Record and write a hardware-format rig folder; an existing rig folder is replaced only
        with ``force`` (and nothing else ever is).  With ``checked``, nothing is written unless
        the recording passes what ``lfsim rig check`` reads (:meth:`Recording.check`), and a
        calibration exposure that saturates the scans (:data:`SATURATING_CALIBRATION_EXPOSURE`)
        is refused before anything is recorded."""
        check_output(folder, force=force, inputs=inputs, folder=SPEC_FILE)
        f = self.calibration_exposure
        if checked and f > SATURATING_CALIBRATION_EXPOSURE:
            raise LfsimError(f"simulated rig: {folder} not written, its recording fails the rig check: "
                             f"calibration_exposure {f:g} (a factor on the automatic exposure, which puts the brightest "
                             f"0.1% of the scans' pixels at {EXPOSURE_TARGET:g} of the white level) leaves its "
                             f"calibration frames saturated, that 0.1% at {EXPOSURE_TARGET * f:.3g} times the white "
                             f"level where the check lets 0.01% of a frame's pixels reach it; use a calibration "
                             f"exposure of at most {SATURATING_CALIBRATION_EXPOSURE:g}")
        rec = self.record(captures, training, progress=progress)
        if checked:
            try:
                rec.check(progress=progress)
            except LfsimError as e:
                raise LfsimError(f"simulated rig: {folder} not written, its recording fails the rig check: {e}") from None
        write_recording(rec, folder, force=force, inputs=inputs)
        return rec

    # -- the Rig protocol ----------------------------------------------------------------
    def calibration(self, design=None, channels: int = 1):
        self._design(design)
        return self.record(channels=channels).calibrate()

    def calibrated_operator(self, design=None) -> PixelwiseOperator:
        """The operator measured by simulated pinhole scans of a white target."""
        return self.calibration(design).operator(self.pattern_names())

    def capture(self, design=None, scene=None, operator: str = "calibrated"):
        """A coded capture of ``scene`` with the calibrated (or ideal) operator."""
        self._design(design)
        if scene is None:
            raise LfsimError("simulated rig: capture needs a scene")
        rec = self.record(captures={"scene": scene})
        return rec.capture(scene="scene", operator=operator)

    def training_lightfields(self) -> list[LightField]:
        """The training sources, recorded as shifting-pinhole scans and recovered."""
        if not self.training:
            return []
        names = {f"train_{i:02d}": s for i, s in enumerate(self.training)}
        return self.record(training=names).training_lightfields()


def _frame_lists(spec: dict):
    for name, frames in spec["calibration"]["scans"].items():
        yield frames, name
    for name, cap in spec.get("captures", {}).items():
        yield cap["shots"], name
    for name, t in spec.get("training", {}).items():
        if "frames" in t:
            yield t["frames"], name


def _write_frame(path: str, a: np.ndarray) -> None:
    from PIL import Image

    if path.endswith(".exr"):
        write_image(path, a.astype(np.float32))
        return
    a = np.asarray(a)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    Image.fromarray(a).save(path)


def write_recording(rec: MemoryRecording, folder: str, *, force: bool = False, inputs=()) -> str:
    """Write an in-memory recording as a rig folder (atomically: temporary sibling, rename); an
    existing rig folder (it holds rig.json) is replaced only with ``force``."""

    def fill(tmp):
        for rel, a in rec.frames.items():
            path = os.path.join(tmp, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            _write_frame(path, a)
        for rel, lf in rec.truths.items():
            path = os.path.join(tmp, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            write_lightfield(path, lf)
        with open(os.path.join(tmp, SPEC_FILE), "w") as f:
            json.dump(rec.spec, f, indent=1)

    return write_folder(folder, fill, marker=SPEC_FILE, force=force, inputs=inputs)
