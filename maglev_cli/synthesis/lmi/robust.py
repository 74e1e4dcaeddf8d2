"""H-infinity and robust synthesis by LMIs (cvxpy; Clarabel, SCS as fallback).

:func:`hinf_lmi` solves the nominal H-infinity problem with the LMIs of
Gahinet and Apkarian (1994) in the change of variables of Scherer, Gahinet and
Chilali (1997). It needs no rank conditions on D12 and D21, unlike the Riccati
route of :mod:`.hinf`. :func:`robust_lmi_synthesis` is Theorem 2 of Dietz,
Balini and Scherer: robust H-infinity performance against a disturbance filter
with a repeated real parameter, ``p = delta q`` with ``|delta| <= 1`` (the
normalized M-Delta convention), using the static D/G multipliers of eq. (6).
Both run in two stages: first they minimize gamma, then they re-solve at
``(1 + gamma_margin) gamma_opt`` for a well-conditioned controller.

What the robust result guarantees. A static multiplier with ``D > 0`` and
``G = -G'`` satisfies the quadratic constraint (5) pointwise in time, so the
certificate (an LMI solution) bounds the L2 gain from w to z by gamma *for every
time-varying delta(t)* in ``[-1, 1]``, however fast it varies. It therefore
also holds for every constant delta. That is the paper's setting ("we regard
the uncertainty as time-varying"). For constant delta the bound is
conservative. The independent checks below (a grid over constant delta and a
mixed-mu analysis) measure how much. ``multipliers="dynamic"`` removes most of
that conservatism with frequency-dependent D/G multipliers, valid for constant
delta only (:mod:`.lmi_dynamic`).

Why our own: python-control has no LMI synthesis, and the Python packages we
know of either do not reconstruct the controller or give no control over
solver accuracy. Every result here is re-checked numerically before it is
returned.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import control as ct
import cvxpy as cp
import numpy as np

from maglev_cli.errors import SynthesisError
from maglev_cli.systems import abcd, hinf_norm, lower_lft, max_real_pole, state_space
from maglev_cli.uncertainty import BlockStructure
from maglev_cli.synthesis.lmi import core as lmi_core
from maglev_cli.synthesis.lmi import dynamic as lmi_dynamic
from maglev_cli.synthesis.lmi.check import close_uncertainty, robust_performance_check
from maglev_cli.synthesis.lmi.scaling import ScaledPlant, prepare
from maglev_cli.synthesis.lmi.symmetry import find_split
from maglev_cli.synthesis.lmi.weights import absorb_control_weight

SOLVERS = ("CLARABEL", "SCS")
# Solver settings: an iteration bound and a wall-clock limit on every call (at most 2 minutes per solve,
# both solvers together). Clarabel's gap tolerance is 1e-6: on the spindle its last steps stall at a
# relative gap of 2e-7 with the default 1e-8 ("almost solved"). Its feasibility tolerance stays at 1e-8,
# and every solution is re-checked (LMI eigenvalues, closed loop) whatever the status says. One thread for
# Clarabel's (0.11, faer) factorizations: with two, the spindle's gamma minimization (specs/spindle.yaml r003)
# stalled (step 0) and ended in NumericalError at a gap of 6e-5 to 8e-5 (three failing runs reported design-solve
# levels of 59.8, 75.2 and 100.1); with one the same solve ended "almost solved" (accepted for the minimization)
# and tests/test_spindle_pipeline.py passes.
DEFAULT_SOLVER_OPTIONS: dict[str, dict] = {
    "CLARABEL": {"max_iter": 300, "time_limit": 90.0, "tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-8,
                 "max_threads": 1},
    "SCS": {"max_iters": 50_000, "time_limit_secs": 30.0, "eps_abs": 1e-8, "eps_rel": 1e-8},
}


@dataclass(frozen=True)
class LMIResult:
    """Result of an LMI synthesis.

    Attributes
    ----------
    controller : control.StateSpace
        K with ``u = K y`` (lower LFT) for the plant's measurements y.
    gamma : float
        Level certified by the LMI solution of the design solve.
    gamma_optimal : float
        Minimum of gamma found by the first solve (the LMI optimum).
    closed_loop_norm : float
        H-infinity norm w -> z of the closed loop, recomputed with AB13DD. For
        the robust synthesis this is at ``delta = 0``.
    closed_loop_max_real_pole : float
    lmi_max_eigenvalues : dict
        Largest eigenvalue of every LMI (written as ``LMI < 0``) at the numeric
        solution. All are negative, or the result would have been rejected.
    solver : str
        Solver that produced the accepted design solve.
    solve_times_s : tuple of float
        Wall time of each solve: gamma minimization, design solve, controller variables.
    time_s : float
        Wall time of the whole synthesis, checks included.
    multiplier : dict
        ``D`` and ``G`` of eq. (6) (robust synthesis only), in the normalized
        uncertainty channels.
    conditioning : float
        ``cond(I - X Y)``, the condition number of the controller's state transformation.
    check : object or None
        :class:`~maglev_cli.synthesis.lmi.check.RobustCheck` for the robust synthesis.
    notes : tuple of str
    """

    controller: ct.StateSpace
    gamma: float
    gamma_optimal: float
    closed_loop_norm: float
    closed_loop_max_real_pole: float
    lmi_max_eigenvalues: Mapping[str, float]
    solver: str
    solve_times_s: tuple[float, ...]
    time_s: float
    multiplier: Mapping[str, np.ndarray] = field(default_factory=dict)
    conditioning: float = float("nan")
    check: object = None
    notes: tuple[str, ...] = ()


# ----------------------------------------------------------------------------- solving


def _solve(problem: cp.Problem, solver_options: Mapping[str, Mapping] | None, what: str,
           accept_inaccurate: bool = False, solvers: Sequence[str] = SOLVERS) -> tuple[str, float]:
    """Solve with Clarabel, then SCS; accept only status ``optimal``. Returns (solver, solve time).

    With ``accept_inaccurate`` a solver's ``optimal_inaccurate`` point is returned
    too (the solver name then ends in ``" (inaccurate)"``). Only the gamma
    minimization asks for it: its value is used as an estimate of the level at
    which the design solve is attempted, never as a result. ``solvers`` chooses
    which of :data:`SOLVERS` are tried, in order.
    """
    opts = {k: dict(v) for k, v in DEFAULT_SOLVER_OPTIONS.items()}
    for k, v in (solver_options or {}).items():
        if k.upper() not in opts:
            raise SynthesisError(f"unknown LMI solver {k!r}; use one of {', '.join(SOLVERS)}")
        opts[k.upper()].update(v)
    failures = []
    runs = [(solver, opts[solver]) for solver in solvers]
    if "CLARABEL" in solvers and "static_regularization_constant" not in opts["CLARABEL"]:
        # A second Clarabel run with a stronger static regularization of its KKT system after a solver error:
        # at the spindle's zeta = 1e-5 the gamma minimization (each symmetric half) ends in NumericalError with
        # the default 1e-8 and is optimal with 1e-6 (117.62 at r = 0.03, beside 117.22 at zeta = 1e-3). The
        # point is re-checked like any other.
        runs.insert(runs.index(("CLARABEL", opts["CLARABEL"])) + 1,
                    ("CLARABEL", {**opts["CLARABEL"], "static_regularization_constant": 1e-6}))
    clarabel_error = False
    for solver, solver_opts in runs:
        if solver_opts is not opts.get(solver) and not clarabel_error:
            continue  # the regularized retry runs only after a solver error
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "may be inaccurate": we judge the status ourselves
                problem.solve(solver=solver, **solver_opts)
        except (cp.SolverError, ValueError, ArithmeticError) as exc:
            failures.append(f"{solver}: solver error ({str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__})")
            clarabel_error = clarabel_error or solver == "CLARABEL"
            continue
        elapsed = time.perf_counter() - t0
        status = problem.status
        if status == cp.OPTIMAL:
            return solver, elapsed
        if status == cp.OPTIMAL_INACCURATE and accept_inaccurate:
            return f"{solver} (inaccurate)", elapsed
        if status == cp.INFEASIBLE:
            raise SynthesisError(
                f"{what}: the LMIs are infeasible ({solver}); no controller meets the requirement with these "
                "multipliers. Check that the plant is stabilizable and detectable, relax the weights or reduce "
                "the uncertainty radius r"
            )
        failures.append(f"{solver}: status {status} after {elapsed:.1f} s")
    raise SynthesisError(
        f"{what}: no solver reached an accurate solution ({'; '.join(failures)}); inaccurate solutions are "
        "rejected. Rescale the weights (gains far from 1), remove very fast or very slow weight poles, raise the "
        "damping of a lightly damped disturbance filter (zeta), or raise the solver's iteration and time limits "
        "(solver_options)"
    )


def _check_lmis(worst: Mapping[str, float], what: str) -> None:
    bad = {k: v for k, v in worst.items() if not v < 0}
    if bad:
        raise SynthesisError(
            f"{what}: the solver reported success but the LMIs do not hold at its solution "
            f"({', '.join(f'{k}: largest eigenvalue {v:.3g}' for k, v in bad.items())}); the problem is numerically "
            "ill-conditioned: rescale the weights or design at a larger gamma_margin"
        )


@dataclass(frozen=True)
class _Design:
    """Outcome of the two LMI solves and the controller reconstruction (scaled plant)."""

    values: dict
    omega: np.ndarray
    gamma_opt: float
    gamma: float
    solver: str
    times: tuple[float, float, float]
    worst: dict
    matrices: tuple
    conditioning: float
    multiplier: dict
    notes: tuple = ()


def _design_solve(sp: ScaledPlant, blocks, multiplier, gamma_d: float, eps: float, solver_options, what: str,
                  last: bool, equality: bool = True):
    """The design solve at level ``gamma_d``: an interior point of the LMIs with gamma fixed.

    Two formulations of the same set: gamma fixed by an equality (a pure
    feasibility problem), and "min gamma s.t. gamma >= gamma_d", whose optimal
    face is that set (an interior-point solver returns a point in its relative
    interior). Clarabel stops with a numerical error on the equality form for
    dynamic multipliers (measured in lmi_dynamic), so for them only the face
    form is used. For static multipliers Clarabel tries the equality form, then
    the face form, and SCS the equality form last; the face form is a second
    chance only (on the spindle with two Clarabel threads both forms failed, so
    no case is measured where it rescues the solve).

    Parameters
    ----------
    sp : ScaledPlant
        The prepared plant.
    blocks : sequence or None
        The uncertainty blocks (robust synthesis), None for nominal.
    multiplier : object or None
        The dynamic multiplier class, None for static multipliers.
    gamma_d : float
        The design level.
    eps : float
        Strictness margin of the LMIs.
    solver_options : mapping or None
        Per-solver options merged over the defaults.
    what : str
        What is solved, for messages.
    last : bool
        Whether a failure is final (raise) or the caller tries a higher level (return None).
    equality : bool
        Try the equality form first (the raised levels after a failure use the face form only: at the
        spindle's zeta = 1e-5 the equality form failed at every level where the face form did).

    Returns
    -------
    tuple
        ``(form, solver, solve time, on_face)``; ``form`` is None when every formulation failed and
        ``last`` is False. ``on_face`` says the face formulation produced the point (its gamma may then
        exceed ``gamma_d`` when ``gamma_d`` was below the optimum).
    """
    attempts = [("face", SOLVERS if last else ("CLARABEL",))] if multiplier is not None else [
        ("equality", ("CLARABEL",))] * equality + [("face", ("CLARABEL",))] + ([("equality", ("SCS",))] if last else [])
    # SCS (first order, slow to reach 1e-8) only at the last level: a higher level for Clarabel is cheaper.
    failures = []
    for kind, solvers in attempts:
        form = lmi_core.formulate(sp.parts, blocks, multiplier)
        lmis = [e << -eps * np.eye(e.shape[0]) for e in form.lmis.values()]
        if kind == "equality":
            prob = cp.Problem(cp.Minimize(0), [form.gamma == gamma_d] + lmis)
        else:
            prob = cp.Problem(cp.Minimize(form.gamma), [form.gamma >= gamma_d] + lmis)
        try:
            # Clarabel's "almost solved" point is kept when every LMI holds at it (re-evaluated here, with
            # the strictness margin); SCS is tried only after Clarabel failed outright or left an LMI violated.
            solver, elapsed = _solve(prob, solver_options, what, solvers=solvers, accept_inaccurate=True)
            worst = lmi_core.evaluate(form)  # also after "optimal": a regularized solve may end just outside
            if all(v <= -0.5 * eps for v in worst.values()):
                return form, solver, elapsed, kind == "face"
            failures.append(f"{kind} form: {solver} stopped short with an LMI violated "
                            f"({max(worst, key=worst.get)}: {max(worst.values()):.3g})")
        except SynthesisError as exc:
            if "infeasible" in str(exc):
                raise
            failures.append(f"{kind} form: {exc}")
    if last:
        raise SynthesisError("; ".join(failures))
    return None, "", 0.0, False


def _synthesize(sp: ScaledPlant, *, gamma_margin: float, eps: float, solver_options, what: str,
                blocks=None, multiplier=None, estimate: float | None = None) -> _Design:
    """Minimize gamma; re-solve at ``(1 + margin) gamma_opt``; solve for the controller variables.

    The second solve (a feasibility problem) returns an interior point,
    away from the boundary where ``I - X Y`` is singular and the controller
    realization ill-conditioned. Maximizing a uniform margin instead stalls
    ("inaccurate") on the spindle, whose natural margins differ by orders of
    magnitude between directions. The third solve finds Omega for that point
    (:func:`~.lmi_core.omega_problem`). Every LMI is re-evaluated at the
    numeric solution before the controller is built.
    """
    if gamma_margin <= 0:
        raise SynthesisError(f"gamma_margin must be positive (the design needs slack above the optimum), got {gamma_margin}")
    form = lmi_core.formulate(sp.parts, blocks, multiplier)
    strict = [e << -eps * np.eye(e.shape[0]) for e in form.lmis.values()]
    prob = cp.Problem(cp.Minimize(form.gamma), strict)
    # The minimum sits on the boundary of the feasible set, where the interior-point iterations of a badly
    # conditioned problem (the spindle's lightly damped filter) stall short of full accuracy. Its value is
    # only the level at which the design solve below is tried; that solve is an interior feasibility problem,
    # must be accurate, and is re-checked in full.
    estimated = False
    if estimate is None:
        minimizer, t1 = _solve(prob, solver_options, f"{what} (gamma minimization)", accept_inaccurate=True)
        gamma_opt = float(form.gamma.value) if form.gamma.value is not None else float("nan")
    else:
        # The second half of a symmetric plant, with the first half's certified gamma as ``estimate``: when both
        # Clarabel runs of the minimization fail (the spindle at zeta = 1e-5), the SCS run that would follow
        # (23 s of CPU for an estimate the design levels then correct) is replaced by the first half's level,
        # since the whole's gamma is the larger half's anyway.
        try:
            minimizer, t1 = _solve(prob, solver_options, f"{what} (gamma minimization)", accept_inaccurate=True,
                                   solvers=("CLARABEL",))
            gamma_opt = float(form.gamma.value) if form.gamma.value is not None else float("nan")
        except SynthesisError as exc:
            if "infeasible" in str(exc):
                raise
            minimizer, t1, gamma_opt = "estimate (inaccurate)", 0.0, estimate / (1.0 + gamma_margin)
            estimated = True
    if minimizer.endswith("(inaccurate)") and not (np.isfinite(gamma_opt) and gamma_opt > 0):
        raise SynthesisError(
            f"{what} (gamma minimization): no solver reached an accurate solution, and the stalled estimate "
            f"gamma = {gamma_opt} is unusable; raise the solver's iteration and time limits (solver_options), "
            "rescale the weights or raise the damping of a lightly damped disturbance filter (zeta)"
        )
    if not np.isfinite(gamma_opt) or gamma_opt <= 0:
        raise SynthesisError(f"{what}: the solver returned gamma = {gamma_opt}; the problem is degenerate "
                             "(check that the errors z depend on the exogenous inputs w)")
    # Design solve at (1 + margin) gamma_opt; when the minimization was inaccurate its gamma may sit slightly
    # outside the feasible set, and near the boundary the design solve itself can fail numerically (the
    # spindle's r = 0.01 odd half at zeta = 1e-3: Clarabel "solver error" at 1.01 gamma_opt, optimal in 20
    # iterations at 1.03; at zeta = 1e-5, where the minimization's value is a few per cent low, r = 0.03 needed
    # 1.10 of it), so the level is raised (margin x2, x3, x5, x10) before giving up; the certified gamma is the
    # level that succeeded.
    # Beyond those, levels 1.2 to 20 times the minimization's value: at the spindle's zeta = 1e-5 with r = 0.005 and
    # 0.01 the (regularized) minimization ends at half the level the design solves reach; the first level that
    # succeeds there is then lowered by bisection (3 design solves), and gamma_opt is not reported (NaN: the
    # minimization's value is no optimum, and the failing levels prove nothing).
    # 4 to 20: runs of r = 0.01 at zeta = 1e-5 ended a half's minimization at 16.0 and at 8.0, a third and a sixth
    # of the level (about 50) its design solves reach; the results vary from run to run with where the solver stops.
    factors = [1.0 + gamma_margin * k for k in (1.0, 2.0, 3.0, 5.0, 10.0)] + [1.2, 1.5, 2.0, 3.0, 4.0, 6.0, 9.0,
                                                                               13.5, 20.0]
    undershot = False
    for i, fac in enumerate(factors):
        gamma_d = gamma_opt * fac
        form, solver, t2, on_face = _design_solve(sp, blocks, multiplier, gamma_d, eps, solver_options,
                                                  f"{what} (design solve at gamma = {gamma_d:.6g})",
                                                  last=i == len(factors) - 1, equality=i == 0)
        if form is not None:
            if fac > factors[4]:
                undershot = True
                lo, hi = factors[i - 1], fac
                for _ in range(3):
                    mid = 0.5 * (lo + hi)
                    got = _design_solve(sp, blocks, multiplier, gamma_opt * mid, eps, solver_options,
                                        f"{what} (design solve at gamma = {gamma_opt * mid:.6g})", last=False,
                                        equality=False)
                    if got[0] is not None:
                        form, solver, t2b, on_face = got
                        t2 += t2b
                        hi, gamma_d = mid, gamma_opt * mid
                    else:
                        lo = mid
            break
    if on_face and float(form.gamma.value) > gamma_d * (1.0 + 0.5 * gamma_margin):
        # "min gamma s.t. gamma >= gamma_d" ended above gamma_d: the (inaccurate) minimization undershot and this
        # is the optimum, on the boundary; design once more at (1 + margin) times it.
        # At zeta = 1e-5 (r = 0.01, one run in three) the solve at 1.01 times it failed numerically on both
        # Clarabel runs: the raised levels follow, and when every one fails the face point itself is kept (its
        # LMIs held when it was accepted and are re-evaluated below; the certified level is its gamma).
        gamma_opt = float(form.gamma.value)
        face = (form, solver, gamma_opt)
        for k in (1.0, 2.0, 3.0, 5.0, 10.0):
            level = gamma_opt * (1.0 + gamma_margin * k)
            got = _design_solve(sp, blocks, multiplier, level, eps, solver_options,
                                f"{what} (design solve at gamma = {level:.6g})", last=False, equality=False)
            t2 += got[2]
            if got[0] is not None:
                form, solver, gamma_d = got[0], got[1], max(level, float(got[0].gamma.value))
                break
        else:
            form, solver, gamma_d = face
    worst = lmi_core.evaluate(form)
    _check_lmis(worst, what)
    values = lmi_core.values(form)
    # Half the smallest margin of the eliminated LMIs: a bounded Omega achieves it.
    margin = 0.5 * min(-v for v in worst.values())
    oprob, ovar = lmi_core.omega_problem(form, margin, maximize=multiplier is not None)
    # An "almost solved" Omega is as good as an optimal one when the full LMI holds at it (checked below).
    _, t3 = _solve(oprob, solver_options, f"{what} (controller variables)", accept_inaccurate=True)
    omega = np.asarray(ovar.value, float)
    full = float(np.max(np.linalg.eigvalsh(lmi_core.full_lmi(form, omega))))
    worst["performance (12) with the controller variables"] = full
    _check_lmis(worst, what)
    *mats, cond = lmi_core.reconstruct(sp.parts, values, omega)
    if multiplier is not None:  # dynamic class (lmi_dynamic); the certified level is the solution's gamma
        gamma_d = max(gamma_d, float(form.gamma.value))
        return _Design(values, omega, gamma_opt, gamma_d, solver, (t1, t2, t3), worst, tuple(mats), cond,
                       multiplier.values(form, sp.pq_scale))
    multiplier = {}
    if sp.parts.Bp.shape[1]:
        D, G = lmi_core.multiplier_values(form, blocks)
        S = np.diag(sp.pq_scale)  # back to the unscaled (normalized) uncertainty channels
        multiplier = {"D": S @ D @ S, "G": S @ G @ S}
    notes: tuple[str, ...] = ()
    if estimated:
        notes = (f"{what}: the gamma minimization failed on Clarabel; the design levels started from the other "
                 f"half's gamma {estimate:.6g} and gamma {gamma_d:.6g} was certified; gamma_opt not reported",)
        gamma_opt = float("nan")
    elif undershot:
        notes = (f"{what}: the gamma minimization ended at {gamma_opt:.6g}, the first design solves succeeded only "
                 f"at {gamma_d / gamma_opt:.3g} times that; gamma_opt not reported",)
        gamma_opt = float("nan")
    return _Design(values, omega, gamma_opt, gamma_d, solver, (t1, t2, t3), worst, tuple(mats), cond, multiplier,
                   notes)


# ----------------------------------------------------------------------------- nominal


def hinf_lmi(
    P: ct.StateSpace,
    n_y: int,
    n_u: int,
    *,
    gamma_margin: float = 0.01,
    eps: float = 1e-9,
    solver_options: Mapping[str, Mapping] | None = None,
    norm_tolerance: float = 1e-3,
    absorb_weight: bool = True,
) -> LMIResult:
    """Nominal H-infinity synthesis by LMIs, verified.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]``, with ``D_yu = 0``.
    n_y, n_u : int
        Measurements (last outputs) and controls (last inputs).
    gamma_margin : float
        The controller is designed at ``(1 + gamma_margin) gamma_opt``.
    eps : float
        Strictness margin of the LMIs in the first solve (on the scaled plant).
    solver_options : dict, optional
        Per-solver settings merged over :data:`DEFAULT_SOLVER_OPTIONS`, e.g.
        ``{"CLARABEL": {"max_iter": 50}}``.
    norm_tolerance : float
        Relative tolerance on ``||F_l(P, K)|| <= gamma``.
    absorb_weight : bool
        Absorb a control weight ``z_u = W_u u`` into the controller when the plant has
        one (:mod:`.lmi_weights`): better conditioned LMIs, and ``order(W_u)`` more
        controller states.

    Returns
    -------
    LMIResult

    Raises
    ------
    SynthesisError
        Infeasible or inaccurately solved LMIs, LMIs violated at the returned
        solution, an unstable closed loop, or a recomputed norm above gamma.
    """
    t0 = time.perf_counter()
    notes: list[str] = []
    if _dual_is_better(P, n_y, n_u):
        # ||F_l(P, K)|| = ||F_l(P', K')||: the transposed problem has the same optimum, and its D12 is our D21.
        # The LMIs with a rank-deficient D21 stop farther above a singular optimum than those with a
        # rank-deficient D12 (weighted sensitivity of tests/test_lmi.py: 16 % against 0.1 %), so a problem
        # singular in D21 only is solved transposed and the controller transposed back.
        dual = hinf_lmi(_transpose(P), n_u, n_y, gamma_margin=gamma_margin, eps=eps, solver_options=solver_options,
                        norm_tolerance=norm_tolerance, absorb_weight=absorb_weight)
        K = _transpose(dual.controller)
        cl = lower_lft(P, K, n_y, n_u)
        norm, worst_pole = _verify_closed_loop(cl, dual.gamma, norm_tolerance, "H-infinity LMI synthesis")
        notes = list(dual.notes) + ["D21 rank-deficient, D12 of full column rank: solved for the transposed plant"]
        return dataclasses.replace(dual, controller=K, closed_loop_norm=norm, closed_loop_max_real_pole=worst_pole,
                                   time_s=time.perf_counter() - t0, notes=tuple(notes))
    absorbed = absorb_control_weight(P, 0, n_y, n_u) if absorb_weight else None
    K, d, notes = _design(absorbed.plant if absorbed else P, 0, n_y, n_u, None, gamma_margin=gamma_margin, eps=eps,
                          solver_options=solver_options, what="H-infinity LMI synthesis")
    if absorbed:
        K = absorbed.controller(K)
    cl = lower_lft(P, K, n_y, n_u)
    norm, worst_pole = _verify_closed_loop(cl, d.gamma, norm_tolerance, "H-infinity LMI synthesis")
    return LMIResult(K, d.gamma, d.gamma_opt, norm, worst_pole, d.worst, d.solver, d.times,
                     time.perf_counter() - t0, conditioning=d.conditioning, notes=tuple(notes))


def _design(plant: ct.StateSpace, n_p: int, n_y: int, n_u: int, blocks, **kw) -> tuple[ct.StateSpace, _Design, list]:
    """The static-multiplier (or nominal) synthesis of ``plant``, split in two halves when it has a channel symmetry.

    With a symmetry (:func:`~.symmetry.find_split`) each half is prepared and solved on its own and the two
    controllers are joined; the certified gamma is the larger of the two (a block-diagonal certificate of the
    whole), and so is gamma_opt (the invariant optimum of the whole is the larger half's).
    """
    one_block = blocks is None or (len(blocks) == 1 and blocks[0][1] == "real_scalar")
    split = find_split(plant, n_p, n_y, n_u) if one_block else None
    if split is None:
        sp = prepare(plant, n_p, n_y, n_u, blocks=blocks)
        d = _synthesize(sp, blocks=blocks, **kw)
        return sp.controller(*d.matrices), d, list(sp.notes) + list(d.notes)
    halves, controllers, notes = [], [], []
    for name, half, (hp, hy, hu) in zip(("even", "odd"), split.halves, split.sizes):
        hblocks = ((hp, "real_scalar"),) if n_p else None
        sp = prepare(half, hp, hy, hu, blocks=hblocks)
        est = {"estimate": halves[0].gamma} if halves and n_p else {}
        d = _synthesize(sp, blocks=hblocks, **{**kw, "what": f"{kw['what']}, {name} half"}, **est)
        halves.append(d)
        controllers.append(sp.controller(*d.matrices))
        notes.extend(f"{name} half: {note}" for note in sp.notes + d.notes)
    e, o = halves
    notes.append(f"channel symmetry: solved as two problems of {split.halves[0].nstates} and "
                 f"{split.halves[1].nstates} states (gamma_opt {e.gamma_opt:.6g} and {o.gamma_opt:.6g})")
    multiplier = {}
    if e.multiplier:
        multiplier = {k: split.multiplier(e.multiplier[k], o.multiplier[k]) for k in e.multiplier}
    worst = {k: max(e.worst[k], o.worst[k]) for k in e.worst}
    solver = e.solver if e.solver == o.solver else f"{e.solver} / {o.solver}"
    gamma_opt = max(e.gamma_opt, o.gamma_opt) if np.isfinite(e.gamma_opt + o.gamma_opt) else float("nan")
    joined = _Design({}, np.zeros((0, 0)), gamma_opt, max(e.gamma, o.gamma), solver,
                     tuple(a + b for a, b in zip(e.times, o.times)), worst, (), max(e.conditioning, o.conditioning),
                     multiplier)
    return split.controller(*controllers), joined, notes


def _transpose(G: ct.StateSpace) -> ct.StateSpace:
    A, B, C, D = abcd(G)
    return state_space(A.T, C.T, B.T, D.T)


def _dual_is_better(P: ct.StateSpace, n_y: int, n_u: int) -> bool:
    """Whether D21 is rank-deficient while D12 has full column rank (then the transposed problem is regular in D21)."""
    _, _, _, D = abcd(P)
    n_w, n_z = P.ninputs - n_u, P.noutputs - n_y
    D12, D21 = D[:n_z, n_w:], D[n_z:, :n_w]

    def full(M: np.ndarray, r: int) -> bool:
        return M.size > 0 and np.linalg.matrix_rank(M, 1e-9 * max(1.0, float(np.abs(M).max()))) == r

    return not full(D21, n_y) and full(D12, n_u)


def _verify_closed_loop(cl: ct.StateSpace, gamma: float, tol: float, what: str) -> tuple[float, float]:
    worst_pole = max_real_pole(cl)
    if not worst_pole < 0:
        raise SynthesisError(
            f"{what}: the reconstructed controller does not stabilize the plant (closed-loop pole with real part "
            f"{worst_pole:.3g}); the LMI solution is too ill-conditioned: raise gamma_margin"
        )
    norm, _ = hinf_norm(cl)
    if not norm <= gamma * (1.0 + tol):
        raise SynthesisError(
            f"{what}: the closed-loop H-infinity norm {norm:.6g} exceeds the certified gamma {gamma:.6g}; "
            "the reconstruction lost accuracy: raise gamma_margin"
        )
    return norm, worst_pole


# ----------------------------------------------------------------------------- robust (Theorem 2)


def robust_lmi_synthesis(
    P: ct.StateSpace,
    n_y: int,
    n_u: int,
    structure: BlockStructure,
    *,
    time_varying: bool = True,
    gamma_margin: float = 0.01,
    eps: float = 1e-9,
    solver_options: Mapping[str, Mapping] | None = None,
    norm_tolerance: float = 1e-3,
    absorb_weight: bool = True,
    check: bool = True,
    n_grid: int = 21,
    mu: bool = True,
    multipliers: str = "static",
    multiplier_poles: Sequence[complex] | None = None,
) -> LMIResult:
    """Robust H-infinity synthesis against a disturbance-filter uncertainty (Theorem 2, static or dynamic D/G).

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant with inputs ``[p; w; u]`` and outputs ``[q; z; y]``:
        the uncertainty channels come first (``p = Delta q``, normalized so that
        ``|delta| <= 1``), in block order. The uncertainty must sit in a
        stable filter that neither u nor the other states drive, as in the
        paper's eq. (10). The states need not be ordered: the filter states
        are found from the sparsity of A and C_q, and the structure is checked.
    n_y, n_u : int
        Measurements and controls.
    structure : BlockStructure
        Blocks of Delta (real_scalar, complex_scalar or complex_full), ``structure.n_w``
        entries of p and ``structure.n_z`` of q. No performance block: the
        performance channel is ``w -> z``.
    time_varying : bool
        Whether the guarantee asked for is against time-varying delta. Static
        multipliers certify it either way. With ``False`` the result notes
        that it is conservative for constant delta (``check`` measures how much).
    gamma_margin, eps, solver_options, norm_tolerance, absorb_weight
        As in :func:`hinf_lmi`.
    check : bool
        Re-check robust performance independently (grid over delta and mixed
        mu, :func:`~maglev_cli.synthesis.lmi.check.robust_performance_check`).
        A failed check raises.
    n_grid : int
        Grid points on [-1, 1] per block for the check.
    mu : bool
        Include the mixed-mu analysis in the check.
    multipliers : {"static", "dynamic"}
        ``static``: eq. (6). ``dynamic``: frequency-dependent D/G multipliers
        (:mod:`.lmi_dynamic`), valid for constant delta only, so they need
        ``time_varying=False``; the controller then has the multiplier's states too.
    multiplier_poles : sequence, optional
        Basis poles ``a`` of the dynamic multiplier, rad/s (``a / (s + a)`` for a
        real ``a > 0``; a complex ``a`` adds its conjugate pair). Default: one pole at
        the uncertain filter's natural frequency.

    Returns
    -------
    LMIResult
        ``gamma`` is the certified robust level; ``closed_loop_norm`` is the norm
        at ``delta = 0``. ``check`` carries the independent verification, and
        ``multiplier`` the D and G of eq. (6) (dynamic: also ``poles`` and the basis,
        see :func:`~.lmi_dynamic.multiplier_response`).

    Raises
    ------
    SynthesisError
        Structure not of Theorem 2's form, infeasible or inaccurate LMIs, LMIs
        violated at the solution, nominal closed loop unstable or above gamma,
        or a failed independent check.
    """
    t0 = time.perf_counter()
    if not isinstance(structure, BlockStructure) or not structure.blocks:
        raise SynthesisError("robust_lmi_synthesis needs a non-empty BlockStructure of the uncertainty channels")
    if structure.n_w != structure.n_z or any(b.kind == "complex_full" and b.n_w != b.n_z for b in structure.blocks):
        raise SynthesisError("static D/G multipliers need square uncertainty blocks")
    n_p = structure.n_w
    what = "robust LMI synthesis (Theorem 2)"
    blocks = tuple((b.n_w, b.kind) for b in structure.blocks)
    dynamic = lmi_dynamic.dynamic_multiplier(multipliers, multiplier_poles, time_varying, blocks)
    absorbed = absorb_control_weight(P, n_p, n_y, n_u) if absorb_weight else None
    mult = None
    if dynamic is not None:
        sp = prepare(absorbed.plant if absorbed else P, n_p, n_y, n_u, blocks=blocks)
        mult, sp = dynamic.on(sp)  # the multiplier's filter states join the disturbance filter
        d = _synthesize(sp, gamma_margin=gamma_margin, eps=eps, solver_options=solver_options, what=what,
                        blocks=blocks, multiplier=mult)
        K, notes = sp.controller(*d.matrices), list(sp.notes)
    else:
        K, d, notes = _design(absorbed.plant if absorbed else P, n_p, n_y, n_u, blocks, gamma_margin=gamma_margin,
                              eps=eps, solver_options=solver_options, what=what)
    if absorbed:
        K = absorbed.controller(K)
    M = lower_lft(P, K, n_y, n_u)  # [p; w] -> [q; z]
    nominal = close_uncertainty(M, n_p, np.zeros((n_p, n_p)))
    norm, worst_pole = _verify_closed_loop(nominal, d.gamma, norm_tolerance, what)
    if dynamic is not None:
        notes.append(dynamic.note(mult))
    else:
        notes.append("static D/G multipliers: gamma bounds the L2 gain for every time-varying delta(t) in [-1, 1]")
    if not time_varying and dynamic is None:
        notes.append("constant delta asked for: the static-multiplier certificate is conservative for it")
    result_check = None
    if check:
        result_check = robust_performance_check(M, structure, d.gamma, n_grid=n_grid, mu=mu, tol=norm_tolerance)
        if not result_check.passed:
            raise SynthesisError(
                f"{what}: the independent robust-performance check failed at gamma = {d.gamma:.6g} "
                f"(worst grid norm {result_check.worst_norm:.6g} at delta = {result_check.worst_delta}, "
                f"all stable: {result_check.all_stable}, mu lower bound {result_check.mu_lower_peak:.4g}); "
                "the LMI solution is not trustworthy: raise gamma_margin or rescale the problem"
            )
        if mu and result_check.mu_upper_peak > 1 + norm_tolerance:
            notes.append(f"mixed-mu upper bound {result_check.mu_upper_peak:.4g} > 1 (the mu bound is conservative "
                         "here; the grid and the certificate hold)")
    return LMIResult(K, d.gamma, d.gamma_opt, norm, worst_pole, d.worst, d.solver, d.times,
                     time.perf_counter() - t0, multiplier=d.multiplier, conditioning=d.conditioning,
                     check=result_check, notes=tuple(notes))
