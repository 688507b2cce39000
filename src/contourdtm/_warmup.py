"""numba's caches of the demo's kernels and the repairs', built at install time (``setup.py``'s build
step) and shipped.

``setup.py`` runs :func:`main` in a subprocess with the build's lib directory first on the path: it
runs ``contourdtm demo`` into a temporary folder, so that numba compiles the kernels the demo calls
and caches them (``cache=True``) beside their sources, in the build's ``__pycache__`` folders, which
the wheel then holds; a new install's first demo loads them instead of compiling.

numba accepts a cache index (``*.nbi``) only if it holds its source file's stamp: recent numba's (0.68) is
the sha256 of the source's content, which pip keeps (it writes the wheel's files with the install's
time, not the build's). Older numba stamps the source's ``(mtime, size)``, which would not match
after an install: :func:`check_indexes` removes such indexes (no caches shipped, numba compiles at
the first run as without them). numba also checks its version (the index's first record), and keys
each kernel by the CPU (name and features), the Python version, the signature and the bytecode: on
another CPU, another numba or with other argument types, numba compiles as it does without caches.
"""
from __future__ import annotations

import os
import pickle
import sys

__all__ = ["main", "check_indexes", "repair_kernels"]

_HERE = os.path.dirname(os.path.abspath(__file__))  # the package's folder


def check_indexes(package=_HERE):
    """The numba cache indexes under ``package`` that an install can use (stamped with their source's
    content hash), as paths; the others are removed with their data files."""
    kept = []
    for root, _, files in os.walk(package):
        if os.path.basename(root) != "__pycache__":
            continue
        for name in sorted(files):
            if not name.endswith(".nbi"):
                continue
            index = os.path.join(root, name)
            with open(index, "rb") as f:
                pickle.load(f)  # numba's version
                stamp, _ = pickle.loads(f.read())
            if isinstance(stamp, bytes):  # a content hash: the same after pip writes the file
                kept.append(index)
                continue
            base = name[: -len(".nbi")]
            for other in files:
                if other == name or (other.startswith(base + ".") and other.endswith(".nbc")):
                    os.remove(os.path.join(root, other))
    return kept


def repair_kernels():
    """Call the repairs' kernels (:mod:`contourdtm.repair.polyline`) once, with the argument types the
    repairs give them: the demo's clean map needs no repair, and a user's first digitized map would
    otherwise compile them."""
    import numpy as np

    from .repair.polyline import cumulative, interpolate, locate

    c = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    cum = cumulative(c)
    locate(c, c, cum, distance=True)
    interpolate(c, cum, np.array([0.5]))


def main(argv=None):
    """``python -c "from contourdtm._warmup import main; main()" OUTDIR``: the demo into OUTDIR and the
    repairs' kernels (:func:`repair_kernels`), then the indexes of the caches they made checked
    (:func:`check_indexes`); returns their number."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        raise SystemExit("usage: contourdtm._warmup OUTDIR")
    from .cli.main import cli

    cli.main(["demo", "-o", argv[0], "-q"], prog_name="contourdtm", standalone_mode=False)
    repair_kernels()
    n = len(check_indexes())
    import numba

    print(f"contourdtm warm-up: {n} numba cache indexes in {_HERE} (numba {numba.__version__})")
    return n


if __name__ == "__main__":
    main()
