"""Import light fields stored as folders of view images.

Known layouts (detected by :func:`detect_layout`):

``hci``       HCI 4D benchmark: ``input_Cam{k:03d}.png``, ``k = U * row + col``, 0-based.
``lytro``     ``*_{NNN}_{RR}_{CC}.png`` with 1-based row/column (MATLAB LF Toolbox exports).
``stanford``  Stanford gantry ``out_{row}_{col}_{y}_{x}_.png``, 0-based row/column.
``grid``      ``PREFIX{v}_{u}.EXT`` with view row and column, 0- or 1-based (inferred from the
              smallest index): ``lf_V_U.png`` (Lytro Illum ESLF exports), ``TM_VV_UU.png``
              (Illum exports of the Light Field Toolbox), ``img_0_0.png``...

Any other grid goes through a pattern: ``'name-{k:02d}.png'`` (row-major index ``k``) or
``'img_{v}_{u}.png'`` (view row and column); a field is read in the base its format names
(d, x, X, o or b, with an optional zero-padded width: ``{k:x}``, ``{v:03d}``), other formats are
refused.  The grid and the index base are inferred from the file names (grid = largest index -
smallest + 1; base = the smallest index when it is 0 or 1) unless given; missing views are
reported with the option that would fix them.  A grid read from the file names holds at
most ``MAX_GRID`` (64) views a side, as ``--grid`` does.

Integer values (8- and 16-bit PNG and TIFF, 32-bit integer TIFF) are fractions of their type's
full range: 255, 65535, and 2**31 - 1 for the signed 32-bit TIFFs of PIL mode ``I`` (so a 32-bit
file holding 16-bit data comes out dark: convert it to 16-bit first); negative values are
refused.  Float TIFF values are read as stored and must lie in [0, 1].  Values are
display-encoded (sRGB) unless ``srgb=False``, and converted to linear radiance in [0, 1].
An alpha channel is dropped.  ``views=N`` keeps the central N x N views, ``scale=F``
resamples each view by the factor F (area averaging on linear values).
"""

from __future__ import annotations

import glob
import os
import re
import string

import numpy as np

from ..progress import progress_bar
from ..colour import linear_to_srgb, srgb_to_linear  # noqa: F401  (re-exported)
from ..data import regular_file
from ..errors import LfsimError, check_memory
from ..lightfield import MAX_SCALE, Geometry, LightField, central_views, check_resample, resize_image
from ..output import lfsim_folder, manifest_kind

IMAGE_EXT = (".png", ".tif", ".tiff", ".jpg", ".jpeg")
MAX_GRID = 64   # views a side of an imported grid, as for --grid


def single_frame(im, path: str) -> None:
    """Refuse an opened PIL image that holds several frames (a multi-page TIFF, an animated PNG, a
    multi-picture JPEG): an image file is one view or one sensor frame, and reading only its
    first frame would drop the others unseen."""
    n = getattr(im, "n_frames", 1)
    if isinstance(n, int) and n > 1:
        raise LfsimError(f"{path}: holds {n} frames (a multi-frame {im.format or 'image'}); an image file is one view "
                         "or one sensor frame: save each frame as a file of its own")


def read_png(path: str, srgb: bool = True) -> np.ndarray:
    """An image file as float32 (H, W, 3) or (H, W, 1) in [0, 1], linear when ``srgb``; integer
    values are fractions of their type's full range (see the module docstring)."""
    from PIL import Image

    regular_file(path)  # a FIFO or device is refused before it is opened
    try:
        with Image.open(path) as im:
            single_frame(im, path)
            if im.mode in ("P", "PA", "CMYK", "YCbCr", "LAB", "HSV"):   # decode to colour values, not indices
                im = im.convert("RGBA" if im.mode == "PA" or "transparency" in im.info else "RGB")
            a = np.asarray(im)
    except FileNotFoundError:
        raise LfsimError(f"{path}: no such file") from None
    except LfsimError:
        raise
    except Exception as e:
        raise LfsimError(f"{path}: unreadable image ({e})") from None
    if a.dtype == bool:
        x = a.astype(np.float32)
    elif np.issubdtype(a.dtype, np.integer):   # a fraction of the type's full range
        if a.min() < 0:
            raise LfsimError(f"{path}: an integer image must hold values >= 0 (found {int(a.min())}); convert it first")
        x = a.astype(np.float32) / np.float32(np.iinfo(a.dtype).max)
    elif np.issubdtype(a.dtype, np.floating):   # float images (TIFF 'F', ...): values as stored, checked
        x = a.astype(np.float32)
        finite = np.isfinite(x)
        if not finite.all() or x.min() < 0 or x.max() > 1:
            found = x[~finite][0] if not finite.all() else f"[{float(x.min()):.3g}, {float(x.max()):.3g}]"
            raise LfsimError(f"{path}: a float image must hold values in [0, 1] (found {found}); convert it first")
    else:
        raise LfsimError(f"{path}: unsupported pixel type {a.dtype}")
    if x.ndim == 2:
        x = x[..., None]
    if x.shape[-1] in (2, 4):  # drop alpha
        x = x[..., :-1]
    if x.shape[-1] not in (1, 3):
        raise LfsimError(f"{path}: unsupported channel count {x.shape[-1]}")
    return srgb_to_linear(x) if srgb else x


def _files(folder: str) -> list[str]:
    if not os.path.isdir(folder):
        raise LfsimError(f"{folder}: no such folder")
    # hidden files are never views (macOS writes ``._img_0_0.png`` beside ``img_0_0.png``)
    return sorted(f for f in os.listdir(folder) if f.lower().endswith(IMAGE_EXT) and not f.startswith("."))


def _readable_types() -> str:
    return "PNG, TIFF or JPEG files (" + ", ".join(IMAGE_EXT) + ")"


def no_image_files(folder: str) -> LfsimError:
    """The error for a folder holding no view image lfsim reads, naming what it holds instead: a
    folder of GIF (or BMP, WebP, ...) views is a format lfsim does not read, not an empty folder; an
    lfsim capture or rig folder is what it is, not a light field; hidden files (``.v_0_0.png``,
    macOS's ``._v_0_0.png``) are there but never read as views; sub-folders are not views either."""
    manifest = lfsim_folder(folder)
    if manifest is not None:
        return LfsimError(f"{folder}: is an lfsim {manifest_kind(manifest)} (it holds {manifest}), not a light field "
                          "(an EXR light field or a folder of view images)")
    entries = sorted(os.listdir(folder))
    hidden = [f for f in entries if f.startswith(".")]
    hidden_images = [f for f in hidden if f.lower().endswith(IMAGE_EXT)]
    subdirs = [f for f in entries if not f.startswith(".") and os.path.isdir(os.path.join(folder, f))]
    names = [f for f in entries if not f.startswith(".") and f not in subdirs]
    more = " ..." if len(hidden_images) > 1 else ""
    ignored = (f"; its {len(hidden_images)} hidden image file(s) ({hidden_images[0]}{more}) are not read as views: "
               "a name starting with '.' never is" if hidden_images else "")
    exts: dict = {}
    for f in names:
        e = os.path.splitext(f)[1].lower()
        if e:
            exts.setdefault(e, []).append(f)
    if not exts:
        if names:
            held = f"it holds {len(names)} file(s) without a type suffix ({names[0]} ...)"
        elif hidden:
            shown = ", ".join(hidden[:3]) + (" ..." if len(hidden) > 3 else "")
            return LfsimError(f"{folder}: no view images: it holds only hidden files ({len(hidden)}: {shown}), which "
                              "are not read as views (a name starting with '.' never is: macOS writes ._NAME files "
                              "beside the real ones); rename real views without the leading '.'")
        elif subdirs:
            shown = ", ".join(subdirs[:3]) + (" ..." if len(subdirs) > 3 else "")
            return LfsimError(f"{folder}: no view images: it holds only {len(subdirs)} folder(s) ({shown}); give the "
                              f"folder that holds the views")
        else:
            held = "it holds no files"
        return LfsimError(f"{folder}: no view images: {held}; lfsim reads {_readable_types()}{ignored}")
    e, fs = max(exts.items(), key=lambda kv: len(kv[1]))
    return LfsimError(f"{folder}: no view images lfsim reads: it holds {len(fs)} {e} file(s) ({fs[0]}"
                      f"{' ...' if len(fs) > 1 else ''}), a format lfsim does not read as views; convert them to "
                      f"{_readable_types()}{ignored}")


_HCI = re.compile(r"^input_Cam(\d{3})\.png$")
_GRID = re.compile(r"^(.*?[^\d_-]|)[_-]?(\d+)[_-](\d+)\.(png|tiff?|jpe?g)$", re.IGNORECASE)
_LYTRO = re.compile(r"^.*_(\d{3})_(\d{2})_(\d{2})\.png$")
_STANFORD = re.compile(r"^out_(\d+)_(\d+)_.*\.png$")


def _square(n: int, what: str) -> int:
    r = int(round(np.sqrt(n)))
    if r * r != n:
        raise LfsimError(f"{what}: {n} views do not form a square grid; give --grid VxU")
    return r


def _views(pairs, where: str) -> dict:
    """``{view: file}`` from ``(view, file)`` pairs; two files for one view is an error, not a guess."""
    out: dict = {}
    for key, f in pairs:
        if key in out:
            a, b = sorted((out[key], f))
            raise LfsimError(f"{where}: two files for view {key}: {a} and {b}; remove one")
        out[key] = f
    return out


def detect_layout(folder: str) -> tuple[str, dict[tuple[int, int], str]]:
    """Return (format name, {(v, u): filename}) for a known layout, 0-based views."""
    files = _files(folder)
    if not files:
        raise no_image_files(folder)
    hci = [f for f in files if _HCI.match(f)]
    if hci:
        ks = sorted(int(_HCI.match(f).group(1)) for f in hci)
        n = _square(len(ks), folder)
        return "hci", {(k // n, k % n): f"input_Cam{k:03d}.png" for k in ks}
    stan = [f for f in files if _STANFORD.match(f)]
    if stan:
        return "stanford", _views((((int(m.group(1)), int(m.group(2))), f) for f in stan
                                   for m in [_STANFORD.match(f)]), folder)
    ly = [f for f in files if _LYTRO.match(f)]
    if ly:
        return "lytro", _views((((int(m.group(2)) - 1, int(m.group(3)) - 1), f) for f in ly
                                for m in [_LYTRO.match(f)]), folder)
    grid = _grid_layout(files, folder)
    if grid:
        return "grid", grid
    raise LfsimError(f"{folder}: unknown layout ({files[0]} ...); give --pattern, e.g. 'view-{{k:02d}}.png' or "
                     f"'img_{{v}}_{{u}}.png' (the grid and index base are then read from the file names)")


def _complete_grid(items) -> bool:
    """``(v, u, name)`` items that fill a rectangle of views of at least 2x2, each once."""
    vs, us = {v for v, _, _ in items}, {u for _, u, _ in items}
    return len(vs) >= 2 and len(us) >= 2 and len({(v, u) for v, u, _ in items}) == len(items) == len(vs) * len(us)


def _grid_layout(files: list[str], where: str = "folder") -> dict[tuple[int, int], str] | None:
    """``PREFIX{v}_{u}.EXT`` files sharing one prefix and extension, 0- or 1-based: the largest
    such family in ``files`` mapped to 0-based views, or ``None``."""
    fam: dict[tuple[str, str], list] = {}
    for f in files:
        m = _GRID.match(f)
        if m:
            fam.setdefault((m.group(1), m.group(4).lower()), []).append((int(m.group(2)), int(m.group(3)), f))
    if not fam:
        return None
    items = max(fam.values(), key=len)
    # two view sets of the same size, or two complete grids (every view of a rectangle of at least
    # 2x2, whatever their sizes): which one is meant is the user's to say
    tied = sorted(k for k, v in fam.items() if len(v) == len(items) or _complete_grid(v))
    if len(tied) > 1:
        def template(f):   # the family's file names as a --pattern
            m = _GRID.match(f)
            return f"{f[:m.start(2)]}{{v}}{f[m.end(2):m.start(3)]}{{u}}{f[m.end(3):]}"

        named = [f"{template(fam[k][0][2])} ({len(fam[k])})" for k in tied]
        raise LfsimError(f"{where}: {len(tied)} sets of views ({', '.join(named)}); give "
                         f"--pattern with the one to import, e.g. --pattern '{named[0].rsplit(' (', 1)[0]}'")
    base = min(min(v for v, _, _ in items), min(u for _, u, _ in items))
    if base not in (0, 1):
        return None
    return _views((((v - base, u - base), f) for v, u, f in items), where)


#: integer format types a pattern field may use: (base, digits, ``#`` prefix)
_FIELD_TYPES = {"": (10, "0-9", ""), "d": (10, "0-9", ""), "x": (16, "0-9a-f", "0x"), "X": (16, "0-9A-F", "0X"),
                "o": (8, "0-7", "0o"), "b": (2, "01", "0b")}
_FIELD_SPEC = re.compile(r"^(#?)(0?)(\d*)([dxXob]?)$")


def _pattern_regex(pattern: str) -> tuple[re.Pattern, list[str], list[int]]:
    """A regular expression matching the file names of ``pattern``, its field names in order, and
    the base each field is written in (``{k:x}`` hexadecimal, ``{k:03d}`` decimal, ...)."""
    rx, names, bases = "", [], []
    for lit, field, spec, _ in string.Formatter().parse(pattern):
        rx += re.escape(lit)
        if field is None:
            continue
        m = _FIELD_SPEC.match(spec or "")
        if m is None:
            raise LfsimError(f"pattern {pattern!r}: cannot read field {{{field}:{spec[:20]}}} back from file names; "
                             f"use d, x, X, o or b with an optional zero-padded width, e.g. {{{field}:03d}} or "
                             f"{{{field}:x}}")
        alt, zero, width, kind = m.groups()
        if width and int(width) > 32:   # a file name holds at most 255 characters
            raise LfsimError(f"pattern {pattern!r}: field {{{field}:{spec[:20]}}} is {int(width)} characters wide")
        base, digits, prefix = _FIELD_TYPES[kind]
        names.append(field.split(".")[0].split("[")[0])
        bases.append(base)
        rx += (" *" if width and not zero else "") + re.escape(prefix if alt else "") + f"([{digits}]+)"
    return re.compile("^" + rx + "$"), names, bases


def _grid_text(g) -> str:
    return f"{g[0]}x{g[1]}"


def _check_grid(grid, far: str, where: str) -> None:
    """Refuse a grid of more than ``MAX_GRID`` views a side; ``far`` names the file that sets it."""
    if max(grid) > MAX_GRID:
        raise LfsimError(f"{where}: {far} makes a {_grid_text(grid)} view grid, more than {MAX_GRID} views a side; "
                         f"remove the files outside the grid")


def pattern_layout(folder: str, pattern: str, grid: tuple[int, int] | None = None, index_base: int | None = None
                   ) -> dict[tuple[int, int], str]:
    """Map views to files through a format pattern with fields ``k`` or ``v``/``u``.

    ``grid`` and ``index_base`` default to what the file names say: the index base is the
    smallest index when it is 0 or 1, the grid spans the indices found (``max - base + 1``).
    """

    if not isinstance(pattern, str) or not pattern.strip():
        raise LfsimError(f"pattern {pattern!r} is empty; give the views' file names with their index fields, e.g. "
                         f"'view-{{k:02d}}.png' or 'img_{{v}}_{{u}}.png' (or leave --pattern out for a known layout)")
    try:
        parsed = [f for _, f, _, _ in string.Formatter().parse(pattern) if f is not None]
    except ValueError as e:
        raise LfsimError(f"pattern {pattern!r}: not a valid format pattern ({e})") from None
    odd = [f for f in parsed if f not in ("k", "v", "u")]
    if odd:  # an index or attribute ({v[0]}, {v.real}) would be read as plain {v}, or fail
        raise LfsimError(f"pattern {pattern!r} must use plain {{k}} or {{v}} and {{u}} fields (a format such as "
                         f"{{v:02d}} is fine), found {{{odd[0]}}}")
    rx, names, bases = _pattern_regex(pattern)
    fields = set(names)
    try:
        if fields == {"k"}:
            pattern.format(k=0)
        elif fields == {"v", "u"}:
            pattern.format(v=0, u=0)
    except (ValueError, KeyError, IndexError) as e:
        raise LfsimError(f"pattern {pattern!r}: not a valid format pattern ({e})") from None
    if fields not in ({"k"}, {"v", "u"}):
        raise LfsimError(f"pattern {pattern!r} must use {{k}} or both {{v}} and {{u}}, found {sorted(fields) or 'none'}")
    if index_base not in (None, 0, 1):
        raise LfsimError(f"--index-base must be 0 or 1, got {index_base}")
    ext = os.path.splitext(pattern)[1].lower()
    if ext and ext not in IMAGE_EXT:
        raise LfsimError(f"pattern {pattern!r}: {ext} files are not a format lfsim reads as views; use "
                         f"{_readable_types()}")
    files = set(_files(folder))
    # index tuple (in ``names`` order) -> file name; '{v}' also matches a zero-padded 'TM_01_01.png'
    found = _views(((tuple(int(g, b) for g, b in zip(m.groups(), bases)), f)
                    for f in sorted(files) for m in [rx.match(f)] if m), f"{folder}: pattern {pattern!r}")
    if not found:
        hidden = sorted(f for f in os.listdir(folder) if f.startswith(".") and rx.match(f))
        if hidden:   # the pattern names hidden files, which are never views
            raise LfsimError(f"{folder}: pattern {pattern!r} matches only hidden files ({len(hidden)}: {hidden[0]}"
                             f"{' ...' if len(hidden) > 1 else ''}), which are not read as views (a name starting "
                             "with '.' never is); rename the views without the leading '.'")
        if not files:
            raise no_image_files(folder)
        raise LfsimError(f"{folder}: no file matches pattern {pattern!r} (files: {', '.join(sorted(files)[:3])}"
                         f"{' ...' if len(files) > 3 else ''})")
    idx = [dict(zip(names, t)) for t in found]
    lo = min(min(i.values()) for i in idx)
    base = index_base if index_base is not None else (lo if lo in (0, 1) else 1)
    if lo < base:  # files below the index base would be left out without a word
        below = found[min(found, key=min)]
        raise LfsimError(f"{folder}: pattern {pattern!r}: {below} has index {lo}, below --index-base {base}; "
                         f"leave --index-base out (the names say {lo}) or remove the files below it")

    def name(**kw):
        return found.get(tuple(kw[n] for n in names), pattern.format(**kw))

    spans = None
    far = found[max(found, key=max)]
    if fields == {"k"}:
        n = max(i["k"] for i in idx) - base + 1
        if n > MAX_GRID ** 2:
            raise LfsimError(f"{folder}: pattern {pattern!r}: {far} (index {base + n - 1}) makes {n} views, more than "
                             f"a {MAX_GRID}x{MAX_GRID} grid holds; remove the files outside the grid")
        if grid is None:
            side = _square(n, f"{folder}: pattern {pattern!r} indices {base}..{base + n - 1}")
            grid = (side, side)
        V, U = grid
        if V * U < n:   # a smaller grid over a row-major index would scramble the rows
            raise LfsimError(f"{folder}: pattern {pattern!r} finds {n} views (indices {base}..{base + n - 1}) but "
                             f"--grid {_grid_text(grid)} holds {V * U}; leave --grid out, or import every view "
                             f"and crop with --views")
        out = {(v, u): name(k=v * U + u + base) for v in range(V) for u in range(U)}
    else:
        spans = (max(i["v"] for i in idx) - base + 1, max(i["u"] for i in idx) - base + 1)
        if grid is None:
            _check_grid(spans, far, f"{folder}: pattern {pattern!r}")
            grid = spans
        V, U = grid
        if (V < spans[0] or U < spans[1]) and lo == base:  # a smaller grid would keep one corner of the views
            # (names that start above the base are the missing views' case, with its own advice)
            raise LfsimError(f"{folder}: pattern {pattern!r} finds {spans[0]}x{spans[1]} views but --grid "
                             f"{_grid_text(grid)} holds {V}x{U}; leave --grid out, or import every view and crop "
                             f"with --views")
        if V < 1 or U < 1:
            raise LfsimError(f"{folder}: pattern {pattern!r} from index {base} finds no views")
        out = {(v, u): name(v=v + base, u=u + base) for v in range(V) for u in range(U)}
    missing = [f for f in out.values() if f not in files]
    if missing:
        if lo != base and lo in (0, 1):
            hint = f"; the smallest index in the file names is {lo}: give --index-base {lo}"
        elif spans is not None and tuple(grid) != spans and max(spans) <= MAX_GRID:
            hint = f"; the file names span a {_grid_text(spans)} grid: give --grid {_grid_text(spans)} or leave --grid out"
        else:
            hint = ""
        raise LfsimError(f"{folder}: {len(missing)} of {len(out)} views missing for pattern {pattern!r} with a "
                         f"{_grid_text(grid)} grid from index {base} (first: {missing[0]}){hint}")
    return out


def folder_layout(folder: str, fmt: str | None = None, pattern: str | None = None,
                  grid: tuple[int, int] | None = None, index_base: int | None = None
                  ) -> tuple[str, dict[tuple[int, int], str], tuple[int, int]]:
    """``(layout name, {(v, u): filename}, (V, U))`` of a folder of views: a known layout
    (checked against ``fmt`` when given) or ``pattern``; every view of the grid present."""
    if pattern is not None:   # an empty pattern is refused by pattern_layout, not taken as none given
        layout, mapping = "pattern", pattern_layout(folder, pattern, grid, index_base)
    else:
        layout, mapping = detect_layout(folder)
        if fmt and fmt != layout:
            raise LfsimError(f"{folder}: looks like layout {layout!r}, not {fmt!r}")
        if grid is not None or index_base is not None:
            raise LfsimError(f"{folder}: --grid and --index-base go with --pattern (the {layout} layout states its own)")
    V = max(v for v, _ in mapping) + 1
    U = max(u for _, u in mapping) + 1
    _check_grid((V, U), mapping[max(mapping, key=max)], folder)
    missing = [(v, u) for v in range(V) for u in range(U) if (v, u) not in mapping]
    if missing:
        raise LfsimError(f"{folder}: {len(missing)} views missing from the {V}x{U} grid (first {missing[0]})")
    return layout, mapping, (V, U)


_resize = resize_image  # one resampling for imports and LightField.resample


def view_shape(path: str) -> tuple[int, int, int] | None:
    """The (H, W, C) :func:`read_png` would return for an image file, from its header alone (no
    pixel decoded: a small PNG can decode to gigabytes); ``None`` when the header does not read
    (then :func:`read_png` names the problem)."""
    from PIL import Image

    regular_file(path)
    try:
        with Image.open(path) as im:
            W, H = im.size
            mode, bands = im.mode, len(im.getbands())
    except Exception:
        return None
    if mode in ("P", "PA", "CMYK", "YCbCr", "LAB", "HSV"):   # decoded to colour values
        return H, W, 3
    return H, W, bands - 1 if bands in (2, 4) else bands   # alpha dropped


def _check_view_headers(folder: str, names: list[str], scale: float | None) -> None:
    """Every view's header before any view's pixels: one size and channel count for all (the
    error names the view that differs), and the views decoded as float32 must fit in memory,
    twice (read and stacked), plus one decoded view."""
    shapes = [(n, view_shape(os.path.join(folder, n))) for n in names]
    known = [(n, s) for n, s in shapes if s is not None]
    if not known:
        return
    first = known[0][1]
    for n, s in known:
        if s != first:
            raise LfsimError(f"{folder}: view {n} is {s}, others are {first}")
    H, W, C = max(s for _, s in known)
    f = 1.0 if scale is None else float(scale) ** 2  # every view resampled as it is read: up, or down
    view = 4.0 * H * W * max(C, 1)
    check_memory(2 * len(names) * view * f + 2 * view, f"importing {len(names)} views of {W}x{H} px from {folder}")


def import_lightfield(folder: str, views: int | None = None, scale: float | None = None, *,
                      fmt: str | None = None, pattern: str | None = None, grid: tuple[int, int] | None = None,
                      index_base: int | None = None, srgb: bool = True, progress: bool = False,
                      views_asked: str | None = None, views_by: str | None = None) -> LightField:
    """Read a folder of view images as a linear :class:`LightField`.

    Parameters
    ----------
    folder : str
    views : int, optional
        Keep the central ``views x views`` views.
    scale : float, optional
        Resample every view by this factor (0 < scale <= 1 downsamples).
    fmt : {'hci', 'grid', 'lytro', 'stanford'}, optional
        Insist on a layout (default: detect).
    pattern, grid, index_base
        A generic layout, see the module docstring (grid and index base are inferred from
        the file names when not given).
    srgb : bool
        Decode sRGB values to linear radiance (``False``: the files hold linear values).
    views_asked, views_by : str, optional
        For the message of a grid without the central ``views x views`` views
        (:func:`~lfsim.lightfield.central_views`): the option that asked for them when the user
        gave it (``"--views"``), or who reads them by default.
    """
    folder = folder.rstrip("/") or "/"
    layout, mapping, (V, U) = folder_layout(folder, fmt, pattern, grid, index_base)
    v0 = u0 = 0
    nv, nu = V, U
    if views is not None:
        v0, u0 = central_views(V, U, views, folder, views_asked, views_by)
        nv = nu = int(views)
    if scale is not None and not (0 < scale <= MAX_SCALE):
        raise LfsimError(f"--scale must lie in (0, {MAX_SCALE:g}], got {scale}")
    keys = [(v, u) for v in range(v0, v0 + nv) for u in range(u0, u0 + nu)]
    _check_view_headers(folder, [mapping[k] for k in keys], scale)
    it = keys
    if progress:
        it = progress_bar(keys, desc="import", unit="view", leave=False)
    imgs = {}
    shape = None
    for k in it:
        img = read_png(os.path.join(folder, mapping[k]), srgb=srgb)
        if scale is not None and scale != 1:
            check_resample(img.shape[0], img.shape[1], scale, "import")
            img = _resize(img, scale)
        if shape is None:
            shape = img.shape
        elif img.shape != shape:
            raise LfsimError(f"{folder}: view {mapping[k]} is {img.shape}, others are {shape}")
        imgs[k] = img
    data = np.stack([np.stack([imgs[(v, u)] for u in range(u0, u0 + nu)]) for v in range(v0, v0 + nv)])
    geo = Geometry(source={"import": os.path.abspath(folder), "format": layout, "grid": [V, U],
                           "views": [v0, u0, nv, nu], "scale": scale, "srgb_decoded": bool(srgb)})
    return LightField(np.clip(data, 0, None), geo)


def find_lightfield_folders(root: str) -> list[str]:
    """Sub-folders of ``root`` that hold a known layout."""
    out = []
    for d in sorted(glob.glob(os.path.join(root, "*"))):
        if os.path.isdir(d):
            try:
                detect_layout(d)
                out.append(d)
            except LfsimError:
                pass
    return out
