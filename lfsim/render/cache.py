"""Render cache: a finished render is stored under a hash of everything that determines it
(scene, its manifest and parameters, camera and sampling settings, design, Mitsuba variant,
lfsim version and the render code itself), so a study never renders the same thing twice.

Files are written to a temporary name in the same folder and renamed into place, so an
interrupted render or write never leaves a half-written entry.  The cache lives in
``<cache_dir>/renders`` (``$LFSIM_CACHE`` or ``~/.cache/lfsim``).
"""

from __future__ import annotations

import glob
import hashlib
import json
import os

import numpy as np

from ..data import cache_dir, open_npz
from ..output import write_file
import lfsim as _lfsim  # the version is read when a key is made


def _code_hash() -> str:
    h = hashlib.sha256()
    here = os.path.dirname(__file__)
    for p in sorted(glob.glob(os.path.join(here, "*.py"))):
        with open(p, "rb") as f:
            h.update(f.read())
    return h.hexdigest()[:12]


_CODE = None


def code_hash() -> str:
    global _CODE
    if _CODE is None:
        _CODE = _code_hash()
    return _CODE


def key(spec: dict) -> str:
    """Stable hash of a JSON-serialisable spec (plus the lfsim version and render code)."""

    full = {"spec": spec, "lfsim": _lfsim.__version__, "code": code_hash()}
    raw = json.dumps(full, sort_keys=True, default=_default).encode()
    return hashlib.sha256(raw).hexdigest()[:24]


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return repr(o)


def path(kind: str, scene: str, k: str, ext: str) -> str:
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in scene)
    return os.path.join(cache_dir(), "renders", safe, f"{kind}-{k}{ext}")


def save_array(dest: str, arr: np.ndarray, meta: dict) -> None:
    write_file(dest, lambda f: np.savez(f, data=arr, meta=np.array(json.dumps(meta, default=_default))),
               fileobj=True, kind="npz", force=True)  # the cache's own file


def load_array(src: str) -> tuple[np.ndarray, dict] | None:
    try:  # an unreadable entry, or one that would inflate beyond memory (LfsimError), is computed again
        with open_npz(src, "cache") as z:
            return z["data"], json.loads(str(z["meta"]))
    except (OSError, ValueError, KeyError):
        return None
