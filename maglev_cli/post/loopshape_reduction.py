"""Reduction of a loop-shaping controller: the shaped-plant part, or the whole implemented controller.

In ``post/`` (after the synthesis in the flow): it takes a design from
:mod:`maglev_cli.synthesis.loopshape` and reduces either

- ``part="shaped"``: the shaped-plant controller ``Ks`` / ``[K1 K2]`` with
  :func:`maglev_cli.post.reduce.reduce_system`, weights re-attached (the final
  controller has ``order`` plus the weights' states), or
- ``part="implemented"``: the controller that runs, ``W1 Ks W2`` or
  ``W1 [K1 Wi, K2 W2]`` taking ``[r; y]``, to ``order`` states in all, by
  frequency-weighted balanced truncation or residualization with closed-loop
  weights (:func:`reduce_implemented`).

Why closed-loop weights, and why written here. The implemented stage controller
(eqs. 25-26) has 30 minimal states; its unweighted Hankel singular values are
five near-integrators (W1's pole at -1e-4, ~5.6e5) and then ten values of
1.6-2.6 that must all be kept: unweighted truncation and residualization lose
the loop below 15 states (measured). What matters for the loop is the first-order
change of the closed loop, ``delta T = W (K_r - K) V`` with ``V`` the map from
the reference and an input disturbance ``[r; d]`` to the controller's inputs and
``W`` the map from a control perturbation to the output y (both closed-loop,
stable). Balancing the Gramians of ``K V`` (controllability) and ``W K``
(observability), Enns' frequency-weighted balancing (Enns 1984; Obinata &
Anderson, *Model Reduction for Control System Design*, 2001, ch. 3-5), puts a
gap after ten values (0.59 -> 0.19 for the stage, W to y) and drops W1's state on the
actuator direction the plant cannot see (it never reaches y). Enns' method has
no a-priori error bound and does not guarantee stability, so every result is
checked: the loop with the plant must be stable, and the closed-loop error
``||T_r - T||`` of ``[r; d] -> y`` is measured on a frequency grid. Measured on the
stage (eqs. 25-26, rho = 1, 10 states): this weighting settles in 18.3 ms with a
peak output sensitivity of 2.52 (full controller 1.69; disk margin 0.43 against
0.67); adding the plant input u to ``W`` gives 20.4 ms and 1.72 on the 2-DOF
controller but loses the 1-DOF loop at 10 states. So both are tried and the
stabilizing one whose closed loop changes least is kept (``weighting="auto"``). python-control
and slycot offer no frequency-weighted balancing (SLICOT AB09ID is not wrapped).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla

from maglev_cli.errors import ReductionError, SynthesisError
from maglev_cli.post.reduce import ReductionResult, _lyap_factor, _scale_and_split, _split_separated, reduce_system
from maglev_cli.synthesis.loopshape import _assemble_2dof, _balance, _prefilter_scaling
from maglev_cli.systems import (abcd, frequency_response, lower_lft, max_real_pole, negative_feedback, poles_of,
    sigma_max, state_space)

#: the parts of a loop-shaping controller that :func:`reduce_loop_shaping` can reduce
PARTS = ("shaped", "implemented")
#: weighted Hankel singular values below this fraction of the largest count as zero (states the loop never uses)
WEIGHTED_MINIMAL_TOL = 1e-9
#: output weightings of the implemented-controller reduction: W to y, or to y and the plant input u
WEIGHTINGS = ("y", "yu")
#: largest condition number of the discarded block A22 that residualization accepts
RESIDUALIZATION_COND = 1e12


@dataclass(frozen=True)
class ReducedLoopShapingResult:
    """A loop-shaping controller whose shaped-plant part was reduced, weights re-attached.

    Attributes
    ----------
    controller : control.StateSpace
        Final controller in the design's convention (one DOF: ``u = K e``; two DOF: ``u = K [r; y]``).
    core : ReductionResult
        The reduction of ``Ks`` (one DOF) or ``[K1 K2]`` (two DOF): order, Hankel singular values, bounds.
    Wi : ndarray or None
        Eq. (13) recomputed for the reduced ``[K1 K2]`` (two DOF, ``part="shaped"``); None otherwise.
    closed_loop_max_real_pole : float
        Of the loop of the plant and the final controller (negative: stable).
    part : str
        ``"shaped"`` (``core`` is the shaped-plant controller's reduction) or ``"implemented"``
        (``core.system`` is the final controller itself; ``core.hsv`` are the weighted Hankel
        singular values, ``core.error_on_grid`` the weighted error ``||W (K_r - K) V||``).
    closed_loop_error : float or None
        ``part="implemented"``: largest singular value of ``T_r - T`` on the check grid, with ``T`` the
        closed loop ``[r; d] -> y`` (reference and input disturbance to the output), relative to ``max ||T||``.
    weighting : str or None
        ``part="implemented"``: the output weighting used, ``"y"`` or ``"yu"`` (:func:`reduce_implemented`).
    """

    controller: ct.StateSpace
    core: ReductionResult
    Wi: np.ndarray | None
    closed_loop_max_real_pole: float
    part: str = "shaped"
    closed_loop_error: float | None = None
    weighting: str | None = None


def reduce_loop_shaping(design, method: str = "balanced_residualization", order: int = 10,
                        part: str = "shaped") -> ReducedLoopShapingResult:
    """Reduce the controller of the shaped plant (``Ks`` or ``[K1 K2]``) to ``order`` states and re-attach the weights.

    This is the reading of the stage paper's section 4 ("each controller has 16 and 26 states ... reduced
    ... to the same states of 10"): 16 and 26 are the orders of Ks and [K1 K2] for the 16-state shaped
    plant, so the weights W1 (one first-order filter per actuator) stay outside the reduction. The final
    controller has ``order`` plus the weights' states.

    Parameters
    ----------
    design : ShapedLoop, LoopShapingResult or TwoDofLoopShapingResult
        The loop-shaping design whose shaped controller is reduced (anything with ``plant``, ``W1``,
        ``W2``, ``shaped_plant``, ``shaped_controller``; two degrees of freedom when it has a
        ``reference_model`` that is not None).
    method, order :
        As :func:`maglev_cli.post.reduce.reduce_system`.
    part : {"shaped", "implemented"}
        ``"implemented"`` reduces the whole final controller instead (:func:`reduce_implemented`;
        ``order`` then counts all its states).

    Returns
    -------
    ReducedLoopShapingResult
        The final controller (reduced core plus weights), the reduction and the
        closed-loop stability margin.

    Raises
    ------
    ReductionError
        The reduction fails its checks, or the reduced controller does not stabilize the plant.
    """
    if part not in PARTS:
        raise ReductionError(f"unknown part {part!r} of a loop-shaping controller; use one of {', '.join(PARTS)}")
    if part == "implemented":
        return reduce_implemented(design, method, order)
    core = reduce_system(design.shaped_controller, method, order)
    try:
        if getattr(design, "reference_model", None) is not None:
            Wi = _prefilter_scaling(design.shaped_plant, core.system, design.reference_model)
            K, worst = _assemble_2dof(design.plant, core.system, Wi, design.W1, design.W2)
            return ReducedLoopShapingResult(K, core, Wi, worst)
        K = state_space(*abcd(ct.series(design.W2, core.system, design.W1)))
        worst = max_real_pole(state_space(*negative_feedback(design.plant, K)))
    except SynthesisError as exc:
        raise ReductionError(f"{method} to order {order}: {exc}") from exc
    if not worst < 0:
        raise ReductionError(
            f"the {method} controller of order {order} (plus weights) destabilizes the loop "
            f"(closed-loop pole with Re = {worst:.4g}); choose a higher order or another method"
        )
    return ReducedLoopShapingResult(K, core, None, worst)


# ----------------------------------------------------------------------------- the implemented controller


def _input_maps(design) -> tuple[np.ndarray, np.ndarray]:
    """``(Er, Ey)`` with the controller's input ``v = Er r + Ey y``: ``[r; y]`` (two DOF) or ``e = r - y``."""
    p = design.plant.noutputs
    if getattr(design, "reference_model", None) is not None:
        return np.vstack([np.eye(p), np.zeros((p, p))]), np.vstack([np.zeros((p, p)), np.eye(p)])
    return np.eye(p), -np.eye(p)


def _implemented(design) -> ct.StateSpace:
    """The controller that runs: the design's own, or rebuilt from its parts (a ShapedLoop carries none)."""
    K = getattr(design, "controller", None)
    if K is not None:
        return K
    if getattr(design, "reference_model", None) is not None:
        Wi = _prefilter_scaling(design.shaped_plant, design.shaped_controller, design.reference_model)
        return _assemble_2dof(design.plant, design.shaped_controller, Wi, design.W1, design.W2)[0]
    return state_space(*abcd(ct.series(design.W2, design.shaped_controller, design.W1)))


def _closed_loop(G: ct.StateSpace, K: ct.StateSpace, Er: np.ndarray, Ey: np.ndarray) -> ct.StateSpace:
    """Loop ``u = K v + d``, ``v = Er r + Ey y``, ``y = G u``: inputs ``[r; d]``, outputs ``[y; u; v]``."""
    Ag, Bg, Cg, Dg = abcd(G)
    p, m = Dg.shape
    nv, n = Er.shape[0], Ag.shape[0]
    # generalized plant: inputs [r; d; u_k], outputs [y; u; v; v] (the last v is what K measures)
    B = np.hstack([np.zeros((n, p)), Bg, Bg])
    C = np.vstack([Cg, np.zeros((m, n)), Ey @ Cg, Ey @ Cg])
    D = np.block([[np.zeros((p, p)), Dg, Dg], [np.zeros((m, p)), np.eye(m), np.eye(m)],
                  [Er, Ey @ Dg, Ey @ Dg], [Er, Ey @ Dg, Ey @ Dg]])
    return lower_lft(state_space(Ag, B, C, D), K, nv, m)


def _cascade_factor_rows(A1, B1, C1, D1, A2, B2) -> np.ndarray:
    """Rows of system 2's states in the controllability Gramian factor of the cascade ``sys2 * sys1``."""
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    return _lyap_factor(A, B)[n1:, :]


def reduce_implemented(design, method: str = "balanced_residualization", order: int = 10,
                       weighting: str = "auto") -> ReducedLoopShapingResult:
    """Reduce the whole implemented loop-shaping controller by closed-loop frequency-weighted balancing.

    With ``T`` the loop of the plant and the controller from the reference and an input disturbance
    ``[r; d]`` to the output y, a controller change ``K_r - K`` changes ``T`` to first order by
    ``W (K_r - K) V``: ``V`` maps ``[r; d]`` to the controller's inputs (``[r; y]`` or ``e``), ``W`` maps a
    control perturbation to y (and, weighting ``"yu"``, to the plant input u). The controllability Gramian of ``K V`` and the observability Gramian of
    ``W K`` (their blocks for K's states, from Cholesky factors of the cascades, SLICOT SB03OD) are balanced
    by the square-root method (module docstring).

    Parameters
    ----------
    design : ShapedLoop, LoopShapingResult or TwoDofLoopShapingResult
        Anything with ``plant`` and ``controller`` (the implemented one; two degrees of freedom when
        ``reference_model`` is not None).
    method : {"balanced_residualization", "balanced_truncation"}
        Residualization keeps K's DC gain (exact DC tracking through the prefilter stays exact).
    order : int
        Number of states of the result; at most the number of weighted Hankel singular values above
        ``WEIGHTED_MINIMAL_TOL`` times the largest (states the loop does not use are always dropped).
    weighting : {"auto", "y", "yu"}
        ``W`` to the output y, or to y and the plant input u; ``"auto"`` reduces with both and keeps the
        stabilizing result whose closed loop ``[r; d] -> y`` changes least (``closed_loop_error``).

    Returns
    -------
    ReducedLoopShapingResult
        ``part="implemented"``, ``Wi`` None (the design's prefilter is inside K).

    Raises
    ------
    ReductionError
        Hankel-norm method (no weighted form here), an unstable design loop, an order below the number of
        the controller's poles with ``Re >= 0`` (weight integrators: kept whole, the stable part is reduced),
        an order that splits equal weighted Hankel singular values, a singular residualized block, or a
        reduced controller that does not stabilize the plant.
    """
    if method not in ("balanced_residualization", "balanced_truncation"):
        raise ReductionError(
            f"{method} has no frequency-weighted form for reduce part 'implemented': use balanced_residualization "
            "or balanced_truncation (or part 'shaped')"
        )
    if weighting not in WEIGHTINGS + ("auto",):
        raise ReductionError(f"unknown weighting {weighting!r}; use one of {', '.join(WEIGHTINGS)} or auto")
    if weighting != "auto":
        return _reduce_weighted(design, method, order, weighting)
    # both weightings; the stable result whose closed loop [r; d] -> y changes least
    results, errors = [], []
    for w in WEIGHTINGS:
        try:
            results.append(_reduce_weighted(design, method, order, w))
        except ReductionError as exc:
            errors.append(exc)
    if not results:
        raise errors[0]
    return min(results, key=lambda r: r.closed_loop_error)


def _reduce_weighted(design, method: str, order: int, weighting: str) -> ReducedLoopShapingResult:
    """:func:`reduce_implemented` with one output weighting (``"y"`` or ``"yu"``)."""
    G, K0 = design.plant, _implemented(design)
    K = _balance(state_space(*abcd(K0)))
    nk = K.nstates
    if int(order) < 1 or int(order) > nk:
        raise ReductionError(f"requested order {order} must lie between 1 and the controller's {nk} states")
    # K = gain (stable + unstable): an integrator of a weight (or any pole with Re >= -tiny) is kept whole,
    # as reduce_system does; only the stable part is balanced with the weights
    sc = _scale_and_split(*abcd(K))
    As, Bs, Cs, Ds = sc.stable
    Bs, Cs, Ds = Bs * sc.beta, Cs * sc.gamma, Ds * sc.gain
    Au, Bu, Cu = sc.unstable
    Bu, Cu = Bu * sc.beta, Cu * sc.gamma
    nu, ns = Au.shape[0], As.shape[0]
    if int(order) < nu:
        raise ReductionError(f"requested order {order} is below the controller's {nu} poles with Re >= 0 "
                             f"(integrators of the weights), which are kept whole: choose at least {nu}")
    Er, Ey = _input_maps(design)
    p, m = G.noutputs, G.ninputs
    nv = Er.shape[0]
    T = _closed_loop(G, K, Er, Ey)
    if not max_real_pole(T) < 0:
        raise ReductionError(f"the design's own loop is not stable (pole with Re = {max_real_pole(T):.3g})")
    At, Bt, Ct, Dt = abcd(T)
    # V: [r; d] -> v (rows p + m: of T); W: d -> y (rows :p) or d -> [y; u] (rows :p + m), columns p:
    q, nw = p + m, (p if weighting == "y" else p + m)
    S = _cascade_factor_rows(At, Bt, Ct[q:], Dt[q:], As, Bs)  # P = S S' of the stable part
    R = _cascade_factor_rows(At.T, Ct[:nw].T, Bt[:, p:].T, Dt[:nw, p:].T, As.T, Cs.T).T  # Q = R' R
    U, hsv, Vt = np.linalg.svd(R @ S)
    hsv = hsv[:ns]
    nmin = int(np.sum(hsv > WEIGHTED_MINIMAL_TOL * hsv[0])) if hsv.size and hsv[0] > 0 else 0
    k = min(int(order) - nu, nmin)
    _split_separated(hsv[:nmin], k)
    w = 1.0 / np.sqrt(hsv[:nmin])
    Tr = (S @ Vt.T[:, :nmin]) * w[None, :]
    Tl = (U[:, :nmin].T @ R) * w[:, None]
    Ab, Bb, Cb = Tl @ As @ Tr, Tl @ Bs, Cs @ Tr
    if method == "balanced_truncation":
        Ar, Br, Cr, Dr = Ab[:k, :k], Bb[:k], Cb[:, :k], Ds
    else:
        A22 = Ab[k:, k:]
        if A22.size and not np.linalg.cond(A22) < RESIDUALIZATION_COND:
            raise ReductionError(f"residualization to order {k}: the discarded dynamics have a pole at s = 0; "
                                 "choose another order or balanced_truncation")
        sol = np.linalg.solve(A22, np.hstack([Ab[k:, :k], Bb[k:]])) if A22.size else np.zeros((0, k + nv))
        Ar = Ab[:k, :k] - Ab[:k, k:] @ sol[:, :k]
        Br = Bb[:k] - Ab[:k, k:] @ sol[:, k:]
        Cr = Cb[:, :k] - Cb[:, k:] @ sol[:, :k]
        Dr = Ds - Cb[:, k:] @ sol[:, k:]
    if not np.all(np.isfinite(np.hstack([Ar, Br]))) or not np.all(np.isfinite(np.hstack([Cr, Dr]))):
        raise ReductionError(f"{method} of the implemented controller to order {k} gave non-finite matrices")
    Kr = _balance(state_space(sla.block_diag(Ar, Au), np.vstack([Br, Bu]), np.hstack([Cr, Cu]), Dr))
    Kr = ct.ss(*abcd(Kr), inputs=list(K0.input_labels), outputs=list(K0.output_labels))
    Tr_loop = _closed_loop(G, Kr, Er, Ey)
    worst = max_real_pole(Tr_loop)
    if not worst < 0:
        raise ReductionError(
            f"the {method} (closed-loop weighted, W to {'y' if weighting == 'y' else 'y and u'}) controller of "
            f"order {k + nu} destabilizes the loop "
            f"(closed-loop pole with Re = {worst:.4g}); choose a higher order (weighted Hankel singular values: "
            f"{', '.join(f'{v:.3g}' for v in hsv[:min(nmin, k + 3)])})"
        )
    # checks on a grid spanning the poles of both loops: the weighted error and the closed loop's change
    poles = np.abs(np.concatenate([poles_of(T), poles_of(Tr_loop)]))
    poles = poles[poles > 0]
    omega = np.logspace(np.log10(max(poles.min(), 1e-8)) - 1, np.log10(poles.max()) + 1, 400)
    H, Hr = frequency_response(T, omega)[:p], frequency_response(Tr_loop, omega)[:p]
    cl_err = float(sigma_max(H - Hr).max() / max(sigma_max(H).max(), 1e-300))
    err_k = frequency_response(ct.parallel(state_space(As, Bs, Cs, Ds), -state_space(Ar, Br, Cr, Dr)), omega)
    Wf = frequency_response(T, omega)[:nw, p:]
    Vf = frequency_response(T, omega)[q:]
    weighted = float(np.max(np.linalg.norm(np.einsum("ijf,jkf,klf->fil", Wf, err_k, Vf), ord=2, axis=(1, 2))))
    core = ReductionResult(system=Kr, method=method, order=int(Kr.nstates), hsv=hsv, n_unstable=nu,
                           error_bound=None, error_lower_bound=float(hsv[k]) if k < hsv.size else 0.0,
                           error_on_grid=weighted, closed_loop_max_real=float(worst))
    return ReducedLoopShapingResult(Kr, core, None, float(worst), part="implemented", closed_loop_error=cl_err,
                                    weighting=weighting)
