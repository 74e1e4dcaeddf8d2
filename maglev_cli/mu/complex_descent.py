"""The complex D-scaled upper bound with many scalar blocks: the objective from a tracked subspace.

With many blocks (``common.many_blocks``: 64 complex scalars on 300 frequencies in
``bench/mu_blocks.py``, issue 17) the cost of the complex upper bound is one full
eigendecomposition of the Gram matrix ``H = A^H A`` (``A = D M D^-1``) per descent
evaluation: O(n^3), 80 % of the bounds' time.  The smoothed maximum of
:func:`maglev_cli.mu.upper._complex_objective_gram` only weighs the eigenvalues
near the top (weights below 1e-14 below ``0.9 lambda_max`` at the highest
temperature used), so this objective keeps, per frequency, an orthonormal basis
of the top ``k`` eigenvectors and refreshes it at every new point: a Rayleigh-Ritz
step on the stored basis, then, until the residuals are small, Chebyshev-filtered
subspace iteration (Saad, "Numerical Methods for Large Eigenvalue Problems", 2nd
ed., 2011, sec. 5.1 and 7.4; Zhou and Saad 2007): products with ``M`` and ``M^H``
of O(n^2 k), a batched QR of n x k and an eigendecomposition of k x k.  The
descent moves the point by small steps, so the basis of the last point is one or
two filtered steps from converged (64 blocks: 8 % of the evaluations accept the
stored basis, three quarters need one step; 2x faster than the full ``eigh``).
Products with ``M^H`` are taken as ``(W^H M)^H``, so no copy of ``M^H`` is stored
or gathered for the rows of a call, and the rows still iterating are gathered into
a smaller stack only once a quarter of them has converged (bench/mu_blocks.py at
64 blocks, back to back: 4.68 -> 4.31 s CPU, the same bounds to 3e-8; compaction
thresholds from 0.5 to 1 alike within the noise of the machine's load).

Measured and not taken (issue 17, 64 blocks on 300 frequencies, descent alone): a
Newton descent (:func:`maglev_cli.mu.descent.newton_stages`) with the exact Hessian
of this objective (full ``eigh``, Daleckii-Krein terms only for the weighted
eigenvalues; checked against finite differences to 2e-9) and the subspace objective
for the line search needs 5.6 Hessians and 10 values per frequency at the 1e-4 test
(5.3-5.9 s CPU against 4.3-4.4 s here, the bound up to 2.6e-3 higher at 34
frequencies) or 9 and 14 at 1e-5 (10.6 s against 5.5 s, within 2.8e-4); the same
Hessian without the full ``eigh`` (the terms off the subspace from one solve with
``lambda_k I - H`` per weighted eigenvalue, exact to 1e-13) costs as much as the
``eigh``; quasi-Newton steps preconditioned by the exact Hessian at each stage's
start take 28 evaluations per frequency, as many as now (the count is not set by
the curvature), and Newton steps on a stale Hessian end up to 2.8 % higher.

Accuracy: a Ritz pair is accepted when its residual ``|H x - theta x|`` is below
``_RTOL`` times ``theta_max`` for every Ritz value that carries weight; rows
that do not get there in ``_MAX_STEPS`` steps, or whose weighted eigenvalues
fill the basis, fall back to the full ``eigh``.  A Ritz value never exceeds the
eigenvalue it approximates, so a wrong subspace can only make the descent's
value too low, never make the bound invalid: the bound itself is recomputed by
a singular value decomposition at the returned scalings (:func:`many_block_upper`),
and frequencies where that exceeds the descent's value are descended again on the
full objective.

Why our own code: scipy's sparse eigensolvers (ARPACK, LOBPCG) solve one matrix
per call; the 300 small problems per descent step would pay the call overhead
300 times and could not reuse the previous point's basis across the batch.
"""

from __future__ import annotations

import numpy as np

from maglev_cli.mu.common import LOG_D_MAX, TEMPERATURES, Layout, scale
from maglev_cli.mu.descent import bfgs_stages, warm_started_descent
from maglev_cli.mu.upper import _complex_objective_gram

# Basis size of the tracked subspace (the weighted eigenvalues are 1 to 4 at 64
# blocks; the rest speeds up the convergence of the top ones by lambda_{k+1} / lambda_1).
SUBSPACE = 8
# Smallest matrix (min of n_z, n_w) that takes the subspace objective: at 16 blocks the
# full eigh of 16 x 16 costs less than the subspace steps (bench/mu_blocks.py: 0.98 s
# against 0.64 s), at 64 the subspace objective is 2x faster.
SUBSPACE_MIN = 32
# Relative residual |H x - theta x| / theta_max at which a Ritz pair is accepted,
# and the largest number of subspace steps per evaluation before the full eigh.  The
# Ritz value's error is of the order of the residual squared over the gap: 3e-5 (was
# 1e-5) takes fewer filter steps, bench/mu_blocks.py at 64 blocks 7 % less CPU, the
# bound's largest excess over a long full descent unchanged (9.2e-4), its mean 2.0e-4
# -> 2.1e-4.
_RTOL = 3e-5
_MAX_STEPS = 6
# degree of the Chebyshev filter of a subspace step (see SubspaceGramObjective._filter)
_DEGREE = 3
# The descent's settings for many blocks (those of upper.complex_upper before this
# module: from the Osborne start the first two temperatures only cost steps, at most
# 30 quasi-Newton steps per stage, a per-step stopping test of at least 1e-4; the
# bounds within 1e-3 of a fully converged five-stage descent, bench/mu_blocks.py).
MANY_TEMPS = TEMPERATURES[1:4]
MANY_ITERS = 30
MANY_TOL = 1e-4
# fraction of the stacked rows still iterating at or below which a subspace step
# gathers their matrices into a smaller stack (see SubspaceGramObjective._subspace)
_COMPACT = 0.75
# weights below this are not computed (as in upper._complex_objective_gram)
_W_MIN = 1e-14


def _ct(A):
    return np.conj(np.swapaxes(A, -1, -2))


class SubspaceGramObjective:
    """Smoothed ``log lambda_max(A^H A)`` over log-scalings, from a per-row tracked subspace.

    ``obj(idx, p, t)`` has the signature of the descent's objective
    (:func:`maglev_cli.mu.descent.bfgs_stages`): for the grid rows ``idx`` and
    log-scalings ``p`` (a, nb) at temperature ``t`` it returns the smoothed value
    ``t log sum_k exp(log(lambda_k) / t)``, its gradient and the exact
    ``log lambda_max`` (both as in :func:`maglev_cli.mu.upper._complex_objective_gram`).
    Scalar blocks only (no repeated scalar, the many-block structures).

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrices seen by Delta, one per grid row.
    lay : Layout
        Layout of the block structure.
    k : int
        Basis size of the tracked subspace (capped at ``nw``).
    """

    def __init__(self, M: np.ndarray, lay: Layout, k: int = SUBSPACE):
        self.M = M
        self.lay = lay
        F, _, nw = M.shape
        self.k = int(min(k, nw))
        self.V = np.zeros((F, nw, self.k), dtype=complex)
        self.has = np.zeros(F, dtype=bool)
        # rows evaluated before (a row whose basis was dropped takes the full eigh, not a neighbour's)
        self.seen = np.zeros(F, dtype=bool)
        self.full_evals = 0
        self.sub_evals = 0

    def __call__(self, idx, p, t):
        """Smoothed value, gradient and exact ``log lambda_max`` on the rows ``idx``.

        Parameters
        ----------
        idx : ndarray of int, shape (a,)
            Grid rows.
        p : ndarray, shape (a, nb)
            Log-scalings per block.
        t : float
            Temperature of the smoothed maximum.

        Returns
        -------
        f : ndarray, shape (a,)
            Smoothed ``log lambda_max``.
        grad : ndarray, shape (a, nb)
            Its gradient in ``p``.
        exact : ndarray, shape (a,)
            ``log lambda_max`` (of the Ritz values on subspace rows).
        """
        idx = np.asarray(idx)
        a = idx.size
        nb = self.lay.nb
        f, grad, top = np.empty(a), np.empty((a, nb)), np.empty(a)
        x = p[:, :nb]
        dz = np.exp(x @ self.lay.Ez.T)
        dw = np.exp(x @ self.lay.Ew.T)
        self._borrow(idx)
        sub = np.flatnonzero(self.has[idx])
        left = np.setdiff1d(np.arange(a), sub, assume_unique=True)
        if sub.size:
            ok, out = self._subspace(idx[sub], dz[sub], dw[sub], t)
            for arr, val in zip((f, grad, top), out):
                arr[sub[ok]] = val[ok]
            left = np.union1d(left, sub[~ok])
            self.sub_evals += int(ok.sum())
        if left.size:
            out = self._full(idx[left], dz[left], dw[left], t)
            for arr, val in zip((f, grad, top), out):
                arr[left] = val
            self.full_evals += left.size
        return f, grad, top

    def _borrow(self, idx):
        """Rows of ``idx`` without a basis take that of the nearest grid row with one.

        The descent by grid levels (``warm_started_descent(levels=True)``) starts each new
        row next to finished ones, whose bases are a few filtered steps from the new
        row's (64 blocks: 89 full eigendecompositions instead of 350, 0.15 s of 3); a
        row whose borrowed basis does not converge falls back to the full ``eigh`` as
        any other.  The first rows of all have no neighbour and take the full ``eigh``.
        """
        new = idx[~self.has[idx] & ~self.seen[idx]]
        self.seen[idx] = True
        have = np.flatnonzero(self.has)
        if new.size == 0 or have.size == 0:
            return
        pos = np.clip(np.searchsorted(have, new), 1, max(have.size - 1, 1))
        lo, hi = have[pos - 1], have[np.minimum(pos, have.size - 1)]
        near = np.where(np.abs(new - lo) <= np.abs(hi - new), lo, hi)
        self.V[new] = self.V[near]
        self.has[new] = True

    def _smooth(self, lam, t):
        """Smoothed maximum of log(lam) (columns descending), weights, exact top."""
        top = np.log(np.maximum(lam[:, 0], 1e-300))
        ls = np.log(np.maximum(lam, 1e-300 + 1e-34 * np.maximum(lam[:, :1], 0.0)))
        e = np.exp((ls - top[:, None]) / t)
        tot = e.sum(axis=1)
        return top + t * np.log(tot), e / tot[:, None], top

    def _gradient(self, wk, AX, X, lam):
        """2 (sum_k w_k |u_k|^2 - sum_k w_k |v_k|^2) per block, u_k = A x_k / sigma_k."""
        U = AX / np.sqrt(np.maximum(lam[:, None, :], 1e-300))
        uu = np.einsum("ak,aik->ai", wk, np.abs(U) ** 2) @ self.lay.Ez
        vv = np.einsum("ak,aik->ai", wk, np.abs(X) ** 2) @ self.lay.Ew
        return 2.0 * (uu - vv)

    def _full(self, rows, dz, dw, t):
        """The objective from the full eigendecomposition; stores the top-k basis."""
        A = dz[:, :, None] * self.M[rows] / dw[:, None, :]
        lam, V = np.linalg.eigh(_ct(A) @ A)
        lam, V = lam[:, ::-1], V[:, :, ::-1]
        f, wk, top = self._smooth(lam, t)
        kk = int(np.max(np.sum(wk > _W_MIN, axis=1)))
        Vk = V[:, :, :kk]
        g = self._gradient(wk[:, :kk], A @ Vk, Vk, lam[:, :kk])
        self.V[rows] = V[:, :, :self.k]
        self.has[rows] = True
        return f, g, top

    def _subspace(self, rows, dz, dw, t):
        """Subspace iteration from the stored bases; (converged mask, (f, grad, top))."""
        a = rows.size
        # (the whole grid without a copy of M: 20 MB at 64 blocks on 300 frequencies)
        full = rows.size == self.M.shape[0] and np.array_equal(rows, np.arange(rows.size))
        M = self.M if full else self.M[rows]
        V = self.V[rows]
        ok = np.zeros(a, dtype=bool)
        f, g, top = np.empty(a), np.empty((a, self.lay.nb)), np.empty(a)
        # ``live`` rows are those whose matrices are in M; ``act`` marks the ones not yet
        # converged.  Gathering the matrices of the remaining rows costs about half a
        # product with M, so the stack is compacted only once _COMPACT of it is left;
        # until then the converged rows ride along (their results are kept from the
        # step that converged them).
        live = np.arange(a)
        act = np.ones(a, dtype=bool)
        for step in range(_MAX_STEPS):
            if step:
                V = self._filter(M, dz[live], dw[live], X, HX, th[:, -1])
            # A V = D M D^-1 V and H V = A^H (A V), products of O(n^2 k); M^H W as
            # (W^H M)^H, so that no copy of M^H is stored or gathered
            AV = dz[live, :, None] * (M @ (V / dw[live, :, None]))
            HV = _ct(_ct(dz[live, :, None] * AV) @ M) / dw[live, :, None]
            G = _ct(V) @ HV
            th, S = np.linalg.eigh(0.5 * (G + _ct(G)))
            th, S = th[:, ::-1], S[:, :, ::-1]
            X, AX, HX = V @ S, AV @ S, HV @ S
            res = np.linalg.norm(HX - X * th[:, None, :], axis=1)
            fs, wk, tp = self._smooth(th, t)
            weighted = wk > _W_MIN
            # converged: every weighted Ritz pair accurate, and room in the basis for the
            # next eigenvalue below the weighted ones
            conv = (np.all(~weighted | (res <= _RTOL * np.maximum(th[:, :1], 1e-300)), axis=1)
                    & (weighted.sum(axis=1) < self.k - 1) & (th[:, 0] > 0)) & act
            if conv.any():
                c = np.flatnonzero(conv)
                r = live[c]
                f[r], top[r] = fs[c], tp[c]
                g[r] = self._gradient(wk[c], AX[c], X[c], th[c])
                ok[r] = True
                self.V[rows[r]] = X[c]
            act &= ~conv
            if not act.any():
                break
            if act.sum() <= _COMPACT * act.size:
                live, M, X, HX, th = live[act], M[act], X[act], HX[act], th[act]
                act = np.ones(live.size, dtype=bool)
        return ok, (f, g, top)

    @staticmethod
    def _filter(M, dz, dw, X, HX, b):
        """Orthonormal basis of T_m(2 H / b - I) X: Chebyshev filter of degree _DEGREE.

        The eigenvalues of H in [0, b] (b: the smallest Ritz value, at most lambda_k) are
        kept within [-1, 1] and those above grow like T_m (Zhou and Saad 2007,
        Chebyshev-filtered subspace iteration): at a flat top spectrum (lambda_{k+1} /
        lambda_1 = 0.7 at 64 blocks) degree 3 gains a factor 20 per step where a power
        step gains 3 (degree 3 against 2, 4 and 6: the fastest at 64 blocks, bench/mu_blocks.py).
        """
        c = 2.0 / np.maximum(b, 1e-300)[:, None, None]
        Y0, Y1 = X, c * HX - X
        for _ in range(_DEGREE - 1):
            HY = _ct(_ct(dz[:, :, None] ** 2 * (M @ (Y1 / dw[:, :, None]))) @ M) / dw[:, :, None]
            Y0, Y1 = Y1, 2.0 * (c * HY - Y1) - Y0
            nrm = np.linalg.norm(Y1, axis=(1, 2))[:, None, None]
            Y0, Y1 = Y0 / nrm, Y1 / nrm
        return np.linalg.qr(Y1)[0]


def balance(M, lay, sweeps=24, damping=0.5):
    """Osborne balancing of the block-norm matrix by simultaneous (Jacobi) updates: log d (F, nb).

    The start of :func:`maglev_cli.mu.upper._osborne` (``N_ij = ||M[z_i, w_j]||_F``,
    ``d_i^4 = sum_j N_ji^2 d_j^2 / sum_j N_ij^2 / d_j^2``) with every block updated
    at once, half a step each sweep, as two batched matrix-vector products: at 64
    blocks the block-by-block sweeps were a Python loop of 768 passes over the grid
    (0.18 s); 24 of these sweeps (0.07 s) reach the same balancing objective
    ``sum_ij N_ij^2 d_i^2 / d_j^2`` to 1e-12 (relative, bench/mu_blocks.py).

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrix seen by Delta, one per frequency.
    lay : Layout
        Layout of the block structure.
    sweeps : int
        Number of simultaneous updates.
    damping : float
        Fraction of the step to the coordinate-wise minimizer taken per sweep.

    Returns
    -------
    ndarray, shape (F, nb)
        Log-scalings, last block 0, within ``+-LOG_D_MAX``.
    """
    F, nb = M.shape[0], lay.nb
    x = np.zeros((F, nb))
    if nb == 1:
        return x
    N2 = lay.Ez.T @ (np.abs(M) ** 2) @ lay.Ew
    i = np.arange(nb)
    N2[:, i, i] = 0.0
    N2T = np.ascontiguousarray(np.swapaxes(N2, 1, 2))
    for _ in range(sweeps):
        d2 = np.exp(2.0 * x)
        row = (N2 @ (1.0 / d2)[:, :, None])[:, :, 0]
        col = (N2T @ d2[:, :, None])[:, :, 0]
        ok = (row > 1e-300) & (col > 1e-300)
        xn = np.where(ok, 0.25 * np.log(np.where(ok, col, 1.0) / np.where(ok, row, 1.0)), x)
        x = x + damping * (xn - x)
        x = np.clip(x - x[:, -1:], -LOG_D_MAX, LOG_D_MAX)
    return x


def many_block_upper(M, lay, tol, max_iter):
    """Complex-block upper bound for ``common.many_blocks`` structures (no repeated scalar).

    The contract of :func:`maglev_cli.mu.upper.complex_upper`: the descent of
    ``sigma_max(D M D^-1)`` from the Osborne start, on the subspace objective
    (:class:`SubspaceGramObjective`), then the exact bound by a singular value
    decomposition.  Where that exceeds the descent's own (Ritz) value by more than
    1e-9 (relative), the tracked subspace missed an eigenvalue; those rows are
    descended again on the full Gram objective from where they are.

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrix seen by Delta, one per frequency.
    lay : Layout
        Layout of the block structure (``common.many_blocks(lay)``).
    tol : float
        Stopping tolerance of the descent (at least ``MANY_TOL`` is used).
    max_iter : int
        Iteration bound per temperature stage (at most ``MANY_ITERS`` is used).

    Returns
    -------
    log_d : ndarray, shape (F, nb)
        Log-scalings per block, last block 0.
    s : ndarray, shape (F, 0)
        No full-D parameters (no repeated blocks).
    upper : ndarray, shape (F,)
        The bound: exact ``sigma_max(D_z M D_w^-1)`` at the returned scalings.
    start : tuple of ndarray
        ``(b, w)``, each (F, nw): the power-iteration start from the top right
        singular vector ``v`` of the scaled matrix, ``b = D_w^-1 v``, ``w = D_w v``.
    """
    F, nb = M.shape[0], lay.nb
    free = np.ones(nb, dtype=bool)
    free[nb - 1] = False
    tol, iters = max(tol, MANY_TOL), min(max_iter, MANY_ITERS)
    p0 = balance(M, lay)
    if min(lay.nz, lay.nw) < SUBSPACE_MIN:
        # a full eigendecomposition of a small matrix costs less than the subspace steps
        p = warm_started_descent(lambda idx, q, t: _complex_objective_gram(M[idx], lay, q, t), p0, free, tol, iters,
                                 temperatures=MANY_TEMPS)
        p = np.clip(p, -LOG_D_MAX, LOG_D_MAX)
        p -= p[:, -1:]
        _, s, Vh = np.linalg.svd(scale(M, lay, p), full_matrices=False)
        v = Vh[:, 0, :].conj()
        dw = np.exp(p @ lay.Ew.T)
        return p, np.zeros((F, 0)), s[:, 0], (v / dw, v * dw)
    obj = SubspaceGramObjective(M, lay)
    p = warm_started_descent(obj, p0, free, tol, iters, temperatures=MANY_TEMPS, levels=True)
    p = np.clip(p, -LOG_D_MAX, LOG_D_MAX)
    p -= p[:, -1:]
    rows = np.arange(F)
    _, _, ritz = obj(rows, p, MANY_TEMPS[-1])
    A = scale(M, lay, p)
    s = np.linalg.svd(A, compute_uv=False)[:, 0]
    exact = 2.0 * np.log(np.maximum(s, 1e-300))
    missed = np.flatnonzero(exact > ritz + 1e-9 * np.maximum(np.abs(ritz), 1.0))
    if missed.size:
        q, _ = bfgs_stages(lambda idx, pp, t: _complex_objective_gram(M[missed[idx]], lay, pp, t), p[missed], free,
                           tol, iters, 2.0, temperatures=MANY_TEMPS[1:])
        q = np.clip(q, -LOG_D_MAX, LOG_D_MAX)
        q -= q[:, -1:]
        sq = np.linalg.svd(scale(M[missed], lay, q), compute_uv=False)[:, 0]
        better = sq < s[missed]
        p[missed[better]], s[missed[better]] = q[better], sq[better]
        obj.has[missed] = False
        obj(missed, p[missed], MANY_TEMPS[-1])  # their bases from the full eigendecomposition
    # the top right singular vector of the scaled matrix: the tracked basis's first
    # vector (a start for the power iteration, it need not be exact)
    v = obj.V[:, :, 0]
    dw = np.exp(p @ lay.Ew.T)
    return p, np.zeros((F, 0)), s, (v / dw, v * dw)
