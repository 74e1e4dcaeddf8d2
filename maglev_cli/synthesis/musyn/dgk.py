"""The D-G-K step of mixed mu-synthesis: D and G scalings at a fixed beta, their fits, the scaled plant.

Young (1996, "Controller design with real parametric uncertainty", IJC 65(3)), after Fan, Tits and
Doyle (1991): ``mu(M) <= beta`` at a frequency if there are D (block-diagonal, positive) and G
(real, on the real blocks) with

    sigma_max[(I + G^2)^(-1/4) (D_Y M D_Y^-1 / beta - j G) (I + G^2)^(-1/4)] <= 1.       (Young)

With ``D_Y = D (I + G^2)^(1/4)`` (all scalings commute) this matrix is
``(D M D^-1 / beta - j G) (I + G^2)^(-1/2)``, the sigma form of
:class:`maglev_cli.mu.bounds.MuBoundsResult`: the two differ only in which D is called D.  We
use the one-sided sigma form; its G part is then a single column factor per real block.

The step, for the loop of the previous controller K:

1. ``beta`` = the mixed mu peak of K.  At every frequency, D and G minimize the smoothed largest
   singular value of the sigma form at that fixed beta (:func:`scalings_at_beta`), started from the
   complex bound's D (G = 0) and from the mixed bound's own pair (its G rescaled from the local
   bound to beta: the Fan-Tits-Doyle LMI is the same with ``g_beta = g mu(omega) / beta``).  The
   mixed bound's own G is a poor K-step target: where a real block cannot destabilize it runs off
   (``|g|`` to 1e8 on the ball), and as ``|g| -> inf`` the sigma form tends to 1 at that frequency
   for *every* controller, leaving the K step no slack there.  At fixed beta the minimum is below
   1 wherever mu < beta, with bounded G; at the peak it is 1.  log D is pulled weakly towards its
   value at the peak (more where there is slack), so that D does not run off where sigma does not
   depend on it (D-K clips its data instead; see :func:`scalings_at_beta` for why not here).
2. Fits: per real block a stable pair ``[p; q]`` with ``q = -j g_fit p`` and
   ``|p|^2 = 1 / (1 + g_fit^2)`` exactly on the axis (:mod:`maglev_cli.synthesis.musyn.gscale`, which also says why
   the suggested ``Q ~ -j g h^2`` with a minimum-phase h cannot be fitted); then D at fixed
   ``G = g_fit`` re-optimized, and fitted per block by stable minimum-phase ``D_j(s)`` as in D-K
   (:func:`maglev_cli.synthesis.musyn.dscale.fit_dscalings`); the last block 1.
3. K-step plant (:func:`scaled_plant`): with ``D = diag(D_j I)``, ``P = diag(p_j I)`` and
   ``Q = diag(q_j I)`` on the real blocks (``p = 1``, ``q = 0`` elsewhere), the uncertainty channels
   become ``z' = D z / beta + Q w'``, ``w = D^-1 P w'``::

       P11 -> D P11 D^-1 P / beta + Q,   P12 -> D P12 / beta,   P21 -> P21 D^-1 P,   P22 -> P22,

   so ``F_l(P', K) = D M D^-1 P / beta + Q`` with ``M = F_l(P, K)_{zw}``.  At each frequency, with
   ``D_j(j omega) = |D_j| e^(j delta_j)`` and ``p = e^(j m) / sqrt(1 + g^2)``, ``q = -j g p``:
   ``F_l(P', K) = Phi_z (|D| M |D|^-1 / beta - j G)(I + G^2)^(-1/2) Phi_w`` with diagonal unitary Phi,
   i.e. *exactly* the sigma form at ``D = |D_j(j omega)|``, ``G = g_fit``: a scaled H-infinity norm
   gamma <= 1 certifies mixed mu <= gamma beta for the new controller (then
   ``A^H A + j (G A - A^H G) <= gamma^2 I - (1 - gamma^2) G^2 <= gamma^2 I``); fit errors only make
   the scalings suboptimal, never the certificate wrong.  Stable P, Q, D, D^-1 sit in the w and z
   channels only, so the scaled plant is stabilized by the same controllers as P.
4. K step (:func:`dgk_k_step`): Q does not scale with beta, so the problem is not homogeneous in
   gamma; as Young does, the smallest beta with a gamma-1 controller is found by bisection
   (:func:`min_beta`) and the controller designed at ``(1 + gamma_margin)`` times it.  The true
   mixed mu of the new loop is recomputed by the analysis, as in D-K.

On specs/ball.yaml (design dgk): mixed mu 2.48, 1.03, 0.751, 0.605, 0.546 over iterations 1-5
(D-K on the same spec: 2.48, 0.804, then no progress), about 2.2 s per D-G-K iteration; the
D-G-K controller's complex mu is 1.04: it relies on the parameters being real.

Why our own code: no Python package has D-G-K (dkpy, python-control: D-K with complex D only).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Callable

import control as ct
import numpy as np

from maglev_cli.mu.common import Layout, scale
from maglev_cli.mu.descent import warm_started_descent
from maglev_cli.synthesis.musyn.dscale import fit_dscalings, scaled_plant as d_scaled_plant, scaling_systems
from maglev_cli.errors import MaglevError, SynthesisError
from maglev_cli.synthesis.musyn.gscale import fit_gscaling, fit_gscaling_auto
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.results import DScalesRecord, VerificationResult
from maglev_cli.systems import abcd, frequency_response, lower_lft, sigma_max, state_space
from maglev_cli.uncertainty import BlockStructure
from maglev_cli.synthesis.hinf import hinf_synthesis

G_START_MAX = 1e2
"""|g| of the mixed bound's (rescaled) G is clipped to this for the start of the fixed-beta search."""
G_MAX = 1e3
"""|g| of the fitted data at most this (the fit works on arctan g; beyond this it is flat)."""
LOG_D_PULL = 1e-3
"""Weight of the pull of log d towards its value at the peak (:func:`scalings_at_beta`)."""
LOG_D_PULL_SLACK = 1e-2
"""Extra pull where the previous loop has slack: ``LOG_D_PULL_SLACK (1 - sigma)^2``.  On the ball,
1e-2 gave five improving iterations (mixed mu 0.546), 0 four (0.548), 0.1 and 1 stalled at 1.26 and 2.10."""
D_AUTO_MAX_ORDER = 2
"""Highest D order of the automatic (error-based) choice: higher fits put corners far off the grid
(zeros at 1e7 to 4e9 rad/s on the ball) and the K step at gamma 1 becomes numerically unsolvable."""
G_ORDER = 2
"""States of each real block's [p; q] (an even number; gscale.fit_gscaling)."""
G_ORDERS = (0, 2, 4)
"""G orders tried by ``g_order="auto"``; 0 is G = 0 (the mixed bound's D alone)."""
_TOL, _MAX_ITER = 1e-5, 100
_ASINH_G_BOUND = float(np.arcsinh(1e6))


# --------------------------------------------------------------------------- scalings at a fixed beta
def _sigma_objective(Mb, lay: Layout, p, t):
    """Smoothed log sigma_max^2 of N = (D Mb D^-1 - j G) S, S = (I + G^2)^(-1/2), its gradient, the exact value.

    p = [x (log d, nb), gamma (asinh g, nb)]; g acts on the real blocks only.  For a singular triple
    (s, u, v) and Ms = D Mb D^-1: d s / d x_j = Re(u^H E_z Ms S v) - Re(u^H Ms E_w S v) (G commutes with
    D); d s / d g_j = Re(-j u^H E_G S v) - g / (1 + g^2) s |v_wj|^2 (dS = -g / (1 + g^2) S E_wj).
    The smoothed maximum t log sum exp(log s_k^2 / t) is differentiated term by term.
    """
    nb = lay.nb
    x, gam_raw = p[:, :nb], p[:, nb:]
    gam = np.clip(gam_raw, -_ASINH_G_BOUND, _ASINH_G_BOUND)  # |g| <= 1e6: far beyond any useful G
    g = np.sinh(gam) * lay.is_real
    Ms = scale(Mb, lay, x)
    sz, sw, Es = lay.zi[lay.s_real], lay.wi[lay.s_real], lay.Es[lay.s_real]
    G = np.zeros(Ms.shape, dtype=complex)
    G[:, sz, sw] = g @ Es.T
    S = 1.0 / np.sqrt(1.0 + (g * g) @ lay.Ew.T)  # (A, nw)
    N = (Ms - 1j * G) * S[:, None, :]
    U, s, Vh = np.linalg.svd(N, full_matrices=False)
    smax = s[:, 0]
    s_safe = np.maximum(s, 1e-300 + 1e-17 * smax[:, None])
    ls = 2.0 * np.log(s_safe)
    top = ls[:, 0]
    e = np.exp((ls - top[:, None]) / t)
    tot = e.sum(axis=1)
    wk = e / tot[:, None]  # weight of each singular value in the smoothed maximum
    f = top + t * np.log(tot)
    V = np.conj(np.swapaxes(Vh, 1, 2))  # (A, nw, k)
    SV = S[:, :, None] * V
    a = Ms @ SV  # (A, nz, k)
    b = np.conj(np.swapaxes(Ms, 1, 2)) @ U  # (A, nw, k)
    ck = 2.0 * wk / s_safe  # d log s^2 = 2 ds / s
    dx = (np.einsum("ak,aik->ai", ck, (np.conj(U) * a).real) @ lay.Ez
          - np.einsum("ak,aik->ai", ck, (np.conj(b) * SV).real) @ lay.Ew)
    dg_pos = np.einsum("ak,aik->ai", ck, (np.conj(U[:, sz, :]) * SV[:, sw, :]).imag)  # Re(-j z) = Im z
    vw = np.einsum("ak,aik->ai", ck * s_safe, np.abs(V) ** 2) @ lay.Ew  # sum_k ck s_k |v_wj|^2
    dg = dg_pos @ Es - (g / (1.0 + g * g)) * vw
    dgam = dg * np.cosh(gam) * lay.is_real * (np.abs(gam_raw) < _ASINH_G_BOUND)
    return f, np.concatenate([dx, dgam], axis=1), top


def scalings_at_beta(M_omega, structure: BlockStructure, beta: float, starts, *, optimize_g: bool = True,
                     log_d_ref=None, pull=LOG_D_PULL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """D and G minimizing the sigma form at a fixed ``beta``, per frequency.

    Parameters
    ----------
    M_omega : ndarray, shape (n_z, n_w, F)
    structure : BlockStructure
    beta : float
        Positive level (the current mixed mu peak).
    starts : sequence of (d, g), each shaped (n_blocks, F)
        Start points; at each frequency the one with the smaller sigma starts the descent.
    optimize_g : bool
        False: G stays at the start's (D alone is optimized; used after the G fit).
    log_d_ref : ndarray (n_blocks,), optional
        ``c``: add ``pull * sum_j (log d_j - c_j)^2`` to the objective (``c`` of the last block
        0).  Where the bound hardly depends on a block's d (a mass uncertainty near DC, whose channel
        vanishes there) the minimizing d runs off by ten decades without changing sigma, and fits
        that follow it make the K step unsolvable (see synthesis/dk.py).  The pull keeps such d near
        ``c`` and costs sigma little where it does depend on d (there the gradient of log sigma^2,
        about 2, outweighs the pull's until d is nearly optimal).  D-K clips its data to 3 decades
        around the peak instead; with the peak at DC (the ball, iteration 4) that clip raises the
        sigma form to 5e4 at high frequency.
    pull : float or ndarray (F,)
        Weight of that term, per frequency.

    Returns
    -------
    d, g : ndarray, shape (n_blocks, F)
        Last block d = 1; g zero on complex blocks.
    sigma : ndarray, shape (F,)
        The sigma form at (d, g), exact.
    """
    lay = Layout(structure)
    M = np.moveaxis(np.asarray(M_omega, dtype=complex), -1, 0) / beta
    nb = lay.nb
    c = None if log_d_ref is None else np.asarray(log_d_ref, float)[None, :]
    lam = np.broadcast_to(np.asarray(pull, float), (M.shape[0],))

    def fun(idx, q, t):
        f, grad, ex = _sigma_objective(M[idx], lay, q, t)
        if c is not None:
            dev = q[:, :nb] - c
            penalty = lam[idx] * np.sum(dev**2, axis=1)
            f, ex = f + penalty, ex + penalty
            grad[:, :nb] += 2.0 * lam[idx][:, None] * dev
        return f, grad, ex

    cands = []
    for d0, g0 in starts:
        x0 = np.log(np.asarray(d0, float)).T
        x0 = x0 - x0[:, -1:]
        q0 = np.concatenate([x0, np.arcsinh(np.asarray(g0, float)).T * lay.is_real], axis=1)
        cands.append((q0, fun(np.arange(M.shape[0]), q0, 1.0)[2]))
    q0 = cands[0][0].copy()
    best = cands[0][1].copy()
    for q, val in cands[1:]:
        better = val < best
        q0[better], best[better] = q[better], val[better]
    free = np.concatenate([np.arange(nb) < nb - 1, lay.is_real & optimize_g])
    q = warm_started_descent(fun, q0, free, _TOL, _MAX_ITER)
    value = fun(np.arange(M.shape[0]), q, 1.0)[2]
    keep = value > best  # the descent keeps the best point it sees; the start can still be better
    q[keep] = q0[keep]
    x = q[:, :nb]
    d = np.exp(x - x[:, -1:]).T
    g = (np.sinh(np.clip(q[:, nb:], -_ASINH_G_BOUND, _ASINH_G_BOUND)) * lay.is_real).T
    return d, g, np.sqrt(np.exp(_sigma_objective(M, lay, q, 1.0)[2]))


# --------------------------------------------------------------------------- scaled plant
def _g_system(g_systems, structure: BlockStructure, n_u: int) -> ct.StateSpace:
    """``[w'; u] -> [P w'; u; Q w']`` with ``P = diag(p_j I)``, ``Q = diag(q_j I)`` (n_z x n_w) on the real blocks.

    ``g_systems[j]`` is the one-input ``[p; q]`` system of block j, or None (``p = 1``, ``q = 0``).
    Each repeated channel of a block gets its own copy of the states.
    """
    zs, ws = structure.z_slices(), structure.w_slices()
    n_w, n_z = structure.n_w, structure.n_z
    n_in, n_out = n_w + n_u, n_w + n_u + n_z
    A_parts, B_parts, C_parts = [], [], []
    D = np.zeros((n_out, n_in))
    D[: n_w + n_u, : n_w + n_u] = np.eye(n_w + n_u)
    for j, blk in enumerate(structure.blocks):
        gs = g_systems[j] if j < len(g_systems) else None
        if gs is None:
            continue
        Ag, Bg, Cg, Dg = abcd(gs)
        for i in range(blk.n_w):  # delta I_r: one copy of [p; q] per channel
            wi, zi = ws[j].start + i, zs[j].start + i
            b = np.zeros((Ag.shape[0], n_in))
            b[:, wi] = Bg[:, 0]
            c = np.zeros((n_out, Ag.shape[0]))
            c[wi, :] = Cg[0]  # p w'_i into the w channel
            c[n_w + n_u + zi, :] = Cg[1]  # q w'_i added to z'
            D[wi, wi] = Dg[0, 0]
            D[n_w + n_u + zi, wi] = Dg[1, 0]
            A_parts.append(Ag)
            B_parts.append(b)
            C_parts.append(c)
    n = sum(a.shape[0] for a in A_parts)
    A = np.zeros((n, n))
    k = 0
    for a in A_parts:
        A[k:k + a.shape[0], k:k + a.shape[0]] = a
        k += a.shape[0]
    B = np.vstack(B_parts) if B_parts else np.zeros((0, n_in))
    C = np.hstack(C_parts) if C_parts else np.zeros((n_out, 0))
    return state_space(A, B, C, D)


def scaled_plant(P: ct.StateSpace, structure: BlockStructure, n_y: int, n_u: int, beta: float,
                 d_systems, g_systems) -> ct.StateSpace:
    """The D-G-K K-step plant: ``P11 -> D P11 D^-1 P / beta + Q``, ``P12 -> D P12 / beta``, ``P21 -> P21 D^-1 P``.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs [w; u], outputs [z; y], uncertainty channels in block order.
    structure : BlockStructure
    n_y, n_u : int
    beta : float
        Positive level the uncertainty channels are divided by.
    d_systems : sequence of (D_j, D_j^-1) pairs
        Stable SISO systems per block but the last (which gets 1); ``D_j^-1`` must be the inverse.
    g_systems : sequence of control.StateSpace or None
        Per block: the one-input ``[p; q]`` system of a real block (:mod:`maglev_cli.synthesis.musyn.gscale`), or None.

    Returns
    -------
    control.StateSpace
        The K-step plant, inputs ``[w'; u]``, outputs ``[z'; y]``.

    Raises
    ------
    SynthesisError
        Wrong number of D scalings, a G scaling on a complex block, or ``beta <= 0``.
    """
    nb = len(structure.blocks)
    if len(d_systems) != nb - 1:
        raise SynthesisError(f"D-G-K plant: {len(d_systems)} D scalings for {nb} blocks (give n_blocks - 1)")
    for j, gs in enumerate(g_systems):
        if gs is not None and not structure.blocks[j].is_real:
            raise SynthesisError(f"D-G-K plant: block {structure.blocks[j].name!r} is complex and cannot have a G scaling")
    if not beta > 0:
        raise SynthesisError(f"D-G-K plant: beta must be positive, got {beta}")
    fits = [SimpleNamespace(system=dj, inverse=dj_inv) for dj, dj_inv in d_systems]
    Ps = d_scaled_plant(P, scaling_systems(fits, structure), n_y, n_u)  # diag(D, I) P diag(D^-1, I)
    n_z = structure.n_z
    # [w~; u; q] -> [z'; y]: z' = D z / beta + q (the diagonal P commutes with D^-1, so w~ = P w' enters Ps)
    A, B, C, Dm = abcd(Ps)
    out = np.r_[np.full(n_z, 1.0 / beta), np.ones(n_y)]
    add_q = np.vstack([np.eye(n_z), np.zeros((n_y, n_z))])
    outer = state_space(A, np.hstack([B, np.zeros((A.shape[0], n_z))]), out[:, None] * C,
                        np.hstack([out[:, None] * Dm, add_q]))
    return outer * _g_system(list(g_systems), structure, n_u)


# --------------------------------------------------------------------------- the K step: smallest beta
def min_beta(plant_at: Callable[[float], ct.StateSpace], n_y: int, n_u: int, beta_start: float, *,
             tolerance: float = 1e-3, max_steps: int = 40):
    """Smallest beta for which the K-step plant ``plant_at(beta)`` admits ``||F_l(P_beta, K)|| <= 1``.

    The D-G-K K step is not homogeneous in gamma (Q does not scale with the rest), so instead of
    minimizing gamma at a fixed beta we bisect on beta with a unit-gamma feasibility test, as
    Young (1996) does: a verified controller at beta certifies mixed mu <= beta (module docstring).

    Parameters
    ----------
    plant_at : callable
        ``plant_at(beta) -> control.StateSpace``, the K-step plant at level beta
        (e.g. :meth:`DGKStep.plant_at`).
    n_y, n_u : int
        Number of measurements and controls of that plant.
    beta_start : float
        First level tried (doubled up to 64 times it until feasible).
    tolerance : float
        Relative width of the final bracket.
    max_steps : int
        Bound on H-infinity solves.

    Returns
    -------
    beta : float
        Upper end of the final bracket (feasible), relative width ``tolerance``.
    result : HinfResult
        The verified controller at that beta.
    steps : int
        H-infinity solves used.

    Raises
    ------
    SynthesisError
        No feasible beta up to 64 beta_start, or the bisection did not converge in ``max_steps``.
    """
    steps = 0

    def feasible(b):
        nonlocal steps
        steps += 1
        try:
            return hinf_synthesis(plant_at(b), n_y, n_u, 1.0, check=False)
        except SynthesisError:
            return None

    hi, res = beta_start, feasible(beta_start)
    while res is None and hi < 64 * beta_start and steps < max_steps:
        hi *= 2.0
        res = feasible(hi)
    if res is None:
        raise SynthesisError(f"no controller reaches gamma 1 on the D-G-K plant for beta up to {hi:.4g}")
    lo = hi / 2.0
    while steps < max_steps:
        r = feasible(lo)
        if r is None:
            break
        hi, res, lo = lo, r, lo / 2.0
        if lo < 1e-6 * beta_start:  # mu below 1e-6 beta_start: take it
            return hi, res, steps
    while hi / lo - 1.0 > tolerance and steps < max_steps:
        mid = float(np.sqrt(lo * hi))
        r = feasible(mid)
        if r is None:
            lo = mid
        else:
            hi, res = mid, r
    if hi / lo - 1.0 > tolerance:
        raise SynthesisError(f"D-G-K beta bisection did not converge in {max_steps} steps ([{lo:.5g}, {hi:.5g}])")
    return hi, res, steps


def dgk_k_step(step: "DGKStep", *, margin: float = 0.01, tolerance: float = 1e-3, max_steps: int = 40):
    """K step of a D-G-K iteration: the controller at ``(1 + margin) beta_min`` with gamma 1.

    Designing with slack above the smallest beta (as D-K designs at ``(1 + margin) gamma_opt``) gives
    a well-conditioned central controller; if that fails numerically, the bisection's verified
    controller is kept.  When no beta is feasible with the step's D fits (wide fits can make the
    scaled problem numerically unsolvable), first-order and then constant D fits of the same data
    are tried.

    Parameters
    ----------
    step : DGKStep
        The fitted scalings of this step.
    margin : float
        Relative slack above the smallest feasible beta for the design.
    tolerance : float
        Relative width of the beta bisection (:func:`min_beta`).
    max_steps : int
        Bound on H-infinity solves of the bisection.

    Returns
    -------
    result : HinfResult
    beta : float
        The level designed at: mixed mu of the new loop <= beta (up to the H-infinity verification tolerance).
    beta_min : float
    step : DGKStep
        The step actually used (its D orders may be lower than the given one's).
    notes : list of str
    """
    n_y, n_u = step.gp.n_y, step.gp.n_u
    notes, tried = [], []
    n = len(step.d_orders)
    for orders in (None, [1] * n, [0] * n):
        if orders is not None:
            if all(o <= orders[0] for o in step.d_orders) or orders in tried:
                continue
            step = refit_d(step, orders)
        tried.append(list(step.d_orders))
        try:
            beta_min, res, _ = min_beta(step.plant_at, n_y, n_u, step.beta, tolerance=tolerance, max_steps=max_steps)
            break
        except SynthesisError as exc:
            notes.append(f"D orders {list(step.d_orders)}: {exc}")
    else:
        raise SynthesisError("; ".join(notes))
    beta_design = beta_min * (1.0 + margin)
    try:
        return hinf_synthesis(step.plant_at(beta_design), n_y, n_u, 1.0, check=False), beta_design, beta_min, step, notes
    except SynthesisError as exc:
        notes.append(f"design at beta {beta_design:.5g} failed ({exc}); kept the bisection's controller")
        return res, beta_min, beta_min, step, notes


# --------------------------------------------------------------------------- the step
@dataclass(frozen=True)
class DGKStep:
    """Fitted scalings of one D-G-K step and what went into them.

    Attributes
    ----------
    gp : GeneralizedPlant
    d_systems : tuple of (D_j, D_j^-1)
        Per block but the last.
    g_systems : tuple
        Per block: the ``[p; q]`` system of a real block, None elsewhere.
    beta : float
        The previous controller's mixed mu peak (the level the data are taken at).
    omega : ndarray
    d, g : ndarray, shape (n_blocks, F)
        Scaling data at beta for the previous controller (g: the realized g_fit on real blocks;
        d: optimized at that G, pulled towards its value at the peak).
    sigma : ndarray
        The sigma form at (d, g) for the previous controller (the fit weight).
    sigma_fitted : ndarray
        ``sigma_max(F_l(P_beta, K_prev))`` on the grid, with the fitted systems.
    d_orders, g_orders : tuple of int
        Per block but the last: order of D_j; states of the [p; q] system (0 on complex blocks).
    g_fits : tuple
        GScaleFitResult per block but the last (None on complex blocks).
    K : control.StateSpace
        The previous controller.
    """

    gp: GeneralizedPlant
    d_systems: tuple
    g_systems: tuple
    beta: float
    omega: np.ndarray
    d: np.ndarray
    g: np.ndarray
    sigma: np.ndarray
    sigma_fitted: np.ndarray
    d_orders: tuple
    g_orders: tuple
    g_fits: tuple
    K: ct.StateSpace  # the previous controller

    def plant_at(self, beta: float) -> ct.StateSpace:
        """The K-step plant :func:`scaled_plant` with these fits at level ``beta``.

        Parameters
        ----------
        beta : float
            Positive level.

        Returns
        -------
        control.StateSpace
            The K-step plant, inputs ``[w'; u]``, outputs ``[z'; y]``.
        """
        gp = self.gp
        return scaled_plant(gp.system, gp.structure, gp.n_y, gp.n_u, beta, self.d_systems, self.g_systems)

    @property
    def d_order(self) -> tuple[int, ...]:
        """D order per block, 0 for the last (as IterationResult.d_order)."""
        return tuple(self.d_orders) + (0,)

    def summary(self) -> str:
        """One line: beta, orders, fit errors, and the previous controller on the fitted plant.

        Returns
        -------
        str
        """
        err = [f"{f.weighted_angle_error_max:.3f}" for f in self.g_fits if f is not None]
        return (
            f"D-G-K data at beta {self.beta:.4f}: G orders {list(self.g_orders)} (max weighted angle error "
            f"{', '.join(err)} rad), D orders {list(self.d_orders)}; previous K on the fitted plant: "
            f"peak {np.max(self.sigma_fitted):.4f} (data {np.max(self.sigma):.4f})"
        )

    def dscales_record(self) -> DScalesRecord:
        """The scalings of this step as stored in ``iterations/<k>/dscales`` (as D-K's, with the realized G).

        Returns
        -------
        DScalesRecord
            D data (normalized by the last block's) and ``|D_j(j omega)|`` of the fits, the realized G.
        """
        data = np.asarray(self.d, dtype=float)
        data = data / data[-1:]
        fit = np.array([np.abs(frequency_response(dj, self.omega)).reshape(-1) for dj, _ in self.d_systems]
                       + [np.ones_like(self.omega)])
        return DScalesRecord(np.asarray(self.omega, dtype=float), data, fit, self.d_order,
                             np.asarray(self.g, dtype=float), tuple(self.g_orders) + (0,))


def refit_d(step: DGKStep, orders) -> DGKStep:
    """The same step with the D data fitted at other orders (list per block but the last, or "auto").

    Parameters
    ----------
    step : DGKStep
        The step whose D data (``step.d``, weighted by ``step.sigma``) are refitted.
    orders : "auto" or list of int
        D order per block but the last (see :func:`dgk_step`).

    Returns
    -------
    DGKStep
        The step with new ``d_systems``, ``d_orders`` and ``sigma_fitted``.
    """
    fits = fit_dscalings(step.omega, list(step.d), orders, weight=step.sigma, max_order=D_AUTO_MAX_ORDER).fits[:-1]
    new = dataclasses.replace(step, d_systems=tuple((f.system, f.inverse) for f in fits),
                              d_orders=tuple(f.order for f in fits))
    return dataclasses.replace(new, sigma_fitted=_sigma_fitted(new, step.K))


def _sigma_fitted(step: DGKStep, K) -> np.ndarray:
    gp, st = step.gp, step.gp.structure
    H = frequency_response(lower_lft(step.plant_at(step.beta), K, gp.n_y, gp.n_u), step.omega)[: st.n_z, : st.n_w]
    out = sigma_max(H)
    if not np.all(np.isfinite(out)):
        raise SynthesisError("D-G-K: the fitted K-step plant has a non-finite response on the grid; use scalings: d")
    return out


def _g_fit_or_lower(omega, g, order: int, weight):
    """The G fit at ``order``, else at the next lower even order that passes its checks (0 always does)."""
    for k in range(order, -1, -2):
        try:
            return fit_gscaling(omega, g, k, weight=weight)
        except MaglevError:
            if k == 0:
                raise
    raise SynthesisError("G-scaling fit: no order passed its checks")  # not reached: order 0 has no states


def dgk_step(gp: GeneralizedPlant, K: ct.StateSpace, v: VerificationResult, orders, *,
             g_order: int | str = G_ORDER) -> DGKStep:
    """Fit the D-G-K scalings from the previous controller ``K`` and its verification ``v``.

    Parameters
    ----------
    gp : GeneralizedPlant
        With a block structure containing real blocks.
    K : control.StateSpace
        Previous controller.
    v : VerificationResult
        Its mixed-mu analysis (with ``mixed_d_scales`` and ``g_scales``).
    orders : "auto" or list of int
        D order per block but the last; "auto": the lowest order up to D_AUTO_MAX_ORDER with a small
        weighted log error (dscale.fit_dscalings).  D-K's automatic choice by the next K step's gamma
        is not used: with the G states SB10FD takes 0.1 to 0.7 s per solve on the ball (0.03 s
        without), and a choice by the next smallest beta (about 10 solves per candidate, 20
        candidates) cost 12 s per iteration.
    g_order : int or "auto"
        States of each real block's [p; q]; "auto": the lowest of G_ORDERS meeting gscale's
        angle-error targets.

    Returns
    -------
    DGKStep
        The fitted D and G systems with the data they were fitted to.

    Raises
    ------
    SynthesisError
        No real blocks or no mixed scalings, or a fit that fails its checks (stability, realization).
    """
    st = gp.structure
    if st is None or not any(b.is_real for b in st.blocks):
        raise SynthesisError("D-G-K needs real blocks (scalings: dg); use scalings: d for complex structures")
    if v.g_scales is None or v.mixed_d_scales is None:
        raise SynthesisError("D-G-K: the verification has no mixed-bound scalings (mixed_d_scales, g_scales)")
    if not v.closed_loop_stable or not np.isfinite(v.mu_peak) or v.mu_peak <= 0:
        raise SynthesisError(f"D-G-K: the previous loop has no finite positive mu peak ({v.mu_peak}) to scale by")
    beta = float(v.mu_peak)
    omega = v.omega
    M = frequency_response(lower_lft(gp.system, K, gp.n_y, gp.n_u), omega)[: st.n_z, : st.n_w]
    # the mixed bound's G is normalized by its own level mu(omega); at beta the same LMI holds with g mu / beta
    g_beta = np.clip(v.g_scales * np.maximum(v.mu_upper, 0.0)[None, :] / beta, -G_START_MAX, G_START_MAX)
    starts = [(v.d_scales, np.zeros_like(v.g_scales)), (v.mixed_d_scales, g_beta)]
    peak_d = v.mixed_d_scales[:, v.peak_index]
    ref = np.log(peak_d / peak_d[-1])
    d, g, sigma = scalings_at_beta(M, st, beta, starts, log_d_ref=ref)
    # Where the previous loop has slack (sigma well below 1) pull harder: those d need not follow the
    # optimum, and an optimum far below the rest (the coil channel carries u directly: its d at high
    # frequency is the K step's D12) makes the scaled problem numerically unsolvable.
    pull = LOG_D_PULL + LOG_D_PULL_SLACK * (1.0 - np.minimum(sigma, 1.0)) ** 2
    d, g, sigma = scalings_at_beta(M, st, beta, [(d, g)], log_d_ref=ref, pull=pull)
    g = np.clip(g, -G_MAX, G_MAX)
    g_fits = []
    for j, blk in enumerate(st.blocks):
        if not blk.is_real:
            g_fits.append(None)
        elif g_order == "auto":
            g_fits.append(fit_gscaling_auto(omega, g[j], weight=sigma, orders=G_ORDERS))
        else:
            g_fits.append(_g_fit_or_lower(omega, g[j], int(g_order), sigma))
    g_fit = np.array([f.g_fit if f is not None else np.zeros_like(omega) for f in g_fits])
    # D for the G actually realized, then fitted per block as in D-K
    d, _, sigma = scalings_at_beta(M, st, beta, [(d, g_fit)], optimize_g=False, log_d_ref=ref, pull=pull)
    step = DGKStep(gp, (), tuple(f.system if f is not None else None for f in g_fits), beta, omega, d, g_fit,
                   sigma, np.zeros(0), (), tuple(f.order if f is not None else 0 for f in g_fits[:-1]),
                   tuple(g_fits[:-1]), K)
    return refit_d(step, orders)
