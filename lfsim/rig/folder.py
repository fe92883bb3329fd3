"""Hardware rig folders: what a prototype recorded, read behind the :class:`~lfsim.rig.Rig` protocol.

The format is described in :file:`FORMAT.md` and :file:`folder.schema.json` (next to this
module).  :class:`Recording` is one recording: its validated ``rig.json``
(:class:`~lfsim.rig.spec.RigSpec`), its frames decoded (:class:`~lfsim.rig.frames.FrameDecoder`),
its displayed patterns (:class:`~lfsim.rig.patterns.Patterns`) and its calibration
(:class:`~lfsim.rig.calibrate.Calibrator`), and from them its captures, ground truth and
training light fields.  :class:`FolderRig` reads files from a folder, :class:`MemoryRecording`
arrays from memory (the simulated rig uses it, so both go through the same code).  Nothing here
writes into a rig folder, and a rig folder is a sandbox: every path its ``rig.json`` names is
relative and resolves inside the folder (no absolute path, no ``..``, no symbolic link out;
checked without probing what lies outside), and only regular files are opened.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import LfsimError
from ..io.capture import Capture
from ..lightfield import Geometry, LightField
from ..optics.pixelwise import PixelwiseOperator
from . import calibrate as C
from ..sensor import FileCoding, SensorModel
from .frames import FrameDecoder, read_frame_file
from .patterns import Patterns
from .spec import SPEC_FILE, RigSpec
from ..io import import_lightfield, read_lightfield
from ..data import read_json, regular_file
from ..output import plain_name
from ..optics.designs import design_from_dict


class Recording:
    """One recording: its ``rig.json`` (``spec``, checked as ``rig_spec``), frame ``decoder``,
    ``patterns`` and ``calibrator``, and the captures, truth and training read through them.

    Subclasses provide the storage: ``_load(rel, size=None) -> (codes (H, W, C), bit_depth or None)``
    (``size`` (H, W), when known, checked from the file's header before its pixels are decoded),
    ``_truth(rel)``, and optionally ``_describe``, ``_import`` and ``_base_dir``.
    """

    where = "rig"

    def __init__(self, spec: dict, where: str = SPEC_FILE):
        self.rig_spec = RigSpec(spec, where)
        self.spec = spec
        self.decoder = FrameDecoder(self.rig_spec, self._load, self._describe)
        self.patterns = Patterns(self.rig_spec, self._load, self._describe, self.where)
        self.calibrator = C.Calibrator(self.rig_spec, self.decoder, self.patterns)
        self._calibration: C.Calibration | None = None
        self._declared = None
        if spec.get("design") is not None:  # an lfsim design description must be one lfsim can build
            try:
                self._declared = design_from_dict(spec["design"])
            except (LfsimError, TypeError, ValueError) as e:
                raise LfsimError(f"{where}: design: {e}") from None
        self._design_patterns: list[str] | None = None

    # -- what rig.json says --------------------------------------------------------------
    @property
    def sensor(self) -> dict:
        return self.rig_spec.sensor

    @property
    def binning(self) -> int:
        return self.rig_spec.binning

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """Light field shape (V, U, H, W) at binned resolution."""
        return self.rig_spec.shape

    @property
    def coding(self) -> FileCoding:
        """How this rig's files hold DN (:class:`lfsim.sensor.FileCoding`)."""
        return self.decoder.coding

    def capture_names(self) -> list[str]:
        return self.rig_spec.capture_names()

    def training_names(self) -> list[str]:
        return self.rig_spec.training_names()

    def pattern_names(self) -> list[str]:
        return self.rig_spec.pattern_names()

    def design_patterns(self) -> list[str] | None:
        """The displayed patterns that realise the design ``rig.json`` declares, shot by shot
        (None when it declares none); a declared design that the displayed patterns do not
        realise is refused, naming the design and the closest pattern (:meth:`Patterns.realising`)."""
        if self._declared is not None and self._design_patterns is None:
            self._design_patterns = self.patterns.realising(self._declared, f"{SPEC_FILE}'s design")
        return self._design_patterns

    # -- storage -------------------------------------------------------------------------
    def _load(self, rel: str, size=None) -> tuple[np.ndarray, int | None]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _describe(self, rel: str) -> str:
        return rel

    def _truth(self, rel: str) -> LightField:  # pragma: no cover - abstract
        raise NotImplementedError

    def _import(self, name: str, t: dict) -> LightField:
        path = t["lightfield"]
        if not os.path.isabs(path):
            path = os.path.join(self._base_dir(), path)
        if os.path.isdir(path):
            lf = import_lightfield(path, views=self.rig_spec.views, scale=t.get("scale"), srgb=t.get("srgb", True))
        else:
            lf = read_lightfield(path)
            if lf.V != self.rig_spec.views:
                lf = lf.crop_views(self.rig_spec.views)
            if t.get("scale") is not None and t["scale"] != 1:  # the same resampling as an imported folder
                lf = lf.resample(float(t["scale"]))
        return lf

    def _base_dir(self) -> str:
        return os.getcwd()

    # -- forward models ------------------------------------------------------------------
    def calibrate(self, progress: bool = False) -> C.Calibration:
        """Calibrate every scanned pattern (cached), unless a saved calibration is in use."""
        if self._calibration is None:
            self._calibration = self.calibrator.calibrate(self.where, progress)
        return self._calibration

    def use_calibration(self, cal: C.Calibration) -> None:
        """Use a saved calibration instead of calibrating from this folder's scans."""
        self.calibrator.check(cal)
        self._calibration = cal

    def calibrated_operator(self, design=None, patterns: list[str] | str | None = None) -> PixelwiseOperator:
        """The calibrated forward model of ``design``'s shots (the folder's patterns that realise
        it), of the named ``patterns``, or of every calibrated pattern."""
        cal = self.calibrate()
        if design is not None:
            patterns = self.patterns.realising(design)
        if patterns is None:
            patterns = [p for p in self.pattern_names() if p in cal.weights]
        return cal.operator(patterns)

    def ideal_operator(self, patterns: list[str] | str | None = None) -> PixelwiseOperator:
        """The nominal (ideal) operator of the displayed ``patterns`` (default: all)."""
        return self.patterns.ideal_operator(patterns)

    # -- captures ------------------------------------------------------------------------
    def capture(self, design=None, scene: str | None = None, operator: str = "calibrated") -> Capture:
        """Recorded capture ``scene`` (a name in rig.json; the only one when not given) with the
        calibrated (or ``operator='ideal'``) forward model; with ``design``, only a capture whose
        shots show that design's patterns qualifies."""
        caps = self.spec.get("captures", {})
        if not caps:
            raise LfsimError(f"{self.where}: no captures recorded")
        if design is not None:
            pats = self.patterns.realising(design)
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
            img, sat = self.decoder.binned(sh)
            self._check_lit_shot(name, sh, img)
            imgs.append(img)
            sats.append(sat)
        patterns = [sh["pattern"] for sh in shots]
        if operator == "calibrated":
            op = self.calibrated_operator(patterns=patterns)
        elif operator == "ideal":
            op = self.ideal_operator(patterns)
        else:
            raise LfsimError(f"operator must be 'calibrated' or 'ideal', got {operator!r}")
        flat = op.weights.sum(axis=(1, 2), dtype=np.float64)  # each shot's image of a uniform light field
        for k, (sh, sat) in enumerate(zip(shots, sats)):
            if float(np.ptp(flat[k])) > 1e-6 * float(flat[k].max(initial=0.0)):
                self._check_signal_shot(name, sh, sat)
        # the declared design goes with a capture only where its shots are that design's: the
        # capture folder's design is held against its operator (lfsim.io.capture.check_design)
        realised = self.design_patterns() == patterns
        meta = {"source": "rig", "rig": self.where, "capture": name, "patterns": patterns, "forward_model": operator,
                "exposure": [float(sh["exposure"]) for sh in shots], "saturated_pixels": sats,
                "binning": self.binning, "design": self.spec["design"] if realised else None}
        return Capture(np.stack(imgs), op, meta)

    def _check_lit_shot(self, name: str, shot: dict, img: np.ndarray) -> None:
        """Refuse a capture shot that holds no light: its brightest pixels (the top 1 %) rise less
        than :data:`~lfsim.rig.calibrate.NEARLY_BLACK` of the sensor's range above its dark
        reference (:meth:`FrameDecoder.lit_level`), the rule unlit pinhole scans are held to, taken
        against the sensor's range since a shot has no set of its own to go by.  An unlit shot
        (lens capped, the light off, the wrong file) passed as a capture of a black scene, and its
        reconstruction failed later on values it could not explain."""
        level = self.decoder.lit_level(shot, img)
        if not level >= C.NEARLY_BLACK:
            raise LfsimError(f"capture {name!r}: {self._describe(shot['file'])} is unlit: its brightest pixels (the "
                             f"top 1%) rise {max(level, 0.0):.2%} of the sensor's range above its dark reference, a lit "
                             f"shot {C.NEARLY_BLACK:.0%} or more; recapture it (lens capped, light off, or the wrong "
                             f"file?)")

    def _check_signal_shot(self, name: str, shot: dict, saturated: int) -> None:
        """Refuse a capture shot that records nothing, by the rule ``lfsim capture`` holds a
        sensor to (:meth:`lfsim.sensor.SensorModel.check_signal`): every pixel at one level where
        the optics vary over them, above all every pixel at the top code (saturated: the
        exposure too high).  Such a shot passed the rig check and was written as a capture."""
        s = self.rig_spec
        dn = self.decoder.linear_dn(self.decoder.codes(shot["file"]))
        top = saturated >= dn.size                    # every pixel at the white level: a sensor that clips
        white = int(s.white_level) + 1
        bits = None if top or white & (white - 1) else white.bit_length() - 1   # the ADC's, where it has 2^bits levels
        try:
            SensorModel(saturate=True, bits=bits).check_signal(None, dn)
        except LfsimError as e:
            raise LfsimError(f"capture {name!r}: {self._describe(shot['file'])}: {e}") from None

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

    # -- the whole recording -------------------------------------------------------------
    def check(self, progress: bool = False):
        """Read everything, as ``lfsim rig check`` does: the calibration, every capture with its
        ground truth, every training light field.  Returns (calibration, [(name, capture, truth or
        None)], [(name, light field)])."""
        self.design_patterns()
        cal = self.calibrate(progress)
        caps = []
        for n in self.capture_names():
            cap = self.capture(scene=n)
            caps.append((n, cap, self.truth_of(cap)))
        return cal, caps, list(zip(self.training_names(), self.training_lightfields()))

    # -- training ------------------------------------------------------------------------
    def training_lightfields(self, names: list[str] | None = None) -> list[LightField]:
        """Training light fields: pinhole scans divided by the flat field, or imported ones."""
        s = self.rig_spec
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
            sc = self.calibrator.scans(t["frames"], what, check_saturation=False)
            ray = C.assemble(sc, s.views, s.view_shift, s.origin, s.spacing)
            floor = 0.02 * float(np.median(flat))
            ok = flat > floor
            data = np.where(ok[..., None], ray / np.maximum(flat, floor)[..., None], 0.0)
            geo = Geometry(source={"rig": self.where, "training": name, "method": "shifting-pinhole scans / flat field",
                                   "unlit_rays": int((~ok).sum())})
            out.append(LightField(np.clip(data, 0, None), geo))
        return out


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
        rels = self.rig_spec.referenced_files()
        rels += [t["lightfield"] for t in self.spec.get("training", {}).values() if "lightfield" in t]
        for r in rels:
            self._inside(r)  # every path first: nothing outside is looked at
        missing = [r for r in rels if not os.path.exists(os.path.join(self.folder, r))]
        if missing:
            raise LfsimError(f"{folder}: {len(missing)} file(s) named in {SPEC_FILE} do not exist (first: {missing[0]})")
        seen: dict = {}
        for r in self.rig_spec.referenced_files():
            regular_file(os.path.join(self.folder, r), os.path.join(self.where, r))
            st = os.stat(os.path.join(self.folder, r))  # a link or hard link to another entry's file is that file
            other = seen.setdefault((st.st_dev, st.st_ino), r)
            if other != r and os.path.normpath(other) != os.path.normpath(r):
                raise LfsimError(f"{folder}: {r} is the same file as {other} (a link): each frame named in "
                                 f"{SPEC_FILE} must be a recording of its own")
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

    def _load(self, rel: str, size=None):
        return read_frame_file(self._inside(rel), size)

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

    def _load(self, rel: str, size=None):  # in memory: nothing to decode, the shape is checked by the caller
        if rel not in self.frames:
            raise LfsimError(f"{self.where}: no frame {rel}")
        a = np.asarray(self.frames[rel])
        bits = {np.dtype(np.uint8): 8, np.dtype(np.uint16): 16}.get(a.dtype)
        a = a.astype(np.float64)
        return (a[..., None] if a.ndim == 2 else a), bits

    def _truth(self, rel: str) -> LightField:
        return self.truths[rel]
