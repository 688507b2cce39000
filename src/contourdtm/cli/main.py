"""The click group; subcommands live in their own modules."""
from __future__ import annotations

import click

from .. import __version__
from .._memory import fewer_gc_passes, keep_freed_memory, no_collection_at_exit
from .build import build
from .check import check
from .contours import contours
from .demo import demo
from .qc import qc


@click.group(context_settings=dict(help_option_names=["-h", "--help"]))
@click.version_option(__version__, prog_name="contourdtm")
def cli():
    """Contour lines to a medial-axis TIN and a gridded DTM.

    The method of A. H. J. Christensen, "Fitting a Triangulation to Contour
    Lines": no triangle crosses a contour, none has its three vertices on one
    contour, and the DTM replicates the source contours.
    """
    keep_freed_memory()  # large arrays reused, not faulted in afresh (see contourdtm._memory)
    fewer_gc_passes()  # the collector's thresholds raised (ditto)
    no_collection_at_exit()  # the interpreter's teardown without its whole-heap collections (ditto)


cli.add_command(build)
cli.add_command(check)
cli.add_command(contours)
cli.add_command(demo)
cli.add_command(qc)
