"""Upper bounds on mu: complex D scalings and mixed (D,G) scalings, vectorized over frequency.

- Complex upper bound: ``inf_D sigma_max(D_z M D_w^-1)`` over ``D = diag(d_j I)``
  (Doyle 1982).  ``sigma_max`` of the scaled matrix is convex in ``log d``
  (Sezginer and Overton 1990), so a quasi-Newton descent on a smoothed
  maximum (Schatten-type log-sum-exp of ``log sigma_k^2`` with a decreasing
  temperature), warm-started by Osborne balancing of the block-norm matrix,
  reaches the infimum.  Exact for ``2S + F <= 3`` blocks.
- Mixed upper bound (real scalar blocks): Fan, Tits and Doyle (1991, IEEE TAC
  36(1)): mu <= beta if ``M^H X_z M + j (G M - M^H G^H) - beta^2 X_w <= 0`` for
  some ``X = diag(d_j^2 I) > 0`` and real ``G`` nonzero only on the real blocks.
  We minimize its largest generalized eigenvalue over ``(log d, asinh g)`` the
  same way, starting from the complex optimum; the bound is the exact eigenvalue
  at the returned scalings, and never more than the complex bound.  A neighbour
  polish (:func:`neighbour_polish`) then re-tries frequencies that stand out above
  their grid neighbours from the neighbours' scalings (the isolated spikes of the
  ball's robust-stability curve, 0.15 to 0.4 between neighbours at 0.15).

Why our own code: the usual route is one LMI per frequency (cvxpy), two to three
orders of magnitude slower for dense grids; see :mod:`maglev_cli.mu`.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from maglev_cli.mu import compiled_descent
from maglev_cli.mu.common import ASINH_G_MAX, LOG_D_MAX, TEMPERATURES, Layout, many_blocks, scale
from maglev_cli.mu.descent import _BACKTRACKS, bfgs_stages, newton_stages, warm_started_descent
from maglev_cli.mu.shapes import (gshape_gradient, gshape_parts, mean_gshape, mean_log_diag, n_gshape, n_shape,
    shape_factors, shape_gradient)

# Progress toward an optimum at infinity comes in small steps, so the per-step
# stopping test of the mixed descent is 100 times stricter than for the (convex)
# complex bound; each temperature stage gets at most _MIXED_ITERS quasi-Newton steps
# when all scalar blocks are single (the bound is exact at whatever scalings the
# descent stops).
_MIXED_TOL = 1e-2
_MIXED_ITERS = 60
_MIXED_TEMPS = TEMPERATURES
# Without repeated scalar blocks the mixed descent is Newton's method on the same
# smoothed objective (_mixed_objective_hess, descent.newton_stages; issue 17): its
# stopping test is on the predicted decrease (half the Newton decrement), 1e-3 tol in
# lambda of the normalized matrix, at most _NEWTON_ITERS steps per temperature.
# Measured on the ball loop (1000 frequencies): the mixed part in two thirds of the
# quasi-Newton descent's CPU time, never above it by more than 3e-6 (relative) and below
# it by up to 3e-3 at ~110 frequencies.  OFF by default (_USE_NEWTON = False: the
# quasi-Newton descent for every structure).  It used to make the ball's dk design jump
# (0.7902 -> 1.161): not the bound's fault but the K step's, whose Riccati gamma search
# gave wrong optima on some D-scaled plants, so D-K's automatic D order followed noise
# (fixed in synthesis/hinf.py: an optimum refuted by its own controller).  Measured since
# (paper specs, `bench/paper_specs.py` at c8c6019, off / on): ball dk 0.7467 / 0.7090, dgk
# 0.5498 / 0.5453, amb_axis dk 0.6552 / 0.6512, dgk 0.6393 / 0.6496, beam, stage and the
# spindle's robust designs identical; ball design 52.8 / 63.4 s wall (its dk controller's
# nonlinear gap-range study, 3 / 15 s) and the mixed bound 149x / 131x one SVD
# (bench/mu_mixed.py, issue 17's target 50x).  Still off: one design worse and the ball
# slower, for a speed-up that does not reach the target; and since the quasi-Newton
# descent runs compiled (_COMPILED below) the batched Newton descent is the slower one
# (ball loop, 1000 frequencies: 117x against 82x one SVD, bench/mu_mixed.py --newton).
_USE_NEWTON = False
# The quasi-Newton descents of the complex and the mixed bound compiled per row
# (mu/compiled_descent.py, numba) for structures with real blocks and no repeated
# scalar blocks (the ball's and amb_axis's; the complex one below common.MANY_BLOCKS
# blocks, above which its own large-structure descent runs): there the mixed bound's
# batched descent was mostly call overhead (ball loop, 160 frequencies: the mixed descent
# 0.239 s batched, 0.031 s compiled).  Complex-only structures (the beam's, the
# stage's) keep the batched descent: their bounds cost little, and importing numba and
# loading the compiled code would add about a second to each process (the beam's
# design 9.8 -> 10.7 s when they were compiled too).  On that path the complex bound's start
# (Osborne's sweeps) and final exact value (sigma_max and its vector from the Gram matrix)
# are compiled too.  False: numpy for every structure.
_COMPILED = True
_NEWTON_TOL = 1e-3
_NEWTON_ITERS = 30
_NEWTON_TEMPS = TEMPERATURES
# Structures with many blocks (common.many_blocks; issue 17: 64 scalar blocks on 300
# frequencies) take the complex descent with settings for large matrices, where one objective evaluation is an O(n^3) decomposition and not
# Python overhead: the objective from the eigendecomposition of the Gram matrix
# A^H A (about half the cost of an SVD at n = 64; the smoothed maximum needs the top
# singular values only to their leading digits, and the bound itself is recomputed by
# an SVD), the last three temperatures of the schedule (from the Osborne start the
# first two only cost steps), at most _MANY_ITERS steps per stage and a per-step
# stopping test of at least _MANY_TOL.  Measured on bench/mu_blocks.py (64 blocks):
# the bounds stay within 1e-3 (relative) of the fully converged five-stage descent at
# a third of its cost.  Smaller structures (the papers' 2 to 5 blocks) keep the
# schedule above unchanged.
# Line searches of the small structures' descents put their remaining step lengths in
# one objective call once the rejected rows times those lengths are at most _MERGE_ROWS
# (descent._merged_backtracks: the same result, fewer calls; the small structures'
# objectives are mostly per-call cost: the mixed one on the ball loop about
# 150 us per call and 6 us per row; merged, its 735 calls there become 642).
_MERGE_ROWS = 64
_MANY_TEMPS = TEMPERATURES[1:4]
_MANY_ITERS = 30
_MANY_TOL = 1e-4


_merging_bfgs = partial(bfgs_stages, merge_rows=_MERGE_ROWS)


def _compiled(M, lay, kind):
    """The descent of the complex or mixed bound compiled per row (mu/compiled_descent.py).

    The first one in a process imports numba and loads the compiled code (about 0.5 s:
    0.68 s for the first bound of a ball case on 160 frequencies, 0.20 s for the second).
    """
    code = compiled_descent.COMPLEX if kind == "complex" else compiled_descent.MIXED
    return compiled_descent.CompiledDescent(M, lay, code, _BACKTRACKS)


def _osborne(M: np.ndarray, lay: Layout, sweeps: int = 12, kernel=None) -> np.ndarray:
    """Osborne balancing of the block-norm matrix: warm start for log d, shape (F, nb).

    N_ij = ||M[z_i, w_j]||_F.  Coordinate descent on sum_ij (d_i N_ij / d_j)^2:
    the minimizing d_i satisfies d_i^4 = sum_{j!=i} N_ji^2 d_j^2 / sum_{j!=i} N_ij^2 / d_j^2.
    With ``kernel`` (a CompiledDescent), the sweeps run compiled per frequency (the same
    updates; on the ball's loop 9 ms of Python-level passes over the grid, issue 17).
    """
    F, nb = M.shape[0], lay.nb
    x = np.zeros((F, nb))
    if nb == 1:
        return x
    # Ez^T |M|^2 Ew: with many blocks as two matrix products, since a three-operand
    # einsum sums over all index combinations at once, O(F n^4) (16 s of 30 at 64
    # blocks); small structures keep the einsum, whose rounding their descents (and
    # the reference numbers of the papers' loops) were tuned on.
    if many_blocks(lay):
        N2 = np.ascontiguousarray(lay.Ez.T @ (np.abs(M) ** 2) @ lay.Ew)
    else:
        N2 = np.einsum("zi,fzw,wj->fij", lay.Ez, np.abs(M) ** 2, lay.Ew)
    idx = np.arange(nb)
    N2[:, idx, idx] = 0.0
    if kernel is not None:
        return kernel.osborne(N2, sweeps, LOG_D_MAX)
    N2T = np.swapaxes(N2, 1, 2)
    if many_blocks(lay):
        N2T = np.ascontiguousarray(N2T)  # columns read as contiguous rows
    tiny = 1e-300
    for _ in range(sweeps):
        for i in range(nb):
            d2 = np.exp(2 * x)
            row = np.einsum("fj,fj->f", N2[:, i, :], 1.0 / d2)
            col = np.einsum("fj,fj->f", N2T[:, i, :], d2)
            ok = (row > tiny) & (col > tiny)
            x[ok, i] = 0.25 * np.log(col[ok] / row[ok])
        x = np.clip(x - x[:, -1:], -LOG_D_MAX, LOG_D_MAX)
    return x


def _complex_objective(M, lay, p, t):
    """Smoothed log sigma_max^2 of D M D^-1, its gradient in p, and the exact value.

    p = [x, s]: log d per block and the full-D parameters of repeated blocks
    (:mod:`.mu_shapes`).  f_t = t log sum_k exp(log(sigma_k^2) / t) (>= log sigma_max^2,
    by at most t log n); d log sigma_k^2 / d x_j = 2 (|u_k|^2 - |v_k|^2) summed over block
    j's entries, and for E = dT_j T_j^-1 on a repeated block,
    d log sigma_k^2 = 2 Re tr(E (u_k u_k^H - v_k v_k^H)) on its entries.
    """
    nb = lay.nb
    Ks = shape_factors(lay, p[:, nb:]) if lay.rep else None
    U, s, Vh = np.linalg.svd(scale(M, lay, p[:, :nb], Ks), full_matrices=False)
    smax = s[:, 0]
    ls = 2.0 * np.log(np.maximum(s, 1e-300 + 1e-17 * smax[:, None]))
    top = ls[:, 0]
    e = np.exp((ls - top[:, None]) / t)
    tot = e.sum(axis=1)
    wk = e / tot[:, None]
    f = top + t * np.log(tot)
    uu = np.einsum("ak,aik->ai", wk, np.abs(U) ** 2) @ lay.Ez
    vv = np.einsum("ak,aki->ai", wk, np.abs(Vh) ** 2) @ lay.Ew
    grad = 2.0 * (uu - vv)
    if lay.rep:
        Zs = []
        for _, zi, wi, _, _ in lay.rep:
            Ub = U[:, zi, :]
            Vb = np.conj(np.swapaxes(Vh[:, :, wi], 1, 2))
            Zs.append(2.0 * ((Ub * wk[:, None, :]) @ _ct(Ub) - (Vb * wk[:, None, :]) @ _ct(Vb)))
        grad = np.concatenate([grad, shape_gradient(lay, Ks, Zs)], axis=1)
    return f, grad, top


def _complex_objective_gram(M, lay, p, t):
    """:func:`_complex_objective` for scalar scalings from ``eigh(A^H A)``, A = D M D^-1.

    sigma_k^2 = lambda_k(A^H A) with right singular vectors v_k = V[:, k] and
    u_k = A v_k / sigma_k; the Gram matrix squares the condition, which only costs
    the singular values far below the top, whose weights in the smoothed maximum are
    zero at every temperature used.  Only the eigenvalues with a weight above 1e-14
    get their u_k computed.
    """
    A = scale(M, lay, p[:, :lay.nb])
    lam, V = np.linalg.eigh(_ct(A) @ A)
    lam, V = lam[:, ::-1], V[:, :, ::-1]
    top = np.log(np.maximum(lam[:, 0], 1e-300))
    ls = np.log(np.maximum(lam, 1e-300 + 1e-34 * lam[:, :1]))
    e = np.exp((ls - top[:, None]) / t)
    tot = e.sum(axis=1)
    wk = e / tot[:, None]
    f = top + t * np.log(tot)
    k = int(np.max(np.sum(wk > 1e-14, axis=1)))
    Vk = V[:, :, :k]
    Uk = (A @ Vk) / np.sqrt(np.maximum(lam[:, None, :k], 1e-300))
    uu = np.einsum("ak,aik->ai", wk[:, :k], np.abs(Uk) ** 2) @ lay.Ez
    vv = np.einsum("ak,aik->ai", wk[:, :k], np.abs(Vk) ** 2) @ lay.Ew
    return f, 2.0 * (uu - vv), top


def _ct(A):
    return np.conj(np.swapaxes(A, -1, -2))


def complex_upper(M, lay, tol, max_iter, stop_below=None):
    """Complex-block upper bound.

    Returns log d (F, nb) (for a repeated block the log of |det T_j|^(1/r)), the
    full-D parameters s (F, n_shape), the bound (F,), and the power-iteration start
    b = T_w^-1 v, w = T_w^H v from the top right singular vector v of T_z M T_w^-1
    (M b = sigma T_z^-1 u and M^H (T_z^H u) = sigma T_w^H v).

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrix seen by Delta, one per frequency.
    lay : Layout
        Layout of the block structure.
    tol : float
        Stopping tolerance of the descent.
    max_iter : int
        Iteration bound per temperature stage of the descent.
    stop_below : ndarray, shape (F,), optional
        Per frequency, a value at which the descent may stop (a certified lower
        bound times ``1 + tol``: below it the bound cannot improve by more than tol).

    Returns
    -------
    log_d : ndarray, shape (F, nb)
        Log-scalings per block, last block 0.
    s : ndarray, shape (F, n_shape)
        Full-D parameters of the repeated scalar blocks.
    upper : ndarray, shape (F,)
        The bound: exact ``sigma_max(T_z M T_w^-1)`` at the returned scalings.
    start : tuple of ndarray
        ``(b, w)``, each (F, nw): the power-iteration start.
    """
    nb, ns = lay.nb, n_shape(lay)
    F = M.shape[0]
    stages = None
    if not many_blocks(lay) and (nb > 1 or ns) and _COMPILED and compiled_descent.supported(lay) and lay.any_real:
        stages = _compiled(M, lay, "complex")
    p0 = np.concatenate([_osborne(M, lay, kernel=stages), np.zeros((F, ns))], axis=1)
    free = np.ones(nb + ns, dtype=bool)
    free[nb - 1] = False
    stop = -np.inf if stop_below is None else 2.0 * np.log(np.maximum(stop_below, 1e-300))
    if many_blocks(lay):
        p = warm_started_descent(lambda idx, q, t: _complex_objective_gram(M[idx], lay, q, t), p0, free,
                                 max(tol, _MANY_TOL), min(max_iter, _MANY_ITERS), stop_below=stop,
                                 temperatures=_MANY_TEMPS)
        p[:, :nb] = np.clip(p[:, :nb], -LOG_D_MAX, LOG_D_MAX)
    elif nb > 1 or ns:
        if stages is not None:
            fun = stages.objective
        else:
            stages = _merging_bfgs

            def fun(idx, q, t):
                return _complex_objective(M[idx], lay, q, t)
        p = warm_started_descent(fun, p0, free, tol, max_iter, stop_below=stop, stages=stages)
        p[:, :nb] = np.clip(p[:, :nb], -LOG_D_MAX, LOG_D_MAX)
    else:
        p = p0
    x, sh = p[:, :nb], p[:, nb:]
    Ks = shape_factors(lay, sh) if lay.rep else None
    # The bound is the exact sigma_max at the returned D (one SVD, no smoothing; on the
    # compiled path from the Gram matrix, as accurate for the largest singular value).
    if hasattr(stages, "top_pairs"):
        smax, v = stages.top_pairs(x)
    else:
        _, s, Vh = np.linalg.svd(scale(M, lay, x, Ks), full_matrices=False)
        smax, v = s[:, 0], Vh[:, 0, :].conj()
    dw = np.exp(x @ lay.Ew.T)
    b0, w0 = v / dw, v * dw
    for (_, _, wi, _, _), K in zip(lay.rep, Ks or []):
        b0[:, wi] = np.linalg.solve(K, b0[:, wi, None])[:, :, 0]
        w0[:, wi] = (_ct(K) @ w0[:, wi, None])[:, :, 0]
    return _effective_log_d(lay, x, sh), sh, smax, (b0, w0)


def _effective_log_d(lay, x, s):
    """One log d per block: log |det T_j|^(1/r), shifted so that the last block has d = 1
    (a common factor of all T_j leaves T M T^-1 unchanged)."""
    xe = x + mean_log_diag(lay, s)
    return xe - xe[:, -1:]


def _mixed_objective(M, lay, p, t):
    """Smoothed largest eigenvalue of the mixed-bound matrix, its gradient, the exact value.

    p = [x, g, s, h] (log d per block, g per block used on real blocks only, the
    full-D parameters s and full-G parameters h of repeated blocks, see
    :mod:`.mu_shapes`).  With M' = T_z M T_w^-1 and G (n_w x n_z, G'_j = g_j I + H_j on
    the real blocks), H = M'^H M' + j (G M' - M'^H G^H); lambda_max(H) <= beta^2 is the
    Fan-Tits-Doyle condition M^H X M + j (G_lmi M - M^H G_lmi^H) <= beta^2 X with
    X = T^H T and G_lmi = T_w^H G T_z.  For an eigenpair (lambda, v), p = M' v, s = M'^H p,
    q = G^H v, r = M'^H q: a change dM' = E M' - M' E (E = dT T^-1 on both sides) gives
    d lambda = 2 Re(p^H dM' v) - 2 Im(q^H dM' v) = Re tr(E Z) with
    Z = 2 (p p^H - v s^H) + 2j (p q^H - v r^H) on the block's entries, so
    d lambda / d x_j = 2|p_zj|^2 - 2 Re(s_wj^H v_wj) - 2 Im(q_zj^H p_zj) + 2 Im(r_wj^H v_wj);
    a change dG gives d lambda = -2 Im(v_w^H dG p_z), so d lambda / d g_i = -2 Im(v_wi^H p_zi).
    """
    nb, ns = lay.nb, n_shape(lay)
    A = M.shape[0]
    x, g = p[:, :nb], p[:, nb:2 * nb]
    Ks = shape_factors(lay, p[:, 2 * nb:2 * nb + ns]) if lay.rep else None
    Ms = scale(M, lay, x, Ks)
    sw, sz, Es = lay.wi[lay.s_real], lay.zi[lay.s_real], lay.Es[lay.s_real]
    G = np.zeros((A, lay.nw, lay.nz), dtype=complex)
    G[:, sw, sz] = g @ Es.T  # g at each real position
    rep_real = [b for b in lay.rep if b[4]]
    if rep_real:
        for (_, zi, wi, _, _), Hj in zip(rep_real, gshape_parts(lay, p[:, 2 * nb + ns:])):
            G[:, wi[:, None], zi[None, :]] += Hj
    GM = G @ Ms
    MsH = _ct(Ms)
    H = MsH @ Ms + 1j * (GM - _ct(GM))
    lam, V = np.linalg.eigh(H)
    top = lam[:, -1]
    e = np.exp((lam - top[:, None]) / t)
    tot = e.sum(axis=1)
    wk = e / tot[:, None]
    f = top + t * np.log(tot)
    P = Ms @ V
    S = MsH @ P
    Q = _ct(G) @ V
    T = MsH @ Q
    gx_z = (np.abs(P) ** 2 - (np.conj(Q) * P).imag)  # (A, nz, k)
    gx_w = (-(np.conj(S) * V).real + (np.conj(T) * V).imag)  # (A, nw, k)
    gx = 2.0 * (np.einsum("ak,aik->ai", wk, gx_z) @ lay.Ez + np.einsum("ak,aik->ai", wk, gx_w) @ lay.Ew)
    gg_pos = -2.0 * np.einsum("ak,aik->ai", wk, (np.conj(V[:, sw, :]) * P[:, sz, :]).imag)
    parts = [gx, gg_pos @ Es]
    if lay.rep:
        Pw = P * wk[:, None, :]
        Zs = [2.0 * (Pw[:, zi] @ _ct(P[:, zi]) - (V[:, wi] * wk[:, None, :]) @ _ct(S[:, wi]))
              + 2j * (Pw[:, zi] @ _ct(Q[:, zi]) - (V[:, wi] * wk[:, None, :]) @ _ct(T[:, wi]))
              for _, zi, wi, _, _ in lay.rep]
        parts.append(shape_gradient(lay, Ks, Zs))
        if rep_real:
            parts.append(gshape_gradient(lay, [Pw[:, zi] @ _ct(V[:, wi]) for _, zi, wi, _, _ in rep_real]))
    return f, np.concatenate(parts, axis=1), top


# Rows per call of the Newton objective: its (rows, nb, n, n) intermediates fall out of
# the cache above a few hundred rows (measured on the ball: 24 us/row at 200 rows,
# 68 us/row at 1000).
_CHUNK = 256


def _chunked(objective, M, lay, p, t):
    """``objective(M, lay, p, t)`` evaluated on row chunks of at most ``_CHUNK``, results joined."""
    if M.shape[0] <= _CHUNK:
        return objective(M, lay, p, t)
    parts = [objective(M[i:i + _CHUNK], lay, p[i:i + _CHUNK], t) for i in range(0, M.shape[0], _CHUNK)]
    return tuple(np.concatenate(z, axis=0) for z in zip(*parts))


def _mixed_values(M, lay, p, t):
    """Smoothed and exact largest eigenvalue of the mixed-bound matrix (no derivatives).

    The line-search trials of :func:`_mixed_objective_hess`: the eigenvalues only, for
    structures without repeated scalar blocks; p = [x, g] as there.

    Returns
    -------
    f, exact : ndarray
        Smoothed value (A,) and exact lambda_max (A,).
    """
    nb = lay.nb
    Ms = scale(M, lay, p[:, :nb])
    sw, sz, Es = lay.wi[lay.s_real], lay.zi[lay.s_real], lay.Es[lay.s_real]
    G = np.zeros((M.shape[0], lay.nw, lay.nz), dtype=complex)
    G[:, sw, sz] = p[:, nb:2 * nb] @ Es.T
    GM = G @ Ms
    lam = np.linalg.eigvalsh(_ct(Ms) @ Ms + 1j * (GM - _ct(GM)))
    top = lam[:, -1]
    return top + t * np.log(np.exp((lam - top[:, None]) / t).sum(axis=1)), top


def _mixed_objective_hess(M, lay, p, t):
    """:func:`_mixed_objective` with the Hessian, for structures without repeated scalar blocks.

    p = [x, g] (log d and g per block).  The smoothed maximum is the spectral function
    f = t log tr exp(H / t); with the eigenpairs (lambda_k, v_k) of H, W = exp(H / t) / tr(.)
    and the derivatives C_i = V^H (dH / dp_i) V in the eigenbasis, its Hessian is
    (Daleckii-Krein; e.g. Lewis and Overton 1996, Acta Numerica 5, sec. 5)

        d2f / dp_i dp_j = sum_kl Re(C_i,kl conj(C_j,kl)) xi_kl - grad_i grad_j / t
                          + tr(W d2H / dp_i dp_j),

    xi_kl = (w_k - w_l) / (lambda_k - lambda_l) (w_k / t on the diagonal), evaluated as
    w_hi (1 - exp(-|lambda_k - lambda_l| / t)) / |lambda_k - lambda_l| (no cancellation,
    no overflow).  With M' = T_z M T_w^-1, P = M' V, S = P - j G^H V and
    Y_j = M' diag(Ew_j) V: dM'/dx_j V = R_j = diag(Ez_j) P - Y_j, C_xj = R_j^H S + S^H R_j,
    C_gi = j (B_i - B_i^H) with B_i = sum over block i's real positions of
    conj(V_w)^T P_z; the second derivatives of H are those of M' (the entries of M'
    times (Ez_i - Ew_i)(Ez_j - Ew_j)) and the cross terms j (dG dM' - dM'^H dG^H)
    (H is linear in G).  Checked against central differences of the gradient in
    tests/test_mu_newton.py.

    Returns
    -------
    f, grad, exact, hess : ndarray
        Smoothed value (A,), gradient (A, 2 nb), exact lambda_max (A,) and Hessian
        (A, 2 nb, 2 nb), in the descent's parameters only: the entries of the last
        block's x and of complex blocks' g are 0.
    """
    # (batched matrix products rather than many-operand einsums: those run as unblocked
    # loops, ten times slower at the ball's sizes)
    nb = lay.nb
    A = M.shape[0]
    x, g = p[:, :nb], p[:, nb:2 * nb]
    Ms = scale(M, lay, x)
    sw, sz, Es = lay.wi[lay.s_real], lay.zi[lay.s_real], lay.Es[lay.s_real]
    G = np.zeros((A, lay.nw, lay.nz), dtype=complex)
    G[:, sw, sz] = g @ Es.T
    GM = G @ Ms
    H = _ct(Ms) @ Ms + 1j * (GM - _ct(GM))
    lam, V = np.linalg.eigh(H)
    n = lam.shape[1]
    top = lam[:, -1]
    e = np.exp((lam - top[:, None]) / t)
    tot = e.sum(axis=1)
    w = e / tot[:, None]
    f = top + t * np.log(tot)
    P = Ms @ V  # (A, nz, n)
    S = P - 1j * (_ct(G) @ V)
    Sw = S * w[:, None, :]
    # Only the parameters of the descent: x of every block but the last (whose d stays 1)
    # and g of the real blocks; the other entries of grad and hess are returned as 0.
    xb, gb = np.arange(nb - 1), np.flatnonzero(lay.is_real)
    kx = xb.size
    Ez, Ew, Eg = lay.Ez[:, xb], lay.Ew[:, xb], Es[:, gb]
    # Y_j = M' diag(Ew_j) V and R_j = dM'/dx_j V, (A, kx, nz, n)
    Y = (Ms[:, None, :, :] * Ew.T[None, :, None, :]) @ V[:, None]
    R = Ez.T[None, :, :, None] * P[:, None] - Y
    Cx = _ct(R) @ S[:, None]
    Cx = Cx + _ct(Cx)
    Vw = np.conj(V[:, sw, :])  # (A, np, n) at the real positions
    B = _ct(Eg.T[None, :, :, None] * V[:, None, sw, :]) @ P[:, None, sz, :]
    Cg = 1j * (B - _ct(B))
    k = kx + gb.size
    C = np.concatenate([Cx, Cg], axis=1).reshape(A, k, n * n)
    dg = np.arange(n) * (n + 1)
    gsub = np.einsum("ak,ajk->aj", w, C[:, :, dg].real)
    d = np.abs(lam[:, :, None] - lam[:, None, :]) / t
    whi = np.maximum(w[:, :, None], w[:, None, :])
    xi = whi / t * np.where(d > 1e-8, -np.expm1(-d) / np.where(d > 1e-8, d, 1.0), 1.0 - 0.5 * d)
    hsub = ((C * xi.reshape(A, 1, n * n)) @ _ct(C)).real - gsub[:, :, None] * gsub[:, None, :] / t
    tmp = (np.conj(Y) * Sw[:, None]).sum(axis=-1)  # (A, kx(j), nz)
    Phi = np.swapaxes(tmp @ Ez, 1, 2)  # Phi[i, j]: z in block i, Y_j
    psi = (np.conj(P) * Sw).sum(axis=-1) @ Ez
    chi = tmp.sum(axis=-1)
    T = 2.0 * (-(Phi + np.swapaxes(Phi, 1, 2)).real)
    T[:, np.arange(kx), np.arange(kx)] += 2.0 * (psi + chi).real
    T += 2.0 * ((np.conj(R) * w[:, None, None, :]).reshape(A, kx, -1) @ np.swapaxes(R.reshape(A, kx, -1), 1, 2)).real
    Xg = -2.0 * ((R[:, :, sz, :] * (Vw * w[:, None, :])[:, None]).sum(axis=-1) @ Eg).imag
    hsub[:, :kx, :kx] += T
    hsub[:, :kx, kx:] += Xg
    hsub[:, kx:, :kx] += np.swapaxes(Xg, 1, 2)
    cols = np.r_[xb, nb + gb]
    grad = np.zeros((A, 2 * nb))
    grad[:, cols] = gsub
    hess = np.zeros((A, 2 * nb, 2 * nb))
    hess[:, cols[:, None], cols[None, :]] = hsub
    return f, grad, top, hess


def mixed_upper(M, lay, x0, s0, upper_c, tol, max_iter, lower=None):
    """Mixed (D,G) upper bound; never above the complex bound upper_c.

    x0, s0: the complex optimum (log d per block and full-D parameters, as returned
    by :func:`complex_upper`).  The matrix is normalized by the complex bound c, so
    the search starts at lambda_max = 1 with G = 0 from the complex optimum.
    beta = c sqrt(max(lambda, 0)); a negative lambda_max certifies mu = 0 (no real
    perturbation of any size makes I - M Delta singular) and stops the search at
    that frequency.  With a certified ``lower`` bound, frequencies where the complex
    bound is within tol of it are skipped, and the search stops once
    beta <= (1 + tol) lower: the bound is then within tol of mu and more descent
    cannot change it by more than that.  Returns log d (F, nb) (|det T_j|^(1/r) for
    repeated blocks), g (F, nb) (the mean eigenvalue of G'_j, normalized as in
    MuBoundsResult), the bound and where it improved on upper_c.

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrix seen by Delta, one per frequency.
    lay : Layout
        Layout of the block structure (with real blocks).
    x0 : ndarray, shape (F, nb)
        Log d of the complex optimum.
    s0 : ndarray, shape (F, n_shape)
        Full-D parameters of the complex optimum.
    upper_c : ndarray, shape (F,)
        The complex upper bound.
    tol : float
        Relative tolerance (the descent's own stopping test is ``1e-2 tol``).
    max_iter : int
        Iteration bound per temperature stage (capped at 60 without repeated blocks).
    lower : ndarray, shape (F,), optional
        Certified lower bound; frequencies with ``lower >= (1 - tol) upper_c`` are skipped.

    Returns
    -------
    log_d : ndarray, shape (F, nb)
        Log-scalings (``x0`` where the bound did not improve).
    g : ndarray, shape (F, nb)
        Normalized real G scalings (zero on complex blocks and where not improved).
    upper : ndarray, shape (F,)
        The bound, ``<= upper_c``.
    improved : ndarray of bool, shape (F,)
        Where the mixed bound is below ``upper_c``.
    """
    F, nb = M.shape[0], lay.nb
    lower = np.zeros(F) if lower is None else np.asarray(lower, dtype=float)
    todo = np.flatnonzero((upper_c > 0) & (lower < (1.0 - tol) * upper_c))
    x = x0.copy()
    g = np.zeros((F, nb))
    upper = upper_c.copy()
    improved = np.zeros(F, dtype=bool)
    if todo.size == 0:
        return x, g, upper, improved
    xs, gs, upper[todo], improved[todo] = _mixed_descent(M[todo], lay, x0[todo], s0[todo], upper_c[todo],
                                                         lower[todo], tol, max_iter)
    x[todo], g[todo] = xs, gs
    return x, g, upper, improved


def _mixed_descent(M, lay, x0_eff, s0, upper_c, lower, tol, max_iter):
    """The descent of :func:`mixed_upper` on frequencies with upper_c > 0."""
    F, nb = M.shape[0], lay.nb
    ns, nh = n_shape(lay), n_gshape(lay)
    c = upper_c
    Mn = M / c[:, None, None]
    free = np.concatenate([np.arange(nb) < nb - 1, lay.is_real, np.ones(ns + nh, dtype=bool)])
    x0 = x0_eff - mean_log_diag(lay, s0)
    x0 = x0 - x0[:, -1:]  # the last block's d stays 1 in the descent
    p0 = np.concatenate([x0, np.zeros((F, nb)), s0, np.zeros((F, nh))], axis=1)
    # lambda_max of the normalized matrix at which the bound is within tol of lower
    stop = (lower * (1.0 + tol) / c) ** 2
    gs = slice(nb, 2 * nb)
    # G parameters (g_j and the full-G parts h) are searched as asinh(G)
    ga = np.r_[nb:2 * nb, 2 * nb + ns:2 * nb + ns + nh]

    # The search runs in gamma = asinh(g): an optimal g may be far out (a real block
    # whose G grows without bound, like a D of a reducible M) and sinh reaches it in
    # few steps of bounded length.
    def fun(idx, p, t):
        q = p.copy()
        gam = np.clip(p[:, ga], -ASINH_G_MAX, ASINH_G_MAX)
        q[:, ga] = np.sinh(gam)
        f, grad, ex = _mixed_objective(Mn[idx], lay, q, t)
        grad[:, ga] *= np.cosh(gam)
        return f, grad, ex

    # full D, G blocks converge more slowly (G far out): no cap below max_iter there
    iters = max_iter if lay.rep else min(max_iter, _MIXED_ITERS)
    stages = _merging_bfgs
    if _COMPILED and not _USE_NEWTON and compiled_descent.supported(lay):
        stages = _compiled(Mn, lay, "mixed")
        fun = stages.objective
    if lay.rep or not _USE_NEWTON:
        p = warm_started_descent(fun, p0, free, _MIXED_TOL * tol, iters, stop_below=stop, temperatures=_MIXED_TEMPS,
                                 stages=stages)
    else:
        def fun_h(idx, p, t):
            q = p.copy()
            gam = np.clip(p[:, ga], -ASINH_G_MAX, ASINH_G_MAX)
            sh, ch = np.sinh(gam), np.cosh(gam)
            q[:, ga] = sh
            f, grad, ex, hess = _chunked(_mixed_objective_hess, Mn[idx], lay, q, t)
            # chain rule for g = sinh(gamma): d2f/dgamma2 = f_gg cosh^2 + f_g sinh
            hess[:, :, ga] *= ch[:, None, :]
            hess[:, ga, :] *= ch[:, :, None]
            hess[:, ga, ga] += grad[:, ga] * sh
            grad[:, ga] *= ch
            return f, grad, ex, hess

        def val_h(idx, p, t):
            q = p.copy()
            q[:, ga] = np.sinh(np.clip(p[:, ga], -ASINH_G_MAX, ASINH_G_MAX))
            return _chunked(_mixed_values, Mn[idx], lay, q, t)

        p = warm_started_descent(fun_h, p0, free, _NEWTON_TOL * tol, min(max_iter, _NEWTON_ITERS), stop_below=stop,
                                 temperatures=_NEWTON_TEMPS, stages=newton_stages, values=val_h)
    p[:, :nb] = np.clip(p[:, :nb], -LOG_D_MAX, LOG_D_MAX)
    lam = fun(np.arange(F), p, TEMPERATURES[-1])[2]  # exact lambda_max at the returned scalings
    p, lam = neighbour_polish(fun, p, lam, c, upper_c, free, ga, _MIXED_TOL * tol, iters, stop_below=stop,
                              stages=stages)
    p[:, ga] = np.sinh(np.clip(p[:, ga], -ASINH_G_MAX, ASINH_G_MAX))
    beta = c * np.sqrt(np.maximum(lam, 0.0))
    improved = beta < upper_c
    upper = np.where(improved, beta, upper_c)
    x = np.where(improved[:, None], _effective_log_d(lay, p[:, :nb], p[:, 2 * nb:2 * nb + ns]), x0_eff)
    gm = p[:, gs] + mean_gshape(lay, p[:, 2 * nb + ns:])
    # sigma-form normalization: G_hat = G / beta with A = D M D^-1 / beta (see MuBoundsResult)
    rl = np.sqrt(np.maximum(lam, 0.0))
    g = np.where(improved[:, None] & (rl[:, None] > 0), gm / np.where(rl > 0, rl, 1.0)[:, None], 0.0)
    g = np.where(improved[:, None] & (rl[:, None] == 0), gm, g)
    g = np.where(lay.is_real, g, 0.0)
    return x, g, upper, improved


# Neighbour polish of the mixed bound (see neighbour_polish).  A frequency is flagged
# when its bound exceeds the smaller of its grid neighbours' by more than
# _POLISH_RTOL (relative); _POLISH_SWEEPS rounds over the grid, alternating forward
# and backward, each handling all flagged frequencies at once.
_POLISH_RTOL = 1e-2
_POLISH_SWEEPS = 4
_POLISH_TEMPS = TEMPERATURES[2:]


def neighbour_polish(fun, p, lam, c, upper_c, free, ga, tol, max_iter, stop_below=-np.inf,
                     rtol=_POLISH_RTOL, sweeps=_POLISH_SWEEPS, stages=None):
    """Polish upward outliers of the mixed bound along the grid with the neighbours' scalings.

    The mixed descent is not convex in its parameters and stops after a bounded
    number of steps, so at isolated frequencies it can stop well above the value it
    reaches next door (loose, not wrong: "spikes").  At every frequency whose bound
    ``b_i = min(c_i sqrt(lambda_i), upper_c_i)`` exceeds ``(1 + rtol)`` times the
    smaller of its neighbours', the exact ``lambda_max`` is evaluated at the left and
    right neighbours' scalings, and where one of them is lower the descent restarts
    from it (low temperatures only); each frequency keeps the smallest exact value
    seen, so the bound never rises.

    Validity: for any ``X = T^H T > 0`` with the block structure and any ``G`` with
    the structure of the real blocks (``g_j I`` on a real scalar, Hermitian on a
    repeated real block), ``lambda = lambda_max(H)`` of
    ``H = M'^H M' + j (G M' - M'^H G^H)``, ``M' = T_z M_n T_w^-1``, makes the
    Fan-Tits-Doyle inequality ``M_n^H X M_n + j (G_l M_n - M_n^H G_l^H) <= lambda X``
    hold with ``G_l = T_w^H G T_z`` (multiply ``H <= lambda I`` by ``T_w^H`` and ``T_w``),
    so ``mu(M_n) <= sqrt(lambda)`` whatever ``(T, G)`` are: a neighbour's scalings give
    a valid bound here.  The rows are normalized, ``M_n = M / c``, so a neighbour
    k's G is carried over as ``G c_k / c_i`` (the inequality is homogeneous: the
    same unnormalized G); D does not depend on the normalization.

    Parameters
    ----------
    fun : callable
        ``fun(idx, p, t) -> (f_smooth, grad, exact)`` of the mixed descent on rows
        ``idx``; ``exact`` is ``lambda_max`` of the row's normalized matrix.
    p : ndarray, shape (F, m)
        The descent's parameters per row, G columns (``ga``) in asinh form.
    lam : ndarray, shape (F,)
        Exact ``lambda_max`` at ``p``.
    c : ndarray, shape (F,)
        Normalization of each row (the bound is ``c sqrt(max(lambda, 0))``).
    upper_c : ndarray, shape (F,)
        The complex bound per row (the bound is at most this).
    free : ndarray of bool, shape (m,)
        Optimized columns of ``p``.
    ga : ndarray of int
        Columns of ``p`` holding G parameters as ``asinh(G)``.
    tol : float
        Stopping tolerance of the restarted descent.
    max_iter : int
        Iteration bound per temperature stage of the restarted descent.
    stop_below : float or ndarray, shape (F,)
        Per row, ``lambda`` below which the bound is decided (the restart stops).
    rtol : float
        Relative excess over the smaller neighbour that flags a frequency.
    sweeps : int
        Rounds over the grid.
    stages : callable, optional
        The staged minimizer of the restarts (default: ``bfgs_stages`` with merged
        backtracking); one with ``takes_rows`` is given the rows (``rows=``).

    Returns
    -------
    p : ndarray, shape (F, m)
        Parameters, changed only where the exact value went down.
    lam : ndarray, shape (F,)
        Exact ``lambda_max`` at the returned ``p``, never above the input's.
    """
    F = p.shape[0]
    if F < 3:
        return p, lam
    p, lam = p.copy(), lam.copy()
    stop_below = np.broadcast_to(np.asarray(stop_below, dtype=float), (F,))
    for sweep in range(sweeps):
        b = np.minimum(c * np.sqrt(np.maximum(lam, 0.0)), upper_c)
        nbr = np.minimum(np.r_[np.inf, b[:-1]], np.r_[b[1:], np.inf])
        flag = np.flatnonzero((b > (1.0 + rtol) * nbr) & (lam >= stop_below))
        if flag.size == 0:
            break
        # alternate the order in which the neighbours are tried (forward, then backward)
        sides = (-1, 1) if sweep % 2 == 0 else (1, -1)
        best_p, best = p[flag].copy(), lam[flag].copy()
        for side in sides:
            k = flag + side
            ok = (k >= 0) & (k < F)
            rows, k = flag[ok], k[ok]
            cand = p[k].copy()
            cand[:, ga] = np.arcsinh(np.sinh(np.clip(cand[:, ga], -ASINH_G_MAX, ASINH_G_MAX))
                                     * (c[k] / c[rows])[:, None])
            e = fun(rows, cand, _POLISH_TEMPS[-1])[2]
            sel = np.flatnonzero(ok)
            better = e < best[sel]
            best[sel[better]], best_p[sel[better]] = e[better], cand[better]
        moved = np.flatnonzero(best < lam[flag])
        if moved.size == 0:
            break
        rows = flag[moved]
        # restart the descent from the neighbour's point; it keeps the best exact value seen,
        # which is at most the start's
        stages = _merging_bfgs if stages is None else stages
        kw = {"rows": rows} if getattr(stages, "takes_rows", False) else {}
        q, e = stages(lambda idx, pp, t, rows=rows: fun(rows[idx], pp, t), best_p[moved], free, tol, max_iter, 2.0,
                      temperatures=_POLISH_TEMPS, stop_below=stop_below[rows], **kw)
        e = np.minimum(e, best[moved])
        q = np.where((e < best[moved])[:, None], q, best_p[moved])
        keep = e < lam[rows]
        p[rows[keep]], lam[rows[keep]] = q[keep], e[keep]
    return p, lam
