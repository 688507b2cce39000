"""The build's one step beyond pyproject.toml: numba's caches of the demo's kernels, made at build time.

After build_py has copied the package into the build's lib directory, ``contourdtm._warmup`` runs the
demo there in a subprocess (numba only, no compiler), so that numba writes its caches into that
directory's ``__pycache__`` folders, which the wheel then holds: a new install's first ``contourdtm
demo`` loads them instead of compiling (about 45 s on two cores). Skipped for editable installs and
when ``CONTOURDTM_NO_WARMUP`` is set; if the warm-up fails, the build goes on without caches and
says so (pip shows it with ``-v``).
"""
import os
import subprocess
import sys
import tempfile

from setuptools import setup
from setuptools.command.build_py import build_py

TIMEOUT = 1200  # seconds; the warm-up takes about a minute on two cores


def _caches(lib):
    for root, _, files in os.walk(os.path.join(lib, "contourdtm")):
        if os.path.basename(root) == "__pycache__":
            for name in files:
                if name.endswith((".nbi", ".nbc")) or ".nbi.tmp" in name or ".nbc.tmp" in name:
                    yield os.path.join(root, name)


def _remove_caches(lib):
    for p in list(_caches(lib)):
        os.remove(p)


def warm_up(lib):
    """The demo's numba caches in ``lib`` (the build's lib directory); True if made."""
    lib = os.path.abspath(lib)
    _remove_caches(lib)  # none left from an earlier build
    # lib first; the rest of the path kept (pip's isolated build environment is on it)
    path = os.pathsep.join([lib] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    env = dict(os.environ, PYTHONPATH=path, PYTHONDONTWRITEBYTECODE="1", MPLBACKEND="Agg")
    for k in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT", "NUMBA_CACHE_LOCATOR_CLASSES", "PYTHONSTARTUP"):
        env.pop(k, None)  # the caches must be numba's in-tree ones, beside the sources
    try:
        with tempfile.TemporaryDirectory(prefix="contourdtm-warmup-") as tmp:
            env["MPLCONFIGDIR"] = os.path.join(tmp, "mpl")
            r = subprocess.run([sys.executable, "-c", "from contourdtm._warmup import main; main()",
                                os.path.join(tmp, "demo")], cwd=tmp, env=env, timeout=TIMEOUT,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"exit status {r.returncode}:\n{r.stdout[-3000:]}")
        if not any(p.endswith(".nbi") for p in _caches(lib)):
            raise RuntimeError(f"no cache written:\n{r.stdout[-3000:]}")
        print(r.stdout.strip())
        return True
    except Exception as e:  # any failure: no caches, the install goes on
        _remove_caches(lib)
        print(f"WARNING: contourdtm: numba's caches were not built ({type(e).__name__}: {e}); the first "
              f"run after the install will compile its kernels", file=sys.stderr)
        return False


class BuildPyWithCaches(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False) or os.environ.get("CONTOURDTM_NO_WARMUP"):
            return
        warm_up(self.build_lib)


if __name__ == "__main__":  # as setuptools' build backend runs it (tests import it)
    setup(cmdclass={"build_py": BuildPyWithCaches})
