"""The whole run of a spec: plant, every design, references, sweeps, studies; then the files.

``Spec -> PlantModel -> GeneralizedPlant -> DesignResult (per design,
:mod:`maglev_cli.pipeline.design`) -> RunResult -> HDF5 -> report``.
:func:`run_spec` does no file I/O; :func:`run_design_file` is the one place
that writes (through :mod:`maglev_cli.artifacts` and the report).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

from maglev_cli import artifacts
from maglev_cli.model.build import build_generalized_plant, build_plant, build_systems
from maglev_cli.pipeline.design import analyze_reference, run_design
from maglev_cli.pipeline.report import write_report
from maglev_cli.pipeline.montecarlo import monte_carlo_stage
from maglev_cli.pipeline.runners import SerialRunner
from maglev_cli.pipeline.sweep import run_sweep
from maglev_cli.errors import MaglevError, SpecError
from maglev_cli.pipeline.checks import check_against_plant, check_against_structure
from maglev_cli.progress import Progress, quiet, timed
from maglev_cli.results import GeneralizedPlantRecord, RunResult
from maglev_cli.spec import Spec, load_spec
from maglev_cli.studies import applicable


def run_spec(spec: Spec, spec_text: str, progress: Progress = quiet, runner=None) -> RunResult:
    """Run every design, reference and sweep of a spec, and the studies it asks for (no file I/O).

    Parameters
    ----------
    spec : Spec
        The validated spec.
    spec_text : str
        The spec's YAML text, as stored in the result file.
    progress : callable
        Progress channel.
    runner : optional
        Where the sweeps' runs go (:func:`maglev_cli.pipeline.runners.make_runner`); None: each
        sweep's own local pool.

    Returns
    -------
    RunResult
        Everything the result file stores.
    """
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
    check_against_plant(spec, plant)
    check_against_structure(spec, gp_shared)
    designs = []
    failures: dict[str, str] = {}
    parallel = runner is not None and getattr(runner, "kind", "serial") != "serial" and len(spec.designs) > 1
    if parallel:
        # The designs of one spec on the runner's workers (issue 12): each worker rebuilds the plant from the
        # spec (cheap) and returns the record; monte carlo samples of a design then run in its worker.
        progress(f"  {len(spec.designs)} designs on {runner.description}")
        items = [DesignJob(spec, name) for name in spec.designs]
        outcomes = runner.map(design_worker, items, progress, label="designs")
        finished = [(items[o.index].name, o.value if o.ok else ("failed", f"run lost: {o.error}", 0.0))
                    for o in outcomes]
    else:
        finished = []
        for name in spec.designs:
            finished.append((name, _design_outcome(spec, name, plant, gp_shared, progress, runner,
                                                   alone=len(spec.designs) == 1 and not spec.references)))
            if finished[-1][1][0] == "spec_error":
                break  # bad input: nothing more is run
    for name, (kind, value, seconds) in finished:
        if kind == "spec_error":
            raise value  # bad input: the whole spec is refused, nothing is written
        if kind == "ok":
            designs.append(value)
        else:
            failures[name] = value
            if parallel:
                progress(f"  {name}: FAILED: {value}")
        times[f"design_{name}"] = seconds
    if failures and not designs and not spec.references:
        raise DesignFailed(f"every design failed: " + "; ".join(f"{k}: {v}" for k, v in failures.items()))
    studies = applicable(spec)
    designs = tuple(designs)
    for study in studies:
        designs = study.finish(spec, designs, progress)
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
        for name in spec.sweeps:
            with timed(f"sweep_{name}", times, progress, label=f"sweep {name}"):
                sweep = run_sweep(spec, spec_text, name, progress, runner)
                for study in studies:
                    sweep = study.on_sweep(spec, sweep)
                sweeps.append(sweep)
    return RunResult(
        spec_name=spec.name,
        spec_text=spec_text,
        plant=plant.system,
        plant_input_names=plant.input_names,
        plant_output_names=plant.output_names,
        designs=designs,
        references=tuple(references),
        stage_times=times,
        sweeps=tuple(sweeps),
        failures=failures,
        generalized_plant=generalized_plant_record(spec, gp_shared),
        plant_input_units=tuple(plant.input_units),
        plant_output_units=tuple(plant.output_units),
    )



@dataclass(frozen=True)
class DesignJob:
    """One design of a spec, for a worker: the validated spec and the design's name."""

    spec: Spec
    name: str


def _design_outcome(spec: Spec, name: str, plant, gp_shared, progress: Progress, runner, alone: bool = False):
    """Run one design: ``("ok", DesignResult, s)``, ``("failed", message, s)`` or ``("spec_error", exc, s)``.

    ``alone`` (the spec's only design and no references): a failure is raised as it is, as the
    whole run's failure.
    """
    t0 = time.perf_counter()
    try:
        own = _has_own_generalized_plant(spec, name)
        gp = build_generalized_plant(spec, plant, name) if own else gp_shared
        result = run_design(spec, name, gp, plant, progress)
        if gp is not gp_shared and gp is not None:  # stored with the design: mu can be recomputed from the file
            result = replace(result, generalized_plant=generalized_plant_record(spec, gp, name))
        if spec.monte_carlo is not None:  # sampled uncertainty, on the same runner as the sweeps
            result = monte_carlo_stage(spec, result, gp, runner, progress, plant.system)
        return "ok", result, time.perf_counter() - t0
    except SpecError as exc:
        return "spec_error", exc, time.perf_counter() - t0
    except Exception as exc:  # noqa: BLE001 - each design fails on its own (library errors included)
        if alone:
            raise
        message = describe_failure(exc)
        progress(f"  {name}: FAILED: {message}")
        return "failed", message, time.perf_counter() - t0


def _has_own_generalized_plant(spec: Spec, name: str) -> bool:
    """True when design ``name`` builds its own generalized plant (its own ``systems`` or loop-shaping ``r``)."""
    d = spec.designs[name]
    return spec.interconnection is not None and bool(d.systems or getattr(d, "r", None) is not None)


def design_worker(job: DesignJob):
    """A worker's function for one design of a spec (no file I/O, quiet, its Monte Carlo in the worker).

    Parameters
    ----------
    job : DesignJob
        The spec and the design's name.

    Returns
    -------
    tuple
        ``(kind, value, seconds)`` as :func:`_design_outcome` returns it.
    """
    plant = build_plant(job.spec)
    # A design with its own systems builds its own generalized plant; the shared one only otherwise.
    shared = job.spec.interconnection is not None and not _has_own_generalized_plant(job.spec, job.name)
    gp_shared = build_generalized_plant(job.spec, plant) if shared else None
    return _design_outcome(job.spec, job.name, plant, gp_shared, quiet, SerialRunner())

def generalized_plant_record(spec: Spec, gp, design: str | None = None) -> GeneralizedPlantRecord | None:
    """A generalized plant and its weights, as the result file stores them.

    Parameters
    ----------
    spec : Spec
        The validated spec (its ``systems`` are the weights).
    gp : GeneralizedPlant or None
        The generalized plant (None without an interconnection).
    design : str, optional
        A design whose own ``systems`` replace the spec's (its weights are stored); None: the spec's.

    Returns
    -------
    GeneralizedPlantRecord or None
    """
    if gp is None:
        return None
    own = spec.designs[design].systems if design is not None else None
    weights = build_systems(spec, own, f"designs.{design}.systems") if own else build_systems(spec)
    return GeneralizedPlantRecord(gp.system, tuple(gp.input_names), tuple(gp.output_names), gp.n_w, gp.n_u, gp.n_z,
                                  gp.n_y, gp.structure, tuple(gp.performance_blocks), weights)


class DesignFailed(MaglevError):
    """Every design of a spec failed (exit 1); the message names each one and why."""


def describe_failure(exc: BaseException) -> str:
    """One line saying why a design failed: the message of a maglev error, the type and message of any other.

    Parameters
    ----------
    exc : BaseException
        What the design raised (a library's error, such as numpy's LinAlgError, included).

    Returns
    -------
    str
        The message.
    """
    text = " ".join(str(exc).split()) or "no message"
    if isinstance(exc, MaglevError):
        return text
    return f"{type(exc).__module__}.{type(exc).__name__}: {text}"


#: The report's file name in ``<out>/<name>/``.
REPORT_NAME = "report.html"


@dataclass(frozen=True)
class RunOutput:
    """What :func:`run_design_file` wrote."""

    run: RunResult
    h5_path: Path
    report_path: Path
    wall_time_s: float


def run_design_file(spec_path: str | Path, out_dir: str | Path = "results", progress: Progress = quiet) -> RunOutput:
    """``maglev design``: load the spec, run it, write ``<out>/<name>/<name>.h5`` and ``report.html``.

    Parameters
    ----------
    spec_path : str or pathlib.Path
        The spec file.
    out_dir : str or pathlib.Path
        Output folder; the run writes into ``out_dir/<spec name>/``.
    progress : callable
        Progress channel.

    Returns
    -------
    RunOutput
        The run and the paths written.
    """
    t0 = time.perf_counter()
    spec, text = load_spec(spec_path)
    artifacts.check_output_folder(out_dir, spec.name)  # before any work: a bad --out costs nothing
    run = run_spec(spec, text, progress)
    return write_run_files(run, out_dir, progress, t0)


def write_run_files(run: RunResult, out_dir: str | Path = "results", progress: Progress = quiet,
                    started: float | None = None) -> RunOutput:
    """Write a finished run's ``<out>/<name>/<name>.h5`` and ``report.html`` (the one place that writes them).

    Batches call this in the submitting process with the :class:`RunResult` a worker returned.

    Parameters
    ----------
    run : RunResult
        The finished run.
    out_dir : str or pathlib.Path
        Output folder; the files go into ``out_dir/<spec name>/``.
    progress : callable
        Progress channel.
    started : float, optional
        ``time.perf_counter()`` at the start of the run, for the wall time (default: now).

    Returns
    -------
    RunOutput
        The run and the paths written.
    """
    t0 = time.perf_counter() if started is None else started
    folder = artifacts.check_output_folder(out_dir, run.spec_name)
    # Both files go into a private run folder and are committed together (artifacts/outdir.py): a kill at
    # any moment leaves the old pair or the new pair; what a killed run left is removed by the next commit.
    private = artifacts.start_run(folder)
    names = (f"{run.spec_name}.h5", REPORT_NAME)
    times: dict[str, float] = {}
    try:
        with timed("write", times, progress):
            h5 = artifacts.write_run(private.file(names[0]), run, run_id=private.run_id)
        with timed("report", times, progress):
            write_report(h5, private.file(names[1]))
        paths = private.commit(names, progress=progress)
    except BaseException:
        private.discard()
        raise
    return RunOutput(run, paths[names[0]], paths[names[1]], time.perf_counter() - t0)
