"""Stages after synthesis: reduction, discretization, simulation.

Each stage takes the design's controller (and the generalized plant for the
re-verification), returns new controllers with their verification, and
records what went wrong as messages instead of storing a bad controller: a
reduction that destabilizes the loop leaves the design without a reduced
controller (the full one goes on to discretization), and says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import control as ct
import numpy as np

from maglev_cli.errors import MaglevError, ReductionError, SpecError
from maglev_cli.model.build import plant_with_parameters
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.model.plants import build_plant_model
from maglev_cli.post.discretize import sampled_data_loop, tustin
from maglev_cli.post.reduce import hankel_singular_values, reduce_system
from maglev_cli.post.simulate import simulate_loop
from maglev_cli.progress import Progress
from maglev_cli.results import ShapedLoop, SimulationResult, VerificationResult
from maglev_cli.spec import DiscretizeSpec, ReduceSpec, Spec
from maglev_cli.post.loopshape_reduction import reduce_loop_shaping
from maglev_cli.verification.robustness import verify_controller
from maglev_cli.verification.sampled import verify_discrete


@dataclass(frozen=True)
class DiscretizationResult:
    """A discrete controller with its sampled-data verification.

    Attributes
    ----------
    controller : control.StateSpace
        The Tustin discretization (attr ``dt``).
    verification : VerificationResult or None
        Mu on the unit circle of the sampled-data loop (None without a generalized plant: loop shaping).
    attrs : dict
        ``dt``, ``method``, ``prewarp``, ``order``, ``sampled_loop_max_abs_pole``, ``sampled_loop_stable``.
    messages : tuple of str
        Disagreements between the plant loop and the generalized-plant loop.
    """

    controller: ct.StateSpace
    verification: VerificationResult | None
    attrs: Mapping[str, object] = field(default_factory=dict)
    messages: tuple[str, ...] = ()


@dataclass(frozen=True)
class ReductionStageResult:
    """A reduced controller with its verification, or the reason there is none."""

    controller: ct.StateSpace | None
    verification: VerificationResult | None
    attrs: Mapping[str, object] = field(default_factory=dict)
    messages: tuple[str, ...] = ()


def reduce_stage(
    gp: GeneralizedPlant,
    plant: ct.StateSpace,
    K: ct.StateSpace,
    rspec: ReduceSpec,
    grid: Mapping[str, object],
    progress: Progress,
) -> ReductionStageResult:
    """Reduce K to ``rspec.order``, or to the lowest order whose re-verified mu is within ``rspec.mu_budget``."""
    hsv = hankel_singular_values(K)
    base = {"method": rspec.method, "hsv": np.asarray(hsv)}
    if rspec.order is not None:
        orders = [rspec.order]
    else:
        base["mu_budget"] = float(rspec.mu_budget)
        orders = list(range(1, K.nstates))
    tried = []
    for order in orders:
        if order >= K.nstates:
            msg = f"reduce.order {order} is not below the controller order {K.nstates}; nothing to reduce"
            return ReductionStageResult(None, None, base, (msg,))
        try:
            r = reduce_system(K, rspec.method, order, plant=plant)
        except ReductionError as exc:
            tried.append(f"order {order}: {exc}")
            continue
        v = verify_controller(gp, r.system, "reduced", **grid)
        if not v.closed_loop_stable:
            tried.append(f"order {order}: closed loop unstable")
            continue
        if rspec.mu_budget is not None and v.mu_peak > rspec.mu_budget:
            tried.append(f"order {order}: mu {v.mu_peak:.4f} above the budget {rspec.mu_budget}")
            continue
        progress(f"  reduced {K.nstates} -> {r.order} states ({rspec.method}): mu {v.mu_peak:.4f}")
        attrs = {**base, "order": int(r.order), "error_bound": r.error_bound, "error_on_grid": r.error_on_grid}
        return ReductionStageResult(r.system, v, {k: v_ for k, v_ in attrs.items() if v_ is not None}, tuple())
    why = "; ".join(tried[-3:]) if tried else "no order tried"
    target = f"order {rspec.order}" if rspec.order is not None else f"mu_budget {rspec.mu_budget}"
    msg = (
        f"reduction ({rspec.method}, {target}) found no usable controller ({why}); keeping the full controller. "
        "Raise reduce.order or reduce.mu_budget, or try another reduce.method"
    )
    progress(f"  warning: {msg}")
    return ReductionStageResult(None, None, base, (msg,))


def reduce_loop_shaping_stage(parts: ShapedLoop, rspec: ReduceSpec, progress: Progress) -> ReductionStageResult:
    """Reduce a loop-shaping controller's shaped-plant part (weights kept outside), as the stage paper does.

    Parameters
    ----------
    parts : ShapedLoop
        The loop-shaping design's plant, weights, shaped plant and shaped controller.
    rspec : ReduceSpec
        ``method`` and ``order`` (of the shaped-plant controller).
    progress : callable
        Progress channel.

    Returns
    -------
    ReductionStageResult
        The reduced controller with the weights re-attached, or the reason there is none.
    """
    part = getattr(rspec, "part", None) or "shaped"
    try:
        r = reduce_loop_shaping(parts, rspec.method, rspec.order, part=part)
    except ReductionError as exc:
        msg = f"reduction ({rspec.method}, order {rspec.order}) failed ({exc}); keeping the full controller"
        progress(f"  warning: {msg}")
        return ReductionStageResult(None, None, {"method": rspec.method}, (msg,))
    attrs = {
        "method": rspec.method,
        "order": int(r.controller.nstates),
        "part": part,
        "hsv": np.asarray(r.core.hsv),
        "closed_loop_max_real_pole": float(r.closed_loop_max_real_pole),
    }
    if part == "shaped":
        attrs["core_order"] = int(r.core.order)
    else:  # closed-loop weighted reduction of the implemented controller (hsv: the weighted values)
        attrs["weighted_error_on_grid"] = float(r.core.error_on_grid)
        attrs["closed_loop_error"] = float(r.closed_loop_error)
        attrs["weighting"] = str(r.weighting)
    if r.core.error_bound is not None:
        attrs["error_bound"] = float(r.core.error_bound)
    if r.Wi is not None:
        attrs["Wi"] = np.asarray(r.Wi)
    progress(
        f"  reduced the shaped-plant controller to {r.core.order} states ({rspec.method}); "
        f"with the weights {r.controller.nstates} states" if part == "shaped" else
        f"  reduced the implemented controller to {r.controller.nstates} states ({rspec.method}, closed-loop "
        f"weighted to {'y' if r.weighting == 'y' else 'y and u'}); closed-loop change {r.closed_loop_error:.3g} of its peak"
    )
    return ReductionStageResult(r.controller, None, attrs, ())


def discretize_stage(
    gp: GeneralizedPlant,
    plant: ct.StateSpace,
    K: ct.StateSpace,
    dspec: DiscretizeSpec,
    grid: Mapping[str, object],
    progress: Progress,
    two_dof: bool = False,
) -> DiscretizationResult:
    """Tustin-discretize K and verify the sampled-data loop (plant by ZOH) on the unit circle.

    Parameters
    ----------
    gp : GeneralizedPlant or None
        The generalized plant (weights included) the discrete controller is verified on; None for a
        loop-shaping design (no mu: only the plant loop's stability is checked).
    plant : control.StateSpace
        The nominal plant (the plant-only sampled loop is checked too).
    K : control.StateSpace
        The continuous controller.
    dspec : DiscretizeSpec
        ``dt`` (s), ``prewarp`` (rad/s or None), ``method``.
    grid : dict
        Frequency-grid settings.
    progress : callable
        Progress channel.
    two_dof : bool
        The controller takes ``[r; y]`` (its feedback part closes the plant loop).

    Returns
    -------
    DiscretizationResult
        The discrete controller, its sampled-data verification, attrs and messages.
    """
    Kd = tustin(K, dspec.dt, dspec.prewarp)
    loop = sampled_data_loop(plant, Kd, dspec.dt, two_dof=two_dof)
    v = verify_discrete(gp, Kd, grid) if gp is not None else None
    messages = ()
    if v is not None and v.closed_loop_stable != loop.stable:
        messages = (
            f"sampled-data stability differs between the plant loop ({loop.stable}) and the generalized plant "
            f"loop ({v.closed_loop_stable}); check the weights' discretization",
        )
    attrs = {
        "dt": float(dspec.dt),
        "method": dspec.method,
        "prewarp": dspec.prewarp,
        "order": int(Kd.nstates),
        "sampled_loop_max_abs_pole": float(loop.max_abs_pole),
        "sampled_loop_stable": bool(loop.stable),
    }
    progress(
        f"  discrete (Tustin, dt = {dspec.dt * 1e6:.4g} us): sampled-data loop "
        f"{'stable' if loop.stable else 'UNSTABLE'} (max |z| {loop.max_abs_pole:.6f})"
        + (f", mu {v.mu_peak:.4f}" if v is not None else "")
    )
    return DiscretizationResult(Kd, v, {k: x for k, x in attrs.items() if x is not None}, messages)


def simulation_plants(spec: Spec, nominal: ct.StateSpace) -> dict[str, ct.StateSpace]:
    """The plant of each simulation case (nominal parameters with the case's changes)."""
    sim = spec.simulation
    out = {}
    for case, c in sim.cases.items():
        if not c.parameters:
            out[case] = nominal
            continue
        if spec.plant.model is None:  # an LTI form with named parameters (plant.parameters)
            out[case] = plant_with_parameters(spec, c.parameters, f"simulation.cases.{case}.parameters")
            continue
        try:
            out[case] = build_plant_model(spec.plant.model, {**spec.plant.parameters, **c.parameters}).system
        except SpecError as exc:
            raise SpecError(f"simulation.cases.{case}.{exc.key_path}", exc.problem) from None
    return out


def simulate_stage(
    spec: Spec,
    plants: Mapping[str, ct.StateSpace],
    controllers: Mapping[str, ct.StateSpace],
    progress: Progress,
    two_dof: bool = False,
) -> dict[str, SimulationResult]:
    """Simulate each requested controller level on each case's plant; names are ``<level>_<case>``."""
    sim = spec.simulation
    out: dict[str, SimulationResult] = {}
    for level in sim.controllers:
        K = controllers.get(level)
        if K is None:
            continue
        for case, G in plants.items():
            name = f"{level}_{case}"
            try:
                r = simulate_loop(
                    G, K, t_final=sim.t_final, n_points=sim.n_points,
                    input_disturbance=sim.input_disturbance, reference=sim.reference, name=name,
                    two_dof=two_dof, metrics_output=sim.metrics_output,
                )
            except MaglevError as exc:
                progress(f"  warning: simulation {name} failed: {exc}")
                continue
            out[name] = r
            a = r.attrs
            settling = a.get("settling_time", float("nan"))
            progress(
                f"  sim {name}: {'stable' if a.get('stable') else 'UNSTABLE'}, peak {a.get('peak', float('nan')):.4g}, "
                f"settling {'-' if settling != settling else f'{settling:.4g} s'}"
            )
    return out
