"""pipeline.py: the whole method on a map frame that cuts the terrain.

The frame has no elevation: frame points get theirs from the faces they lie
in (heights.py), so that the DTM reaches the frame with no nodata, no cliff,
and stays within one interval of the nearest level. And what is inside the
map must not depend on where the frame is: the same contour lines, clipped
by a smaller frame, give the same DTM away from the new frame.

"Away" is a margin of ``K_MARGIN`` band widths, the band width being the
mean distance between adjacent contours of the surface: ``interval / mean
|grad z|`` (by the coarea formula that is the contour-length weighted mean of
the local spacing ``interval / |grad z|``).
"""
from itertools import pairwise

import numpy as np
import pytest
import shapely
from affine import Affine
from conftest import contour_polygons, contour_surface

import contourdtm

L, IV, N, SPACING, CELL = 1000.0, 10.0, 100, 5.0, 10.0
#: "a few band widths": the margin from the new frame beyond which the clipped
#: run must equal the full one
K_MARGIN = 3.0
#: ... to within this fraction of the interval
TOL = 0.01
#: Issue 33, goal 6: beyond this many band widths from the new frame, the clipped run equals the full
#: one to a p99 and a max of these fractions of the interval
GOAL_MARGIN, GOAL_P99, GOAL_MAX = 5.0, 0.01, 0.05


def tilted_hills(X, Y):
    """A tilted plane with two Gaussian hills (closed tops)."""
    return (100 + 0.05 * X + 0.02 * Y + 40 * np.exp(-((X - 350) ** 2 + (Y - 600) ** 2) / (2 * 120 ** 2))
            + 25 * np.exp(-((X - 700) ** 2 + (Y - 300) ** 2) / (2 * 90 ** 2)))


def saddle(X, Y):
    """A saddle (saddle point at (458, 450)), its four one-level corners on the frame."""
    u, v = (X - 500) / 500, (Y - 450) / 500
    return 200 + 60 * (u * u - v * v) + 10 * u


def pit(X, Y):
    """A tilted plane with a Gaussian pit (closed depressions)."""
    return 150 + 0.03 * X - 45 * np.exp(-((X - 400) ** 2 + (Y - 500) ** 2) / (2 * 150 ** 2))


def random_gaussians(X, Y):
    """A fixed-seed random sum of Gaussian hills and pits on a gentle plane."""
    rng = np.random.default_rng(7)
    z = 100 + 0.01 * X
    for _ in range(8):
        cx, cy = rng.uniform(0, L, 2)
        s, a = rng.uniform(80, 200), rng.uniform(-40, 40)
        z = z + a * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * s * s))
    return z


def band_width(f):
    """Mean distance between adjacent contours: interval / mean |grad z|."""
    x = np.linspace(0, L, 401)
    X, Y = np.meshgrid(x, x)
    gy, gx = np.gradient(f(X, Y), x, x)
    return IV / float(np.mean(np.hypot(gx, gy)))


# (surface, clipped frame): 30 % off one side, off two sides, and frames that
# cut through a closed top or depression
CASES = {
    "hills-right": (tilted_hills, (0, 0, 700, 1000)),  # through the hill at (700, 300)
    "hills-top-left": (tilted_hills, (300, 0, 1000, 700)),
    "hills-cut-top": (tilted_hills, (0, 0, 1000, 600)),  # through the hill at (350, 600)
    "saddle-right": (saddle, (0, 0, 700, 1000)),
    "saddle-top-left": (saddle, (300, 0, 1000, 700)),
    "pit-bottom": (pit, (0, 300, 1000, 1000)),
    "pit-cut": (pit, (250, 0, 1000, 1000)),  # through the rings around the pit at (400, 500)
    "random-right": (random_gaussians, (0, 0, 700, 1000)),
    "random-top-left": (random_gaussians, (300, 0, 1000, 700)),
    "saddle-bottom": (saddle, (0, 300, 1000, 1000)),
    "random-top": (random_gaussians, (0, 0, 1000, 600)),
}

#: Known cases where the clipped run differs by more than TOL: the new frame
#: cuts off a contour that closed a face (the heights of its branches, the
#: paper's Fig. 7, depend on it).
FACE_CUT = {
    "saddle-bottom": "the new frame cuts off the 190 contour that closes the saddle's face below: its branch "
                     "between the two 200 contours hangs from the upper main line only (0.27 interval at the "
                     "saddle point, 2.8 mean band widths from the new frame)",
}


def _distance_to_new_sides(X, Y, clip):
    """Distance of points to the sides of ``clip`` that are not sides of the full frame."""
    x0, y0, x1, y1 = clip
    d = np.full(X.shape, np.inf)
    for new, dist in ((x0 > 0, X - x0), (y0 > 0, Y - y0), (x1 < L, x1 - X), (y1 < L, y1 - Y)):
        if new:
            d = np.minimum(d, dist)
    return d


@pytest.fixture(scope="module", params=list(CASES), ids=list(CASES))
def clipped_case(request):
    f, clip = CASES[request.param]
    geoms, levels, frame = contour_surface(f, N, L, IV)
    full = contourdtm.build_tin(geoms, levels, frame=frame, spacing=SPACING)
    part = contourdtm.build_tin(geoms, levels, frame=clip, spacing=SPACING)
    x0, y0, x1, y1 = clip
    shape = (round((y1 - y0) / CELL), round((x1 - x0) / CELL))
    t = Affine(CELL, 0.0, x0, 0.0, -CELL, y1)  # the same cells for both
    g_full = full.grid(transform=t, shape=shape).values
    g_part = part.grid(transform=t, shape=shape).values
    xs = x0 + CELL * (np.arange(shape[1]) + 0.5)
    ys = y1 - CELL * (np.arange(shape[0]) + 0.5)
    X, Y = np.meshgrid(xs, ys)
    return {"name": request.param, "clip": clip, "geoms": geoms, "levels": levels, "g_full": g_full,
            "g_part": g_part, "X": X, "Y": Y, "bw": band_width(f)}


def _profile(err, dist, bw):
    """max and 99th percentile of err in bands of distance (in band widths)."""
    out = []
    edges = [0, 1, 2, 3, 5, np.inf]
    for a, b in pairwise(edges):
        m = (dist >= a * bw) & (dist < b * bw)
        if m.any():
            out.append(f"[{a:g},{b:g}) bw: max {err[m].max():.4f} p99 {np.percentile(err[m], 99):.4f}")
    return "; ".join(out)


def test_clipped_frame_equals_full_run_beyond_five_band_widths(clipped_case):
    """Issue 33, goal 6, on every case, the clips through saddle faces too."""
    c = clipped_case
    err = np.abs(c["g_part"] - c["g_full"]) / IV
    far = _distance_to_new_sides(c["X"], c["Y"], c["clip"]) > GOAL_MARGIN * c["bw"]
    if far.sum() < 200:  # the 1 km map is only a few band widths wide here
        pytest.skip(f"{far.sum()} cells beyond {GOAL_MARGIN:g} band widths: the three-band-width test holds it")
    assert np.isfinite(err[far]).all()
    assert np.percentile(err[far], 99) <= GOAL_P99 and err[far].max() <= GOAL_MAX, (
        f"{c['name']}: p99 {np.percentile(err[far], 99):.4f}, max {err[far].max():.4f} of the interval")


def test_clipped_frame_equals_full_run_away_from_the_new_frame(clipped_case, request):
    """Stricter than the goal: to a hundredth of the interval, from three band widths on."""
    c = clipped_case
    if c["name"] in FACE_CUT:
        request.applymarker(pytest.mark.xfail(reason=FACE_CUT[c["name"]], strict=True))
    err = np.abs(c["g_part"] - c["g_full"]) / IV
    dist = _distance_to_new_sides(c["X"], c["Y"], c["clip"])
    far = dist > K_MARGIN * c["bw"]
    assert far.sum() > 0.2 * far.size
    assert np.isfinite(err[far]).all()
    assert err[far].max() <= TOL, (f"{c['name']}: band width {c['bw']:.0f} m, |clipped - full| / interval "
                                   f"by distance from the new frame: {_profile(err, dist, c['bw'])}")


def test_clipped_frame_no_nodata_no_cliff(clipped_case):
    c = clipped_case
    g = c["g_part"]
    # no nodata: every cell of the clipped map has a value
    assert np.isfinite(g).all(), f"{np.isnan(g).sum()} cells without value"
    # no cliff at the frame: the step from a rim cell to its inner neighbour
    # is no larger than the steps between neighbouring cells elsewhere
    rim = np.r_[g[0] - g[1], g[-1] - g[-2], g[:, 0] - g[:, 1], g[:, -1] - g[:, -2]]
    inner = np.r_[np.diff(g[1:-1, 1:-1], axis=0).ravel(), np.diff(g[1:-1, 1:-1], axis=1).ravel()]
    typical = np.percentile(np.abs(inner), 99)
    assert np.abs(rim).max() <= min(IV, 2 * typical), (
        f"{c['name']}: rim step {np.abs(rim).max() / IV:.3f} interval, inner steps p99 {typical / IV:.3f}")
    # no flat rim: the surface still slopes towards the frame
    assert (np.abs(rim) < 1e-9).mean() < 0.02, f"{c['name']}: {(np.abs(rim) < 1e-9).mean():.3f} of the rim is flat"
    # within one interval of the nearest level: between the levels of a face
    # bounded by two, less than one interval from the level of a face bounded
    # by one (also along the frame)
    X, Y = c["X"], c["Y"]
    for poly, lv in contour_polygons(c["geoms"], c["levels"], c["clip"]):
        m = shapely.contains_xy(poly, X, Y)
        if not m.any() or len(lv) == 0:
            continue
        v = g[m]
        if len(lv) >= 2:
            assert (v >= lv[0] - 1e-9).all() and (v <= lv[-1] + 1e-9).all(), (c["name"], lv, v.min(), v.max())
        else:
            assert (np.abs(v - lv[0]) < IV).all(), (c["name"], lv, v.min(), v.max())


def test_densify_only_when_asked():
    """By default the contours' own vertices are the sample (refined where the Medial Axis needs it);
    ``densify`` (and an explicit ``spacing``) first splits every longer segment."""
    rings = [shapely.Point(500, 500).buffer(r, 8).exterior for r in (100, 200, 300, 400)]
    levels = [140.0, 130.0, 120.0, 110.0]
    frame = (0, 0, 1000, 1000)
    own = contourdtm.build_tin(rings, levels, frame=frame)
    dense = contourdtm.build_tin(rings, levels, frame=frame, densify=10.0)
    assert own.stats["spacing"] == dense.stats["spacing"]  # the same scale: the median segment
    for tin in (own, dense):
        c = tin.vertex_kind == contourdtm.tin.CONTOUR_VERTEX
        # every input vertex is in the TIN with its level
        for ring, lv in zip(rings, levels):
            pts = np.asarray(ring.coords)[:-1]
            d = np.hypot(*(tin.xy[c][None, :, :] + tin.origin - pts[:, None, :]).transpose(2, 0, 1))
            hit = d.argmin(axis=1)
            assert d[np.arange(len(pts)), hit].max() < 1e-9
            np.testing.assert_array_equal(tin.z[c][hit], lv)
    for tin in (dense, contourdtm.build_tin(rings, levels, frame=frame, spacing=10.0)):
        seg = tin.faces.seg
        assert np.hypot(*(tin.faces.points[seg[:, 1]] - tin.faces.points[seg[:, 0]]).T).max() <= 10.0 + 1e-9
    seg = own.faces.seg
    assert np.hypot(*(own.faces.points[seg[:, 1]] - own.faces.points[seg[:, 0]]).T).max() > 10.0
    n_own, n_dense = ((t.vertex_kind == contourdtm.tin.CONTOUR_VERTEX).sum() for t in (own, dense))
    assert n_own < n_dense
