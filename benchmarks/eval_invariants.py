"""Check the paper's invariants on every case of the evaluation harness.

Usage: python benchmarks/eval_invariants.py RESULTS_DIR
(RESULTS_DIR is the --out folder of ../shared/eval/evaluate.py: it holds
<case>/grid_template.tif and <case>/ci<CI>/contours.gpkg.)

For each case: build the TIN as `contourdtm build --like` does (the contours repaired and
checked, sampled at the median segment, at least the cell), then assert
(tests/conftest.py:check_invariants): no TIN edge crosses a contour, no
triangle has its three vertices on one contour (of the smooth surface's four
triangles for each one, made), every input contour vertex is
a TIN vertex with its level, and every grid cell lies within the levels of its
face (within one interval of the level of a one-level face).
"""
import glob
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

import contourdtm  # noqa: E402
from conftest import check_invariants  # noqa: E402
from contourdtm.pipeline import default_spacing, prepare_contours  # noqa: E402

root = sys.argv[1]
for gpkg in sorted(glob.glob(os.path.join(root, "*", "ci*", "contours.gpkg"))):
    case_dir = os.path.dirname(os.path.dirname(gpkg))
    like = os.path.join(case_dir, "grid_template.tif")
    t0 = time.perf_counter()
    cs = contourdtm.read_contours(gpkg, field="ELEV")
    spec = contourdtm.read_grid_spec(like)
    # as the CLI builds it: repaired and checked, at the scale of the median segment (at least the cell), not densified
    cell = min(spec.resolution)
    cs = prepare_contours(cs, spec.bounds, snap_tolerance=cell)
    tin = contourdtm.build_tin(cs, frame=spec.bounds, spacing=default_spacing(cs, cell), densify=0.0)
    t1 = time.perf_counter()
    try:
        check_invariants(tin, cs.geometries(), cs.levels, grid=tin.grid(like=spec))
        status = "ok"
    except AssertionError as e:
        status = "FAILED: " + str(e).splitlines()[0]
    print(f"{os.path.relpath(gpkg, root)}: {tin.stats['n_triangles']} triangles, build {t1 - t0:.1f} s, "
          f"check {time.perf_counter() - t1:.1f} s: {status}", flush=True)
