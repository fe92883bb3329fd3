"""Where the real light fields of other groups live (never copied into the repository).

``LFSIM_SHARED_LIGHTFIELDS`` names the folder; otherwise ``../shared/data/lightfields`` beside
a checkout of the repository is used.  :func:`shared_lightfields_dir` returns ``None`` when
neither exists, and everything that needs real data then says so (or renders instead).
"""

from __future__ import annotations

import os
from pathlib import Path
from .errors import LfsimError

_REPO = Path(__file__).resolve().parent.parent


def shared_lightfields_dir() -> Path | None:
    env = os.environ.get("LFSIM_SHARED_LIGHTFIELDS")
    cands = [Path(env)] if env else []
    cands += [_REPO.parent / "shared" / "data" / "lightfields"]
    for c in cands:
        if c.is_dir():
            return c
    return None


def shared_lightfield(name: str) -> Path:
    d = shared_lightfields_dir()
    if d is None or not (d / name).is_dir():
        raise LfsimError(f"real light field {name!r} not found (set LFSIM_SHARED_LIGHTFIELDS to the folder holding it)")
    return d / name


def cache_dir() -> Path:
    """Root of every lfsim cache (renders, dictionaries, probes): ``$LFSIM_CACHE`` or ``~/.cache/lfsim``."""
    p = Path(os.environ.get("LFSIM_CACHE") or Path.home() / ".cache" / "lfsim").expanduser().resolve()
    p.mkdir(parents=True, exist_ok=True)
    return p


def atomic_write(dest, write) -> None:
    """``write(tmp_path)`` then rename onto ``dest``; on any failure (Ctrl-C included) nothing stays."""
    import tempfile

    dest = os.fspath(dest)
    d = os.path.dirname(os.path.abspath(dest))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.splitext(dest)[1], dir=d)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, dest)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def json_default(o):
    """``json.dump(default=...)`` for numpy scalars and arrays (anything else: ``str``)."""
    import numpy as np

    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def read_json(path):
    """A JSON file's content; a missing or corrupt file is a one-line :class:`LfsimError`."""
    import json


    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise LfsimError(f"{path}: no such file") from None
    except ValueError as e:
        raise LfsimError(f"{path}: corrupt JSON ({e})") from None
