"""One design from synthesis to its studies, and one published controller's analysis.

Stage order of a design: synthesis (through :mod:`maglev_cli.pipeline.methods`)
-> re-check at another filter damping (LMI designs with ``check_zeta``) ->
reduction -> discretization -> simulation -> the studies the spec asks for
(:mod:`maglev_cli.studies`). Stages return typed results; nothing here writes
files.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from maglev_cli.errors import MaglevError, SpecError
from maglev_cli.model.build import build_plant, build_systems, design_system_overrides, disturbance_filters
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.model.lti import lti_system
from maglev_cli.model.parametric import UncertainParameter
from maglev_cli.model.plants import PlantModel
from maglev_cli.pipeline.methods import METHODS, MethodInputs, synthesize, zeta_check
from maglev_cli.post.discretize import fast_pole_note
from maglev_cli.pipeline.stages import (discretize_stage, reduce_loop_shaping_stage, reduce_stage, simulate_stage,
                                        simulation_plants)
from maglev_cli.progress import Progress, quiet, timed
from maglev_cli.results import DesignResult, ReferenceResult
from maglev_cli.spec import AnalysisSpec, Spec
from maglev_cli.studies import DesignContext, Study, applicable
from maglev_cli.systems import lower_lft
from maglev_cli.verification.margins import design_margins
from maglev_cli.verification.robustness import closed_loop, loop_shaping_controller, verify_controller
from maglev_cli.verification.sampled import discrete_generalized_plant, verify_discrete
from maglev_cli.verification.worstcase import summary_line, worst_case_analysis
from maglev_cli.verification.requirements import evaluate_requirements


def grid_settings(analysis: AnalysisSpec) -> dict:
    """The frequency-grid keywords of :func:`maglev_cli.verification.robustness.verify_controller`.

    Parameters
    ----------
    analysis : AnalysisSpec
        The spec's ``analysis`` section.

    Returns
    -------
    dict
        ``omega_min``, ``omega_max`` (rad/s) and ``points_per_decade``.
    """
    return {
        "omega_min": analysis.omega_min,
        "omega_max": analysis.omega_max,
        "points_per_decade": analysis.points_per_decade,
    }


def controller_signal_names(gp: GeneralizedPlant | None, plant: PlantModel,
                            two_dof: bool = False) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The controller's input and output signal names, in the order of its columns and rows.

    Parameters
    ----------
    gp : GeneralizedPlant or None
        The generalized plant (its measurements are the inputs, its control signals the outputs).
    plant : PlantModel
        The plant (for loop-shaping designs without a generalized plant).
    two_dof : bool
        The controller takes ``[r; y]``.

    Returns
    -------
    inputs, outputs : tuple of str
        With a generalized plant: its measurement and control names; otherwise ``e_<output>`` per plant
        output (1-DOF) or ``r_<output>`` then ``<output>`` (2-DOF), and the plant's input names.
    """
    if gp is not None and not two_dof:
        return tuple(gp.output_names[gp.n_z:]), tuple(gp.input_names[gp.n_w:])
    outs = tuple(plant.output_names)
    inputs = tuple(f"r_{y}" for y in outs) + outs if two_dof else tuple(f"e_{y}" for y in outs)
    return inputs, tuple(plant.input_names)


def run_design(
    spec: Spec, name: str, gp: GeneralizedPlant | None, plant: PlantModel, progress: Progress = quiet
) -> DesignResult:
    """Synthesize, verify, reduce, discretize and simulate one design of the spec, then run its studies.

    Parameters
    ----------
    spec : Spec
        The validated spec.
    name : str
        The design's key in ``spec.designs``.
    gp : GeneralizedPlant or None
        The design's generalized plant (None for loop shaping without an interconnection).
    plant : PlantModel
        The nominal plant.
    progress : callable
        Progress channel (one line per stage).

    Returns
    -------
    DesignResult
        Controllers at every level, their verification, simulations, study records and stage times.
    """
    design = spec.designs[name]
    grid = grid_settings(spec.analysis)
    times: dict[str, float] = {}
    systems = build_systems(spec, design_system_overrides(spec, name), override_key=f"designs.{name}.systems")
    inputs = MethodInputs(spec, name, design, gp, plant, systems, grid, progress)
    with timed("synthesis", times, progress, label=f"{name}: synthesis ({design.method})"):
        result = synthesize(inputs)
    K = result.controller
    if getattr(design, "check_zeta", None) is not None and disturbance_filters(spec, name):
        with timed("check", times, progress, label=f"{name}: check at zeta = {design.check_zeta:g}"):
            result = replace(result, attrs={**result.attrs, **zeta_check(spec, name, plant, result, design.check_zeta,
                                                                         progress)})
    verification = dict(result.verification)
    messages = list(result.messages)
    changes: dict = {}
    if design.reduce is not None:
        with timed("reduction", times, progress, label=f"{name}: reduction"):
            if METHODS[design.method].uses_interconnection:
                red = reduce_stage(gp, plant.system, K, design.reduce, grid, progress)
            else:
                red = reduce_loop_shaping_stage(result.loop_shaping, design.reduce, progress)
        messages.extend(red.messages)
        if red.controller is not None:
            changes.update(reduced=red.controller, reduced_attrs=red.attrs)
            if red.verification is not None:
                verification["reduced"] = red.verification
            elif _shaped_with_mu(design, gp, result):
                with timed("reduction_mu", times, progress, label=f"{name}: reduced controller's mu"):
                    verification["reduced"] = verify_controller(
                        gp, loop_shaping_controller(gp, plant.system, red.controller, result.two_dof), "reduced",
                        **grid)
                progress(f"  reduced: mu {verification['reduced'].mu_peak:.4f}")
    if design.discretize is not None:
        source = changes.get("reduced") if design.discretize.controller == "reduced" else None
        source = source if source is not None else K
        with timed("discretization", times, progress, label=f"{name}: discretization"):
            disc = discretize_stage(gp if METHODS[design.method].uses_interconnection else None, plant.system,
                                    source, design.discretize, grid, progress, two_dof=result.two_dof)
        messages.extend(disc.messages)
        changes.update(discrete=disc.controller,
                       discrete_attrs={**disc.attrs, "source": "reduced" if source is not K else "full"})
        if disc.verification is not None:
            verification["discrete"] = disc.verification
        elif _shaped_with_mu(design, gp, result):  # the sampled-data check: ZOH generalized plant, the feedback part
            with timed("discretization_mu", times, progress, label=f"{name}: sampled-data mu"):
                vd = verify_discrete(gp, loop_shaping_controller(gp, plant.system, disc.controller, result.two_dof),
                                     grid)
            verification["discrete"] = vd
            progress(f"  discrete: mu {vd.mu_peak:.4f} on the unit circle")
            if vd.closed_loop_stable != disc.attrs.get("sampled_loop_stable"):
                messages.append(
                    f"sampled-data stability differs between the plant loop ({disc.attrs.get('sampled_loop_stable')}) "
                    f"and the generalized plant loop ({vd.closed_loop_stable}); check the weights' discretization")
        continuous, discrete = verification.get("reduced" if source is not K else "full"), verification.get("discrete")
        note = fast_pole_note(source, design.discretize.dt, continuous.mu_peak, discrete.mu_peak) \
            if continuous is not None and discrete is not None else None
        if note:
            messages.append(note)
            progress("  note: " + note)
    if spec.simulation is not None:
        with timed("simulation", times, progress, label=f"{name}: simulation"):
            controllers = {"full": K, "reduced": changes.get("reduced"), "discrete": changes.get("discrete")}
            changes["simulations"] = simulate_stage(
                spec, simulation_plants(spec, plant.system), controllers, progress, two_dof=result.two_dof
            )
    result = replace(result, verification=verification, messages=tuple(messages), **changes)
    for study in applicable(spec):
        if type(study).run_design is Study.run_design:
            continue  # a study without a per-design part (comparisons, sweeps): no stage, no time
        with timed(study.name, times, progress, label=f"{name}: {study.title}"):
            result = study.run_design(DesignContext(spec, name, plant, gp, result, progress))
    with timed("margins", times, progress, label=f"{name}: margins"):
        margins, notes = design_margins(plant.system, {"full": result.controller, "reduced": result.reduced,
                                                       "discrete": result.discrete},
                                        result.two_dof, plant.input_names, plant.output_names)
        result = replace(result, margins=margins, messages=tuple(result.messages) + tuple(notes))
        _margin_lines(margins, progress)
    if result.verification and gp is not None and gp.structure is not None:
        with timed("worst_case", times, progress, label=f"{name}: worst case"):
            result = _worst_case_stage(spec, design, gp, plant, result, progress)
    names_in, names_out = controller_signal_names(gp, plant, result.two_dof)
    result = replace(result, stage_times=dict(times), controller_input_names=names_in,
                     controller_output_names=names_out)
    return replace(result, verdict=evaluate_requirements(spec, name, result, plant.system))


def _shaped_with_mu(design, gp: GeneralizedPlant | None, result: DesignResult) -> bool:
    """A loop-shaping design verified by mu (the spec has an uncertainty structure that fits it)."""
    return not METHODS[design.method].uses_interconnection and gp is not None and "full" in result.verification


def parameter_ranges(spec: Spec, plant: PlantModel) -> dict[str, UncertainParameter]:
    """The uncertain physical parameters by the name of their real block (``delta_<name>``).

    Parameters
    ----------
    spec : Spec
        The validated spec.
    plant : PlantModel
        The plant (its nominal parameter values).

    Returns
    -------
    dict of str to UncertainParameter
        Empty where the spec declares none (or a parameter's nominal value is unknown).
    """
    nominal = dict(plant.parameters or {})
    nominal.update(getattr(spec.plant, "nominal_values", None) or {})
    uncertain = getattr(spec.plant, "uncertain", None) or spec.plant.uncertain_parameters
    out = {}
    for pname, bounds in uncertain.items():
        if pname not in nominal:
            continue
        try:
            out[f"delta_{pname}"] = UncertainParameter(pname, float(nominal[pname]), **bounds.bounds())
        except (MaglevError, TypeError, ValueError):
            continue  # the model build has refused a bad range already; no plain-words value then
    return out


def block_labels(spec: Spec) -> dict[str, str]:
    """How the worst-case lines name the spec's dynamic blocks given by kind (``input_multiplicative``, ...).

    Parameters
    ----------
    spec : Spec
        The validated spec.

    Returns
    -------
    dict of str to str
        Block name -> ``the input multiplicative block Delta_I`` (blocks of the plain kinds: absent).
    """
    plain = ("complex_scalar", "complex_full", "real_scalar")
    return {b.name: f"the {b.kind.replace('_', ' ')} block {b.name}" for b in spec.uncertainty if b.kind not in plain}


def _worst_cases(gp: GeneralizedPlant, levels, ranges, progress: Progress, labels=None):
    """Worst-case analysis of each ``level: (K_gp, verification)``; what cannot be computed becomes a note."""
    out, notes = {}, []
    for level, (K, v) in levels.items():
        if K is None or v is None or not v.closed_loop_stable:
            continue
        try:
            if level == "discrete":
                M = lower_lft(discrete_generalized_plant(gp, float(K.dt)), K, gp.n_y, gp.n_u)
            else:
                M = closed_loop(gp, K)
            w = worst_case_analysis(M, gp.structure, gp.performance_blocks, v, ranges, labels)
        except (MaglevError, np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
            # an analysis on top of a verified design: its failure is reported, never fails the design
            notes.append(f"worst-case analysis ({level}) not computed: {exc}")
            progress(f"  worst case ({level}): not computed: {exc}")
            continue
        out[level] = w
        progress(f"  worst case ({level}): {summary_line(w)}")
    return out, notes


def _worst_case_stage(spec: Spec, design, gp: GeneralizedPlant, plant: PlantModel, result: DesignResult,
                      progress: Progress) -> DesignResult:
    """Worst-case analysis of every verified level (a loop-shaping controller through its feedback part)."""
    levels = {}
    for level, v in result.verification.items():
        K = {"full": result.controller, "reduced": result.reduced, "discrete": result.discrete}.get(level)
        if K is not None and not METHODS[design.method].uses_interconnection:
            try:
                K = loop_shaping_controller(gp, plant.system, K, result.two_dof)
            except MaglevError:
                continue  # not verified by mu either (the design's message says why)
        levels[level] = (K, v)
    out, notes = _worst_cases(gp, levels, parameter_ranges(spec, plant), progress, block_labels(spec))
    return replace(result, worst_case=out, messages=tuple(result.messages) + tuple(notes))


def _margin_lines(margins, progress: Progress) -> None:
    """One progress line per level: the smallest loop-at-a-time and the simultaneous disk margins."""
    for level, m in margins.items():
        if not m.closed_loop_stable:
            progress(f"  margins ({level}): closed loop unstable, none")
            continue
        worst = min(m.loops, key=lambda lm: lm.disk_alpha) if m.loops else None
        parts = [f"disk {worst.disk_alpha:.3g} ({worst.point} {worst.name})"] if worst else []
        parts += [f"simultaneous at {s.point} {s.alpha_lower:.3g}" for s in m.simultaneous]
        progress(f"  margins ({level}): " + ", ".join(parts))


def analyze_reference(spec: Spec, name: str, gp: GeneralizedPlant) -> ReferenceResult:
    """Analyse a published controller from the spec under the spec's interconnection.

    Parameters
    ----------
    spec : Spec
        The validated spec.
    name : str
        The reference's key in ``spec.references``.
    gp : GeneralizedPlant
        The spec's generalized plant.

    Returns
    -------
    ReferenceResult
        The controller, its verification, and (with ``discretize``) its discrete version and verification.

    Raises
    ------
    SpecError
        If the controller's size does not fit the plant.
    """
    ref = spec.references[name]
    K = lti_system(ref, f"references.{name}")
    if K.ninputs != gp.n_y or K.noutputs != gp.n_u:
        raise SpecError(
            f"references.{name}", f"controller is {K.noutputs}x{K.ninputs}; the plant needs {gp.n_u}x{gp.n_y} (u x y)"
        )
    grid = grid_settings(spec.analysis)
    plant = build_plant(spec)
    names_in, names_out = controller_signal_names(gp, plant)
    result = ReferenceResult(name, K, ref.description or ref.source, verify_controller(gp, K, "full", **grid),
                             controller_input_names=names_in, controller_output_names=names_out)
    notes = []
    if ref.reduce is not None:
        if getattr(ref.reduce, "part", None) is not None:
            raise SpecError(f"references.{name}.reduce.part", "is for loop-shaping designs; a reference is reduced whole")
        red = reduce_stage(gp, plant.system, K, ref.reduce, grid, quiet)
        notes += list(red.messages)
        if red.controller is not None:
            result = replace(result, reduced=red.controller, reduced_attrs=dict(red.attrs),
                             reduced_verification=red.verification)
    if ref.discretize is not None:
        source = result.reduced if result.reduced is not None and ref.discretize.controller == "reduced" else K
        disc = discretize_stage(gp, plant.system, source, ref.discretize, grid, quiet)
        result = replace(result, discrete=disc.controller,
                         discrete_attrs={**disc.attrs, "source": "reduced" if source is not K else "full"},
                         discrete_verification=disc.verification)
    margins, margin_notes = design_margins(plant.system, {"full": K, "reduced": result.reduced,
                                                          "discrete": result.discrete}, False,
                                           plant.input_names, plant.output_names)
    result = replace(result, margins=margins, margin_notes=tuple(notes + margin_notes))
    if gp.structure is not None:
        worst, wnotes = _worst_cases(gp, {"full": (K, result.verification),
                                          "discrete": (result.discrete, result.discrete_verification)},
                                     parameter_ranges(spec, plant), quiet, block_labels(spec))
        result = replace(result, worst_case=worst, margin_notes=result.margin_notes + tuple(wnotes))
    for study in applicable(spec):
        result = study.run_reference(spec, result)
    return result
