"""OpenEXR light fields and images.

Layout: one part, one layer per view named ``v{v}u{u}`` with channels ``R, G, B`` (or ``Y``
for one channel), float32, ZIP compression; the metadata (shape, geometry, provenance) is a
JSON string in the header attribute ``lfsim``.  Round trips are bit-exact.  Files are
written atomically (a temporary file renamed into place).
"""

from __future__ import annotations

import json
import os
import re
import shutil

import numpy as np

from ..data import regular_file
from ..errors import LfsimError, check_memory, library_said as _library_said
from ..lightfield import Geometry, LightField
from ..output import manifest_kind, write_file

ATTR = "lfsim"
_CH = {1: ("Y",), 3: ("R", "G", "B")}


def _openexr():
    """The OpenEXR module.  Ctrl-C while its extension initialises surfaces as an ImportError
    ("initialization failed") with the interrupt as its context: that is the interrupt."""
    try:
        import OpenEXR
    except ImportError as e:
        if isinstance(e.__context__, KeyboardInterrupt) or isinstance(e.__cause__, KeyboardInterrupt):
            raise KeyboardInterrupt from None
        raise
    return OpenEXR


def _write_channels(path: str, channels: dict, meta: dict, force: bool = False, inputs=()) -> None:
    OpenEXR = _openexr()

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              ATTR: json.dumps(meta)}

    def write(tmp):
        try:
            OpenEXR.File(header, channels).write(tmp)
        except RuntimeError as e:   # OpenEXR's own error for a full disk or a failed write
            free = shutil.disk_usage(os.path.dirname(tmp)).free
            why = "failed to write pixel data" if "pixel data" in str(e) else type(e).__name__
            raise LfsimError(f"{path}: could not be written ({why}; {free / 2**20:.1f} MiB free there); "
                             "nothing was replaced") from None

    write_file(path, write, force=force, inputs=inputs, kind="exr")


#: the name JSON gives each kind of value the ``lfsim`` attribute may decode to
_JSON_KINDS = {list: "list", str: "string", int: "number", float: "number", bool: "boolean", type(None): "null"}


#: the first bytes of files that are images of another kind (named when one is given as an EXR)
_OTHER_IMAGES = ((b"GIF87a", "a GIF image"), (b"GIF89a", "a GIF image"), (b"\x89PNG", "a PNG image"),
                 (b"\xff\xd8\xff", "a JPEG image"), (b"II*\x00", "a TIFF image"), (b"MM\x00*", "a TIFF image"),
                 (b"BM", "a BMP image"), (b"PK\x03\x04", "a zip archive (an npz file?)"))
EXR_MAGIC = b"\x76\x2f\x31\x01"


def _not_exr(path: str) -> None:
    """Refuse a file that is evidently another format, naming it ("a GIF image"), before the
    OpenEXR library fails on it with "Unable to open"."""
    try:
        with open(path, "rb") as f:
            head = f.read(12)
    except OSError:
        return
    if head.startswith(EXR_MAGIC):
        return
    kind = next((k for m, k in _OTHER_IMAGES if head.startswith(m)), None)
    if kind is None and head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        kind = "a WebP image"
    if kind is None and head.lstrip()[:1] in (b"{", b"["):
        name, folder = os.path.basename(path), os.path.dirname(path) or "."
        if manifest_kind(name) and os.path.isdir(folder):
            raise LfsimError(f"{path}: a JSON file, the manifest of the {manifest_kind(name)} {folder}, not an "
                             f"OpenEXR file; give the folder itself (lfsim info {folder})")
        raise LfsimError(f"{path}: a JSON file, not an OpenEXR file (lfsim reads light fields and sensor images as EXR)")
    if kind is not None:
        raise LfsimError(f"{path}: {kind}, not an OpenEXR file (lfsim reads light fields and sensor images as EXR; "
                         f"a folder of PNG, TIFF or JPEG views imports with lfsim import)")


def _library_read(path: str, read):
    """``read()`` (an OpenEXR call on ``path``) with what the library prints caught: a file it
    cannot read is one error naming its reason (:func:`_library_said`)."""
    got, e, said = _library_said(read)
    if e is not None:
        lines = [line.strip().removeprefix(f"{path}: ") for line in said.splitlines() if line.strip()]
        lines = [line for line in lines if not line.startswith("Warning:")] or lines
        why = (f"truncated or damaged: {lines[0][:200]}" if lines
               else str(e).splitlines()[0] if str(e) else type(e).__name__)
        raise LfsimError(f"{path}: not a readable OpenEXR file ({why})")
    return got


def read_header(path: str) -> tuple[dict, tuple[int, int], int]:
    """The decoded ``lfsim`` metadata (a JSON object, ``{}`` when absent), the size ``(H, W)`` and
    the channel count of an EXR file, from its header alone: no pixel is decoded (a small ZIP
    file can decode to gigabytes), so every reader checks the size before the pixels."""
    meta, size, names = _header(path)
    return meta, size, len(names)


def _header(path: str) -> tuple[dict, tuple[int, int], list[str]]:
    """:func:`read_header` with the channels' names (sorted) in place of their count."""
    OpenEXR = _openexr()

    regular_file(path)
    _not_exr(path)
    header = _library_read(path, lambda: OpenEXR.File(path, separate_channels=True, header_only=True).header())
    try:
        (x0, y0), (x1, y1) = (tuple(int(v) for v in c) for c in header["dataWindow"])
        size = (y1 - y0 + 1, x1 - x0 + 1)
        names = sorted(str(getattr(c, "name", c)) for c in header.get("channels", ()))
    except (KeyError, TypeError, ValueError):
        raise LfsimError(f"{path}: not a readable OpenEXR file (no data window in its header)") from None
    if min(size) < 1:
        raise LfsimError(f"{path}: not a readable OpenEXR file (an empty data window, {size[1]}x{size[0]} px)")
    meta = {}
    if ATTR in header:
        try:
            meta = json.loads(header[ATTR])
        except (TypeError, ValueError, RecursionError):
            raise LfsimError(f"{path}: corrupt '{ATTR}' metadata attribute") from None
        if not isinstance(meta, dict):
            raise LfsimError(f"{path}: corrupt '{ATTR}' metadata attribute (a JSON "
                             f"{_JSON_KINDS.get(type(meta), type(meta).__name__)}, not an object)")
    return meta, size, names


def lightfield_files(folder: str, most: int = 16) -> list[str]:
    """The names of the EXR light fields (header ``kind`` "lightfield") among the first ``most``
    ``.exr`` files of ``folder`` (sorted, hidden files left out), judged from their headers alone;
    a file whose header cannot be read is not counted."""
    try:
        names = sorted(f for f in os.listdir(folder) if f.lower().endswith(".exr") and not f.startswith("."))
    except OSError:
        return []
    found = []
    for f in names[:most]:
        try:
            if _header(os.path.join(folder, f))[0].get("kind") == "lightfield":
                found.append(f)
        except LfsimError:
            pass
    return found


def check_size(path: str, size: tuple[int, int], want: tuple[int, int] | None,
               what: tuple[str, str] = ("an image", "the size expected")) -> None:
    """The one size rule of the image readers, applied to a header before any pixel is decoded:
    ``size`` (H, W) must be ``want`` when the caller knows it; ``what`` names the image and whose
    size it must have (``("a shot image", "the operator's sensor")``)."""
    if want is not None and tuple(size) != tuple(want):
        raise LfsimError(f"{path}: {what[0]} of shape {tuple(size)} ({size[1]}x{size[0]} px), where {what[1]} is "
                         f"{want[1]}x{want[0]} px (an image replaced?)")


def _read_channels(path: str, check=None) -> tuple[dict, dict]:
    """The channels and the decoded ``lfsim`` metadata (a JSON object, ``{}`` when absent) of an
    EXR file.  The header is read first (:func:`read_header`): ``check(meta, (H, W), names)`` (the
    channels' names), when given, judges it, and the pixels are decoded only when they fit in
    memory.  The library prints why it could not read a file (on stdout and stderr): that is
    caught and becomes the one error's reason."""
    OpenEXR = _openexr()

    meta, (H, W), names = _header(path)
    nch = len(names)
    if check is not None:
        check(meta, (H, W), names)
    check_memory(2.0 * 4 * H * W * max(nch, 1), f"{path}: reading {nch} channel(s) of {W}x{H} px")

    def read():
        f = OpenEXR.File(path, separate_channels=True)
        return {k: np.asarray(v.pixels) for k, v in f.channels().items()}

    return _library_read(path, read), meta


#: the largest radiance a light field file may hold: float32 carries 3e38, but sums and means overflow
MAX_RADIANCE = 1e15


def check_radiance(data: np.ndarray, where: str) -> None:
    """The rule every light field file obeys, applied by the reader and the writer alike (so
    lfsim never writes what it would refuse to read): finite, at most :data:`MAX_RADIANCE`,
    non-negative up to noise (min >= -0.1 max)."""
    bad = int((~np.isfinite(data)).sum())
    if bad:
        raise LfsimError(f"{where}: the light field holds {bad} NaN/Inf values")
    if data.size and float(np.abs(data).max()) > MAX_RADIANCE:
        raise LfsimError(f"{where}: implausibly large radiance (max {float(np.abs(data).max()):.3g}, more than "
                         f"{MAX_RADIANCE:g}); scale the light field (or the capture it came from) to a sane range")
    if data.size and data.min() < -0.1 * max(float(data.max()), 1e-30):
        raise LfsimError(f"{where}: the light field goes negative (min {float(data.min()):.4g}, max "
                         f"{float(data.max()):.4g}); radiance is >= 0 up to noise")


def write_lightfield(path: str, lf: LightField, extra: dict | None = None, *, force: bool = False,
                     inputs=()) -> None:
    """Write ``lf`` to ``path`` (one layer per view, JSON metadata) under the output rule
    (:mod:`lfsim.output`: an existing file is replaced only with ``force``) and the reader's
    rule (:func:`check_radiance`: nothing is written that :func:`read_lightfield` would refuse)."""
    check_radiance(np.asarray(lf.data), f"{path} (not written)")
    V, U, H, W, C = lf.shape
    names = _CH[C]
    chans = {f"v{v}u{u}.{n}": np.ascontiguousarray(lf.data[v, u, :, :, c])
             for v in range(V) for u in range(U) for c, n in enumerate(names)}
    meta = {"kind": "lightfield", **lf.metadata(), **(extra or {})}
    _write_channels(path, chans, meta, force, inputs)


def _lightfield_shape(path: str, meta: dict, size: tuple[int, int] | None = None, nch: int | None = None
                      ) -> tuple[int, int, int, int, int]:
    """The (V, U, H, W, C) a light field file's metadata states, checked against its header's
    size and channel count (before any pixel is decoded)."""
    if meta.get("kind") != "lightfield" or "shape" not in meta:
        raise LfsimError(f"{path}: not an lfsim light field (no '{ATTR}' metadata with kind=lightfield)")
    shape = meta["shape"]
    if not (isinstance(shape, list) and len(shape) == 5
            and all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in shape)):
        raise LfsimError(f"{path}: metadata shape must be 5 positive integers (V, U, H, W, C), got {str(shape)[:80]}")
    V, U, H, W, C = shape
    if C not in _CH:
        raise LfsimError(f"{path}: metadata says {C} channels, expected 1 or 3")
    if nch is not None and V * U * C != nch:   # before allocating what the metadata claims
        raise LfsimError(f"{path}: metadata says {V}x{U} views of {C} channel(s), the file has {nch} channels")
    geometry = meta.get("geometry")
    if geometry is not None and not isinstance(geometry, dict):
        raise LfsimError(f"{path}: metadata geometry must be an object, got {type(geometry).__name__}")
    if size is not None and tuple(size) != (H, W):  # before decoding what the header holds
        raise LfsimError(f"{path}: metadata says {W}x{H} px views, the file's channels are {size[1]}x{size[0]} px")
    return V, U, H, W, C


def lightfield_grid(path: str) -> tuple[int, int]:
    """The view grid ``(V, U)`` of a light field file, from its header alone (checked as
    :func:`read_lightfield` checks it, no pixel decoded)."""
    meta, size, names = _header(path)
    return _lightfield_shape(path, meta, size, len(names))[:2]


def read_lightfield(path: str) -> LightField:
    """Read a light field written by :func:`write_lightfield`."""
    chans, meta = _read_channels(path, check=lambda m, size, names: _lightfield_shape(path, m, size, len(names)))
    V, U, H, W, C = _lightfield_shape(path, meta)
    geometry = meta.get("geometry")
    sizes = {np.shape(a) for a in chans.values()}
    if sizes != {(H, W)}:  # before allocating what the metadata claims
        raise LfsimError(f"{path}: metadata says {W}x{H} px views, the file's channels are "
                         f"{', '.join(f'{b}x{a}' for a, b in sorted(sizes)[:3])} px")
    data = np.empty((V, U, H, W, C), np.float32)
    for v in range(V):
        for u in range(U):
            for c, n in enumerate(_CH[C]):
                key = f"v{v}u{u}.{n}"
                if key not in chans:
                    raise LfsimError(f"{path}: missing channel {key} (file truncated or not a {V}x{U} light field)")
                px = chans[key]
                if px.shape != (H, W):
                    raise LfsimError(f"{path}: channel {key} is {px.shape}, metadata says {(H, W)}")
                data[v, u, :, :, c] = px
    check_radiance(data, path)
    try:
        geometry = Geometry.from_dict(geometry)
    except (LfsimError, TypeError) as e:
        raise LfsimError(f"{path}: {e}") from None
    return LightField(data, geometry, check=False)


def write_image(path: str, img: np.ndarray, meta: dict | None = None, *, force: bool = False) -> None:
    """Write an (H, W, C) float image (C = 1 or 3) to EXR."""
    img = np.asarray(img, np.float32)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[2] not in _CH:
        raise LfsimError(f"write_image: expected (H, W, 1|3), got shape {img.shape}")
    names = _CH[img.shape[2]]
    _write_channels(path, {n: np.ascontiguousarray(img[..., c]) for c, n in enumerate(names)},
                    {"kind": "image", **(meta or {})}, force)


def read_image(path: str, size: tuple[int, int] | None = None, what: tuple[str, str] = ("an image", "the size expected")
               ) -> tuple[np.ndarray, dict]:
    """Read an EXR image as (H, W, C) float32 and its lfsim metadata (may be empty); ``size``
    (H, W), when the caller knows it (``what``: which image, whose size), is checked from the header
    before any pixel is decoded (:func:`check_size`), as are its channels (:func:`_image_channels`:
    a light field given as an image is named for what it is)."""
    def check(meta, hw, names):
        _image_channels(path, meta, names, what[0])
        check_size(path, hw, size, what)

    chans, meta = _read_channels(path, check=check)
    names = _image_channels(path, meta, sorted(chans), what[0])
    return np.stack([chans[n].astype(np.float32) for n in names], axis=-1), meta


def _image_channels(path: str, meta: dict, names: list[str], what: str = "an image") -> tuple[str, ...]:
    """The channels an image is read from (``R, G, B``, else ``Y``; others, such as alpha, are
    left out).  An image without them is refused with a summary of what it holds: the count, the
    first few names, and a light field (one layer per view, ``v0u0.R``) named as one."""
    for want in (("R", "G", "B"), ("Y",)):
        if all(n in names for n in want):
            return want
    n = len(names)
    shown = ", ".join(names[:4]) + (", ..." if n > 4 else "")
    layers = {x.split(".", 1)[0] for x in names if "." in x}
    if meta.get("kind") == "lightfield" or (layers and all(re.fullmatch(r"v\d+u\d+", x) for x in layers)):
        grid = meta.get("shape") if isinstance(meta.get("shape"), list) else None
        said = grid is not None and len(grid) == 5 and all(isinstance(g, int) for g in grid[:2])
        views = f" of {grid[0]}x{grid[1]} views" if said else f" of {len(layers)} view layers"
        raise LfsimError(f"{path}: a light field{views} ({n} channels: {shown}), not {what}, which holds R, G, B or "
                         f"Y channels; `lfsim info {path}` describes it")
    raise LfsimError(f"{path}: {what} needs R, G, B or Y channels; it holds {n} channel(s)"
                     + (f" ({shown})" if n else ""))
