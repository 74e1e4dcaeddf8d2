"""Certified lower bound on mu for structures with real scalar blocks.

A real block admits only perturbations whose gain is real, so a candidate
``Delta`` certifies ``mu >= 1 / sigma_max(Delta / lambda)`` only for a *real*
eigenvalue ``lambda`` of ``M Delta``.  Starting from the power iteration's
``Delta`` (or random real gains), Newton steps on ``Im lambda(p) = 0`` move the
real gains and complex-block phases ``p`` onto the set where the eigenvalue is
real, and projected ascent along that set increases ``|lambda|`` (in the spirit
of Young and Doyle's mixed power iteration, 1997, IEEE TAC 42(1)).  The result
is re-checked: ``I - M Delta_worst`` must be singular to working precision.

The eigenvalue is followed from step to step by two-sided inverse iteration
(one batched 5x5 inverse per step) rather than a batched eig (about 15 times
the cost); a full decomposition is needed only to pick the eigenvalue at a cold
start and where tracking fails.  Tracking is loose (_TRACK_SEARCH) during the
search and tight (_TRACK_EXACT) for the pairs that are certified.  With ``_COMPILED``
the search stages run row by row in compiled code (:func:`maglev_cli.mu.compiled_tracking.search_rows`,
the same updates); the batched functions here are their reference.
"""

from __future__ import annotations

import numpy as np

from maglev_cli.mu.common import struct_norm
from maglev_cli.mu.compiled_tracking import search_rows, track_rows

_N_ASCENT_PER_FREQ = 1
_ASCENT_NEWTON = 4
_ASCENT_ITERS = 6
# Newton stops at |Im lambda| <= _REAL_ENOUGH |lambda| (certification needs 1e-10)
_REAL_ENOUGH = 1e-13
# relative eigen-residuals of the tracked pairs: during the search, and when certified
_TRACK_SEARCH = 1e-8
_TRACK_EXACT = 1e-12
# The eigenpair tracking and the search stages compiled per row (mu/compiled_tracking.py,
# numba): the search makes many calls on few rows, where a batched call costs far more
# than its rows.  False: the batched numpy code (_inverse_iteration, _newton_real, the ascent).
_COMPILED = True


class _RealEig:
    """Eigenvalue of M Delta(p) as a function of the real parameters p (R, nb).

    p holds the real gain q_i of each real block (in [-1, 1]) and a phase theta_j
    for each complex block (Delta_j e^{i theta_j}).  For right/left eigenvectors
    x, y with y^H x = 1, d lambda = y^H M dDelta x (first-order perturbation).
    """

    def __init__(self, Mr, lay, delta):
        self.Mr, self.lay = Mr, lay
        # relative residual to which tracked eigenpairs are converged: loose while
        # searching, tight (TRACK_EXACT) for the pairs that are certified
        self.rtol = _TRACK_SEARCH
        self.sw, self.sz = lay.wi[lay.s_real], lay.zi[lay.s_real]
        self.Es = lay.Es[lay.s_real]
        self.dc0 = delta.copy()
        self.dc0[:, self.sw, self.sz] = 0.0
        sizes = np.maximum(self.Es.sum(axis=0), 1.0)
        q = (delta[:, self.sw, self.sz].real @ self.Es) / sizes
        self.p0 = np.where(lay.is_real, np.clip(q, -1.0, 1.0), 0.0)

    def delta(self, p, rows):
        lay = self.lay
        theta = np.where(lay.is_real, 0.0, p)
        d = self.dc0[rows] * np.exp(1j * (theta @ lay.Ew.T))[:, :, None]
        d[:, self.sw, self.sz] = np.where(lay.is_real, p, 0.0) @ self.Es.T
        return d

    def __call__(self, p, rows, prev=None):
        """Eigenpair of M Delta(p) on the given rows: (lambda, d lambda/dp, x, y).

        Without ``prev`` the eigenvalue is chosen from a full eigendecomposition
        (the largest near-real one, or the largest).  With ``prev = (lambda, x, y)``
        from a nearby p it is tracked by two-sided inverse iteration, which costs one
        batched 5x5 inverse per step instead of a batched eig (about 15 times cheaper);
        rows where that does not converge fall back to the eigenvalue of the full
        decomposition nearest the previous one.  ``y`` is scaled so that y^H x = 1.
        """
        d = self.delta(p, rows)
        Md = self.Mr[rows] @ d
        if prev is None:
            lam, x, y = self._select(Md)
        else:
            lam, x, y, ok = _track(Md, *prev, rtol=self.rtol)
            bad = np.flatnonzero(~ok)
            if bad.size:
                lam[bad], x[bad], y[bad] = self._select(Md[bad], prev[0][bad])
        return lam, self._gradient(rows, d, x, y), x, y

    def _select(self, Md, lam_prev=None):
        lam_all, X = np.linalg.eig(Md)
        if lam_prev is None:
            # even rows: large and near the real axis (Re^2 / |lambda|); odd rows: the
            # largest, for diversity among the starts
            mag = np.maximum(np.abs(lam_all), 1e-300)
            near = np.argmax(lam_all.real ** 2 / mag, axis=1)
            k = np.where(np.arange(Md.shape[0]) % 2 == 0, near, np.argmax(mag, axis=1))
        else:
            k = np.argmin(np.abs(lam_all - lam_prev[:, None]), axis=1)
        lam = np.take_along_axis(lam_all, k[:, None], axis=1)[:, 0]
        try:
            Xinv = np.linalg.inv(X)
        except np.linalg.LinAlgError:  # a defective eigenvalue somewhere: no gradient this step
            Xinv = np.linalg.pinv(X)
        x = np.take_along_axis(X, k[:, None, None], axis=2)[:, :, 0]
        y = np.conj(np.take_along_axis(Xinv, k[:, None, None], axis=1)[:, 0, :])
        return lam, x, y

    def _gradient(self, rows, d, x, y):
        """d lambda / dp = y^H M (d Delta / dp) x for y^H x = 1."""
        lay = self.lay
        yM = np.einsum("rz,rzw->rw", np.conj(y), self.Mr[rows])
        c_real = (yM[:, self.sw] * x[:, self.sz]) @ self.Es
        c_cplx = 1j * ((yM * np.einsum("rwz,rz->rw", d, x)) @ lay.Ew)
        return np.where(lay.is_real, c_real, c_cplx)


def _track(A, lam0, x0, y0, iters=4, rtol=1e-12):
    """:func:`_inverse_iteration`, compiled per row where ``_COMPILED`` (mu/compiled_tracking.py)."""
    if not _COMPILED:
        return _inverse_iteration(A, lam0, x0, y0, iters=iters, rtol=rtol)
    return track_rows(A, lam0, x0, y0, iters, rtol)


def _inverse_iteration(A, lam0, x0, y0, iters=4, rtol=1e-12):
    """Two-sided shifted inverse iteration for the eigenpair of A (R, n, n) near (lam0, x0, y0).

    Shift sigma = y^H A x / y^H x (the Rayleigh quotient of the previous vectors, a
    first-order estimate of the moved eigenvalue); x <- (A - sigma I)^-1 x,
    y <- (A - sigma I)^-H y, then a new Rayleigh quotient (two-sided Rayleigh quotient
    iteration, Parlett 1974, Math. Comp. 28).  A row is converged when both residuals
    |A x - sigma x| and |A^H y - conj(sigma) y| are below rtol |A|_F (|x| = 1,
    y^H x = 1).  Returns lambda, x, y and the converged mask.
    """
    R, n, _ = A.shape
    eye = np.eye(n)
    x, y = x0.copy(), y0.copy()
    lam = np.asarray(lam0, dtype=complex).copy()
    ok = np.zeros(R, dtype=bool)
    scale = np.linalg.norm(A.reshape(R, -1), axis=1)
    act = np.arange(R)
    Aa, xa, ya = A, x, y
    AH = np.conj(np.swapaxes(A, 1, 2))
    Ax = (A @ x[:, :, None])[:, :, 0]
    for it in range(iters):
        AHa = AH[act]
        yx = np.sum(np.conj(ya) * xa, axis=1)
        sig = np.sum(np.conj(ya) * Ax, axis=1) / np.where(yx != 0, yx, 1.0)
        sig = np.where(np.isfinite(sig) & (yx != 0), sig, lam[act])
        # an exact eigenvalue as shift makes A - sigma I singular: nudge it off
        sig = sig + 1e-13 * (np.abs(sig) + scale[act])
        try:
            B = np.linalg.inv(Aa - sig[:, None, None] * eye)
        except np.linalg.LinAlgError:
            break
        # A shift on an eigenvalue makes B overflow: such rows give non-finite vectors, keep their previous
        # values (not converged) and leave the iteration; the others go on.
        with np.errstate(all="ignore"):
            xa = (B @ xa[:, :, None])[:, :, 0]
            ya = (np.conj(np.swapaxes(B, 1, 2)) @ ya[:, :, None])[:, :, 0]
            xa /= np.linalg.norm(xa, axis=1, keepdims=True)
            yx = np.sum(np.conj(ya) * xa, axis=1)
            ya = ya / np.conj(np.where(yx != 0, yx, 1.0))[:, None]
            Ax = (Aa @ xa[:, :, None])[:, :, 0]
            la = np.sum(np.conj(ya) * Ax, axis=1)
            rx = np.linalg.norm(Ax - la[:, None] * xa, axis=1)
            ry = np.linalg.norm((AHa @ ya[:, :, None])[:, :, 0] - np.conj(la)[:, None] * ya, axis=1)
            ry /= np.linalg.norm(ya, axis=1)
        finite = np.isfinite(la) & np.all(np.isfinite(xa), axis=1) & np.all(np.isfinite(ya), axis=1)
        good = finite & (yx != 0) & (rx <= rtol * scale[act]) & (ry <= rtol * scale[act])
        x[act[finite]], y[act[finite]], lam[act[finite]] = xa[finite], ya[finite], la[finite]
        ok[act[good]] = True
        keep = finite & ~good
        act, Aa, xa, ya, Ax = act[keep], Aa[keep], xa[keep], ya[keep], Ax[keep]
        if act.size == 0:
            break
    return lam, x, y, ok


def _free_step(direction, p, lay, gI=None):
    """Hold real gains at a bound that the step pushes outward; optionally remove the
    component along gI (the tangent step of the constraint Im lambda = 0)."""
    free = np.ones(p.shape, dtype=bool)
    for _ in range(2):
        dv = np.where(free, direction, 0.0)
        if gI is not None:
            g = np.where(free, gI, 0.0)
            gg = np.einsum("rb,rb->r", g, g)
            dv = dv - (np.einsum("rb,rb->r", dv, g) / np.where(gg > 0, gg, 1.0))[:, None] * g
        free &= ~(lay.is_real & (np.abs(p) >= 1.0 - 1e-12) & (np.sign(dv) == np.sign(p)) & (dv != 0))
    return np.where(free, dv, 0.0)


def _newton_real(ev, p, rows, st, iters):
    """Minimum-norm Newton steps on Im lambda(p) = 0 (only rows not yet real move).

    st = (lam, c, x, y): the tracked eigenpair and its gradient on these rows.
    """
    lay = ev.lay
    p = p.copy()
    lam, c, x, y = (v.copy() for v in st)
    for it in range(iters):
        rel = np.abs(lam.imag) / np.maximum(np.abs(lam), 1e-300)
        # Newton converges quadratically near a real eigenvalue; rows still far off
        # after 4 steps are wandering and are dropped (their bound will be 0)
        act = np.flatnonzero((rel > _REAL_ENOUGH) & ((it < 4) | (rel < 1e-3)))
        if act.size == 0:
            break
        la, pa = lam[act], p[act]
        # dp = -Im(lambda) g / |g|^2 on the free coordinates, g = d Im(lambda) / dp
        dv = _free_step(-la.imag[:, None] * c[act].imag, pa, lay)
        vv = np.einsum("rb,rb->r", dv, dv)
        dp = (la.imag ** 2 / np.where(vv > 0, vv, 1.0))[:, None] * dv
        dp *= np.minimum(1.0, 0.5 / np.maximum(np.abs(dp).max(axis=1), 1e-300))[:, None]
        pa = np.where(lay.is_real, np.clip(pa + dp, -1.0, 1.0), pa + dp)
        p[act] = pa
        lam[act], c[act], x[act], y[act] = ev(pa, rows[act], (la, x[act], y[act]))
    return p, (lam, c, x, y)


def _compiled_search(ev, p, start):
    """The search stages of :func:`certify_real` compiled per row (mu/compiled_tracking.py).

    Returns ``search(stage, rows, iters, newton_iters=0, rtol=_TRACK_SEARCH) -> (lam, c, x, y)``,
    which runs one stage on ``rows`` and updates ``p`` and the eigenpairs in place (the
    arrays it returns are the same each call).
    """
    lay = ev.lay
    R = p.shape[0]
    nz = ev.Mr.shape[1]
    if start is None:
        lam, x, y = np.zeros(R, complex), np.zeros((R, nz), complex), np.zeros((R, nz), complex)
        have = np.zeros(R, dtype=bool)
    else:
        lam, x, y = (np.array(v, dtype=complex) for v in start)
        have = np.ones(R, dtype=bool)
    c = np.zeros((R, lay.nb), dtype=complex)
    layout = (np.argmax(lay.Ew, axis=1).astype(np.int64), np.ascontiguousarray(lay.is_real, dtype=np.bool_),
              ev.sw.astype(np.int64), ev.sz.astype(np.int64), np.argmax(ev.Es, axis=1).astype(np.int64))
    Mr, dc0 = np.ascontiguousarray(ev.Mr, dtype=complex), np.ascontiguousarray(ev.dc0, dtype=complex)

    def search(stage, rows, iters, newton_iters=0, rtol=_TRACK_SEARCH):
        search_rows(stage, Mr, dc0, p, (lam, x, y), c, rows, have, layout, iters, newton_iters, rtol, _REAL_ENOUGH)
        return lam, c, x, y
    return search


def _best_per_group(val, group, k):
    """Indices of the k largest values within each group (ties in index order)."""
    order = np.lexsort((-val, group))
    g = group[order]
    first = np.r_[0, np.flatnonzero(np.diff(g)) + 1]
    start = np.repeat(first, np.diff(np.r_[first, g.size]))
    return np.sort(order[np.arange(g.size) - start < k])


def certify_real(M, lay, fidx, delta, start=None, ascent_iters=None):
    """Certified lower bound for structures with real blocks.

    A real block only admits a real eigenvalue: Delta/lambda must keep q_i/lambda
    real.  From the eigenvalue of M Delta that is largest and closest to the real
    axis, Newton steps on Im(lambda) = 0 move the real gains (kept in [-1, 1]) and
    the complex-block phases onto the set where lambda is real; projected ascent
    steps along that set then increase |lambda| (by homogeneity the maximum of
    |lambda| over the box is mu restricted to these directions).  Rows whose
    eigenvalue is real to 1e-10 (relative) and whose I - M Delta/lambda is
    numerically singular are certified; the others get 0 (still a valid bound).
    To bound the work, all rows get 3 Newton steps, the 3 most promising rows of each
    frequency 7 more, and the best real one of each frequency the ascent.

    ``start = (lambda, x, y)``, an eigenpair of a nearby matrix (a grid neighbour's
    result), replaces the initial choice of eigenvalue by tracking from it.  Returns
    the bound (R,), the worst perturbation (R, nw, nz) and the final eigenpair
    (lambda, x, y) of M Delta_worst (lambda = 1 where certified), which can start
    a neighbour.

    Parameters
    ----------
    M : ndarray, complex, shape (F, nz, nw)
        The matrix seen by Delta, one per frequency.
    lay : Layout
        Layout of the block structure (with real blocks).
    fidx : ndarray of int, shape (R,)
        Frequency index of each row; row r works on ``M[fidx[r]]``.
    delta : ndarray, complex, shape (R, nw, nz)
        Structured starting perturbation of each row.
    start : tuple of ndarray, optional
        ``(lambda, x, y)``: eigenvalue (R,) and right/left eigenvectors of a
        nearby matrix to track from.
    ascent_iters : int, optional
        Number of projected ascent steps (default ``_ASCENT_ITERS`` = 6).

    Returns
    -------
    lower : ndarray, shape (R,)
        Certified lower bound per row (0 where not certified).
    worst : ndarray, complex, shape (R, nw, nz)
        Perturbation with ``I - M worst`` singular (zeros where ``lower == 0``).
    pair : tuple of ndarray
        ``(lambda, x, y)``: ones (R,) and the final eigenvectors of
        ``M Delta`` per row.
    """
    ascent_iters = _ASCENT_ITERS if ascent_iters is None else ascent_iters
    R = fidx.size
    ev = _RealEig(M[fidx], lay, delta)
    rows = np.arange(R)
    p = ev.p0.copy()
    if _COMPILED:
        search = _compiled_search(ev, p, start)
        st = search(0, rows, 3)
    else:
        p, st = _newton_real(ev, p, rows, ev(p, rows, start), 3)
    lam = st[0]
    score = lam.real ** 2 / np.maximum(np.abs(lam), 1e-300)  # large and near the real axis
    keep = _best_per_group(score, fidx, 3)
    dropped = np.setdiff1d(rows, keep)
    lam[dropped] = 1j  # not real: certifies nothing
    if _COMPILED:
        search(1, keep, 7)
    else:
        p[keep], sk = _newton_real(ev, p[keep], keep, tuple(v[keep] for v in st), 7)
        for v, vk in zip(st, sk):
            v[keep] = vk
    lam, c, x, y = st
    on = (np.abs(lam.imag) <= 1e-10 * np.abs(lam)) & (np.abs(lam) > 0)
    alpha = np.full(R, 0.2)
    act = _best_per_group(np.where(on, np.abs(lam), -1.0), fidx, _N_ASCENT_PER_FREQ)
    act = act[on[act]]
    if _COMPILED:
        search(2, act, ascent_iters, _ASCENT_NEWTON)
        act = act[:0]
    for _ in range(ascent_iters):
        if act.size == 0:
            break
        la, ca, pa = lam[act], c[act], p[act]
        h = (np.conj(la)[:, None] * ca).real / np.abs(la)[:, None]  # gradient of |lambda|
        dv = _free_step(h, pa, lay, gI=ca.imag)
        nrm = np.abs(dv).max(axis=1)
        move = nrm > 1e-12
        trial = pa + alpha[act, None] * dv / np.where(move, nrm, 1.0)[:, None]
        trial = np.where(lay.is_real, np.clip(trial, -1.0, 1.0), trial)
        trial, (lt, ct, xt, yt) = _newton_real(ev, trial, act, ev(trial, act, (la, x[act], y[act])), _ASCENT_NEWTON)
        good = move & (np.abs(lt.imag) <= 1e-10 * np.abs(lt)) & (np.abs(lt) > np.abs(la) * (1 + 1e-12))
        ga = act[good]
        p[ga], lam[ga], c[ga], x[ga], y[ga] = trial[good], lt[good], ct[good], xt[good], yt[good]
        alpha[ga] = np.minimum(2 * alpha[ga], 0.5)
        alpha[act[~good]] *= 0.25
        act = act[move & (alpha[act] > 1e-6)]
    # Exact eigenpairs at the final gains: track to _TRACK_EXACT, then Newton steps
    # (tracked exactly) make the eigenvalue real again where the search left it off.
    ev.rtol = _TRACK_EXACT
    cand = np.flatnonzero((np.abs(lam.imag) <= 1e-6 * np.abs(lam)) & (np.abs(lam) > 0))
    if cand.size and _COMPILED:
        search(3, cand, 3, rtol=_TRACK_EXACT)
    elif cand.size:
        st = ev(p[cand], cand, (lam[cand], x[cand], y[cand]))
        p[cand], (lam[cand], c[cand], x[cand], y[cand]) = _newton_real(ev, p[cand], cand, st, 3)
    d = ev.delta(p, rows)
    lam_r = lam.real
    nrm = struct_norm(d, lay)
    # A numerically zero eigenvalue (|lambda| at rounding level of |M Delta|, e.g. the
    # zero eigenvalue of M Delta with a zero gain) would make the singularity test
    # below vacuous: it certifies nothing.
    md = np.linalg.norm((ev.Mr @ d).reshape(R, -1), axis=1)
    ok = (np.abs(lam.imag) <= 1e-10 * np.abs(lam)) & (np.abs(lam_r) > 1e-10 * md) & (nrm > 0)
    worst = np.where(ok[:, None, None], d / np.where(ok, lam_r, 1.0)[:, None, None], 0.0)
    # certificate: I - M Delta_worst must be singular to working precision
    Mw = ev.Mr @ worst
    # (relative to 1 + ||M Delta_worst||_2, taken from below through the same SVD, so that the test is
    # never looser than with the norm itself: 1 + ||M Dw|| >= max(1, ||I - M Dw||); saves an SVD per row)
    sv = np.linalg.svd(np.eye(lay.nz) - Mw, compute_uv=False)
    ok &= sv[:, -1] <= 1e-8 * np.maximum(sv[:, 0], 1.0)
    lower = np.where(ok, np.abs(lam_r) / np.where(ok, nrm, 1.0), 0.0)
    worst = np.where(ok[:, None, None], worst, 0.0)
    # M (d / lam_r) x = x: the pair of M Delta_worst has eigenvalue 1
    return lower, worst, (np.ones(R, dtype=complex), x, y)
