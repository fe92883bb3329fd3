"""A rig's displayed mask patterns: read from their files as codes in [0, 1], their nominal
(ideal) per-ray weights and operator, and which of them realise a camera design."""

from __future__ import annotations

import hashlib
from typing import Callable

import numpy as np

from ..errors import LfsimError
from ..optics import get_design
from ..optics.pixelwise import PixelwiseOperator
from . import calibrate as C
from .spec import SPEC_FILE, RigSpec


def digest(a: np.ndarray) -> str:
    """A short hash of a pattern's codes (what a saved calibration records of it)."""
    return hashlib.sha1(np.ascontiguousarray(a, np.float32).tobytes()).hexdigest()[:16]


class Patterns:
    """The patterns ``spec`` names (and ``'open'``, the all-open mask), read once each.

    ``load`` and ``describe`` read and name a file as for :class:`~lfsim.rig.frames.FrameDecoder`;
    ``where`` names the recording in errors.
    """

    def __init__(self, spec: RigSpec, load: Callable[[str], tuple[np.ndarray, int | None]],
                 describe: Callable[[str], str], where: str):
        self.spec = spec
        self.load = load
        self.describe = describe
        self.where = where
        self._cache: dict = {}

    def names(self) -> list[str]:
        return self.spec.pattern_names()

    def pattern(self, name: str) -> np.ndarray:
        """Displayed pattern ``name`` (Hm, Wm) of codes in [0, 1]."""
        if name in self._cache:
            return self._cache[name]
        Hm, Wm = self.spec.mask_size
        if name == "open":
            p = np.ones((Hm, Wm), np.float32)
        else:
            if name not in self.spec.data["patterns"]:
                raise LfsimError(f"unknown pattern {name!r}; {SPEC_FILE} has {', '.join(self.names())}")
            rel = self.spec.data["patterns"][name]
            a, bits = self.load(rel)
            if a.shape[:2] != (Hm, Wm):
                raise LfsimError(f"pattern {name!r} ({self.describe(rel)}) is {a.shape[1]}x{a.shape[0]} macropixels, "
                                 f"{SPEC_FILE} mask.size says {Wm}x{Hm}")
            if a.shape[2] != 1:
                a = a.mean(axis=2, keepdims=True)
            p = a[..., 0] / (2 ** bits - 1) if bits else a[..., 0]
            if p.min() < 0 or p.max() > 1:
                raise LfsimError(f"pattern {name!r} ({self.describe(rel)}): EXR values must lie in [0, 1], "
                                 f"found [{p.min():g}, {p.max():g}]")
            p = p.astype(np.float32)
        self._cache[name] = p
        return p

    def digest(self, name: str) -> str:
        return digest(self.pattern(name))

    def ideal_weights(self, name: str) -> np.ndarray:
        """The nominal weights (V, U, H, W) of pattern ``name``."""
        s = self.spec
        V, U, H, W = s.shape
        return C.nominal_weights(self.pattern(name), s.views, s.view_shift, s.origin, H, W)

    def ideal_operator(self, patterns: list[str] | str | None = None) -> PixelwiseOperator:
        """The nominal (ideal) operator of the displayed patterns: perfect alignment, no
        vignetting, no blur, linear LCoS."""
        if patterns is None:
            patterns = self.names()
        if isinstance(patterns, str):
            patterns = [patterns]
        w = np.stack([self.ideal_weights(p) for p in patterns])
        return PixelwiseOperator(w, None, "ideal " + "+".join(patterns))

    def realising(self, design, what: str = "design") -> list[str]:
        """The patterns that realise ``design``'s shots (its nominal operator must match, within
        1e-3 of a weight); a shot no displayed pattern realises is refused, naming the design
        (``what`` says whose) and the displayed pattern closest to it."""
        if isinstance(design, str):
            design = get_design(design)
        V, U = self.spec.shape[:2]
        try:
            ideal = design.build(self.spec.shape).weights
        except (LfsimError, ValueError, TypeError, OverflowError) as e:
            raise LfsimError(f"{self.where}: {what} {design.label()!r} does not build for the rig's "
                             f"{'x'.join(map(str, self.spec.shape))} light field: {str(e)[:160]}") from None
        out = []
        for k in range(ideal.shape[0]):
            diff = {p: float(np.abs(self.ideal_weights(p) - ideal[k]).max()) for p in self.names()}
            hit = [p for p, d in diff.items() if d <= 1e-3]
            if not hit:
                near = min(diff, key=diff.get) if diff else None
                closest = "" if near is None else (
                    f"; the closest, pattern {near!r} ({self.describe(self.spec.data['patterns'][near])}), differs "
                    f"from it by up to {diff[near] * V * U:.3g} in code values")
                raise LfsimError(f"{self.where}: no displayed pattern realises shot {k} of {what} "
                                 f"{design.label()!r}{closest}; the design or the pattern files are not what the rig "
                                 "displays")
            out.append(hit[0])
        return out
