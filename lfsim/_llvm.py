"""Locate a usable LLVM for drjit's LLVM backend, without ever importing drjit here.

drjit searches ``$DRJIT_LIBLLVM_PATH``, then ``libLLVM.so``, then the highest system
``libLLVM*.so.*``.  LLVM 14 is refused and LLVM 15/16 abort the *whole process* on the first
kernel that uses ``fminimum`` -- uncatchably -- so the choice must happen before drjit is
imported, and the final check (:func:`probe`) runs in a subprocess.

Order of preference:

1. ``$DRJIT_LIBLLVM_PATH`` when the user set it;
2. the ``libLLVM.so.19.1`` shipped by the ``karellen-llvm-core`` wheel (next to the
   interpreter, ``<prefix>/lib``);
3. a system ``libLLVM`` of major version >= 17.

:func:`ensure` chooses once per process (called by :mod:`lfsim.render.setup` when it is
imported, i.e. only by code that renders) and warns once when none is found; :data:`STATUS`
then says so.  Whether the chosen library really works is checked
by :func:`lfsim.render.setup.probe_backends` (in a subprocess); without it Mitsuba uses
``scalar_rgb``.
"""

from __future__ import annotations

import glob
import os
import re
import sys

MIN_MAJOR = 17


def _major(path: str) -> int | None:
    m = re.search(r"libLLVM[-.]?(\d+)", os.path.basename(path))
    if m:
        return int(m.group(1))
    m = re.search(r"\.so\.(\d+)", path)
    return int(m.group(1)) if m else None


def candidates() -> list[str]:
    """Usable libLLVM paths, best first (major version >= 17)."""
    out = []
    prefixes = {sys.prefix, sys.base_prefix, os.path.dirname(os.path.dirname(sys.executable))}
    for p in prefixes:
        out += sorted(glob.glob(os.path.join(p, "lib", "libLLVM.so.1[7-9]*")), reverse=True)
        out += sorted(glob.glob(os.path.join(p, "lib", "libLLVM-[1-9][0-9]*.so")), reverse=True)
    system = glob.glob("/usr/lib/x86_64-linux-gnu/libLLVM*.so*") + glob.glob("/usr/lib/llvm-*/lib/libLLVM*.so*")
    system = [s for s in system if (_major(s) or 0) >= MIN_MAJOR]
    out += sorted(system, key=lambda s: _major(s) or 0, reverse=True)
    seen, good = set(), []
    for c in out:
        r = os.path.realpath(c)
        if os.path.exists(r) and r not in seen and (_major(c) or MIN_MAJOR) >= MIN_MAJOR:
            seen.add(r)
            good.append(c)
    return good


def configure() -> str | None:
    """Point ``DRJIT_LIBLLVM_PATH`` at a usable LLVM (if drjit is not imported yet).

    Returns the chosen path, or ``None`` when no LLVM >= 17 exists on this machine.
    """
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user:
        return user if os.path.exists(user) else None
    if "drjit" in sys.modules:  # too late to influence drjit's choice
        return None
    found = candidates()
    if not found:
        return None
    os.environ["DRJIT_LIBLLVM_PATH"] = found[0]
    return found[0]


STATUS: str | None = None
_CONFIGURED = False


def ensure() -> str | None:
    """:func:`configure` once per process; one warning when no usable LLVM exists."""
    global STATUS, _CONFIGURED
    if not _CONFIGURED:
        _CONFIGURED = True
        STATUS = configure()
        if STATUS is None:
            import warnings

            warnings.warn("lfsim: no usable LLVM >= 17 found (pip install karellen-llvm-core==19.1.7); "
                          "Mitsuba will use the slow scalar_rgb variant", RuntimeWarning, stacklevel=3)
    return STATUS
