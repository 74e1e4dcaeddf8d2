"""The Monte Carlo stage: the spec's ``monte_carlo`` section run for one design on the runner.

The samples are drawn here (one seed, so the result does not depend on how
they are split), cut into chunks of ``monte_carlo.chunk`` and sent to the
runner (:mod:`maglev_cli.pipeline.runners`: this process, local processes or
Dask); the chunks' records are joined in sample order and stored in the
design's ``monte_carlo`` group (flat: ``<level>_<name>`` datasets and
attributes, see the README's HDF5 layout).
"""

from __future__ import annotations

import time
from dataclasses import replace

import control as ct
import numpy as np

from maglev_cli.errors import MaglevError, ModelError, SpecError
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.pipeline.runners import SerialRunner
from maglev_cli.progress import Progress, quiet
from maglev_cli.results import DesignResult
from maglev_cli.spec import LOOP_SHAPING_METHODS, Spec
from maglev_cli.systems import abcd, poles_of
from maglev_cli.verification.montecarlo import STEP_METRICS, close_loops, evaluate_loops, sample_deltas
from maglev_cli.verification.robustness import closed_loop, loop_shaping_controller

GROUP = "monte_carlo"


def _channels(gp: GeneralizedPlant) -> dict:
    """Index arrays of the perturbed and performance channels and of u and y in P's inputs and outputs."""
    s = gp.structure
    w_sl, z_sl = s.w_slices(), s.z_slices()
    rs, perf = gp.robust_stability_blocks, gp.performance_blocks
    idx = lambda sl, blocks: np.concatenate([np.arange(sl[i].start, sl[i].stop) for i in blocks]).astype(int) \
        if blocks else np.zeros(0, dtype=int)  # noqa: E731
    return {"p": idx(w_sl, rs), "w": idx(w_sl, perf), "q": idx(z_sl, rs), "z": idx(z_sl, perf),
            "u": np.arange(gp.n_w, gp.n_w + gp.n_u), "y": np.arange(gp.n_z, gp.n_z + gp.n_y)}


def _case_columns(gp: GeneralizedPlant, channels: dict, cases: list[str] | None) -> tuple[list[str], tuple[int, ...]]:
    """Names and columns (within the performance inputs) of the step cases."""
    names = [gp.input_names[i] for i in channels["w"]]
    if cases is None:
        return names, tuple(range(len(names)))
    cols, labels = [], []
    for case in cases:
        hits = [j for j, nm in enumerate(names) if nm == case or nm.startswith(f"{case}[")]
        if not hits:
            raise SpecError("monte_carlo.cases", f"{case!r} is not a performance input of the generalized plant "
                                                 f"({', '.join(names)})")
        cols += hits
        labels += [names[j] for j in hits]
    return labels, tuple(cols)


def chunk_job(args: tuple) -> dict:
    """One chunk on a worker: close the loops of its samples and evaluate them (no file I/O).

    Parameters
    ----------
    args : tuple
        ``(P, channels, K, deltas, omega, t, cases)`` as :func:`monte_carlo_stage` builds them.

    Returns
    -------
    dict
        ``max_real_pole, stable, peak_gain, peak_gain_omega`` and ``step_<metric>`` arrays of the chunk.
    """
    P, channels, K, deltas, omega, t, cases = args
    m = evaluate_loops(close_loops(P, channels, K, deltas), omega, t, cases)
    out = {"max_real_pole": m.max_real_pole, "stable": m.stable, "peak_gain": m.peak_gain,
           "peak_gain_omega": m.peak_gain_omega}
    out.update({f"step_{k}": v for k, v in m.step.items()})
    return out


def _t_final(spec: Spec, gp: GeneralizedPlant, K) -> float:
    mc = spec.monte_carlo
    if mc.t_final is not None:
        return float(mc.t_final)
    if spec.simulation is not None:
        return float(spec.simulation.t_final)
    p = poles_of(closed_loop(gp, K))
    slow = np.abs(p.real[p.real < 0])
    return float(min(10.0 / slow.min(), 1.0e3)) if slow.size else 1.0


def monte_carlo_stage(spec: Spec, design: DesignResult, gp: GeneralizedPlant | None, runner=None,
                      progress: Progress = quiet, plant: ct.StateSpace | None = None) -> DesignResult:
    """Run the spec's Monte Carlo for one design's controller levels and add the ``monte_carlo`` record.

    Parameters
    ----------
    spec : Spec
        The validated spec (its ``monte_carlo`` section).
    design : DesignResult
        The finished design.
    gp : GeneralizedPlant or None
        The design's generalized plant (None, or without uncertainty blocks: the design is left as it is).
    runner : optional
        Where the chunks run (default: this process).
    progress : callable
        Progress channel.
    plant : control.StateSpace, optional
        The plant a loop-shaping design was made on (its controller enters the generalized plant
        through its feedback part, as for mu); needed for loop-shaping designs only.

    Returns
    -------
    DesignResult
        With ``studies["monte_carlo"]``: per level ``<level>_stable``, ``<level>_max_real_pole``,
        ``<level>_peak_gain``, ``<level>_peak_gain_omega``, ``<level>_step_<metric>`` (samples x cases), and
        attrs ``<level>_unstable_fraction``, ``<level>_peak_gain_max``, ``<level>_worst_sample``,
        ``<level>_mu_peak``, ``<level>_mu_lower_peak``; the samples ``real_values``, ``complex_radius``.

    Raises
    ------
    ModelError
        If a sampled loop is not well posed.
    """
    mc = spec.monte_carlo
    if mc is None or gp is None or gp.structure is None or not gp.robust_stability_blocks:
        return design
    runner = runner if runner is not None else SerialRunner()
    t0 = time.perf_counter()
    channels = _channels(gp)
    labels, cols = _case_columns(gp, channels, mc.cases)
    P = abcd(gp.system)
    a = spec.analysis
    deltas = sample_deltas(gp.structure, gp.robust_stability_blocks, mc.samples, mc.seed, (a.omega_min, a.omega_max))
    omega = np.logspace(np.log10(a.omega_min), np.log10(a.omega_max), mc.n_frequencies)
    record: dict = {"real_values": deltas.real_values, "complex_radius": deltas.complex_radius,
                    "samples": int(mc.samples), "seed": int(mc.seed), "cases": labels,
                    "real_names": list(deltas.real_names) or None, "complex_names": list(deltas.complex_names) or None,
                    "omega_min": float(a.omega_min), "omega_max": float(a.omega_max)}
    controllers = {"full": design.controller, "reduced": design.reduced}
    loop_shaping = design.method in LOOP_SHAPING_METHODS
    if loop_shaping and plant is None:
        return design
    for level in mc.controllers:
        K = controllers.get(level)
        if K is None:
            continue
        if loop_shaping:  # u = K (r - y) or u = K [r; y]: the generalized plant's u = K_gp y_gp (feedback part)
            try:
                K = loop_shaping_controller(gp, plant, K, design.two_dof)
            except MaglevError:
                continue  # not verified by mu either: the design's messages say why
        t = np.linspace(0.0, _t_final(spec, gp, K), mc.n_points)
        record["t_final"] = float(t[-1])
        Kabcd = abcd(K)
        chunks = [slice(i, min(i + mc.chunk, mc.samples)) for i in range(0, mc.samples, mc.chunk)]
        jobs = [(P, channels, Kabcd, deltas.take(c), omega, t, cols) for c in chunks]
        outcomes = runner.map(chunk_job, jobs, progress, label=f"monte carlo {design.name} {level}")
        lost = [o for o in outcomes if not o.ok]
        if lost:
            raise ModelError(f"Monte Carlo of {design.name} ({level}): {len(lost)} chunk(s) failed: {lost[0].error}")
        parts = [o.value for o in outcomes]
        joined = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        stable = joined["stable"].astype(bool)
        peak = joined["peak_gain"]
        # The worst sample: the most unstable one if any is unstable, else the largest peak gain.
        worst = int(np.argmax(joined["max_real_pole"])) if not stable.all() else int(np.argmax(peak))
        v = design.verification.get(level)
        for k, arr in joined.items():
            record[f"{level}_{k}"] = arr
        record.update({
            f"{level}_unstable_fraction": float(1.0 - stable.mean()),
            f"{level}_peak_gain_max": float(peak[worst]),
            f"{level}_peak_gain_median": float(np.median(peak[stable])) if stable.any() else float("inf"),
            f"{level}_worst_sample": worst,
            f"{level}_worst_real_values": [float(x) for x in deltas.real_values[worst]] or None,
            f"{level}_worst_complex_radius": [float(x) for x in deltas.complex_radius[worst]] or None,
            f"{level}_mu_peak": None if v is None else float(v.mu_peak),
            f"{level}_mu_lower_peak": None if v is None else float(v.mu_lower_peak),
        })
        progress(f"  {design.name} monte carlo ({level}, {mc.samples} samples): "
                 f"{100 * (1 - stable.mean()):.2f} % unstable, worst peak gain {peak[worst]:.4g} "
                 f"(sample {worst}); mu upper {record[f'{level}_mu_peak']}")
    record["time_s"] = time.perf_counter() - t0
    studies = {**design.studies, GROUP: record}
    return replace(design, studies=studies, stage_times={**design.stage_times, "monte_carlo": record["time_s"]})


__all__ = ["monte_carlo_stage", "chunk_job", "STEP_METRICS", "GROUP"]
