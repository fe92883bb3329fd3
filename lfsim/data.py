"""Where the real light fields of other groups live (never copied into the repository).

``LFSIM_SHARED_LIGHTFIELDS`` names the folder; otherwise ``../shared/data/lightfields`` beside
a checkout of the repository is used.  :func:`shared_lightfields_dir` returns ``None`` when
neither exists, and everything that needs real data then says so (or renders instead); a
variable naming a file is refused, not taken as no data.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

from ._paths import cache_root
from .errors import LfsimError, _gib, check_memory

_REPO = Path(__file__).resolve().parent.parent

#: the real light fields the demo, tests and studies know: folder name -> what, where it comes
#: from (the download is the user's), licence, what uses it.  Folders keep their original
#: file layouts (8-bit sRGB PNG views); ``lfsim import`` reads each of them as it is.
DATASETS = {
    "hci-antinous": {
        "views": (9, 9),
        "what": "HCI 4D Light Field Benchmark, scene 'antinous' (rendered, 9x9 views of 512x512, "
                "input_CamXXX.png + gt_disp_lowres.pfm)",
        "source": "https://lightfield-analysis.uni-konstanz.de/ (Honauer et al., ACCV 2016)",
        "licence": "CC BY-NC-SA 4.0",
        "used_by": "held-out test light field of the demo's atoms, tests and studies (never trained on)",
    },
    "lytro1-img0001": {
        "views": (10, 10),
        "what": "first-generation Lytro capture (flowers), 10x10 views of 256x256, IMG_0001_NNN_RR_CC.png "
                "(decoded with the MATLAB Light Field Toolbox)",
        "source": "Jaramillo Hernandez & Hernandez Baena, Lytro light field sample (CC BY 4.0)",
        "licence": "CC BY 4.0",
        "used_by": "training (demo dictionary, studies)",
    },
    "illum-IMG_0288_eslf": {
        "views": (8, 8),
        "what": "Lytro Illum capture, views extracted from the ESLF, 8x8 views of 541x376, lf_V_U.png",
        "source": "Kalantari et al., SIGGRAPH Asia 2016 data / Stanford Lytro Light Field Archive "
                  "(http://lightfields.stanford.edu/)",
        "licence": "research use",
        "used_by": "training (demo dictionary, studies)",
    },
    "illum-bikes_4_eslf": {
        "views": (8, 8),
        "what": "Lytro Illum capture 'bikes 4', 8x8 views of 541x376, lf_V_U.png",
        "source": "Stanford Lytro Light Field Archive (http://lightfields.stanford.edu/)",
        "licence": "research use",
        "used_by": "training (demo dictionary, studies)",
    },
}


#: what stands in for each real light field where it is absent (studies, lfsim.study.kit):
#: a rendered scene of the size the real one has, luma and normalised alike
STAND_INS = {
    "hci-antinous": ("cards", {}),
    "illum-bikes_4_eslf": ("training", {"seed": 0}),
    "illum-IMG_0288_eslf": ("training", {"seed": 1}),
    "lytro1-img0001": ("training", {"seed": 2}),
}
#: (W, H) of each real light field's views as stored (a stand-in is rendered at this size x scale)
VIEW_SIZES = {"hci-antinous": (512, 512), "illum-bikes_4_eslf": (541, 376), "illum-IMG_0288_eslf": (541, 376),
              "lytro1-img0001": (256, 256)}


def stand_in_label(name: str) -> str:
    """``"rendered 'training' scene (seed 0) for illum-bikes_4_eslf"``."""
    scene, params = STAND_INS[name]
    extra = "".join(f" ({k} {v})" for k, v in params.items())
    return f"rendered {scene!r} scene{extra} for {name}"


def shown_name(name: str) -> str:
    """How a figure or finding names the light field a study used: ``"HCI antinous"`` when the
    real one is present, ``"'cards' stand-in for hci-antinous"`` when it is not."""
    if available([name])[name]:
        return DATASET_TITLES.get(name, name)
    scene, _ = STAND_INS[name]
    return f"rendered {scene!r} stand-in for {name}"


#: short titles of the real light fields for figures
DATASET_TITLES = {"hci-antinous": "HCI antinous", "illum-bikes_4_eslf": "Illum bikes",
                  "illum-IMG_0288_eslf": "Illum IMG_0288", "lytro1-img0001": "Lytro img0001"}


def shared_lightfields_dir() -> Path | None:
    """The data folder: ``$LFSIM_SHARED_LIGHTFIELDS`` when set (authoritative: a set variable
    naming nothing that exists means no data; one naming a file, or anything else that is not a
    folder, is a mistake and refused), else ``../shared/data/lightfields`` beside the checkout."""
    env = os.environ.get("LFSIM_SHARED_LIGHTFIELDS")
    try:
        c = Path(env).expanduser() if env else _REPO.parent / "shared" / "data" / "lightfields"
    except RuntimeError:   # ~user of no such user, or no home folder to expand ~ to
        raise LfsimError(f"LFSIM_SHARED_LIGHTFIELDS={env}: its ~ names no home folder here; give the folder holding "
                         "the light fields as a full path") from None
    if env:
        try:
            there = c.exists() and not c.is_dir()
        except OSError:
            there = False
        if there:
            kind = "a file" if c.is_file() else "a special file (a device, pipe or socket)"
            raise LfsimError(f"LFSIM_SHARED_LIGHTFIELDS={env} names {kind}, not a folder; point it at the folder "
                             "holding the light fields (or unset it to use ../shared/data/lightfields beside the "
                             "checkout)")
    return c if c.is_dir() else None


def shared_lightfield(name: str) -> Path:
    """The folder of the real light field ``name``; when it is not there, the error says where it
    was looked for: the folder ``LFSIM_SHARED_LIGHTFIELDS`` names (or that it names none), or the
    default beside the checkout."""
    d = shared_lightfields_dir()
    if d is not None and (d / name).is_dir():
        return d / name
    env = os.environ.get("LFSIM_SHARED_LIGHTFIELDS")
    if env:
        where = (f"LFSIM_SHARED_LIGHTFIELDS={env} names no folder (nothing is there)" if d is None
                 else f"the folder LFSIM_SHARED_LIGHTFIELDS={env} names has no {name}/")
        fix = "point LFSIM_SHARED_LIGHTFIELDS at the folder holding it"
    else:
        default = _REPO.parent / "shared" / "data" / "lightfields"
        unset = "LFSIM_SHARED_LIGHTFIELDS is not set" if env is None else "LFSIM_SHARED_LIGHTFIELDS is empty (not set)"
        where = (f"{unset} and {default} does not exist" if d is None
                 else f"{d} (the default; {unset}) has no {name}/")
        fix = "set LFSIM_SHARED_LIGHTFIELDS to the folder holding it"
    raise LfsimError(f"real light field {name!r} not found: {where}; {fix} (`lfsim data` lists the datasets and "
                     "where they come from)")


def available(names=None) -> dict[str, bool]:
    """Which of ``names`` (default: every known dataset) are present: a folder of that name
    holding at least as many PNG views as the dataset has (its ``views``; an empty folder, a
    few stray images or a link to some other folder is not that light field)."""
    d = shared_lightfields_dir()
    return {n: bool(d is not None and _holds_views(d / n, _view_count(n))) for n in (names or DATASETS)}


def _view_count(name: str) -> int:
    V, U = DATASETS.get(name, {}).get("views", (2, 2))
    return V * U


def _holds_views(folder: Path, need: int) -> bool:
    try:
        if not folder.is_dir():
            return False
        count = 0
        for e in os.scandir(folder):
            if e.name.lower().endswith(".png") and e.is_file():
                count += 1
                if count >= need:
                    return True
    except OSError:
        return False
    return False


def cache_dir() -> Path:
    """Root of every lfsim cache (renders, dictionaries, probes): ``$LFSIM_CACHE`` or ``~/.cache/lfsim``
    (a private temporary folder when neither can be created: :func:`lfsim._paths.cache_root`)."""
    root = cache_root()
    if root is None and os.environ.get("LFSIM_CACHE"):
        raise LfsimError(f"LFSIM_CACHE={os.environ['LFSIM_CACHE']} cannot be created or written; "
                         "point it at a writable folder or unset it")
    if root is None:
        raise LfsimError("no writable cache folder: neither $LFSIM_CACHE (or ~/.cache/lfsim) nor a private "
                         "temporary folder can be created; set LFSIM_CACHE to a writable folder")
    return root


def regular_file(path, what: str | None = None) -> str:
    """``path`` if it names a regular file (a symbolic link to one counts); a missing file, a
    folder, a FIFO or a device is a one-line :class:`LfsimError` (checked before anything opens it,
    so a FIFO never hangs a reader)."""
    import stat

    p = os.fspath(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise LfsimError(f"{what or p}: no such file") from None
    except OSError as e:
        raise LfsimError(f"{what or p}: cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise LfsimError(f"{what or p}: is {kind}; expected a file")
    return p


def open_npz(path, what: str = "npz", limit: int | None = None, limit_from: str = ""):
    """``numpy.load`` of an ``.npz`` archive that must be one: a regular file (:func:`regular_file`)
    that starts with a zip header -- anything else (a text file, a bare ``.npy``) is a one-line
    :class:`LfsimError` naming what was found, never numpy's guess that it is pickled data.
    Pickles are never loaded; an entry that would need one fails when it is read.

    Before anything is inflated, every member's declared size is checked (:func:`check_npz_sizes`):
    a small compressed file whose members would inflate beyond the memory available (or beyond
    ``limit`` bytes, when the caller knows what the file may hold) is refused by name."""
    import numpy as np

    p = regular_file(path)
    try:
        with open(p, "rb") as f:
            head = f.read(6)
    except OSError as e:
        raise LfsimError(f"{p}: cannot be read ({e.strerror})") from None
    art = "an" if what[:1].lower() in "aeiou" else "a"
    if head[:4] != b"PK\x03\x04":
        found = ("a single .npy array" if head == b"\x93NUMPY" else "an empty file" if not head
                 else "an empty zip archive (no arrays)" if head[:4] == b"PK\x05\x06"
                 else "text" if all(32 <= c < 127 or c in (9, 10, 13) for c in head) else "not a zip archive")
        raise LfsimError(f"{p}: not {art} {what} file (an .npz zip archive); found {found}")
    check_npz_sizes(p, what, limit, limit_from)
    try:
        z = np.load(p, allow_pickle=False)
    except Exception as e:
        raise LfsimError(f"{p}: not {art} {what} file (a damaged archive: {type(e).__name__}: {e})") from None
    for name in FINITE_MEMBERS.get(what, ()):
        if name in z.files:
            _check_finite(p, z, name)
    return z


#: the members of lfsim's own kinds of ``.npz`` file whose every value is a finite number (a
#: mask file's codes are transmissions): :func:`open_npz` names NaN or Inf in them before the
#: kind's reader judges their range or meaning (a mean transmission, a binary claim)
FINITE_MEMBERS = {"mask": ("tile", "tiles", "aperture_codes")}


def _check_finite(p: str, z, name: str) -> None:
    import numpy as np

    try:
        a = z[name]
    except Exception:   # an entry that does not read (one that would need pickle): the kind's reader names it
        return
    if a.dtype.kind not in "fc" or not a.size:
        return
    nan, inf = int(np.isnan(a).sum()), int(np.isinf(a).sum())
    if nan or inf:
        what = " and ".join(t for t in (f"{nan} NaN" if nan else "", f"{inf} Inf" if inf else "") if t)
        raise LfsimError(f"{p}: its {name!r} holds {what} among its {a.size} values; every value must be a "
                         "finite number (an edited or damaged file)")


def check_npz_sizes(p: str, what: str = "npz", limit: int | dict | None = None, limit_from: str = "") -> None:
    """Refuse an ``.npz`` archive before any member is inflated when a member's declared
    uncompressed size (the zip directory's ``file_size``, which bounds what the reader will
    inflate), or the array its ``.npy`` header announces, exceeds ``limit`` bytes (when given), or
    when all members together would not fit in memory (:func:`lfsim.errors.check_memory`); a
    header that claims more data than its member holds is refused too.  Only the few bytes of
    each ``.npy`` header are inflated.  ``limit`` is one bound for every member, or a dict of
    bounds by member name (without ``.npy``; key ``None``: the others'), on the array a member
    holds: its ``.npy`` header (numpy reads at most 10 000 bytes of one) is not counted, so a
    bound of ``n`` bytes admits an array of ``n`` bytes."""

    import numpy as np
    from numpy.lib import format as npf

    art = "an" if what[:1].lower() in "aeiou" else "a"
    try:
        zf = zipfile.ZipFile(p)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise LfsimError(f"{p}: not {art} {what} file (a damaged archive: {type(e).__name__}: {e})") from None
    total, biggest = 0, None
    with zf:
        for info in zf.infolist():
            name, size = info.filename, int(info.file_size)
            claimed, dtype, data = size, None, size   # data: the member less its .npy header
            if name.endswith(".npy") and size:
                try:
                    with zf.open(info) as f:
                        version = npf.read_magic(f)
                        read = npf.read_array_header_1_0 if version == (1, 0) else npf.read_array_header_2_0
                        shape, _, dtype = read(f)
                        head = f.tell()
                    data = size - head
                except Exception as e:
                    raise LfsimError(f"{p}: member {name!r} is not a readable .npy array "
                                     f"({type(e).__name__}: {e})") from None
                if not dtype.hasobject:
                    claimed = int(np.prod(shape, dtype=object)) * dtype.itemsize
                    if claimed > size - head:
                        raise LfsimError(f"{p}: member {name!r} says it holds a {dtype} array of shape "
                                         f"{tuple(shape)} ({_gib(claimed)}), but holds only {size - head} bytes")
            lim = limit.get(name[:-4] if name.endswith(".npy") else name, limit.get(None)) \
                if isinstance(limit, dict) else limit
            if lim is not None and max(data, claimed) > lim:
                raise LfsimError(f"{p}: member {name!r} inflates to {_gib(size)} ({_gib(info.compress_size)} in "
                                 f"the file), more than the {_gib(lim)} {art} {what} file of this kind may hold"
                                 + (f" ({limit_from})" if limit_from else "")
                                 + (f"; its values are {dtype}, where lfsim writes float32"
                                    if dtype is not None and dtype.kind not in "f" else ""))
            total += size
            if biggest is None or size > biggest.file_size:
                biggest = info
    if biggest is not None:
        check_memory(total, f"{p}: reading member {biggest.filename!r}, which inflates to "
                            f"{_gib(biggest.file_size)} ({_gib(biggest.compress_size)} in the file),")


def json_default(o):
    """``json.dump(default=...)`` for numpy scalars and arrays (anything else: ``str``)."""
    import numpy as np

    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def read_json(path, expect: type | None = dict):
    """A JSON file's content (an object unless ``expect`` says otherwise); a missing, corrupt,
    absurdly nested or wrongly typed file is a one-line :class:`LfsimError`."""
    import json

    regular_file(path)

    def no_duplicates(pairs):
        out = dict(pairs)
        if len(out) != len(pairs):
            seen = set()
            dup = next(k for k, _ in pairs if k in seen or seen.add(k))
            raise ValueError(f"key {dup!r} appears twice")
        return out

    try:
        with open(path) as f:
            out = json.load(f, object_pairs_hook=no_duplicates)
    except FileNotFoundError:
        raise LfsimError(f"{path}: no such file") from None
    except RecursionError:
        raise LfsimError(f"{path}: corrupt JSON (nested too deeply)") from None
    except (ValueError, UnicodeDecodeError) as e:
        raise LfsimError(f"{path}: corrupt JSON ({e})") from None
    if expect is not None and not isinstance(out, expect):
        raise LfsimError(f"{path}: expected a JSON {'object' if expect is dict else expect.__name__}, "
                         f"got {type(out).__name__}")
    return out
