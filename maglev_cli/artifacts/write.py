"""Write result files: a whole run, and replaced verification groups after ``maglev analyze``.

Group and dataset names come from :mod:`.layout` (the README's "HDF5 layout"
is the authority). Files are written to a temporary name in the target
folder and renamed at the end, so a failed run never leaves a damaged file
behind.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator, Mapping

import control as ct
import h5py
import numpy as np

from maglev_cli import __version__
from maglev_cli.artifacts import layout as L
from maglev_cli.artifacts.analysis_io import (DSCALES, GENERALIZED_PLANT, MARGINS, write_dscales,
                                              write_generalized_plant, write_margins)
from maglev_cli.artifacts.worstcase_io import WORST_CASE, write_worst_case
from maglev_cli.verification.worstcase import summary_line
from maglev_cli.artifacts.outdir import umask_mode
from maglev_cli.results import DesignResult, ReferenceResult, RunResult, SimulationResult, VerificationResult
from maglev_cli.spec import spec_sha256
from maglev_cli.systems import sample_time


@contextmanager
def atomic_h5(path: str | Path, copy_from: str | Path | None = None) -> Iterator[h5py.File]:
    """Open a temporary HDF5 file beside ``path``; rename it onto ``path`` on success only.

    Parameters
    ----------
    path : str or pathlib.Path
        The file to (re)write; its folder is created if needed.
    copy_from : str or pathlib.Path, optional
        Start from a copy of this file (opened for appending) instead of an empty file.

    Returns
    -------
    contextmanager of h5py.File
        The open temporary file; on an exception it is deleted and ``path`` is left as it was.
    """
    path = Path(path)
    if path.is_symlink():
        path = path.resolve()  # the pair's link (artifacts/outdir.py): rewrite the file it points to
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        if copy_from is not None:
            with open(copy_from, "rb") as src, open(tmp, "wb") as dst:
                dst.write(src.read())
        with h5py.File(tmp, "a" if copy_from is not None else "w") as f:
            yield f
        os.chmod(tmp, umask_mode())  # mkstemp creates 0600; result files follow the umask like the report
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _set_attrs(group: h5py.Group, attrs: Mapping[str, object]) -> None:
    for key, value in attrs.items():
        if value is None:
            continue
        if isinstance(value, (list, tuple)):
            if value and all(isinstance(v, str) for v in value):
                group.attrs[key] = np.array(value, dtype=h5py.string_dtype())
            else:
                group.attrs[key] = np.asarray(value)
        elif isinstance(value, (bool, np.bool_)):
            group.attrs[key] = bool(value)
        else:
            group.attrs[key] = value


def write_state_space(group: h5py.Group, sys: ct.StateSpace, attrs: Mapping[str, object] | None = None) -> None:
    """Store A, B, C, D as float64 datasets (and attr ``dt`` for a discrete system).

    Parameters
    ----------
    group : h5py.Group
        An empty group to fill.
    sys : control.StateSpace
        The system.
    attrs : mapping, optional
        Further attributes of the group (None values are skipped).

    Returns
    -------
    None
    """
    for name in L.MATRICES:
        group.create_dataset(name, data=np.asarray(getattr(sys, name), dtype=np.float64))
    if sample_time(sys) is not None:
        group.attrs[L.DT] = sample_time(sys)
    _set_attrs(group, attrs or {})


def write_verification(group: h5py.Group, v: VerificationResult) -> None:
    """Store a verification: arrays on its frequency grid plus the scalar summary.

    Parameters
    ----------
    group : h5py.Group
        An empty group to fill (``.../verification/<level>``).
    v : VerificationResult
        The verification.

    Returns
    -------
    None
    """
    group.create_dataset(L.OMEGA, data=v.omega)
    group.create_dataset(L.MU_UPPER, data=v.mu_upper)
    group.create_dataset(L.MU_LOWER, data=v.mu_lower)
    group.create_dataset(L.SIGMA_MAX, data=v.sigma_max)
    for name in L.OPTIONAL_CURVES:
        value = getattr(v, name)
        if value is not None:
            group.create_dataset(name, data=value)
    if v.complex_upper is not None:
        group.create_dataset(L.MU_UPPER_COMPLEX, data=v.complex_upper)
    _set_attrs(group, v.attrs())
    if v.dt is not None:
        group.attrs[L.DT] = float(v.dt)


def _write_simulation(group: h5py.Group, sim: SimulationResult) -> None:
    group.create_dataset("t", data=sim.t)
    group.create_dataset("y", data=sim.y)
    group.create_dataset("u", data=sim.u)
    if getattr(sim, "t_sampled", None) is not None:  # sampled-data run: the samples the DSP sees
        for name in ("t", "y", "u"):
            group.create_dataset(f"{L.SAMPLED}/{name}", data=getattr(sim, f"{name}_sampled"))
    _set_attrs(group, sim.attrs)


def _signal_names(r) -> dict:
    """Attrs ``input_names`` / ``output_names`` of a controller group (none when the record has no names)."""
    if not r.controller_input_names:
        return {}
    return {L.INPUT_NAMES: list(r.controller_input_names), L.OUTPUT_NAMES: list(r.controller_output_names)}


def _write_design(group: h5py.Group, d: DesignResult) -> None:
    # d.attrs carries the design's own settings and results (for dk_iteration: scalings, best_iteration, ...).
    _set_attrs(group, {L.METHOD: d.method, L.GAMMA: float(d.gamma), **d.attrs})
    if d.messages:
        group.attrs[L.MESSAGES] = np.array(d.messages, dtype=h5py.string_dtype())
    for it in d.iterations:
        g = group.create_group(f"{L.ITERATIONS}/{it.k}")
        _set_attrs(
            g,
            {
                "gamma": float(it.gamma),
                "mu_peak": it.verification.mu_peak,
                "mu_lower_peak": it.verification.mu_lower_peak,
                "mu_peak_omega": it.verification.mu_peak_omega,
                "d_order": list(it.d_order) if it.d_order else [0],
                "time_s": float(it.time_s),
                "controller_order": int(it.controller.nstates),
            },
        )
        write_state_space(g.create_group(L.CONTROLLER), it.controller)
        g.create_dataset(L.OMEGA, data=it.verification.omega)
        g.create_dataset(L.MU_UPPER, data=it.verification.mu_upper)
        g.create_dataset(L.MU_LOWER, data=it.verification.mu_lower)
        if it.dscales is not None:
            write_dscales(g.create_group(DSCALES), it.dscales)
    names = _signal_names(d)
    write_state_space(group.create_group(f"{L.CONTROLLER}/full"), d.controller,
                      {"order": int(d.controller.nstates), **names})
    if d.reduced is not None:
        write_state_space(group.create_group(f"{L.CONTROLLER}/reduced"), d.reduced, {**d.reduced_attrs, **names})
    if d.discrete is not None:
        write_state_space(group.create_group(f"{L.CONTROLLER}/discrete"), d.discrete, {**d.discrete_attrs, **names})
    for level, v in d.verification.items():
        write_verification(group.create_group(f"{L.VERIFICATION}/{level}"), v)
    for case, sim in d.simulations.items():
        _write_simulation(group.create_group(f"{L.SIMULATION}/{case}"), sim)
    for level, m in d.margins.items():
        write_margins(group.create_group(f"{MARGINS}/{level}"), m)
    for level, w in getattr(d, "worst_case", {}).items():
        write_worst_case(group.create_group(f"{WORST_CASE}/{level}"), w, summary_line(w))
    if d.generalized_plant is not None:  # the design's own (its systems or r), beside the shared /generalized_plant
        write_generalized_plant(group.create_group(GENERALIZED_PLANT), d.generalized_plant)
    for study_name, values in d.studies.items():
        _write_study(group.create_group(study_name), values)
    if d.stage_times:
        _set_attrs(group, {f"time_{k}_s": float(v) for k, v in d.stage_times.items()})
    write_verdict(group.create_group(L.VERDICT), d.verdict)


def write_verdict(group: h5py.Group, checks) -> None:
    """Store a design's requirement checks as one compound dataset and the overall pass flag.

    Parameters
    ----------
    group : h5py.Group
        An empty group to fill (``designs/<d>/verdict``).
    checks : sequence of maglev_cli.results.RequirementCheck
        The checks (may be empty: then every requirement is met vacuously).

    Returns
    -------
    None
    """
    text = h5py.string_dtype()
    dtype = ([(c, text) for c in L.VERDICT_TEXT_COLUMNS] + [(c, "f8") for c in L.VERDICT_NUMBER_COLUMNS]
             + [(L.VERDICT_PASSED, "?")])
    rows = np.zeros(len(checks), dtype=dtype)
    for i, c in enumerate(checks):
        for col in L.VERDICT_TEXT_COLUMNS:
            rows[i][col] = getattr(c, col)
        rows[i]["value"], rows[i]["limit"], rows[i][L.VERDICT_PASSED] = c.value, c.limit, bool(c.passed)
    group.create_dataset(L.VERDICT_ENTRIES, data=rows)
    n_failed = sum(1 for c in checks if not c.passed)
    _set_attrs(group, {L.VERDICT_PASSED: n_failed == 0, L.VERDICT_N_FAILED: int(n_failed)})


def _write_study(group: h5py.Group, values: Mapping[str, object]) -> None:
    """Arrays (ndim >= 1) as datasets, everything else as attributes."""
    attrs = {}
    for key, value in values.items():
        if isinstance(value, np.ndarray) and value.ndim >= 1:
            group.create_dataset(key, data=value)
        else:
            attrs[key] = value
    _set_attrs(group, attrs)


def _write_reference(group: h5py.Group, r: ReferenceResult) -> None:
    group.attrs[L.DESCRIPTION] = r.description
    names = _signal_names(r)
    write_state_space(group.create_group(L.CONTROLLER), r.controller, {"order": int(r.controller.nstates), **names})
    write_verification(group.create_group(f"{L.VERIFICATION}/full"), r.verification)
    if r.reduced is not None:
        write_state_space(group.create_group(L.REFERENCE_REDUCED), r.reduced, {**r.reduced_attrs, **names})
        write_verification(group.create_group(f"{L.VERIFICATION}/reduced"), r.reduced_verification)
    if r.discrete is not None:
        write_state_space(group.create_group(L.REFERENCE_DISCRETE), r.discrete, {**r.discrete_attrs, **names})
        write_verification(group.create_group(f"{L.VERIFICATION}/discrete"), r.discrete_verification)
    for level, m in r.margins.items():
        write_margins(group.create_group(f"{MARGINS}/{level}"), m)
    for level, w in getattr(r, "worst_case", {}).items():
        write_worst_case(group.create_group(f"{WORST_CASE}/{level}"), w, summary_line(w))
    if r.margin_notes:
        group.attrs[L.MESSAGES] = np.array(r.margin_notes, dtype=h5py.string_dtype())


def _write_sweep(group: h5py.Group, sw) -> None:  # sw: maglev_cli.results.SweepResult
    """``table``: one row per run (swept values and metrics); ``effects``: the one-at-a-time effect table."""
    group.create_dataset(L.TABLE, data=sw.table())
    if sw.effects:
        keys = list(sw.effects[0])
        dtype = [(k, "S64") if isinstance(sw.effects[0][k], str) else (k, "f8") for k in keys]
        eff = np.zeros(len(sw.effects), dtype=dtype)
        for i, e in enumerate(sw.effects):
            for k, kind in dtype:
                eff[i][k] = e[k].encode()[:64] if kind == "S64" else e[k]
        group.create_dataset(L.EFFECTS, data=eff)
    _set_attrs(group, {"design": sw.design, "mode": sw.mode, "paths": list(sw.paths),
                       "wall_time_s": float(sw.wall_time_s), "workers": int(sw.workers)})


def write_run(path: str | Path, run: RunResult, run_id: str | None = None) -> Path:
    """Write a whole run to ``path`` (atomically: a temporary file renamed at the end).

    Parameters
    ----------
    path : str or pathlib.Path
        The result file to write (replaced if it exists).
    run : RunResult
        Everything the run produced.
    run_id : str, optional
        The run's id (root attribute ``run_id``; the report carries it too).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    with atomic_h5(path) as f:
        if run_id is not None:
            f.attrs[L.RUN_ID] = run_id
        _set_attrs(
            f,
            {
                L.SPEC_NAME: run.spec_name,
                L.SPEC_SHA256: spec_sha256(run.spec_text),
                L.MAGLEV_VERSION: __version__,
                L.CREATED_UTC: datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            },
        )
        f.create_dataset(L.SPEC_YAML, data=run.spec_text, dtype=h5py.string_dtype())
        write_state_space(
            f.create_group(L.PLANT_NOMINAL),
            run.plant,
            {L.INPUT_NAMES: list(run.plant_input_names), L.OUTPUT_NAMES: list(run.plant_output_names),
             "input_units": list(run.plant_input_units) or None, "output_units": list(run.plant_output_units) or None},
        )
        if run.generalized_plant is not None:
            write_generalized_plant(f.create_group(GENERALIZED_PLANT), run.generalized_plant)
        for d in run.designs:
            _write_design(f.create_group(L.design_path(d.name)), d)
        for r in run.references:
            _write_reference(f.create_group(L.reference_path(r.name)), r)
        for sw in run.sweeps:
            _write_sweep(f.create_group(L.sweep_path(sw.name)), sw)
        for name, message in run.failures.items():
            f.create_group(L.failure_path(name)).attrs[L.FAILURE_MESSAGE] = str(message)
        if run.stage_times:
            _set_attrs(f, {f"time_{k.replace(' ', '_')}_s": float(v) for k, v in run.stage_times.items()})
    return path


def store_verifications(path: str | Path, verifications: Mapping[str, VerificationResult]) -> None:
    """Replace the verification groups of stored controllers.

    The file is rewritten through a temporary copy, so an error leaves it untouched.

    Parameters
    ----------
    path : str or pathlib.Path
        An existing result file.
    verifications : mapping of str to VerificationResult
        By controller key (``<design>/<level>``, ``references/<r>``, ``references/<r>/discrete``;
        see :mod:`.layout`).

    Returns
    -------
    None
    """
    path = Path(path)
    with atomic_h5(path, copy_from=path) as f:
        for key, v in verifications.items():
            base = L.key_verification_path(key)
            if base in f:
                del f[base]
            write_verification(f.create_group(base), v)
