"""mu-synthesis by D-K iteration (complex D scalings).

Iteration k (Balas et al., mu-Analysis and Synthesis Toolbox; the beam paper, section 5.2):

1. K step: H-infinity synthesis on the D-scaled plant
   ``P_k = diag(D_z, I) P diag(D_w^-1, I)`` (``D = I`` at k = 1, where the spec
   may fix gamma, as the paper does with gamma_1 = 1.3).
2. Analysis: mu upper and lower bounds of ``F_l(P, K_k)`` with the *unscaled*
   plant, on a refined grid; this is the number that counts.
3. D step: the upper bound's frequency-wise scalings ``d_j(omega)`` fitted by
   stable minimum-phase rational functions (:mod:`maglev_cli.synthesis.musyn.dscale`),
   weighted by the upper bound so the fit is best where mu is large.

With ``scalings: dg`` (D-G-K, for structures with real blocks) steps 1 and 3 use the mixed bound's D
and G scalings instead (:mod:`maglev_cli.synthesis.musyn.dgk`: G fitted too, K step by bisection on the
level beta); a D-G-K step that fails falls back to the D-only step of that iteration, with the reason
in the messages.

The loop stops at ``max_iterations``, when mu reaches ``target_mu``, or when
an iteration does not improve the best mu peak by 0.1 %; the best
iteration's controller is the design's controller. A K step or D fit that
fails ends the loop with the last good iteration kept and the reason
recorded.
"""

from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace
from typing import Callable

import control as ct
import numpy as np
from scipy.optimize import minimize

from maglev_cli.synthesis.musyn.dscale import fit_dscalings, scaled_plant, scaling_systems
from maglev_cli.errors import MaglevError, SynthesisError
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.progress import Progress, quiet
from maglev_cli.results import DScalesRecord, IterationResult, VerificationResult
from maglev_cli.spec import DKIterationDesign
from maglev_cli.systems import abcd, frequency_response, lower_lft, sigma_max, state_space, static_gain
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.musyn.dgk import dgk_k_step, dgk_step

IMPROVEMENT = 1e-3  # relative mu improvement an iteration must bring to continue


def dk_iteration(
    gp: GeneralizedPlant,
    design: DKIterationDesign,
    verify: Callable[[ct.StateSpace], VerificationResult],
    progress: Progress = quiet,
) -> tuple[list[IterationResult], int, list[str]]:
    """Run the D-K loop.

    Parameters
    ----------
    gp : GeneralizedPlant
        With a block structure; the last block is normalized to D = 1.
    design : DKIterationDesign
        Spec settings (first gamma, D orders, stopping rules).
    verify : callable
        ``verify(K)`` returns the mu analysis of ``F_l(P, K)`` (with D scalings).
    progress : callable
        Receives one line per iteration.

    Returns
    -------
    iterations : list of IterationResult
    best : int
        Index into ``iterations`` of the lowest mu peak.
    messages : list of str
        Why the loop stopped, and any recoverable failure.
    """
    if gp.structure is None:
        raise SynthesisError("dk_iteration needs a block structure: add an 'uncertainty' list to the spec")
    n_blocks = len(gp.structure.blocks)
    orders = design.d_order
    if isinstance(orders, list) and len(orders) not in (n_blocks, n_blocks - 1):
        raise SynthesisError(
            f"d_order lists {len(orders)} orders for {n_blocks} blocks (give one per block, or n_blocks - 1)"
        )
    orders_arg = orders if isinstance(orders, (str, list)) else [int(orders)] * (n_blocks - 1)
    messages: list[str] = []
    iterations: list[IterationResult] = []
    def k_step(P, gamma_setting, check: bool = True):
        return hinf_synthesis(
            P, gp.n_y, gp.n_u, gamma_setting,
            gamma_margin=design.gamma_margin,
            gamma_tolerance=design.gamma_tolerance,
            max_bisection_steps=design.max_bisection_steps,
            check=check,
        )

    def d_step(v: VerificationResult, orders_now):
        cost = _next_gamma_cost(gp, design) if orders_now == "auto" else None
        data = _tamed_scalings(v)
        fit = fit_dscalings(v.omega, list(data), orders_now, weight=v.mu_upper, mu_cost=cost)
        P = scaled_plant(gp.system, scaling_systems(fit, gp.structure), gp.n_y, gp.n_u)
        orders_fit = tuple(int(o) for o in fit.orders)
        return P, orders_fit, _dscales_record(v.omega, data, fit.systems, orders_fit)

    constant = [0] * (n_blocks - 1)
    for k in range(1, design.max_iterations + 1):
        t0 = time.perf_counter()
        label = "D-K"
        d_order: tuple[int, ...] = tuple(0 for _ in range(n_blocks))
        if k == 1:
            P_1 = gp.system
            if design.initial_d is not None:
                if len(design.initial_d) != n_blocks - 1:
                    raise SynthesisError(
                        f"initial_d has {len(design.initial_d)} values; give one per uncertainty block but the last "
                        f"({n_blocks - 1})"
                    )
                P_1 = _constant_scaled_by(gp, design.initial_d)
            h = k_step(P_1, design.first_gamma)  # a failure here is the design's failure
        else:
            v_prev = iterations[-1].verification
            h, label = None, "D-K"
            if design.scalings == "dg":
                h, d_order, dscales = _dgk_k_step(gp, design, iterations[-1].controller, v_prev, orders_arg, k,
                                         messages, progress)
                label = "D-G-K" if h is not None else label
        if k == 1 or h is None:  # a D-G-K step that succeeded keeps its scalings record
            dscales = None
        if h is None:  # scalings "d", or the D-G-K step failed: the D-only step
            try:
                P_k, d_order, dscales = d_step(v_prev, orders_arg)
                # The assumptions were checked on P at k = 1. Stable, minimum-phase D scalings on the w and z
                # channels change neither stabilizability/detectability nor the rank and zero conditions,
                # but wide scalings make the numerical rank tests unreliable; the result is verified anyway.
                h = k_step(P_k, "optimal", check=False)
            except MaglevError as exc:
                # Wildly varying scalings (a poor previous controller, badly scaled channels) can give a fit or
                # a scaled plant the K step cannot use; the minimax constant scalings of the current loop always give one.
                if orders_arg == constant:
                    messages.append(f"iteration {k}: D-K step failed ({exc}); keeping iteration {best_index(iterations) + 1}")
                    break
                try:
                    P_k = _constant_scaled_plant(gp, iterations[-1].controller, v_prev.omega)
                    d_order, dscales = tuple(0 for _ in range(n_blocks)), None
                    h = k_step(P_k, "optimal", check=False)
                except MaglevError as exc2:
                    messages.append(
                        f"iteration {k}: D-K step failed with the fitted D ({exc}) and with constant D ({exc2}); "
                        f"keeping iteration {best_index(iterations) + 1}"
                    )
                    break
                messages.append(f"iteration {k}: dynamic D failed ({exc}); used constant D scalings")
                progress(f"  {messages[-1]}")
        v = verify(h.controller)
        it = IterationResult(k, h.gamma, h.controller, v, d_order, time.perf_counter() - t0, dscales)
        iterations.append(it)
        progress(
            f"  {label} {k}: gamma {h.gamma:.4f}  mu {v.mu_peak:.4f} (lower {v.mu_lower_peak:.4f}) "
            f"at {v.mu_peak_omega:.4g} rad/s  D orders {list(d_order)}  K order {h.controller.nstates}  "
            f"{it.time_s:.2f} s"
        )
        if not v.closed_loop_stable:
            messages.append(f"iteration {k}: closed loop with the unscaled plant is unstable")
        if design.target_mu and v.mu_peak <= design.target_mu:
            messages.append(f"stopped at iteration {k}: mu {v.mu_peak:.4f} reached target {design.target_mu}")
            break
        if k > 1:
            previous_best = iterations[best_index(iterations[:-1])].mu_peak
            if not v.mu_peak < previous_best * (1 - IMPROVEMENT):
                messages.append(
                    f"stopped at iteration {k}: mu {v.mu_peak:.4f} does not improve on {previous_best:.4f} "
                    f"by {IMPROVEMENT:.1%}"
                )
                break
        if k == design.max_iterations:
            messages.append(f"stopped at max_iterations = {k}")
            break
    return iterations, best_index(iterations), messages


DECADES_AROUND_PEAK = 3.0


def _dscales_record(omega, data, systems, orders) -> DScalesRecord:
    """The D step's data (normalized by the last block's, as the fit sees it) and ``|D_j(j omega)|`` of its fits."""
    data = np.asarray(data, dtype=float)
    data = data / data[-1:]
    fit = np.array([np.abs(frequency_response(D, omega)).reshape(-1) for D in systems])
    return DScalesRecord(np.asarray(omega, dtype=float), data, fit, tuple(orders))


def _tamed_scalings(v: VerificationResult) -> np.ndarray:
    """D data limited to DECADES_AROUND_PEAK decades around its value at the mu peak.

    Where a block hardly affects the bound (a mass uncertainty near DC, whose channel vanishes
    there) the optimal d runs off by ten decades without changing mu. A low-order fit that follows
    it puts poles next to the imaginary axis and zeros at 1e7 rad/s, and the scaled H-infinity
    problem has no solution. Clipping where the bound is insensitive costs little; the next
    iteration's analysis (with the unscaled plant) shows what it cost. On specs/ball.yaml this takes the
    second iteration from a failed K step to mixed mu 0.80 (first-order fits of every block: 1.43).
    """
    d = np.asarray(v.d_scales, dtype=float)
    peak = d[:, int(np.argmax(v.mu_upper))][:, None]
    span = 10.0**DECADES_AROUND_PEAK
    return np.clip(d, peak / span, peak * span)


def _constant_scaled_plant(gp: GeneralizedPlant, K: ct.StateSpace, omega: np.ndarray) -> ct.StateSpace:
    """P scaled by the constant D minimizing max over omega of sigma_max(D M(j omega) D^-1) for the current K.

    Convex in log d (a maximum of convex functions); minimized on a smooth
    log-sum-exp surrogate. The K step then reaches at most that value, since
    the current controller is feasible for it.
    """
    st = gp.structure
    M = frequency_response(lower_lft(gp.system, K, gp.n_y, gp.n_u), omega)[: st.n_z, : st.n_w]
    z_sl, w_sl = st.z_slices(), st.w_slices()
    nb = len(st.blocks)

    def peak(x: np.ndarray, t: float) -> float:
        dz = np.ones(st.n_z)
        dw = np.ones(st.n_w)
        for j in range(nb - 1):
            dz[z_sl[j]] = np.exp(x[j])
            dw[w_sl[j]] = np.exp(x[j])
        sig = sigma_max(dz[:, None, None] * M / dw[None, :, None])
        top = np.max(sig)
        return float(top if t == np.inf else top * np.exp(np.log(np.sum(np.exp(t * (sig / top - 1)))) / t))

    x = np.zeros(nb - 1)
    for t in (10.0, 100.0, 1000.0):  # sharpen the surrogate towards the true maximum
        x = minimize(lambda y: np.log(peak(y, t)), x, method="Nelder-Mead",
                     options={"maxiter": 400 * (nb - 1), "xatol": 1e-4, "fatol": 1e-8}).x
    return _constant_scaled_by(gp, np.exp(x))


def _constant_scaled_by(gp: GeneralizedPlant, d) -> ct.StateSpace:
    """``diag(D, I) P diag(D^-1, I)`` for constant d_j per block (the last block 1)."""
    fits = [static_gain(float(dj)) for dj in d] + [static_gain(1.0)]
    return scaled_plant(gp.system, scaling_systems(systems_as_fits(fits), gp.structure), gp.n_y, gp.n_u)


def _dgk_k_step(gp, design, K_prev, v_prev, orders, k, messages, progress):
    """The D-G-K K step (synthesis/dgk.py) with its scalings record; (None, (), None) with the reason in messages when it fails."""
    try:
        step = dgk_step(gp, K_prev, v_prev, orders)
        h, beta, beta_min, step, notes = dgk_k_step(step, margin=design.gamma_margin,
                                                     max_steps=design.max_bisection_steps)
    except (MaglevError, np.linalg.LinAlgError) as exc:  # a numerical failure of the step, not of the design
        messages.append(f"iteration {k}: D-G-K step failed ({exc}); used the D-only step")
        progress(f"  {messages[-1]}")
        return None, (), None
    # gamma 1 at beta certifies mixed mu <= beta for the new controller (see synthesis/dgk.py): the
    # iteration's "gamma" is that level beta, the counterpart of the scaled gamma of a D-K step
    h = dataclasses.replace(h, gamma=beta)
    extra = f" ({'; '.join(notes)})" if notes else ""
    messages.append(f"iteration {k}: {step.summary()}; K step at beta {beta:.4f} (smallest {beta_min:.4f}){extra}")
    return h, step.d_order, step.dscales_record()


def _next_gamma_cost(gp: GeneralizedPlant, design: DKIterationDesign):
    """``mu_cost`` for the automatic D order: the optimal gamma of the next K step with those fits.

    The scaled H-infinity norm bounds mu of the next iteration, so "the lowest
    order whose fit costs little mu" is the lowest order whose achievable
    gamma is within 1 % of the best order tried (dscale.MU_COST_TOLERANCE).
    One bisection per candidate order, at a coarser tolerance than the design.
    """

    def cost(systems) -> float:
        try:
            P = scaled_plant(gp.system, scaling_systems(systems_as_fits(systems), gp.structure), gp.n_y, gp.n_u)
            h = hinf_synthesis(
                P, gp.n_y, gp.n_u, "optimal", gamma_margin=0.0, gamma_tolerance=1e-3,
                max_bisection_steps=design.max_bisection_steps, check=False,
            )
        except MaglevError:
            return float("inf")
        return float(h.gamma_optimal)

    return cost


def systems_as_fits(systems):
    """Wrap plain D(s) systems as the (system, inverse) pairs scaling_systems expects.

    Parameters
    ----------
    systems : sequence of control.StateSpace
        Biproper SISO scalings ``D_j(s)``.

    Returns
    -------
    list of types.SimpleNamespace
        One object per system with attributes ``system`` (``D_j``) and ``inverse`` (``D_j^-1``).
    """
    return [SimpleNamespace(system=D, inverse=_inverse(D)) for D in systems]


def _inverse(D: ct.StateSpace) -> ct.StateSpace:
    """Inverse of a biproper SISO system: (A - B D^-1 C, B D^-1, -D^-1 C, D^-1)."""
    A, B, C, Dd = abcd(D)
    Di = np.linalg.inv(Dd)
    return state_space(A - B @ Di @ C, B @ Di, -Di @ C, Di)


def best_index(iterations: list[IterationResult]) -> int:
    """Index of the stable iteration with the lowest mu peak (first one if none is stable).

    Parameters
    ----------
    iterations : list of IterationResult
        The D-K iterations, in order.

    Returns
    -------
    int
        Index into ``iterations``.
    """
    peaks = [it.mu_peak if it.verification.closed_loop_stable else np.inf for it in iterations]
    return int(np.argmin(peaks))
