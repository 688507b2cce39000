"""The grid fitted to the contours it comes from.

The paper's first test of a DTM is that it replicates its source contours
(section "Quality control"). :func:`fit_to_contours` adjusts the cells next to
the contours, within the ranges of :func:`contourdtm.raster.ranges.cell_range`,
so that the grid read the way GIS software reads it (bilinear interpolation
between cell centres) gives back every contour vertex at its level: damped
least squares, solved through its dual system where the vertices are sparser than
the cells, through its primal one by conjugate gradients where they are denser;
robust (reweighted) where the vertices contradict each other at the scale of a
cell, and damped as much as the contours' own agreement asks (:func:`fit_damping`,
cross-validation).
"""
from __future__ import annotations

import functools
import logging

import numpy as np
from threadpoolctl import threadpool_limits

from ..gridspec import GridSpec

__all__ = ["fit_to_contours", "fit_changes", "fit_damping", "with_changes", "bilinear_support", "bilinear_values",
           "FIT_DAMP", "FIT_DAMP_STEPS", "FIT_CV_MIN", "FIT_CV_GAIN", "FIT_CV_RTOL", "FIT_DUAL_PAIRS",
           "FIT_DUAL_SPARSE", "FIT_CG_RTOL", "FIT_CG_MAXITER", "FIT_TOLERANCE", "FIT_ROBUST_ROUNDS",
           "FIT_ROBUST_RTOL"]

log = logging.getLogger(__name__)


#: Damping of :func:`fit_to_contours` (changes against misfit; the bilinear weights sum to 1), and the
#: least that :func:`fit_damping` chooses.
FIT_DAMP = 0.1
#: Doublings of :data:`FIT_DAMP` that :func:`fit_damping` tries, at most (0.1 to 3.2; at 3.2 the changes
#: are a few hundredths of the least-squares ones: the TIN's values, as good as no fit).
FIT_DAMP_STEPS = 5
#: Fewest held-out vertices for which :func:`fit_damping` cross-validates; fewer: :data:`FIT_DAMP`.
FIT_CV_MIN = 200
#: Relative residual at which the robust rounds of :func:`fit_damping`'s trial fits stop: their changes
#: are then within a few millimetres of :data:`FIT_ROBUST_RTOL`'s (jacksboro, clean and jittered), far
#: below what the held-out score tells apart, at half the time.
FIT_CV_RTOL = 1e-6
#: Least relative gain of the held-out score for which :func:`fit_damping` doubles the damping: the
#: fit's replication of the contours is given up only where the held-out vertices clearly ask for it.
#: Measured, the first doubling: 0.01 to 0.4 % on the harness's clean maps (where it cost up to 0.7 % of
#: RMSE), 2.9 to 8.4 % on maps jittered by an eighth or a third of the cell.
FIT_CV_GAIN = 0.01
#: A contour vertex is given back when the grid's bilinear value there is within this fraction of the
#: contour interval of its level (the evaluation harness's test of contour replication, the paper's
#: "Quality control"): the scale of the robust fit (:func:`fit_changes`).
FIT_TOLERANCE = 0.035
#: Reweighted solves of the robust fit after the first: on jacksboro's contours jittered by a third of
#: the cell, RMSE 9.13 m with none, 7.74 m with 1, 7.55 m with 2, 7.51 m with 3 or 8.
FIT_ROBUST_ROUNDS = 2
#: Relative residual at which the robust fit's conjugate gradients stop: tight enough that tiles give
#: the whole grid's values to 1e-6 m (at 1e-6, 1.2e-5 m apart), looser than :data:`FIT_CG_RTOL`.
FIT_ROBUST_RTOL = 1e-10
#: Most pairs of equations sharing a cell (the sum over the cells of the square of the number of contour
#: vertices that lean on each; at least the nonzeros of ``AA'``) for which :func:`fit_to_contours` solves
#: its dual system (one unknown per vertex) directly, as it always did. SuperLU's factors of the dual grow
#: much faster than the pairs: jacksboro's 20 m contours on its 30 m grid, 5.3 M pairs: 23 M factor
#: nonzeros, 0.6 GB; densified to 60, 40, 30 m: 6.8 M pairs, 1.7 GB; 15 M, 3.9 GB; 27 M, 7.3 GB, 35 s
#: (measured with SuperLU's default column ordering; the minimum degree ordering of :func:`_dual_solve`
#: has a third to a half of that fill on jacksboro, clean and jittered);
#: to 10 m, 242 M pairs: SuperLU out of memory past 6 GB, then a segmentation fault, which no handler
#: catches (scipy 1.17; scipy issue 24445). The eval cases have 0.05 to 5.3 M. The bound keeps the dual
#: to about 2 GB; beyond it the same solution comes from the primal system (:func:`_fit_primal`),
#: whose size is the cells', whatever the density of the vertices.
FIT_DUAL_PAIRS = 8_000_000
#: Most pairs of equations sharing a cell, per equation, for which the fit solves its dual system (and
#: factorizes the dual of each robust round, :func:`_reweighted`) rather than its primal one by conjugate
#: gradients: where the vertices are sparser than the cells the dual is nearly diagonal and its factors
#: small; where they are denser the factors grow with the square of the vertices a cell, and the
#: gradients converge in tens to hundreds of iterations. Measured (pairs per equation; the least squares
#: and two robust rounds, dual factorized / primal by gradients, seconds): a tile of
#: ``benchmarks/speed.py``'s 1e6 terrain (5.1; 0.9 / 7.3), jacksboro dp1c (9.1; 0.1 / 0.4), every other
#: vertex of jacksboro jittered by an eighth of the cell (a trial of :func:`fit_damping`, 14; 0.6 / 0.2),
#: jacksboro clean and jittered by an eighth or a third of the cell (26 to 38; 4.1 to 7.4 / 0.3 to 1.0);
#: measured beside another job.
FIT_DUAL_SPARSE = 12
#: Relative residual ``||A'r - (A'A + damp^2 I) dz|| / ||A'r||`` at which the conjugate gradients of
#: the primal system stop: on jacksboro's contours densified to 10 m (132 k cells, 247 iterations), 1.5e-8 m from the
#: direct solution at most, far below a float32 grid's resolution.
FIT_CG_RTOL = 1e-12
#: Iterations after which the conjugate gradients give up (with a warning, keeping what they reached):
#: Jacobi-preconditioned, they took 118 and 247 on jacksboro's clean and densified contours.
FIT_CG_MAXITER = 20_000


def _one_blas_thread(f):
    """``f`` run with BLAS on one thread (threadpoolctl; the limit is the process's while it runs). The
    fit's BLAS work (SuperLU's dense blocks, the conjugate gradients' dot products) is in pieces too
    small to share, and it runs beside the cell ranges' parallel kernels: on jacksboro's contours
    jittered by a third of the cell, with OpenBLAS's two threads the fit took 9.9 s, with one 6.3 s."""
    @functools.wraps(f)
    def one(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return f(*args, **kwargs)
    return one


def fit_to_contours(values, spec: GridSpec, xy, levels, *, damp: float = FIT_DAMP, bounds=None,
                    tolerance: float | None = None):
    """Adjust the cells next to the contours so that the grid, read the way
    GIS software reads a grid (bilinear interpolation between cell centres),
    gives back every contour vertex at its level.

    The paper's first test of a DTM is that it replicates its source contours
    (section "Quality control"). Sampled at cell centres, a TIN that bends at
    a contour (the bands on either side have different slopes) does not: the
    bilinear value at the contour is off by up to a quarter of the cell size
    times the change of slope. Here every contour vertex inside the grid of
    centres gives one equation (the bilinear weights of its four cells, its
    level), and the changes ``dz`` of the cell values solve

        min ||A dz - r||^2 + damp^2 ||dz||^2,    r = levels - A values

    (damped least squares, solved exactly through the normal equations of
    its dual, ``dz = A'y`` with ``(AA' + damp^2 I) y = r``, sparse and
    positive definite, by scipy's SuperLU; the same solution as
    ``(A'A + damp^2 I) dz = A'r``, since ``A'(AA' + damp^2 I) =
    (A'A + damp^2 I)A'``, with one unknown per equation instead of one per
    cell it uses: on a tile of ``benchmarks/speed.py``'s 1e6 terrain, 0.27 M
    against 0.94 M unknowns, 0.2 s against 0.9 s, the two 9e-15 m apart;
    LSQR to 1e-10 was 3.5x slower still): the smallest changes that replicate
    the contours, confined to the cells around them (a cell no vertex uses
    keeps its value). Where contours are closer than a cell the equations
    conflict and are met in the least-squares sense. Where vertices are
    many times denser than the cells (the dual's factors grow with the
    square of the vertices a cell, :data:`FIT_DUAL_SPARSE`), the same
    solution comes from the primal system, one unknown per cell, by
    conjugate gradients (:func:`_fit_primal`). The result is clipped
    to ``bounds`` (per-cell lower and upper limits: the levels of the face
    that holds the cell's centre; see
    :func:`contourdtm.raster.ranges.cell_range`).

    Parameters
    ----------
    values : ndarray (rows, cols)
        The grid (NaN: nodata, left alone, and no equation uses it).
    spec : GridSpec
    xy : ndarray (n, 2)
        The contour vertices, map coordinates.
    levels : ndarray (n,)
        Their levels.
    damp : float or None
        Weight of the changes against the misfit (the equations' weights sum
        to 1); must be positive (the normal equations are then regular).
        None: chosen for these contours (:func:`fit_damping`).
    bounds : (ndarray, ndarray), optional
        Lower and upper limits per cell.
    tolerance : float, optional
        The scale of the robust fit (see :func:`fit_changes`; default: none, least squares).

    Returns
    -------
    ndarray
        The adjusted grid (a new array).
    """
    return with_changes(values, *fit_changes(values, spec, xy, levels, damp, tolerance), bounds=bounds)


def with_changes(values, used, z, bounds=None):
    """A copy of ``values`` with the cells ``used`` set to ``z``, clipped to ``bounds``: the second
    part of :func:`fit_to_contours`.

    Parameters
    ----------
    values : ndarray (rows, cols)
    used : ndarray of int
        Flat indices of the cells to set (:func:`fit_changes`).
    z : ndarray
        Their new values.
    bounds : (ndarray, ndarray), optional
        Lower and upper limits per cell, each of ``values.shape``.

    Returns
    -------
    ndarray
        A new array.
    """
    out = values.copy()
    if bounds is not None:
        z = np.clip(z, bounds[0].ravel()[used], bounds[1].ravel()[used])
    out.ravel()[used] = z
    return out


@_one_blas_thread
def fit_changes(values, spec: GridSpec, xy, levels, damp: float | None = FIT_DAMP,
                tolerance: float | None = None):
    """:func:`fit_to_contours` before the bounds: the cells it changes and their new values.

    With a ``tolerance`` (map units of height; the grid takes ``FIT_TOLERANCE`` of the interval), the
    fit is robust: after the least-squares solution, each equation is weighted ``1 / (1 + (e / t)^2)``
    by its misfit ``e`` and the fit solved again, :data:`FIT_ROBUST_ROUNDS` times
    (:func:`_reweighted`; iteratively reweighted least squares with Cauchy's loss; Holland and
    Welsch, "Robust regression using iteratively reweighted least-squares", 1977). Vertices that
    the grid can give back keep their weight; where it cannot, because the lines wiggle at the
    scale of a cell or below (digitizing noise, a line drawn across its neighbours' places), the
    equations contradict each other, the least-squares compromise between them is noise in the
    cells, and they lose weight. On
    ``benchmarks/realworld.py``'s jitter variants of jacksboro (a third and an eighth of the cell),
    RMSE 9.13 -> 7.55 m and 4.50 -> 4.17 m; on the clean map 2.594 -> 2.598 m.

    Pure numpy and scipy (SuperLU lets the GIL go): it runs in a thread beside
    the numba kernels of :func:`contourdtm.raster.ranges.cell_range` (see
    :func:`contourdtm.raster.window.sampled`).

    Parameters
    ----------
    values, spec, xy, levels, tolerance
        As for :func:`fit_to_contours`.
    damp : float or None
        As for :func:`fit_to_contours`; None: chosen for these contours by :func:`fit_damping`.

    Returns
    -------
    (ndarray of int, ndarray)
        The flat indices of the cells changed, ascending, and their new values
        (before :func:`with_changes` clips them).

    Raises
    ------
    ValueError
        ``damp`` is not positive.
    MemoryError
        Naming the contour fit and its unknowns.
    """
    rows, cols = values.shape
    xy, lv = np.asarray(xy, dtype=np.float64).reshape(-1, 2), np.asarray(levels, dtype=np.float64)
    if rows < 2 or cols < 2 or len(lv) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    if damp is None:
        damp = fit_damping(values, spec, xy, lv, tolerance)
    return _fit_changes(values, spec, xy, lv, damp, tolerance, FIT_ROBUST_RTOL)


def _fit_changes(values, spec, xy, lv, damp, tolerance, rtol):
    """:func:`fit_changes` with its damping given, the robust rounds to the relative residual ``rtol``."""
    import scipy.sparse as sp

    rows, cols = values.shape
    none = np.zeros(0, np.int64), np.zeros(0)
    k, r0, c0, fr, fc = bilinear_support(spec, xy)
    lv = lv[k]
    cells = np.column_stack([r0 * cols + c0, r0 * cols + c0 + 1, (r0 + 1) * cols + c0, (r0 + 1) * cols + c0 + 1])
    w = np.column_stack([(1 - fc) * (1 - fr), fc * (1 - fr), (1 - fc) * fr, fc * fr])
    flat = values.ravel()
    fv = flat[cells]
    # the four columns one by one (numpy reduces an (n, 4) array along its rows slowly; the same sums)
    use = np.isfinite(fv[:, 0]) & np.isfinite(fv[:, 1]) & np.isfinite(fv[:, 2]) & np.isfinite(fv[:, 3])
    cells, w, lv, fv = cells[use], w[use], lv[use], fv[use]
    if not len(lv):
        return none
    # unknowns: only the cells some equation uses (np.unique with its inverse, by a table of the cells)
    mark = np.zeros(rows * cols, bool)
    mark[cells.ravel()] = True
    used = np.flatnonzero(mark)
    renum = np.empty(rows * cols, np.int64)
    renum[used] = np.arange(len(used))
    a = sp.csr_matrix((w.ravel(), (np.repeat(np.arange(len(lv)), 4), renum[cells.ravel()])),
                      shape=(len(lv), len(used)))
    del mark, renum
    r = lv - (fv[:, 0] * w[:, 0] + fv[:, 1] * w[:, 1] + fv[:, 2] * w[:, 2] + fv[:, 3] * w[:, 3])
    if not damp > 0:
        raise ValueError(f"damp must be positive, not {damp!r}")
    dz, dual = _fit_solve(a, r, damp)
    if tolerance is not None and tolerance > 0:
        dz = _reweighted(a, r, dz, damp, tolerance, rtol, direct=dual)
    return used, flat[used] + dz


@_one_blas_thread
def fit_damping(values, spec: GridSpec, xy, levels, tolerance: float | None = None) -> float:
    """The damping of :func:`fit_changes` that these contours ask for, by cross-validation.

    Replicating the contours is the paper's first test of a DTM ("Quality control"), and on lines that
    agree with each other at the scale of a cell the fit is what brings a grid near them: on
    jacksboro's clean 20 m contours (30 m cells) RMSE 16.3 % CI without it, 13.0 % with it. On lines
    that do not (digitizing noise, a line drawn across its neighbours' places), replicating every
    vertex is fitting the noise: jittered by a third of the cell, RMSE 31.2 % CI without the fit and
    38.7 % with :data:`FIT_DAMP`. How much the vertices agree is read from the vertices themselves:
    fitted to every other vertex (the even ones, in the order given: along the lines), the grid is
    judged by the vertices left out, with the robust fit's own loss ``log(1 + (e / t)^2)`` (the mean
    squared misfit without a ``tolerance``). :data:`FIT_DAMP` is doubled while that improves by at
    least :data:`FIT_CV_GAIN`, at most :data:`FIT_DAMP_STEPS` times (assumed: the score falls and
    then rises as the damping grows), and the best is returned: the choice of the damping of a
    ridge regression by cross-validation (Hastie, Tibshirani and Friedman, "The Elements of
    Statistical Learning", 2009, sections 3.4.1 and 7.10). Noise independent from vertex to vertex shows in the held-out
    vertices; an error shared by neighbouring vertices (a generalised line) does not, and there the
    fit keeps its least damping.

    Parameters
    ----------
    values, spec, xy, levels, tolerance
        As for :func:`fit_changes`.

    Returns
    -------
    float
        :data:`FIT_DAMP` times a power of two; :data:`FIT_DAMP` itself with fewer than
        :data:`FIT_CV_MIN` held-out vertices inside the grid of cell centres.
    """
    xy, lv = np.asarray(xy, dtype=np.float64).reshape(-1, 2), np.asarray(levels, dtype=np.float64)
    keep, held = slice(0, None, 2), slice(1, None, 2)
    k, r0, c0, fr, fc = bilinear_support(spec, xy[held])
    if len(k) < FIT_CV_MIN or min(values.shape) < 2:
        return FIT_DAMP
    want = lv[held][k]

    def score(damp):
        g = with_changes(values, *_fit_changes(values, spec, xy[keep], lv[keep], damp, tolerance, FIT_CV_RTOL))
        e = bilinear_values(g, r0, c0, fr, fc) - want
        e = e[np.isfinite(e)]
        if not len(e):
            return np.inf
        return float(np.mean(np.log1p((e / tolerance) ** 2)) if tolerance else np.mean(e ** 2))

    best, best_score = FIT_DAMP, score(FIT_DAMP)
    log.debug("contour fit: damping %g, held-out score %.6g", best, best_score)
    for step in range(1, FIT_DAMP_STEPS + 1):
        damp = FIT_DAMP * 2.0 ** step
        s = score(damp)
        log.debug("contour fit: damping %g, held-out score %.6g", damp, s)
        if not s < (1.0 - FIT_CV_GAIN) * best_score:
            break
        best, best_score = damp, s
    log.info("contour fit: damping %g, chosen by cross-validation on %d held-out vertices", best, len(k))
    return best


def _reweighted(a, r, dz, damp, tolerance, rtol, direct=False):
    """The robust fit's rounds (:func:`fit_changes`): ``(A'WA + damp^2 I) dz = A'Wr`` with Cauchy's
    weights ``W`` of the last solution's misfits. ``direct`` (where the first solve was the dual's,
    :data:`FIT_DUAL_SPARSE`): each round factorizes its dual (:func:`_dual_solve`, with ``W^(1/2) A``
    for ``A``); else conjugate gradients from the last solution, to ``rtol`` (the rounds change
    little: tens of iterations)."""
    import scipy.sparse as sp

    if direct:
        aat = (a @ a.T).tocsr()
        for _ in range(FIT_ROBUST_ROUNDS):
            s = np.sqrt(1.0 / (1.0 + ((r - a @ dz) / tolerance) ** 2))
            dz = _dual_solve(a, r, damp, s, aat)
        return dz
    at = a.T.tocsr()
    damping = damp ** 2 * sp.identity(a.shape[1], format="csr")
    for _ in range(FIT_ROBUST_ROUNDS):
        w = 1.0 / (1.0 + ((r - a @ dz) / tolerance) ** 2)
        dz = _pcg((at @ sp.diags(w, format="csr") @ a + damping).tocsr(), at @ (w * r), rtol, FIT_CG_MAXITER,
                  x0=dz)
    return dz


def bilinear_support(spec: GridSpec, xy):
    """Of the map points ``xy``, those inside the grid of cell centres (where
    bilinear interpolation reaches them), with their four cells.

    Parameters
    ----------
    spec : GridSpec
    xy : ndarray (n, 2)
        Map coordinates.

    Returns
    -------
    (ndarray, ndarray, ndarray, ndarray, ndarray)
        Their indices into ``xy``, the row and column of the first of their
        four cells (int64), and their fractions towards the next row and column.
    """
    rows, cols = spec.shape
    t = spec.transform
    col = (xy[:, 0] - t.c) / t.a - 0.5
    row = (xy[:, 1] - t.f) / t.e - 0.5
    ok = (col >= 0) & (row >= 0) & (col <= cols - 1) & (row <= rows - 1) & (rows > 1) & (cols > 1)
    k = np.flatnonzero(ok)
    c0 = np.minimum(np.floor(col[k]).astype(np.int64), cols - 2)
    r0 = np.minimum(np.floor(row[k]).astype(np.int64), rows - 2)
    return k, r0, c0, row[k] - r0, col[k] - c0


def bilinear_values(values, r0, c0, fr, fc):
    """The grid ``values`` read bilinearly at the points whose support :func:`bilinear_support` gave
    (the first of their four cells, their fractions towards the next row and column)."""
    return (values[r0, c0] * (1 - fc) * (1 - fr) + values[r0, c0 + 1] * fc * (1 - fr)
            + values[r0 + 1, c0] * (1 - fc) * fr + values[r0 + 1, c0 + 1] * fc * fr)


def _fit_solve(a, r, damp):
    """The changes ``dz`` of :func:`fit_to_contours`: ``min ||A dz - r||^2 +
    damp^2 ||dz||^2``, by the dual system ``(AA' + damp^2 I) y = r``,
    ``dz = A'y`` (:func:`_dual_solve`), while it has at most
    :data:`FIT_DUAL_PAIRS` pairs of equations sharing a cell and
    :data:`FIT_DUAL_SPARSE` an equation; else by the primal system (the
    same solution, :func:`_fit_primal`); and whether it was the dual.

    The dual is decided on before anything is factorized: its fill grows
    with the square of the vertices a cell (every two vertices that lean on
    a cell are coupled), and SuperLU, out of memory, ends the process. A
    MemoryError on either path names the contour fit and its unknowns.
    """
    m, n = a.shape
    uses = np.bincount(a.indices, minlength=n).astype(np.int64)  # equations per cell
    pairs = int(uses @ uses)
    if pairs <= FIT_DUAL_PAIRS and pairs <= FIT_DUAL_SPARSE * m:
        return _dual_solve(a, r, damp), True
    log.debug("contour fit: %d equations, %d pairs of them on shared cells: solved for its %d cells", m, pairs, n)
    try:
        return _fit_primal(a, r, damp), False
    except MemoryError as e:
        raise _out_of_memory(n) from e


def _out_of_memory(unknowns):
    return MemoryError(f"out of memory in the contour fit ({unknowns} unknowns); try a smaller --tile-size or "
                       "--no-contour-fit")


def _dual_solve(a, r, damp, s=None, aat=None):
    """``dz = B'(BB' + damp^2 I)^-1 s r`` with ``B = diag(s) A`` (``s``: the square roots of the
    equations' weights, default 1; ``aat``: ``AA'``, if made already), the damped least squares of
    :func:`fit_to_contours` through its dual. Symmetric positive definite: SuperLU without
    pivoting, minimum degree on the matrix's own graph (on jacksboro's jittered contours a third of
    the fill of its default column ordering, in half the time)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    try:
        aat = (a @ a.T).tocsr() if aat is None else aat
        if s is not None:
            d = sp.diags(s, format="csr")
            aat = d @ aat @ d
        lu = splu((aat + damp ** 2 * sp.identity(a.shape[0], format="csr")).tocsc(),
                  permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
        y = lu.solve(r if s is None else s * r)
    except MemoryError as e:
        raise _out_of_memory(a.shape[0]) from e
    return a.T @ (y if s is None else s * y)


def _fit_primal(a, r, damp):
    """``(A'A + damp^2 I) dz = A'r``, the normal equations of
    :func:`fit_to_contours`'s damped least squares (the solution of its
    dual, see there), one unknown per cell: symmetric positive definite, at
    most 9 nonzeros a row whatever the density of the vertices, solved by
    conjugate gradients (:func:`_pcg`, to :data:`FIT_CG_RTOL`)."""
    import scipy.sparse as sp

    at = a.T.tocsr()
    return _pcg((at @ a + damp ** 2 * sp.identity(a.shape[1], format="csr")).tocsr(), at @ r, FIT_CG_RTOL,
                FIT_CG_MAXITER)


def _pcg(m, b, rtol, maxiter, x0=None):
    """Conjugate gradients with the Jacobi preconditioner (Saad, "Iterative
    Methods for Sparse Linear Systems", algorithm 9.1, ``M = diag(m)``) for
    the symmetric positive definite ``m x = b``, from ``x0`` (default 0), until
    ``||b - m x|| <= rtol ||b||``. Past ``maxiter`` iterations a warning,
    and the last iterate. (scipy's ``cg`` names its tolerance ``tol`` or
    ``rtol`` depending on its version.)"""
    dinv = 1.0 / m.diagonal()
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=np.float64)
    res = b.copy() if x0 is None else b - m @ x
    stop = rtol * np.linalg.norm(b)
    if not np.linalg.norm(res) > stop:
        return x
    z = dinv * res
    p = z.copy()
    rz = res @ z
    for it in range(maxiter):
        q = m @ p
        alpha = rz / (p @ q)
        x += alpha * p
        res -= alpha * q
        if np.linalg.norm(res) <= stop:
            log.debug("contour fit: conjugate gradients, %d unknowns, %d iterations", len(b), it + 1)
            return x
        z = dinv * res
        rz, rz0 = res @ z, rz
        p *= rz / rz0
        p += z
    log.warning("contour fit: conjugate gradients stopped after %d iterations at a relative residual of %.2g "
                "(asked: %.2g)", maxiter, np.linalg.norm(res) / np.linalg.norm(b), rtol)
    return x
