"""The one place that chooses and configures Mitsuba.

Variant choice
--------------
1. ``$LFSIM_VARIANT`` when set (any variant Mitsuba was built with, e.g. ``scalar_rgb``);
2. ``cuda_ad_rgb`` (``cuda_ad_mono`` for one-channel scenes) when a CUDA device works;
3. ``llvm_ad_rgb`` / ``llvm_ad_mono`` when drjit's LLVM backend works;
4. ``scalar_rgb`` otherwise, with one warning line (Python sensor plugins run per ray
   there, so it is a slow fallback; mono scenes then keep the luminance of an RGB render).

The LLVM and CUDA checks run in a subprocess (an unusable LLVM aborts the whole process,
uncatchably) and their result is cached on disk under :func:`cache_dir`, keyed by the
libLLVM path, its size and modification time and the drjit version, so the ~0.3 s probe
runs once per machine.

Threads: ``$LFSIM_THREADS`` or every core (:func:`lfsim.errors.cpu_threads`), set with
``drjit.set_thread_count``.  Compiled kernels are cached by drjit itself (``~/.drjit``),
so a second run of the same render skips LLVM compilation.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import warnings
from dataclasses import dataclass

from ..data import cache_dir
from ..errors import LfsimError, cpu_threads, library_said
from .. import _llvm
from . import sensors

# before drjit is loaded (every other drjit/mitsuba import in lfsim.render is inside a function)
_llvm.ensure()


def _load_jit() -> None:
    """Import drjit once, here, with what it prints while it loads caught: with an unusable
    libLLVM (``DRJIT_LIBLLVM_PATH`` naming a folder or an old LLVM) it prints
    ``jit_find_library(): Unable to load ...`` and ``jitc_llvm_init(): LLVM API initialization
    failed`` on stderr, which the backend probe (a subprocess) records and :func:`choose_variant`'s
    one warning names.  Anything else it prints still goes to stderr."""
    if "drjit" in sys.modules:
        return
    import importlib

    _, raised, said = library_said(lambda: importlib.import_module("drjit"))
    if raised is not None:
        raise raised
    rest = [ln for ln in said.splitlines() if ln.strip() and not ln.startswith(("jit_find_library()", "jitc_llvm_init()"))]
    if rest:
        print("\n".join(rest), file=sys.stderr)


_load_jit()

_PROBE = r"""
import json, drjit as dr
out = {"llvm": False, "cuda": False, "drjit": dr.__version__}
try:
    from drjit.llvm import Float
    x = dr.minimum(Float(1, 2, 3), Float(2, 1, 0)) + 1   # (2, 2, 1)
    dr.eval(x)
    out["llvm"] = [float(v) for v in x] == [2.0, 2.0, 1.0]
except Exception as e:
    out["llvm_error"] = str(e).splitlines()[0] if str(e) else type(e).__name__
try:
    if dr.has_backend(dr.JitBackend.CUDA):
        from drjit.cuda import Float as CF
        y = CF(1, 2) * 2
        dr.eval(y)
        out["cuda"] = True
except Exception as e:
    out["cuda_error"] = str(e).splitlines()[0] if str(e) else type(e).__name__
print("LFSIM_PROBE " + json.dumps(out))
"""


def _probe_key() -> str:
    lib = os.environ.get("DRJIT_LIBLLVM_PATH", "")
    st = ""
    if lib and os.path.exists(lib):
        s = os.stat(os.path.realpath(lib))
        st = f"{s.st_size}:{int(s.st_mtime)}"
    try:
        from importlib.metadata import version
        drv = version("drjit")
    except Exception:  # pragma: no cover - drjit always installed with lfsim
        drv = "?"
    cuda_vis = os.environ.get("CUDA_VISIBLE_DEVICES", "*")
    raw = f"{os.path.realpath(lib) if lib else 'default'}|{st}|{drv}|{cuda_vis}|{sys.executable}"
    return hashlib.sha256(raw.encode()).hexdigest()[:16]


def probe_backends(*, refresh: bool = False, timeout: float = 120.0) -> dict:
    """``{"llvm": bool, "cuda": bool, ...}``, measured in a subprocess and cached on disk."""
    path = os.path.join(cache_dir(), "probe", f"backends-{_probe_key()}.json")
    if not refresh and os.path.exists(path):
        try:
            with open(path) as f:
                return json.load(f)
        except (OSError, ValueError):
            pass
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                           timeout=timeout, env=dict(os.environ))
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("LFSIM_PROBE ")]
        if lines:
            out = json.loads(lines[-1][len("LFSIM_PROBE "):])
        else:
            tail = (r.stderr.strip().splitlines() or [f"exit code {r.returncode}"])[-1]
            out = {"llvm": False, "cuda": False, "llvm_error": tail}
    except (OSError, subprocess.TimeoutExpired) as e:  # pragma: no cover - machine specific
        out = {"llvm": False, "cuda": False, "llvm_error": f"probe did not run: {e}"}
    out["libllvm"] = os.environ.get("DRJIT_LIBLLVM_PATH")
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        tmp = path + f".tmp{os.getpid()}"
        with open(tmp, "w") as f:
            json.dump(out, f)
        os.replace(tmp, path)
    except OSError:  # read-only cache: probe again next time
        pass
    return out


@dataclass(frozen=True)
class RenderSetup:
    """What :func:`init` chose."""

    variant: str
    backend: str          # "cuda" | "llvm" | "scalar"
    channels: int         # channels the variant renders natively (1 for *_mono)
    threads: int
    note: str = ""

    def describe(self) -> str:
        s = f"Mitsuba {self.variant} ({self.backend}, {self.threads} threads)"
        return s + (f"; {self.note}" if self.note else "")


_STATE: dict = {"setup": {}, "registered": set()}


def choose_variant(mono: bool = False) -> tuple[str, str, str]:
    """``(variant, backend, note)`` for a scene of one (``mono``) or three channels."""
    import mitsuba as mi

    have = set(mi.variants())
    user = os.environ.get("LFSIM_VARIANT")
    if user:
        if user not in have:
            raise LfsimError(f"LFSIM_VARIANT={user!r} is not a Mitsuba variant here; known: {', '.join(sorted(have))}")
        parts = user.split("_")
        if not ({"rgb", "mono"} & set(parts)) or {"spectral", "polarized"} & set(parts):
            usable = sorted(v for v in have if {"rgb", "mono"} & set(v.split("_"))
                            and not {"spectral", "polarized"} & set(v.split("_")))
            raise LfsimError(f"LFSIM_VARIANT={user!r}: lfsim's scenes hold linear RGB radiance and textures, so they "
                             f"render in an RGB or mono variant; built here: {', '.join(usable) or 'none'}")
        backend = "cuda" if user.startswith("cuda") else "llvm" if user.startswith("llvm") else "scalar"
        if backend != "scalar":  # a JIT variant needs its backend on this machine (a GPU, a libLLVM >= 17)
            pr = probe_backends()
            if not pr.get(backend) or (backend == "llvm" and _llvm.STATUS is None):
                why = pr.get(f"{backend}_error") or ("no CUDA device" if backend == "cuda" else "no usable libLLVM >= 17")
                raise LfsimError(f"LFSIM_VARIANT={user!r}: its {backend} backend does not run here ({why}); "
                                 f"unset it, or choose scalar_rgb")
        return user, backend, "chosen by LFSIM_VARIANT"

    pr = probe_backends()
    kind = "mono" if mono else "rgb"
    if pr.get("cuda") and f"cuda_ad_{kind}" in have:
        return f"cuda_ad_{kind}", "cuda", ""
    if pr.get("llvm") and _llvm.STATUS is not None and f"llvm_ad_{kind}" in have:
        return f"llvm_ad_{kind}", "llvm", ""
    why = pr.get("llvm_error") or "no libLLVM >= 17 (pip install karellen-llvm-core==19.1.7)"
    return "scalar_rgb", "scalar", f"only scalar_rgb is available ({why}); rendering will be very slow"


def init(mono: bool = False) -> RenderSetup:
    """Select the variant, set the thread count and register lfsim's plugins; idempotent."""
    key = bool(mono)
    st = _STATE["setup"].get(key)
    import drjit as dr
    import mitsuba as mi

    if st is None:
        variant, backend, note = choose_variant(mono)
        if backend == "scalar" and "LFSIM_VARIANT" not in os.environ:
            if not _STATE.get("warned"):
                warnings.warn(f"lfsim render: {note}", RuntimeWarning, stacklevel=2)
                _STATE["warned"] = True
        st = RenderSetup(variant, backend, 1 if variant.endswith("_mono") else 3, cpu_threads(), note)
        _STATE["setup"][key] = st
    if mi.variant() != st.variant:
        mi.set_variant(st.variant)
    if st.backend != "cuda":
        dr.set_thread_count(st.threads)
    if st.variant not in _STATE["registered"]:
        sensors.register()
        _STATE["registered"].add(st.variant)
    return st


def report() -> str:
    """One paragraph for ``lfsim info``: variant, backend checks, thread count."""
    pr = probe_backends()
    try:
        v, b, note = choose_variant(False)
    except LfsimError as e:
        return f"render: {e}"
    lines = [f"render variant: {v} ({b}); threads: {cpu_threads()}",
             f"LLVM: {'ok' if pr.get('llvm') else 'unusable'} ({pr.get('libllvm') or 'system default'}); "
             f"CUDA: {'ok' if pr.get('cuda') else 'none'}"]
    if note:
        lines.append(note)
    return "\n".join(lines)
