"""contourdtm._jit: kernels compiled serial and parallel, the parallel one run where the work is large."""
import numba
import numpy as np
import pytest

import contourdtm
from contourdtm import _jit
from contourdtm._jit import kernel
from contourdtm.grid import grid_tin

from conftest import contour_surface


@kernel(lambda a, out: len(a))
def _twice(a, out):
    for i in numba.prange(len(a)):
        out[i] = 2.0 * a[i]


def test_kernel_runs_the_serial_one_below_the_work(monkeypatch):
    a = np.arange(10.0)
    small = np.empty(10)
    _twice(a, small)
    assert _twice.serial.signatures and not _twice.parallel.signatures
    monkeypatch.setattr(_jit, "PARALLEL_WORK", 10)
    large = np.empty(10)
    _twice(a, large)
    assert bool(_twice.parallel.signatures) == (numba.get_num_threads() > 1)
    np.testing.assert_array_equal(small, 2.0 * a)
    np.testing.assert_array_equal(large, small)


def _build(f):
    geoms, levels, frame = contour_surface(f, 60, 1000.0, 10.0)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=10.0)
    return tin, grid_tin(tin, resolution=7.0, bounds=frame)


@pytest.mark.slow
def test_parallel_kernels_give_the_serial_result(monkeypatch):
    """Every kernel of :func:`contourdtm._jit.kernel` run parallel (work 0 is large) gives the TIN and
    the grid that the serial ones give (compiles the parallel kernels: a minute without a cache)."""
    def f(x, y):
        return 60 * np.exp(-((x - 400) ** 2 + (y - 600) ** 2) / 9e4) + 0.05 * x + 20 * np.sin(y / 150)

    tin1, grid1 = _build(f)
    monkeypatch.setattr(_jit, "PARALLEL_WORK", 0)
    tin2, grid2 = _build(f)
    for a in ("xy", "z", "triangles", "vertex_kind", "vertex_line", "axis_z", "axis_kind", "breaks"):
        np.testing.assert_array_equal(getattr(tin1, a), getattr(tin2, a))
    np.testing.assert_array_equal(grid1.values, grid2.values)


def _run(code):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()


def test_numba_is_imported_at_the_first_kernel_call():
    """The modules with kernels import numba's stand-in and defer their kernels; the first call imports
    numba and puts the dispatchers (and numba) in the modules' globals, where a kernel that calls a
    deferred helper finds it (group calls _group). (contourdtm.heights still imports numba itself.)"""
    out = _run("import sys, numpy as np\n"
               "from contourdtm import _sorting\n"
               "print(type(_sorting.group).__name__, type(_sorting.numba).__name__)\n"
               "order, start = _sorting.group(np.array([2, 0, 1, 0]), 3)\n"
               "print(type(_sorting.group).__name__, type(_sorting.numba).__name__, order.tolist() == [1, 3, 2, 0])\n")
    assert out == ["_Deferred", "_Numba", "CPUDispatcher", "module", "True"]


def test_deferred_kernels_look_like_their_functions():
    from contourdtm import _sorting
    assert _sorting.group.__name__ == "group" and _sorting.group.__doc__.startswith("A stable counting sort")
    assert callable(_sorting.group.py_func)  # the dispatcher's attribute, through the deferred one


def test_speed_first_run_records_the_compiles(tmp_path):
    """benchmarks/speed.py --first-run's first demo runs under COMPILE_TIMES: here a command with no kernel
    to compile (``--help``), and a kernel compiled outside the cache, which it records."""
    import importlib.util
    import json
    import subprocess
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(bench))
    try:
        spec = importlib.util.spec_from_file_location("speed_for_test", bench / "speed.py")
        speed = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(speed)
    finally:
        sys.path.remove(str(bench))
    out = tmp_path / "c.json"
    subprocess.run([sys.executable, "-c", speed.COMPILE_TIMES, out, "--help"], check=True, capture_output=True)
    assert json.loads(out.read_text()) == {"own": {}, "total": {}, "variants": {}}
    code = speed.COMPILE_TIMES.replace("from contourdtm.cli.main import cli\ncli(prog_name=\"contourdtm\")\n",
                                       "import numba\nnumba.njit(lambda a: a + 1)(1.5)\n")
    subprocess.run([sys.executable, "-c", code, out], check=True, capture_output=True)
    rec = json.loads(out.read_text())
    assert any(k.endswith("<lambda>") for k in rec["own"]) and rec["variants"]
