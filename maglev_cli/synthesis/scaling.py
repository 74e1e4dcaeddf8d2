"""Automatic constant channel scaling: badly scaled uncertainty and performance channels.

A generalized plant whose channels mix units (metres, volts, amperes) has gains that differ by
orders of magnitude between its uncertainty and performance channels. mu does not depend on a
constant scaling ``D = diag(d_j I)`` of the blocks (``D M D^-1`` has the same mu), but the
H-infinity problem does: with ``D = I`` the K step minimizes ``||F_l(P, K)||`` and is dominated by
the largest gain, e.g. the ball's metres-to-volts path (gamma 9e4 where a scaled problem has 2.7).

:func:`choose_channel_scaling` finds a constant block scaling from the closed loop itself:

1. K step at ``D = I``; its closed loop ``M = F_l(P, K)`` on a grid around its poles.
2. Detection: ``d`` = the constant block scaling minimizing ``max_omega sigma_max(D M D^-1)``
   (convex in ``log d``; block-wise Osborne balancing of the peak block gains as the start, then
   Nelder-Mead on a log-sum-exp surrogate sharpened towards the maximum, :func:`minimax_constant_d`).
   Channels are badly scaled when some ``d_j`` is more than a decade from 1 (:data:`BADLY_SCALED`).
3. Then (or always, with ``force``) the optimal gamma of ``diag(D, I) P diag(D^-1, I)`` is
   minimized over ``log d`` by Nelder-Mead from the better of that ``d`` and the identity, with a
   coarse bisection per evaluation (within :data:`SEARCH_DECADES` of that ``d``), and the K step runs on the best scaled plant when it lowers
   gamma by more than :data:`ROUND_IMPROVEMENT`.

The scaled problem solved is ``min_K ||D F_l(P, K) D^-1||_inf`` with ``D`` constant and block
diagonal (the last block, normally performance, at 1): for D-K iteration this is only the first K
step (mu is unchanged); for an H-infinity design it is a different, scaled performance objective
(``scale_channels: auto``). Written here because python-control and slycot have no constant-D
scaling step (MATLAB's ``musyn`` does its own, internally); the minimax is small (one variable
per block) and plain numpy/scipy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import control as ct
import numpy as np
from scipy.optimize import minimize

from maglev_cli.errors import MaglevError
from maglev_cli.systems import abcd, frequency_response, hinf_norm, lower_lft, poles_of, sigma_max, state_space
from maglev_cli.uncertainty import BlockStructure

BADLY_SCALED = 10.0
"""A block scaling outside [1/10, 10] (a decade from the identity) marks badly scaled channels."""
ROUND_IMPROVEMENT = 0.02
"""The scaled K step replaces the unscaled one only when it lowers gamma by more than 2 %."""
SEARCH_DECADES = 4.0
"""The gamma search stays within 4 decades of the minimax start, block by block.

On specs/ball.yaml the optimal gamma keeps falling as the coil block's d goes to 0 (0.96 at
d = 3e-10 against 2.7 at the published controller's 4.9e-6); the mu analysis of such a loop is then
loose (upper bound 3.8 where the scaled norm proves 0.97) and the D-K iterations after it fail. The
box keeps the first K step within the range the D step can follow (it contains the hand-tuned d).
Measured on the ball: 3 decades, first gamma 3.37 and second-iteration mu 0.96-1.11; 4 decades,
gamma 1.69 and mu 0.708; unbounded, gamma 0.96 and the loose bounds above.
"""
_D_RANGE = 1e12
"""Block scalings stay within [1e-12, 1e12] (a scaling beyond that is a disconnected channel)."""


@dataclass(frozen=True)
class ChannelScaling:
    """Outcome of :func:`choose_channel_scaling`.

    Attributes
    ----------
    d : numpy.ndarray
        Constant scaling per block (the last is 1); all ones when not applied.
    applied : bool
        Whether the K step ran on the scaled plant (``result`` is then that step's).
    badly_scaled : bool
        Whether the minimax scaling of the unscaled step's closed loop is more than
        :data:`BADLY_SCALED` from the identity for some block.
    norm_unscaled : float
        Closed-loop H-infinity norm of the K step at ``D = I`` (its gamma for an optimal step).
    norm_scaled : float
        Scaled closed-loop norm of the chosen step (equal to ``norm_unscaled`` when not applied).
    result : object
        The chosen K step's result (what ``k_step`` returned).
    rounds : list of tuple
        ``(d, scaled norm)`` of every rescaling round tried.
    notes : list of str
        What was tried and why it stopped.
    """

    d: np.ndarray
    applied: bool
    badly_scaled: bool
    norm_unscaled: float
    norm_scaled: float
    result: object
    rounds: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def summary(self, names=None) -> str:
        """One line: the scaling and the two norms.

        Parameters
        ----------
        names : sequence of str, optional
            Block names, for the scaling values.

        Returns
        -------
        str
            E.g. ``"channel scaling d = [Delta_i 4.9e-06, ...]: scaled norm 2.71 (unscaled K step 9.03e+04)"``.
        """
        labels = list(names) if names is not None else [f"block {j}" for j in range(self.d.size)]
        values = ", ".join(f"{n} {v:.3g}" for n, v in zip(labels[:-1], self.d[:-1]))
        if not self.applied:
            return f"channel scaling not applied (minimax d = [{values}]); norm {self.norm_unscaled:.4g}"
        return (f"channel scaling d = [{values}]: scaled norm {self.norm_scaled:.4g} "
                f"(unscaled K step {self.norm_unscaled:.4g})")


def constant_scaled(P: ct.StateSpace, structure: BlockStructure, d, n_y: int, n_u: int) -> ct.StateSpace:
    """``diag(D, I_y) P diag(D^-1, I_u)`` for constant ``D = diag(d_j I)`` over the blocks.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs ``[w; u]`` (the blocks' w first), outputs ``[z; y]``.
    structure : BlockStructure
        The blocks, in the order of w and z.
    d : array_like
        One positive scaling per block (or per block but the last, which is then 1).
    n_y, n_u : int
        Number of measurements and controls.

    Returns
    -------
    control.StateSpace
        The scaled plant (same states; rows of C, D and columns of B, D scaled).
    """
    dz, dw = _channel_vectors(structure, d)
    A, B, C, D = abcd(P)
    n_w, n_z = dw.size, dz.size
    left = np.concatenate([dz, np.ones(P.noutputs - n_z)])
    right = np.concatenate([1.0 / dw, np.ones(P.ninputs - n_w)])
    del n_y, n_u  # the sizes follow from the structure; kept in the signature for symmetry with dscale
    return state_space(A, B * right[None, :], left[:, None] * C, left[:, None] * D * right[None, :])


def _channel_vectors(structure: BlockStructure, d) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(d, dtype=float).ravel()
    nb = len(structure.blocks)
    if d.size == nb - 1:
        d = np.append(d, 1.0)
    if d.size != nb or not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise ValueError(f"constant scaling: need {nb} positive finite values (one per block), got {d.tolist()}")
    dz, dw = np.ones(structure.n_z), np.ones(structure.n_w)
    for j, (zs, ws) in enumerate(zip(structure.z_slices(), structure.w_slices())):
        dz[zs], dw[ws] = d[j], d[j]
    return dz, dw


def closed_loop_grid(M: ct.StateSpace, points_per_decade: int = 12, max_points: int = 240) -> np.ndarray:
    """A frequency grid covering a stable system's poles: a decade beyond the smallest and largest.

    Parameters
    ----------
    M : control.StateSpace
        The closed loop (or any system).
    points_per_decade : int
        Grid density.
    max_points : int
        Bound on the grid size (the density drops for very wide pole spreads).

    Returns
    -------
    numpy.ndarray
        Increasing positive frequencies (rad/s).
    """
    mags = np.abs(poles_of(M)) if M.nstates else np.array([1.0])
    mags = mags[np.isfinite(mags) & (mags > 0)]
    if mags.size == 0:
        mags = np.array([1.0])
    lo, hi = np.log10(mags.min()) - 1.0, np.log10(mags.max()) + 1.0
    n = int(min(max_points, max(20, np.ceil((hi - lo) * points_per_decade) + 1)))
    return np.logspace(lo, hi, n)


def block_gains(M_omega: np.ndarray, structure: BlockStructure) -> np.ndarray:
    """Peak over the grid of each block pair's gain, ``B[i, j] = max_omega ||M_{z_i w_j}(j omega)||_2``.

    Parameters
    ----------
    M_omega : numpy.ndarray, shape (n_z, n_w, F)
        Frequency response of the uncertainty and performance channels.
    structure : BlockStructure
        The blocks.

    Returns
    -------
    numpy.ndarray, shape (n_blocks, n_blocks)
    """
    zs, ws = structure.z_slices(), structure.w_slices()
    nb = len(structure.blocks)
    out = np.zeros((nb, nb))
    for i in range(nb):
        for j in range(nb):
            out[i, j] = float(np.max(sigma_max(M_omega[zs[i], ws[j], :]))) if M_omega.shape[2] else 0.0
    return out


def osborne_d(gains: np.ndarray, sweeps: int = 60) -> np.ndarray:
    """Block scalings balancing a nonnegative matrix of block gains (Osborne's iteration).

    Minimizes ``sum_{i != j} (d_i b_ij / d_j)^2`` coordinate-wise (``d_i^4 = C_i / R_i`` with the
    column and row sums of the others), the classic start for the minimax; blocks without coupling on
    one side keep their value. The last block is normalized to 1.

    Parameters
    ----------
    gains : numpy.ndarray, shape (n, n)
        Nonnegative block gains (:func:`block_gains`).
    sweeps : int
        Coordinate sweeps.

    Returns
    -------
    numpy.ndarray, shape (n,)
    """
    b2 = np.asarray(gains, dtype=float) ** 2
    n = b2.shape[0]
    b2 = b2 * (1.0 - np.eye(n))
    x = np.zeros(n)  # log d
    for _ in range(sweeps):
        x_old = x.copy()
        for i in range(n):
            e = np.exp(2.0 * x)
            row = float(np.sum(b2[i] / e))
            col = float(np.sum(b2[:, i] * e))
            if row > 0 and col > 0:
                x[i] = 0.25 * np.log(col / row)
        if np.max(np.abs(x - x_old)) < 1e-6:
            break
    x = np.clip(x - x[-1], -np.log(_D_RANGE), np.log(_D_RANGE))
    return np.exp(x)


def minimax_constant_d(M_omega: np.ndarray, structure: BlockStructure, start=None) -> tuple[np.ndarray, float]:
    """The constant block scaling minimizing ``max_omega sigma_max(D M(j omega) D^-1)`` on the grid.

    Convex in ``log d`` (a maximum of convex functions); minimized by Nelder-Mead on a log-sum-exp
    surrogate sharpened towards the maximum, from ``start`` or Osborne balancing of the block gains,
    with an initial simplex of half a decade (a start at the identity with scipy's default 2.5e-4
    simplex would not travel the decades a units mismatch needs).

    Parameters
    ----------
    M_omega : numpy.ndarray, shape (n_z, n_w, F)
        Frequency response of the channels of the structure.
    structure : BlockStructure
        The blocks; the last one's scaling is 1.
    start : array_like, optional
        Starting scaling (one per block).

    Returns
    -------
    d : numpy.ndarray, shape (n_blocks,)
        The scaling (last entry 1).
    peak : float
        ``max_omega sigma_max(D M D^-1)`` at ``d`` on the grid.
    """
    nb = len(structure.blocks)
    z_sl, w_sl = structure.z_slices(), structure.w_slices()
    if start is None:
        start = osborne_d(block_gains(M_omega, structure))
    start = np.asarray(start, dtype=float).ravel()
    x0 = np.log(start[: nb - 1] / start[nb - 1])
    bound = np.log(_D_RANGE)

    def scaled_sigma(x: np.ndarray) -> np.ndarray:
        dz, dw = np.ones(structure.n_z), np.ones(structure.n_w)
        for j in range(nb - 1):
            dz[z_sl[j]] = dw[w_sl[j]] = np.exp(np.clip(x[j], -bound, bound))
        return sigma_max(dz[:, None, None] * M_omega / dw[None, :, None])

    def surrogate(x: np.ndarray, t: float) -> float:
        sig = scaled_sigma(x)
        top = float(np.max(sig))
        if not np.isfinite(top) or top <= 0:
            return 0.0 if top == 0 else np.inf
        return float(np.log(top) + np.log(np.sum(np.exp(t * (sig / top - 1.0)))) / t)

    if nb > 1:
        x = x0
        for step, t in ((1.15, 10.0), (0.3, 100.0), (0.05, 1000.0)):  # simplex size, sharpness
            simplex = np.vstack([x] + [x + step * e for e in np.eye(nb - 1)])
            x = minimize(surrogate, x, args=(t,), method="Nelder-Mead",
                         options={"initial_simplex": simplex, "maxiter": 300 * (nb - 1),
                                  "xatol": 1e-4, "fatol": 1e-7}).x
        # the unsharpened surrogate can sit above the plain maximum at its own minimizer; keep the better
        if np.max(scaled_sigma(x0)) < np.max(scaled_sigma(x)):
            x = x0
    else:
        x = np.zeros(0)
    d = np.append(np.exp(np.clip(x, -bound, bound)), 1.0)
    return d, float(np.max(scaled_sigma(x)))


def detect_bad_scaling(P: ct.StateSpace, structure: BlockStructure, n_y: int, n_u: int,
                       K: ct.StateSpace) -> tuple[bool, np.ndarray, float, float]:
    """Whether a controller's closed loop shows badly scaled channels, and the numbers.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant ``[w; u] -> [z; y]``.
    structure : BlockStructure
        The blocks of w and z.
    n_y, n_u : int
        Number of measurements and controls.
    K : control.StateSpace
        The controller (``u = K y``).

    Returns
    -------
    badly : bool
        Some block's minimax constant scaling is more than :data:`BADLY_SCALED` from 1.
    d : numpy.ndarray
        The minimax constant scaling of ``F_l(P, K)`` (last block 1).
    peak_unscaled, peak_scaled : float
        ``max_omega sigma_max`` of ``F_l(P, K)`` and of ``D F_l(P, K) D^-1`` on the grid.
    """
    M = lower_lft(P, K, n_y, n_u)
    Mw = frequency_response(M, closed_loop_grid(M))[: structure.n_z, : structure.n_w]
    d, peak = minimax_constant_d(Mw, structure)
    badly = bool(np.any(np.abs(np.log10(d)) > np.log10(BADLY_SCALED)))
    return badly, d, float(np.max(sigma_max(Mw))), peak


def choose_channel_scaling(
    P: ct.StateSpace,
    structure: BlockStructure,
    n_y: int,
    n_u: int,
    k_step: Callable[[ct.StateSpace], object],
    gamma_of: Callable[[ct.StateSpace], float],
    *,
    first=None,
    force: bool = False,
    max_evaluations: int | None = None,
) -> ChannelScaling:
    """Constant block scaling minimizing the optimal gamma; the K step on the scaled plant when it helps.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant ``[w; u] -> [z; y]``.
    structure : BlockStructure
        The blocks of w and z.
    n_y, n_u : int
        Number of measurements and controls.
    k_step : callable
        ``k_step(P_scaled)`` returns a result with ``controller`` and ``closed_loop_norm`` (of the
        plant it was given), or raises :class:`~maglev_cli.errors.MaglevError`.
    gamma_of : callable
        ``gamma_of(P_scaled)``: the optimal gamma of the scaled problem (a coarse bisection is enough;
        ``inf`` or a :class:`~maglev_cli.errors.MaglevError` when there is none).
    first : object, optional
        The K step at ``D = I`` when already computed (``k_step(P)`` otherwise).
    force : bool
        Search even when the channels are not badly scaled (``scale_channels: auto``).
    max_evaluations : int, optional
        Bound on ``gamma_of`` calls (default ``15 (n_blocks - 1) + 15``).

    Returns
    -------
    ChannelScaling
        The chosen step (the unscaled one when scaling does not help) and what was tried.

    Raises
    ------
    MaglevError
        Only from the K step at ``D = I`` (a failure of a scaled step is recorded in ``notes``).

    Notes
    -----
    The minimax constant D of the unscaled step's closed loop detects the mismatch and is the start,
    but is not itself the answer: alternating "K optimal for D, D minimax for K" stalls at a saddle
    (on specs/ball.yaml at gamma 638, where the optimum over D is below 1). The search therefore
    minimizes ``log gamma_opt(D P D^-1)`` over ``log d`` directly (Nelder-Mead, a simplex of about a
    decade), which is what scaling by hand does: on the ball it reaches 0.96 in about 150 bisections
    at 1 % tolerance, against 2.70 for the published controller's D at its mu peak.
    """
    h0 = first if first is not None else k_step(P)
    nb = len(structure.blocks)
    norm0 = float(h0.closed_loop_norm)
    ones = np.ones(nb)
    if nb < 2:
        return ChannelScaling(ones, False, False, norm0, norm0, h0, [], [])
    badly, d_mm, _, _ = detect_bad_scaling(P, structure, n_y, n_u, h0.controller)
    notes: list[str] = []
    if not (badly or force):
        notes.append(f"channels not badly scaled: minimax constant d of the first closed loop within a decade of 1 "
                     f"(d = {np.array2string(d_mm, precision=3)})")
        return ChannelScaling(ones, False, False, norm0, norm0, h0, [], notes)
    tried: list = []
    bound = np.log(_D_RANGE)

    centre = np.log(d_mm[:-1])
    box = SEARCH_DECADES * np.log(10.0)

    def cost(x: np.ndarray) -> float:
        d = np.append(np.exp(np.clip(np.clip(x, centre - box, centre + box), -bound, bound)), 1.0)
        try:
            value = float(gamma_of(constant_scaled(P, structure, d, n_y, n_u)))
        except MaglevError:
            value = np.inf
        tried.append((d, value))
        return float(np.log(value)) if np.isfinite(value) and value > 0 else 1e3

    # each evaluation is a bisection (about 11 SB10FD calls at 2 % on the ball): on the ball 60 evaluations
    # reach first gamma 1.71, 100 reach 1.69, 40 only 3.54; 15 per free d (75 on the ball) is the compromise
    budget = int(max_evaluations or 15 * (nb - 1) + 15)
    starts = [centre, np.clip(np.zeros(nb - 1), centre - box, centre + box)]
    x0 = min(starts, key=cost)  # the minimax start or the identity, whichever is better
    simplex = np.vstack([x0] + [x0 + 2.0 * e for e in np.eye(nb - 1)])
    res = minimize(cost, x0, method="Nelder-Mead",
                   options={"initial_simplex": simplex, "maxfev": max(budget - 2, nb), "xatol": 0.05, "fatol": 2e-3})
    d_best, g_best = min(tried, key=lambda t: t[1])
    notes.append(f"{len(tried)} gamma evaluations over constant d (Nelder-Mead {'converged' if res.success else 'stopped'}); "
                 f"best optimal gamma {g_best:.4g} (unscaled K step {norm0:.4g})")
    if not (np.isfinite(g_best) and g_best < norm0 * (1.0 - ROUND_IMPROVEMENT)):
        notes.append("scaling does not lower the optimal gamma: the unscaled K step is kept")
        return ChannelScaling(ones, False, badly, norm0, norm0, h0, tried, notes)
    try:
        h = k_step(constant_scaled(P, structure, d_best, n_y, n_u))
    except MaglevError as exc:
        notes.append(f"K step with d = {np.array2string(d_best, precision=3)} failed ({exc}); the unscaled one is kept")
        return ChannelScaling(ones, False, badly, norm0, norm0, h0, tried, notes)
    return ChannelScaling(d_best, True, badly, norm0, float(h.closed_loop_norm), h, tried, notes)


def hinf_channel_scaling(P, structure, n_y: int, n_u: int, first, mode: str, *, k_step, gamma_of, names=None):
    """``scale_channels`` of an H-infinity design: the scaled problem (``auto``) or a warning (``none``).

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant ``[w; u] -> [z; y]``.
    structure : BlockStructure or None
        The blocks (without one, nothing is scaled or detected).
    n_y, n_u : int
        Number of measurements and controls.
    first : object
        The unscaled design's result (``controller``, ``gamma``, ``closed_loop_norm``).
    mode : {"auto", "none"}
        The spec's ``scale_channels``.
    k_step, gamma_of : callable
        As for :func:`choose_channel_scaling` (the design's K step; a coarse optimal gamma).
    names : sequence of str, optional
        Block names, for the messages.

    Returns
    -------
    result : object
        The design's result: the scaled problem's with ``auto`` when it lowers gamma, else ``first``.
    attrs : dict
        ``scale_channels``, and with a scaling ``channel_scaling_d`` (per block), ``gamma_unscaled``
        (the unscaled design's gamma) and ``closed_loop_norm_unscaled`` (the chosen controller's
        unscaled closed-loop norm).
    messages : list of str
        The warning or what the scaling did.
    """
    attrs: dict = {"scale_channels": mode}
    if structure is None or len(structure.blocks) < 2:
        if mode == "auto":
            return first, attrs, ["scale_channels: auto needs an uncertainty structure with two or more blocks; "
                                  "the unscaled problem was solved"]
        return first, attrs, []
    labels = list(names) if names is not None else [f"block {j}" for j in range(len(structure.blocks))]
    if mode == "none":
        badly, d, peak, peak_scaled = detect_bad_scaling(P, structure, n_y, n_u, first.controller)
        if not badly:
            return first, attrs, []
        values = ", ".join(f"{n} {v:.3g}" for n, v in zip(labels[:-1], d[:-1]))
        return first, attrs, [
            f"warning: badly scaled channels: gamma {first.gamma:.4g} is dominated by the largest gain; the constant "
            f"block scaling d = [{values}] takes this controller's peak from {peak:.4g} to {peak_scaled:.4g}. "
            "scale_channels: auto solves the scaled problem min ||D F_l(P, K) D^-1|| instead (mu is unchanged by D)"
        ]
    sc = choose_channel_scaling(P, structure, n_y, n_u, k_step, gamma_of, first=first, force=True)
    msg = [f"scale_channels auto: {sc.summary(labels)}; {'; '.join(sc.notes)}"]
    if not sc.applied:
        return first, attrs, msg
    from_sys = lower_lft(P, sc.result.controller, n_y, n_u)
    norm_unscaled = float(hinf_norm(from_sys)[0])
    attrs.update(channel_scaling_d=np.asarray(sc.d, dtype=float), gamma_unscaled=float(first.gamma),
                 closed_loop_norm_unscaled=norm_unscaled)
    return sc.result, attrs, msg
