"""How the command line asks the C allocator to keep freed memory, and Python's collector to run less."""
from __future__ import annotations

import ctypes
import gc
import os
import sys

#: glibc's ``mallopt`` parameters (malloc.h).
_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4

#: The heap's free memory at its top, in bytes, beyond which glibc gives it back (:func:`keep_freed_memory`).
TRIM_THRESHOLD = 64 << 20


def keep_freed_memory() -> bool:
    """Ask glibc's malloc to keep the memory numpy frees, for the arrays that follow.

    By default glibc maps every block above 32 MB on its own and unmaps it
    when freed, so that each large array of a build comes back as fresh pages,
    faulted in one by one (0.16-0.4 s a GB on the benchmark machine). With
    ``M_MMAP_MAX`` 0 the blocks come from the heap and stay there for the
    next ones; with :data:`TRIM_THRESHOLD` the heap gives back what is free
    at its top beyond 64 MiB (a higher one holds more freed memory, and
    gains no time). ``benchmarks/speed.py``'s 1e6 case, the whole command,
    three runs each (six at 256 MiB), seconds and peak RSS in MiB:

    ============================ ============= =============
    allocator                    wall s        peak RSS MiB
    ============================ ============= =============
    glibc's defaults             36.0-37.6     2506-2515
    heap, trim threshold 2 GiB   28.9-31.2     3186-3370
    heap, trim threshold 256 MiB 28.3-32.8     2906-3172
    heap, trim threshold 64 MiB  29.7-31.3     2833-2857
    ============================ ============= =============

    The command line calls this; the library does not (the allocator is the
    whole process's). Nothing is changed off Linux, without glibc's
    ``mallopt``, or where the user has set ``MALLOC_MMAP_MAX_`` or
    ``MALLOC_TRIM_THRESHOLD_`` (glibc reads those at start: theirs stand).

    Returns
    -------
    bool
        Whether the allocator was told.
    """
    if not sys.platform.startswith("linux") or any(k in os.environ for k in ("MALLOC_MMAP_MAX_",
                                                                           "MALLOC_TRIM_THRESHOLD_")):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))


#: The command line's thresholds of Python's cyclic garbage collector (the default is (700, 10, 10)).
GC_THRESHOLDS = (10_000, 10, 10)


def fewer_gc_passes() -> None:
    """Run Python's cyclic garbage collector less often, for the rest of the process.

    A build makes few reference cycles but many short-lived containers
    (tuples, lists, dicts of small arrays), and the collector, at its default
    thresholds, walked the interpreter's whole heap (some 180 000 objects once
    numba, scipy and GDAL are imported) again and again: measured with
    ``gc.callbacks`` on ``benchmarks/speed.py``'s cases, 413 passes and
    0.28 s of a 3.5 s build at 1e4 vertices, 737 passes and 0.69 s at 1e6;
    with :data:`GC_THRESHOLDS` set where the command line sets them (after
    the imports, whose 191 passes stay), 0.16-0.21 s at 1e4 and 0.13 s at
    1e6. Cycles are still collected, only later; the peak RSS at 1e6 was
    2.99 against 3.07 GB, the grid the same. Only the command line calls
    this (the collector is the whole process's)."""
    gc.set_threshold(*GC_THRESHOLDS)


def no_collection_at_exit() -> None:
    """Freeze Python's collector when the process ends, before the interpreter's teardown.

    The teardown clears some 1600 modules' objects (numba, scipy, GDAL's
    bindings, pandas when installed) and runs full collections over the whole
    heap as it goes: measured on ``benchmarks/speed.py``'s 1e4 case, 0.4-0.5 s
    from the end of the command to the end of the process, against 0.1 s with
    every object frozen (:func:`gc.freeze`) first. Objects are still freed by
    their reference counts, files closed and the ``atexit`` handlers registered
    before this one (logging's flush among them) still run after it; only
    reference cycles left at exit are not collected, as the interpreter does
    not promise to anyway. Registered by the command line only (the collector
    is the whole process's); it runs after the handlers registered later
    (``atexit`` runs them last in, first out).
    """
    import atexit

    atexit.unregister(gc.freeze)  # once, however often the command line runs in one process (tests)
    atexit.register(gc.freeze)
