"""The spec's other sections: published controllers, the mu grid, simulations, studies and sweeps.

``references`` (published controllers), ``analysis`` (frequency grid),
``simulation`` (time responses), ``nonlinear`` and ``disturbance_study``
(paper studies) and ``sweeps`` (parameter studies). Cross-references between
sections (a sweep's design, a study's filter) are checked in
:class:`maglev_cli.spec.root.Spec`; whether a study fits the plant model is
checked where the plant is built (:func:`maglev_cli.model.build.build_plant`).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, field_validator, model_validator

from maglev_cli.spec.base import StrictModel
from maglev_cli.spec.designs import DiscretizeSpec, ReduceSpec
from maglev_cli.spec.forms import LTISpec
from maglev_cli.spec.limits import (MAX_GRID_POINTS, MAX_SIMULATION_SAMPLES, MAX_SWEEP_RUNS, OMEGA_MAX_CEILING,
                                    OMEGA_MIN_FLOOR)
from maglev_cli.spec.names import Name


class ReferenceSpec(LTISpec):
    """A published controller, analysed like a design (u = K e, e = r - y); optionally reduced and discretized.

    ``discretize`` takes the reduced controller when there is one (``discretize.controller``, default reduced).
    """

    description: str = ""
    reduce: ReduceSpec | None = None
    discretize: DiscretizeSpec | None = None


class AnalysisSpec(StrictModel):
    """Frequency grid of the mu analysis."""

    omega_min: float | None = Field(None, ge=OMEGA_MIN_FLOOR, lt=OMEGA_MAX_CEILING)
    omega_max: float | None = Field(None, gt=OMEGA_MIN_FLOOR, le=OMEGA_MAX_CEILING)
    points_per_decade: int = Field(60, ge=5, le=2000)

    @model_validator(mode="after")
    def _range(self) -> "AnalysisSpec":
        if self.omega_min and self.omega_max and self.omega_min >= self.omega_max:
            raise ValueError("omega_min must be below omega_max")
        if self.omega_min and self.omega_max:
            points = self.points_per_decade * math.log10(self.omega_max / self.omega_min)
            if points > MAX_GRID_POINTS:
                raise ValueError(f"points_per_decade: {self.points_per_decade} per decade over "
                                 f"[{self.omega_min:g}, {self.omega_max:g}] rad/s is {points:.0f} grid points; the "
                                 f"limit is {MAX_GRID_POINTS} (README 'Limits')")
        return self


class SimulationCaseSpec(StrictModel):
    """One plant for the simulations: the nominal one with some physical parameters changed."""

    parameters: dict[str, float] = Field(default_factory=dict)
    description: str = ""


class SimulationSpec(StrictModel):
    """Time responses of every design's controllers on nominal and perturbed plants.

    Step amplitudes are per plant input (``input_disturbance``, added to u),
    per plant output (``reference``); a scalar applies to every channel.
    """

    t_final: float = Field(gt=0)
    input_disturbance: float | list[float] | None = None
    reference: float | list[float] | None = None
    cases: dict[Name, SimulationCaseSpec] = Field(default_factory=lambda: {"nominal": SimulationCaseSpec()})
    controllers: list[Literal["full", "reduced", "discrete"]] = Field(
        default_factory=lambda: ["full", "reduced", "discrete"]
    )
    n_points: int = Field(4000, ge=100, le=200000)
    metrics_output: int | None = Field(None, ge=0)  # output whose step metrics are reported (default: the largest)

    @model_validator(mode="after")
    def _some_input(self) -> "SimulationSpec":
        if self.input_disturbance is None and self.reference is None:
            raise ValueError("give input_disturbance or reference (a step amplitude)")
        if not self.cases:
            raise ValueError("cases: give at least one case (or leave cases out for the nominal plant)")
        if len(self.cases) * self.n_points > MAX_SIMULATION_SAMPLES:
            raise ValueError(f"n_points: {len(self.cases)} cases of {self.n_points} points exceed "
                             f"{MAX_SIMULATION_SAMPLES} samples (README 'Limits')")
        return self


class DriftSpec(StrictModel):
    """Unbalance of drifting frequency (the AMB paper's Fig. 7): ``delta(t) = r sin(2 pi t / period)``.

    ``eccentricity`` (m) and ``tilt`` (rad) are the unbalance amplitudes (the paper: 0.01 mm, 0.01 rad).
    """

    r: float = Field(0.01, ge=0.0, lt=1.0)
    period: float = Field(2.0, gt=0.0)
    t_final: float = Field(4.0, gt=0.0, le=60.0)
    dt: float = Field(2.0e-4, gt=0.0, le=0.01)
    eccentricity: float = Field(1.0e-5, ge=0.0)
    tilt: float = Field(0.01, ge=0.0)


class DisturbanceStudySpec(StrictModel):
    """Disturbance-rejection and robustness study of every design (the AMB paper, Figs. 5-9).

    ``filter`` names the disturbance_filter in ``systems`` whose omega0 is the
    disturbance frequency; ``zoom`` is the half-width of the zoomed sensitivity,
    relative to omega0; ``output`` the gap shown (0: r1). ``W_T`` names the
    robust-stability weight of Fig. 8; ``speeds_rpm`` = [start, stop] and
    ``n_speeds`` the rotor-speed range of Fig. 9.
    """

    filter: str
    zoom: float = Field(0.06, gt=0.0, lt=1.0)
    output: int = Field(0, ge=0)
    drift: DriftSpec = Field(default_factory=DriftSpec)
    W_T: str | None = None
    speeds_rpm: tuple[float, float] = (0.0, 10000.0)
    n_speeds: int = Field(41, ge=2, le=2001)


class NonlinearSpec(StrictModel):
    """Nonlinear simulation of the levitated ball (force law (2), coil equation (3)) with the linear controllers.

    The controller designed at the spec's gap runs at each gap in ``gaps`` (m) with a step force
    ``disturbance_force`` (N, applied as the equivalent coil-voltage step); ``gap_range`` searches the
    range of gaps over which the loop stays stable (bisection outward, within ``gap_max``).
    """

    gaps: list[float] = Field(default_factory=lambda: [3.8e-3, 5.0e-3, 6.2e-3])
    disturbance_force: float = 22.0
    t_final: float = Field(1.0, gt=0, le=60)
    controllers: list[Literal["full", "reduced"]] = Field(default_factory=lambda: ["full", "reduced"])
    gap_range: bool = True
    gap_range_method: Literal["linearization", "simulation"] = "simulation"
    gap_max: float = Field(20.0e-3, gt=0)

    @field_validator("gaps")
    @classmethod
    def _gaps(cls, v: list[float]) -> list[float]:
        if any(not g > 0 for g in v):
            raise ValueError("gaps must be positive (m)")
        return v


class SweepSpec(StrictModel):
    """A parameter study: re-run one design with spec values changed.

    ``parameters`` maps dotted key paths of the spec (``systems.W1.zpk.gain``)
    to value lists. ``one_at_a_time`` changes one path at a time from the
    spec's own values (a design-guidance table); ``grid`` runs every
    combination. Runs are independent and use ``workers`` processes.
    """

    design: str
    parameters: dict[str, list[float]]
    mode: Literal["one_at_a_time", "grid"] = "one_at_a_time"
    metrics_from: str = "reduced_nominal"
    workers: int | None = Field(None, ge=1, le=64)
    max_runs: int = Field(200, ge=1, le=MAX_SWEEP_RUNS)

    @field_validator("parameters")
    @classmethod
    def _nonempty(cls, v: dict[str, list[float]]) -> dict[str, list[float]]:
        if not v:
            raise ValueError("name at least one parameter to vary")
        for path, values in v.items():
            if not values:
                raise ValueError(f"{path}: give at least one value")
        return v

    @property
    def n_runs(self) -> int:
        """Runs of the sweep: the base and one per value (``one_at_a_time``), or every combination (``grid``)."""
        if self.mode == "one_at_a_time":
            return 1 + sum(len(v) for v in self.parameters.values())
        return math.prod(len(v) for v in self.parameters.values())

    @model_validator(mode="after")
    def _runs(self) -> "SweepSpec":
        if self.n_runs > self.max_runs:
            raise ValueError(f"max_runs: the sweep has {self.n_runs} runs, more than max_runs = {self.max_runs}; "
                             "raise it (at most {MAX_SWEEP_RUNS}) or vary less".replace("{MAX_SWEEP_RUNS}",
                                                                                        str(MAX_SWEEP_RUNS)))
        return self
