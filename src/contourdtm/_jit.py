"""Compiled kernels that run in parallel only where the work is large.

numba compiles a ``parallel=True`` kernel several times as slowly as the same loop run serially (its
parfor passes, and a gufunc per ``prange``), and more slowly still with helpers inlined into it
(``inline="always"``, numba's inlining of their IR): a new install's first ``contourdtm demo`` spent
most of its minute or two there, on inputs where two threads save milliseconds. :func:`kernel` makes
two kernels of one function, a serial one and a parallel one, each compiled (and cached) the first
time it is called: the parallel one runs when the call's work (``work(*args)``, e.g. the number of
triangles) is at least :data:`PARALLEL_WORK`, the serial one otherwise. Both run the same loops
(``numba.prange`` is ``range`` in the serial one), and the kernels so made write disjoint outputs in
each iteration, so the two give the same result: the one chosen changes the time only. They are
called from Python, not from compiled code (which would compile both).

Their helpers take ``inline=inline_in_parallel``: inlined into the parallel kernel, where the work is
large and the calls' cost would show (an inlined helper sees the loop's arrays, not their copies per
call: the footprint of a TIN takes twice as long with its helpers called), and called from the
serial one, which compiles in a tenth of the time.

numba itself is imported on the first call of a kernel, not with the modules (``import numba`` and
its first compilation or cache load cost a run about a second, and a command that calls no kernel
need not pay it): the modules import :data:`numba` from here, a stand-in, and decorate with its
``numba.njit`` (or :func:`kernel`), which defers ``numba.njit`` until a kernel is first called. A
kernel's helpers and ``numba.prange`` are looked up in its module's globals when it compiles, so the
first call puts every deferred function of every module so far in place at once (:func:`_make`):
its dispatcher in the globals where the deferred one was, and the real numba module for the
stand-in; after that, a call of a deferred function is one more Python call to its dispatcher.
"""
from __future__ import annotations

import functools
import importlib
import threading
import types

__all__ = ["numba", "kernel", "inline_in_parallel", "PARALLEL_WORK"]

_PARALLEL = "_parallel"  # the suffix of the parallel kernels' names

#: The work (elements, cells) from which a :func:`kernel` runs its parallel version.
PARALLEL_WORK = 1 << 20


def _renamed(f, suffix):
    """A copy of function ``f`` named with ``suffix`` (numba's cache names its files by the function's
    qualified name and keys them by its bytecode, not by the options: two kernels of one function
    need two names)."""
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + suffix, f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + suffix
    g.__module__ = f.__module__
    g.__doc__ = f.__doc__
    g.__kwdefaults__ = f.__kwdefaults__
    return g


class _Deferred:
    """``numba.njit(**options)(f)``, made on its first call (or attribute: ``py_func``, ``signatures``...)
    with every other deferred function so far (:func:`_make`); called as its dispatcher."""

    def __init__(self, f, options):
        functools.update_wrapper(self, f)
        self._f, self._options, self._dispatcher = f, options, None

    def __call__(self, *args, **kwargs):
        if self._dispatcher is None:
            _make()
        return self._dispatcher(*args, **kwargs)

    def __getattr__(self, name):  # the dispatcher's attributes (those not found on this object)
        if name.startswith("_"):
            raise AttributeError(name)
        if self._dispatcher is None:
            _make()
        return getattr(self._dispatcher, name)

    def __reduce__(self):  # pickled as a reference to the module's function, as numba's dispatchers are
        return _module_attribute, (self.__module__, self.__qualname__)

    def __repr__(self):
        return f"<deferred numba kernel {self.__module__}.{self.__qualname__}>"


def _module_attribute(module, qualname):
    obj = importlib.import_module(module)
    for name in qualname.split("."):
        obj = getattr(obj, name)
    return obj


_pending: list = []  # the deferred functions not made yet
_modules: dict = {}  # id -> the globals of each module with deferred functions
_lock = threading.RLock()
_numba = None  # the numba module, once imported


def _make():
    """Import numba (once), make the pending deferred functions' dispatchers and put them in place in the
    globals of the modules (and the real numba for the stand-in :data:`numba`), before any of them
    compiles; returns the numba module."""
    global _numba
    with _lock:
        if _numba is None:
            import numba as real  # here, not with this module: see the module's docstring

            # numba starts its threads at the first parallel kernel called from Python (or at
            # get_num_threads, which does it and nothing else); a parallel kernel reached first from a
            # serial compiled one (as _sorting.group's is) would find none and crash the process.
            real.get_num_threads()
            _numba = real
        if _pending:
            made = {id(d): (d, _numba.njit(**d._options)(d._f)) for d in _pending}
            _pending.clear()
            for g in _modules.values():
                if g.get("numba") is numba:
                    g["numba"] = _numba
                for name, v in list(g.items()):
                    if type(v) is _Deferred and id(v) in made:
                        g[name] = made[id(v)][1]
            for d, dispatcher in made.values():  # last: a thread that sees one made finds all in place
                d._dispatcher = dispatcher
        return _numba


def _defer(f, options):
    d = _Deferred(f, options)
    with _lock:
        _pending.append(d)
        _modules[id(f.__globals__)] = f.__globals__
    return d


class _Numba(types.ModuleType):
    """The stand-in for the numba module in the modules with kernels: ``njit`` defers (see the module's
    docstring); any other attribute is the real numba's, imported then."""

    def njit(self, f=None, **options):
        """``numba.njit``, deferred: ``@numba.njit(**options)`` (or bare ``@numba.njit``)."""
        if f is None:
            return lambda g: _defer(g, options)
        return _defer(f, options)

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(_make(), name)


#: The stand-in for numba: ``from ._jit import numba``, then ``@numba.njit(...)`` and ``numba.prange``
#: in the kernels as with the real one, which is in its place by the time they compile.
numba = _Numba("numba", "contourdtm's stand-in for numba, which it imports on the first call of a kernel")


def inline_in_parallel(expr, caller_ir, callee_ir):
    """numba's ``inline=`` cost model of the helpers of :func:`kernel`\'s kernels: inline the helper into
    a parallel kernel (and the helpers it calls, which are then in the kernel), call it from any
    other function."""
    return caller_ir.func_id.func_qualname.endswith(_PARALLEL)


def kernel(work, **options):
    """Decorator: the function as a serial and a parallel numba kernel (``cache=True``, ``options``),
    called through one Python function that picks the parallel one when ``work(*args)`` is at least
    :data:`PARALLEL_WORK` (with one thread too: it is the one whose helpers are inlined).

    Parameters
    ----------
    work : callable
        The work of a call, from its arguments.
    **options
        Further options of ``numba.njit`` (``nogil``, ``error_model``).

    Returns
    -------
    callable
        Its ``serial`` and ``parallel`` attributes are the two kernels.
    """
    def decorate(f):
        serial = _defer(f, dict(cache=True, **options))
        parallel = _defer(_renamed(f, _PARALLEL), dict(cache=True, parallel=True, **options))

        @functools.wraps(f)
        def call(*args):
            if work(*args) >= PARALLEL_WORK:
                return parallel(*args)
            return serial(*args)

        call.serial, call.parallel = serial, parallel
        return call

    return decorate
