"""A rig's ``rig.json``, validated: the schema (:mod:`lfsim.rig.schema`), then the checks a
schema cannot state (bins, levels, geometry, names that refer to one another), and the
geometry, sensor levels and names read from it."""

from __future__ import annotations

import os

from ..errors import LfsimError
from ..sensor import FileCoding
from . import calibrate as C
from .schema import SPEC_FILE, validate

#: the flat field's source radiance (calibration.white_radiance, in units of the white level per
#: unit exposure) that the scans' arithmetic carries: beyond, a transmission is 0 or inf
MIN_WHITE, MAX_WHITE = 1e-6, 1e6


class RigSpec:
    """A checked ``rig.json`` (``data``) and what it fixes; errors name ``where``."""

    def __init__(self, data: dict, where: str = SPEC_FILE):
        validate(data, where)
        self.data = data
        self.where = where
        self._check()

    # -- geometry and sensor -------------------------------------------------------------
    @property
    def sensor(self) -> dict:
        return self.data["sensor"]

    @property
    def views(self) -> int:
        return int(self.data["views"])

    @property
    def binning(self) -> int:
        return int(self.data["binning"])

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
    def mask_size(self) -> tuple[int, int]:
        """The displayed patterns' size (Hm, Wm) in macropixels, as rig.json states it."""
        Hm, Wm = self.data["mask"]["size"]
        return Hm, Wm

    @property
    def view_shift(self) -> int:
        return int(self.data["mask"].get("view_shift", 1))

    @property
    def origin(self) -> tuple[int, int]:
        o = self.data["mask"]["origin"]
        return int(o[0]), int(o[1])

    @property
    def spacing(self) -> tuple[int, int]:
        s = self.data["mask"]["pinhole_spacing"]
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
    def coding(self) -> FileCoding:
        """How the files hold DN (:class:`lfsim.sensor.FileCoding`: the one place the simulated
        rig's forward model and the frames' decoding share, and whose rules bound the sensor
        fields -- white level, black level, encoding, gamma, bit depth)."""
        s = self.sensor
        return FileCoding(self.white_level, self.black_level, self.encoding, float(s.get("gamma", 2.2)),
                          int(s["bit_depth"]))

    @property
    def white_radiance(self) -> float:
        return float(self.data["calibration"].get("white_radiance", 1.0))

    # -- names and files -----------------------------------------------------------------
    def capture_names(self) -> list[str]:
        return list(self.data.get("captures", {}))

    def training_names(self) -> list[str]:
        return list(self.data.get("training", {}))

    def pattern_names(self) -> list[str]:
        return list(self.data["patterns"])

    def frame_lists(self):
        """Every list of frame entries, with its place in rig.json: (frames, place)."""
        s = self.data
        for name, frames in s["calibration"]["scans"].items():
            yield frames, f"calibration.scans.{name}"
        for name, cap in s.get("captures", {}).items():
            yield cap["shots"], f"captures.{name}.shots"
        for name, t in s.get("training", {}).items():
            if "frames" in t:
                yield t["frames"], f"training.{name}.frames"

    def referenced_files(self) -> list[str]:
        """Every file rig.json names (relative paths), frames and patterns."""
        s = self.data
        out = list(s["patterns"].values())
        for d in s.get("darks", {}).values():
            out += d["files"]
        for frames, _ in self.frame_lists():
            out += [f["file"] for f in frames]
        for cap in s.get("captures", {}).values():
            if "truth" in cap:
                out.append(cap["truth"])
        return out

    # -- semantic checks -----------------------------------------------------------------
    def _check(self) -> None:
        w = self.where
        s = self.data
        H, W = self.raw_shape
        b = self.binning
        if H % b or W % b:
            raise LfsimError(f"{w}: sensor {W}x{H} is not a whole number of {b}x{b} bins")
        if self.encoding == "linear" and self.white_level > self.code_max:
            raise LfsimError(f"{w}: white level {self.white_level:g} does not fit {self.sensor['bit_depth']}-bit files")
        if self.black_level >= self.white_level:
            raise LfsimError(f"{w}: black level {self.black_level:g} is not below the white level {self.white_level:g}")
        try:
            self.coding
        except LfsimError as e:   # "sensor: gamma must lie in [0.1, 10] ...": the field by name
            raise LfsimError(f"{w}: {e}") from None
        wr = s["calibration"].get("white_radiance", 1.0)
        if isinstance(wr, bool) or not isinstance(wr, (int, float)) or not (MIN_WHITE <= wr <= MAX_WHITE):
            raise LfsimError(f"{w}: calibration.white_radiance (the radiance of the flat field's source, in the "
                             f"white level's units) must be a number in [{MIN_WHITE:g}, {MAX_WHITE:g}], got {wr!r}")
        try:
            C.view_offsets(self.views, self.view_shift)
            C.check_spacing(self.views, self.view_shift, self.spacing)
        except LfsimError as e:
            raise LfsimError(f"{w}: {e}") from None
        Hm, Wm = self.mask_size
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
        lists = [(d["files"], f"darks.{n}.files") for n, d in darks.items()]
        lists += [([f["file"] for f in frames], where) for frames, where in self.frame_lists()]
        for files, where in lists:
            seen: dict = {}
            for i, rel in enumerate(files):
                j = seen.setdefault(os.path.normpath(rel), i)
                if j != i:
                    raise LfsimError(f"{w}: {where}[{j}] and {where}[{i}] name the same file {rel!r}: each entry is a "
                                     f"frame of its own")
        for frames, where in self.frame_lists():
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
