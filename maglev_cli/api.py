"""The Python API of maglev: load a spec, run it (or one design), open a result file as typed records.

For notebooks and scripts; the command line (:mod:`maglev_cli.cli`) is built on the same functions.
Systems are ``control.StateSpace`` objects, arrays NumPy arrays over frequency (rad/s) or time (s)::

    from maglev_cli import api

    spec = api.load("specs/beam.yaml")              # validated Spec (bad input: SpecError naming the key)
    run = api.run(spec, out="results")              # RunResult; with out: writes <out>/<name>/<name>.h5 + report
    design = api.run_design(spec, "dk")             # one design only: DesignResult, nothing written
    result = api.open_result("results/beam/beam.h5")
    K = result.designs["dk"].controllers["full"]    # control.StateSpace
    mu = result.designs["dk"].verification["full"]  # omega, mu_upper, mu_lower, ... and the peaks

Errors are those of the pipeline: :class:`maglev_cli.errors.SpecError` for bad input (the message names
the spec key), other :class:`maglev_cli.errors.MaglevError` subclasses for numerical failures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np
import yaml

from maglev_cli.artifacts.read import ResultData, read_result
from maglev_cli.errors import SpecError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.pipeline.design import run_design as _run_design
from maglev_cli.pipeline.run import run_design_file, run_spec
from maglev_cli.progress import Progress, quiet
from maglev_cli.results import DesignResult, GeneralizedPlantRecord, MarginsResult, RunResult
from maglev_cli.spec import Spec, load_spec, parse_spec

__all__ = ["DesignRecord", "Result", "Verification", "load", "open_result", "parse", "run", "run_design"]


def load(path: str | Path) -> Spec:
    """Load and validate a spec file.

    Parameters
    ----------
    path : str or pathlib.Path
        A YAML spec (README, "Spec format").

    Returns
    -------
    Spec
        The validated spec (pass the path itself to :func:`run` to store the file's own text).

    Raises
    ------
    SpecError
        For a missing file or bad input (the message names the key path).
    """
    spec, _ = load_spec(path)
    return spec


def parse(text: str) -> Spec:
    """Validate a spec given as YAML text.

    Parameters
    ----------
    text : str
        The spec's YAML.

    Returns
    -------
    Spec

    Raises
    ------
    SpecError
        For bad input.
    """
    return parse_spec(text, "<api>")


def run(spec: Spec | str | Path, *, text: str | None = None, out: str | Path | None = None,
        progress: Progress | None = None) -> RunResult:
    """Run every design, reference, sweep and study of a spec.

    Parameters
    ----------
    spec : Spec, str or pathlib.Path
        A validated spec or the path of a spec file.
    text : str, optional
        The spec's YAML text, stored in the result (default: the file's text, or the spec dumped to YAML).
    out : str or pathlib.Path, optional
        With a path spec: the output folder; the run writes ``out/<name>/<name>.h5`` and ``report.html``
        as ``maglev design`` does. Without it nothing is written.
    progress : callable, optional
        Receives one line of text per event (``print`` shows them); default silent.

    Returns
    -------
    RunResult
        Designs with ``control.StateSpace`` controllers, verifications, margins, simulations.

    Raises
    ------
    SpecError
        For bad input, or ``out`` given with an in-memory spec (write it to a file first).
    """
    progress = progress or quiet
    if isinstance(spec, (str, Path)):
        if out is not None:
            return run_design_file(spec, out, progress).run
        spec, file_text = load_spec(spec)
        return run_spec(spec, text or file_text, progress)
    if out is not None:
        raise SpecError("", "api.run(out=...) writes files for a spec file; pass its path, not a Spec")
    return run_spec(spec, text or _dump(spec), progress)


def _dump(spec: Spec) -> str:
    """The spec as YAML (for the result file of an in-memory spec)."""
    return yaml.safe_dump(spec.model_dump(mode="json", exclude_none=True, by_alias=True), sort_keys=False)


def run_design(spec: Spec | str | Path, name: str, progress: Progress | None = None) -> DesignResult:
    """Run one design of a spec: synthesis, verification, margins, reduction, discretization, simulation.

    Parameters
    ----------
    spec : Spec, str or pathlib.Path
        A validated spec or the path of a spec file.
    name : str
        The design's key in ``designs``.
    progress : callable, optional
        Progress channel; default silent.

    Returns
    -------
    DesignResult
        ``controller`` (full), ``reduced``, ``discrete`` (``control.StateSpace`` or None),
        ``verification`` and ``margins`` by level, ``simulations`` by case.

    Raises
    ------
    SpecError
        If the spec has no design ``name``, or for bad input.
    """
    if isinstance(spec, (str, Path)):
        spec, _ = load_spec(spec)
    if name not in spec.designs:
        raise SpecError("designs", f"no design {name!r}; the spec has {', '.join(spec.designs) or 'none'}")
    plant = build_plant(spec)
    gp = build_generalized_plant(spec, plant, name) if spec.interconnection is not None else None
    return _run_design(spec, name, gp, plant, progress or quiet)


@dataclass(frozen=True)
class Verification:
    """Mu analysis of one controller level, from a result file.

    Attributes
    ----------
    omega : numpy.ndarray
        Frequency grid (rad/s).
    mu_upper, mu_lower : numpy.ndarray
        Bounds of mu for the whole block structure (robust performance with a performance block).
    curves : dict of str to numpy.ndarray
        Every stored curve on ``omega`` (``rs_upper``, ``rs_lower``, ``np_sigma``, ``sigma_max``, ...).
    mu_peak, mu_lower_peak, mu_peak_omega : float
        The stored peaks.
    closed_loop_stable : bool
    """

    omega: np.ndarray
    mu_upper: np.ndarray
    mu_lower: np.ndarray
    curves: dict
    mu_peak: float
    mu_lower_peak: float
    mu_peak_omega: float
    closed_loop_stable: bool


@dataclass(frozen=True)
class DesignRecord:
    """A stored design or reference with python-control systems.

    Attributes
    ----------
    name, kind, method : str
        ``kind`` is ``"design"`` or ``"reference"``; ``method`` None for a reference.
    controllers : dict of str to control.StateSpace
        By level: ``full``, ``reduced``, ``discrete`` (discrete ones carry ``dt``).
    verification : dict of str to Verification
        By level.
    margins : dict of str to MarginsResult
        By level (loop-at-a-time and simultaneous, at the plant input and output).
    attrs : dict
        Every stored attribute of the design (gamma, mu_peak, ...).
    simulations : dict of str to tuple
        By case: ``(t, y, u)`` with ``y``, ``u`` shaped ``(len(t), channels)``.
    worst_case : dict of str to WorstCaseResult
        By level: robust stability margin, worst-case gain bounds and the perturbations
        (``designs/<d>/worst_case``; empty where none is stored).
    """

    name: str
    kind: str
    method: str | None
    controllers: dict
    verification: dict
    margins: dict
    attrs: dict
    simulations: dict = field(default_factory=dict)
    worst_case: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Result:
    """A result file as typed records.

    Attributes
    ----------
    path : pathlib.Path
    spec_name : str
    spec_yaml : str or None
        The spec as run.
    plant : control.StateSpace or None
        The nominal plant.
    generalized_plant : GeneralizedPlantRecord or None
        P with signal names, block structure and weights (mu can be recomputed from it).
    designs, references : dict of str to DesignRecord
    raw : ResultData
        The reader's records (:mod:`maglev_cli.artifacts.read`), for everything else stored.
    """

    path: Path
    spec_name: str
    spec_yaml: str | None
    plant: ct.StateSpace | None
    generalized_plant: GeneralizedPlantRecord | None
    designs: dict
    references: dict
    raw: ResultData


def _record(d) -> DesignRecord:
    ver = {}
    for level, v in d.verification.items():
        a = v.attrs
        ver[level] = Verification(v.omega, v.curves.get("mu_upper"), v.curves.get("mu_lower"), dict(v.curves),
                                  float(a.get("mu_peak", np.nan)), float(a.get("mu_lower_peak", np.nan)),
                                  float(a.get("mu_peak_omega", np.nan)), bool(a.get("closed_loop_stable", False)))
    controllers = {level: c.to_state_space() for level, c in d.controllers.items()}
    sims = {s.case: (s.t, s.y, s.u) for s in d.simulations}
    margins: dict[str, MarginsResult] = dict(d.margins)
    return DesignRecord(d.name, d.kind, d.method, controllers, ver, margins, dict(d.attrs), sims,
                        dict(getattr(d, "worst_case", {}) or {}))


def open_result(path: str | Path) -> Result:
    """Open a result file written by ``maglev design`` (or :func:`run` with ``out``).

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.h5`` file.

    Returns
    -------
    Result
        Plant, generalized plant, designs and references with ``control.StateSpace`` controllers.

    Raises
    ------
    SpecError
        If the file does not exist or is not a maglev result file.
    """
    data = read_result(path, require=True)
    return Result(data.path, str(data.attrs.get("spec_name", data.path.stem)), data.spec_yaml,
                  data.plant.to_state_space() if data.plant is not None else None, data.generalized_plant,
                  {d.name: _record(d) for d in data.designs}, {r.name: _record(r) for r in data.references}, data)
