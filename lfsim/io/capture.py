"""Capture folders: sensor images + the operator that produced them + metadata.

A simulated camera and a real rig both produce a :class:`Capture`; nothing downstream can
tell them apart.  On disk a capture is a folder::

    capture/
      shot_00.exr ...     sensor images (H, W, C), radiance units, one file per shot
      operator.npz        weights (S, V, U, H, W), period, name (the forward model used)
      capture.json        design, sensor settings, source, tau, light field shape, ...

The folder is written to a temporary sibling and renamed into place (:func:`lfsim.output.write_folder`),
so an interrupted write never leaves a half-written capture; an existing folder is replaced only
with ``force`` and only when it is a capture folder (it holds ``capture.json``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..data import open_npz, read_json, regular_file
from ..errors import LfsimError
from ..lightfield import Geometry
from ..optics.designs import CATALOGUE, CameraDesign, design_from_dict
from ..optics.match import MATCH_MIN, MAX_TRANSMISSION, correlations, matches_nominal
from ..optics.pixelwise import PixelwiseOperator
from ..output import write_folder
from ..sensor import SensorModel
from .exr import MAX_RADIANCE, read_header, read_image, write_image


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)


def check_manifest(meta: dict, path: str) -> CameraDesign | None:
    """``capture.json`` against the rules its writer follows (one line naming the entry at fault):
    ``shots`` and ``lf_shape`` present (every lfsim capture says them), ``tau`` a finite
    transmission, ``design`` settings that build a design (or a catalogue name), ``geometry`` an
    object the light field geometry reads, ``saturated_fraction`` and ``clipped_black_fraction`` in [0, 1].  Returns the design
    (``None`` when the manifest names none), for :func:`check_design` to hold against the operator."""
    missing = [k for k in ("shots", "lf_shape") if k not in meta]
    if missing:
        raise LfsimError(f"{path}: no {' or '.join(repr(k) for k in missing)} entry (every capture lfsim writes "
                         "has them; not a capture manifest, or one cut short)")
    tau = meta.get("tau")
    if tau is not None and not (_number(tau) and tau > 0):
        raise LfsimError(f"{path}: 'tau' (the mean transmission) must be a finite positive number, got {tau!r}")
    design = meta.get("design")
    if design is not None and not isinstance(design, dict) and not (isinstance(design, str) and design in CATALOGUE):
        raise LfsimError(f"{path}: 'design' must be a design's settings (an object) or a catalogue name "
                         f"({', '.join(CATALOGUE)}), got {str(design)[:40]!r}")
    if isinstance(design, dict):
        sh = design.get("shear")
        if sh is not None and not (_number(sh) and 0 <= sh <= 1):
            raise LfsimError(f"{path}: the design's shear must be a number in [0, 1] (s = d_l / d_a), got {sh!r}")
        try:
            design = design_from_dict(design)
        except (LfsimError, TypeError, ValueError) as e:
            raise LfsimError(f"{path}: its design does not build: {str(e)[:200]}") from None
    elif design is not None:
        design = CATALOGUE[design]
    geometry = meta.get("geometry")
    if geometry is not None:
        if not isinstance(geometry, dict):
            raise LfsimError(f"{path}: 'geometry' must be an object, got {type(geometry).__name__}")
        try:
            Geometry.from_dict(geometry)
        except (LfsimError, TypeError, ValueError) as e:
            raise LfsimError(f"{path}: its geometry does not read: {str(e)[:200]}") from None
    for key in ("saturated_fraction", "clipped_black_fraction"):
        sat = meta.get(key)
        if sat is not None and not (_number(sat) and 0 <= sat <= 1):
            raise LfsimError(f"{path}: '{key}' must be a fraction in [0, 1], got {sat!r}")
    return design


#: the most weights :func:`check_design` rebuilds (2^25, 128 MiB of float32: a 5 x 5 x 1024 x 1024 operator, or
#: 9 x 9 x 512 x 512 with one shot)
MAX_DESIGN_CHECK = 2**25


def check_design(design: CameraDesign | None, meta: dict, op: PixelwiseOperator, path: str) -> None:
    """The manifest's design against the operator stored beside it: as many shots and, built for
    the operator's light field shape, the same weights (within float32 rounding); a catalogue name
    stands for its catalogue settings with the operator's number of shots.

    A rig capture (``source`` "rig") is held to the rule its calibration was accepted by instead
    (:func:`lfsim.optics.match.matches_nominal`): its operator is calibrated, or made from the
    rig's displayed patterns, so each shot must correlate with the design's ideal weights of that
    shot by at least :data:`~lfsim.optics.match.MATCH_MIN` overall and in every view, fit no other
    shot of the design clearly better, and pass on average at most all the light
    (:data:`~lfsim.optics.match.MAX_TRANSMISSION`).  Skipped for operators of more than
    :data:`MAX_DESIGN_CHECK` weights (the rebuild would double the memory loading them takes)."""
    if design is None or op.weights.size > MAX_DESIGN_CHECK:
        return
    w = op.weights
    lie = LfsimError(f"{path}: its design ({design.label()}) does not produce the stored operator "
                     f"({op.name}, {w.shape[0]} shot(s)); the manifest or the operator was replaced")
    if isinstance(meta.get("design"), str) and design.shots != w.shape[0]:
        try:
            design = design.replace(shots=w.shape[0])
        except LfsimError:
            raise lie from None
    if design.shots != w.shape[0]:
        raise lie
    try:
        built = design.build(op.ishape).weights
    except (LfsimError, ValueError, TypeError, OverflowError) as e:
        raise LfsimError(f"{path}: its design ({design.label()}) does not build for the operator's "
                         f"{'x'.join(map(str, op.ishape))} light field: {str(e)[:160]}") from None
    if built.shape != w.shape:
        raise lie
    if meta.get("source") == "rig":
        _check_rig_design(design, built, op, path)
    elif np.abs(built - w).max() > 1e-5 * max(float(w.max()), 1e-30):
        raise lie


def _check_rig_design(design: CameraDesign, built: np.ndarray, op: PixelwiseOperator, path: str) -> None:
    """A rig capture's operator against its design's ideal weights ``built``, by the rule a rig
    calibration is accepted by (:func:`check_design`)."""
    w = op.weights
    S, V, U = w.shape[:3]
    for k in range(S):
        t = float(np.mean(w[k], dtype=np.float64)) * V * U
        if not t <= MAX_TRANSMISSION:
            raise LfsimError(f"{path}: shot {k} of the stored rig operator ({op.name}) has a mean transmission of "
                             f"{t:.4g} (mean weight x views), above {MAX_TRANSMISSION:g}: a mask passes at most all "
                             "the light; the operator was scaled or replaced")
    corrs, per = correlations(w, built)
    for k in range(S):
        ok, better = matches_nominal(float(corrs[k, k]), per[k, k],
                                     {j: float(corrs[k, j]) for j in range(S) if j != k})
        if not ok:
            worst = np.unravel_index(int(np.argmin(per[k, k])), per[k, k].shape)
            hint = (f"; it fits the design's shot {max(better, key=better.get)} better ({max(better.values()):.2f})"
                    if better else "")
            raise LfsimError(f"{path}: its design ({design.label()}) does not match the stored rig operator "
                             f"({op.name}): shot {k} correlates {corrs[k, k]:.2f} with the design's ideal weights "
                             f"(worst view {tuple(int(i) for i in worst)} {per[k, k].min():.2f}), where a rig "
                             f"calibration needs >= {MATCH_MIN}{hint}; the manifest or the operator was replaced")


def check_sensor_images(im: np.ndarray, where: str) -> None:
    """The rule every capture's sensor images obey, in memory and on disk: finite and at most
    :data:`~lfsim.io.exr.MAX_RADIANCE`, the light fields' bound (radiance units; a real rig's raw
    counts, up to ~1e6, are far inside it)."""
    bad = int((~np.isfinite(im)).sum())
    if bad:
        raise LfsimError(f"{where}: sensor images contain {bad} NaN/Inf values")
    if im.size and float(np.abs(im).max()) > MAX_RADIANCE:
        raise LfsimError(f"{where}: implausibly large sensor values (max {float(np.abs(im).max()):.3g}, more than "
                         f"{MAX_RADIANCE:g}); scale the capture to a sane range")


def check_operator_weights(path: str, w, per) -> np.ndarray:
    """An operator read from a file: finite, non-negative, some light per shot, an honest period."""
    w = np.asarray(w)
    if w.ndim != 5 or not np.issubdtype(w.dtype, np.floating):
        raise LfsimError(f"{path}: operator weights must be a real floating-point (S, V, U, H, W) array (lfsim "
                         f"writes float32), got {w.dtype} {w.shape}")
    if not np.isfinite(w).all():
        raise LfsimError(f"{path}: operator weights contain NaN/Inf")
    if w.size and float(np.abs(w).max()) > float(np.finfo(np.float32).max):
        raise LfsimError(f"{path}: operator weights reach {float(np.abs(w).max()):.3g}, beyond float32 (lfsim's "
                         "operators are float32 and transmit at most all the light)")
    w = w.astype(np.float32, copy=False)
    if w.size and w.min() < 0:
        raise LfsimError(f"{path}: operator weights are negative (min {float(w.min()):.4g}); a mask only attenuates")
    shot_light = w.sum(axis=(1, 2, 3, 4))
    if not (shot_light > 0).all():
        raise LfsimError(f"{path}: shot(s) {np.nonzero(shot_light <= 0)[0].tolist()} of the operator let no light through")
    per = np.asarray(per).ravel()
    if per.size != 2 or not np.issubdtype(per.dtype, np.integer) and not (
            np.issubdtype(per.dtype, np.floating) and np.isfinite(per).all() and (per == np.round(per)).all()):
        raise LfsimError(f"{path}: operator period must be two integers, got {str(per.tolist())[:60]}")
    if per[0] >= 0:
        py, px = int(per[0]), int(per[1])
        H, W = w.shape[3:]
        if py < 1 or px < 1 or py > H or px > W:
            raise LfsimError(f"{path}: operator period {py}x{px} does not fit its {H}x{W} sensor")
        tol = 1e-5 * max(float(w.max()), 1e-30)
        if (H > py and np.abs(w[..., py:, :] - w[..., :H - py, :]).max() > tol) or \
                (W > px and np.abs(w[..., :, px:] - w[..., :, :W - px]).max() > tol):
            raise LfsimError(f"{path}: the operator's weights do not repeat with its stated period {py}x{px}")
    return w


def _operator_limit(meta: dict) -> int | None:
    """The most bytes an operator member may inflate to for the capture the manifest describes
    (``shots`` x the light field's V*U*H*W weights of 8 bytes each); ``None`` when
    the manifest does not say (its own checks then name what is wrong)."""
    shots, shape = meta.get("shots"), meta.get("lf_shape")
    ok = lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0  # noqa: E731
    if not (ok(shots) and isinstance(shape, list) and len(shape) in (4, 5) and all(ok(v) for v in shape)):
        return None
    return shots * int(np.prod(shape[:4], dtype=object)) * 8


@dataclass
class Capture:
    """Sensor images (S, H, W, C) and their forward model."""

    images: np.ndarray
    operator: PixelwiseOperator
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        im = np.asarray(self.images, np.float32)
        if im.ndim == 3:
            im = im[None]
        if im.ndim != 4:
            raise LfsimError(f"capture: images must be (S, H, W, C), got shape {im.shape}")
        if im.shape[:3] != self.operator.oshape:
            raise LfsimError(f"capture: images {im.shape[:3]} do not match the operator's output {self.operator.oshape}")
        check_sensor_images(im, "capture")
        self.images = im

    @property
    def lf_shape(self) -> tuple[int, int, int, int, int]:
        return tuple(self.operator.ishape) + (self.images.shape[-1],)  # type: ignore[return-value]

    def stats(self) -> dict:
        im = self.images
        return {"shots": int(im.shape[0]), "size": [int(im.shape[2]), int(im.shape[1])], "channels": int(im.shape[3]),
                "min": float(im.min()), "mean": float(im.mean()), "max": float(im.max()), "tau": self.operator.tau()}

    def save(self, folder: str, *, force: bool = False, inputs=()) -> str:
        """Write the capture folder; an existing capture folder is replaced only with ``force``."""
        op = self.operator
        meta = {**self.meta, "shots": int(self.images.shape[0]), "lf_shape": list(self.lf_shape),
                "tau": op.tau(), "operator": op.name}

        def fill(tmp):
            for s in range(self.images.shape[0]):
                write_image(os.path.join(tmp, f"shot_{s:02d}.exr"), self.images[s], {"shot": s})
            with open(os.path.join(tmp, "operator.npz"), "wb") as f:
                np.savez_compressed(f, weights=op.weights, period=np.array(op.period if op.period else [-1, -1]),
                                    name=np.array(op.name))
            with open(os.path.join(tmp, "capture.json"), "w") as f:
                json.dump(meta, f, indent=2)

        return write_folder(folder, fill, marker="capture.json", force=force, inputs=inputs)

    @classmethod
    def load(cls, folder: str) -> "Capture":
        if os.path.isfile(folder):
            kind = None
            if folder.lower().endswith(".exr"):
                try:
                    kind = read_header(folder)[0].get("kind")
                except LfsimError:
                    pass
            if kind == "lightfield":
                raise LfsimError(f"{folder}: a light field EXR, not a capture folder; make a capture of it with "
                                 f"lfsim capture {folder} -o FOLDER (or score a method on it with lfsim evaluate)")
            raise LfsimError(f"{folder}: a file, not a capture folder (the folder lfsim capture writes: capture.json, "
                             "operator.npz and the shot images)")
        if not os.path.isdir(folder):
            raise LfsimError(f"{folder}: no such capture folder")
        try:
            os.listdir(folder)
        except PermissionError:
            raise LfsimError(f"{folder}: permission denied (the capture folder cannot be read)") from None
        jpath = os.path.join(folder, "capture.json")
        opath = os.path.join(folder, "operator.npz")
        for p in (jpath, opath):
            if not os.path.exists(p):
                raise LfsimError(f"{folder}: not a capture folder (missing {os.path.basename(p)})")
            regular_file(p)
        meta = read_json(jpath)
        design = check_manifest(meta, jpath)
        try:
            z = open_npz(opath, "operator", limit=_operator_limit(meta),
                         limit_from=f"as capture.json's shots {meta.get('shots')!r} and lf_shape "
                                    f"{meta.get('lf_shape')!r} say; if those are wrong, capture.json is at fault")
            w, per, name = z["weights"], z["period"], str(z["name"])
            if len(name) > 200 or not name.isprintable():
                raise LfsimError(f"{opath}: the operator's name {name[:40]!r} is not a printable name of at most 200 "
                                 "characters")
        except LfsimError:
            raise
        except Exception as e:
            raise LfsimError(f"{opath}: unreadable operator ({e})") from None
        w = check_operator_weights(opath, w, per)
        try:   # the operator's own rules (the shot bound among them), naming the file
            op = PixelwiseOperator(w, None if per[0] < 0 else tuple(int(p) for p in per), name)
        except LfsimError as e:
            raise LfsimError(f"{opath}: {e}") from None
        tau = meta.get("tau")
        if tau is not None and abs(float(tau) - op.tau()) > 1e-4 * max(abs(op.tau()), 1e-30):
            raise LfsimError(f"{folder}: capture.json's tau {float(tau):.6g} does not match the operator's mean "
                             f"transmission {op.tau():.6g} (the operator or the manifest was replaced)")
        sensor = meta.get("sensor")
        if sensor is not None:
            known = {f.name for f in dataclasses.fields(SensorModel)}
            if not isinstance(sensor, dict):
                raise LfsimError(f"{jpath}: 'sensor' must be an object, got {type(sensor).__name__}")
            try:
                sensor = SensorModel(**{k: v for k, v in sensor.items() if k in known})
            except LfsimError as e:
                raise LfsimError(f"{jpath}: {e}") from None
        shots = meta.get("shots", w.shape[0])
        if not (isinstance(shots, int) and not isinstance(shots, bool) and shots == w.shape[0]):
            raise LfsimError(f"{jpath}: 'shots' is {shots!r}, the operator has {w.shape[0]} shot(s)")
        shot_images = []
        for s in range(shots):
            path = os.path.join(folder, f"shot_{s:02d}.exr")
            img = read_image(path, size=tuple(op.oshape[1:]), what=("a shot image", "the operator's sensor"))[0]
            if img.ndim != 3 or img.shape[:2] != tuple(op.oshape[1:]) or (
                    shot_images and img.shape != shot_images[0].shape):
                want = f"{op.oshape[2]}x{op.oshape[1]} px" + (
                    f" with {shot_images[0].shape[-1]} channel(s), as shot_00.exr" if shot_images else "")
                raise LfsimError(f"{path}: a shot image of shape {img.shape}, where the operator's sensor is {want} "
                                 "(a shot image replaced?)")
            shot_images.append(img)
        im = np.stack(shot_images)
        said = meta.get("lf_shape")
        if isinstance(said, list) and len(said) == 5 and said[:4] == list(op.ishape) and said[4] != im.shape[-1]:
            raise LfsimError(f"{folder}: the shot images have {im.shape[-1]} channel(s), capture.json's lf_shape "
                             f"says {said[4]!r} (a shot image replaced?)")
        if said is not None and (not isinstance(said, list) or said[:4] != list(op.ishape)
                                 or (len(said) == 5 and said[4] != im.shape[-1]) or len(said) not in (4, 5)):
            raise LfsimError(f"{jpath}: 'lf_shape' {str(said)[:80]} does not match the operator's light field "
                             f"{list(op.ishape) + [im.shape[-1]]}")
        check_sensor_images(im, folder)
        if im.size and im.min() < -0.1 * max(float(np.abs(im).max()), 1e-30):
            raise LfsimError(f"{folder}: sensor images go negative (min {float(im.min()):.4g}, max {float(im.max()):.4g}); "
                             "radiance is >= 0 up to noise")
        if sensor is not None:   # the rule the sensor recorded by, where the optics vary over the pixels
            flat = op.weights.sum(axis=(1, 2), dtype=np.float64)  # the image of a uniform light field
            if float(np.ptp(flat)) > 1e-6 * float(flat.max(initial=0.0)):
                try:
                    sensor.check_signal(None, im, white=1.0 / sensor.exposure)
                except LfsimError as e:
                    raise LfsimError(f"{folder}: {e}") from None
        check_design(design, meta, op, jpath)
        return cls(im, op, meta)
