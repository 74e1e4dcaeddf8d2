"""mu-synthesis by D-K iteration (complex D scalings).

Iteration k (Balas et al., mu-Analysis and Synthesis Toolbox; the beam paper, section 5.2):

1. K step: H-infinity synthesis on the D-scaled plant
   ``P_k = diag(D_z, I) P diag(D_w^-1, I)``. At k = 1 ``D`` is constant: ``initial_d: auto`` (the
   default) keeps ``D = I`` unless the channels are badly scaled, and then takes the constant block
   scaling minimizing the optimal gamma (:mod:`maglev_cli.synthesis.scaling`); a list fixes it, null
   is ``D = I``. The spec may fix the first gamma, as the beam paper does with gamma_1 = 1.3.
2. Analysis: mu upper and lower bounds of ``F_l(P, K_k)`` with the *unscaled*
   plant, on a refined grid; this is the number that counts.
3. D step: the upper bound's frequency-wise scalings ``d_j(omega)`` fitted by
   stable minimum-phase rational functions (:mod:`maglev_cli.synthesis.musyn.dscale`),
   weighted by the upper bound so the fit is best where mu is large.

With ``scalings: dg`` (D-G-K, for structures with real blocks) steps 1 and 3 use the mixed bound's D
and G scalings instead (:mod:`maglev_cli.synthesis.musyn.dgk`: G fitted too, K step by bisection on the
level beta); a D-G-K step that fails falls back to the D-only step of that try, with the reason
in the messages.

``max_iterations`` is the number of tries. Each D step starts from the best iteration so far (the
base); a try that lowers the base's mu by IMPROVEMENT (0.01 %) is the new base, one within 1 % above it
has converged and ends the loop; a worse one is followed by the next variant from the same base (the
configured D orders, the automatic order, uniform orders 2 and 1, the minimax constant D; at most four).
The loop also stops at ``max_iterations``, at ``target_mu``, or when the variants of the base are used
up; the best iteration's controller is the design's controller, and every try is in the messages.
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
from maglev_cli.synthesis.scaling import choose_channel_scaling

# Relative mu improvement that makes an iteration the new base of the D steps (and not "converged"). 1e-4: on
# Skogestad & Postlethwaite's Table 8.2 plant the book's path gains 0.01-0.7 % per iteration after the third, and
# with 1e-3 our loop stopped at a 0.08 % step (1.0127 -> 1.0119) that the following tries continued.
IMPROVEMENT = 1e-4
STALL = 0.01  # a try within 1 % above the base (and not below it by IMPROVEMENT): converged, stop
CONSTANT = "constant"  # the D-step variant with the minimax constant D of the base's closed loop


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
        Receives one line per iteration and every message, once, when it happens.

    Returns
    -------
    iterations : list of IterationResult
        Every K step that produced a controller, in order (a try whose steps all failed adds none).
    best : int
        Index into ``iterations`` of the lowest mu peak.
    messages : list of str
        What was tried, why the loop stopped, and any recoverable failure.

    Notes
    -----
    ``max_iterations`` counts K steps (tries). Every D step starts from the *base*, the best
    iteration so far; an iteration that lowers the best mu by at least IMPROVEMENT becomes the base.
    A try within STALL (1 %) above the base has converged and ends the loop. A worse try is not the
    end: the next try starts from the same base with the next D-step variant (:func:`_variants`: the
    configured orders, ``auto``, uniform orders 2 and 1, the minimax constant D); the loop also stops
    when all variants of the base are used up, at ``target_mu``, or after ``max_iterations`` tries.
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
    orders_arg = orders_arg[: n_blocks - 1] if isinstance(orders_arg, list) else orders_arg
    messages: list[str] = []
    iterations: list[IterationResult] = []

    def note(text: str) -> None:
        messages.append(text)
        progress(f"  {text}")

    def k_step(P, gamma_setting, check: bool = True):
        return hinf_synthesis(
            P, gp.n_y, gp.n_u, gamma_setting,
            gamma_margin=design.gamma_margin,
            gamma_tolerance=design.gamma_tolerance,
            max_bisection_steps=design.max_bisection_steps,
            check=check,
        )

    def d_step(v: VerificationResult, orders_now, K_prev, attempt):
        cost = _next_gamma_cost(gp, design) if orders_now == "auto" else None
        data = _tamed_scalings(v)
        fit = fit_dscalings(v.omega, list(data), orders_now, weight=_fit_weight(v), mu_cost=cost)
        if orders_now != "auto":
            fit, text = _fit_no_worse_than_data(gp, K_prev, v.omega, data, fit, _fit_weight(v))
            if text:
                note(f"try {attempt}: {text}")
        P = scaled_plant(gp.system, scaling_systems(fit, gp.structure), gp.n_y, gp.n_u)
        orders_fit = tuple(int(o) for o in fit.orders)
        return P, orders_fit, _dscales_record(v.omega, data, fit.systems, orders_fit), fit, data

    def record(h, d_order, dscales, label, t0, extra=""):
        v = verify(h.controller)
        it = IterationResult(len(iterations) + 1, h.gamma, h.controller, v, d_order, time.perf_counter() - t0, dscales)
        iterations.append(it)
        progress(
            f"  {label} {it.k}{extra}: gamma {h.gamma:.4f}  mu {v.mu_peak:.4f} (lower {v.mu_lower_peak:.4f}) "
            f"at {v.mu_peak_omega:.4g} rad/s  D orders {list(d_order)}  K order {h.controller.nstates}  "
            f"{it.time_s:.2f} s"
        )
        if not v.closed_loop_stable:
            note(f"iteration {it.k}: closed loop with the unscaled plant is unstable")
        return it

    t0 = time.perf_counter()
    h = _first_k_step(gp, design, k_step, n_blocks, note)  # a failure here is the design's failure
    it = record(h, tuple(0 for _ in range(n_blocks)), None, "D-K", t0)
    base, used = 0, 0  # index of the base iteration, variants of it used so far
    orders_tried: set = set()  # (base, D orders) of the K steps made
    constant_done = False  # the constant-D step from this base made (it would give the same K again)
    variants = _variants(orders_arg, n_blocks)
    fits_used: dict = {}  # iteration index -> the dynamic D fit its K step used (the extrapolation's origin)
    stop = None
    if design.target_mu and it.mu_peak <= design.target_mu:
        stop = f"stopped at iteration 1: mu {it.mu_peak:.4f} reached target {design.target_mu}"
    attempt = 1  # tries made (K steps, or failed D steps)
    while attempt < design.max_iterations and not stop:
        if used >= len(variants):
            stop = (f"converged: no D-step variant improves iteration {base + 1} (mu {iterations[base].mu_peak:.4f}) "
                    f"by {IMPROVEMENT:.1%}; tried {', '.join(_variant_name(x) for x in variants)}")
            break
        variant = variants[used]
        used += 1
        attempt += 1
        t0 = time.perf_counter()
        base_it = iterations[base]
        v_prev, K_prev = base_it.verification, base_it.controller
        extra = f" (from {base + 1}, {_variant_name(variant)})" if (base != len(iterations) - 1 or used > 1) else ""
        h, label, d_order, dscales, fit = None, "D-K", tuple(0 for _ in range(n_blocks)), None, None
        if design.scalings == "dg" and variant != CONSTANT:
            h, d_order, dscales = _dgk_k_step(gp, design, K_prev, v_prev, variant, attempt, note)
            label = "D-G-K" if h is not None else label
            if h is not None and (base, tuple(d_order)) in orders_tried:  # the same fit as a try before
                note(f"try {attempt}: {_variant_name(variant)} chose D orders {list(d_order[:-1])} again; next variant")
                attempt -= 1
                continue
        if h is None and variant != CONSTANT:
            try:
                P_k, d_order, dscales, fit, data = d_step(v_prev, variant, K_prev, attempt)
                # The assumptions were checked on P at k = 1. Stable, minimum-phase D scalings on the w and z
                # channels change neither stabilizability/detectability nor the rank and zero conditions,
                # but wide scalings make the numerical rank tests unreliable; the result is verified anyway.
                h = k_step(P_k, "optimal", check=False)
                if P_k.nstates <= CANDIDATE_MAX_STATES:
                    h, fit, text = _best_candidate(gp, k_step, v_prev, data, fit, h, fits_used.get(base), variant)
                    if text:
                        d_order = tuple(int(o) for o in fit.orders)
                        dscales = _dscales_record(v_prev.omega, data, fit.systems, d_order)
                        note(f"try {attempt}: {text}")
            except MaglevError as exc:
                # Wildly varying scalings (a poor previous controller, badly scaled channels) can give a fit or
                # a scaled plant the K step cannot use; the minimax constant scalings of the base always give
                # one (once per base: the same constant D gives the same K step).
                if constant_done:
                    note(f"try {attempt}: dynamic D ({_variant_name(variant)}) failed ({_whole(exc)})")
                    continue
                variants = [x for x in variants[:used]] + [x for x in variants[used:] if x != CONSTANT]
                note(f"try {attempt}: dynamic D ({_variant_name(variant)}) failed ({_whole(exc)}); "
                     "using constant D scalings")
                h, d_order, dscales, fit = None, tuple(0 for _ in range(n_blocks)), None, None
            else:
                if (base, d_order) in orders_tried:  # e.g. the automatic order chose the configured one again
                    note(f"try {attempt}: {_variant_name(variant)} chose D orders {list(d_order[:-1])} again; "
                         "next variant")
                    attempt -= 1  # no K step made: not a try
                    continue
        if h is None:
            constant_done = True
            extra = f" (from {base + 1}, constant D)"
            try:
                h = k_step(_constant_scaled_plant(gp, K_prev, v_prev.omega), "optimal", check=False)
            except MaglevError as exc2:
                note(f"try {attempt}: the K step with constant D failed too ({_whole(exc2)})")
                continue
        orders_tried.add((base, tuple(d_order)))
        it = record(h, d_order, dscales, label, t0, extra)
        if fit is not None and label == "D-K" and any(d_order):
            fits_used[len(iterations) - 1] = fit
        base_mu = iterations[base].mu_peak
        if design.target_mu and it.mu_peak <= design.target_mu:
            stop = f"stopped at iteration {it.k}: mu {it.mu_peak:.4f} reached target {design.target_mu}"
        elif it.verification.closed_loop_stable and it.mu_peak < base_mu * (1 - IMPROVEMENT):
            base, used, constant_done = len(iterations) - 1, 0, False
            variants = _variants(orders_arg, n_blocks)
        elif it.verification.closed_loop_stable and it.mu_peak <= base_mu * (1 + STALL):
            # within a percent of the base: the iteration has converged (a worse step is tried again below)
            stop = (f"converged at iteration {it.k}: mu {it.mu_peak:.4f} within {STALL:.0%} of iteration "
                    f"{base + 1} ({base_mu:.4f})")
        else:
            note(f"iteration {it.k}: mu {it.mu_peak:.4f} does not improve on iteration {base + 1} "
                 f"({iterations[base].mu_peak:.4f}) by {IMPROVEMENT:.1%}; next try from iteration {base + 1}")
    best = best_index(iterations)
    if stop is None:
        stop = f"stopped at max_iterations = {design.max_iterations} tries"
    note(f"{stop}; keeping iteration {best + 1} (mu {iterations[best].mu_peak:.4f})")
    return iterations, best, messages


def _variants(orders, n_blocks: int) -> list:
    """The D-step variants tried from one base, in order: configured, then alternatives.

    The configured orders first, then the automatic order and the uniform orders 2 and 1 not yet listed,
    the minimax constant D last (it is also the fallback when a dynamic D gives no K step). Measured: a
    constant-D try after a worse step never helped (ball 1.04-1.10 and amb_axis 0.92-0.97 against bases of
    0.76 and 0.62), a second order helped once (ball 0.957 -> 0.823).
    """
    out = [orders]
    for alt in ("auto", [2] * (n_blocks - 1), [1] * (n_blocks - 1), CONSTANT):
        if alt not in out:
            out.append(alt)
    return out[:4]


def _variant_name(variant) -> str:
    if variant == CONSTANT:
        return "constant D"
    if variant == "auto":
        return "automatic D order"
    return f"D orders {list(variant)}"


def _whole(exc: BaseException) -> str:
    """The exception's text on one line (never cut: slycot's messages span several lines)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _first_k_step(gp: GeneralizedPlant, design: DKIterationDesign, k_step, n_blocks: int, note):
    """The first K step: D = I, the spec's constant ``initial_d``, or the automatic channel scaling."""
    init = design.initial_d
    if isinstance(init, list):
        if len(init) != n_blocks - 1:
            raise SynthesisError(
                f"initial_d has {len(init)} values; give one per uncertainty block but the last ({n_blocks - 1})"
            )
        return k_step(_constant_scaled_by(gp, init), design.first_gamma)
    h0 = k_step(gp.system, design.first_gamma)
    if init is None or n_blocks < 2:
        return h0
    gamma_of = _next_gamma_cost(gp, design, tolerance=2e-2)  # the search ranks d; the K step is at full tolerance
    sc = choose_channel_scaling(
        gp.system, gp.structure, gp.n_y, gp.n_u, lambda P: k_step(P, design.first_gamma, check=False),
        lambda P: gamma_of(systems=None, plant=P), first=h0,
    )
    names = [b.name for b in gp.structure.blocks]
    if sc.badly_scaled or sc.applied:
        note(f"initial_d auto: {sc.summary(names)}; {'; '.join(sc.notes)}")
    return sc.result


CANDIDATE_MAX_STATES = 30
"""Extra D-step candidates (each one more K step) only for scaled plants of at most this many states (the
distillation's order-5 candidates have 26; on specs/ball.yaml, 4 blocks, the orders 4 and 5 (38, 46) are skipped)."""
EXTRAPOLATION = (1.0, 2.0)
"""Steps beta of the extrapolated D data ``log d + beta (log d - log D_base)`` tried besides the data (beta 0)."""
AUTO_CANDIDATE_ORDERS = (3, 4, 5)
"""With ``d_order: auto``: uniform orders tried besides the block-wise choice (each with every beta)."""
CANDIDATE_ORDER_GAIN = 0.005
"""A candidate of higher total order than the fit of the data must lower gamma by 0.5 %. Measured on the
distillation: order 5 against the automatic [2, 3] at the second iteration gives 1.0308 against 1.0392 (0.8 %),
and the order-5 path continues to 0.998 where the order-3 one stalls at 1.011; the automatic order's own 1 %
(dscale.MU_COST_TOLERANCE) refused it."""
AUTO_CANDIDATE_MAX_BLOCKS = 2
"""The uniform-order candidates only for at most this many fitted blocks. Measured: on specs/amb_axis.yaml (3)
and specs/ball.yaml (4) they never won and cost 7-8 s CPU per design (+33-46 %); the block-wise automatic order
already searches each block's order there."""


def _best_candidate(gp: GeneralizedPlant, k_step, v: VerificationResult, data, fit, h, fit_base, variant):
    """The D step's candidate whose K step reaches the lowest gamma: (h, fit, note; note empty if the first won).

    The scaled H-infinity norm of the next K step bounds its mu, so among D fits the one with the lowest
    achievable gamma is the better D step; the fit of the data (``fit``, K step ``h``) is one candidate, so the
    choice is never worse than it by that bound. The others (measured on Skogestad & Postlethwaite's Table 8.2
    plant, issue 16; one K step each):

    - extrapolated data ``log d + beta (log d - log D_base)``, beta in EXTRAPOLATION, when the base iteration's
      K step used a dynamic fit ``D_base``: D-K is a coordinate descent whose D moves little per iteration
      (the near-optimal closed loop is flat, so the new optimal D sits close to the one it was designed with);
      continuing along the move took the distillation path from 1.0329 to 1.0236 after 3 iterations;
    - with ``d_order: auto`` and at most AUTO_CANDIDATE_MAX_BLOCKS fitted blocks, the uniform orders
      AUTO_CANDIDATE_ORDERS: the block-wise automatic order compares
      orders one block at a time, and a higher order than the fit error asks for often gives the lower gamma
      (orders 3, 4, 5 with beta 0, 1, 2: 1.0188 after 3 iterations and 0.9970 after 10, where the book's
      order-4 path has 1.0207 and 0.9976; with d_order 4, extrapolation only: 1.0237 and 1.0098).

    A candidate of higher total order than ``fit`` must lower gamma by CANDIDATE_ORDER_GAIN (0.5 %); one of equal
    or lower order wins on any decrease. A candidate whose fit or K step fails
    is skipped; only scaled plants up to CANDIDATE_MAX_STATES states are tried (each candidate costs a K step).
    With fixed orders only the extrapolated candidates are tried (the configured order is kept).

    Parameters
    ----------
    gp : GeneralizedPlant
        The unscaled plant and its block structure.
    k_step : callable
        ``k_step(P, "optimal", check=False)``: the design's K step.
    v : VerificationResult
        The base iteration's analysis (grid, mu bound, D data).
    data : numpy.ndarray, shape (n_blocks, F)
        The D data the fit ``fit`` was made from.
    fit : DScaleFitResult
        The D step's fit of the data; ``h`` its K step.
    h : HinfResult
        The K step with ``fit``.
    fit_base : DScaleFitResult or None
        The dynamic fit the base iteration's K step used (None: constant D, no extrapolation).
    variant : list or str
        The D-step variant (``"auto"`` adds the uniform-order candidates).

    Returns
    -------
    h : HinfResult
        The K step of the chosen candidate.
    fit : DScaleFitResult
        Its D fit.
    note : str
        Empty when the fit of the data won, else what won and by how much.
    """
    data = np.asarray(data, dtype=float)
    logd = np.log(data / data[-1:])
    n_fit = logd.shape[0] - 1
    betas = [0.0]
    if fit_base is not None:
        base_log = np.log(np.array([f.magnitude(v.omega) for f in fit_base.fits]))
        betas += list(EXTRAPOLATION)
    orders_list = [None]  # None: the orders of ``fit``
    if variant == "auto" and n_fit <= AUTO_CANDIDATE_MAX_BLOCKS:
        orders_list += [[k] * n_fit for k in AUTO_CANDIDATE_ORDERS]
    weight = _fit_weight(v)
    best = (h.gamma, h, fit, "")
    for beta in betas:
        for orders in orders_list:
            if beta == 0.0 and orders is None:
                continue  # the fit of the data: h itself
            trial_orders = orders if orders is not None else [int(o) for o in fit.orders[:-1]]
            if beta == 0.0 and tuple(trial_orders) == tuple(int(o) for o in fit.orders[:-1]):
                continue
            target = np.exp(logd + beta * (logd - base_log)) if beta else np.exp(logd)
            try:
                trial = fit_dscalings(v.omega, list(target), trial_orders, weight=weight)
                P = scaled_plant(gp.system, scaling_systems(trial, gp.structure), gp.n_y, gp.n_u)
                if P.nstates > CANDIDATE_MAX_STATES:
                    continue
                hk = k_step(P, "optimal", check=False)
            except MaglevError:
                continue
            # a higher order than the fit's must pay for itself (CANDIDATE_ORDER_GAIN)
            higher = sum(trial_orders) > sum(int(o) for o in fit.orders)
            if hk.gamma < best[0] and (not higher or hk.gamma < (1 - CANDIDATE_ORDER_GAIN) * h.gamma):
                best = (hk.gamma, hk, trial, f"beta {beta:g}, D orders {list(trial_orders)}")
    _, h_best, fit_best, what = best
    if not what:
        return h, fit, ""
    return h_best, fit_best, (f"D-step candidate {what} gives gamma {h_best.gamma:.4f} "
                              f"(the fit of the data: {h.gamma:.4f})")


FIT_SLACK = 0.02
"""A fit whose scaled peak with the previous controller is more than 2 % above the data's is refitted one order up."""
FIT_MAX_ORDER = 4


def _scaled_peak(M: np.ndarray, structure, mags: np.ndarray) -> float:
    """``max_omega sigma_max(D M D^-1)`` for per-block magnitudes ``mags`` (n_blocks, F) on the grid of ``M``."""
    dz, dw = np.ones((structure.n_z, M.shape[2])), np.ones((structure.n_w, M.shape[2]))
    for j, (zs, ws) in enumerate(zip(structure.z_slices(), structure.w_slices())):
        dz[zs], dw[ws] = mags[j], mags[j]
    return float(np.max(sigma_max(dz[:, None, :] * M / dw[None, :, :])))


def _fit_no_worse_than_data(gp: GeneralizedPlant, K: ct.StateSpace, omega, data, fit, weight):
    """The fit, or a higher-order one, whose scaled peak with ``K`` is not above the data's by FIT_SLACK.

    The D data make ``max sigma_max(D M D^-1)`` of the previous closed loop about its mu bound; a fit
    that misses the data near the peak makes the next K step's problem worse than the data promise
    (issue 16: never let a fit make the scaled problem worse than the data). Every block's order is
    raised by one (up to FIT_MAX_ORDER) while that happens; the fit with the lowest scaled peak is kept.
    """
    st = gp.structure
    M = frequency_response(lower_lft(gp.system, K, gp.n_y, gp.n_u), omega)[: st.n_z, : st.n_w]
    d = np.asarray(data, dtype=float)
    target = _scaled_peak(M, st, d / d[-1:])
    peak = _scaled_peak(M, st, np.array([f.magnitude(omega) for f in fit.fits]))
    if peak <= (1 + FIT_SLACK) * target:
        return fit, ""
    best, best_peak, first_peak = fit, peak, peak
    orders = [int(o) for o in fit.orders[:-1]]
    while min(orders) < FIT_MAX_ORDER and best_peak > (1 + FIT_SLACK) * target:
        orders = [min(o + 1, FIT_MAX_ORDER) for o in orders]
        try:
            trial = fit_dscalings(omega, list(data), orders, weight=weight)
        except MaglevError:
            break
        p = _scaled_peak(M, st, np.array([f.magnitude(omega) for f in trial.fits]))
        if p < best_peak:
            best, best_peak = trial, p
    if best is fit:
        return fit, (f"D fit's scaled peak {first_peak:.4g} is above the data's {target:.4g}; no higher order "
                     "does better")
    return best, (f"D fit's scaled peak {first_peak:.4g} was above the data's {target:.4g}: refitted at orders "
                  f"{list(best.orders[:-1])} (peak {best_peak:.4g})")


def _fit_weight(v: VerificationResult) -> np.ndarray:
    """Fit weight: the mu upper bound (the fit is best where mu is large).

    Tried and measured against this (issue 16, "fit where it matters"): three times the weight where mu
    is within 5 % of its peak took the ball's second iteration from mixed mu 0.792 to 0.814 (hand
    initial_d), so the plain bound stays.
    """
    return np.asarray(v.mu_upper, dtype=float)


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


def _dgk_k_step(gp, design, K_prev, v_prev, orders, k, note):
    """The D-G-K K step (synthesis/dgk.py) with its scalings record; (None, (), None) with the reason noted when it fails."""
    try:
        step = dgk_step(gp, K_prev, v_prev, orders)
        h, beta, beta_min, step, notes = dgk_k_step(step, margin=design.gamma_margin,
                                                     max_steps=design.max_bisection_steps)
    except (MaglevError, np.linalg.LinAlgError) as exc:  # a numerical failure of the step, not of the design
        note(f"try {k}: D-G-K step failed ({_whole(exc)}); used the D-only step")
        return None, (), None
    # gamma 1 at beta certifies mixed mu <= beta for the new controller (see synthesis/dgk.py): the
    # iteration's "gamma" is that level beta, the counterpart of the scaled gamma of a D-K step
    h = dataclasses.replace(h, gamma=beta)
    extra = f" ({'; '.join(notes)})" if notes else ""
    note(f"try {k}: {step.summary()}; K step at beta {beta:.4f} (smallest {beta_min:.4f}){extra}")
    return h, step.d_order, step.dscales_record()


def _next_gamma_cost(gp: GeneralizedPlant, design: DKIterationDesign, tolerance: float = 1e-3):
    """``mu_cost`` for the automatic D order: the optimal gamma of the next K step with those fits.

    The scaled H-infinity norm bounds mu of the next iteration, so "the lowest
    order whose fit costs little mu" is the lowest order whose achievable
    gamma is within 1 % of the best order tried (dscale.MU_COST_TOLERANCE).
    One bisection per candidate order, at a coarser tolerance than the design. ``cost(None, plant=P)``
    gives the same number for an already scaled plant (the automatic initial_d).
    """

    def cost(systems, plant=None) -> float:
        try:
            P = plant if plant is not None else scaled_plant(
                gp.system, scaling_systems(systems_as_fits(systems), gp.structure), gp.n_y, gp.n_u)
            h = hinf_synthesis(
                P, gp.n_y, gp.n_u, "optimal", gamma_margin=0.0, gamma_tolerance=tolerance,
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
