"""The real-block lower bound's eigenpair tracking and search, compiled per matrix (numba).

:func:`maglev_cli.mu.real._inverse_iteration` follows an eigenpair of ``M Delta`` from
one step of the lower-bound search to the next, on all candidate rows at once.  The
search makes many such calls on ever fewer rows (Newton steps on ``Im lambda = 0``,
then the ascent), so a batched call costs far more than its rows: on a D-K grid of
160 frequencies of the ball's loop, 114 calls per bound took half of the real-block
certificate's time (issue 17).  :func:`_inverse_iteration_rows` is the same iteration
(Parlett 1974, Math. Comp. 28: shift at the two-sided Rayleigh quotient,
``x <- (A - sigma I)^-1 x``, ``y <- (A - sigma I)^-H y``, the same convergence test
on both residuals) row by row in compiled code, with its own LU factorization with
partial pivoting so that a singular shift ends only its own row (the batched version
stops every row when one ``inv`` fails).  Results agree with the batched numpy code to
rounding; tests/test_mu_real.py checks both against LAPACK's ``eig``.

:func:`search_rows` runs the stages of :func:`maglev_cli.mu.real.certify_real` (the
first eigen-evaluation, Newton steps on ``Im lambda = 0``, the projected ascent, the
exact re-tracking) one row at a time with the same updates as the batched code
(``real._RealEig``, ``real._newton_real``, ``real._free_step``); the choice of rows
between the stages and the final certificate stay in numpy.  On the ball's loop
(1000 frequencies) the real-block certificate went from 0.083 to 0.065-0.069 s, with the
same lower bounds to 1e-11.

Why our own code: see :mod:`maglev_cli.mu.compiled_descent` (numba, cached machine code,
imported on first use only).
"""

from __future__ import annotations

import numpy as np

from maglev_cli.mu.compiled_descent import jit_in_place

# Plain functions until the first call of track_rows compiles them (as in compiled_descent).
_KERNELS = ("_track_workspace", "_lu_solve_ws", "_lu_solve_both", "_norm", "_finite", "_track_row_ws",
            "_inverse_iteration_rows", "_delta_row", "_left_row", "_select_row", "_eval_workspace", "_gradient_row",
            "_eval_row", "_free_step_row", "_newton_row", "_ascent_row", "_search_rows")


def track_rows(A, lam0, x0, y0, iters, rtol):
    """Two-sided inverse iteration on every matrix of a stack, compiled per matrix.

    Parameters
    ----------
    A : ndarray, complex, shape (R, n, n)
        The matrices.
    lam0 : ndarray, complex, shape (R,)
        Eigenvalues of nearby matrices to start from.
    x0, y0 : ndarray, complex, shape (R, n)
        Their right and left eigenvectors.
    iters : int
        Steps per matrix.
    rtol : float
        Relative residual (of ``||A||_F``) of both vectors at which a row has converged.

    Returns
    -------
    lam : ndarray, complex, shape (R,)
        The tracked eigenvalues.
    x, y : ndarray, complex, shape (R, n)
        Right and left eigenvectors, ``|x| = 1``, ``y^H x = 1``.
    ok : ndarray of bool, shape (R,)
        Where the iteration converged.
    """
    jit_in_place(globals(), _KERNELS)
    return _inverse_iteration_rows(np.ascontiguousarray(A, dtype=np.complex128),
                                  np.ascontiguousarray(lam0, dtype=np.complex128),
                                  np.ascontiguousarray(x0, dtype=np.complex128),
                                  np.ascontiguousarray(y0, dtype=np.complex128), int(iters), float(rtol))


def search_rows(stage, Mr, dc0, P, pair, c, rows, have_prev, layout, iters, newton_iters, rtol, real_enough):
    """One stage of the real-block lower bound's search (real.certify_real), compiled per row.

    Parameters
    ----------
    stage : int
        0: the first eigen-evaluation (tracked where ``have_prev``, else chosen from a full
        eig by row parity, as ``real._RealEig._select``), then ``iters`` Newton steps on
        ``Im lambda = 0``; 1: ``iters`` Newton steps; 2: the projected ascent of ``iters``
        steps with ``newton_iters`` Newton steps each; 3: a tracked re-evaluation, then
        ``iters`` Newton steps.
    Mr : ndarray, complex, shape (R, nz, nw)
        The matrix of each row.
    dc0 : ndarray, complex, shape (R, nw, nz)
        The start perturbations with their real positions zeroed.
    P : ndarray, shape (R, nb)
        Real gains and complex-block phases (changed in place on ``rows``).
    pair : tuple of ndarray
        ``(lam (R,), x (R, nz), y (R, nz))``, complex: the eigenpairs (changed in place).
    c : ndarray, complex, shape (R, nb)
        ``d lambda / dp`` (changed in place).
    rows : ndarray of int
        The rows this stage works on.
    have_prev : ndarray of bool, shape (R,)
        Stage 0: rows whose ``pair`` is a nearby eigenpair to track from.
    layout : tuple of ndarray
        ``(wb, is_real, sw, sz, sb)``: block of each w index, real blocks, and the w index,
        z index and block of each real position.
    iters, newton_iters : int
        Steps of the stage (see ``stage``).
    rtol : float
        Relative residual of the tracked eigenpairs.
    real_enough : float
        ``|Im lambda| / |lambda|`` at which Newton stops.
    """
    jit_in_place(globals(), _KERNELS)
    lam, x, y = pair
    _search_rows(int(stage), Mr, dc0, P, lam, c, x, y, np.ascontiguousarray(rows, dtype=np.int64), have_prev, *layout,
                 int(iters), int(newton_iters), float(rtol), float(real_enough))


def _track_workspace(n):
    """Scratch arrays of :func:`_track_row_ws` for n x n matrices: LU, pivots, and seven vectors."""
    return (np.empty((n, n), np.complex128), np.empty(n, np.int64), np.empty(n, np.complex128),
            np.empty(n, np.complex128), np.empty(n, np.complex128), np.empty(n, np.complex128),
            np.empty(n, np.complex128), np.empty(n, np.complex128), np.empty(n, np.complex128))


def _lu_solve_ws(A, sig, x, y, LU, piv, u, w, v):
    """``(A - sig I)^-1 x`` into u and ``(A - sig I)^-H y`` into v by one LU factorization with partial
    pivoting (scratch LU, piv, w); False when a pivot is zero or not finite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            LU[i, j] = A[i, j]
        LU[i, i] -= sig
        piv[i] = i
    for k in range(n):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big = abs(LU[i, k])
                p = i
        if not (big > 0.0) or not np.isfinite(big):
            return False
        if p != k:
            for j in range(n):
                tmp = LU[k, j]
                LU[k, j] = LU[p, j]
                LU[p, j] = tmp
            t = piv[k]
            piv[k] = piv[p]
            piv[p] = t
        for i in range(k + 1, n):
            LU[i, k] /= LU[k, k]
            for j in range(k + 1, n):
                LU[i, j] -= LU[i, k] * LU[k, j]
    # (A - sig I)[piv] = L U: solve L U u = x[piv]
    for i in range(n):
        u[i] = x[piv[i]]
    for i in range(n):
        for j in range(i):
            u[i] -= LU[i, j] * u[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            u[i] -= LU[i, j] * u[j]
        u[i] /= LU[i, i]
    # (A - sig I)^H = U^H L^H P: solve U^H w = y, L^H z = w, v = P^T z
    for i in range(n):
        w[i] = y[i]
    for i in range(n):
        for j in range(i):
            w[i] -= np.conj(LU[j, i]) * w[j]
        w[i] /= np.conj(LU[i, i])
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            w[i] -= np.conj(LU[j, i]) * w[j]
    for i in range(n):
        v[piv[i]] = w[i]
    return True


def _lu_solve_both(A, sig, x, y):
    """:func:`_lu_solve_ws` with its own arrays: (u, v, ok), (x, y, False) when a pivot is zero."""
    n = A.shape[0]
    u = np.empty(n, dtype=np.complex128)
    v = np.empty(n, dtype=np.complex128)
    if not _lu_solve_ws(A, sig, x, y, np.empty((n, n), np.complex128), np.empty(n, np.int64), u,
                        np.empty(n, np.complex128), v):
        return x, y, False
    return u, v, True


def _norm(v):
    acc = 0.0
    for i in range(v.size):
        acc += v[i].real ** 2 + v[i].imag ** 2
    return np.sqrt(acc)


def _finite(z):
    return np.isfinite(z.real) and np.isfinite(z.imag)


def _track_row_ws(A, lam0, x0, y0, iters, rtol, tw):
    """real._inverse_iteration on one matrix: (lambda, converged), the vectors in ``tw[5]``, ``tw[6]``.

    Written with explicit loops into preallocated arrays (``tw``, :func:`_track_workspace`):
    at n = 5 numba's array expressions, BLAS calls and allocations cost more than the
    arithmetic.  ``x0``, ``y0`` may be ``tw[5]``, ``tw[6]`` themselves.
    """
    LU, piv, xa, w, ya, x, y, Ax, r = tw
    n = A.shape[0]
    for i in range(n):
        x[i] = x0[i]
        y[i] = y0[i]
    lam = lam0
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale += A[i, j].real ** 2 + A[i, j].imag ** 2
    scale = np.sqrt(scale)
    for i in range(n):
        acc = 0j
        for j in range(n):
            acc += A[i, j] * x[j]
        Ax[i] = acc
    for _ in range(iters):
        yx = 0j
        yax = 0j
        for i in range(n):
            yx += np.conj(y[i]) * x[i]
            yax += np.conj(y[i]) * Ax[i]
        sig = lam
        if yx != 0:
            s = yax / yx
            if _finite(s):
                sig = s
        # an exact eigenvalue as shift makes A - sigma I singular: nudge it off
        sig = sig + 1e-13 * (abs(sig) + scale)
        if not _lu_solve_ws(A, sig, x, y, LU, piv, xa, w, ya):
            break
        # (numba's complex division raises on a zero divisor whatever the error model:
        # divide by multiplying with a float reciprocal, inf for a zero vector, which the
        # finiteness test below then catches)
        inx = 1.0 / _norm(xa)
        for i in range(n):
            xa[i] *= inx
        yx = 0j
        for i in range(n):
            yx += np.conj(ya[i]) * xa[i]
        if yx != 0:
            cyx = np.conj(yx)
            for i in range(n):
                ya[i] /= cyx
        la = 0j
        for i in range(n):
            acc = 0j
            for j in range(n):
                acc += A[i, j] * xa[j]
            Ax[i] = acc
            la += np.conj(ya[i]) * acc
        for i in range(n):
            r[i] = Ax[i] - la * xa[i]
        rx = _norm(r)
        cla = np.conj(la)
        for i in range(n):
            acc = 0j
            for j in range(n):
                acc += np.conj(A[j, i]) * ya[j]
            r[i] = acc - cla * ya[i]
        ry = _norm(r) / _norm(ya)
        finite = _finite(la)
        for i in range(n):
            finite = finite and _finite(xa[i]) and _finite(ya[i])
        if not finite:
            break
        for i in range(n):
            x[i] = xa[i]
            y[i] = ya[i]
        lam = la
        if yx != 0 and rx <= rtol * scale and ry <= rtol * scale:
            return lam, True
    return lam, False


def _inverse_iteration_rows(A, lam0, x0, y0, iters, rtol):
    """:func:`_track_row_ws` on every matrix of ``A`` (R, n, n): (lambda (R,), x, y (R, n), converged (R,))."""
    R, n, _ = A.shape
    lam = np.empty(R, dtype=np.complex128)
    x = np.empty((R, n), dtype=np.complex128)
    y = np.empty((R, n), dtype=np.complex128)
    ok = np.zeros(R, dtype=np.bool_)
    tw = _track_workspace(n)
    for r in range(R):
        lam[r], ok[r] = _track_row_ws(A[r], lam0[r], x0[r], y0[r], iters, rtol, tw)
        x[r] = tw[5]
        y[r] = tw[6]
    return lam, x, y, ok


# --- the real-block lower bound's search (real.certify_real), one row at a time --------------
#
# p holds the real gain of each real block and the phase of each complex block; Delta(p) is
# the start perturbation dc0 (real positions zeroed) with row w multiplied by exp(j theta of
# w's block), and the gains at the real positions.  One "eigen-evaluation" is the eigenpair of
# M Delta(p) (tracked from the previous one, or chosen from a full eig) and d lambda / dp.

def _delta_row(dc0, p, wb, is_real, sw, sz, sb, d):
    """Delta(p) into d (nw x nz): as real._RealEig.delta on one row."""
    nw, nz = dc0.shape
    for w in range(nw):
        b = wb[w]
        if is_real[b]:
            for z in range(nz):
                d[w, z] = dc0[w, z]
        else:
            ph = np.exp(1j * p[b])
            for z in range(nz):
                d[w, z] = dc0[w, z] * ph
    for q in range(sw.size):
        d[sw[q], sz[q]] = p[sb[q]]


def _left_row(X, k):
    """Row k of X^-1, conjugated (the left eigenvector y with y^H x_j = delta_kj), by LU of X^T;
    ok False when X is singular to working precision."""
    n = X.shape[0]
    e = np.zeros(n, dtype=np.complex128)
    e[k] = 1.0
    # X^T z = e_k  <=>  z = (X^-1)[k, :]; _lu_solve_both solves (A - 0 I)^-1 x and (A - 0 I)^-H y
    z, _, ok = _lu_solve_both(X.T.copy(), 0.0j, e, e)
    return np.conj(z), ok


def _select_row(Md, parity, lam_prev, use_prev):
    """real._RealEig._select on one row: (lambda, x, y)."""
    n = Md.shape[0]
    lam_all, X = np.linalg.eig(Md)
    k = 0
    if use_prev:
        best = np.inf
        for i in range(n):
            dist = abs(lam_all[i] - lam_prev)
            if dist < best:
                best = dist
                k = i
    elif parity == 0:  # large and near the real axis
        best = -np.inf
        for i in range(n):
            val = lam_all[i].real ** 2 / max(abs(lam_all[i]), 1e-300)
            if val > best:
                best = val
                k = i
    else:  # the largest, for diversity among the starts
        best = -np.inf
        for i in range(n):
            if abs(lam_all[i]) > best:
                best = abs(lam_all[i])
                k = i
    x = X[:, k].copy()
    y, ok = _left_row(X, k)
    if not ok:  # a defective eigenvalue: the pseudo-inverse, as the batched code
        y = np.conj(np.linalg.pinv(X)[k, :])
    return lam_all[k], x, y


def _eval_workspace(nz, nw, nb):
    """Scratch arrays of :func:`_eval_row`: Delta (nw x nz), M Delta, y^H M, d lambda / dp, and the tracking's."""
    return (np.empty((nw, nz), np.complex128), np.empty((nz, nz), np.complex128), np.empty(nw, np.complex128),
            np.empty(nb, np.complex128), _track_workspace(nz))


def _gradient_row(Mr, d, x, y, wb, is_real, sw, sz, sb, yM, c):
    """d lambda / dp = y^H M (d Delta / dp) x (y^H x = 1) into c, as real._RealEig._gradient."""
    nz, nw = Mr.shape
    for w in range(nw):
        acc = 0.0j
        for z in range(nz):
            acc += np.conj(y[z]) * Mr[z, w]
        yM[w] = acc
    for b in range(c.size):
        c[b] = 0.0
    for w in range(nw):
        b = wb[w]
        if not is_real[b]:
            acc = 0.0j
            for z in range(nz):
                acc += d[w, z] * x[z]
            c[b] += 1j * yM[w] * acc
    for q in range(sw.size):
        c[sb[q]] += yM[sw[q]] * x[sz[q]]


def _eval_row(Mr, dc0, p, wb, is_real, sw, sz, sb, have_prev, lam0, x0, y0, rtol, parity, ew):
    """(lambda, d lambda/dp, x, y) of M Delta(p), as real._RealEig.__call__ on one row.

    The returned c, x, y are arrays of the workspace ``ew`` (:func:`_eval_workspace`), which the
    next evaluation overwrites; ``x0``, ``y0`` may be those arrays.
    """
    d, Md, yM, c, tw = ew
    x, y = tw[5], tw[6]
    nz, nw = Mr.shape
    _delta_row(dc0, p, wb, is_real, sw, sz, sb, d)
    for i in range(nz):
        for j in range(nz):
            Md[i, j] = 0.0
        for w in range(nw):
            m = Mr[i, w]
            for j in range(nz):
                Md[i, j] += m * d[w, j]
    ok = False
    lam = lam0
    if have_prev:
        lam, ok = _track_row_ws(Md, lam0, x0, y0, 4, rtol, tw)
    if not ok:
        lam, xs, ys = _select_row(Md, parity, lam0, have_prev)
        for i in range(nz):
            x[i] = xs[i]
            y[i] = ys[i]
    _gradient_row(Mr, d, x, y, wb, is_real, sw, sz, sb, yM, c)
    return lam, c, x, y


def _free_step_row(direction, p, is_real, gI, use_gI):
    """real._free_step on one row."""
    nb = p.size
    free = np.ones(nb, dtype=np.bool_)
    dv = np.zeros(nb)
    for _ in range(2):
        for b in range(nb):
            dv[b] = direction[b] if free[b] else 0.0
        if use_gI:
            gg = 0.0
            dg = 0.0
            for b in range(nb):
                g = gI[b] if free[b] else 0.0
                gg += g * g
                dg += dv[b] * g
            coef = dg / (gg if gg > 0 else 1.0)
            for b in range(nb):
                dv[b] -= coef * (gI[b] if free[b] else 0.0)
        for b in range(nb):
            if is_real[b] and abs(p[b]) >= 1.0 - 1e-12 and np.sign(dv[b]) == np.sign(p[b]) and dv[b] != 0:
                free[b] = False
    for b in range(nb):
        if not free[b]:
            dv[b] = 0.0
    return dv


def _newton_row(Mr, dc0, p, lam, c, x, y, wb, is_real, sw, sz, sb, iters, rtol, real_enough, ew):
    """real._newton_real on one row (p changed in place): the final (lambda, c, x, y).

    c, x, y are the inputs if no step was taken, else arrays of the workspace ``ew``.
    """
    nb = p.size
    direction = np.empty(nb)
    for it in range(iters):
        rel = abs(lam.imag) / max(abs(lam), 1e-300)
        if not (rel > real_enough and (it < 4 or rel < 1e-3)):
            break
        for b in range(nb):
            direction[b] = -lam.imag * c[b].imag
        dv = _free_step_row(direction, p, is_real, direction, False)
        vv = 0.0
        for b in range(nb):
            vv += dv[b] * dv[b]
        f = lam.imag ** 2 / (vv if vv > 0 else 1.0)
        big = 0.0
        for b in range(nb):
            dv[b] *= f
            big = max(big, abs(dv[b]))
        sc = min(1.0, 0.5 / max(big, 1e-300))
        for b in range(nb):
            q = p[b] + dv[b] * sc
            p[b] = min(max(q, -1.0), 1.0) if is_real[b] else q
        lam, c, x, y = _eval_row(Mr, dc0, p, wb, is_real, sw, sz, sb, True, lam, x, y, rtol, 0, ew)
    return lam, c, x, y


def _ascent_row(Mr, dc0, p, lam, c, x, y, wb, is_real, sw, sz, sb, iters, newton_iters, rtol, real_enough, ew):
    """The projected ascent of real.certify_real on one row (p changed in place where a step is taken).

    The accepted state is kept in arrays of its own (the trials' live in the workspace).
    """
    nb = p.size
    c = c.copy()
    x = x.copy()
    y = y.copy()
    alpha = 0.2
    h = np.empty(nb)
    gI = np.empty(nb)
    trial = np.empty(nb)
    for _ in range(iters):
        al = abs(lam)
        for b in range(nb):
            h[b] = (np.conj(lam) * c[b]).real / al  # gradient of |lambda|
            gI[b] = c[b].imag
        dv = _free_step_row(h, p, is_real, gI, True)
        nrm = 0.0
        for b in range(nb):
            nrm = max(nrm, abs(dv[b]))
        move = nrm > 1e-12
        good = False
        if move:
            for b in range(nb):
                q = p[b] + alpha * dv[b] / nrm
                trial[b] = min(max(q, -1.0), 1.0) if is_real[b] else q
            lt, ct, xt, yt = _eval_row(Mr, dc0, trial, wb, is_real, sw, sz, sb, True, lam, x, y, rtol, 0, ew)
            lt, ct, xt, yt = _newton_row(Mr, dc0, trial, lt, ct, xt, yt, wb, is_real, sw, sz, sb, newton_iters, rtol,
                                         real_enough, ew)
            good = abs(lt.imag) <= 1e-10 * abs(lt) and abs(lt) > al * (1 + 1e-12)
            if good:
                p[:] = trial
                lam = lt
                c[:] = ct
                x[:] = xt
                y[:] = yt
        if good:
            alpha = min(2 * alpha, 0.5)
        else:
            alpha *= 0.25
        if not (move and alpha > 1e-6):
            break
    return lam, c, x, y


def _search_rows(stage, Mr, dc0, P, lam, c, x, y, rows, have_prev, wb, is_real, sw, sz, sb, iters, newton_iters, rtol,
                 real_enough):
    """One stage of real.certify_real's search on the rows ``rows`` (P, lam, c, x, y changed in place).

    stage 0: the first eigen-evaluation (tracked from (lam, x, y) where ``have_prev``, else
    chosen by row parity as in the batched code), then ``iters`` Newton steps; stage 1:
    ``iters`` Newton steps; stage 2: the ascent of ``iters`` steps with ``newton_iters`` Newton
    steps each; stage 3: a tracked re-evaluation (tolerance rtol), then ``iters`` Newton steps.
    """
    ew = _eval_workspace(Mr.shape[1], Mr.shape[2], c.shape[1])
    for i in range(rows.size):
        r = rows[i]
        lr, cr, xr, yr = lam[r], c[r], x[r], y[r]
        if stage == 0 or stage == 3:  # (stage 3 always tracks)
            lr, cr, xr, yr = _eval_row(Mr[r], dc0[r], P[r], wb, is_real, sw, sz, sb, stage == 3 or have_prev[r], lr,
                                       xr, yr, rtol, i % 2, ew)
        if stage == 2:
            lr, cr, xr, yr = _ascent_row(Mr[r], dc0[r], P[r], lr, cr, xr, yr, wb, is_real, sw, sz, sb, iters,
                                         newton_iters, rtol, real_enough, ew)
        else:
            lr, cr, xr, yr = _newton_row(Mr[r], dc0[r], P[r], lr, cr, xr, yr, wb, is_real, sw, sz, sb, iters, rtol,
                                         real_enough, ew)
        lam[r] = lr
        c[r] = cr
        x[r] = xr
        y[r] = yr
