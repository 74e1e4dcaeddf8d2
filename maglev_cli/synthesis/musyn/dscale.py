"""Fit frequency-wise D scalings with stable, minimum-phase rational functions.

The D step of D-K iteration yields, per uncertainty block, a positive scaling
``d(omega)`` on a frequency grid (from the mu upper bound).  Synthesis needs a
real-rational ``D(s)`` with ``|D(j omega)| ~ d(omega)`` that is stable and
minimum phase, so that ``D`` and ``D^-1`` can both be absorbed into the plant.
MATLAB does this with ``fitmagfrd``; python-control, scipy and slycot have no
magnitude-only (phase-free) fitter with spectral factorization, hence this
module.

Method (all on normalized frequency ``x = omega / omega_0``, ``omega_0`` the
geometric centre of the grid, and on the magnitude divided by its geometric
mean, so that polynomials stay well conditioned):

1. Sanathanan-Koerner iterations fit ``|D(jx)|^2 = N(v) / Q(v)``, ``v = x^2``,
   by linear least squares on the relative (to first order: logarithmic) error
   ``(N - t Q) / (t Q_prev)`` with ``t = magnitude^2``.
2. Spectral factorization: the left-half-plane roots of ``N(-s^2)`` and
   ``Q(-s^2)`` give the zeros and poles of a stable minimum-phase ``D(s)``.
3. Polishing by Levenberg-Marquardt on the weighted log error
   ``weight * (log|D(j omega)| - log d(omega))`` over factor parameters that
   cannot leave the left half plane: real factors ``s + a`` with ``a = e^theta``
   and quadratic factors ``s^2 + 2 zeta w_n s + w_n^2`` with ``log w_n`` and
   ``log 2 zeta`` bounded (``zeta >= ZETA_MIN``).
4. A second start continues from the fit one order lower plus a cancelling
   pole-zero pair at the frequency of largest error, so the error of the
   sequence of orders 0, 1, ..., n does not increase; the better start wins.

``D`` and ``D^-1`` are realized from the factors as cascades of first- and
second-order sections, and checked independently: the poles of both (those of
``D^-1`` are the zeros of ``D``) are recomputed from the matrices, and both
frequency responses are recomputed on the grid and compared with the fit.  A
scaling that falls far below its high-frequency gain cannot be realized
accurately in double precision (``C x + D u`` cancels); such fits are refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import control
import numpy as np

from maglev_cli.errors import SynthesisError
from maglev_cli.systems import abcd, frequency_response
from maglev_cli.uncertainty import BlockStructure

ZETA_MIN = 5e-3
"""Smallest damping ratio of a fitted complex pole or zero pair."""
ZETA_MAX = 1e4
"""Largest 'damping ratio' of a quadratic factor (two real roots up to a ratio of about 4e8)."""
ROOT_RANGE = 100.0
"""Poles and zeros stay within [omega_min / ROOT_RANGE, omega_max * ROOT_RANGE]."""
AUTO_RMS, AUTO_MAX = 0.05, 0.2
"""Auto order: a fit is good enough when its weighted log error is below these (natural log)."""
AUTO_NEGLIGIBLE = 0.1
"""Auto order: an rms within this fraction (or 0.005 absolute) of the best order's rms is as good."""
MU_COST_TOLERANCE = 0.01
"""Auto order with a mu cost: accept the lowest order within 1 % of the best order tried."""
_SK_ITERATIONS = 20


@dataclass(frozen=True)
class MagnitudeFitResult:
    """A stable minimum-phase SISO fit of a positive magnitude on a frequency grid.

    Attributes
    ----------
    system, inverse : control.StateSpace
        ``D(s)`` and ``D(s)^-1``, both stable (``D`` is biproper and minimum phase).
    order : int
        Number of poles (equal to the number of zeros).
    gain : float
        ``D(s) = gain * prod(s - zeros) / prod(s - poles)``.
    zeros, poles : numpy.ndarray
        Complex arrays (rad/s), all with negative real part.
    log_error_max, log_error_rms : float
        Unweighted max and rms of ``log|D(j omega)| - log(magnitude)`` on the grid.
    weighted_log_error_max, weighted_log_error_rms : float
        The same with the error multiplied by ``weight / max(weight)`` (max), and
        rms weighted by ``weight^2``; equal to the unweighted ones without weight.
    """

    system: control.StateSpace
    inverse: control.StateSpace
    order: int
    gain: float
    zeros: np.ndarray
    poles: np.ndarray
    log_error_max: float
    log_error_rms: float
    weighted_log_error_max: float
    weighted_log_error_rms: float

    def magnitude(self, omega: np.ndarray) -> np.ndarray:
        """``|D(j omega)|`` from the factored form.

        Parameters
        ----------
        omega : array_like, shape (F,)
            Frequencies (rad/s).

        Returns
        -------
        ndarray, shape (F,)
            The magnitude of the fit at each frequency.
        """
        s = 1j * np.asarray(omega, dtype=float)[:, None]
        num = np.prod(s - self.zeros[None, :], axis=1) if self.order else 1.0
        den = np.prod(s - self.poles[None, :], axis=1) if self.order else 1.0
        return np.abs(self.gain * num / den) * np.ones(s.shape[0])


@dataclass(frozen=True)
class DScaleFitResult:
    """Fits of the D scalings of all blocks (the last block is the unit scaling).

    Attributes
    ----------
    fits : tuple of MagnitudeFitResult
        One per block, in block-structure order; ``fits[-1]`` is the constant 1.
    orders : tuple of int
        The order of each fit.
    mu_costs : dict
        ``{(block, order): mu peak}`` for every evaluation of ``mu_cost`` (empty without it).
    """

    fits: tuple[MagnitudeFitResult, ...]
    orders: tuple[int, ...]
    mu_costs: dict[tuple[int, int], float]

    @property
    def systems(self) -> list[control.StateSpace]:
        """The fitted ``D_j(s)``, one per block."""
        return [f.system for f in self.fits]


@dataclass(frozen=True)
class ScalingSystems:
    """Block-diagonal scalings for ``diag(D_z, I_y) P diag(D_w^-1, I_u)``.

    Attributes
    ----------
    d_z : control.StateSpace
        ``diag(D_j(s) I_{n_z,j})``, size ``blocks.n_z``.
    d_w_inv : control.StateSpace
        ``diag(D_j(s)^-1 I_{n_w,j})``, size ``blocks.n_w``.
    """

    d_z: control.StateSpace
    d_w_inv: control.StateSpace


# --------------------------------------------------------------------------- model
def _layout(order: int) -> tuple[int, int]:
    """(number of quadratic factors, number of real factors) per side."""
    return order // 2, order % 2


def _side_log_sq(x: np.ndarray, th: np.ndarray, nq: int, nr: int, jac: bool):
    """Sum of ``log|f(jx)|^2`` over the factors of one side and its derivatives.

    Quadratic ``f = s^2 + c w_n s + w_n^2`` with ``th = (log w_n, log c)``:
    ``|f(jx)|^2 = w_n^4 g(u)``, ``u = x / w_n``, ``g = (1 - u^2)^2 + c^2 u^2``.
    Real ``f = s + a``, ``th = log a``: ``|f(jx)|^2 = x^2 + a^2``.
    """
    total = np.zeros_like(x)
    cols = []
    for i in range(nq):
        wn, c = np.exp(th[2 * i]), np.exp(th[2 * i + 1])
        u2 = (x / wn) ** 2
        g = (1.0 - u2) ** 2 + c * c * u2
        total += 4.0 * np.log(wn) + np.log(g)
        if jac:
            # d/dlog(w_n) = 4 + (4u^2 (1 - u^2) - 2 c^2 u^2) / g ; d/dlog(c) = 2 c^2 u^2 / g
            cols.append(4.0 + (4.0 * u2 * (1.0 - u2) - 2.0 * c * c * u2) / g)
            cols.append(2.0 * c * c * u2 / g)
    for i in range(nr):
        a2 = np.exp(2.0 * th[2 * nq + i])
        total += np.log(x * x + a2)
        if jac:
            cols.append(2.0 * a2 / (x * x + a2))
    return total, cols


def _model(x: np.ndarray, theta: np.ndarray, order: int, jac: bool = False):
    """``log|D(jx)|`` for ``theta = [log k, zero factors, pole factors]`` (and its Jacobian)."""
    nq, nr = _layout(order)
    m = 2 * nq + nr
    zs, zc = _side_log_sq(x, theta[1 : 1 + m], nq, nr, jac)
    ps, pc = _side_log_sq(x, theta[1 + m :], nq, nr, jac)
    value = theta[0] + 0.5 * (zs - ps)
    if not jac:
        return value
    columns = [np.ones_like(x)] + [0.5 * c for c in zc] + [-0.5 * c for c in pc]
    return value, np.stack(columns, axis=1)


def _bounds(order: int, xmin: float, xmax: float) -> tuple[np.ndarray, np.ndarray]:
    nq, nr = _layout(order)
    lo_w, hi_w = np.log(xmin / ROOT_RANGE), np.log(xmax * ROOT_RANGE)
    side_lo = [lo_w, np.log(2 * ZETA_MIN)] * nq + [lo_w] * nr
    side_hi = [hi_w, np.log(2 * ZETA_MAX)] * nq + [hi_w] * nr
    return np.array([-np.inf] + side_lo * 2), np.array([np.inf] + side_hi * 2)


def _roots_to_side(roots: np.ndarray, order: int) -> np.ndarray:
    """Group left-half-plane roots (normalized) into the factor parameters of one side."""
    roots = np.asarray(roots, dtype=complex)
    is_real = np.abs(roots.imag) <= 1e-8 * np.abs(roots)
    pairs = list(roots[~is_real & (roots.imag > 0)])  # one of each conjugate pair
    reals = sorted(np.maximum(-roots[is_real].real, 1e-300).tolist())
    quads = [(abs(r), -2.0 * r.real / abs(r)) for r in pairs]
    nq, nr = _layout(order)
    while len(quads) < nq and len(reals) >= 2:
        r1, r2 = reals.pop(0), reals.pop(0)
        wn = np.sqrt(r1 * r2)
        quads.append((wn, (r1 + r2) / wn))  # (s + r1)(s + r2) = s^2 + (r1 + r2) s + r1 r2
    if len(quads) != nq or len(reals) != nr:
        raise ValueError("root count does not match the order")
    th = []
    for wn, c in quads:
        th += [np.log(wn), np.log(c)]
    return np.array(th + [np.log(r) for r in reals])


def _side_to_roots(th: np.ndarray, order: int) -> np.ndarray:
    """Inverse of :func:`_roots_to_side` (normalized roots of one side)."""
    nq, nr = _layout(order)
    roots = []
    for i in range(nq):
        wn, c = np.exp(th[2 * i]), np.exp(th[2 * i + 1])
        roots.extend(np.roots([1.0, c * wn, wn * wn]))  # s^2 + c w_n s + w_n^2
    roots.extend(-np.exp(th[2 * nq : 2 * nq + nr]))
    return np.array(roots, dtype=complex)


# --------------------------------------------------------------------------- linear algebra
# The fits work on tall, skinny arrays (F up to thousands of rows, at most ~20 columns).  OpenBLAS
# runs gemv/ger/gemm on several threads above a size threshold, and on a loaded machine that makes
# these small products 10-30 times slower.  Products below are therefore einsum (no BLAS) or
# matmul on row blocks small enough to stay single-threaded.
_ROW_BLOCK = 1024


def _gram(a: np.ndarray) -> np.ndarray:
    """``a.T @ a`` accumulated over row blocks."""
    out = np.zeros((a.shape[1], a.shape[1]))
    for i in range(0, a.shape[0], _ROW_BLOCK):
        blk = a[i : i + _ROW_BLOCK]
        out += blk.T @ blk
    return out


def _tall_r(a: np.ndarray) -> np.ndarray:
    """R factor of ``a = Q R`` by tall-skinny QR: Householder QR of row blocks, then of the stacked R's."""
    rows = max(2 * a.shape[1], 4096 // max(a.shape[1], 1))
    if a.shape[0] <= rows:
        return np.linalg.qr(a, mode="r")
    stacked = np.vstack([np.linalg.qr(a[i : i + rows], mode="r") for i in range(0, a.shape[0], rows)])
    return _tall_r(stacked)


# --------------------------------------------------------------------------- fitting
def _weighted_mean(values: np.ndarray, wt: np.ndarray) -> float:
    """Minimizer over c of sum (wt (values - c))^2, i.e. the wt^2-weighted mean."""
    w2 = wt * wt
    return float(np.sum(w2 * values) / np.sum(w2))


def _objective(x, y, wt, theta, order) -> float:
    r = wt * (_model(x, theta, order) - y)
    return float(np.einsum("i,i", r, r))


def _with_optimal_gain(x, y, wt, theta, order) -> np.ndarray:
    theta = theta.copy()
    theta[0] = 0.0
    theta[0] = _weighted_mean(y - _model(x, theta, order), wt)
    return theta


def _theta_from_roots(x, y, wt, zeros, poles, order, lo, hi) -> np.ndarray:
    theta = np.concatenate([[0.0], _roots_to_side(zeros, order), _roots_to_side(poles, order)])
    # strictly inside the box (the gain, entry 0, is unbounded)
    theta[1:] = np.clip(theta[1:], lo[1:] + 1e-6, hi[1:] - 1e-6)
    return _with_optimal_gain(x, y, wt, theta, order)


def _polish(x, y, wt, theta0, order, lo, hi) -> np.ndarray:
    """Weighted log-error least squares from theta0, inside the box [lo, hi] (so always LHP).

    Levenberg-Marquardt with Marquardt's diagonal scaling on the normal equations
    (at most 9 parameters), and bounds by an active set: a parameter on a bound
    whose gradient points outward is held.  Written here rather than calling
    scipy's ``least_squares`` because its SVD of the full Jacobian dominates the
    run time and slows down badly with multithreaded BLAS on a loaded machine.
    """
    wt_col = wt[:, None]

    def evaluate(th):
        value, jac = _model(x, th, order, jac=True)
        r = wt * (value - y)
        return r, wt_col * jac, float(np.einsum("i,i", r, r))

    theta = theta0.copy()
    r, jac, cost = evaluate(theta)
    lam = 1e-3
    for _ in range(40 + 15 * theta.size):
        if cost <= 1e-26 * x.size:  # exact data: nothing left to fit
            break
        grad, hess = np.einsum("ij,i->j", jac, r), _gram(jac)
        free = ~(((theta <= lo) & (grad > 0)) | ((theta >= hi) & (grad < 0)))
        h = hess[np.ix_(free, free)]
        diag = np.maximum(np.diag(h), 1e-12 * max(float(np.max(np.diag(h), initial=0.0)), 1e-300))
        try:
            step_free = np.linalg.solve(h + lam * np.diag(diag), -grad[free])
        except np.linalg.LinAlgError:
            lam *= 10.0
            continue
        step = np.zeros_like(theta)
        step[free] = step_free
        trial = np.clip(theta + step, lo, hi)
        r_t, jac_t, cost_t = evaluate(trial)
        if np.isfinite(cost_t) and cost_t < cost:
            small = cost - cost_t <= 1e-10 * cost  # converged to ~10 digits of the cost
            theta, r, jac, cost = trial, r_t, jac_t, cost_t
            lam = max(lam / 5.0, 1e-12)
            if small:
                break
        else:
            lam *= 5.0
            if lam > 1e10:  # no descent direction left: a (local) minimum
                break
    return theta


def _lhp_from_v_roots(v_roots: np.ndarray) -> np.ndarray:
    """Spectral factor: roots s with -s^2 = v and Re s <= 0, pushed off the imaginary axis."""
    out = []
    for r in v_roots:
        if abs(r.imag) <= 1e-9 * abs(r) and r.real > 0:
            out.append(-np.sqrt(r.real) + 0j)  # sign change of N: a corner here is the best guess
            continue
        s = -np.sqrt(-complex(r))  # principal sqrt has Re >= 0
        if -s.real < ZETA_MIN * abs(s):
            s = complex(-ZETA_MIN * abs(s), s.imag)
        out.append(s)
    return np.array(out, dtype=complex)


def _sanathanan_koerner(x, y, wt, order):
    """Zeros and poles (normalized) of a spectral factor of the best SK iterate, or None."""
    v = x * x
    t = np.exp(2.0 * y)
    powers = v[:, None] ** np.arange(order + 1)[None, :]
    # start from poles spread over the grid, so that the rows are balanced from the first step
    q_prev = np.prod(v[:, None] + np.geomspace(x.min(), x.max(), order)[None, :] ** 2, axis=1)
    best, best_err, stalled = None, np.inf, 0
    for _ in range(_SK_ITERATIONS):
        # rows: wt (N(v) - t Q(v)) / (t Q_prev(v))  (relative error, ~ log error near convergence)
        mat = np.hstack([powers * (wt / (t * q_prev))[:, None], -powers * (wt / q_prev)[:, None]])
        scale = np.linalg.norm(mat, axis=0)
        scale[scale == 0] = 1.0
        mat /= scale
        # null vector: QR first, then the SVD of the small R (same singular vectors; a Gram matrix
        # would lose half the digits, and fails on some exact-recovery cases)
        r_factor = _tall_r(mat)
        coef = np.linalg.svd(r_factor)[2][-1] / scale
        n_c, q_c = coef[: order + 1], coef[order + 1 :]
        n_v, q_v = np.einsum("ij,j->i", powers, n_c), np.einsum("ij,j->i", powers, q_c)
        ratio = n_v / q_v
        if np.all(np.isfinite(ratio)) and np.all(ratio > 0):
            e = 0.5 * np.log(ratio) - y
            e -= _weighted_mean(e, wt)
            err = float(np.sum((wt * e) ** 2))
            if err < best_err * (1.0 - 1e-6):
                best, best_err, stalled = (n_c, q_c), err, 0
            else:
                stalled += 1
            if stalled >= 3 or best_err < 1e-20 * y.size:  # converged (or exact): stop early
                break
        q_abs = np.abs(q_v)
        if not np.all(np.isfinite(q_abs)) or q_abs.max() == 0:
            break
        q_prev = np.maximum(q_abs, 1e-12 * q_abs.max())
    if best is None:
        return None
    sides = []
    for c in best:
        c = np.trim_zeros(c[::-1], "f")  # highest power first for np.roots
        r = _lhp_from_v_roots(np.roots(c)) if c.size > 1 else np.array([], dtype=complex)
        pad = order - r.size  # degree dropped: put the missing roots above the grid
        sides.append(np.concatenate([r, -np.full(pad, 10.0 * x.max())]))
    return sides


def _fit_sequence(x, y, wt, max_order) -> list[np.ndarray]:
    """Parameters of the fits of orders 0..max_order (normalized), each the best of two starts."""
    thetas = [np.array([_weighted_mean(y, wt)])]
    for order in range(1, max_order + 1):
        lo, hi = _bounds(order, x.min(), x.max())
        prev_order, prev = order - 1, thetas[-1]
        m = 2 * (prev_order // 2) + prev_order % 2
        # continuation: the previous fit plus a cancelling pole-zero pair where its error is largest;
        # it starts at the previous objective and the polish only descends, so errors do not grow
        xe = x[int(np.argmax(np.abs(wt * (_model(x, prev, prev_order) - y))))]
        zeros = np.concatenate([_side_to_roots(prev[1 : 1 + m], prev_order), [-xe]])
        poles = np.concatenate([_side_to_roots(prev[1 + m :], prev_order), [-xe]])
        starts = [_theta_from_roots(x, y, wt, zeros, poles, order, lo, hi)]
        sk = _sanathanan_koerner(x, y, wt, order)
        if sk is not None:
            try:
                starts.append(_theta_from_roots(x, y, wt, sk[0], sk[1], order, lo, hi))
            except ValueError:  # roots not closed under conjugation: no SK start
                pass
        fits = [_polish(x, y, wt, s, order, lo, hi) for s in starts] + starts[:1]
        thetas.append(min(fits, key=lambda th: _objective(x, y, wt, th, order)))
    return thetas


# --------------------------------------------------------------------------- realization
def _section(num: np.ndarray, den: np.ndarray):
    """Realize (s^k + ...)/(s^k + ...) for k = 1, 2 (monic coefficient arrays) with D = 1."""
    if den.size == 2:  # (s + b)/(s + a) = 1 + (b - a)/(s + a)
        gain = num[1] - den[1]
        beta = np.sqrt(abs(gain)) or 1.0
        return np.array([[-den[1]]]), np.array([[beta]]), np.array([[gain / beta]])
    wn = np.sqrt(den[2])
    # A = [[0, w_n], [-w_n, -a1]], B = [0; beta] gives C (sI - A)^-1 B = beta (c1 w_n + c2 s) / den
    c = np.array([(num[2] - den[2]) / wn, num[1] - den[1]])
    beta = np.sqrt(np.linalg.norm(c)) or 1.0
    return np.array([[0.0, wn], [-wn, -den[1]]]), np.array([[0.0], [beta]]), (c / beta)[None, :]


def _realize(gain: float, zero_sides, pole_sides) -> control.StateSpace:
    """Cascade of biproper first/second-order sections, gain at the output."""
    a = np.zeros((0, 0))
    b = np.zeros((0, 1))
    c = np.zeros((1, 0))
    d = np.ones((1, 1))
    for num, den in zip(zero_sides, pole_sides):
        a2, b2, c2 = _section(num, den)
        n1, n2 = a.shape[0], a2.shape[0]
        # series: x1' = A1 x1 + B1 u, x2' = A2 x2 + B2 (C1 x1 + D1 u), y = C2 x2 + (C1 x1 + D1 u)
        a = np.block([[a, np.zeros((n1, n2))], [b2 @ c, a2]])
        b = np.vstack([b, b2 @ d])
        c = np.hstack([c, c2])
    return control.ss(a, b, gain * c, gain * d)


def _groups(roots: np.ndarray, leftover: int | None):
    """Split conjugate-closed LHP roots into second-order groups plus at most one real root.

    Complex pairs form groups; the real roots, sorted, except ``leftover``
    (an index into them, or None), are paired neighbour with neighbour.
    Returns ([(frequency, monic quadratic)], [(frequency, monic linear)]).
    """
    is_real = np.abs(roots.imag) <= 1e-8 * np.abs(roots)
    quads = [(abs(r), np.array([1.0, -2.0 * r.real, abs(r) ** 2])) for r in roots[~is_real & (roots.imag > 0)]]
    reals = sorted(-roots[is_real].real)
    single = [] if leftover is None else [reals.pop(leftover)]
    for r1, r2 in zip(reals[0::2], reals[1::2]):
        quads.append((np.sqrt(r1 * r2), np.array([1.0, r1 + r2, r1 * r2])))  # (s + r1)(s + r2)
    return sorted(quads, key=lambda q: q[0]), [(r, np.array([1.0, r])) for r in single]


def _sections(zeros: np.ndarray, poles: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Match zero and pole factors into biproper sections of similar frequency.

    A section's realization has feedthrough 1, so its relative accuracy at a
    frequency degrades like eps / |section gain|; matching factors sorted by
    frequency keeps every section's gain range close to that of D itself.
    For odd orders the leftover real zero and pole are chosen (by enumeration)
    to minimize the total log-frequency mismatch.
    """
    n_real = [int(np.sum(np.abs(r.imag) <= 1e-8 * np.abs(r))) for r in (zeros, poles)]
    choices = [range(k) if k % 2 else [None] for k in n_real]
    best, best_cost = None, np.inf
    for lz in choices[0]:
        for lp in choices[1]:
            (zq, zr), (pq, pr) = _groups(zeros, lz), _groups(poles, lp)
            pairs = list(zip(zq, pq)) + list(zip(zr, pr))
            cost = sum(len(a[1]) * abs(np.log(a[0] / b[0])) for a, b in pairs)
            if cost < best_cost:
                best, best_cost = pairs, cost
    return [z[1] for z, _ in best], [p[1] for _, p in best]


def _check_stable(sys: control.StateSpace, what: str) -> None:
    """Poles from the matrices (for the inverse these are the zeros of D) strictly in the LHP."""
    a = np.asarray(sys.A, dtype=float)
    if a.size == 0:
        return
    poles = np.linalg.eigvals(a)
    if not (np.all(np.isfinite(poles)) and np.all(poles.real < 0)):
        raise SynthesisError(
            f"{what}: the realized system is not stable (max pole real part {poles.real.max():.3g}); "
            "lower the D-scaling order"
        )


# --------------------------------------------------------------------------- public API
def _validate(omega, magnitude, weight, what: str):
    omega = np.asarray(omega, dtype=float).ravel()
    magnitude = np.asarray(magnitude, dtype=float).ravel()
    if omega.size != magnitude.size:
        raise SynthesisError(f"{what}: {omega.size} frequencies but {magnitude.size} magnitudes")
    if not np.all(np.isfinite(omega)) or np.any(omega <= 0):
        raise SynthesisError(f"{what}: frequencies must be positive and finite (rad/s)")
    bad = ~np.isfinite(magnitude) | (magnitude <= 0)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise SynthesisError(
            f"{what}: magnitude must be positive and finite, got {magnitude[i]!r} at omega = {omega[i]:.4g} "
            f"rad/s ({int(bad.sum())} bad points); check the mu upper-bound scalings"
        )
    if weight is None:
        weight = np.ones_like(omega)
    weight = np.broadcast_to(np.asarray(weight, dtype=float), omega.shape).ravel()
    if not np.all(np.isfinite(weight)) or np.any(weight < 0) or not np.any(weight > 0):
        raise SynthesisError(f"{what}: weights must be finite, nonnegative and not all zero")
    return omega, magnitude, weight / weight.max()


def _result(omega, magnitude, wt, theta, order, x0, y0, what: str) -> MagnitudeFitResult:
    """Physical zeros/poles/gain from normalized parameters, realization and checks."""
    m = 2 * (order // 2) + order % 2
    zeros = x0 * _side_to_roots(theta[1 : 1 + m], order) if order else np.array([], complex)
    poles = x0 * _side_to_roots(theta[1 + m :], order) if order else np.array([], complex)
    # An overdamped quadratic factor (zeta up to ZETA_MAX) can put one root far below the grid, where
    # it only mimics an integrator; a pole at -1e-8 rad/s then makes the scaled plant numerically
    # unstabilizable. Move such roots up to the grid's lower bound / ROOT_RANGE: on the grid that
    # changes |D| by less than 1e-4 relative (checked below against the factored form).
    floor = float(np.min(omega)) / ROOT_RANGE
    zeros, poles = _lift_small_roots(zeros, floor), _lift_small_roots(poles, floor)
    # monic factors in s/x0 times equal powers of x0 on both sides: only the constant changes
    gain = float(np.exp(theta[0] + y0))
    zf, pf = _sections(zeros, poles) if order else ([], [])
    system, inverse = _realize(gain, zf, pf), _realize(1.0 / gain, pf, zf)
    _check_stable(system, what)
    _check_stable(inverse, what + " (inverse, whose poles are the zeros of D)")
    # independent recomputation from the matrices.  Any realization computes D(j omega) as
    # C x + D u; where |D(j omega)| << |D(j inf)| the terms cancel, so the achievable relative
    # accuracy is about eps |D(j inf)| / |D(j omega)|: very wide scalings fail here.
    log_mag = np.log(magnitude)
    err = np.log(np.abs(frequency_response(system, omega)[0, 0])) - log_mag
    inv_err = np.log(np.abs(frequency_response(inverse, omega)[0, 0])) + log_mag
    # Reference for the realization check: the factored form gain * prod(s - z) / prod(s - p).
    s_grid = 1j * omega[:, None]
    factored = np.log(gain) * np.ones(omega.size)
    if order:
        factored = factored + np.sum(np.log(np.abs(s_grid - zeros[None, :])), axis=1)
        factored = factored - np.sum(np.log(np.abs(s_grid - poles[None, :])), axis=1)
    model_err = factored - log_mag
    tol = 1e-6 + 1e-2 * float(np.sqrt(np.mean(model_err**2)))
    mismatch = float(max(np.max(np.abs(err - model_err)), np.max(np.abs(inv_err + model_err))))
    if not (np.all(np.isfinite(err)) and np.all(np.isfinite(inv_err)) and mismatch <= tol):
        raise SynthesisError(
            f"{what}: the state-space realization does not reproduce the fitted magnitude (log mismatch "
            f"{mismatch:.3g} > {tol:.3g}; the fit spans "
            f"{np.ptp(model_err + log_mag) / np.log(10):.1f} decades); lower the D-scaling order or bound the scalings"
        )
    return MagnitudeFitResult(
        system=system, inverse=inverse, order=order, gain=gain, zeros=zeros, poles=poles,
        log_error_max=float(np.max(np.abs(err))), log_error_rms=float(np.sqrt(np.mean(err**2))),
        weighted_log_error_max=float(np.max(wt * np.abs(err))),
        weighted_log_error_rms=float(np.sqrt(np.sum((wt * err) ** 2) / np.sum(wt**2))),
    )


def _lift_small_roots(roots: np.ndarray, floor: float) -> np.ndarray:
    """Roots of magnitude below ``floor`` moved to magnitude ``floor`` (same angle, still in the left half plane)."""
    roots = np.asarray(roots, dtype=complex).copy()
    small = np.abs(roots) < floor
    roots[small] = roots[small] / np.abs(roots[small]) * floor if np.any(small) else roots[small]
    return roots


def _fit_orders(omega, magnitude, orders: Sequence[int], weight, what: str) -> dict[int, MagnitudeFitResult]:
    omega, magnitude, wt = _validate(omega, magnitude, weight, what)
    top = max(orders)
    if top < 0 or min(orders) < 0:
        raise SynthesisError(f"{what}: order must be a nonnegative integer, got {min(orders)}")
    if omega.size <= 2 * top + 1 or np.count_nonzero(wt) <= 2 * top + 1:
        raise SynthesisError(f"{what}: {omega.size} points cannot determine an order-{top} fit; use a denser grid")
    x0 = float(np.sqrt(omega.min() * omega.max()))
    lm = np.log(magnitude)
    y0 = _weighted_mean(lm, wt)
    with np.errstate(over="ignore", under="ignore", invalid="ignore", divide="ignore"):
        thetas = _fit_sequence(omega / x0, lm - y0, wt, top)
    return {k: _result(omega, magnitude, wt, thetas[k], k, x0, y0, f"{what}, order {k}") for k in set(orders)}


def fit_magnitude(omega, magnitude, order: int, *, weight=None) -> MagnitudeFitResult:
    """Fit a stable minimum-phase ``D(s)`` of the given order to ``|D(j omega)| ~ magnitude``.

    Parameters
    ----------
    omega : array_like, shape (F,)
        Positive frequencies (rad/s).
    magnitude : array_like, shape (F,)
        Positive magnitudes.
    order : int
        Number of poles (= zeros); 0 gives the constant ``exp(weighted mean of log magnitude)``.
    weight : array_like, shape (F,), optional
        Nonnegative weights; the fit minimizes ``sum (weight * (log|D| - log magnitude))^2``.

    Returns
    -------
    MagnitudeFitResult

    Raises
    ------
    SynthesisError
        Invalid data, too few points, or a realization that fails the checks.
    """
    return _fit_orders(omega, magnitude, [int(order)], weight, "D-scaling fit")[int(order)]


def _auto_order(fits: dict[int, MagnitudeFitResult]) -> int:
    best = min(f.weighted_log_error_rms for f in fits.values())
    for k in sorted(fits):
        f = fits[k]
        good = f.weighted_log_error_rms < AUTO_RMS and f.weighted_log_error_max < AUTO_MAX
        if good or f.weighted_log_error_rms - best <= max(AUTO_NEGLIGIBLE * best, 0.005):
            return k
    return max(fits)  # not reached: the best order satisfies the second test


def _unit_fit(omega) -> MagnitudeFitResult:
    return _fit_orders(omega, np.ones(np.size(omega)), [0], None, "unit scaling")[0]


def fit_dscalings(omega, d_scales, orders, *, weight=None, max_order: int = 4,
                  mu_cost: Callable[[list[control.StateSpace]], float] | None = None) -> DScaleFitResult:
    """Fit the D scalings of all uncertainty blocks.

    Parameters
    ----------
    omega : array_like, shape (F,)
        Frequency grid (rad/s).
    d_scales : sequence of array_like, each shape (F,)
        Positive scaling per block.  All are divided by the last block's, which
        leaves the scaled mu bound unchanged and makes the last scaling 1.
    orders : sequence of int or "auto"
        Order per block (length n_blocks, or n_blocks - 1; the last block is
        always order 0).  ``"auto"`` tries 0..max_order and takes the lowest
        order whose weighted log error has rms < 0.05 and max < 0.2, or whose
        rms is within 10 % of the best order's.  Blocks with constant data get 0.
    weight : array_like, shape (F,), optional
        Fit weight, typically the mu upper bound.
    max_order : int
        Highest order tried by ``"auto"``.
    mu_cost : callable, optional
        With ``"auto"``: ``mu_cost(systems)`` returns the mu peak for the list of
        per-block ``D_j(s)`` (one per block, the last the constant 1; a
        non-finite value counts as infinitely bad).  Block by block (others at their current orders,
        starting from the error-based choice, or from order 0 everywhere when that choice has no finite
        cost), the lowest order whose cost is
        within 1 % of the best order tried is chosen; at most
        ``n_blocks * (max_order + 1) + 1`` evaluations.

    Returns
    -------
    DScaleFitResult
    """
    d_list = [np.asarray(d, dtype=float).ravel() for d in d_scales]
    if not d_list:
        raise SynthesisError("D-scaling fit: no blocks given")
    omega = np.asarray(omega, dtype=float).ravel()
    n_blocks = len(d_list)
    if int(max_order) != max_order or max_order < 0:
        raise SynthesisError(f"D-scaling fit: max_order must be a nonnegative integer, got {max_order!r}")
    for j, d in enumerate(d_list):
        _validate(omega, d, weight, f"D-scaling fit, block {j}")
    last = d_list[-1]
    auto = isinstance(orders, str)
    if auto and orders != "auto":
        raise SynthesisError(f"D-scaling fit: orders must be a list of ints or 'auto', got {orders!r}")
    if not auto:
        orders = [int(k) for k in orders]
        if len(orders) not in (n_blocks, n_blocks - 1):
            raise SynthesisError(f"D-scaling fit: {len(orders)} orders for {n_blocks} blocks")
    candidates: list[dict[int, MagnitudeFitResult]] = []
    chosen: list[int] = []
    for j in range(n_blocks - 1):
        d = d_list[j] / last
        lg = np.log(d)
        what = f"D-scaling fit, block {j}"
        if np.ptp(lg) < 1e-9:  # constant data: an exact constant fit
            fits = _fit_orders(omega, d, [0], weight, what)
        else:
            fits = _fit_orders(omega, d, list(range(max_order + 1)) if auto else [orders[j]], weight, what)
        candidates.append(fits)
        chosen.append(_auto_order(fits) if auto else max(fits))
    unit = _unit_fit(omega)
    costs: dict[tuple[int, int], float] = {}
    if auto and mu_cost is not None and n_blocks > 1:
        def cost(block, order):
            trial = [candidates[i][order if i == block else chosen[i]].system for i in range(n_blocks - 1)]
            value = float(mu_cost(trial + [unit.system]))
            costs[(block, order)] = value if np.isfinite(value) else np.inf
            return costs[(block, order)]
        # The blocks are chosen one at a time with the others at their current orders: if the error-based
        # start already gives no K step (high orders of another block can make every order of this one
        # fail, as on specs/ball.yaml after a poor step), start from constant scalings instead.
        start = [candidates[i][chosen[i]].system for i in range(n_blocks - 1)]
        if not np.isfinite(float(mu_cost(start + [unit.system]))):
            chosen = [0] * (n_blocks - 1)
        for j in range(n_blocks - 1):
            if len(candidates[j]) == 1:  # constant data: nothing to choose
                continue
            tried = {k: cost(j, k) for k in sorted(candidates[j])}
            best = min(tried.values())
            if not np.isfinite(best):
                raise SynthesisError(f"D-scaling fit, block {j}: mu cost is not finite for any order 0..{max_order}")
            chosen[j] = min(k for k, v in tried.items() if v <= (1 + MU_COST_TOLERANCE) * best)
    fits = tuple(candidates[j][chosen[j]] for j in range(n_blocks - 1)) + (unit,)
    return DScaleFitResult(fits=fits, orders=tuple(f.order for f in fits), mu_costs=costs)


def _block_diagonal(parts: Sequence[tuple[control.StateSpace, int]]) -> control.StateSpace:
    """``diag(G_j I_{n_j})`` for SISO ``G_j`` (kron with identity on every matrix)."""
    mats = [[], [], [], []]
    for sys, n in parts:
        eye = np.eye(n)
        for store, m in zip(mats, abcd(sys)):
            store.append(np.kron(eye, m))
    nx = sum(m.shape[0] for m in mats[0])
    ny = sum(m.shape[0] for m in mats[3])
    out = []
    for store, shape in zip(mats, ((nx, nx), (nx, ny), (ny, nx), (ny, ny))):
        full, r, c = np.zeros(shape), 0, 0
        for m in store:
            full[r : r + m.shape[0], c : c + m.shape[1]] = m
            r, c = r + m.shape[0], c + m.shape[1]
        out.append(full)
    return control.ss(*out)


def scaling_systems(fits, blocks: BlockStructure) -> ScalingSystems:
    """Block-diagonal ``D_z(s)`` and ``D_w(s)^-1`` of a block structure.

    Parameters
    ----------
    fits : DScaleFitResult or sequence of MagnitudeFitResult
        One fit per block (the last block's is ignored: it gets identity), or
        one per block except the last.
    blocks : BlockStructure
        Block j gets ``D_j I_{n_z,j}`` in ``D_z`` and ``D_j^-1 I_{n_w,j}`` in ``D_w^-1``.

    Returns
    -------
    ScalingSystems
        For the scaled plant ``diag(D_z, I_y) P diag(D_w^-1, I_u)``.
    """
    fit_list = list(fits.fits if isinstance(fits, DScaleFitResult) else fits)
    nb = len(blocks.blocks)
    if len(fit_list) not in (nb, nb - 1):
        raise SynthesisError(f"scaling systems: {len(fit_list)} fits for {nb} blocks")
    one = control.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)))
    z_parts, w_parts = [], []
    for j, blk in enumerate(blocks.blocks):
        d, d_inv = (one, one) if j == nb - 1 else (fit_list[j].system, fit_list[j].inverse)
        z_parts.append((d, blk.n_z))
        w_parts.append((d_inv, blk.n_w))
    return ScalingSystems(d_z=_block_diagonal(z_parts), d_w_inv=_block_diagonal(w_parts))


def scaled_plant(plant: control.StateSpace, scalings: ScalingSystems, n_y: int, n_u: int) -> control.StateSpace:
    """``diag(D_z, I_y) P diag(D_w^-1, I_u)`` for a plant with inputs [w; u] and outputs [z; y].

    Parameters
    ----------
    plant : control.StateSpace
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]``.
    scalings : ScalingSystems
        The block-diagonal ``D_z`` and ``D_w^-1`` systems.
    n_y, n_u : int
        Number of measurements and controls.

    Returns
    -------
    control.StateSpace
        The scaled plant, same signals.

    Raises
    ------
    SynthesisError
        If the plant's size does not match the scalings and signal counts.
    """
    n_z, n_w = scalings.d_z.ninputs, scalings.d_w_inv.ninputs
    if plant.noutputs != n_z + n_y or plant.ninputs != n_w + n_u:
        raise SynthesisError(
            f"scaled plant: plant is {plant.noutputs}x{plant.ninputs} but the scalings and signal counts "
            f"need {n_z + n_y}x{n_w + n_u}"
        )
    eye = lambda n: control.ss(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((n, 0)), np.eye(n))  # noqa: E731
    left = control.append(scalings.d_z, eye(n_y)) if n_y else scalings.d_z
    right = control.append(scalings.d_w_inv, eye(n_u)) if n_u else scalings.d_w_inv
    return left * plant * right
