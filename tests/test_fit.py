"""raster/fit.py: the grid fitted to the contours (bilinear replication of the contour vertices),
by its dual system, its primal one in batches, or conjugate gradients."""
import numpy as np
import pytest

import contourdtm
from contourdtm.grid import grid_tin, spec_from_bounds


def _bowl_case(interval=10.0, cell=10.0):
    """A bowl (its slope changes at every contour): contours from contourpy, the TIN, a grid spec."""
    import sys
    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    from conftest import contour_surface

    def bowl(X, Y):
        return ((X - 503.0) ** 2 + (Y - 497.0) ** 2) / 1500.0
    geoms, levels, frame = contour_surface(bowl, 100, 1000.0, interval)
    cs = contourdtm.from_lines(geoms, levels)
    tin = contourdtm.build_tin(cs, frame=frame, spacing=cell / 2, surface="linear")
    return cs, tin, spec_from_bounds(frame, cell)


def _vertex_misfit(values, spec, cs):
    from contourdtm.qc import sample_bilinear
    xy = cs.coords + cs.origin
    v = sample_bilinear(values, spec, xy[:, 0], xy[:, 1])
    return np.abs(v - cs.levels[cs.line_of_vertex()])


def test_fit_to_contours_replicates_them_and_changes_only_cells_next_to_them():
    from contourdtm.raster.fit import fit_to_contours
    from contourdtm.raster.ranges import cell_range

    cs, tin, spec = _bowl_case()
    raw = grid_tin(tin, like=spec, fit_contours=False, drainage=False).values
    lo, hi, _ = cell_range(tin, spec)
    xy = cs.coords + cs.origin
    fit = fit_to_contours(raw, spec, xy, cs.levels[cs.line_of_vertex()], bounds=(lo, hi))
    before, after = _vertex_misfit(raw, spec, cs), _vertex_misfit(fit, spec, cs)
    ok = np.isfinite(before)
    # the bowl bends at every contour: sampled at centres the grid misses its contours
    assert np.mean(before[ok] > 0.005 * 10) > 0.3
    assert np.mean(after[ok] > 0.005 * 10) < 0.01 and np.nanmax(after) < np.nanmax(before)
    # cells that no contour vertex leans on are not changed
    col, row = ~spec.transform @ (xy[:, 0], xy[:, 1])
    near = np.zeros(spec.shape, bool)
    for dr in (-0.5, 0.5):
        for dc in (-0.5, 0.5):
            r = np.clip(np.floor(row + dr).astype(int), 0, spec.shape[0] - 1)
            c = np.clip(np.floor(col + dc).astype(int), 0, spec.shape[1] - 1)
            near[r, c] = True
    np.testing.assert_array_equal(fit[~near], raw[~near])
    assert ((fit >= lo - 1e-12) & (fit <= hi + 1e-12)).all()


def test_the_robust_fit_replicates_consistent_contours_and_gives_way_to_noise():
    """With its tolerance, the fit still gives back the bowl's contours (their vertices agree with
    each other at the grid's scale); fitted to the same vertices moved by noise of a third of the
    cell, the robust fit leaves the grid nearer the true bowl than least squares does (issue 31)."""
    from contourdtm.raster.fit import FIT_TOLERANCE, fit_to_contours

    cs, tin, spec = _bowl_case()
    raw = grid_tin(tin, like=spec, fit_contours=False, drainage=False).values
    xy, lv = cs.coords + cs.origin, cs.levels[cs.line_of_vertex()]
    robust = fit_to_contours(raw, spec, xy, lv, tolerance=FIT_TOLERANCE * 10)
    after = _vertex_misfit(robust, spec, cs)
    assert np.mean(after[np.isfinite(after)] > 0.005 * 10) < 0.01
    noisy = xy + np.random.default_rng(5).normal(0, 10.0 / 3, xy.shape)
    t = spec.transform
    X, Y = np.meshgrid(t.c + (np.arange(spec.shape[1]) + 0.5) * t.a, t.f + (np.arange(spec.shape[0]) + 0.5) * t.e)
    truth = ((X - 503.0) ** 2 + (Y - 497.0) ** 2) / 1500.0

    def rmse(v):
        return float(np.sqrt(np.nanmean((v - truth) ** 2)))
    plain = fit_to_contours(raw, spec, noisy, lv)
    robust = fit_to_contours(raw, spec, noisy, lv, tolerance=FIT_TOLERANCE * 10)
    assert rmse(robust) < 0.9 * rmse(plain)


def _bowl_fit_args():
    """What :func:`contourdtm.raster.fit.fit_changes` takes, on the bowl."""
    cs, tin, spec = _bowl_case()
    raw = grid_tin(tin, like=spec, fit_contours=False, drainage=False).values
    return raw, spec, cs.coords + cs.origin, cs.levels[cs.line_of_vertex()]


@pytest.mark.parametrize("force", ["FIT_DUAL_PAIRS", "FIT_DUAL_SPARSE"])
def test_fit_over_the_cells_gives_the_dual_solution(monkeypatch, force):
    """A fit whose dual system is too large (more than FIT_DUAL_PAIRS pairs of vertices on shared
    cells) or too dense (more than FIT_DUAL_SPARSE pairs an equation) is solved for its cells by
    conjugate gradients (to FIT_CG_RTOL): the dual's answer, on a small system forced through them."""
    import scipy.sparse.linalg
    from contourdtm.raster import fit

    args = _bowl_fit_args()
    calls = {"splu": [], "pcg": []}
    splu, pcg = scipy.sparse.linalg.splu, fit._pcg

    def counted_splu(m, *a, **k):
        calls["splu"].append(m.shape[0])
        return splu(m, *a, **k)

    def counted_pcg(m, *a, **k):
        calls["pcg"].append(m.shape[0])
        return pcg(m, *a, **k)
    monkeypatch.setattr(scipy.sparse.linalg, "splu", counted_splu)
    monkeypatch.setattr(fit, "_pcg", counted_pcg)

    monkeypatch.setattr(fit, "FIT_DUAL_SPARSE", np.inf)  # the dual, however dense the bowl's vertices
    used, dual = fit.fit_changes(*args)
    assert len(calls["splu"]) == 1 and not calls["pcg"]
    calls["splu"].clear()
    monkeypatch.setattr(fit, force, -1)
    used_p, primal = fit.fit_changes(*args)
    np.testing.assert_array_equal(used_p, used)
    assert not calls["splu"] and calls["pcg"] == [len(used)]  # one system of the cells used
    np.testing.assert_allclose(primal, dual, rtol=0, atol=1e-9)


def test_robust_rounds_factorized_or_by_gradients_agree(monkeypatch):
    """The robust fit's rounds factorize their duals where the fit solves its dual (vertices sparser
    than the cells, FIT_DUAL_SPARSE), else run conjugate gradients on the cells: the same changes."""
    import scipy.sparse.linalg
    from contourdtm.raster import fit

    raw, spec, xy, lv = _bowl_fit_args()
    xy = xy + np.random.default_rng(3).normal(0, 10.0 / 3, xy.shape)  # misfits that the rounds reweight
    calls = {"splu": 0, "pcg": 0}
    splu, pcg = scipy.sparse.linalg.splu, fit._pcg

    def counted_splu(*a, **k):
        calls["splu"] += 1
        return splu(*a, **k)

    def counted_pcg(*a, **k):
        calls["pcg"] += 1
        return pcg(*a, **k)
    monkeypatch.setattr(scipy.sparse.linalg, "splu", counted_splu)
    monkeypatch.setattr(fit, "_pcg", counted_pcg)
    monkeypatch.setattr(fit, "FIT_DUAL_SPARSE", np.inf)
    used, direct = fit.fit_changes(raw, spec, xy, lv, fit.FIT_DAMP, fit.FIT_TOLERANCE * 10)
    assert calls == {"splu": 1 + fit.FIT_ROBUST_ROUNDS, "pcg": 0}
    monkeypatch.setattr(fit, "FIT_DUAL_SPARSE", 0)
    used_g, gradients = fit.fit_changes(raw, spec, xy, lv, fit.FIT_DAMP, fit.FIT_TOLERANCE * 10)
    assert calls == {"splu": 1 + fit.FIT_ROBUST_ROUNDS, "pcg": 1 + fit.FIT_ROBUST_ROUNDS}
    np.testing.assert_array_equal(used_g, used)
    assert np.abs(direct - raw.ravel()[used]).max() > 0.1  # the fit changed the cells
    np.testing.assert_allclose(gradients, direct, rtol=0, atol=1e-6)


def test_fit_conjugate_gradients_stop_at_their_tolerance_or_warn(caplog):
    import scipy.sparse as sp
    from contourdtm.raster.fit import _pcg

    rng = np.random.default_rng(1)
    a = sp.random(300, 200, density=0.02, random_state=rng, format="csr")
    m = (a.T @ a + 0.01 * sp.identity(200)).tocsr()
    b = rng.normal(size=200)
    x = _pcg(m, b, 1e-12, 10_000)
    assert np.linalg.norm(b - m @ x) <= 1e-12 * np.linalg.norm(b)
    np.testing.assert_allclose(x, np.linalg.solve(m.toarray(), b), rtol=0, atol=1e-8 * np.abs(x).max())
    assert not _pcg(m, np.zeros(200), 1e-12, 10).any()
    with caplog.at_level("WARNING", logger="contourdtm"):
        _pcg(m, b, 1e-12, 2)
    assert "stopped after 2 iterations" in caplog.text


def test_fit_out_of_memory_names_the_contour_fit(monkeypatch):
    import scipy.sparse.linalg
    from contourdtm.raster import fit

    args = _bowl_fit_args()

    def no_memory(*a, **k):
        raise MemoryError()
    monkeypatch.setattr(scipy.sparse.linalg, "splu", no_memory)
    monkeypatch.setattr(fit, "FIT_DUAL_SPARSE", np.inf)  # the dual
    with pytest.raises(MemoryError, match=r"out of memory in the contour fit \(\d+ unknowns\)"):
        fit.fit_changes(*args)
    monkeypatch.setattr(fit, "FIT_DUAL_PAIRS", -1)  # the primal
    monkeypatch.setattr(fit, "_pcg", no_memory)
    with pytest.raises(MemoryError, match=r"out of memory in the contour fit \(\d+ unknowns\)"):
        fit.fit_changes(*args)


def _bowl_truth(spec):
    t = spec.transform
    X, Y = np.meshgrid(t.c + (np.arange(spec.shape[1]) + 0.5) * t.a, t.f + (np.arange(spec.shape[0]) + 0.5) * t.e)
    return ((X - 503.0) ** 2 + (Y - 497.0) ** 2) / 1500.0


@pytest.mark.parametrize("sigma", [0.0, 10.0 / 8, 10.0 / 3])
def test_the_damping_follows_the_agreement_of_the_contours(sigma):
    """fit_damping (cross-validation on the held-out vertices): the least damping on contours that
    agree at the scale of a cell, more where their vertices are moved by noise (an eighth and a third
    of the cell), and a grid nearer the true bowl than the least damping gives there."""
    from contourdtm.raster.fit import FIT_DAMP, FIT_TOLERANCE, fit_damping, fit_to_contours

    raw, spec, xy, lv = _bowl_fit_args()
    xy = xy + np.random.default_rng(7).normal(0, sigma, xy.shape) if sigma else xy
    tol = FIT_TOLERANCE * 10
    damp = fit_damping(raw, spec, xy, lv, tol)
    truth = _bowl_truth(spec)

    def rmse(d):
        return float(np.sqrt(np.nanmean((fit_to_contours(raw, spec, xy, lv, damp=d, tolerance=tol) - truth) ** 2)))
    if sigma == 0:
        assert damp == FIT_DAMP
    else:
        assert damp > FIT_DAMP and rmse(damp) < 0.9 * rmse(FIT_DAMP)
    # None asks fit_damping
    np.testing.assert_array_equal(fit_to_contours(raw, spec, xy, lv, damp=None, tolerance=tol),
                                  fit_to_contours(raw, spec, xy, lv, damp=damp, tolerance=tol))


def test_the_damping_of_too_few_vertices_is_the_least():
    from contourdtm.raster.fit import FIT_CV_MIN, FIT_DAMP, fit_damping

    raw, spec, xy, lv = _bowl_fit_args()
    noisy = xy + np.random.default_rng(7).normal(0, 4.0, xy.shape)
    n = 2 * FIT_CV_MIN - 2
    assert fit_damping(raw, spec, noisy[:n], lv[:n], 0.35) == FIT_DAMP
    assert fit_damping(raw, spec, noisy, lv, 0.35) > FIT_DAMP


def test_the_fit_runs_blas_on_one_thread(monkeypatch):
    """The fit's BLAS work is too small to share and runs beside the parallel kernels: one BLAS
    thread while fit_changes and fit_damping run, the caller's setting after."""
    from threadpoolctl import threadpool_info, threadpool_limits
    from contourdtm.raster import fit

    def blas_threads():
        return {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}

    seen = []
    solve = fit._fit_solve

    def spy(*a, **k):
        seen.append(blas_threads())
        return solve(*a, **k)
    monkeypatch.setattr(fit, "_fit_solve", spy)
    raw, spec, xy, lv = _bowl_fit_args()
    if not blas_threads():
        pytest.skip("no BLAS library that threadpoolctl can see")
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        fit.fit_changes(raw, spec, xy, lv, None, fit.FIT_TOLERANCE * 10)  # the damping chosen, then the fit
        assert blas_threads() == before
    assert len(seen) >= 2 and all(s == {1} for s in seen)
