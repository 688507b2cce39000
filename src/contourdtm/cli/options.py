"""Options shared by the subcommands, and the error handling they all use."""
from __future__ import annotations

import functools
import logging
import sys

import click

from ..errors import ContourDTMError, InputError

log = logging.getLogger("contourdtm")


def verbosity(f):
    """-v (repeatable) and -q, mapped to the logging level."""
    f = click.option("-q", "--quiet", is_flag=True, help="Only errors.")(f)
    f = click.option("-v", "--verbose", count=True, help="More messages (-vv: debugging).")(f)
    return f


def setup_logging(verbose: int, quiet: bool):
    level = logging.ERROR if quiet else {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)
    root = logging.getLogger("contourdtm")
    root.handlers[:] = []
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    root.addHandler(h)
    root.setLevel(level)
    root.propagate = False


field_opt = click.option("--field", "field", default=None, metavar="NAME",
                         help="Elevation attribute (default: the one numeric field named like ELEV, elevation, Z, "
                              "height, CONTOUR, propertyValue; else the Z of 3D lines).")
layer_opt = click.option("--layer", default=None, metavar="NAME", help="Layer of a file with several layers.")
overwrite_opt = click.option("--overwrite", is_flag=True, help="Replace existing outputs.")
interval_opt = click.option("--interval", type=float, default=None, help="Contour interval (default: detected).")

#: The repair classes ``--refuse`` takes (:data:`contourdtm.repair.CLASSES` but the merge of vertices within
#: floating-point noise, which nothing refuses).
REFUSABLE = ("self", "overlap", "touch", "join", "cross", "gap", "frame", "ring")


def repair_opts(f):
    """--refuse, --repair-tolerance and --thin-tolerance: the repairs of ``build`` and ``check``
    (:func:`repair_kwargs`)."""
    f = click.option("--thin-tolerance", type=float, default=None, metavar="D",
                     help="Thin the vertices along each contour within this (default: build's fraction of the cell; "
                     "0: keep every vertex). Each vertex dropped lies within it of a TIN edge at its level; a ring no wider "
                     "than it is kept as a vertex at its level.")(f)
    f = click.option("--repair-tolerance", type=float, default=None, metavar="D",
                     help="Map units (default: the cell size): a loop a line makes of itself smaller than this is "
                     "dropped; a stretch moved off a contour it crossed stays a hundredth of it away.")(f)
    f = click.option("--refuse", "refuse", multiple=True, metavar="CLASS", type=click.Choice(REFUSABLE),
                     help="Refuse this class of repair (repeatable; the classes: docs/repairs.md).")(f)
    return f


def repair_kwargs(cell: float, *, snap_tolerance=None, repair_tolerance=None, thin_tolerance=None, strict=False,
                  refuse=()) -> dict:
    """The keyword arguments of :func:`contourdtm.pipeline.prepare_contours` from the options of
    :func:`repair_opts`, ``--snap-tolerance`` and ``--strict``, with ``build``'s defaults for those not
    given (:func:`contourdtm.pipeline.repair_tolerances`; ``--strict`` adds
    :data:`contourdtm.pipeline.STRICT` to ``--refuse``).

    Raises
    ------
    InputError
        A negative tolerance, named by its option.
    """
    from ..pipeline import STRICT, repair_tolerances

    for name, v in (("--snap-tolerance", snap_tolerance), ("--repair-tolerance", repair_tolerance),
                    ("--thin-tolerance", thin_tolerance)):
        if v is not None and not v >= 0:
            raise InputError(f"{name} must be 0 or more, not {v:g}")
    return dict(repair_tolerances(cell, snap_tolerance, repair_tolerance, thin_tolerance),
                refuse=tuple(refuse or ()) + (STRICT if strict else ()))


def _terminated(signum, frame):
    """SIGTERM (``kill``, ``timeout``, a scheduler ending a job): leave as SIGINT does, through the
    ``finally`` blocks, so that the atomic writes remove their temporary files."""
    raise SystemExit(128 + signum)


def handle_errors(f):
    """Bad input: one line, exit status 2, no traceback; nothing half-written (also when the
    process is terminated: SIGTERM exits with status 143, its temporary files removed). Out of
    memory is told the same way, with status 2 (the input is too large for the run as set up: a
    smaller tile or less of it may fit), naming the stage when the stage said which it was."""
    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        import signal
        import threading

        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _terminated) if main else None
        try:
            return f(*args, **kwargs)
        except InputError as e:
            click.echo(f"Error: {e}", err=True)
            sys.exit(2)
        except ContourDTMError as e:
            click.echo(f"Error: {e}", err=True)
            sys.exit(1)
        except MemoryError as e:
            what = str(e)
            # a stage that knows it ran out says so ("out of memory in the contour fit ..."); numpy's
            # errors say what they could not allocate
            if not what.startswith("out of memory"):
                what = f"out of memory ({what})" if what else "out of memory"
            click.echo(f"Error: {what}", err=True)
            sys.exit(2)
        except (click.exceptions.Exit, click.ClickException, SystemExit, KeyboardInterrupt):
            raise
        except Exception as e:  # noqa: BLE001
            if log.isEnabledFor(logging.DEBUG):
                raise
            click.echo(f"Error: internal error: {type(e).__name__}: {e} (run with -vv for details)", err=True)
            sys.exit(1)
        finally:
            if main:
                signal.signal(signal.SIGTERM, previous)
    return wrapper
