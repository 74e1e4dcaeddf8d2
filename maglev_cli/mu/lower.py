"""Certified lower bound on mu by the power iteration, vectorized over frequency.

The power iteration of Packard and Doyle (1993, "The complex structured
singular value", Automatica 29(1), sec. 9) starts from the top singular vectors
of the scaled matrix, then (where the bounds still differ) from random starts
(fixed seed) and from the grid neighbours' vectors.  Real blocks get a
projected gain step on ``q_i in [-1, 1]`` and are finished by
:mod:`maglev_cli.mu.real`; for them the result of each frequency is
also passed along the grid (continuation), and the random restarts go only to
frequencies that can raise the peak, which keeps the cost near one local search
per frequency.  Whatever the iterations do, the returned
bound is certified: we build the structured ``Delta``, compute the eigenvalues
of ``M Delta`` and return ``1 / sigma_max(Delta / lambda)`` for an eigenvalue
with ``Delta / lambda`` admissible, else 0.
"""

from __future__ import annotations

import numpy as np

from maglev_cli.mu.common import blk_norm, many_blocks, matvec, normalize, struct_norm
from maglev_cli.mu.real import certify_real

_N_RANDOM_STARTS = 3
_N_RANDOM_STARTS_MANY = 1
_N_REAL_STARTS = 6
_SEED = 20240601
# grid continuation of the real-block lower bound: rounds, and the relative gain that
# passes a result on to the next neighbour
_MAX_ROUNDS = 8
_PROPAGATE = 1e-3
# a result is passed only to neighbours whose lower/upper ratio is lower by this much
_PRUNE = 1e-4
# relative change of M to both grid neighbours above which a frequency gets restarts
_COARSE = 0.25
# the power iteration only proposes starts for the real-block Newton steps
_REAL_POWER_ITERS = 20
# With many blocks, rows that have not settled after this many power-iteration steps
# are cycling (64 blocks on 300 frequencies, bench/mu_blocks.py: from 200 to 60 steps
# the first lower bound's sum over the grid changes by 1e-6 (relative), its smallest
# ratio to the upper bound not at all, and the first bound takes 0.32 s instead of 0.43)
_MANY_POWER_ITERS = 60
# fraction of the power iteration's stacked rows still iterating at or below which the
# stack is gathered anew (see _power_iteration)
_COMPACT = 0.5


def _scalar_inner(a, w, lay):
    """a_j^H w_j for every scalar block (zero for full blocks), shape (..., nb)."""
    return (np.conj(a[..., lay.zi]) * w[..., lay.wi]) @ lay.Es


def _phase(c):
    """c / |c| with 1 where c == 0."""
    r = np.abs(c)
    return np.where(r > 0, c / np.where(r > 0, r, 1.0), 1.0)


def _z_side(a, w, q, lay):
    """z from a (z-space) and w (w-space): z_j = Delta_j^H w_j for the Delta aligned with a, w."""
    if lay.is_full.any():
        ratio = blk_norm(w, lay.Ew) / (blk_norm(a, lay.Ez) + 1e-300)  # |w_j| / |a_j|
        z = np.where(lay.full_z, a * (ratio @ lay.Ez.T), 0.0)
    else:  # (scalar blocks only: the block norms are not needed)
        z = np.zeros(a.shape, dtype=np.result_type(a, w, q))
    z[..., lay.zi] = np.conj(q @ lay.Es.T) * w[..., lay.wi]
    return z


def _w_side(a, w, q, lay):
    """b = Delta a for the Delta aligned with a, w: b_j = (|a_j|/|w_j|) w_j, or q_j a_j."""
    if lay.is_full.any():
        ratio = blk_norm(a, lay.Ez) / (blk_norm(w, lay.Ew) + 1e-300)
        b = np.where(lay.full_w, w * (ratio @ lay.Ew.T), 0.0)
    else:
        b = np.zeros(w.shape, dtype=np.result_type(a, w, q))
    b[..., lay.wi] = (q @ lay.Es.T) * a[..., lay.zi]
    return b


def _update_q(a, w, q, lay, real_step):
    """Scalar-block gains: complex q_j = a_j^H w_j / |.| (Packard-Doyle); real q_j moved
    along Re(a_j^H w_j) (the first-order change of the eigenvalue) and clipped to [-1, 1]."""
    c = _scalar_inner(a, w, lay)
    qn = np.where(lay.is_cscalar, _phase(c), q)
    if lay.any_real:
        scale = blk_norm(a, lay.Ez) * blk_norm(w, lay.Ew) + 1e-300
        qr = np.clip(q.real + real_step * c.real / scale, -1.0, 1.0)
        qn = np.where(lay.is_real, qr, qn)
    return qn


def _power_iteration(M, lay, fidx, b, w, tol, max_iter):
    """Packard-Doyle power iteration on independent rows (start, frequency).

    M (F, nz, nw); row r uses M[fidx[r]] and starts from b[r], w[r] (w-space).
    Fixed point: M b = beta a, M^H z = beta w with b = Delta a, z = Delta^H w and
    Delta_j = w_j a_j^H / (|w_j| |a_j|) (full) or q_j I (scalar).  Rows stop when beta
    changes by less than tol (relative) twice in a row; every row stops after max_iter.
    Returns the final a (z-space), w (w-space) and block gains q of every row.
    """
    R = fidx.size
    q = np.ones((R, lay.nb), dtype=complex)
    if lay.any_real:
        q = np.where(lay.is_real, 0.0, q)
    Mr = M[fidx]
    a, _ = normalize(matvec(Mr, b))
    w = normalize(w)[0]
    q = _update_q(a, w, q, lay, real_step=1.0)
    out_a, out_w, out_q = a.copy(), w.copy(), q.copy()
    rows = np.arange(R)  # rows still iterating, in the order of the working arrays
    MHr = np.conj(np.swapaxes(Mr, 1, 2))
    beta_old = np.zeros(R)
    calm = np.zeros(R, dtype=int)
    live = np.ones(R, dtype=bool)  # rows of the working arrays still iterating
    for _ in range(max_iter):
        z = _z_side(a, w, q, lay)
        w, _ = normalize(matvec(MHr, z))
        q = _update_q(a, w, q, lay, real_step=0.5)
        b = _w_side(a, w, q, lay)
        a, beta = normalize(matvec(Mr, b))
        q = _update_q(a, w, q, lay, real_step=0.5)
        small = np.abs(beta - beta_old) <= tol * np.maximum(beta, 1e-300)
        calm = np.where(small, calm + 1, 0)
        beta_old = beta
        done = (calm >= 2) & live
        if done.any():
            out_a[rows[done]], out_w[rows[done]], out_q[rows[done]] = a[done], w[done], q[done]
            live &= ~done
            if not live.any():
                break
            # Gathering the remaining rows' matrices copies two (R, n, n) stacks, so the
            # finished rows ride along (their results are stored) until half are done.
            if live.sum() <= _COMPACT * live.size:
                rows, a, w, q, Mr, MHr, beta_old, calm = (
                    rows[live], a[live], w[live], q[live], Mr[live], MHr[live], beta_old[live], calm[live])
                live = np.ones(rows.size, dtype=bool)
    out_a[rows[live]], out_w[rows[live]], out_q[rows[live]] = a[live], w[live], q[live]
    return out_a, out_w, out_q


def _power_iters(lay, max_iter):
    """The power iteration's step bound for the structure: at most 20 with real blocks (they
    only propose starts for the Newton steps), 60 with many blocks, else ``max_iter``."""
    if lay.any_real:
        return min(max_iter, _REAL_POWER_ITERS)
    return min(max_iter, _MANY_POWER_ITERS) if many_blocks(lay) else max_iter


def _delta_from(a, w, q, lay):
    """Structured Delta (..., nw, nz) with blocks w_j a_j^H/(|w_j||a_j|) (full) and q_j I (scalar)."""
    shp = a.shape[:-1]
    delta = np.zeros(shp + (lay.nw, lay.nz), dtype=complex)
    an = blk_norm(a, lay.Ez)
    wn = blk_norm(w, lay.Ew)
    for j in np.flatnonzero(lay.is_full):
        zj = lay.Ez[:, j] > 0
        wj = lay.Ew[:, j] > 0
        den = an[..., j] * wn[..., j]
        ok = den > 0
        blk = w[..., wj][..., :, None] * np.conj(a[..., zj])[..., None, :] / np.where(ok, den, 1.0)[..., None, None]
        rows, cols = np.flatnonzero(wj), np.flatnonzero(zj)
        delta[..., rows[:, None], cols[None, :]] = np.where(ok[..., None, None], blk, 0.0)
    qq = q @ lay.Es.T
    delta[..., lay.wi, lay.zi] = qq
    return delta


def _certify(M, lay, fidx, delta, vecs=None):
    """Certified lower bound and worst perturbation from structured deltas (R, nw, nz).

    For an eigenvalue lambda of M Delta, det(I - M Delta/lambda) = 0 and Delta/lambda is
    admissible (complex structures), so mu >= 1/sigma_max(Delta/lambda) = |lambda|/sigma_max(Delta).
    With ``vecs = (a, w)`` from the power iteration and many blocks, see :func:`_certify_tracked`.
    """
    if lay.any_real:
        return certify_real(M, lay, fidx, delta)[:2]
    if vecs is not None and many_blocks(lay):
        return _certify_tracked(M, lay, fidx, delta, *vecs)
    lam = np.linalg.eigvals(M[fidx] @ delta)
    k = np.argmax(np.abs(lam), axis=-1)
    lam_max = np.take_along_axis(lam, k[..., None], axis=-1)[..., 0]
    nrm = struct_norm(delta, lay)
    ok = (np.abs(lam_max) > 0) & (nrm > 0)
    lower = np.where(ok, np.abs(lam_max) / np.where(ok, nrm, 1.0), 0.0)
    worst = np.where(ok[..., None, None], delta / np.where(ok, lam_max, 1.0)[..., None, None], 0.0)
    return lower, worst


def _certify_tracked(M, lay, fidx, delta, a, w):
    """:func:`_certify` from the eigenpair the power iteration converged to.

    At its fixed point M Delta a = beta a and z^H M Delta = beta z^H (z = Delta^H w), so
    (beta, a) is nearly an eigenpair of M Delta, the two-sided Rayleigh quotient of
    (a, z) a close shift; inverse iteration (:func:`_right_inverse_iteration`) makes it
    one to a residual of 1e-12 |M Delta|_F, an exact eigenvalue of a matrix that close
    to M Delta.  That is one batched solve per step instead of a full
    eigendecomposition (at 64 blocks ``eigvals`` was 40 % of the bounds' time).  Rows
    where the tracking does not converge get the full eigendecomposition.  The tracked
    eigenvalue need not be the largest: the bound it certifies is valid either way.
    """
    if lay.is_full.any():
        A = M[fidx] @ delta
    else:  # scalar blocks: Delta has one entry per column, M Delta scales M's columns (O(n^2), not a product)
        A = np.zeros((fidx.size, lay.nz, lay.nz), dtype=complex)
        A[:, :, lay.zi] = M[fidx][:, :, lay.wi] * delta[:, lay.wi, lay.zi][:, None, :]
    z = matvec(np.conj(np.swapaxes(delta, -1, -2)), w)
    Aa = matvec(A, a)
    za = np.sum(np.conj(z) * a, axis=-1)
    lam0 = np.sum(np.conj(z) * Aa, axis=-1) / np.where(za != 0, za, 1.0)
    lam, ok = _right_inverse_iteration(A, lam0, normalize(a)[0], iters=4, rtol=1e-12)
    ok &= np.isfinite(lam)
    bad = np.flatnonzero(~ok)
    if bad.size:
        lb = np.linalg.eigvals(A[bad])
        kb = np.argmax(np.abs(lb), axis=-1)
        lam[bad] = np.take_along_axis(lb, kb[:, None], axis=-1)[:, 0]
    nrm = struct_norm(delta, lay)
    good = (np.abs(lam) > 0) & (nrm > 0)
    lower = np.where(good, np.abs(lam) / np.where(good, nrm, 1.0), 0.0)
    worst = np.where(good[..., None, None], delta / np.where(good, lam, 1.0)[..., None, None], 0.0)
    return lower, worst


def _right_inverse_iteration(A, lam0, x0, iters=4, rtol=1e-12):
    """Shifted inverse iteration for the eigenvalue of A (R, n, n) near lam0, from x0.

    The one-sided counterpart of :func:`maglev_cli.mu.real._inverse_iteration`, for
    certificates that need the eigenvalue only: x <- (A - sigma I)^-1 x (one batched
    LU solve, a third of the inverse's cost), then the Rayleigh quotient
    sigma = x^H A x (|x| = 1).  A row is converged when |A x - sigma x| <= rtol |A|_F:
    with r = A x - sigma x, (A - r x^H) x = sigma x, so sigma is an exact eigenvalue of
    a matrix within |r| of A (the left vector is not needed for that).

    Parameters
    ----------
    A : ndarray, complex, shape (R, n, n)
        The matrices.
    lam0 : ndarray, complex, shape (R,)
        First shifts.
    x0 : ndarray, complex, shape (R, n)
        Unit start vectors.
    iters : int
        Largest number of solves.
    rtol : float
        Residual, relative to ``|A|_F``, at which a row is converged.

    Returns
    -------
    lam : ndarray, complex, shape (R,)
        The last Rayleigh quotient (``lam0`` where no step was finite).
    ok : ndarray of bool, shape (R,)
        Rows whose residual met the test.
    """
    R, n, _ = A.shape
    lam = np.asarray(lam0, dtype=complex).copy()
    ok = np.zeros(R, dtype=bool)
    scale = np.linalg.norm(A.reshape(R, -1), axis=1)
    act = np.arange(R)
    Aa, xa, sig = A, x0, lam.copy()
    eye = np.eye(n)
    for _ in range(iters):
        # an exact eigenvalue as shift makes A - sigma I singular: nudge it off
        sh = sig + 1e-13 * (np.abs(sig) + scale[act])
        try:
            y = np.linalg.solve(Aa - sh[:, None, None] * eye, xa[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            break
        with np.errstate(all="ignore"):
            xa = y / np.linalg.norm(y, axis=1, keepdims=True)
            Ax = (Aa @ xa[:, :, None])[:, :, 0]
            sig = np.sum(np.conj(xa) * Ax, axis=1)
            res = np.linalg.norm(Ax - sig[:, None] * xa, axis=1)
        finite = np.isfinite(sig) & np.all(np.isfinite(xa), axis=1)
        lam[act[finite]] = sig[finite]
        good = finite & (res <= rtol * scale[act])
        ok[act[good]] = True
        keep = finite & ~good
        act, Aa, xa, sig = act[keep], Aa[keep], xa[keep], sig[keep]
        if act.size == 0:
            break
    return lam, ok


def initial_lower(M, lay, start, tol, max_iter):
    """First certified lower bound, from the top singular pair of D M D^-1 at every frequency.

    That pair is the fixed point of the power iteration whenever the upper bound is
    tight; ``start = (b, w)`` is that pair mapped back to M (see ``complex_upper``).
    Returns the bound (F,), the worst perturbation (F, nw, nz) and the final
    power-iteration vectors (a, w, q) that :func:`refine_lower` starts the grid
    neighbours from.

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrix seen by Delta, one per frequency.
    lay : Layout
        Layout of the block structure.
    start : tuple of ndarray
        ``(b, w)``, each (F, nw): the power-iteration start from
        :func:`~maglev_cli.mu.upper.complex_upper`.
    tol : float
        Relative change of beta at which the power iteration stops.
    max_iter : int
        Iteration bound of the power iteration (at most 20 with real blocks).

    Returns
    -------
    lower : ndarray, shape (F,)
        Certified lower bound (0 where nothing was certified).
    worst : ndarray, complex, shape (F, nw, nz)
        Structured perturbation with ``det(I - M worst) = 0`` (zeros where
        ``lower == 0``).
    vecs : tuple
        ``(a, w, q, pair)``: power-iteration vectors a (F, nz), w (F, nw), block
        gains q (F, nb), and with real blocks the eigenpair ``(lambda, x, y)``
        returned by :func:`~maglev_cli.mu.real.certify_real` (None otherwise).
    """
    F = M.shape[0]
    fidx = np.arange(F)
    # with real blocks the iteration only proposes starting points for the Newton steps
    max_iter = _power_iters(lay, max_iter)
    a, w, q = _power_iteration(M, lay, fidx, start[0], start[1], tol, max_iter)
    if lay.any_real:
        lo, wo, pair = certify_real(M, lay, fidx, _delta_from(a, w, q, lay))
        return lo, wo, (a, w, q, pair)
    lo, wo = _certify(M, lay, fidx, _delta_from(a, w, q, lay), (a, w))
    return lo, wo, (a, w, q, None)


def refine_lower(M, lay, upper, lo, wo, vecs, tol, max_iter):
    """Improve the lower bound where it is below the upper bound by more than 10 tol.

    Those frequencies get random starts (fixed seed), the power-iteration vectors
    of both grid neighbours and, with real blocks, random real gains.  With real
    blocks, grid continuation (:func:`_continue_along_grid`) runs before and after
    the restarts, and the restarts are spent only where they can raise the peak
    (frequencies whose upper bound is above the largest certified lower bound) or
    where the grid is too coarse for continuation.  Complex structures with many blocks
    (``common.many_blocks``) get no random start: grid continuation from every
    frequency (:func:`_continue_complex`).  Returns the best certified bound and
    perturbation per frequency (never worse than lo, wo).

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrix seen by Delta, one per frequency.
    lay : Layout
        Layout of the block structure.
    upper : ndarray, shape (F,)
        Upper bound on mu per frequency.
    lo : ndarray, shape (F,)
        Current certified lower bound (not modified).
    wo : ndarray, complex, shape (F, nw, nz)
        Its worst perturbation (not modified).
    vecs : tuple
        ``(a, w, q, pair)`` as returned by :func:`initial_lower`.
    tol : float
        Relative tolerance of the power iteration; frequencies with
        ``lo < (1 - 10 tol) upper`` are refined.
    max_iter : int
        Iteration bound of the power iteration (at most 20 with real blocks).

    Returns
    -------
    lower : ndarray, shape (F,)
        Improved certified lower bound.
    worst : ndarray, complex, shape (F, nw, nz)
        Its worst perturbation.
    """
    F = M.shape[0]
    a, w, q, pair = vecs
    lo, wo = lo.copy(), wo.copy()
    real = lay.any_real
    if real:
        x, y = pair[1].copy(), pair[2].copy()
        if F > 1:
            _continue_along_grid(M, lay, upper, lo, wo, x, y, np.flatnonzero(lo > 0), tol)
    max_iter = _power_iters(lay, max_iter)
    room = lo < (1.0 - 10 * tol) * upper
    if real and F > 1:
        # Restarts where they can raise the peak (upper bound above the best certified
        # lower bound), and where M differs from both grid neighbours by more than
        # _COARSE (relative), so that continuation cannot carry results there.
        step = np.linalg.norm((M[1:] - M[:-1]).reshape(F - 1, -1), axis=1)
        size = np.linalg.norm(M.reshape(F, -1), axis=1)
        jump = step / np.maximum(np.maximum(size[1:], size[:-1]), 1e-300)
        coarse = np.minimum(np.r_[np.inf, jump], np.r_[jump, np.inf]) > _COARSE
        room &= (upper > lo.max() * (1.0 + 10 * tol)) | coarse
    need = np.flatnonzero(room)
    if need.size == 0:
        return lo, wo
    if many_blocks(lay) and not real and F > 1:
        # Many blocks: no random start, only grid continuation from every frequency to
        # its neighbours where theirs is relatively further below the upper bound (the
        # power iteration has many fixed points there, and a better one found at one
        # frequency usually exists next door).  bench/mu_blocks.py, 64 blocks: a quarter
        # of the power-iteration rows of one random start plus both neighbours' vectors at
        # every frequency, the same bounds within 1e-4 at 295 of 300 frequencies (within
        # 1e-3 at all); 200 random starts of a direct ascent of rho(M Q) at the widest gaps
        # find nothing better (the gap there is that of the D-scaled bound itself).
        a, w, q = a.copy(), w.copy(), q.copy()
        _continue_complex(M, lay, upper, lo, wo, a, w, q, np.flatnonzero(lo > 0), tol, max_iter)
        return lo, wo
    rng = np.random.default_rng(_SEED)
    n = need.size
    # Many blocks: one random start (with the two neighbours' vectors).  Most of the gap
    # left there is that of the D-scaled bound itself (bench/mu_blocks.py, 64 blocks: 400
    # random starts at the five widest-gap frequencies find nothing above the first power
    # iteration, and a 3000-step descent confirms the upper bound); three starts were
    # 4 s of 12.
    rows = [need] * (_N_RANDOM_STARTS_MANY if many_blocks(lay) else _N_RANDOM_STARTS)
    bs = [rng.standard_normal((n, lay.nw)) + 1j * rng.standard_normal((n, lay.nw)) for _ in rows]
    ws = [rng.standard_normal((n, lay.nw)) + 1j * rng.standard_normal((n, lay.nw)) for _ in rows]
    if F > 1:  # the best vectors of the neighbours on the grid
        for nb_ in (np.maximum(need - 1, 0), np.minimum(need + 1, F - 1)):
            rows.append(need)
            bs.append(_w_side(a[nb_], w[nb_], q[nb_], lay))
            ws.append(w[nb_])
    r_f = np.concatenate(rows)
    a2, w2, q2 = _power_iteration(M, lay, r_f, np.concatenate(bs), np.concatenate(ws), tol, max_iter)
    deltas = [_delta_from(a2, w2, q2, lay)]
    if not real:
        l2, wo2 = _certify(M, lay, r_f, np.concatenate(deltas), (a2, w2))
        if many_blocks(lay) and F > 1:
            a, w, q = a.copy(), w.copy(), q.copy()
            improved = _keep_better(lo, wo, need, l2, wo2, a, w, a2, w2, q, q2)
            _continue_complex(M, lay, upper, lo, wo, a, w, q, improved, tol, max_iter)
        else:
            _keep_better(lo, wo, need, l2, wo2)
        return lo, wo
    # The real gains at which some eigenvalue of M Delta is real form a cone of
    # lower dimension; random points of the box (fixed seed) reach more of it.
    d1 = _delta_from(a[need], w[need], q[need], lay)
    for _ in range(_N_REAL_STARTS):
        d = d1.copy()
        d[:, lay.wi[lay.s_real], lay.zi[lay.s_real]] = rng.uniform(-1.0, 1.0, (n, lay.nb)) @ lay.Es[lay.s_real].T
        rows.append(need)
        deltas.append(d)
    r_f = np.concatenate(rows)
    l2, wo2, (_, x2, y2) = certify_real(M, lay, r_f, np.concatenate(deltas))
    improved = _keep_better(lo, wo, need, l2, wo2, x, y, x2, y2)
    if F > 1 and improved.size:
        _continue_along_grid(M, lay, upper, lo, wo, x, y, improved, tol)
    return lo, wo


def _keep_better(lo, wo, need, l2, wo2, x=None, y=None, x2=None, y2=None, q=None, q2=None):
    """Keep, per frequency, the best of lo and the candidates l2 (len(l2) = k len(need),
    k blocks of candidates in the order of need), with their vectors x, y (and q);
    returns the improved frequencies."""
    n = need.size
    improved = []
    for k in range(l2.size // n):
        sl = slice(k * n, (k + 1) * n)
        better = l2[sl] > lo[need]
        idx = need[better]
        lo[idx] = l2[sl][better]
        wo[idx] = wo2[sl][better]
        if x is not None:
            x[idx], y[idx] = x2[sl][better], y2[sl][better]
        if q is not None:
            q[idx] = q2[sl][better]
        improved.append(idx)
    return np.unique(np.concatenate(improved))


def _continue_complex(M, lay, upper, lo, wo, a, w, q, active, tol, max_iter):
    """Grid continuation of the complex lower bound with many blocks, in place on lo, wo, a, w, q.

    As :func:`_continue_along_grid` for real blocks: each round, every frequency in
    ``active`` starts the power iteration at those neighbours whose lower bound is
    relatively (as a fraction of their upper bound) further below by more than
    _PRUNE, from its own final vectors; a neighbour that gains more than _PROPAGATE
    passes its result on in the next round (at most _MAX_ROUNDS rounds).  With many
    blocks the power iteration has many fixed points, and a better one found at one
    frequency usually exists at the next (bench/mu_blocks.py).
    """
    F = M.shape[0]
    for _ in range(_MAX_ROUNDS):
        src = np.concatenate([active, active])
        dst = np.concatenate([active - 1, active + 1])
        inside = (dst >= 0) & (dst < F)
        src, dst = src[inside], dst[inside]
        frac = lo / np.where(upper > 0, upper, 1.0)
        room = (lo[dst] < (1.0 - 10 * tol) * upper[dst]) & (frac[src] > frac[dst] + _PRUNE)
        src, dst = src[room], dst[room]
        if dst.size == 0:
            break
        a2, w2, q2 = _power_iteration(M, lay, dst, _w_side(a[src], w[src], q[src], lay), w[src], tol, max_iter)
        l2, wo2 = _certify(M, lay, dst, _delta_from(a2, w2, q2, lay), (a2, w2))
        order = np.argsort(l2)  # the better of two candidates for one frequency is assigned last
        dst, l2, wo2, a2, w2, q2 = dst[order], l2[order], wo2[order], a2[order], w2[order], q2[order]
        old = lo[dst].copy()
        better = l2 > old
        d = dst[better]
        lo[d], wo[d], a[d], w[d], q[d] = l2[better], wo2[better], a2[better], w2[better], q2[better]
        active = np.unique(dst[l2 > old * (1.0 + _PROPAGATE)])


def _continue_along_grid(M, lay, upper, lo, wo, x, y, active, tol):
    """Grid continuation of the real-block lower bound, in place on lo, wo, x, y.

    The worst perturbation varies smoothly along a dense grid, so a frequency's
    result is a good start at its neighbours: each round, every frequency in
    ``active`` passes its normalized Delta (struct norm 1) and its eigenvector pair
    (x, y) to those neighbours whose bound is relatively (as a fraction of their
    upper bound) further below, by more than _PRUNE, and they keep the result where
    it is better.  Where the
    bound rose by more than _PROPAGATE (relative), the new result is passed on in
    the next round, so a better local optimum spreads along the grid until it
    stops helping (at most _MAX_ROUNDS rounds).  Smaller gains are kept but not
    passed on: they come from the ascent creeping on, not from a better optimum.
    """
    F = M.shape[0]
    for _ in range(_MAX_ROUNDS):
        src = np.concatenate([active, active])
        dst = np.concatenate([active - 1, active + 1])
        inside = (dst >= 0) & (dst < F)
        src, dst = src[inside], dst[inside]
        room = lo[dst] < (1.0 - 10 * tol) * upper[dst]
        # a source whose bound is relatively no closer to its upper bound than the
        # destination's has little to offer there
        frac = lo / np.where(upper > 0, upper, 1.0)
        room &= frac[src] > frac[dst] + _PRUNE
        src, dst = src[room], dst[room]
        if dst.size == 0:
            break
        delta = wo[src] * lo[src][:, None, None]
        l2, w2, (_, x2, y2) = certify_real(M, lay, dst, delta, start=(lo[src].astype(complex), x[src], y[src]))
        # the better of two candidates for the same frequency: assign in increasing order
        order = np.argsort(l2)
        dst, l2, w2, x2, y2 = dst[order], l2[order], w2[order], x2[order], y2[order]
        old = lo[dst].copy()
        better = l2 > old
        d = dst[better]
        lo[d], wo[d], x[d], y[d] = l2[better], w2[better], x2[better], y2[better]
        active = np.unique(dst[l2 > old * (1.0 + _PROPAGATE)])
