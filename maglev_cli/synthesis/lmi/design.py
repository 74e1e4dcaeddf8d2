"""The LMI design methods of the spec (``hinf_lmi``, ``robust_lmi``): run, re-check, package.

``hinf_lmi`` designs for the performance channel ``w -> z`` with the uncertainty
channels closed at ``delta = 0`` (the paper's nominal design), and compares its
optimum with the Riccati optimum on the same plant. ``robust_lmi`` is Theorem 2
(:func:`~maglev_cli.synthesis.lmi.robust_lmi_synthesis`). Both results are then
checked the same way, independently of the LMIs: a grid over constant delta
(closed-loop H-infinity norms) and the mixed-mu robust-performance bounds at the
design's gamma (:mod:`.lmi_check`). That check is stored as the design's ``full``
verification: its mu is the robust-performance mu of ``diag(I, I/gamma) M``, so
a peak below 1 proves ``||w -> z|| < gamma`` for every constant delta.
"""

from __future__ import annotations

import control as ct
import numpy as np

from maglev_cli.errors import SynthesisError
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.progress import Progress
from maglev_cli.results import DesignResult, VerificationResult
from maglev_cli.uncertainty import BlockStructure
from maglev_cli.spec import HinfLMIDesign, RobustLMIDesign
from maglev_cli.systems import frequency_response, lower_lft, max_real_pole, sigma_max, state_space
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.lmi.check import RobustCheck, robust_performance_check
from maglev_cli.synthesis.lmi.robust import hinf_lmi, robust_lmi_synthesis


def uncertainty_structure(name: str, gp: GeneralizedPlant, allow_empty: bool = False) -> BlockStructure:
    """The blocks of Delta without the performance block (which must be the last one).

    LMI designs measure performance by the H-infinity norm ``w -> z`` of the
    channels after the uncertainty channels (gamma); the performance block of the
    spec marks those channels for the mu analysis.

    Parameters
    ----------
    name : str
        Design name, for messages.
    gp : GeneralizedPlant
        The generalized plant with its block structure (or none: no uncertainty).
    allow_empty : bool
        Return an empty structure when there is no uncertainty block (the nominal
        ``hinf_lmi`` design) instead of raising.

    Returns
    -------
    BlockStructure
        The uncertainty blocks (the performance block dropped).

    Raises
    ------
    SynthesisError
        If the performance block is not the only, last one, or no other block is left
        (and ``allow_empty`` is False).
    """
    if gp.structure is None:
        if allow_empty:
            return BlockStructure.of([])
        raise SynthesisError(f"design {name!r}: no uncertainty structure (add a disturbance_filter system to the "
                             "interconnection)")
    blocks = gp.structure.blocks
    perf = tuple(gp.performance_blocks)
    if len(perf) > 1 or (perf and perf[0] != len(blocks) - 1):
        raise SynthesisError(f"design {name!r}: LMI designs take one performance block, the last in 'uncertainty'")
    unc = blocks[:-1] if perf else blocks
    if not unc and not allow_empty:
        raise SynthesisError(f"design {name!r}: no uncertainty block besides the performance block (add a "
                             "disturbance_filter system to the interconnection)")
    return BlockStructure.of(list(unc))


def _nominal_plant(gp: GeneralizedPlant, structure: BlockStructure) -> ct.StateSpace:
    """P with the uncertainty channels removed (delta = 0)."""
    n_p, n_q = structure.n_w, structure.n_z
    P = gp.system
    return state_space(P.A, np.asarray(P.B)[:, n_p:], np.asarray(P.C)[n_q:], np.asarray(P.D)[n_q:, n_p:])


def verification_from_check(gp: GeneralizedPlant, structure: BlockStructure, K: ct.StateSpace,
                            check: RobustCheck) -> VerificationResult:
    """The robust-performance check as a :class:`VerificationResult` (mu of ``diag(I, I/gamma) F_l(P, K)``).

    Parameters
    ----------
    gp : GeneralizedPlant
        The generalized plant.
    structure : BlockStructure
        The uncertainty blocks without the performance block.
    K : control.StateSpace
        The controller.
    check : RobustCheck
        Its robust-performance check (run with the mu analysis, so ``omega`` is set).

    Returns
    -------
    VerificationResult
        Level ``"full"``: closed-loop stability, the check's mu bounds and
        ``sigma_max`` of ``diag(I, I/gamma) F_l(P, K)`` on the check's grid.
    """
    M = lower_lft(gp.system, K, gp.n_y, gp.n_u)
    n_q = structure.n_z
    rows = np.concatenate([np.ones(n_q), np.full(M.noutputs - n_q, 1.0 / check.gamma)])
    H = rows[:, None, None] * frequency_response(M, check.omega)
    worst = max_real_pole(M)
    return VerificationResult(
        level="full",
        closed_loop_stable=bool(worst < -1e-9),
        closed_loop_max_real_pole=float(worst),
        omega=check.omega,
        mu_upper=check.mu_upper,
        mu_lower=check.mu_lower,
        sigma_max=sigma_max(H),
    )


def lmi_design(
    name: str,
    design: HinfLMIDesign | RobustLMIDesign,
    gp: GeneralizedPlant,
    time_varying: bool,
    progress: Progress,
) -> DesignResult:
    """Run the LMI synthesis of ``design`` on ``gp`` and re-check it.

    Parameters
    ----------
    name : str
        Design name, for messages and the result.
    design : HinfLMIDesign or RobustLMIDesign
        The design entry of the spec.
    gp : GeneralizedPlant
        The generalized plant (must carry the uncertainty structure).
    time_varying : bool
        Whether the spec's disturbance filter asks for a guarantee against
        time-varying delta (``disturbance_filter.time_varying``).
    progress : callable
        Called with one progress line at a time.

    Returns
    -------
    DesignResult
        The controller, its gamma, attributes (optimum, grid and mu checks,
        solver timings) and the ``full`` verification.

    Raises
    ------
    SynthesisError
        Without an uncertainty structure, or when the synthesis fails.
    """
    nominal = isinstance(design, HinfLMIDesign)
    if gp.structure is None and not nominal:
        raise SynthesisError(f"design {name!r}: {design.method} needs the uncertainty structure of a disturbance "
                             "filter (a disturbance_filter system in the interconnection)")
    structure = uncertainty_structure(name, gp, allow_empty=nominal)
    opts = design.solver_options or None
    attrs: dict[str, object] = {}
    notes: list[str] = []
    if nominal:
        Pn = _nominal_plant(gp, structure)
        r = hinf_lmi(Pn, gp.n_y, gp.n_u, gamma_margin=design.gamma_margin, solver_options=opts,
                     absorb_weight=design.absorb_weight)
        # The same plant by Riccati equations (issue target: the LMI optimum within 2 %), when the Riccati route
        # applies: singular problems (rank-deficient D12 or D21) have none, and the LMI design stands alone.
        try:
            ric = hinf_synthesis(Pn, gp.n_y, gp.n_u, check=False).gamma_optimal
        except SynthesisError as exc:
            ric = None
            notes.append(f"no Riccati comparison: {exc}")
        if ric is not None:
            attrs.update(gamma_riccati=float(ric), lmi_vs_riccati=float(r.gamma_optimal / ric - 1.0))
            versus = f"Riccati {ric:.5g}, {attrs['lmi_vs_riccati']:+.3%}"
        else:
            versus = "no Riccati optimum"
        progress(f"  LMI gamma_opt {r.gamma_optimal:.5g} ({versus}), "
                 f"solves {', '.join(f'{t:.1f}' for t in r.solve_times_s)} s")
        M = lower_lft(gp.system, r.controller, gp.n_y, gp.n_u)
        check = robust_performance_check(M, structure, r.gamma, n_grid=design.check_grid)
    else:
        r = robust_lmi_synthesis(
            gp.system, gp.n_y, gp.n_u, structure, time_varying=time_varying,
            gamma_margin=design.gamma_margin, solver_options=opts, absorb_weight=design.absorb_weight,
            n_grid=design.check_grid, **_multiplier_kwargs(design),
        )
        check = r.check
        progress(f"  robust LMI gamma_opt {r.gamma_optimal:.5g}, solves "
                 f"{', '.join(f'{t:.1f}' for t in r.solve_times_s)} s ({r.solver})")
    attrs.update(
        gamma_optimal=float(r.gamma_optimal),
        closed_loop_norm=float(r.closed_loop_norm),  # at delta = 0
        worst_grid_norm=float(check.worst_norm),  # constant delta on the grid
        worst_grid_delta=float(np.max(np.abs(check.worst_delta), initial=0.0)),
        check_passed=bool(check.passed),
        rp_mu_upper=float(check.mu_upper_peak),
        rp_mu_lower=float(check.mu_lower_peak),
        solver=r.solver,
        lmi_solve_time_s=float(max(r.solve_times_s)),
        lmi_total_time_s=float(r.time_s),
        time_varying=bool(time_varying),
        multipliers=getattr(design, "multipliers", "none"),
        conditioning=float(r.conditioning),
    )
    progress(
        f"  gamma {r.gamma:.5g}; delta = 0 norm {r.closed_loop_norm:.5g}; constant-delta grid worst "
        f"{check.worst_norm:.5g}; RP mu at gamma {check.mu_upper_peak:.4f} (lower {check.mu_lower_peak:.4f}); "
        f"K order {r.controller.nstates}"
    )
    verification = {"full": verification_from_check(gp, structure, r.controller, check)}
    return DesignResult(name, design.method, r.gamma, r.controller, attrs=attrs, verification=verification,
                        messages=tuple(r.notes) + tuple(notes))


def _multiplier_kwargs(design: RobustLMIDesign) -> dict:
    if design.multipliers == "static":
        return {}
    kw: dict[str, object] = {"multipliers": "dynamic"}
    if design.multiplier_poles is not None:
        kw["multiplier_poles"] = list(design.multiplier_poles)
    return kw
