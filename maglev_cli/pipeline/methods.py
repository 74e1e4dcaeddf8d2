"""The registry of design methods: spec method name -> synthesis -> what later stages know of it.

One :class:`DesignMethod` per ``method`` value of a spec design; the spec's
settings classes (:data:`maglev_cli.spec.DESIGN_SETTINGS`) and this table
have the same keys (a test checks it). :func:`synthesize` dispatches through
it; ``maglev analyze`` asks it whether a stored design is verified by mu and
whether it is an LMI design.

Each synthesis is verified here on the unscaled plant (the full-order
controller's mu, where the spec has an uncertainty structure); the synthesis
modules check their own assumptions and closed loops.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import control as ct
import numpy as np

from maglev_cli.errors import AnalysisError, SpecError, SynthesisError
from maglev_cli.model.build import build_generalized_plant, disturbance_filters
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.model.plants import PlantModel
from maglev_cli.progress import Progress
from maglev_cli.results import DesignResult, ShapedLoop
from maglev_cli.spec import Spec
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.lmi.check import robust_performance_check
from maglev_cli.synthesis.lmi.design import lmi_design, uncertainty_structure
from maglev_cli.synthesis.loopshape import loop_shaping_1dof, loop_shaping_2dof
from maglev_cli.synthesis.musyn.dk import dk_iteration
from maglev_cli.synthesis.scaling import hinf_channel_scaling
from maglev_cli.systems import lower_lft
from maglev_cli.verification.robustness import loop_shaping_controller, verify_controller


@dataclass(frozen=True)
class MethodInputs:
    """What a design method is given.

    Attributes
    ----------
    spec : Spec
        The validated spec.
    name : str
        The design's key.
    settings : design settings
        The design's spec entry (``spec.designs[name]``).
    gp : GeneralizedPlant or None
        The design's generalized plant (mu and LMI methods).
    plant : PlantModel
        The nominal plant (loop-shaping methods).
    systems : dict of str to control.StateSpace
        The weights by name, with the design's overrides.
    grid : dict
        Frequency-grid settings of the spec's ``analysis`` section.
    progress : callable
        Progress channel.
    """

    spec: Spec
    name: str
    settings: object
    gp: GeneralizedPlant | None
    plant: PlantModel
    systems: Mapping[str, ct.StateSpace]
    grid: Mapping[str, object]
    progress: Progress


@dataclass(frozen=True)
class DesignMethod:
    """One design method.

    Attributes
    ----------
    name : str
        The spec's ``method`` value.
    synthesize : callable
        ``MethodInputs -> DesignResult`` (full-order controller, verified).
    uses_interconnection : bool
        Whether it designs on the spec's generalized plant (else on the plant and its weights).
    verified_by_mu : bool
        Whether its controllers are verified by mu of the spec's structure when the spec has one (loop shaping:
        through the feedback part, :func:`maglev_cli.verification.robustness.loop_shaping_controller`).
    lmi : bool
        Whether it is an LMI method (``maglev analyze`` re-checks it at its gamma).
    """

    name: str
    synthesize: Callable[[MethodInputs], DesignResult]
    uses_interconnection: bool
    verified_by_mu: bool
    lmi: bool = False


def _verify_full(inp: MethodInputs, K: ct.StateSpace):
    return verify_controller(inp.gp, K, "full", **inp.grid)


def _hinf_riccati(inp: MethodInputs) -> DesignResult:
    design, gp = inp.settings, inp.gp

    def k_step(P, check: bool = True, gamma=design.gamma, margin=design.gamma_margin, tol=design.gamma_tolerance):
        return hinf_synthesis(P, gp.n_y, gp.n_u, gamma, gamma_margin=margin, gamma_tolerance=tol,
                              max_bisection_steps=design.max_bisection_steps, check=check)

    h = k_step(gp.system)
    h, scaling_attrs, scaling_messages = hinf_channel_scaling(
        gp.system, gp.structure, gp.n_y, gp.n_u, h, design.scale_channels,
        k_step=lambda P: k_step(P, check=False),
        gamma_of=lambda P: k_step(P, check=False, gamma="optimal", margin=0.0, tol=2e-2).gamma_optimal,
        names=[b.name for b in gp.structure.blocks] if gp.structure is not None else None,
    )
    for m in scaling_messages:
        inp.progress(f"  {m}")
    inp.progress(
        f"  gamma {h.gamma:.5g} (optimum {h.gamma_optimal if h.gamma_optimal else float('nan'):.5g} by the Riccati "
        f"conditions, {h.bisection_steps} candidates), achieved closed-loop norm {h.closed_loop_norm:.5g}, "
        f"K order {h.controller.nstates}"
    )
    for note in h.notes:
        inp.progress(f"  {note}")
    verification = {"full": _verify_full(inp, h.controller)} if gp.structure is not None else {}
    attrs = {"gamma_optimal": h.gamma_optimal, "closed_loop_norm": h.closed_loop_norm,
             "gamma_search_steps": h.bisection_steps, **scaling_attrs}
    return DesignResult(inp.name, design.method, h.gamma, h.controller, attrs=attrs, verification=verification,
                        messages=tuple(scaling_messages))


def _dk_iteration(inp: MethodInputs) -> DesignResult:
    design = inp.settings
    iterations, best, messages = dk_iteration(inp.gp, design, lambda K: _verify_full(inp, K), inp.progress)
    chosen = iterations[best]  # dk_iteration printed each message once, when it happened
    inp.progress(iteration_table(iterations, best))
    attrs = {
        "best_iteration": best + 1,
        "n_iterations": len(iterations),
        "mu_peak": chosen.mu_peak,
        "first_gamma": design.first_gamma if design.first_gamma != "optimal" else -1.0,
        "scalings": design.scalings,
    }
    return DesignResult(
        inp.name, design.method, chosen.gamma, chosen.controller, attrs=attrs,
        iterations=tuple(iterations), verification={"full": chosen.verification}, messages=tuple(messages),
    )


def _lmi(inp: MethodInputs) -> DesignResult:
    design = inp.settings
    filters = disturbance_filters(inp.spec, inp.name)
    time_varying = any(f.time_varying for f in filters.values()) if filters else True
    if getattr(design, "time_varying", None) is not None:
        time_varying = design.time_varying
    if getattr(design, "multipliers", "static") == "dynamic" and time_varying:
        raise SpecError(f"designs.{inp.name}.time_varying", "dynamic multipliers hold for constant delta only; set "
                        "time_varying: false (or use multipliers: static for time-varying delta)")
    return lmi_design(inp.name, design, inp.gp, time_varying, inp.progress)


def _loop_shaping(inp: MethodInputs) -> DesignResult:
    """One- or two-degree-of-freedom loop shaping; the module re-checks the loop and the achieved norm."""
    design, systems = inp.settings, inp.systems
    W1 = systems[design.W1] if design.W1 else None
    W2 = systems[design.W2] if design.W2 else None
    G = inp.plant.system
    if design.method == "loop_shaping":
        r = loop_shaping_1dof(G, W1, W2, gamma_factor=design.gamma_factor)
        attrs = {"gamma_min": r.gamma_min, "epsilon_max": r.epsilon_max}
        two_dof = False
    else:
        r = loop_shaping_2dof(
            G, W1, systems[design.Mo], design.rho, W2=W2,
            gamma_factor=design.gamma_factor, max_bisection_steps=design.max_bisection_steps,
        )
        attrs = {
            "gamma_min": r.gamma_min, "epsilon_max": r.epsilon_max, "gamma_optimal": r.gamma_optimal,
            "rho": design.rho, "model_matching_error": r.model_matching_error, "Wi": np.asarray(r.Wi),
        }
        two_dof = True
    attrs.update(closed_loop_norm=r.closed_loop_norm, closed_loop_max_real_pole=r.closed_loop_max_real_pole)
    inp.progress(
        f"  gamma_min {r.gamma_min:.4f} (epsilon_max {r.epsilon_max:.4f}), gamma {r.gamma:.4f}, "
        f"achieved {r.closed_loop_norm:.4f}, K order {r.controller.nstates}"
    )
    parts = ShapedLoop(r.plant, r.W1, r.W2, r.shaped_plant, r.shaped_controller, getattr(r, "reference_model", None))
    verification, messages = {}, ()
    if inp.gp is not None and inp.gp.structure is not None:
        # verified like every other design when the spec has an uncertainty structure (the feedback part)
        try:
            K_gp = loop_shaping_controller(inp.gp, G, r.controller, two_dof)
        except AnalysisError as exc:
            messages = (f"no mu verification: {exc}",)
            inp.progress(f"  warning: {messages[0]}")
        else:
            verification["full"] = _verify_full(inp, K_gp)
            inp.progress(f"  mu {verification['full'].mu_peak:.4f} (lower {verification['full'].mu_lower_peak:.4f})")
    return DesignResult(inp.name, design.method, r.gamma, r.controller, attrs=attrs, two_dof=two_dof,
                        loop_shaping=parts, verification=verification, messages=messages)


METHODS: dict[str, DesignMethod] = {m.name: m for m in (
    DesignMethod("hinf_riccati", _hinf_riccati, uses_interconnection=True, verified_by_mu=True),
    DesignMethod("dk_iteration", _dk_iteration, uses_interconnection=True, verified_by_mu=True),
    DesignMethod("hinf_lmi", _lmi, uses_interconnection=True, verified_by_mu=True, lmi=True),
    DesignMethod("robust_lmi", _lmi, uses_interconnection=True, verified_by_mu=True, lmi=True),
    # Loop shaping designs on the plant; with an uncertainty structure its feedback part is verified by mu too.
    DesignMethod("loop_shaping", _loop_shaping, uses_interconnection=False, verified_by_mu=True),
    DesignMethod("loop_shaping_2dof", _loop_shaping, uses_interconnection=False, verified_by_mu=True),
)}
"""Every design method by its spec name."""


def synthesize(inputs: MethodInputs) -> DesignResult:
    """Run the synthesis the design's ``method`` names (full-order controller, verified).

    Parameters
    ----------
    inputs : MethodInputs
        The design's settings, plant, generalized plant, weights and grid.

    Returns
    -------
    DesignResult
        The full-order design with its verification and method attrs.

    Raises
    ------
    SynthesisError
        For a method without an entry in :data:`METHODS` (a spec/registry mismatch).
    """
    method = METHODS.get(inputs.settings.method)
    if method is None:
        raise SynthesisError(f"design {inputs.name!r}: method {inputs.settings.method!r} is not implemented")
    return method.synthesize(inputs)


def iteration_table(iterations, best: int) -> str:
    """The D-K iterations as a text table (k, gamma, mu bounds, D orders, K order, time).

    Parameters
    ----------
    iterations : sequence of IterationResult
        The D-K iterations in order.
    best : int
        Index of the chosen iteration (marked with ``*``).

    Returns
    -------
    str
        The table, one line per iteration.
    """
    lines = ["  k   gamma    mu upper  mu lower  at rad/s   D orders   K order  time s"]
    for i, it in enumerate(iterations):
        v = it.verification
        mark = " *" if i == best else ""
        lines.append(
            f"  {it.k:<3d} {it.gamma:<8.4f} {v.mu_peak:<9.4f} {v.mu_lower_peak:<9.4f} {v.mu_peak_omega:<10.4g} "
            f"{str(list(it.d_order)):<10} {it.controller.nstates:<8d} {it.time_s:.2f}{mark}"
        )
    return "\n".join(lines)


def zeta_check(spec: Spec, name: str, plant: PlantModel, result: DesignResult, zeta: float, progress: Progress) -> dict:
    """The LMI design's robust-performance re-check with the filters' damping set to ``zeta`` (``check_zeta``).

    Parameters
    ----------
    spec : Spec
        The validated spec.
    name : str
        The design's key.
    plant : PlantModel
        The nominal plant.
    result : DesignResult
        The LMI design (its controller and certified gamma).
    zeta : float
        The damping the filters are set to for the re-check.
    progress : callable
        Progress channel.

    Returns
    -------
    dict
        ``check_zeta_*`` attrs: worst grid norm, RP mu bounds, all stable, passed.
    """
    gp = build_generalized_plant(spec, plant, name, {"zeta": zeta})
    M = lower_lft(gp.system, result.controller, gp.n_y, gp.n_u)
    c = robust_performance_check(M, uncertainty_structure(name, gp), result.gamma,
                                 n_grid=getattr(spec.designs[name], "check_grid", 21))
    progress(f"  with zeta = {zeta:g}: constant-delta grid worst {c.worst_norm:.5g} (gamma {result.gamma:.5g}), "
             f"RP mu at gamma {c.mu_upper_peak:.4f} (lower {c.mu_lower_peak:.4f}), all stable: {c.all_stable}")
    return {"check_zeta": zeta, "check_zeta_worst_grid_norm": float(c.worst_norm),
            "check_zeta_rp_mu_upper": float(c.mu_upper_peak), "check_zeta_rp_mu_lower": float(c.mu_lower_peak),
            "check_zeta_all_stable": bool(c.all_stable), "check_zeta_passed": bool(c.passed)}
