"""Independent re-check of robust performance for a closed loop with a real parametric uncertainty.

The LMI certificate of :func:`~maglev_cli.synthesis.lmi.robust_lmi_synthesis`
says that the L2 gain ``w -> z`` stays below gamma for every ``delta`` in the
normalized set. We test that claim with two computations that use neither the
LMIs nor their solution:

- A grid over constant delta. The closed loop ``F_u(M, delta I)`` is built for
  each value, its poles and its H-infinity norm are checked (SLICOT AB13DD),
  and the norm must not exceed gamma. With one block the worst grid point is
  refined by a bounded scalar search between its neighbours.
- Mixed mu on the robust-performance structure: the real block(s) plus a
  full complex performance block, applied to ``diag(I, I/gamma) M(j omega)``.
  A certified lower bound above 1 would disprove the certificate for constant
  delta. An upper bound below 1 proves robust performance for constant delta
  on the grid. With a very lightly damped filter (the AMB paper's zeta = 1e-5)
  mu is large on the whole band the filter's pole sweeps as delta moves, with
  its peaks just outside the band's ends, and the D, G descent is loose at the
  band's centre (the uncertainty channel has eigenvalues +-j r / zeta there):
  the grid gets a uniform band from the lightly damped poles of the delta
  grid's loops, its peaks are refined by the lower bound, and loose values that
  could set the peak are lowered by the certified LMI bound of the balanced
  matrix (:mod:`maglev_cli.mu.refine_lmi`). On the spindle at zeta = 1e-5 the
  peak gap is then below 0.2 % (it was 1.86 against 0.93 for r = 0.01).

Both test time-invariant delta only. For time-varying delta the certificate
is the only guarantee (no finite test replaces it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import minimize_scalar

from maglev_cli.mu.frequency import frequency_grid, refine_peaks
from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.refine_lmi import refine_gaps
from maglev_cli.errors import AnalysisError
from maglev_cli.systems import frequency_response, hinf_norm, max_real_pole, poles_of, sample_time, upper_lft
from maglev_cli.uncertainty import Block, BlockStructure


@dataclass(frozen=True)
class RobustCheck:
    """Outcome of :func:`robust_performance_check`.

    Attributes
    ----------
    gamma : float
        Level tested.
    deltas : ndarray, shape (N, n_blocks)
        Normalized values of the grid (each in [-1, 1]).
    norms : ndarray, shape (N,)
        Closed-loop H-infinity norm ``w -> z`` at each grid value (inf if unstable).
    worst_delta : ndarray, shape (n_blocks,)
    worst_norm : float
    all_stable : bool
    omega : ndarray or None
        Frequency grid of the mu analysis.
    mu_upper, mu_lower : ndarray or None
        Mixed-mu bounds of the robust-performance problem at level gamma.
    mu_upper_peak, mu_lower_peak, mu_peak_omega : float
        NaN without the mu analysis.
    rs_mu_upper_peak : float
        Peak upper bound of mu for the uncertainty blocks alone (robust stability); NaN unless asked for.
    passed : bool
        Grid stable with norms <= gamma (1 + tol), and mu lower bound <= 1 + tol.
    time_s : float
    """

    gamma: float
    deltas: np.ndarray
    norms: np.ndarray
    worst_delta: np.ndarray
    worst_norm: float
    all_stable: bool
    omega: np.ndarray | None
    mu_upper: np.ndarray | None
    mu_lower: np.ndarray | None
    mu_upper_peak: float
    mu_lower_peak: float
    mu_peak_omega: float
    rs_mu_upper_peak: float
    passed: bool
    time_s: float


def close_uncertainty(M: ct.StateSpace, n_p: int, Delta: np.ndarray) -> ct.StateSpace:
    """Upper LFT ``F_u(M, Delta)``: ``p = Delta q`` on the first ``n_p`` inputs and outputs of M.

    Parameters
    ----------
    M : control.StateSpace
        System with inputs ``[p; w]`` and outputs ``[q; z]``.
    n_p : int
        Number of uncertainty channels (first inputs and first outputs of ``M``).
    Delta : array_like, real, shape (n_p, n_p)
        Constant perturbation, ``p = Delta q``.

    Returns
    -------
    control.StateSpace
        The closed loop ``w -> z`` (same states as ``M``).

    Raises
    ------
    ModelError
        If ``I - Delta D_qp`` is singular (condition number above 1e12).
    """
    Delta = np.asarray(Delta, float).reshape(n_p, n_p)
    Delta = np.asarray(Delta, float).reshape(n_p, n_p)
    return upper_lft(M, Delta, ill_posed="the uncertainty loop is not well posed (I - Delta D_qp singular)")


def _grid(structure: BlockStructure, n_grid: int) -> np.ndarray:
    """Values per block: a line for one block, the line on each axis plus the vertices for several."""
    nb = len(structure.blocks)
    line = np.linspace(-1.0, 1.0, n_grid)
    if nb == 1:
        return line[:, None]
    rows = [np.zeros(nb)]
    for j in range(nb):
        for v in line:
            e = np.zeros(nb)
            e[j] = v
            rows.append(e)
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * nb)).reshape(nb, -1).T
    return np.unique(np.vstack(rows + [corners]), axis=0)


def _delta_matrix(structure: BlockStructure, values: np.ndarray) -> np.ndarray:
    parts = []
    for b, v in zip(structure.blocks, values):
        parts.append(v * np.eye(b.n_w, b.n_z))
    return np.real(structure.assemble(parts))


def _refine_worst(M, structure, n_p, line, norms, worst):
    """Bounded scalar maximization of the closed-loop norm over delta next to the grid's worst point."""
    order = np.argsort(line)
    pos = int(np.where(order == worst)[0][0])
    lo = line[order[max(pos - 1, 0)]]
    hi = line[order[min(pos + 1, len(order) - 1)]]
    if not hi > lo:
        return line[worst], norms[worst]

    def neg_norm(d):
        cl = close_uncertainty(M, n_p, _delta_matrix(structure, np.array([d])))
        return -hinf_norm(cl)[0] if max_real_pole(cl) < 0 else -np.inf

    res = minimize_scalar(neg_norm, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4 * (hi - lo), "maxiter": 25})
    return float(res.x), float(-res.fun)


def robust_performance_check(
    M: ct.StateSpace,
    structure: BlockStructure,
    gamma: float,
    *,
    n_grid: int = 21,
    mu: bool = True,
    points_per_decade: int = 40,
    tol: float = 1e-3,
    robust_stability: bool = False,
) -> RobustCheck:
    """Grid and mixed-mu check of robust performance at level ``gamma``.

    Parameters
    ----------
    M : control.StateSpace
        Closed loop with inputs ``[p; w]`` and outputs ``[q; z]``, where ``p = Delta q``
        with the normalized structure (``|delta| <= 1``).
    structure : BlockStructure
        The uncertainty blocks, without a performance block. Scalar blocks are
        gridded; a full block is gridded along ``delta I``.
    gamma : float
    n_grid : int
        Grid points per block on [-1, 1] (endpoints included).
    mu : bool
        Also run the mixed-mu analysis.
    points_per_decade : int
        Density of the mu frequency grid (refined around peaks and lightly damped poles).
    tol : float
        Relative tolerance of the pass test.
    robust_stability : bool
        Also compute the mixed-mu peak of the uncertainty blocks alone
        (``rs_mu_upper_peak``; NaN otherwise). No design stores it, and on the
        spindle it is a third of the check's CPU time, so it is asked for only.

    Returns
    -------
    RobustCheck
        Grid norms, worst delta, the mu bounds (when ``mu``) and the verdict.

    Raises
    ------
    AnalysisError
        For sizes that do not fit the structure.
    """
    t0 = time.perf_counter()
    n_p = structure.n_w
    if not structure.blocks:
        return _nominal_check(M, gamma, mu, points_per_decade, tol, t0)
    if structure.n_z != n_p or M.ninputs <= n_p or M.noutputs <= structure.n_z:
        raise AnalysisError(f"closed loop is {M.noutputs}x{M.ninputs}; the structure needs {structure.n_z}x{n_p} "
                            "uncertainty channels first and a performance channel after them")
    deltas = _grid(structure, n_grid)
    norms = np.empty(len(deltas))
    stable = np.empty(len(deltas), dtype=bool)
    moving: list[np.ndarray] = []  # frequencies of the lightly damped poles at each grid value
    for i, d in enumerate(deltas):
        cl = close_uncertainty(M, n_p, _delta_matrix(structure, d))
        stable[i] = max_real_pole(cl) < 0
        norms[i] = hinf_norm(cl)[0] if stable[i] else np.inf
        moving.append(_light_pole_frequencies(cl))
    worst = int(np.argmax(norms))
    if len(structure.blocks) == 1 and np.isfinite(norms[worst]):
        # One block: the grid's worst point is refined by a bounded scalar search between its neighbours, so
        # the reported worst case is a local maximum over delta, not a grid value.
        d_ref, n_ref = _refine_worst(M, structure, n_p, deltas[:, 0], norms, worst)
        if n_ref > norms[worst]:
            deltas = np.vstack([deltas, [[d_ref]]])
            norms = np.append(norms, n_ref)
            stable = np.append(stable, True)
            worst = len(norms) - 1
    omega = mu_u = mu_l = None
    mu_up = mu_lp = mu_w = rs_up = float("nan")
    if mu:
        n_w = M.ninputs - n_p
        n_z = M.noutputs - structure.n_z
        rp = BlockStructure.of(list(structure.blocks) + [Block("performance", "complex_full", n_w, n_z)])
        rows = np.concatenate([np.ones(structure.n_z), np.full(n_z, 1.0 / gamma)])

        def M_rp(w: np.ndarray) -> np.ndarray:
            return rows[:, None, None] * frequency_response(M, w)

        band = _band_points(moving)
        omega = frequency_grid(M, points_per_decade=points_per_decade)
        seed = mu_bounds(M_rp(omega), rp, omega=omega, mixed=False)
        # Peaks located with the complex bound (the mixed descent with full D, G on a repeated block is 6x the
        # cost, and its peaks sit where the complex bound peaks; the spindle's nominal check: 1.3 s against 7.7 s
        # of CPU on the base grid); the mixed bounds are then computed once, on the refined grid.
        omega, _ = refine_peaks(lambda w: mu_bounds(M_rp(w), rp, mixed=False).upper, omega, seed.upper, rounds=6)
        omega, mu_u, mu_l = _mixed_bounds(M_rp, rp, omega, band)
        k = int(np.argmax(mu_u))
        mu_up, mu_lp, mu_w = float(mu_u[k]), float(np.max(mu_l)), float(omega[k])
        if robust_stability:
            Mq = frequency_response(M, omega)[: structure.n_z, :n_p]
            rs_up = mu_bounds(Mq, structure, omega=omega).peak_upper
    passed = bool(stable.all() and norms[worst] <= gamma * (1 + tol) and (not mu or mu_lp <= 1 + tol))
    return RobustCheck(
        gamma, deltas, norms, deltas[worst], float(norms[worst]), bool(stable.all()), omega, mu_u, mu_l,
        mu_up, mu_lp, mu_w, rs_up, passed, time.perf_counter() - t0,
    )


def _light_pole_frequencies(cl: ct.StateSpace, damping: float = 0.01) -> np.ndarray:
    """Frequencies (rad/s) of the lightly damped poles of a continuous closed loop (none for a discrete one)."""
    if cl.nstates == 0 or sample_time(cl) is not None:
        return np.zeros(0)
    p = poles_of(cl)
    p = p[(p.imag > 0) & (np.abs(p.real) < damping * np.abs(p))]
    return np.sort(p.imag)


def _band_points(moving: list[np.ndarray], n_points: int = 81, rel_join: float = 0.02) -> np.ndarray:
    """A uniform grid over each band that a lightly damped resonance sweeps as delta moves over its grid.

    Why: with a real parameter in a filter of damping zeta (the AMB paper's 1e-5), mu of the
    robust-performance problem is large on the whole band ``omega0 (1 +- r)`` the filter's pole sweeps,
    with its peaks just outside the band's ends, while the closed loop at delta = 0 has its lightly
    damped poles only at the centre, where the base grid clusters its points (and where mu is small).
    The lightly damped pole frequencies of all grid values of delta are joined into clusters (gaps
    below ``rel_join``, relative); a cluster whose frequencies move (spread above 1e-6, relative) gets
    ``n_points`` points over its range widened by half its width on each side. None without such poles.
    """
    f = np.sort(np.concatenate(moving)) if moving else np.zeros(0)
    if f.size < 2:
        return np.zeros(0)
    cuts = np.flatnonzero(np.diff(f) > rel_join * f[1:]) + 1
    out = []
    for c in np.split(f, cuts):
        lo, hi = float(c[0]), float(c[-1])
        if hi - lo > 1e-6 * hi:
            width = hi - lo
            out.append(np.linspace(max(lo - width / 2, lo / 2), hi + width / 2, n_points))
    return np.concatenate(out) if out else np.zeros(0)


def _mixed_bounds(M_rp, rp: BlockStructure, omega: np.ndarray,
                  band: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mixed-mu bounds on ``omega`` and at the band's peaks; loose peaks lowered by the balanced LMI.

    The band's peaks are located by the lower bound alone (certified, tight on the band, and about
    twenty times cheaper than the mixed descent there, whose quasi-Newton steps run long where the
    real parameter can place the filter's pole: 0.34 s CPU per frequency on the spindle at
    zeta = 1e-5): ``refine_peaks`` on the lower bound over the grid and the whole band, then the
    mixed bounds only at the points it added. Where an upper bound is still more than 5 % above its
    lower bound and could set the peak, :func:`~maglev_cli.mu.refine_lmi.refine_gaps` replaces it by
    the balanced LMI's certified bound when lower (the spindle at zeta = 1e-5: the descent's 0.94 -
    1.21 at the filter's centre frequency against a certified 0.2, lower bound 0.04). Returns the grid,
    the upper and the lower bounds.
    """
    res = mu_bounds(M_rp(omega), rp, omega=omega)
    upper, lower = res.upper, res.lower
    if band.size:
        extra = np.setdiff1d(band, omega)
        w_all = np.concatenate([omega, extra])
        v_all = np.concatenate([lower, mu_bounds(M_rp(extra), rp, mixed=False).lower]) if extra.size else lower
        w2, v2 = refine_peaks(lambda w: mu_bounds(M_rp(w), rp, mixed=False).lower, w_all, v_all, rounds=4, tol=1e-4)
        # the mixed bounds where the lower bound comes within 1 % of its peak (the points that can set the
        # peak: the band's edges), on the band's points and those refine_peaks added
        cand = np.setdiff1d(w2[v2 >= 0.99 * v2.max()], omega)
        vals = np.interp(cand, w2, v2)
        new = np.sort(cand[np.argsort(-vals, kind="stable")[:12]])  # the 12 highest: the descent's cost is per batch
        if new.size:
            more = mu_bounds(M_rp(new), rp, omega=new)
            omega = np.concatenate([omega, new])
            upper = np.concatenate([upper, more.upper])
            lower = np.concatenate([lower, more.lower])
            order = np.argsort(omega, kind="stable")
            omega, upper, lower = omega[order], upper[order], lower[order]
    upper, _ = refine_gaps(M_rp(omega), rp, upper, lower)
    return omega, upper, lower


def _nominal_check(M: ct.StateSpace, gamma: float, mu: bool, points_per_decade: int, tol: float,
                   t0: float) -> RobustCheck:
    """No uncertainty block: the grid is the one closed loop, mu of the performance block is sigma_max / gamma."""
    stable = bool(max_real_pole(M) < 0)
    norm = hinf_norm(M)[0] if stable else np.inf
    omega = mu_u = mu_l = None
    mu_up = mu_lp = mu_w = float("nan")
    if mu:
        rp = BlockStructure.of([Block("performance", "complex_full", M.ninputs, M.noutputs)])
        omega = frequency_grid(M, points_per_decade=points_per_decade)
        res = mu_bounds(frequency_response(M, omega) / gamma, rp, omega=omega)
        mu_u, mu_l = res.upper, res.lower
        mu_up, mu_lp, mu_w = res.peak_upper, res.peak_lower, res.peak_omega
    passed = bool(stable and norm <= gamma * (1 + tol) and (not mu or mu_lp <= 1 + tol))
    return RobustCheck(gamma, np.zeros((1, 0)), np.array([norm]), np.zeros(0), float(norm), stable, omega, mu_u,
                       mu_l, mu_up, mu_lp, mu_w, 0.0, passed, time.perf_counter() - t0)
