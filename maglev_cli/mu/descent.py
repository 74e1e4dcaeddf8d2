"""Batched quasi-Newton descent with temperature continuation, for the mu upper bounds.

Both upper bounds minimize a largest eigenvalue (or singular value) over
scalings, one small problem per frequency.  The largest eigenvalue is not
smooth where eigenvalues coalesce, so each stage minimizes a smoothed maximum
``t log sum exp(lambda_k / t)`` whose temperature ``t`` decreases from stage to
stage; BFGS (Nocedal and Wright, "Numerical Optimization", 2nd ed., ch. 6) runs
on all frequencies at once with per-row line searches, and every row keeps the
point with the smallest *exact* value it has seen.

Why our own code: scipy.optimize minimizes one problem at a time; a Python loop
over 1000 frequencies of 5x5 problems costs more in call overhead than the
batched linear algebra does.
"""

from __future__ import annotations

import numpy as np

from maglev_cli.mu.common import TEMPERATURES

# step lengths tried per line search of bfgs_stages (1, 0.2, 0.04, ...)
_BACKTRACKS = 6
# grids shorter than this are optimized in one pass (no coarse grid)
_MIN_WARM_GRID = 32
# spacing of the first grid level of warm_started_descent(levels=True) (a power of 2)
_LEVEL_SPACING = 16
# Newton stages: at most _NEWTON_BACKTRACKS trial steps per iteration, each
# _NEWTON_SHRINK times the last; at a new temperature the per-row step bound is
# multiplied by _NEWTON_STAGE_RAD (the minimizer moves little; a full step from the
# last one overshoots).  Chosen on the ball loop by the number of objective rows.
_NEWTON_BACKTRACKS = 8
_NEWTON_SHRINK = 0.25
_NEWTON_STAGE_RAD = 0.1


def bfgs_stages(fun, p0, free, tol, max_iter, step_max, temperatures=TEMPERATURES, stop_below=-np.inf,
                merge_rows=0):
    """Batched quasi-Newton minimization with temperature continuation.

    fun(idx, p, t) -> (f_smooth, grad, exact) on the rows idx; p has shape (A, m),
    ``free`` masks the optimized columns.  Returns the p with the smallest
    *exact* value seen at each row, and that value.

    Parameters
    ----------
    fun : callable
        ``fun(idx, p, t) -> (f_smooth, grad, exact)``: for the rows ``idx`` (int
        array, length a) and points ``p`` (a, m) at temperature ``t``, the
        smoothed objective (a,), its gradient (a, m) and the exact
        (non-smoothed) objective (a,).
    p0 : ndarray, shape (A, m)
        Starting points, one row per problem.
    free : ndarray of bool, shape (m,)
        Columns of ``p`` that are optimized; the others stay at ``p0``.
    tol : float
        Stopping tolerance on the predicted decrease and the gradient.
    max_iter : int
        Iteration bound per temperature stage.
    step_max : float
        Largest step per coordinate of one line search.
    temperatures : sequence of float
        Decreasing smoothing temperatures, one BFGS stage each.
    stop_below : float or ndarray, shape (A,)
        A row stops as soon as its best exact value is below this.
    merge_rows : int
        Once a line search's rejected rows times its remaining step lengths are at
        most this many, all those trials go in one call of ``fun``
        (:func:`_merged_backtracks`; the result is the same as trial by trial).  0 (the
        default) keeps one call per step length; only for an objective whose value at a
        row does not depend on the other rows of the call or on the calls before.

    Returns
    -------
    best_p : ndarray, shape (A, m)
        Per row, the point with the smallest exact value seen.
    best : ndarray, shape (A,)
        That exact value.
    """
    A, m = p0.shape
    fr = np.flatnonzero(free)
    k = fr.size
    p = p0.copy()
    all_idx = np.arange(A)
    f, g, ex = fun(all_idx, p, temperatures[0])
    best_p, best = p.copy(), ex.copy()
    if k == 0:
        return best_p, best
    Hinv = np.broadcast_to(np.eye(k), (A, k, k)).copy()
    fresh = np.ones(A, dtype=bool)  # Hinv not yet scaled by a first curvature pair
    for stage, t in enumerate(temperatures):
        if stage:  # (the first stage starts from the evaluation above, at the same point and t)
            f, g, ex = fun(all_idx, p, t)
            _keep_best(best_p, best, all_idx, p, ex)
        active = best >= stop_below
        for _ in range(max_iter):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            gi = g[idx][:, fr]
            d = -np.einsum("aij,aj->ai", Hinv[idx], gi)
            slope = np.einsum("ai,ai->a", gi, d)
            bad = slope >= 0  # not a descent direction: restart from steepest descent
            if bad.any():
                Hinv[idx[bad]] = np.eye(k)
                fresh[idx[bad]] = True
                d[bad] = -gi[bad]
                slope[bad] = -np.einsum("ai,ai->a", gi[bad], gi[bad])
            # predicted decrease below the tolerance: this row is at the minimum
            done = -slope <= 0.1 * tol
            if done.any():
                active[idx[done]] = False
                keep = ~done
                idx, d, slope = idx[keep], d[keep], slope[keep]
                if idx.size == 0:
                    break
            scale = np.minimum(1.0, step_max / np.maximum(np.abs(d).max(axis=1), 1e-300))
            d *= scale[:, None]
            slope *= scale
            alpha = np.ones(idx.size)
            accepted = np.zeros(idx.size, dtype=bool)
            p_new = p[idx].copy()
            f_new, g_new = f[idx].copy(), g[idx].copy()
            for _bt in range(_BACKTRACKS):
                todo = np.flatnonzero(~accepted)
                if todo.size == 0:
                    break
                if _bt and todo.size * (_BACKTRACKS - _bt) <= merge_rows:
                    _merged_backtracks(fun, idx, todo, p, fr, alpha, d, f, slope, t, _BACKTRACKS - _bt, best_p, best,
                                       accepted, p_new, f_new, g_new)
                    break
                trial = p[idx[todo]].copy()
                trial[:, fr] += alpha[todo, None] * d[todo]
                ft, gt, et = fun(idx[todo], trial, t)
                _keep_best(best_p, best, idx[todo], trial, et)
                ok = ft <= f[idx[todo]] + 1e-4 * alpha[todo] * slope[todo]
                acc = todo[ok]
                accepted[acc] = True
                p_new[acc], f_new[acc], g_new[acc] = trial[ok], ft[ok], gt[ok]
                alpha[todo[~ok]] *= 0.2
            # rows that found no decrease are at the minimum to working precision
            stuck = idx[~accepted]
            active[stuck] = False
            acc = np.flatnonzero(accepted)
            ia = idx[acc]
            s = p_new[acc][:, fr] - p[ia][:, fr]
            y = g_new[acc][:, fr] - g[ia][:, fr]
            df = f[ia] - f_new[acc]
            p[ia], f[ia], g[ia] = p_new[acc], f_new[acc], g_new[acc]
            # BFGS update of the inverse Hessian where the curvature condition holds
            sy = np.einsum("ai,ai->a", s, y)
            upd = sy > 1e-14 * np.maximum(np.einsum("ai,ai->a", s, s), 1e-300)
            # first pair: scale the identity by s'y / y'y (Nocedal & Wright, eq. 6.20)
            first = upd & fresh[ia]
            if first.any():
                yy = np.einsum("ai,ai->a", y[first], y[first])
                Hinv[ia[first]] = (sy[first] / yy)[:, None, None] * np.eye(k)
                fresh[ia[first]] = False
            if upd.any():
                H = Hinv[ia[upd]]
                su, yu, r = s[upd], y[upd], 1.0 / sy[upd]
                Hy = np.einsum("aij,aj->ai", H, yu)
                yHy = np.einsum("ai,ai->a", yu, Hy)
                H = (H - r[:, None, None] * (np.einsum("ai,aj->aij", su, Hy) + np.einsum("ai,aj->aij", Hy, su))
                     + ((r ** 2) * yHy + r)[:, None, None] * np.einsum("ai,aj->aij", su, su))
                Hinv[ia[upd]] = H
            gnorm = np.abs(g[ia][:, fr]).max(axis=1)
            conv = (df <= max(0.1 * tol, 1e-3 * t)) | (gnorm <= 0.1 * tol)
            active[ia[conv]] = False
            active[best < stop_below] = False  # the bound is already decided there
    return best_p, best


def _merged_backtracks(fun, idx, todo, p, fr, alpha, d, f, slope, t, n_left, best_p, best, accepted, p_new, f_new,
                       g_new):
    """The last ``n_left`` step lengths of :func:`bfgs_stages`' line search in one call of ``fun``.

    Each rejected row ``todo`` gets all its remaining trials ``alpha 0.2^j``, j < n_left,
    evaluated at once.  What the row-by-row search would have seen is then replayed in
    order: the first trial that meets the Armijo condition is accepted, and only the
    trials up to it count for the best exact value (the first minimum, as the strict
    comparison of :func:`_keep_best` keeps it).  So the result is the same as trial by
    trial, for one call instead of up to ``n_left``: in the tail of a descent, where few
    rows are left, a call costs far more than its rows (issue 17: the ball's mixed bound,
    about 150 us per call of the objective against 6 us per row).  Updates ``best_p``,
    ``best``, ``accepted``, ``p_new``, ``f_new``, ``g_new`` in place.
    """
    nt = todo.size
    steps = alpha[todo, None] * 0.2 ** np.arange(n_left)  # (nt, n_left), the sequence trial by trial
    rep = np.repeat(todo, n_left)
    trial = p[idx[rep]].copy()
    trial[:, fr] += steps.reshape(-1, 1) * d[rep]
    ft, gt, et = fun(idx[rep], trial, t)
    ok = (ft <= f[idx[rep]] + 1e-4 * steps.reshape(-1) * slope[rep]).reshape(nt, n_left)
    took = ok.any(axis=1)
    last = np.where(took, np.argmax(ok, axis=1), n_left - 1)  # the last trial the row would have made
    # (a NaN value never becomes the best, as in _keep_best's comparison)
    seen = np.where(np.arange(n_left)[None, :] <= last[:, None], et.reshape(nt, n_left), np.inf)
    seen[np.isnan(seen)] = np.inf
    j = np.argmin(seen, axis=1)
    at = np.arange(nt) * n_left
    _keep_best(best_p, best, idx[todo], trial[at + j], seen[np.arange(nt), j])
    acc = np.flatnonzero(took)
    k = at[acc] + last[acc]
    accepted[todo[acc]] = True
    p_new[todo[acc]], f_new[todo[acc]], g_new[todo[acc]] = trial[k], ft[k], gt[k]


def _keep_best(best_p, best, idx, p, ex):
    better = ex < best[idx]
    best[idx[better]] = ex[better]
    best_p[idx[better]] = p[better]


def warm_started_descent(fun, p0, free, tol, max_iter, step_max=2.0, stop_below=-np.inf, temperatures=TEMPERATURES,
                         stages=None, values=None, levels=False):
    """Minimize on every 8th grid point, then on the rest from the better of p0 and
    the interpolated coarse solution (scalings vary smoothly along a dense grid).

    fun(idx, p, t) -> (f_smooth, grad, exact) on grid rows idx.

    Parameters
    ----------
    fun : callable
        ``fun(idx, p, t) -> (f_smooth, grad, exact)`` on the grid rows ``idx``,
        as in :func:`bfgs_stages`.
    p0 : ndarray, shape (F, m)
        Starting points, one row per grid frequency.
    free : ndarray of bool, shape (m,)
        Columns of ``p`` that are optimized.
    tol : float
        Stopping tolerance (see :func:`bfgs_stages`).
    max_iter : int
        Iteration bound per temperature stage.
    step_max : float
        Largest step per coordinate of one line search.
    stop_below : float or ndarray, shape (F,)
        A row stops as soon as its best exact value is below this.
    temperatures : sequence of float
        Smoothing temperatures; interpolation-started rows use only the lower half.
    stages : callable, optional
        The staged minimizer, :func:`bfgs_stages` (default) or :func:`newton_stages`
        (whose ``fun`` also returns the Hessian).  One with a true attribute
        ``takes_rows`` is also given the grid rows it works on as ``rows=`` (the
        compiled descent of :mod:`maglev_cli.mu.compiled_descent`).
    values : callable, optional
        ``values(idx, p, t) -> (f_smooth, exact)`` on grid rows, for
        :func:`newton_stages`' line search and the choice of start below.
    levels : bool
        Refine the grid by halving the spacing (every 16th point, then every 8th,
        ..., all), each new point started from the interpolation of its nearer
        finished neighbours at the last two temperatures (see :func:`_grid_levels`),
        instead of one pass from the coarse grid with the choice of start.

    Returns
    -------
    ndarray, shape (F, m)
        The minimizing point per grid row (grids shorter than 32 points are
        optimized in one pass).
    """
    F = p0.shape[0]
    if stages is None:
        stages = bfgs_stages
    if values is None:
        def exact(idx, p, t):
            return fun(idx, p, t)[2]
    else:
        def exact(idx, p, t):
            return values(idx, p, t)[1]

    def sub(rows):  # the keywords of a stage run on the grid rows ``rows``
        kw = {} if values is None else {"values": lambda idx, q, t: values(rows[idx], q, t)}
        if getattr(stages, "takes_rows", False):  # a stage that evaluates the rows itself
            kw["rows"] = rows
        return kw
    stop_below = np.broadcast_to(np.asarray(stop_below, dtype=float), (F,))
    if F < _MIN_WARM_GRID:
        return stages(fun, p0, free, tol, max_iter, step_max, temperatures, stop_below=stop_below,
                      **sub(np.arange(F)))[0]
    if levels:
        return _grid_levels(fun, p0, free, tol, max_iter, step_max, stop_below, temperatures, stages, sub)
    coarse = np.unique(np.r_[np.arange(0, F, 8), F - 1])
    pc, _ = stages(lambda idx, p, t: fun(coarse[idx], p, t), p0[coarse], free, tol, max_iter, step_max,
                    temperatures, stop_below=stop_below[coarse], **sub(coarse))
    fine = np.setdiff1d(np.arange(F), coarse)
    grid = np.arange(F)
    p_int = np.stack([np.interp(grid[fine], coarse, pc[:, j]) for j in range(p0.shape[1])], axis=1)
    t0 = temperatures[-1]
    e_int = exact(fine, p_int, t0)
    e_own = exact(fine, p0[fine], t0)
    p = np.empty_like(p0)
    p[coarse] = pc
    # Where interpolation beats the own start, the grid is dense enough to start the
    # continuation at a low temperature; elsewhere it runs the whole schedule.
    warm = e_int <= e_own
    low = temperatures[len(temperatures) // 2:]
    for rows, start, temps in ((fine[warm], p_int[warm], low), (fine[~warm], p0[fine[~warm]], temperatures)):
        if rows.size:
            p[rows], _ = stages(lambda idx, q, t, rows=rows: fun(rows[idx], q, t), start, free, tol, max_iter,
                                 step_max, temperatures=temps, stop_below=stop_below[rows], **sub(rows))
    return p


def _grid_levels(fun, p0, free, tol, max_iter, step_max, stop_below, temperatures, stages, sub):
    """:func:`warm_started_descent` by grid levels: every 16th point, then every 8th, 4th, 2nd, all.

    The first level runs the whole schedule from ``p0``; each later level starts its
    new points from the linear interpolation of the finished points, which are then
    half as far away as at the level before, and runs the last two temperatures only.
    With many blocks (64 on 300 frequencies, bench/mu_blocks.py) the starts are close
    enough that the descent takes 19 objective rows per frequency instead of 29 (a
    first level of every 8th point: 21, of every 32nd: 19 in more, smaller calls),
    the bounds within 6e-4 (relative) of the one-pass schedule; no comparison with
    the own start (one evaluation per point) is made.  Arguments as in
    :func:`warm_started_descent` (``sub(rows)``: the stage keywords for the grid rows
    ``rows``).
    """
    F = p0.shape[0]
    grid = np.arange(F)
    done = np.zeros(F, dtype=bool)
    p = p0.copy()
    rows = np.unique(np.r_[np.arange(0, F, _LEVEL_SPACING), F - 1])
    p[rows], _ = stages(lambda idx, q, t: fun(rows[idx], q, t), p0[rows], free, tol, max_iter, step_max,
                        temperatures, stop_below=stop_below[rows], **sub(rows))
    done[rows] = True
    step = _LEVEL_SPACING // 2
    while step >= 1:
        rows = np.flatnonzero((grid % step == 0) & ~done)
        if rows.size:
            have = np.flatnonzero(done)
            start = np.stack([np.interp(rows, have, p[have, j]) for j in range(p0.shape[1])], axis=1)
            p[rows], _ = stages(lambda idx, q, t, rows=rows: fun(rows[idx], q, t), start, free, tol, max_iter,
                                step_max, temperatures=temperatures[-2:], stop_below=stop_below[rows], **sub(rows))
            done[rows] = True
        step //= 2
    return p


def newton_stages(fun, p0, free, tol, max_iter, step_max, temperatures=TEMPERATURES, stop_below=-np.inf,
                  values=None):
    """Batched Newton minimization with temperature continuation.

    The second-order counterpart of :func:`bfgs_stages` for objectives that supply
    their Hessian: at each stage, per row, the Newton direction of the smoothed
    objective with the Hessian's eigenvalues replaced by their absolute values
    (bounded below; a descent direction also where the Hessian is indefinite,
    Nocedal and Wright, sec. 3.4), the step capped at ``step_max`` per coordinate and
    an Armijo backtracking line search.  A row leaves the stage when half its Newton
    decrement (the predicted decrease) or its actual decrease falls below
    ``max(tol, 1e-3 t)``, when no step decreases it, or once its best exact value is
    below ``stop_below``; converged rows drop out of the batch, so late iterations
    cost only the rows still moving.

    Parameters
    ----------
    fun : callable
        ``fun(idx, p, t) -> (f_smooth, grad, exact, hess)`` for the rows ``idx`` (int
        array, length a) at the points ``p`` (a, m): the smoothed objective (a,), its
        gradient (a, m), the exact objective (a,) and the Hessian (a, m, m).
    p0 : ndarray, shape (A, m)
        Starting points, one row per problem.
    free : ndarray of bool, shape (m,)
        Columns of ``p`` that are optimized; the others stay at ``p0``.
    tol : float
        Stopping tolerance on the predicted and the actual decrease.
    max_iter : int
        Iteration bound per temperature stage.
    step_max : float
        Largest step per coordinate.
    temperatures : sequence of float
        Decreasing smoothing temperatures, one Newton stage each.
    stop_below : float or ndarray, shape (A,)
        A row stops as soon as its best exact value is below this.
    values : callable, optional
        ``values(idx, p, t) -> (f_smooth, exact)``: the objective alone, for the trial
        points of the line search (the derivatives are then computed only at the
        accepted ones).

    Returns
    -------
    best_p : ndarray, shape (A, m)
        Per row, the point with the smallest exact value seen.
    best : ndarray, shape (A,)
        That exact value.
    """
    A, m = p0.shape
    fr = np.flatnonzero(free)
    k = fr.size
    stop_below = np.broadcast_to(np.asarray(stop_below, dtype=float), (A,))
    p = p0.copy()
    best_p, best = p.copy(), np.full(A, np.inf)
    if k == 0:
        best[:] = fun(np.arange(A), p, temperatures[-1])[2]
        return best_p, best
    # Rows whose smoothed value equals the exact one to within tol at a converged point
    # leave the continuation: their top eigenvalue is separated from the others by many
    # temperatures, so at every lower temperature the smoothed objective is the same
    # function near the point, with the same minimizer.
    settled = np.zeros(A, dtype=bool)
    # Per-row step bound (max-norm), remembered across iterations and stages: where the
    # modified Hessian is nearly flat the Newton step is long and overshoots, and the
    # length that was last accepted is a better first guess than step_max (a trust
    # region in the spirit of Nocedal and Wright, ch. 4).
    rad = np.full(A, float(step_max))
    if values is not None:
        # rows whose start already decides the bound need no derivatives at all
        _keep_best(best_p, best, np.arange(A), p, values(np.arange(A), p, temperatures[0])[1])
    for t in temperatures:
        rows = np.flatnonzero(~(best < stop_below) & ~settled)
        if rows.size == 0:
            break
        f, g, ex, H = fun(rows, p[rows], t)
        _keep_best(best_p, best, rows, p[rows], ex)
        stage_tol = max(tol, 1e-3 * t)
        if t != temperatures[0]:
            # the minimizer moves by little when the temperature drops: a short first step
            rad[rows] *= _NEWTON_STAGE_RAD
        act = np.flatnonzero(~(best[rows] < stop_below[rows]))  # local indices into rows
        dec = np.full(rows.size, np.inf)  # last predicted or actual decrease per row
        for _ in range(max_iter):
            if act.size == 0:
                break
            gi = g[act][:, fr]
            Hi = H[act][:, fr[:, None], fr[None, :]]
            # a row whose derivatives overflowed (scalings at their clip limits) keeps its best point
            fin = np.isfinite(gi).all(axis=1) & np.isfinite(Hi).all(axis=(1, 2))
            if not fin.all():
                act, gi, Hi = act[fin], gi[fin], Hi[fin]
                if act.size == 0:
                    break
            mu, U = np.linalg.eigh(Hi)
            mu = np.abs(mu)
            mu = np.maximum(mu, 1e-10 * mu[:, -1:] + 1e-300)
            d = -np.einsum("aij,aj->ai", U, np.einsum("aji,aj->ai", U, gi) / mu)
            slope = np.einsum("ai,ai->a", gi, d)
            rtol = np.full(act.size, stage_tol)
            dec[act] = -0.5 * slope
            go = -0.5 * slope > rtol
            act, d, slope, rtol = act[go], d[go], slope[go], rtol[go]
            if act.size == 0:
                break
            dmax = np.abs(d).max(axis=1)
            sc = np.minimum(1.0, rad[rows[act]] / np.maximum(dmax, 1e-300))
            d *= sc[:, None]
            slope *= sc
            dlen = dmax * sc
            alpha = np.ones(act.size)
            accepted = np.zeros(act.size, dtype=bool)
            for _bt in range(_NEWTON_BACKTRACKS):
                todo = np.flatnonzero(~accepted)
                if todo.size == 0:
                    break
                la = act[todo]
                trial = p[rows[la]].copy()
                trial[:, fr] += alpha[todo, None] * d[todo]
                if values is None:
                    ft, gt, et, Ht = fun(rows[la], trial, t)
                else:
                    ft, et = values(rows[la], trial, t)
                _keep_best(best_p, best, rows[la], trial, et)
                ok = ft <= f[la] + 1e-4 * alpha[todo] * slope[todo]
                acc, lacc = todo[ok], la[ok]
                accepted[acc] = True
                df = f[lacc] - ft[ok]
                if values is None:
                    ft_ok, gt_ok, et_ok, Ht_ok = ft[ok], gt[ok], et[ok], Ht[ok]
                elif ok.any():
                    ft_ok, gt_ok, et_ok, Ht_ok = fun(rows[lacc], trial[ok], t)
                if ok.any():
                    p[rows[lacc]], f[lacc], g[lacc], H[lacc], ex[lacc] = trial[ok], ft_ok, gt_ok, Ht_ok, et_ok
                # a row whose accepted step decreased f by less than the tolerance is done
                accepted_small = df <= rtol[acc]
                dec[lacc] = np.minimum(dec[lacc], df)
                if accepted_small.any():
                    slope[acc[accepted_small]] = 0.0
                alpha[todo[~ok]] *= _NEWTON_SHRINK
            ra = rows[act[accepted]]
            full = alpha[accepted] == 1.0
            capped = sc[accepted] < 1.0
            rad[ra] = np.where(full, np.where(capped, np.minimum(2.0 * rad[ra], step_max), rad[ra]),
                               np.maximum(alpha[accepted] * dlen[accepted], 1e-8))
            keep = accepted & (slope < 0)
            act = act[keep]
            act = act[~(best[rows[act]] < stop_below[rows[act]])]
        # converged to the final tolerance (not the stage's, not cut off by max_iter) and
        # smooth at the point
        conv = dec <= tol
        conv[act] = False
        settled[rows[conv & (f - ex <= tol)]] = True
    return best_p, best
