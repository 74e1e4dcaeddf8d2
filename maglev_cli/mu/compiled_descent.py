"""The mu upper bounds' quasi-Newton descents compiled per frequency (numba), without repeated scalar blocks.

:func:`maglev_cli.mu.descent.bfgs_stages` runs the descents of the complex D bound and
of the mixed (D,G) bound on all frequencies at once, one batched numpy call per step.
Its rows converge at different speeds, so the last steps of every temperature stage
carry a handful of rows, and a call costs far more than its rows: on the ball's loop
about 150 us per call of the mixed objective (and as much again in the descent's own
bookkeeping) against 6 us per row (issue 17).  On a D-K grid of 160 frequencies the
mixed descent took 0.239 s batched and takes 0.031 s compiled.  This module runs the *same*
descent row by row in compiled code: :func:`_descend_row` is :func:`bfgs_stages` for
one row (the same directions, Armijo backtracking, BFGS update with the first-pair
scaling, stopping tests and best-exact-value bookkeeping) on one of two objectives:

- :func:`_mixed_objective`: :func:`maglev_cli.mu.upper._mixed_objective` with the
  ``asinh`` parametrization of G of :func:`maglev_cli.mu.upper._mixed_descent`
  (Fan, Tits and Doyle 1991 for the bound, the gradient as derived there);
- :func:`_complex_objective`: :func:`maglev_cli.mu.upper._complex_objective_gram`, the
  smoothed ``log sigma_max^2`` of ``D M D^-1`` (Doyle 1982) from the eigendecomposition
  of the Gram matrix.

Both objectives are written as explicit loops (at the ball's 5 x 5, numba's BLAS calls
and array expressions cost more than their arithmetic) and take their eigenvalues from
:func:`_eig_values`, a Householder tridiagonalization with implicit QL (2.5 us at n = 5
against 4.4 us for numba's LAPACK eigh and 3.8 us for zheev called directly), with the
eigenvectors computed only for the eigenvalues the smoothed maximum weights.  With
:meth:`CompiledDescent.osborne` (the start) and :meth:`CompiledDescent.top_pairs` (the
final exact value) the whole complex bound of a mixed structure runs here.  On the
ball's loop (1000 frequencies, ``bench/mu_mixed.py``) these took the complex bound from
0.074 to 0.032 s and the mixed one from 0.113 to 0.057 s.

The formulas are the numpy ones; the results agree with the numpy descent to
rounding, not bit for bit: where the non-convex mixed descent takes another path, a
few frequencies end up to 1e-3 apart, either way.  tests/test_mu_compiled_descent.py
compares the two, and the eigendecomposition with LAPACK's.

Why our own code: the descent is ours (:mod:`maglev_cli.mu.descent`); numba (a
well-kept JIT compiler for numpy code) compiles it, with its machine code cached
beside this module after the first use (``cache=True``; about 45 s once per
installation, then about 0.5 s per process to import numba and load it).  numba
is imported, and the kernels compiled, on the first use (:func:`jit_in_place`, called by
:class:`CompiledDescent`): ``maglev`` starts without it, and a process whose structures
are complex only never loads it.
"""

from __future__ import annotations

import numpy as np

from maglev_cli.mu.common import ASINH_G_MAX, TEMPERATURES, Layout


def supported(lay: Layout) -> bool:
    """Whether the compiled descent handles this structure.

    Parameters
    ----------
    lay : Layout
        The block structure's layout.

    Returns
    -------
    bool
        True without repeated scalar blocks (whose full D and G the numpy descent handles).
    """
    return not lay.rep


# The kernels below are plain functions until the first use compiles them (jit_in_place): numba
# is imported then, not with maglev.  Callees come first: a kernel's calls resolve to the
# compiled globals.
_KERNELS = ("_eig_workspace", "_tridiagonal_ql", "_eig_values", "_eig_vector", "_hermitian_eig", "_finite_matrix",
            "_no_value", "_scaled_gram", "_mixed_objective", "_complex_objective", "_objective", "_descend_row",
            "_descend_rows", "_objective_rows", "_osborne_sweeps", "_top_pairs")


def jit_in_place(namespace: dict, names) -> None:
    """Replace the functions ``names`` of a module's ``namespace`` by numba-compiled versions (once).

    numba is imported here, so that only a process that runs a compiled kernel loads it.
    ``cache=True``: the machine code is written beside the module the first time and
    loaded afterwards.  ``error_model="numpy"``: a float division by zero gives inf or
    nan, caught by the kernels' finiteness tests as in the numpy code, instead of
    raising ZeroDivisionError.  Callees must come before their callers in ``names``: a
    kernel's calls resolve to the compiled globals when it is compiled.

    Parameters
    ----------
    namespace : dict
        The module's ``globals()``.
    names : sequence of str
        The kernels, callees first.
    """
    if all(hasattr(namespace[name], "py_func") for name in names):  # compiled already
        return
    import numba

    jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    for name in names:
        if not hasattr(namespace[name], "py_func"):
            namespace[name] = jit(namespace[name])


# Eigendecomposition of the objectives' small Hermitian matrices (n <= _EIG_MAX).  LAPACK
# (zheevd through numba, or zheev called directly) costs 4.4 and 3.8 us at n = 5, mostly
# per-call work for so small a matrix; this direct Householder tridiagonalization with
# implicit QL takes 2.5 us (session measurement, 1000 random 5 x 5 matrices), and the
# descents make one per evaluation.  Larger matrices take numba's np.linalg.eigh.
_EIG_MAX = 32
_EIG_SWEEPS = 60
# eigenvectors whose weight in a smoothed maximum is at most this add nothing to its gradient
_W_MIN = 1e-17


def _eig_workspace(n):
    """Scratch arrays of :func:`_eig_values` for n x n matrices."""
    return (np.empty((n, n), np.complex128), np.empty((n, n), np.complex128), np.empty(n), np.empty(n, np.complex128),
            np.empty(n, np.complex128), np.empty(n), np.empty(n), np.empty(n, np.complex128), np.empty((n, n)),
            np.empty(n, np.int64), np.empty((n, n), np.complex128), np.zeros(1, np.int64))


def _eig_values(H, lam, ws):
    """Eigenvalues of Hermitian H, ascending, into ``lam``; the eigenvectors on demand (:func:`_eig_vector`).

    Householder reduction to tridiagonal form (Golub and Van Loan 2013, Matrix
    Computations, 4th ed., alg. 8.3.1, for Hermitian matrices: reflectors
    ``I - tau v v^H`` with the phase of the subdiagonal entry), a diagonal unitary that
    makes the subdiagonal real, then the implicit QL iteration with Wilkinson-type
    shifts on the real tridiagonal matrix (the EISPACK tql2 algorithm: Bowdler, Martin,
    Reinsch and Wilkinson 1968, Numer. Math. 11), the rotations accumulated in a real
    matrix Z.  An eigenvector is then ``Q Phi z``, the reflectors applied to one column
    of Z (O(n^2)), so that an objective whose smoothed maximum weights only its top
    eigenvalues pays for those eigenvectors only.  Only the lower triangle of H is read.
    Above _EIG_MAX, or where the QL iteration does not converge, numba's LAPACK eigh
    is used instead (``ws[-1][0] = 1``; :func:`_eig_vector` then copies its vectors).
    """
    A, R, tau, p, w, d, e, phi, Z, order, VL, mode = ws
    n = H.shape[0]
    if n > _EIG_MAX or not _tridiagonal_ql(H, A, R, tau, p, w, d, e, phi, Z):
        lam2, V2 = np.linalg.eigh(H)
        lam[:] = lam2
        VL[:, :] = V2
        mode[0] = 1
        return
    mode[0] = 0
    for i in range(n):
        order[i] = i
    for j in range(n):  # ascending order (selection sort: n is small)
        kmin = j
        for k in range(j + 1, n):
            if d[order[k]] < d[order[kmin]]:
                kmin = k
        tmp = order[j]
        order[j] = order[kmin]
        order[kmin] = tmp
    for j in range(n):
        lam[j] = d[order[j]]


def _tridiagonal_ql(H, A, R, tau, p, w, d, e, phi, Z):
    """The reduction and QL iteration of :func:`_eig_values`; False if QL did not converge."""
    n = H.shape[0]
    for i in range(n):
        for j in range(i + 1):
            A[i, j] = H[i, j]
            A[j, i] = np.conj(H[i, j])
        A[i, i] = H[i, i].real
        for j in range(n):
            Z[i, j] = 0.0
        Z[i, i] = 1.0
        e[i] = 0.0
        tau[i] = 0.0
    for k in range(n - 2):
        xn2 = 0.0
        for i in range(k + 2, n):
            xn2 += A[i, k].real ** 2 + A[i, k].imag ** 2
        if xn2 == 0.0:
            continue
        x0 = A[k + 1, k]
        a0 = abs(x0)
        nrm = np.sqrt(a0 * a0 + xn2)
        ph = x0 / a0 if a0 > 0.0 else 1.0 + 0.0j
        alpha = -ph * nrm
        R[k + 1, k] = x0 - alpha  # column k of R: the reflector's v (entries k+1..n-1)
        for i in range(k + 2, n):
            R[i, k] = A[i, k]
        t = 2.0 / (abs(R[k + 1, k]) ** 2 + xn2)
        tau[k] = t
        # A <- P A P on the trailing block: p = tau A v, w = p - (tau/2)(v^H p) v,
        # A <- A - v w^H - w v^H
        for i in range(k + 1, n):
            acc = 0.0j
            for j in range(k + 1, n):
                acc += A[i, j] * R[j, k]
            p[i] = t * acc
        K = 0.0j
        for i in range(k + 1, n):
            K += np.conj(R[i, k]) * p[i]
        K *= 0.5 * t
        for i in range(k + 1, n):
            w[i] = p[i] - K * R[i, k]
        for i in range(k + 1, n):
            for j in range(k + 1, n):
                A[i, j] -= R[i, k] * np.conj(w[j]) + w[i] * np.conj(R[j, k])
        A[k + 1, k] = alpha
        A[k, k + 1] = np.conj(alpha)
        for i in range(k + 2, n):
            A[i, k] = 0.0
            A[k, i] = 0.0
    # T = Phi T_real Phi^H with T_real[i + 1, i] = |T[i + 1, i]|
    phi[0] = 1.0
    for i in range(n):
        d[i] = A[i, i].real
    for i in range(n - 1):
        s = A[i + 1, i]
        a = abs(s)
        e[i] = a
        phi[i + 1] = phi[i] * (s / a) if a > 0.0 else phi[i]
    eps = 2.220446049250313e-16
    for l in range(n):
        it = 0
        while True:
            m = l
            while m < n - 1:
                if abs(e[m]) <= eps * (abs(d[m]) + abs(d[m + 1])):
                    break
                m += 1
            if m == l:
                break
            it += 1
            if it > _EIG_SWEEPS:
                return False
            g = (d[l + 1] - d[l]) / (2.0 * e[l])
            r = np.hypot(g, 1.0)
            g = d[m] - d[l] + e[l] / (g + (r if g >= 0.0 else -r))
            s = 1.0
            c = 1.0
            pp = 0.0
            i = m - 1
            deflated = False
            while i >= l:
                f = s * e[i]
                b = c * e[i]
                r = np.hypot(f, g)
                e[i + 1] = r
                if r == 0.0:  # an exact zero on the subdiagonal: split and start over
                    d[i + 1] -= pp
                    e[m] = 0.0
                    deflated = True
                    break
                s = f / r
                c = g / r
                g = d[i + 1] - pp
                r = (d[i] - g) * s + 2.0 * c * b
                pp = s * r
                d[i + 1] = g + pp
                g = c * r - b
                for k in range(n):
                    f = Z[k, i + 1]
                    Z[k, i + 1] = s * Z[k, i] + c * f
                    Z[k, i] = c * Z[k, i] - s * f
                i -= 1
            if deflated:
                continue
            d[l] -= pp
            e[l] = g
            e[m] = 0.0
    for i in range(n):
        if not np.isfinite(d[i]):
            return False
    return True


def _eig_vector(ws, j, out):
    """The unit eigenvector of the j-th smallest eigenvalue of the last :func:`_eig_values` into ``out``."""
    A, R, tau, p, w, d, e, phi, Z, order, VL, mode = ws
    n = out.size
    if mode[0] == 1:
        for i in range(n):
            out[i] = VL[i, j]
        return
    jj = order[j]
    for i in range(n):
        out[i] = phi[i] * Z[i, jj]
    for k in range(n - 3, -1, -1):  # Q = P_0 P_1 ... P_(n-3): apply the last reflector first
        t = tau[k]
        if t == 0.0:
            continue
        acc = 0.0j
        for i in range(k + 1, n):
            acc += np.conj(R[i, k]) * out[i]
        acc *= t
        for i in range(k + 1, n):
            out[i] -= acc * R[i, k]


def _hermitian_eig(H, lam, V, ws):
    """All eigenvalues (ascending) and eigenvectors (columns of ``V``) of Hermitian H (:func:`_eig_values`).

    Returns True where the tridiagonal QL iteration gave them, False where LAPACK did.
    """
    _eig_values(H, lam, ws)
    col = np.empty(H.shape[0], np.complex128)
    for j in range(H.shape[0]):
        _eig_vector(ws, j, col)
        for i in range(H.shape[0]):
            V[i, j] = col[i]
    return ws[-1][0] == 0


def _finite_matrix(A):
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not (np.isfinite(A[i, j].real) and np.isfinite(A[i, j].imag)):
                return False
    return True


def _no_value(grad):
    """The objective where the scaled matrix overflowed (numba's decompositions refuse inf and
    nan): +inf, which no line search accepts and no best value keeps, and a zero gradient."""
    grad[:] = 0.0
    return np.inf, np.inf


def _scaled_gram(M, zb, wb, x, ms, gram):
    """``ms = D_z M D_w^-1`` (d = exp x per block, one exponential per index) and ``gram = ms^H ms``
    (computed on the lower triangle, mirrored); False when ``ms`` is not finite (gram then unset)."""
    nz, nw = M.shape
    dz = np.empty(nz)
    dw = np.empty(nw)
    for i in range(nz):
        dz[i] = np.exp(x[zb[i]])
    for j in range(nw):
        dw[j] = np.exp(-x[wb[j]])
    for i in range(nz):
        for j in range(nw):
            ms[i, j] = M[i, j] * (dz[i] * dw[j])
    if not _finite_matrix(ms):
        return False
    for a in range(nw):
        for c in range(a + 1):
            acc = 0.0j
            for i in range(nz):
                acc += np.conj(ms[i, a]) * ms[i, c]
            gram[a, c] = acc
            gram[c, a] = np.conj(acc)
    return True


def _mixed_objective(M, zb, wb, sw, sz, sb, nb, p, t, grad, ws):
    """Smoothed lambda_max of the mixed-bound matrix at p = [x, asinh g]; its gradient in ``grad``.

    Returns (smoothed value, exact lambda_max).  As upper._mixed_objective on one row:
    M' = D_z M D_w^-1 (d = exp x per block), G (nw x nz) with g_b at the real
    positions, H = M'^H M' + j (G M' - M'^H G^H).  G has one entry per real position
    (scalar blocks: distinct rows and columns), so G M' and G^H V are row selections;
    the gradient is summed over the eigenvectors whose weight in the smoothed maximum
    is above _W_MIN (the others add less than rounding to it).
    """
    nz, nw = M.shape
    ms = np.empty((nz, nw), dtype=np.complex128)
    # H = M'^H M', then + j (G M' - (G M')^H) with (G M')[sw_q, :] = g_q M'[sz_q, :] on the lower triangle
    H = np.empty((nw, nw), dtype=np.complex128)
    if not _scaled_gram(M, zb, wb, p, ms, H):
        return _no_value(grad)
    npos = sw.size
    gv = np.empty(npos)
    for q in range(npos):
        gv[q] = np.sinh(min(max(p[nb + sb[q]], -ASINH_G_MAX), ASINH_G_MAX))
    for q in range(npos):
        r, z = sw[q], sz[q]
        for c in range(nw):
            h = 1j * gv[q] * ms[z, c]  # j (G M')[r, c]; its Hermitian part enters H[r, c] and H[c, r]
            if c <= r:
                H[r, c] += h
            if c >= r:
                H[c, r] += np.conj(h)
    for a in range(nw):
        for c in range(a):
            H[c, a] = np.conj(H[a, c])
    if not _finite_matrix(H):
        return _no_value(grad)
    lam = np.empty(nw)
    _eig_values(H, lam, ws)
    vk = np.empty(nw, dtype=np.complex128)
    top = lam[nw - 1]
    wk = np.empty(nw)
    tot = 0.0
    for k in range(nw):
        wk[k] = np.exp((lam[k] - top) / t)
        tot += wk[k]
    f = top + t * np.log(tot)
    for b in range(2 * nb):
        grad[b] = 0.0
    P = np.empty(nz, dtype=np.complex128)
    S = np.empty(nw, dtype=np.complex128)
    Q = np.zeros(nz, dtype=np.complex128)
    T = np.empty(nw, dtype=np.complex128)
    for k in range(nw):
        wgt = wk[k] / tot
        if wgt <= _W_MIN:
            continue
        _eig_vector(ws, k, vk)
        for i in range(nz):  # P = M' v
            acc = 0.0j
            for j in range(nw):
                acc += ms[i, j] * vk[j]
            P[i] = acc
        for q in range(npos):  # Q = G^H v
            Q[sz[q]] = gv[q] * vk[sw[q]]
        for j in range(nw):  # S = M'^H P, T = M'^H Q
            acc = 0.0j
            acc2 = 0.0j
            for i in range(nz):
                acc += np.conj(ms[i, j]) * P[i]
            for q in range(npos):
                acc2 += np.conj(ms[sz[q], j]) * Q[sz[q]]
            S[j] = acc
            T[j] = acc2
        for i in range(nz):
            grad[zb[i]] += 2.0 * wgt * (P[i].real ** 2 + P[i].imag ** 2 - (np.conj(Q[i]) * P[i]).imag)
        for j in range(nw):
            grad[wb[j]] += 2.0 * wgt * (-(np.conj(S[j]) * vk[j]).real + (np.conj(T[j]) * vk[j]).imag)
        for q in range(npos):
            grad[nb + sb[q]] -= 2.0 * wgt * (np.conj(vk[sw[q]]) * P[sz[q]]).imag
    for b in range(nb):  # chain rule of g = sinh(gamma)
        grad[nb + b] *= np.cosh(min(max(p[nb + b], -ASINH_G_MAX), ASINH_G_MAX))
    return f, top


def _complex_objective(M, zb, wb, nb, p, t, grad, ws):
    """Smoothed log sigma_max^2 of D M D^-1 at p = log d; its gradient in ``grad``.

    Returns (smoothed value, exact log sigma_max^2).  As upper._complex_objective_gram on
    one row: sigma_k^2 = lambda_k(A^H A) with v_k its eigenvectors and u_k = A v_k / sigma_k
    (the Gram matrix and its eigendecomposition cost about a third of numba's SVD here: 2.5 us
    for the eigendecomposition against 7.9 us at n = 5; squaring the condition
    only costs the singular values far below the top, whose weights are zero), and
    d log sigma_k^2 / d x_b = 2 (|u_k|^2 - |v_k|^2) summed over block b's entries.
    """
    nz, nw = M.shape
    ms = np.empty((nz, nw), dtype=np.complex128)
    gram = np.empty((nw, nw), dtype=np.complex128)
    if not _scaled_gram(M, zb, wb, p, ms, gram):
        return _no_value(grad)
    lam = np.empty(nw)
    _eig_values(gram, lam, ws)
    vk = np.empty(nw, dtype=np.complex128)
    lmax = lam[nw - 1]
    top = np.log(max(lmax, 1e-300))
    floor = 1e-300 + 1e-34 * max(lmax, 0.0)
    wk = np.empty(nw)
    tot = 0.0
    for k in range(nw):  # k = 0 is the largest
        wk[k] = np.exp((np.log(max(lam[nw - 1 - k], floor)) - top) / t)
        tot += wk[k]
    f = top + t * np.log(tot)
    for b in range(p.size):
        grad[b] = 0.0
    u = np.empty(nz, dtype=np.complex128)
    for k in range(nw):
        wgt = wk[k] / tot
        if wgt <= _W_MIN:
            continue
        c = nw - 1 - k
        _eig_vector(ws, c, vk)
        sig = np.sqrt(max(lam[c], 1e-300))
        for i in range(nz):
            acc = 0.0j
            for j in range(nw):
                acc += ms[i, j] * vk[j]
            u[i] = acc / sig
        for i in range(nz):
            grad[zb[i]] += 2.0 * wgt * (u[i].real ** 2 + u[i].imag ** 2)
        for j in range(nw):
            grad[wb[j]] -= 2.0 * wgt * (vk[j].real ** 2 + vk[j].imag ** 2)
    return f, top


# which objective a kernel runs (the ``kind`` argument below)
MIXED = 0
COMPLEX = 1


def _objective(kind, M, zb, wb, sw, sz, sb, nb, p, t, grad, ws):
    """The objective ``kind`` (MIXED or COMPLEX) at p: (smoothed value, exact value), gradient in ``grad``.

    ``ws``: the scratch arrays of the eigendecomposition (:func:`_eig_workspace` for ``M.shape[1]``).
    """
    if kind == COMPLEX:
        return _complex_objective(M, zb, wb, nb, p, t, grad, ws)
    return _mixed_objective(M, zb, wb, sw, sz, sb, nb, p, t, grad, ws)


def _descend_row(kind, M, zb, wb, sw, sz, sb, nb, p0, fr, tol, max_iter, step_max, temps, stop_below, n_backtracks):
    """descent.bfgs_stages on one row: (best point, best exact value)."""
    m = p0.size
    k = fr.size
    ws = _eig_workspace(M.shape[1])
    p = p0.copy()
    g = np.empty(m)
    gt = np.empty(m)
    f, ex = _objective(kind, M, zb, wb, sw, sz, sb, nb, p, temps[0], g, ws)
    best_p = p.copy()
    best = ex
    if k == 0:
        return best_p, best
    Hinv = np.eye(k)
    fresh = True
    d = np.empty(k)
    gi = np.empty(k)
    s = np.empty(k)
    y = np.empty(k)
    trial = np.empty(m)
    for stage in range(temps.size):
        t = temps[stage]
        if stage:
            f, ex = _objective(kind, M, zb, wb, sw, sz, sb, nb, p, t, g, ws)
            if ex < best:
                best = ex
                best_p[:] = p
        if not best >= stop_below:
            continue
        for _ in range(max_iter):
            for a in range(k):
                gi[a] = g[fr[a]]
            slope = 0.0
            for a in range(k):
                acc = 0.0
                for b in range(k):
                    acc += Hinv[a, b] * gi[b]
                d[a] = -acc
                slope += gi[a] * d[a]
            if slope >= 0:  # not a descent direction: restart from steepest descent
                Hinv[:, :] = np.eye(k)
                fresh = True
                slope = 0.0
                for a in range(k):
                    d[a] = -gi[a]
                    slope -= gi[a] * gi[a]
            if -slope <= 0.1 * tol:
                break
            dmax = 0.0
            for a in range(k):
                dmax = max(dmax, abs(d[a]))
            sc = min(1.0, step_max / max(dmax, 1e-300))
            for a in range(k):
                d[a] *= sc
            slope *= sc
            alpha = 1.0
            accepted = False
            ft = 0.0
            for _bt in range(n_backtracks):
                trial[:] = p
                for a in range(k):
                    trial[fr[a]] += alpha * d[a]
                ft, et = _objective(kind, M, zb, wb, sw, sz, sb, nb, trial, t, gt, ws)
                if et < best:
                    best = et
                    best_p[:] = trial
                if ft <= f + 1e-4 * alpha * slope:
                    accepted = True
                    break
                alpha *= 0.2
            if not accepted:  # no decrease: at the minimum to working precision
                break
            for a in range(k):
                s[a] = trial[fr[a]] - p[fr[a]]
                y[a] = gt[fr[a]] - g[fr[a]]
            df = f - ft
            p[:] = trial
            f = ft
            g[:] = gt
            sy = 0.0
            ss = 0.0
            yy = 0.0
            for a in range(k):
                sy += s[a] * y[a]
                ss += s[a] * s[a]
                yy += y[a] * y[a]
            if sy > 1e-14 * max(ss, 1e-300):
                if fresh:  # first pair: scale the identity by s'y / y'y (Nocedal & Wright, eq. 6.20)
                    Hinv[:, :] = (sy / yy) * np.eye(k)
                    fresh = False
                r = 1.0 / sy
                Hy = Hinv @ y
                yHy = 0.0
                for a in range(k):
                    yHy += y[a] * Hy[a]
                for a in range(k):
                    for b in range(k):
                        Hinv[a, b] += (-r * (s[a] * Hy[b] + Hy[a] * s[b]) + (r * r * yHy + r) * s[a] * s[b])
            gnorm = 0.0
            for a in range(k):
                gnorm = max(gnorm, abs(g[fr[a]]))
            if df <= max(0.1 * tol, 1e-3 * t) or gnorm <= 0.1 * tol:
                break
            if best < stop_below:
                break
    return best_p, best


def _descend_rows(kind, Mn, rows, zb, wb, sw, sz, sb, nb, P0, fr, tol, max_iter, step_max, temps, stop_below,
                 n_backtracks):
    """:func:`_descend_row` on the rows ``rows`` of ``Mn``: (best points, best exact values)."""
    A = rows.size
    out = np.empty_like(P0)
    best = np.empty(A)
    for r in range(A):
        out[r], best[r] = _descend_row(kind, Mn[rows[r]], zb, wb, sw, sz, sb, nb, P0[r], fr, tol, max_iter, step_max,
                                      temps, stop_below[r], n_backtracks)
    return out, best


def _objective_rows(kind, Mn, rows, zb, wb, sw, sz, sb, nb, P, t):
    """:func:`_objective` on the rows ``rows`` of ``Mn`` at the points ``P``: (smoothed, gradient, exact)."""
    A = rows.size
    f = np.empty(A)
    ex = np.empty(A)
    grad = np.empty((A, P.shape[1]))
    ws = _eig_workspace(Mn.shape[2])
    for r in range(A):
        f[r], ex[r] = _objective(kind, Mn[rows[r]], zb, wb, sw, sz, sb, nb, P[r], t, grad[r], ws)
    return f, grad, ex


def _osborne_sweeps(N2, sweeps, log_d_max):
    """upper._osborne's coordinate sweeps on the block-norm matrices N2 (F, nb, nb; zero diagonal), per row."""
    F, nb, _ = N2.shape
    x = np.zeros((F, nb))
    d2 = np.empty(nb)
    for f in range(F):
        for _ in range(sweeps):
            for i in range(nb):
                for j in range(nb):
                    d2[j] = np.exp(2.0 * x[f, j])
                row = 0.0
                col = 0.0
                for j in range(nb):
                    row += N2[f, i, j] / d2[j]
                    col += N2[f, j, i] * d2[j]
                if row > 1e-300 and col > 1e-300:
                    x[f, i] = 0.25 * np.log(col / row)
            last = x[f, nb - 1]
            for j in range(nb):
                x[f, j] = min(max(x[f, j] - last, -log_d_max), log_d_max)
    return x


def _top_pairs(M, zb, wb, X):
    """sigma_max of D_z M D_w^-1 at log-scalings X (rows) and its right singular vector, from A^H A."""
    F, nz, nw = M.shape
    smax = np.empty(F)
    V = np.empty((F, nw), dtype=np.complex128)
    ws = _eig_workspace(nw)
    lam = np.empty(nw)
    gram = np.empty((nw, nw), dtype=np.complex128)
    ms = np.empty((nz, nw), dtype=np.complex128)
    for r in range(F):
        if not _scaled_gram(M[r], zb, wb, X[r], ms, gram):
            smax[r] = np.inf
            V[r, :] = 0.0
            continue
        _eig_values(gram, lam, ws)
        smax[r] = np.sqrt(max(lam[nw - 1], 0.0))
        _eig_vector(ws, nw - 1, V[r])
    return smax, V


class CompiledDescent:
    """A descent's stages and objective on the matrices ``M``, compiled per row.

    A drop-in for :func:`maglev_cli.mu.descent.bfgs_stages` in
    :func:`maglev_cli.mu.descent.warm_started_descent` (``takes_rows``: it is told which
    rows of ``M`` it works on) and, through :meth:`objective`, for the numpy objective
    ``fun(idx, p, t)`` it replaces, whose parameters it shares: ``p = log d`` for the
    complex bound (:func:`maglev_cli.mu.upper.complex_upper`), ``p = [log d, asinh g]``
    for the mixed bound (:func:`maglev_cli.mu.upper._mixed_descent`).

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrices (for the mixed bound normalized by the complex bound).
    lay : Layout
        The block structure's layout (no repeated scalar blocks: :func:`supported`).
    kind : int
        ``MIXED`` or ``COMPLEX``: the objective.
    n_backtracks : int
        Step lengths per line search (those of ``bfgs_stages``).
    """

    takes_rows = True

    def __init__(self, M: np.ndarray, lay: Layout, kind: int, n_backtracks: int):
        if not supported(lay):
            raise ValueError("the compiled descent does not take repeated scalar blocks (their full D, G)")
        if kind not in (MIXED, COMPLEX):
            raise ValueError(f"unknown objective kind {kind!r}")
        self.M = np.ascontiguousarray(M, dtype=np.complex128)
        self.kind = int(kind)
        self.zb = np.argmax(lay.Ez, axis=1).astype(np.int64)
        self.wb = np.argmax(lay.Ew, axis=1).astype(np.int64)
        real = lay.s_real
        self.sw = lay.wi[real].astype(np.int64)
        self.sz = lay.zi[real].astype(np.int64)
        self.sb = np.argmax(lay.Es[real], axis=1).astype(np.int64) if real.any() else np.zeros(0, np.int64)
        self.nb = lay.nb
        self.n_backtracks = int(n_backtracks)
        jit_in_place(globals(), _KERNELS)

    def _layout(self):
        return self.zb, self.wb, self.sw, self.sz, self.sb, self.nb

    def objective(self, idx, p, t):
        """The objective on some rows, as the numpy ``fun(idx, p, t)`` it replaces.

        Parameters
        ----------
        idx : ndarray of int, shape (a,)
            Rows of ``M``.
        p : ndarray, shape (a, m)
            Points, one per row.
        t : float
            Smoothing temperature.

        Returns
        -------
        f_smooth, grad, exact : ndarray
            Smoothed value (a,), its gradient (a, m) and the exact value (a,).
        """
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        return _objective_rows(self.kind, self.M, idx, *self._layout(), np.ascontiguousarray(p, dtype=float), float(t))

    def osborne(self, N2, sweeps, log_d_max):
        """:func:`maglev_cli.mu.upper._osborne`'s sweeps on the block-norm matrices ``N2`` (F, nb, nb), compiled.

        Parameters
        ----------
        N2 : ndarray, shape (F, nb, nb)
            Squared block norms ``||M[z_i, w_j]||_F^2`` with a zero diagonal.
        sweeps : int
            Coordinate sweeps over the blocks.
        log_d_max : float
            Bound on ``|log d|``.

        Returns
        -------
        ndarray, shape (F, nb)
            Log-scalings, last block 0.
        """
        return _osborne_sweeps(np.ascontiguousarray(N2, dtype=float), int(sweeps), float(log_d_max))

    def top_pairs(self, x):
        """The largest singular value of ``D_z M D_w^-1`` per row and its right singular vector.

        From the eigendecomposition of the Gram matrix (its largest eigenvalue is as accurate
        as the SVD's largest singular value); for the complex bound's final, exact value.

        Parameters
        ----------
        x : ndarray, shape (F, nb)
            Log-scalings, one row per matrix of ``M``.

        Returns
        -------
        smax : ndarray, shape (F,)
            ``sigma_max``.
        v : ndarray, complex, shape (F, nw)
            Unit right singular vectors (phase arbitrary).
        """
        return _top_pairs(self.M, self.zb, self.wb, np.ascontiguousarray(x, dtype=float))

    def __call__(self, fun, p0, free, tol, max_iter, step_max, temperatures=TEMPERATURES, stop_below=-np.inf,
                 rows=None):
        """:func:`bfgs_stages`' arguments and result; ``fun`` is not called (the kernel has the objective)."""
        A = p0.shape[0]
        rows = np.arange(A) if rows is None else rows
        stop = np.ascontiguousarray(np.broadcast_to(np.asarray(stop_below, dtype=float), (A,)))
        return _descend_rows(self.kind, self.M, np.ascontiguousarray(rows, dtype=np.int64), *self._layout(),
                            np.ascontiguousarray(p0, dtype=float), np.flatnonzero(free).astype(np.int64), float(tol),
                            int(max_iter), float(step_max), np.asarray(temperatures, dtype=float), stop,
                            self.n_backtracks)
