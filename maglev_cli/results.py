"""Typed results that flow between the pipeline stages (frozen dataclasses).

Data flows one way: ``Spec -> PlantModel -> GeneralizedPlant -> DesignResult
-> VerificationResult -> RunResult``; :mod:`maglev_cli.artifacts` stores a
:class:`RunResult` and nothing else writes files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import control as ct
import numpy as np

from maglev_cli.uncertainty import BlockStructure


@dataclass(frozen=True)
class VerificationResult:
    """Robustness analysis of one closed loop.

    ``mu_upper``/``mu_lower`` are the bounds for the whole block structure
    (robust performance when a performance block is present);
    ``rs_upper``/``rs_lower`` those for the uncertainty blocks alone (robust
    stability) and ``np_sigma`` the largest singular value of the
    performance channel (nominal performance).
    """

    level: str
    closed_loop_stable: bool
    closed_loop_max_real_pole: float
    omega: np.ndarray
    mu_upper: np.ndarray
    mu_lower: np.ndarray
    sigma_max: np.ndarray
    rs_upper: np.ndarray | None = None
    rs_lower: np.ndarray | None = None
    np_sigma: np.ndarray | None = None
    dt: float | None = None
    d_scales: np.ndarray | None = None  # (n_blocks, F): the upper bound's D scalings, input to the D step
    complex_upper: np.ndarray | None = None  # with real blocks: the upper bound with every block complex
    # with real blocks: the mixed (D,G) bound's own scalings, a consistent pair for the D-G-K step
    # (MuBoundsResult.d_scales / g_scales: g normalized by mu_upper at each frequency)
    mixed_d_scales: np.ndarray | None = None  # (n_blocks, F)
    g_scales: np.ndarray | None = None  # (n_blocks, F), zero on complex blocks

    @property
    def peak_index(self) -> int:
        """Index of the largest upper bound."""
        return int(np.argmax(self.mu_upper))

    @property
    def mu_peak(self) -> float:
        """Largest mu upper bound over the grid (inf if the loop is unstable)."""
        return float(self.mu_upper[self.peak_index]) if self.closed_loop_stable else float("inf")

    @property
    def mu_peak_omega(self) -> float:
        """Frequency of the largest upper bound (rad/s)."""
        return float(self.omega[self.peak_index])

    @property
    def mu_lower_peak(self) -> float:
        """Largest lower bound over the grid (a certified lower bound of the peak)."""
        return float(np.max(self.mu_lower)) if self.closed_loop_stable else float("inf")

    @property
    def gap_at_peak(self) -> float:
        """Relative gap (upper - lower) / upper at the frequency of the upper peak."""
        i = self.peak_index
        return float((self.mu_upper[i] - self.mu_lower[i]) / self.mu_upper[i]) if self.mu_upper[i] > 0 else 0.0

    def attrs(self) -> dict[str, float | bool]:
        """Scalar summary, as stored in the HDF5 attributes."""
        out: dict[str, float | bool] = {
            "mu_peak": self.mu_peak,
            "mu_peak_omega": self.mu_peak_omega,
            "mu_lower_peak": self.mu_lower_peak,
            "mu_gap_at_peak": self.gap_at_peak,
            "closed_loop_stable": bool(self.closed_loop_stable),
            "closed_loop_max_real_pole": float(self.closed_loop_max_real_pole),
        }
        if self.rs_upper is not None:
            out["rs_peak"] = float(np.max(self.rs_upper))
        if self.np_sigma is not None:
            out["np_peak"] = float(np.max(self.np_sigma))
        if self.complex_upper is not None:
            out["complex_mu_peak"] = float(np.max(self.complex_upper)) if self.closed_loop_stable else float("inf")
        return out


@dataclass(frozen=True)
class LoopMargins:
    """Loop-at-a-time margins of one channel (the others closed), at the plant input or output.

    Attributes
    ----------
    point : str
        ``"input"`` (loop ``K G``) or ``"output"`` (loop ``G K``).
    channel : int
        Index of the broken channel.
    name : str
        The plant input (or output) it is.
    gain_margin, phase_crossover : float
        Classical gain margin (a factor, not dB; inf without a phase crossover) and its frequency (rad/s).
    phase_margin, gain_crossover : float
        Classical phase margin (degrees; inf without a gain crossover) and its frequency (rad/s).
    disk_alpha : float
        Balanced disk margin ``alpha = 1 / max |S - 1/2|``.
    disk_gain_low, disk_gain_high : float
        The gain range the disk covers (factors).
    disk_phase : float
        The phase variation (+- degrees) the disk covers.
    disk_omega : float
        Frequency of the smallest disk margin (rad/s).
    """

    point: str
    channel: int
    name: str
    gain_margin: float
    phase_crossover: float
    phase_margin: float
    gain_crossover: float
    disk_alpha: float
    disk_gain_low: float
    disk_gain_high: float
    disk_phase: float
    disk_omega: float


@dataclass(frozen=True)
class SimultaneousDiskMargin:
    """The disk margin with all channels at one point varying at once, independently.

    ``alpha_lower = 1 / mu_upper(S - I/2)`` is guaranteed; ``alpha_upper = 1 / mu_lower`` is the most it can be.
    The gain and phase ranges are those of ``alpha_lower``.
    """

    point: str
    alpha_lower: float
    alpha_upper: float
    gain_low: float
    gain_high: float
    phase: float
    omega: float


@dataclass(frozen=True)
class MarginsResult:
    """Margins of one controller level (:func:`maglev_cli.verification.margins.loop_margins`)."""

    closed_loop_stable: bool
    closed_loop_max_real_pole: float
    loops: tuple[LoopMargins, ...] = ()
    simultaneous: tuple[SimultaneousDiskMargin, ...] = ()


@dataclass(frozen=True)
class PerturbationEntry:
    """One uncertainty block's value in a worst-case perturbation (:mod:`maglev_cli.verification.worstcase`).

    Attributes
    ----------
    block : str
        The block's name.
    kind : str
        ``real_scalar``, ``complex_scalar`` or ``complex_full``.
    value_real, value_imag : float
        The scalar ``delta`` (normalized: the modelled set is ``|delta| <= 1``); for a full block the
        largest singular value and 0.
    gain : float
        ``|delta|`` (scalar blocks) or ``sigma_max`` (full blocks), as a fraction of the modelled size.
    parameter : str
        The physical parameter of a real block ("" when unknown or not a real block).
    parameter_value : float
        The parameter's value at ``delta`` (nan when unknown).
    percent_of_nominal : float
        ``100 (value - nominal) / nominal`` (nan when unknown).
    text : str
        The entry in plain words, e.g. ``ks at +12 %`` or ``Delta_I with gain 0.8, phase 35 deg``.
    """

    block: str
    kind: str
    value_real: float
    value_imag: float
    gain: float
    parameter: str = ""
    parameter_value: float = float("nan")
    percent_of_nominal: float = float("nan")
    text: str = ""


@dataclass(frozen=True)
class WorstCaseResult:
    """Worst-case analysis of one controller level: the robust stability margin and the worst-case gain.

    ``margin_lower = 1 / max mu_RS upper`` is guaranteed (every perturbation up to that multiple of the
    modelled uncertainty keeps the loop stable); ``margin_upper = 1 / max mu_RS lower`` is the size of a
    destabilizing perturbation that was found (``destabilizing``, at ``destabilizing_omega``), as MATLAB's
    ``robstab`` reports them. The worst-case gain of the performance channel over the modelled set
    (``|delta| <= 1`` on every uncertainty block, as ``wcgain``) lies in ``[gain_lower, gain_upper]``:
    the upper bound from a skewed-mu bisection on the grid, the lower bound the recomputed peak gain of
    the closed loop with the perturbation ``worst`` (realized as real constants and stable all-pass
    systems). ``inf`` where the set is not robustly stable; ``nan`` where not computed (see ``notes``).
    """

    level: str
    margin_lower: float
    margin_upper: float
    destabilizing_omega: float
    destabilizing: tuple[PerturbationEntry, ...] = ()
    destabilizing_residual: float = float("nan")  # sigma_min(I - M Delta) / (1 + ||M Delta||) at that frequency
    destabilizing_pole_distance: float = float("nan")  # |closest closed-loop pole - j omega| / max(1, omega)
    nominal_gain: float = float("nan")
    gain_lower: float = float("nan")
    gain_upper: float = float("nan")
    gain_omega: float = float("nan")  # frequency of the worst perturbation's peak gain (rad/s)
    gain_upper_omega: float = float("nan")  # frequency where the upper bound is attained (rad/s)
    worst: tuple[PerturbationEntry, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def margin_percent(self) -> tuple[float, float]:
        """The robust stability margin in percent of the modelled uncertainty: (guaranteed, at most)."""
        return 100.0 * self.margin_lower, 100.0 * self.margin_upper


@dataclass(frozen=True)
class GeneralizedPlantRecord:
    """The generalized plant a run's mu analysis used, with its weights, as the result file stores it.

    Attributes
    ----------
    system : control.StateSpace
        ``P`` with inputs ``[w; u]`` and outputs ``[z; y]``; the uncertainty channels first, in block order.
    input_names, output_names : tuple of str
        Signal names of the inputs and outputs.
    n_w, n_u, n_z, n_y : int
        The partition.
    structure : BlockStructure
        The uncertainty blocks.
    performance_blocks : tuple of int
        Indices of the performance blocks.
    weights : mapping of str to control.StateSpace
        The spec's weights and filters by name.
    """

    system: ct.StateSpace
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    n_w: int
    n_u: int
    n_z: int
    n_y: int
    structure: BlockStructure | None
    performance_blocks: tuple[int, ...] = ()
    weights: Mapping[str, ct.StateSpace] = field(default_factory=dict)


@dataclass(frozen=True)
class DScalesRecord:
    """The D scalings a K step used: the frequency-wise data and the fitted systems' magnitudes.

    Attributes
    ----------
    omega : numpy.ndarray
        Frequency grid (rad/s), shape ``(F,)``.
    data : numpy.ndarray
        ``(n_blocks, F)``: the previous iteration's upper-bound scalings ``d_j(omega)`` (normalized
        by the last block's), the fit's target.
    fit : numpy.ndarray
        ``(n_blocks, F)``: ``|D_j(j omega)|`` of the fitted stable minimum-phase scalings.
    orders : tuple of int
        The fitted order of each block.
    g_fit : numpy.ndarray or None
        D-G-K steps: ``(n_blocks, F)``, the G scalings realized by the fitted ``[p; q]`` systems
        (0 on complex blocks); ``data`` is then the D data at that G. None for D-K steps.
    g_orders : tuple of int
        D-G-K steps: the states of each real block's ``[p; q]`` (0 on complex blocks).
    """

    omega: np.ndarray
    data: np.ndarray
    fit: np.ndarray
    orders: tuple[int, ...] = ()
    g_fit: np.ndarray | None = None
    g_orders: tuple[int, ...] = ()


@dataclass(frozen=True)
class IterationResult:
    """One D-K iteration: the K step's controller and the analysis of its closed loop.

    ``dscales`` holds the D (and for D-G-K steps the G) scalings fitted for this K step (None at k = 1,
    where D is constant, and for constant-D steps).
    """

    k: int
    gamma: float
    controller: ct.StateSpace
    verification: VerificationResult
    d_order: tuple[int, ...] = ()
    time_s: float = 0.0
    dscales: DScalesRecord | None = None

    @property
    def mu_peak(self) -> float:
        return self.verification.mu_peak


@dataclass(frozen=True)
class ShapedLoop:
    """The parts of a loop-shaping design that its reduction works on (the weights stay outside).

    Attributes
    ----------
    plant : control.StateSpace
        The nominal plant G.
    W1, W2 : control.StateSpace
        The pre- and post-compensators.
    shaped_plant : control.StateSpace
        ``Gs = W2 G W1``.
    shaped_controller : control.StateSpace
        The controller of the shaped plant (``Ks``, or ``[K1 K2]`` for two degrees of freedom).
    reference_model : control.StateSpace or None
        The model-matching target ``Mo`` of a two-degree-of-freedom design; None for one degree.
    """

    plant: ct.StateSpace
    W1: ct.StateSpace
    W2: ct.StateSpace
    shaped_plant: ct.StateSpace
    shaped_controller: ct.StateSpace
    reference_model: ct.StateSpace | None = None


@dataclass(frozen=True)
class RequirementCheck:
    """One requirement checked at one controller level (and simulation case): value against limit.

    ``relation`` is ``"<="`` (value at most limit) or ``"stable"`` (value: the largest real part of the
    closed-loop poles, limit 0, or for a sampled-data loop the largest pole magnitude, limit 1).
    """

    requirement: str  # robust_performance, robust_stability, nominal_performance, closed_loop_stable, ...
    level: str  # full, reduced, discrete
    value: float
    limit: float
    passed: bool
    case: str = ""  # simulation case of a step requirement
    metric: str = ""  # step requirements: overshoot, settling_time or peak
    relation: str = "<="
    note: str = ""

    @property
    def label(self) -> str:
        """``requirement[/metric] level[ case]``, e.g. ``step/overshoot full nominal``."""
        name = self.requirement + (f"/{self.metric}" if self.metric else "")
        return f"{name} {self.level}" + (f" {self.case}" if self.case else "")


@dataclass(frozen=True)
class DesignResult:
    """A finished design: controllers at each level and their verification."""

    name: str
    method: str
    gamma: float
    controller: ct.StateSpace
    attrs: Mapping[str, object] = field(default_factory=dict)
    iterations: tuple[IterationResult, ...] = ()
    reduced: ct.StateSpace | None = None
    reduced_attrs: Mapping[str, object] = field(default_factory=dict)
    discrete: ct.StateSpace | None = None
    discrete_attrs: Mapping[str, object] = field(default_factory=dict)
    verification: Mapping[str, VerificationResult] = field(default_factory=dict)
    simulations: Mapping[str, "SimulationResult"] = field(default_factory=dict)
    stage_times: Mapping[str, float] = field(default_factory=dict)
    messages: tuple[str, ...] = ()
    # Named analyses stored as one group each (designs/<design>/<name>/): arrays as datasets, scalars as attrs.
    studies: Mapping[str, Mapping[str, object]] = field(default_factory=dict)
    two_dof: bool = False  # controller takes [r; y] (u = K [r; y]) instead of e = r - y
    loop_shaping: ShapedLoop | None = None  # loop-shaping designs: the parts their reduction needs (not stored)
    # The controller's signals in order (2-DOF: r_<output>... then the measured outputs), stored on every
    # controller group as attrs input_names / output_names.
    controller_input_names: tuple[str, ...] = ()
    controller_output_names: tuple[str, ...] = ()
    margins: Mapping[str, MarginsResult] = field(default_factory=dict)  # by level (full, reduced)
    worst_case: Mapping[str, WorstCaseResult] = field(default_factory=dict)  # by level (verification/worstcase.py)
    verdict: tuple[RequirementCheck, ...] = ()  # every requirement at every level (verification/requirements.py)
    # a design with its own systems or r: its generalized plant (designs/<d>/generalized_plant); None: the shared one
    generalized_plant: GeneralizedPlantRecord | None = None


@dataclass(frozen=True)
class ReferenceResult:
    """A published controller from the spec, analysed like a design."""

    name: str
    controller: ct.StateSpace
    description: str
    verification: VerificationResult
    discrete: ct.StateSpace | None = None
    discrete_attrs: Mapping[str, object] = field(default_factory=dict)
    discrete_verification: VerificationResult | None = None
    controller_input_names: tuple[str, ...] = ()
    controller_output_names: tuple[str, ...] = ()
    margins: Mapping[str, MarginsResult] = field(default_factory=dict)  # by level (full, reduced, discrete)
    margin_notes: tuple[str, ...] = ()  # why a level has no margins (and why a reduction gave no controller)
    reduced: ct.StateSpace | None = None  # with reduce: in the spec
    reduced_attrs: Mapping[str, object] = field(default_factory=dict)  # method, hsv, order, error bound, ...
    reduced_verification: VerificationResult | None = None
    worst_case: Mapping[str, WorstCaseResult] = field(default_factory=dict)  # by level (full, discrete)


@dataclass(frozen=True)
class SimulationResult:
    """One time response."""

    name: str
    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    attrs: Mapping[str, object] = field(default_factory=dict)


SWEEP_METRICS = ("gamma", "overshoot", "rise_time", "settling_time", "peak")
"""The metrics of a sweep row (gamma of the design, step metrics of one simulation)."""


@dataclass(frozen=True)
class SweepResult:
    """One row per run (the base run first for one-at-a-time sweeps) and, where it applies, the effect table."""

    name: str
    design: str
    mode: str
    paths: tuple[str, ...]
    rows: tuple[dict, ...]
    effects: tuple[dict, ...]  # derived by a study (maglev_cli.studies.table1_effects), may be empty
    wall_time_s: float
    workers: int

    def table(self) -> np.ndarray:
        """Rows as a structured array (columns: run, varied, the swept paths, metrics, ok, error)."""
        dtype = [("run", "i4"), ("varied", "S64")] + [(p, "f8") for p in self.paths]
        dtype += [(m, "f8") for m in SWEEP_METRICS] + [("stable", "?"), ("ok", "?"), ("error", "S200")]
        out = np.zeros(len(self.rows), dtype=dtype)
        for i, r in enumerate(self.rows):
            out[i]["run"] = r["run"]
            out[i]["varied"] = r["varied"].encode()[:64]
            for p in self.paths:
                out[i][p] = r["values"][p]
            for m in SWEEP_METRICS:
                out[i][m] = r.get(m, math.nan)
            out[i]["stable"] = bool(r.get("stable", False))
            out[i]["ok"] = bool(r["ok"])
            out[i]["error"] = r.get("error", "").encode()[:200]
        return out


@dataclass(frozen=True)
class RunResult:
    """Everything a design run produced, as stored in one HDF5 file."""

    spec_name: str
    spec_text: str
    plant: ct.StateSpace
    plant_input_names: tuple[str, ...]
    plant_output_names: tuple[str, ...]
    designs: tuple[DesignResult, ...] = ()
    references: tuple[ReferenceResult, ...] = ()
    stage_times: Mapping[str, float] = field(default_factory=dict)
    sweeps: tuple[SweepResult, ...] = ()
    generalized_plant: GeneralizedPlantRecord | None = None
    plant_input_units: tuple[str, ...] = ()  # "" where unknown; empty: the plant declares none
    plant_output_units: tuple[str, ...] = ()
    # Designs that failed, by name: why (each design succeeds or fails on its own; stored under /failures).
    failures: Mapping[str, str] = field(default_factory=dict)
