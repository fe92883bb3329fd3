"""Where the reconstructions' independent pieces of work run: threads in this process, or Dask.

One scheduler vocabulary for every reconstruction: ``None`` (in this process), ``'threads'``,
``'sync'``, ``'processes'`` (Dask's local schedulers) or the address of a ``dask.distributed``
scheduler.  Results do not depend on where the work ran (tested per method).
"""

from __future__ import annotations

import contextlib

from ..errors import LfsimError, cpu_threads

#: the local Dask schedulers
LOCAL = ("threads", "sync", "synchronous", "processes")


@contextlib.contextmanager
def dask_client(address: str):
    """A ``dask.distributed`` client of the scheduler at ``address``, closed afterwards; a clear
    error when the package is missing or the scheduler cannot be reached."""
    import dask

    try:
        from dask.distributed import Client
    except Exception as e:  # pragma: no cover - depends on the install
        raise LfsimError(f"scheduler {address!r}: dask.distributed is not installed ({e})") from None
    try:
        client = Client(address, timeout=dask.config.get("lfsim.scheduler-timeout", 10))
    except Exception as e:
        raise LfsimError(f"cannot reach the Dask scheduler at {address!r} ({type(e).__name__}: {e})") from None
    try:
        yield client
    finally:
        client.close()


def compute(tasks: list, scheduler: str) -> list:
    """The results of Dask ``tasks`` (delayed objects) on ``scheduler``, in order."""
    import dask

    if scheduler in LOCAL:
        return list(dask.compute(*tasks, scheduler=scheduler))
    with dask_client(scheduler) as client:
        return list(client.gather(client.compute(tasks)))


def run(fn, args: list, scheduler: str | None = None, threads: int | None = None):
    """``(args[i][0], fn(*args[i]))`` for every ``i``, in order (so that a caller summing the
    results gets the same bits wherever they ran): on ``threads`` threads of this process
    (``scheduler`` None; ``fn`` must release the GIL to gain from them), or as Dask tasks."""
    threads = cpu_threads() if threads is None else int(threads)
    if scheduler is None:
        if threads <= 1 or len(args) <= 1:
            for a in args:
                yield a[0], fn(*a)
            return
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(min(threads, len(args))) as ex:
            yield from zip((a[0] for a in args), ex.map(lambda a: fn(*a), args))
        return
    import dask

    results = compute([dask.delayed(fn, pure=False)(*a) for a in args], scheduler)
    yield from zip((a[0] for a in args), results)
