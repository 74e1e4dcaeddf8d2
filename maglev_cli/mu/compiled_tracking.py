"""Two-sided inverse iteration compiled per matrix (numba): the eigenpair tracking of the real-block lower bound.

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

Why our own code: see :mod:`maglev_cli.mu.compiled_descent` (numba, cached machine code,
imported on first use only).
"""

from __future__ import annotations

import numpy as np

from maglev_cli.mu.compiled_descent import jit_in_place

# Plain functions until the first call of track_rows compiles them (as in compiled_descent).
_KERNELS = ("_lu_solve_both", "_norm", "_finite", "_track_row", "_inverse_iteration_rows")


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


def _lu_solve_both(A, sig, x, y):
    """``(A - sig I)^-1 x`` and ``(A - sig I)^-H y`` by one LU factorization with partial pivoting.

    Returns (u, v, ok); ok is False when a pivot is zero or not finite.
    """
    n = A.shape[0]
    LU = A.copy()
    for i in range(n):
        LU[i, i] -= sig
    piv = np.arange(n)
    for k in range(n):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big = abs(LU[i, k])
                p = i
        if not (big > 0.0) or not np.isfinite(big):
            return x, y, False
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
    u = np.empty(n, dtype=np.complex128)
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
    w = y.copy()
    for i in range(n):
        for j in range(i):
            w[i] -= np.conj(LU[j, i]) * w[j]
        w[i] /= np.conj(LU[i, i])
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            w[i] -= np.conj(LU[j, i]) * w[j]
    v = np.empty(n, dtype=np.complex128)
    for i in range(n):
        v[piv[i]] = w[i]
    return u, v, True


def _norm(v):
    acc = 0.0
    for i in range(v.size):
        acc += v[i].real ** 2 + v[i].imag ** 2
    return np.sqrt(acc)


def _finite(z):
    return np.isfinite(z.real) and np.isfinite(z.imag)


def _track_row(A, lam0, x0, y0, iters, rtol):
    """real._inverse_iteration on one matrix: (lambda, x, y, converged).

    Written with explicit loops: at n = 5 numba's array expressions and BLAS calls cost
    more in allocation and call overhead than the arithmetic.
    """
    n = A.shape[0]
    x = x0.copy()
    y = y0.copy()
    lam = lam0
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale += A[i, j].real ** 2 + A[i, j].imag ** 2
    scale = np.sqrt(scale)
    Ax = np.zeros(n, dtype=np.complex128)
    for i in range(n):
        for j in range(n):
            Ax[i] += A[i, j] * x[j]
    r = np.empty(n, dtype=np.complex128)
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
        xa, ya, ok = _lu_solve_both(A, sig, x, y)
        if not ok:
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
        x, y, lam = xa, ya, la
        if yx != 0 and rx <= rtol * scale and ry <= rtol * scale:
            return lam, x, y, True
    return lam, x, y, False


def _inverse_iteration_rows(A, lam0, x0, y0, iters, rtol):
    """:func:`_track_row` on every matrix of ``A`` (R, n, n): (lambda (R,), x, y (R, n), converged (R,))."""
    R, n, _ = A.shape
    lam = np.empty(R, dtype=np.complex128)
    x = np.empty((R, n), dtype=np.complex128)
    y = np.empty((R, n), dtype=np.complex128)
    ok = np.zeros(R, dtype=np.bool_)
    for r in range(R):
        lam[r], x[r], y[r], ok[r] = _track_row(A[r], lam0[r], x0[r], y0[r], iters, rtol)
    return lam, x, y, ok
