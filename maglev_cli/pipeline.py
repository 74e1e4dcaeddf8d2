"""The design pipeline: stage list, run order, timing and progress.

``Spec -> PlantModel -> GeneralizedPlant -> DesignResult -> VerificationResult
-> RunResult -> HDF5 -> report``. Stages take and return typed results and do
no file I/O; :func:`run_design_file` is the one place that writes (through
:mod:`maglev_cli.artifacts` and :mod:`maglev_cli.report`).
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterator, Mapping

import control as ct

from . import artifacts
from .errors import SpecError
from .interconnect import GeneralizedPlant, assemble
from .plants import PlantModel, build_plant_model
from .results import DesignResult, ReferenceResult, RunResult
from .spec import LOOP_SHAPING_METHODS, AnalysisSpec, Spec, load_spec
from .systems import is_stable

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


@contextmanager
def timed(name: str, times: dict[str, float], progress: Progress) -> Iterator[None]:
    """Time a stage, report it on the progress channel and record its wall time."""
    t0 = time.perf_counter()
    progress(f"[{name}] ...")
    yield
    times[name] = time.perf_counter() - t0
    progress(f"[{name}] done in {times[name]:.2f} s")


# ----------------------------------------------------------------------------- stages


def build_plant(spec: Spec) -> PlantModel:
    """The nominal plant from the spec (physical model or LTI form)."""
    p = spec.plant
    if p.model is not None:
        model = build_plant_model(p.model, p.parameters, {k: v.bounds() for k, v in p.uncertain_parameters.items()})
    else:
        sys = p.to_system("plant")
        model = PlantModel(
            system=sys,
            input_names=tuple(f"u{i}" for i in range(sys.ninputs)),
            output_names=tuple(f"y{i}" for i in range(sys.noutputs)),
        )
    names_in = tuple(p.inputs) if p.inputs else model.input_names
    names_out = tuple(p.outputs) if p.outputs else model.output_names
    if len(names_in) != model.system.ninputs:
        raise SpecError("plant.inputs", f"{len(names_in)} names for {model.system.ninputs} plant inputs")
    if len(names_out) != model.system.noutputs:
        raise SpecError("plant.outputs", f"{len(names_out)} names for {model.system.noutputs} plant outputs")
    return replace(model, input_names=names_in, output_names=names_out)


def build_systems(
    spec: Spec, overrides: Mapping[str, object] | None = None, override_key: str = "systems"
) -> dict[str, ct.StateSpace]:
    """Weights and filters by name; each must be stable (a weight with an unstable pole is a spec error).

    ``overrides`` (a design's own ``systems``) replace top-level entries; errors in them name ``override_key``.
    """
    entries = dict(spec.systems)
    entries.update(overrides or {})
    out = {}
    for name, form in entries.items():
        where = f"{override_key}.{name}" if overrides and name in overrides else f"systems.{name}"
        sys = form.to_system(where)
        if sys.nstates and not is_stable(sys, margin=0.0):
            raise SpecError(where, "has a pole in the closed right half plane; weights and filters must be stable")
        out[name] = sys
    return out


def design_system_overrides(spec: Spec, design_key: str | None, filter_update: Mapping[str, float] | None = None) -> dict:
    """A design's ``systems`` overrides, with its ``r`` (and ``filter_update``) applied to every disturbance filter."""
    if not design_key:
        return {}
    design = spec.designs[design_key]
    overrides = dict(design.systems)
    update = dict(filter_update or {})
    if getattr(design, "r", None) is not None:
        update["r"] = design.r
    if update:
        for name, form in {**spec.systems, **design.systems}.items():
            if form.disturbance_filter is not None:
                overrides[name] = form.model_copy(
                    update={"disturbance_filter": form.disturbance_filter.model_copy(update=update)}
                )
    return overrides


def disturbance_filters(spec: Spec, design_key: str | None = None, filter_update=None) -> dict:
    """The uncertain disturbance filters of the spec by name (:class:`~maglev_cli.plants.unbalance.UncertainFilter`)."""
    entries = {**spec.systems, **design_system_overrides(spec, design_key, filter_update)}
    return {name: f.disturbance_filter.build() for name, f in entries.items() if f.disturbance_filter is not None}


def build_generalized_plant(spec: Spec, plant: PlantModel, design_key: str | None = None,
                            filter_update: Mapping[str, float] | None = None) -> GeneralizedPlant:
    """Assemble P for the spec (with a design's ``systems`` overrides, if any).

    Uncertainty channels that belong to a model are wired in automatically,
    ahead of the spec's own channels and blocks (Delta closes
    ``w_delta = delta z_delta``):

    - uncertain physical parameters of the plant: exogenous ``w_delta_<name>``,
      errors ``z_delta_<name>``, one real scalar block per parameter;
    - a ``disturbance_filter`` system ``F``: ``w_delta_F`` and ``z_delta_F``, one
      repeated real scalar block ``delta_F`` (the interconnection uses only its
      ``w -> v`` path).
    """
    overrides = design_system_overrides(spec, design_key, filter_update)
    systems = build_systems(spec, overrides, override_key=f"designs.{design_key}.systems")
    for i, b in enumerate(spec.uncertainty):
        if b.kind == "real_scalar":
            raise SpecError(
                f"uncertainty[{i}].kind",
                "a real scalar block belongs to a physical parameter, not to a dynamic channel: declare it under "
                "plant.uncertain_parameters (or use a disturbance_filter system) and it is added to the structure "
                "automatically",
            )
    ic, unc = spec.interconnection, list(spec.uncertainty)
    filters = disturbance_filters(spec, design_key, filter_update)
    for name in reversed([c.system for c in ic.blocks if c.system in filters]):
        f = filters[name]
        ic, unc = _with_lft_channels(ic, unc, name, [(f"delta_{name}", f.n_p)], f.n_channels, f.n_channels,
                                     f"systems.{name}")
    if plant.interconnection_system is None:
        systems["plant"] = plant.system
        return assemble(ic, systems, unc)
    systems["plant"] = plant.interconnection_system
    blocks = [(b.name, b.n_z) for b in plant.real_blocks]
    ic, unc = _with_lft_channels(ic, unc, "plant", blocks, len(plant.interconnection_inputs),
                                 len(plant.interconnection_outputs), "plant.uncertain_parameters",
                                 input_names=plant.interconnection_inputs)
    return assemble(ic, systems, unc)


def _with_lft_channels(ic, uncertainty, system: str, blocks, n_in: int, n_out: int, source: str,
                       input_names=None):
    """The interconnection with the LFT channels of ``system`` and its real blocks added.

    ``system`` has inputs ``[w_delta (blocks); physical (n_in)]`` and outputs
    ``[z_delta (blocks); physical (n_out)]``; the spec connects only the physical ones.
    ``blocks`` lists ``(name, size)`` of its real scalar blocks (repeated when size > 1).
    """
    from .spec import BlockConnection, UncertaintyBlockSpec

    if not blocks:
        return ic, uncertainty
    n_dz = sum(n for _, n in blocks)
    names = [b.removeprefix("delta_") for b, _ in blocks]
    uses = [i for i, c in enumerate(ic.blocks) if c.system == system]
    if len(uses) != 1:
        raise SpecError("interconnection.blocks", f"{system!r} must appear exactly once (found {len(uses)}): its "
                        "uncertainty channels are wired in automatically")
    conn = ic.blocks[uses[0]]
    if input_names is not None and len(conn.input) != n_in:
        raise SpecError(
            f"interconnection.blocks[{uses[0]}].input",
            f"the plant model takes inputs {list(input_names)}; give one signal for each",
        )
    internal = f"{conn.output}__with_delta"
    w_decls = [f"w_delta_{n}" if k == 1 else f"w_delta_{n}[{k}]" for n, (_, k) in zip(names, blocks)]
    new_conn = BlockConnection(system=system, input=[d.split("[")[0] for d in w_decls] + list(conn.input), output=internal)
    sums = dict(ic.sums)
    sums[conn.output] = [f"{internal}[{n_dz}:{n_dz + n_out}]"]
    offset = 0
    for n, (_, k) in zip(names, blocks):
        sums[f"z_delta_{n}"] = [f"{internal}[{offset}:{offset + k}]"]
        offset += k
    new_ic = ic.model_copy(
        update={
            "exogenous": w_decls + list(ic.exogenous),
            "errors": [f"z_delta_{n}" for n in names] + list(ic.errors),
            "blocks": [new_conn if i == uses[0] else c for i, c in enumerate(ic.blocks)],
            "sums": sums,
        }
    )
    real = [
        UncertaintyBlockSpec(name=b, kind="real_scalar", w=f"w_delta_{n}", z=f"z_delta_{n}", source=source)
        for n, (b, _) in zip(names, blocks)
    ]
    return new_ic, real + list(uncertainty)


def _grid_settings(analysis: AnalysisSpec) -> dict:
    return {
        "omega_min": analysis.omega_min,
        "omega_max": analysis.omega_max,
        "points_per_decade": analysis.points_per_decade,
    }


def run_design(
    spec: Spec, name: str, gp: GeneralizedPlant, plant: PlantModel, progress: Progress = _quiet
) -> DesignResult:
    """Synthesize, verify, reduce, discretize and simulate one design of the spec."""
    from .disturbance_stages import disturbance_study, zeta_check
    from .stages import discretize_stage, reduce_loop_shaping_stage, reduce_stage, simulate_stage, simulation_plants
    from .synthesis.dispatch import synthesize

    design = spec.designs[name]
    grid = _grid_settings(spec.analysis)
    times: dict[str, float] = {}
    systems = build_systems(spec, design_system_overrides(spec, name), override_key=f"designs.{name}.systems")
    with timed(f"{name}: synthesis ({design.method})", times, progress):
        filters = disturbance_filters(spec, name)
        time_varying = any(f.time_varying for f in filters.values()) if filters else True
        if getattr(design, "time_varying", None) is not None:
            time_varying = design.time_varying
        if getattr(design, "multipliers", "static") == "dynamic" and time_varying:
            raise SpecError(f"designs.{name}.time_varying", "dynamic multipliers hold for constant delta only; set "
                            "time_varying: false (or use multipliers: static for time-varying delta)")
        result = synthesize(name, design, gp, grid, progress, plant=plant, systems=systems, time_varying=time_varying)
    K = result.controller
    if getattr(design, "check_zeta", None) is not None and filters:
        with timed(f"{name}: check at zeta = {design.check_zeta:g}", times, progress):
            result = replace(result, attrs={**result.attrs, **zeta_check(spec, name, plant, result, design.check_zeta,
                                                                         progress)})
    verification = dict(result.verification)
    messages = list(result.messages)
    changes: dict = {}
    if design.reduce is not None:
        with timed(f"{name}: reduction", times, progress):
            if design.method in LOOP_SHAPING_METHODS:
                red = reduce_loop_shaping_stage(result.detail, design.reduce, progress)
            else:
                red = reduce_stage(gp, plant.system, K, design.reduce, grid, progress)
        messages.extend(red.messages)
        if red.controller is not None:
            changes.update(reduced=red.controller, reduced_attrs=red.attrs)
            if red.verification is not None:
                verification["reduced"] = red.verification
    if design.discretize is not None:
        source = changes.get("reduced") if design.discretize.controller == "reduced" else None
        source = source if source is not None else K
        with timed(f"{name}: discretization", times, progress):
            Kd, vd, attrs, msgs = discretize_stage(gp, plant.system, source, design.discretize, grid, progress)
        attrs["source"] = "reduced" if source is not K else "full"
        messages.extend(msgs)
        changes.update(discrete=Kd, discrete_attrs=attrs)
        verification["discrete"] = vd
    if spec.simulation is not None:
        with timed(f"{name}: simulation", times, progress):
            controllers = {"full": K, "reduced": changes.get("reduced"), "discrete": changes.get("discrete")}
            sims = simulate_stage(
                spec, simulation_plants(spec, plant.system), controllers, progress, two_dof=result.two_dof
            )
        changes["simulations"] = sims
    attrs = dict(result.attrs)
    for fname, f in filters.items():  # the design's own disturbance model (the paper's study: one design per r)
        prefix = "" if len(filters) == 1 else f"{fname}_"
        attrs.update({f"{prefix}r": f.r, f"{prefix}zeta": f.zeta, f"{prefix}kappa": f.kappa,
                      f"{prefix}omega0": f.omega0})
    if spec.nonlinear is not None:
        from .stages import nonlinear_stage

        with timed(f"{name}: nonlinear simulation", times, progress):
            controllers = {"full": K, "reduced": changes.get("reduced")}
            nl_sims, nl_attrs = nonlinear_stage(spec, controllers, progress)
        changes["simulations"] = {**changes.get("simulations", {}), **nl_sims}
        attrs.update(nl_attrs)
    if spec.disturbance_study is not None:
        with timed(f"{name}: disturbance study", times, progress):
            changes["studies"] = {"disturbance": disturbance_study(spec, plant, K, design, filters)}
    changes["attrs"] = attrs
    return replace(
        result,
        verification=verification,
        messages=tuple(messages),
        stage_times={k.split(": ", 1)[-1].split(" ")[0]: v for k, v in times.items()},
        **changes,
    )


def analyze_reference(spec: Spec, name: str, gp: GeneralizedPlant) -> ReferenceResult:
    """Analyse a published controller from the spec under the spec's interconnection."""
    from .analysis.robustness import verify_controller

    ref = spec.references[name]
    K = ref.to_system(f"references.{name}")
    if K.ninputs != gp.n_y or K.noutputs != gp.n_u:
        raise SpecError(
            f"references.{name}", f"controller is {K.noutputs}x{K.ninputs}; the plant needs {gp.n_u}x{gp.n_y} (u x y)"
        )
    grid = _grid_settings(spec.analysis)
    v = verify_controller(gp, K, "full", **grid)
    if spec.nonlinear is not None and spec.nonlinear.gap_range:
        from .nonlinear import BallPhysics, stable_gap_range

        g = stable_gap_range(K, physics=BallPhysics(), X_max=spec.nonlinear.gap_max, method=spec.nonlinear.gap_range_method)
        description = (ref.description or ref.source) + f" [stable gap range {g.low * 1e3:.2f}..{g.high * 1e3:.2f} mm ({g.method})]"
        ref = ref.model_copy(update={"description": description})
    if ref.discretize is None:
        return ReferenceResult(name, K, ref.description or ref.source, v)
    from .stages import discretize_stage

    Kd, vd, attrs, _ = discretize_stage(gp, build_plant(spec).system, K, ref.discretize, grid, lambda _: None)
    return ReferenceResult(name, K, ref.description or ref.source, v, Kd, attrs, vd)


def run_spec(spec: Spec, spec_text: str, progress: Progress = _quiet) -> RunResult:
    """Run every design and reference of a spec (no file I/O)."""
    times: dict[str, float] = {}
    with timed("plant", times, progress):
        plant = build_plant(spec)
        line = f"  plant: {plant.system.nstates} states, {plant.system.ninputs} inputs, {plant.system.noutputs} outputs"
        gp_shared = None
        if spec.interconnection is not None:
            gp_shared = build_generalized_plant(spec, plant)
            line += (
                f"; generalized plant: {gp_shared.system.nstates} states, "
                f"n_w={gp_shared.n_w} n_u={gp_shared.n_u} n_z={gp_shared.n_z} n_y={gp_shared.n_y}"
            )
        progress(line)
    designs = []
    for name, d in spec.designs.items():
        own = d.systems or getattr(d, "r", None) is not None
        gp = build_generalized_plant(spec, plant, name) if own and spec.interconnection else gp_shared
        t0 = time.perf_counter()
        designs.append(run_design(spec, name, gp, plant, progress))
        times[f"design_{name}"] = time.perf_counter() - t0
    if spec.disturbance_study is not None:
        from .disturbance_stages import compare_with_nominal

        designs = compare_with_nominal(designs, progress)
    references = []
    if spec.references:
        with timed("references", times, progress):
            for name in spec.references:
                r = analyze_reference(spec, name, gp_shared)
                progress(f"  {name}: mu peak {r.verification.mu_peak:.4f} at {r.verification.mu_peak_omega:.4g} rad/s")
                if r.discrete_verification is not None:
                    vd = r.discrete_verification
                    progress(
                        f"  {name} discrete (dt = {r.discrete_attrs['dt'] * 1e6:.4g} us): "
                        f"{'stable' if vd.closed_loop_stable else 'UNSTABLE'}, mu peak {vd.mu_peak:.4f}"
                    )
                references.append(r)
    sweeps = []
    if spec.sweeps:
        from .sweep import run_sweep

        for name in spec.sweeps:
            with timed(f"sweep {name}", times, progress):
                sweeps.append(run_sweep(spec, spec_text, name, progress))
    return RunResult(
        spec_name=spec.name,
        spec_text=spec_text,
        plant=plant.system,
        plant_input_names=plant.input_names,
        plant_output_names=plant.output_names,
        designs=tuple(designs),
        references=tuple(references),
        stage_times=times,
        sweeps=tuple(sweeps),
    )


@dataclass(frozen=True)
class RunOutput:
    """What :func:`run_design_file` wrote."""

    run: RunResult
    h5_path: Path
    report_path: Path
    wall_time_s: float


def run_design_file(spec_path: str | Path, out_dir: str | Path = "results", progress: Progress = _quiet) -> RunOutput:
    """``maglev design``: load the spec, run it, write ``<out>/<name>/<name>.h5`` and ``report.html``."""
    from .report import build_report

    t0 = time.perf_counter()
    spec, text = load_spec(spec_path)
    run = run_spec(spec, text, progress)
    folder = Path(out_dir) / spec.name
    times: dict[str, float] = {}
    with timed("write", times, progress):
        h5 = artifacts.write_run(folder / f"{spec.name}.h5", run)
    with timed("report", times, progress):
        report = build_report(h5, folder / "report.html")
    return RunOutput(run, h5, Path(report), time.perf_counter() - t0)
