"""Where lfsim keeps its caches: ``$LFSIM_CACHE`` (an error when it cannot be used), else
``~/.cache/lfsim``; when that cannot be created (a read-only home, a service account), a
private folder in the system's temporary directory, so that a cache never stops a command.  Imports nothing of lfsim (layer 0)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _usable(p: Path) -> bool:
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(p, os.W_OK | os.X_OK)


def cache_root() -> Path | None:
    """The root of every lfsim cache (renders, dictionaries, probes, compiled kernels); None
    when no folder can be made (:func:`lfsim.data.cache_dir` says so in its error)."""
    env = os.environ.get("LFSIM_CACHE")
    try:
        first = Path(env or Path.home() / ".cache" / "lfsim").expanduser().resolve()
    except (RuntimeError, OSError):   # a ~user of no such user, no home folder at all, a resolve that fails
        first = None
    if first is not None and _usable(first):
        return first
    if env:   # a folder the user named is not silently replaced by another
        return None
    uid = os.getuid() if hasattr(os, "getuid") else 0
    fallback = Path(tempfile.gettempdir()) / f"lfsim-cache-{uid}"
    try:
        fallback.mkdir(mode=0o700, exist_ok=True)
        st = fallback.lstat()
        if fallback.is_symlink() or (hasattr(os, "getuid") and st.st_uid != uid):
            raise OSError("not ours")
    except OSError:
        return None
    return fallback


def numba_cache() -> None:
    """Point numba's on-disk cache into :func:`cache_root` when the package's own ``__pycache__``
    is not writable (an installation owned by another user) and no ``NUMBA_CACHE_DIR`` is set."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    here = Path(__file__).parent / "__pycache__"
    if _usable(here):
        return
    root = cache_root()
    if root is not None:   # else numba caches where it can, or not at all
        os.environ["NUMBA_CACHE_DIR"] = str(root / "numba")
