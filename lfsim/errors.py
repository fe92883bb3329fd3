"""One error type for bad input, with one-line messages that name the problem.

Every public entry point validates its input with these helpers, so a user sees
``lfsim: light field contains 3 NaN values`` rather than a traceback from inside numpy.
"""

from __future__ import annotations

import contextlib
import ctypes
import io

import numpy as np

from . import OWN_ENVIRONMENT  # environment variables lfsim set itself


class LfsimError(ValueError):
    """Bad input or an impossible request; the message is one line and names the problem."""


def require(cond: bool, msg: str) -> None:
    if not cond:
        raise LfsimError(msg)


def check_array(a, what: str, ndim: int | tuple[int, ...] | None = None, *, finite: bool = True,
                nonneg: bool = False, lo: float | None = None, hi: float | None = None,
                dtype=np.float32) -> np.ndarray:
    """Return ``a`` as an ndarray of ``dtype`` after shape and value checks."""
    try:
        arr = np.asarray(a)
    except Exception as e:  # pragma: no cover - exotic inputs
        raise LfsimError(f"{what}: cannot be read as an array ({e})") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool) \
            or np.issubdtype(arr.dtype, np.complexfloating):
        raise LfsimError(f"{what}: expected a real numeric array, got dtype {arr.dtype}")
    if ndim is not None:
        nd = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in nd:
            raise LfsimError(f"{what}: expected {' or '.join(map(str, nd))} dimensions, got shape {arr.shape}")
    if finite and arr.size and arr.dtype.kind == "f" and not np.isfinite(arr).all():   # before any range check
        raise LfsimError(f"{what}: contains {int(np.isnan(arr).sum())} NaN and {int(np.isinf(arr).sum())} Inf values")
    if dtype is not None:
        if (arr.size and np.issubdtype(np.dtype(dtype), np.floating) and arr.dtype.kind in "fiu"
                and arr.dtype.itemsize > np.dtype(dtype).itemsize):   # the cast must not overflow
            top = float(np.max(np.abs(arr), where=np.isfinite(arr), initial=0.0)) if arr.dtype.kind == "f" \
                else float(max(abs(int(arr.max())), abs(int(arr.min()))))
            if top > float(np.finfo(dtype).max):
                raise LfsimError(f"{what}: values reach {top:.3g}, beyond the range of {np.dtype(dtype).name}")
        arr = arr.astype(dtype, copy=False)
    if finite and arr.size and not np.isfinite(arr).all():
        nan = int(np.isnan(arr).sum())
        inf = int(np.isinf(arr).sum())
        raise LfsimError(f"{what}: contains {nan} NaN and {inf} Inf values")
    if nonneg and arr.size and arr.min() < 0:
        raise LfsimError(f"{what}: negative values (min {float(arr.min()):.4g}); radiance must be >= 0")
    if lo is not None and arr.size and arr.min() < lo:
        raise LfsimError(f"{what}: values must lie in [{lo}, {hi}], min is {float(arr.min()):.4g}")
    if hi is not None and arr.size and arr.max() > hi:
        raise LfsimError(f"{what}: values must lie in [{lo}, {hi}], max is {float(arr.max()):.4g}")
    return arr


def available_memory() -> int:
    """Bytes of memory available to a new allocation now: ``MemAvailable`` of /proc/meminfo
    (else physical memory), capped by what the process's limits leave -- the address-space
    limit (``ulimit -v``) less the address space already mapped, and a cgroup's memory limit
    (a container's or a batch job's) less what the group already uses."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            import os

            avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):  # pragma: no cover - exotic platforms
            avail = 1 << 40
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            avail = min(avail, max(0, soft - _status_bytes("VmSize")))
    except (ImportError, ValueError, OSError):  # pragma: no cover
        pass
    avail = min(avail, _cgroup_room())
    return int(avail)


def _status_bytes(field: str) -> int:
    """A size field of /proc/self/status (``VmSize``: the address space mapped now), 0 if unknown."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _cgroup_room() -> float:
    """Bytes the process's memory cgroup may still use: its limit less its usage (cgroup v2
    ``memory.max - memory.current``, or v1 ``memory.limit_in_bytes - memory.usage_in_bytes``);
    inf without a limit, or where there is no cgroup to read."""
    try:
        with open("/proc/self/cgroup") as f:
            lines = [ln.strip().split(":", 2) for ln in f if ln.count(":") >= 2]
    except OSError:
        return float("inf")
    tries = []
    for _, ctrl, rel in lines:
        rel = rel.rstrip("/")
        if ctrl == "":   # v2 (unified)
            tries += [(f"/sys/fs/cgroup{rel}/memory.max", f"/sys/fs/cgroup{rel}/memory.current")]
        elif "memory" in ctrl.split(","):   # v1: the group's own folder, or the mount's root in a namespace
            tries += [(f"/sys/fs/cgroup/memory{r}/memory.limit_in_bytes", f"/sys/fs/cgroup/memory{r}/memory.usage_in_bytes")
                      for r in dict.fromkeys((rel, ""))]
    for lim_f, cur_f in tries:
        try:
            with open(lim_f) as f:
                lim = f.read().strip()
            if lim == "max" or int(lim) >= 1 << 60:
                continue
            with open(cur_f) as f:
                cur = int(f.read().strip())
            return float(max(0, int(lim) - cur))
        except (OSError, ValueError):
            continue
    return float("inf")


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


#: the most threads ``$LFSIM_THREADS`` may ask for (each thread holds its own working memory)
MAX_THREADS = 256


def _thread_count(name: str, what: str, hint: str = ""):
    """``$name`` as a thread count from 1 to :data:`MAX_THREADS`, None when unset (or empty); anything
    else is a one-line error naming the variable."""
    import os

    env = os.environ.get(name)
    if not env:
        return None
    try:
        n = int(env)
    except ValueError:
        n = 0
    if not 1 <= n <= MAX_THREADS:
        raise LfsimError(f"{name} must be an integer from 1 to {MAX_THREADS} ({what}), got {env!r}{hint}")
    return n


def cpu_threads() -> int:
    """Threads lfsim's parallel work uses: ``$LFSIM_THREADS`` when set (1 to
    :data:`MAX_THREADS`), else the cores this process may run on."""
    import os

    n = _thread_count("LFSIM_THREADS", "threads, each with its own working memory")
    if n is not None:
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - platforms without affinity
        return max(1, os.cpu_count() or 1)


def check_environment() -> None:
    """The environment variables lfsim's work reads, checked once before any work: ``$LFSIM_THREADS``
    (:func:`cpu_threads`), ``$NUMBA_NUM_THREADS``, which the compiled kernels' library reads when
    it loads (a value there that is not a positive integer would fail inside that import), and the
    OpenMP runtime's (:func:`check_openmp_environment`).  lfsim only writes figure files, so
    matplotlib (which pyvista imports too) draws with Agg whatever ``$MPLBACKEND`` says: an
    unknown name there would fail inside that import."""
    import os

    os.environ["MPLBACKEND"] = "Agg"
    cpu_threads()
    _thread_count("NUMBA_NUM_THREADS", "the compiled kernels' threads", "; unset it to use every core")
    check_openmp_environment()


_OPENMP_OK: set = set()   # OpenMP settings found good in this process (asked once each)


def check_openmp_environment() -> None:
    """Refuse an ``OMP_*`` / ``GOMP_*`` variable the OpenMP runtime (libgomp, which scikit-learn and
    SciPy load) rejects: it would print ``libgomp: Invalid value for environment variable ...``
    on stderr in the middle of a command, each time a copy of it loads, and ignore the value.
    The runtime itself judges (its rules are many: lists, places, schedules, sizes): it is loaded
    in a subprocess, only when such a variable is set (other than lfsim's own
    ``OMP_WAIT_POLICY``), and what it says becomes one line."""
    import os
    import re
    import subprocess
    import sys

    said = tuple(sorted((k, v) for k, v in os.environ.items()
                        if k.startswith(("OMP_", "GOMP_")) and OWN_ENVIRONMENT.get(k) != v))  # lfsim's own is good
    if not said or said in _OPENMP_OK:
        return
    code = ("import ctypes, sys\nfor n in ('libgomp.so.1', 'libgomp.so'):\n    try:\n        ctypes.CDLL(n)\n"
            "        break\n    except OSError:\n        pass\n")
    try:
        r = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):   # pragma: no cover - no interpreter to ask: nothing to say
        return
    bad = re.findall(r"libgomp: Invalid value for environment variable (\w+)", r.stderr)
    if not bad:
        _OPENMP_OK.add(said)
    else:
        raise LfsimError(f"{bad[0]}={os.environ.get(bad[0], '')!r}: the OpenMP runtime rejects this value (it would "
                         f"say 'Invalid value for environment variable {bad[0]}' and ignore it); correct it or unset it")


def check_memory(nbytes: float, what: str, fraction: float = 0.8) -> None:
    """Refuse a request whose working memory (an estimate, ``nbytes``) exceeds ``fraction`` of the
    memory available, before anything is allocated; the message gives the estimate."""
    avail = available_memory()
    if not np.isfinite(nbytes) or nbytes > fraction * avail:
        raise LfsimError(f"{what} needs about {_gib(float(nbytes))} of memory, more than the "
                         f"{_gib(fraction * avail)} this machine can spare; make it smaller")


#: the largest job (GFLOP, estimated before anything is allocated) a reconstruction takes on:
#: about 20 min at 100 GFLOP/s
MAX_GFLOP = 1.0e5


def check_cost(gflop: float, what: str, advice: str) -> None:
    """Refuse a job whose arithmetic (an estimate, ``gflop``) exceeds :data:`MAX_GFLOP`, before
    anything is allocated; the message gives the estimate and ``advice``."""
    if not np.isfinite(gflop) or gflop > MAX_GFLOP:
        raise LfsimError(f"{what}: about {gflop / 1e3:.0f} TFLOP, more than the {MAX_GFLOP / 1e3:.0f} TFLOP "
                         f"(about 20 min) a reconstruction takes on; {advice}")


class small_pages(contextlib.ContextDecorator):
    """Within this block numpy's large arrays are not advised onto transparent huge pages.

    Where the kernel compacts memory on demand for advised regions (``defrag = madvise``, as on
    virtual machines with ballooned memory), the first write to a fresh huge-page array stalls:
    measured 200-380 ms for 60 MB against 30 ms on 4 KiB pages.  The reconstructions allocate
    such arrays per call, so they run inside this block (or under it as a decorator); the
    previous setting is restored."""

    def _recreate_cm(self):  # a fresh state per decorated call (calls may run in parallel threads)
        return type(self)()

    def __enter__(self):
        try:
            from numpy._core.multiarray import _set_madvise_hugepage
        except ImportError:  # pragma: no cover - numpy < 2
            try:
                from numpy.core.multiarray import _set_madvise_hugepage
            except ImportError:
                self._set = None
                return self
        self._set = _set_madvise_hugepage
        self._prev = _set_madvise_hugepage(False)
        return self

    def __exit__(self, *exc):
        if self._set is not None:
            self._set(self._prev)
        return False


def library_said(call):
    """``call()`` with the process's stdout and stderr caught, both the file descriptors (1 and 2)
    and Python's ``sys.stdout`` and ``sys.stderr``: C libraries print their own warnings and
    errors there (OpenEXR from C and C++, drjit while it loads, the OpenMP runtime about its
    environment), which lfsim turns into its one line.  Returns what ``call`` returned, what it
    raised (each ``None`` when there is none) and what was printed."""
    import os
    import sys
    import tempfile

    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    saved = {}
    for fd in (1, 2):
        try:
            saved[fd] = os.dup(fd)
        except OSError:   # a closed descriptor: nothing to keep clean there
            pass
    result, raised, printed = None, None, io.StringIO()
    with tempfile.TemporaryFile() as said:
        for fd in saved:
            os.dup2(said.fileno(), fd)
        try:
            with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed):
                result = call()
        except Exception as e:
            raised = e
        finally:
            try:
                ctypes.CDLL(None).fflush(None)
            except (OSError, AttributeError):
                pass
            for fd, old in saved.items():
                os.dup2(old, fd)
                os.close(old)
        said.seek(0)
        text = said.read().decode("utf-8", "replace") + printed.getvalue()
    return result, raised, text
