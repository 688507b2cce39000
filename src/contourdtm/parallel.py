"""Where the independent tasks run: here, a process pool, or a Dask cluster.

The per-face refinement (:func:`contourdtm.faces.decompose`) and the per-tile
gridding (:func:`contourdtm.raster.tiles.grid_tiles`) are independent tasks: pure
functions of the data they carry, whose results are put together in a fixed
order. Any executor with ``submit(fn, arg) -> future`` runs them (a
:class:`concurrent.futures.Executor`, or a ``dask.distributed.Client``); the
result does not depend on which, nor on how many workers it has.
"""
from __future__ import annotations

import contextlib
import logging
import os
import warnings

import numpy as np

from ._jit import numba

log = logging.getLogger(__name__)

__all__ = ["submit", "map_ordered", "dask_client", "kernels_thread_safe"]


def kernels_thread_safe() -> bool:
    """Whether numba's parallel kernels may run in several threads at once: its threading layer is
    ``omp`` or ``tbb`` (its ``workqueue`` layer, where neither is installed, aborts the process when two
    threads use it at once). The layer is chosen at the first parallel kernel; one is run if none has."""
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run yet
        _first_parallel(np.zeros(1))
        layer = numba.threading_layer()
    return layer in ("omp", "tbb")


@numba.njit(cache=True, parallel=True)
def _first_parallel(a):
    """A parallel kernel that does next to nothing: running it makes numba choose its threading layer."""
    for i in numba.prange(len(a)):
        a[i] += 1.0


def _is_dask(executor) -> bool:
    return hasattr(executor, "scheduler_info")


def submit(executor, fn, arg):
    """``executor.submit(fn, arg)``; on a Dask client as a task that is not a
    pure function of its arguments' hash (hashing them costs, and a rerun
    after a worker died must run again)."""
    if _is_dask(executor):
        # The task's data goes in the task itself (not scattered to one worker first): the scheduler
        # then holds it and can run the task again elsewhere when a worker dies. Dask warns about such
        # large tasks; that is the trade made here, so the warning is not shown.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Sending large graph", category=UserWarning)
            return executor.submit(fn, arg, pure=False)
    return executor.submit(fn, arg)


def map_ordered(executor, fn, tasks):
    """``[fn(t) for t in tasks]`` on the executor (all submitted at once)."""
    return [f.result() for f in [submit(executor, fn, t) for t in tasks]]


@contextlib.contextmanager
def dask_client(scheduler=None, workers=None, timeout="30s"):
    """A ``dask.distributed.Client`` (a context: closed at its end): of the
    scheduler at ``scheduler`` (``tcp://HOST:PORT``), or of a new local
    cluster of ``workers`` processes (default: the cores) with one thread
    each, closed with it. Needs the ``dask`` extra. An unreachable scheduler
    (within ``timeout``) raises :class:`~contourdtm.errors.InputError`."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        from .errors import InputError
        raise InputError("--dask and --scheduler need dask.distributed: pip install 'contourdtm[dask]'") from None
    from .errors import InputError

    with contextlib.ExitStack() as stack:
        if scheduler:
            try:
                client = stack.enter_context(Client(scheduler, timeout=timeout))
            except (OSError, TimeoutError) as e:
                raise InputError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e})") from None
        else:
            n = workers or os.cpu_count() or 1
            cluster = stack.enter_context(LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                       dashboard_address=":0"))
            client = stack.enter_context(Client(cluster))
        log.info("dask: %s, %d workers", client.scheduler.address, len(client.scheduler_info()["workers"]))
        yield client
