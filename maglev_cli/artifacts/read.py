"""Read a maglev result file into plain, frozen records.

A tolerant reader of the layout in :mod:`.layout` (the README's "HDF5
layout"): every group except the root is optional, and a malformed optional
group becomes a ``problems`` note on its record instead of stopping the whole
report. Readers that need the core of a run (``maglev analyze``) ask for it
with ``read_result(path, require=True)``. Files written before the layout
moved into :mod:`maglev_cli.artifacts` read the same way (the layout did not
change); where an attribute was added later, the record says how it falls
back (:attr:`DesignData.scalings`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import control as ct
import h5py
import numpy as np
import yaml
from pydantic import ValidationError

from maglev_cli.artifacts import layout as L
from maglev_cli.artifacts.analysis_io import (DSCALES, GENERALIZED_PLANT, MARGINS, read_dscales,
                                              read_generalized_plant, read_margins)
from maglev_cli.artifacts.worstcase_io import WORST_CASE, read_worst_case
from maglev_cli.errors import MaglevError, ModelError, SpecError
from maglev_cli.artifacts.validate import ResultFileError, validate_file
from maglev_cli.results import DScalesRecord, GeneralizedPlantRecord
from maglev_cli.spec import DKIterationDesign, parse_spec
from maglev_cli.systems import state_space

DK_METHOD = "dk_iteration"


@dataclass(frozen=True)
class StateSpaceData:
    """State-space matrices of one stored system, plus its group attributes."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    attrs: dict = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def dt(self):
        """Sample time of a discrete system, None for continuous time."""
        return self.attrs.get(L.DT)

    @property
    def input_names(self) -> tuple[str, ...] | None:
        """The controller's input signal names in column order (None in files written before they were stored)."""
        names = self.attrs.get(L.INPUT_NAMES)
        return None if names is None else tuple(str(n) for n in np.atleast_1d(names))

    @property
    def output_names(self) -> tuple[str, ...] | None:
        """The output signal names in row order (None in files written before they were stored)."""
        names = self.attrs.get(L.OUTPUT_NAMES)
        return None if names is None else tuple(str(n) for n in np.atleast_1d(names))

    def poles(self) -> np.ndarray:
        """Eigenvalues of A.

        Returns
        -------
        numpy.ndarray
            Complex poles (empty for a system without states).
        """
        return np.linalg.eigvals(self.A) if self.n_states else np.zeros(0, dtype=complex)

    def to_state_space(self) -> ct.StateSpace:
        """The stored system as a python-control system.

        Returns
        -------
        control.StateSpace
            Continuous time, or discrete with the stored ``dt``.
        """
        dt = self.dt
        return state_space(self.A, self.B, self.C, self.D, float(dt) if dt else None)


@dataclass(frozen=True)
class VerificationData:
    """Mu bounds (and optional closed-loop norms) of one verification level."""

    level: str
    attrs: dict
    curves: dict  # name -> 1-D array on omega: mu_upper, mu_lower, sigma_max, rs_upper, ...
    omega: np.ndarray | None


@dataclass(frozen=True)
class IterationData:
    """One D-K iteration: attributes and mu bounds."""

    k: int
    attrs: dict
    omega: np.ndarray | None
    mu_upper: np.ndarray | None
    mu_lower: np.ndarray | None
    dscales: DScalesRecord | None = None  # the D scalings this K step used (data and fit); None at k = 1


@dataclass(frozen=True)
class SimulationData:
    """One simulated case: time, outputs and inputs as (len(t), channels)."""

    case: str
    attrs: dict
    t: np.ndarray
    y: np.ndarray
    u: np.ndarray | None


@dataclass(frozen=True)
class VerdictData:
    """A design's stored requirement checks: one dict per entry (requirement, level, case, metric, value,
    limit, passed, relation, note) and whether all passed."""

    entries: tuple
    passed: bool
    n_failed: int

    @property
    def failed(self) -> list[dict]:
        """The entries that did not pass."""
        return [e for e in self.entries if not e[L.VERDICT_PASSED]]


@dataclass(frozen=True)
class DesignData:
    """A design (kind ``"design"``) or a published reference (kind ``"reference"``)."""

    name: str
    kind: str
    attrs: dict
    controllers: dict  # level ("full", "reduced", "discrete") -> StateSpaceData
    hsv: np.ndarray | None
    iterations: list
    verification: dict  # level -> VerificationData
    simulations: list
    problems: list
    studies: dict = field(default_factory=dict)  # name -> {dataset or attribute name: value}
    # dk_iteration designs: "d" (D-K) or "dg" (D-G-K); None for other methods or when unknown. The stored
    # attr where present; files written before it was stored: the spec parser's value for the stored spec.
    scalings: str | None = None
    reference_discrete: StateSpaceData | None = None  # a reference's discretized controller (references/<r>/discrete)
    verdict: "VerdictData | None" = None  # designs/<d>/verdict (None in files written before verdicts)
    margins: dict = field(default_factory=dict)  # level -> MarginsResult (designs/<d>/margins; absent: empty)
    worst_case: dict = field(default_factory=dict)  # level -> WorstCaseResult (designs/<d>/worst_case; absent: empty)
    # designs/<d>/generalized_plant: a design's own P (its systems or r); None: the shared /generalized_plant applies
    generalized_plant: GeneralizedPlantRecord | None = None

    @property
    def method(self) -> str | None:
        """The design method (None for a reference)."""
        return self.attrs.get(L.METHOD)

    @property
    def gamma(self) -> float | None:
        """The stored gamma attr (None when absent)."""
        value = self.attrs.get(L.GAMMA)
        return None if value is None else float(value)


@dataclass(frozen=True)
class SweepData:
    """A parameter sweep as a table of rows."""

    name: str
    columns: list
    rows: list
    problems: list
    effects: list = field(default_factory=list)  # one-at-a-time sweeps: one dict per parameter (effects dataset)


@dataclass(frozen=True)
class ResultData:
    """Everything the report shows, read from one result file."""

    path: Path
    attrs: dict
    spec_yaml: str | None
    plant: StateSpaceData | None
    designs: list
    references: list
    sweeps: list
    problems: list
    failures: dict = field(default_factory=dict)  # failed design -> its message (/failures)
    generalized_plant: GeneralizedPlantRecord | None = None  # /generalized_plant (None in older files)

    def design(self, name: str) -> DesignData:
        """The design ``name``.

        Parameters
        ----------
        name : str
            Design name.

        Returns
        -------
        DesignData

        Raises
        ------
        SpecError
            If the file holds no such design.
        """
        for d in self.designs:
            if d.name == name:
                return d
        raise SpecError("", f"{self.path} has no design {name!r}; it has {', '.join(d.name for d in self.designs) or 'none'}")

    def controllers(self) -> dict[str, StateSpaceData]:
        """Every stored controller by key (see :mod:`maglev_cli.artifacts.layout`).

        Returns
        -------
        dict of str to StateSpaceData
            ``<design>/<level>`` (levels full, reduced, discrete), then ``references/<r>`` and
            ``references/<r>/discrete``.
        """
        out = {}
        for d in self.designs:
            for level, c in d.controllers.items():
                out[L.design_controller_key(d.name, level)] = c
        for r in self.references:
            if "full" in r.controllers:
                out[L.reference_controller_key(r.name)] = r.controllers["full"]
            if r.reference_discrete is not None:
                out[L.reference_controller_key(r.name, discrete=True)] = r.reference_discrete
        return out


def to_python(value):
    """Convert an HDF5 attribute value to plain Python (str, float, int, bool, list).

    Parameters
    ----------
    value : object
        An attribute or dataset value as h5py returns it (bytes, numpy scalar or array, ...).

    Returns
    -------
    object
        ``str`` for bytes, a Python scalar for a numpy scalar, a list for an array; anything else unchanged.
    """
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray):
        if value.ndim == 0:
            return to_python(value[()])
        return [to_python(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _attrs(obj) -> dict:
    return {str(key): to_python(val) for key, val in obj.attrs.items()}


def _dataset(group, name):
    """The dataset ``name`` of ``group`` as an array, or None if absent."""
    obj = group.get(name) if group is not None else None
    return np.asarray(obj[()]) if isinstance(obj, h5py.Dataset) else None


def _group(parent, name):
    obj = parent.get(name) if parent is not None else None
    return obj if isinstance(obj, h5py.Group) else None


def _numeric_order(keys):
    """Sort group names numerically when they are integers (iterations 1, 2, ..., 10)."""
    return sorted(keys, key=lambda s: (0, int(s), "") if str(s).isdigit() else (1, 0, str(s)))


def _read_state_space(group) -> StateSpaceData:
    """Read ``{A, B, C, D}`` of a group and check that the shapes agree.

    Raises
    ------
    ModelError
        If a matrix is missing or the shapes do not agree.
    """
    mats = {}
    for key in L.MATRICES:
        arr = _dataset(group, key)
        if arr is None:
            raise ModelError(f"{group.name}: dataset {key} is missing; a stored system needs A, B, C, D")
        mats[key] = np.atleast_2d(np.asarray(arr, dtype=float))
    A, B, C, D = (mats[k] for k in L.MATRICES)
    # A 0-state system may be stored with empty A, B, C; only D carries shape then.
    n = A.shape[0] if A.size else 0
    p, m = D.shape
    if n and (A.shape != (n, n) or B.shape != (n, m) or C.shape != (p, n)):
        raise ModelError(
            f"{group.name}: inconsistent shapes A{A.shape} B{B.shape} C{C.shape} D{D.shape}"
        )
    if n == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0))
    return StateSpaceData(A, B, C, D, _attrs(group))


def _read_verification(group, level) -> VerificationData:
    omega = _dataset(group, L.OMEGA)
    curves = {}
    for key, obj in group.items():
        if key == L.OMEGA or not isinstance(obj, h5py.Dataset):
            continue
        arr = np.asarray(obj[()], dtype=float).ravel()
        if omega is not None and arr.shape == omega.ravel().shape:
            curves[key] = arr
    return VerificationData(level, _attrs(group), curves,
                            None if omega is None else np.asarray(omega, dtype=float).ravel())


def _time_major(arr, n_t):
    """Return ``arr`` as ``(n_t, channels)``; the time axis may be stored first or last."""
    arr = np.asarray(arr, dtype=float)
    if arr.ndim == 1 and arr.size == n_t:
        return arr[:, None]
    if arr.ndim == 2 and arr.shape[0] == n_t:
        return arr
    if arr.ndim == 2 and arr.shape[1] == n_t:
        return arr.T
    raise ModelError(f"array of shape {arr.shape} has no axis of length len(t) = {n_t}")


def _read_simulation(group, case) -> SimulationData:
    t = _dataset(group, "t")
    y = _dataset(group, "y")
    if t is None or y is None:
        raise ModelError(f"{group.name}: a simulation needs datasets t and y")
    t = np.asarray(t, dtype=float).ravel()
    u = _dataset(group, "u")
    return SimulationData(case, _attrs(group), t, _time_major(y, t.size),
                          None if u is None else _time_major(u, t.size))


def _read_design(group, name, kind) -> DesignData:
    problems = []
    controllers = {}
    hsv = None
    ctrl = _group(group, L.CONTROLLER)
    if ctrl is not None:
        # References store the controller directly in controller/{A,B,C,D}.
        sources = [("full", ctrl)] if "A" in ctrl else [
            (lvl, _group(ctrl, lvl)) for lvl in L.LEVELS if _group(ctrl, lvl) is not None]
        for level, sub in sources:
            try:
                controllers[level] = _read_state_space(sub)
            except ModelError as exc:
                problems.append(f"controller/{level}: {exc}")
        reduced = _group(ctrl, "reduced")
        hsv = _dataset(reduced, "hsv")
        if hsv is None and reduced is not None and "hsv" in reduced.attrs:  # the pipeline stores it as an attr
            hsv = np.asarray(reduced.attrs["hsv"])
        if hsv is not None:
            hsv = np.asarray(hsv, dtype=float).ravel()
    reduced_ref = _group(group, L.REFERENCE_REDUCED) if kind == "reference" else None
    if reduced_ref is not None:  # a reference with reduce: its reduced controller is its "reduced" level
        try:
            controllers["reduced"] = _read_state_space(reduced_ref)
            if "hsv" in reduced_ref.attrs:
                hsv = np.asarray(reduced_ref.attrs["hsv"], dtype=float).ravel()
        except ModelError as exc:
            problems.append(f"{L.REFERENCE_REDUCED}: {exc}")
    reference_discrete = None
    discrete = _group(group, L.REFERENCE_DISCRETE) if kind == "reference" else None
    if discrete is not None:
        try:
            reference_discrete = _read_state_space(discrete)
        except ModelError as exc:
            problems.append(f"{L.REFERENCE_DISCRETE}: {exc}")
    iterations = []
    its = _group(group, L.ITERATIONS)
    for key in _numeric_order(its.keys()) if its is not None else []:
        sub = _group(its, key)
        if sub is None:
            continue
        omega = _dataset(sub, L.OMEGA)
        iterations.append(IterationData(
            int(key) if str(key).isdigit() else len(iterations) + 1, _attrs(sub),
            None if omega is None else np.asarray(omega, dtype=float).ravel(),
            *(None if _dataset(sub, k) is None else np.asarray(_dataset(sub, k), dtype=float).ravel()
              for k in (L.MU_UPPER, L.MU_LOWER)), _optional(read_dscales, _group(sub, DSCALES), problems,
                                                           f"iterations/{key}/{DSCALES}")))
    verification = {}
    ver = _group(group, L.VERIFICATION)
    for level in L.LEVELS + tuple(sorted(set(ver.keys()) - set(L.LEVELS)) if ver is not None else ()):
        sub = _group(ver, level)
        if sub is not None:
            verification[level] = _read_verification(sub, level)
    simulations = []
    sims = _group(group, L.SIMULATION)
    for case in sorted(sims.keys()) if sims is not None else []:
        sub = _group(sims, case)
        if sub is None:
            continue
        try:
            simulations.append(_read_simulation(sub, case))
        except ModelError as exc:
            problems.append(f"simulation/{case}: {exc}")
    studies = {}
    for study in L.STUDY_GROUPS:
        sub = _group(group, study)
        if sub is not None:
            values = {k: np.asarray(sub[k][()]) for k in sub if isinstance(sub[k], h5py.Dataset)}
            studies[study] = {**values, **_attrs(sub)}
    verdict = None
    vgroup = _group(group, L.VERDICT)
    if vgroup is not None:
        try:
            verdict = _read_verdict(vgroup)
        except (ModelError, KeyError, ValueError, TypeError) as exc:
            problems.append(f"{L.VERDICT}: {exc}")
    margins = _optional(read_margins, _group(group, MARGINS), problems, MARGINS) or {}
    worst_case = _optional(read_worst_case, _group(group, WORST_CASE), problems, WORST_CASE) or {}
    own_gp = _optional(read_generalized_plant, _group(group, GENERALIZED_PLANT), problems, GENERALIZED_PLANT)
    attrs = _attrs(group)
    scalings = attrs.get(L.SCALINGS) if kind == "design" and attrs.get(L.METHOD) == DK_METHOD else None
    return DesignData(name, kind, attrs, controllers, hsv, iterations, verification, simulations, problems,
                      studies, None if scalings is None else str(scalings), reference_discrete, verdict,
                      margins, worst_case, own_gp)


def _read_verdict(group) -> VerdictData:
    """The ``entries`` table and pass flag of a verdict group."""
    table = group.get(L.VERDICT_ENTRIES)
    if not isinstance(table, h5py.Dataset) or not table.dtype.names:
        raise ModelError(f"{group.name}: no compound dataset {L.VERDICT_ENTRIES}")
    columns = L.VERDICT_TEXT_COLUMNS + L.VERDICT_NUMBER_COLUMNS + (L.VERDICT_PASSED,)
    missing = [c for c in columns if c not in table.dtype.names]
    if missing:
        raise ModelError(f"{group.name}/{L.VERDICT_ENTRIES}: columns {', '.join(missing)} missing")
    entries = tuple({c: to_python(rec[c]) for c in columns} for rec in np.atleast_1d(table[()]))
    for e in entries:
        e[L.VERDICT_PASSED] = bool(e[L.VERDICT_PASSED])
    n_failed = sum(1 for e in entries if not e[L.VERDICT_PASSED])
    return VerdictData(entries, n_failed == 0, n_failed)


def _optional(reader, group, problems: list, label: str):
    """``reader(group)``; a malformed optional group becomes a problem note and None."""
    try:
        return reader(group)
    except (KeyError, ValueError, TypeError, OSError) as exc:
        problems.append(f"{label}: unreadable ({exc})")
        return None


def _read_sweep(group, name) -> SweepData:
    table = group.get(L.TABLE)
    problems = []
    if isinstance(table, h5py.Dataset) and table.dtype.names:
        # Compound dataset: one field per column.
        data = table[()]
        columns = list(table.dtype.names)
        rows = [[to_python(rec[c]) for c in columns] for rec in np.atleast_1d(data)]
    elif isinstance(table, h5py.Group) or (table is None and len(group) > 0):
        # One 1-D dataset per column, in table/ or directly in the sweep group.
        source = table if isinstance(table, h5py.Group) else group
        cols = {k: np.atleast_1d(v[()]) for k, v in source.items() if isinstance(v, h5py.Dataset)}
        lengths = {len(v) for v in cols.values()}
        if len(lengths) > 1:
            problems.append(f"columns have different lengths {sorted(lengths)}; table not shown")
            cols = {}
        columns = list(cols)
        rows = [[to_python(cols[c][i]) for c in columns] for i in range(lengths.pop() if cols else 0)]
    elif isinstance(table, h5py.Dataset):
        # Plain 2-D array; column names may be in attr "columns".
        data = np.atleast_2d(table[()])
        columns = to_python(table.attrs.get("columns", [f"c{i}" for i in range(data.shape[1])]))
        rows = [[to_python(v) for v in row] for row in data]
    else:
        columns, rows = [], []
        problems.append("no table stored")
    effects = []
    eff = group.get(L.EFFECTS)
    if isinstance(eff, h5py.Dataset) and eff.dtype.names:
        effects = [{c: to_python(rec[c]) for c in eff.dtype.names} for rec in np.atleast_1d(eff[()])]
    return SweepData(name, list(columns), rows, problems, effects)


def spec_scalings(spec_text: str | None) -> dict[str, str]:
    """The ``scalings`` setting of each dk_iteration design of a spec text, as the spec parser reads it.

    The spec schema supplies the default for a design without the key. A text
    that no longer validates as a whole (written for an older schema, or a
    fragment) is read design by design with the schema's own D-K design model.

    Parameters
    ----------
    spec_text : str or None
        Spec YAML (for example the ``/spec_yaml`` of a result file).

    Returns
    -------
    dict of str to str
        ``{design: "d" | "dg"}``; empty when the text holds no readable dk_iteration design.
    """
    try:
        spec = parse_spec(spec_text or "", "the stored spec")
    except SpecError:
        spec = None
    if spec is not None:
        return {name: str(d.scalings) for name, d in spec.designs.items() if d.method == DK_METHOD}
    try:
        data = yaml.safe_load(spec_text or "")
    except yaml.YAMLError:
        return {}
    designs = data.get("designs") if isinstance(data, dict) else None
    out = {}
    for name, d in designs.items() if isinstance(designs, dict) else ():
        if isinstance(d, dict) and d.get("method") == DK_METHOD:
            try:
                out[str(name)] = str(DKIterationDesign.model_validate(d).scalings)
            except ValidationError:
                continue
    return out


def _fill_scalings(designs: list, spec_yaml: str | None) -> list:
    """dk_iteration designs without a stored ``scalings`` attr (older files) get the stored spec's value."""
    missing = {d.name for d in designs if d.method == DK_METHOD and d.scalings is None}
    if not missing:
        return designs
    from_spec = spec_scalings(spec_yaml)
    out = []
    for d in designs:
        if d.name in missing:
            value = from_spec.get(d.name)
            d = replace(d, scalings=value, problems=d.problems + (
                [] if value is not None else ["scalings: not stored, and the stored spec does not give them"]))
        out.append(d)
    return out


def _check_core(f, path: Path) -> None:
    if L.SPEC_YAML not in f or L.PLANT not in f:
        raise SpecError("", f"{path} is not a maglev result file (no /{L.SPEC_YAML} or /{L.PLANT})")


def _open(path: Path):
    """Open an existing HDF5 file read-only; a missing or non-HDF5 file is an argument error."""
    if not path.is_file():
        raise SpecError("", f"result file {path} does not exist; pass the .h5 file written by 'maglev design'")
    if not h5py.is_hdf5(path):
        raise SpecError("", f"{path} is not an HDF5 file; pass the .h5 file written by 'maglev design'")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise SpecError("", f"{path} is not a readable HDF5 file ({exc})") from None
    try:
        validate_file(f)  # sizes, kinds, shapes, finiteness: exit 2 naming the dataset (issue 11)
    except BaseException:
        f.close()
        raise
    return f


def check_result_file(h5_path) -> Path:
    """Check that a path is a maglev result file (an HDF5 file with ``/spec_yaml`` and ``/plant``).

    Parameters
    ----------
    h5_path : str or pathlib.Path
        Path to the ``.h5`` file.

    Returns
    -------
    pathlib.Path
        The path.

    Raises
    ------
    SpecError
        If the file does not exist, is not HDF5, or is not a maglev result file (a bad argument).
    """
    path = Path(h5_path)
    with _open(path) as f:
        _check_core(f, path)
    return path


def read_result(h5_path, require: bool = False) -> ResultData:
    """Read a maglev result file (see :func:`_read_result`); a library error while reading is exit 2.

    Parameters
    ----------
    h5_path : str or pathlib.Path
        Path to the ``.h5`` file written by the pipeline.
    require : bool
        Demand the core of a run (see :func:`_read_result`).

    Returns
    -------
    ResultData

    Raises
    ------
    SpecError
        A missing, non-HDF5 or malformed file (:class:`ResultFileError` naming the dataset where known).
    ModelError
        With ``require``, if the stored plant or a stored controller is malformed.
    """
    try:
        return _read_result(h5_path, require)
    except (ValueError, TypeError, KeyError, IndexError, OSError) as exc:
        if isinstance(exc, MaglevError):  # our own messages (SpecError, ModelError) pass unchanged
            raise
        raise ResultFileError("", f"{h5_path}: cannot read the file ({type(exc).__name__}: {exc})") from None


def _read_result(h5_path, require: bool = False) -> ResultData:
    """Read a maglev result file.

    Parameters
    ----------
    h5_path : str or pathlib.Path
        Path to the ``.h5`` file written by the pipeline.
    require : bool
        Demand the core of a run, for readers that compute with it (``maglev analyze``):
        ``/spec_yaml`` and ``/plant`` present, and the plant and every controller readable.
        Without it every group is optional and problems become notes on the records.

    Returns
    -------
    ResultData

    Raises
    ------
    SpecError
        If the file does not exist or is not an HDF5 file (a bad argument); with ``require``,
        also if it is not a maglev result file.
    ModelError
        With ``require``, if the stored plant or a stored controller is malformed.
    """
    path = Path(h5_path)
    problems = []
    with _open(path) as f:
        if require:
            _check_core(f, path)
        spec = _dataset(f, L.SPEC_YAML)
        spec_yaml = None if spec is None else to_python(spec[()] if spec.ndim == 0 else spec.ravel()[0])
        spec_yaml = None if spec_yaml is None else str(spec_yaml)
        plant = None
        nominal = _group(f, L.PLANT_NOMINAL) if _group(f, L.PLANT) is not None else None
        if nominal is not None:
            try:
                plant = _read_state_space(nominal)
            except ModelError as exc:
                problems.append(f"{L.PLANT_NOMINAL}: {exc}")
        designs = [_read_design(_group(f[L.DESIGNS], k), k, "design")
                   for k in sorted(_group(f, L.DESIGNS) or []) if _group(f[L.DESIGNS], k) is not None]
        references = [_read_design(_group(f[L.REFERENCES], k), k, "reference")
                      for k in sorted(_group(f, L.REFERENCES) or []) if _group(f[L.REFERENCES], k) is not None]
        sweeps = [_read_sweep(_group(f[L.SWEEPS], k), k)
                  for k in sorted(_group(f, L.SWEEPS) or []) if _group(f[L.SWEEPS], k) is not None]
        attrs = _attrs(f)
        generalized_plant = _optional(read_generalized_plant, _group(f, GENERALIZED_PLANT), problems,
                                      GENERALIZED_PLANT)
        failed = _group(f, L.FAILURES)
        failures = {k: str(to_python(failed[k].attrs.get(L.FAILURE_MESSAGE, "")))
                    for k in sorted(failed or []) if _group(failed, k) is not None}
    designs = _fill_scalings(designs, spec_yaml)
    if require:
        broken = problems + [f"{d.kind} {d.name}: {p}" for d in designs + references for p in d.problems
                             if p.startswith((f"{L.CONTROLLER}/", f"{L.REFERENCE_DISCRETE}:"))]
        if plant is None and not broken:
            broken.append(f"{L.PLANT_NOMINAL} is absent")
        if broken:
            raise ModelError(f"{path}: " + "; ".join(broken))
    return ResultData(path, attrs, spec_yaml, plant, designs, references, sweeps, problems, failures,
                      generalized_plant)
