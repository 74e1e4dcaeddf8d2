"""The root of the spec: :class:`Spec`, its sections and the checks across them."""

from __future__ import annotations

from pydantic import Field, model_validator

from maglev_cli.spec.base import StrictModel
from maglev_cli.spec.designs import LOOP_SHAPING_METHODS, MU_METHODS, DesignSpec
from maglev_cli.spec.forms import LTISpec
from maglev_cli.spec.interconnection import InterconnectionSpec, UncertaintyBlockSpec
from maglev_cli.spec.limits import MAX_SAMPLED_STEPS
from maglev_cli.spec.names import Name
from maglev_cli.spec.plant import PlantSpec
from maglev_cli.spec.requirements import MU_REQUIREMENTS, RequirementsSpec
from maglev_cli.spec.montecarlo import MonteCarloSpec
from maglev_cli.spec.sections import (AnalysisSpec, DisturbanceStudySpec, NonlinearSpec, ReferenceSpec,
                                      SimulationSpec, SweepSpec)


class Spec(StrictModel):
    """A whole design spec.

    Checks here need only the spec itself: names that refer to other sections
    (weights in ``systems``, a sweep's design) and which sections a design method
    needs. Checks that need the plant model (which studies it supports, its
    parameters) are made where the plant is built (:mod:`maglev_cli.model`).
    """

    name: Name
    description: str = ""
    plant: PlantSpec
    systems: dict[Name, LTISpec] = Field(default_factory=dict)
    interconnection: InterconnectionSpec | None = None
    uncertainty: list[UncertaintyBlockSpec] = Field(default_factory=list)
    designs: dict[Name, DesignSpec] = Field(default_factory=dict)
    references: dict[Name, ReferenceSpec] = Field(default_factory=dict)
    analysis: AnalysisSpec = Field(default_factory=AnalysisSpec)
    simulation: SimulationSpec | None = None
    nonlinear: NonlinearSpec | None = None
    sweeps: dict[Name, SweepSpec] = Field(default_factory=dict)
    disturbance_study: DisturbanceStudySpec | None = None
    requirements: RequirementsSpec | None = None  # defaults for every design (maglev_cli/spec/requirements.py)
    monte_carlo: MonteCarloSpec | None = None  # sampled uncertainty (maglev_cli/spec/montecarlo.py)

    @model_validator(mode="after")
    def _names(self) -> "Spec":
        if "plant" in self.systems:
            raise ValueError("systems: 'plant' is reserved for the plant")
        if not self.designs and not self.references:
            raise ValueError("designs: a spec needs at least one entry in designs or references")
        needs = [k for k, d in self.designs.items() if d.method in MU_METHODS]
        if self.interconnection is None and (needs or self.references):
            who = f"design {needs[0]!r}" if needs else "references"
            raise ValueError(f"interconnection: required by {who} (the generalized plant for synthesis and mu)")
        for k, d in self.designs.items():
            if d.method in LOOP_SHAPING_METHODS:
                names = {**self.systems, **d.systems}
                for key in ("W1", "W2", "Mo"):
                    ref = getattr(d, key, None)
                    if ref is not None and ref not in names:
                        raise ValueError(f"designs.{k}.{key}: {ref!r} is not a name in systems")
                if d.reduce is not None and d.reduce.mu_budget is not None:
                    raise ValueError(f"designs.{k}.reduce: loop-shaping designs take reduce.order, not mu_budget")
        ds = self.disturbance_study
        if ds is not None:
            if ds.filter not in self.systems or self.systems[ds.filter].disturbance_filter is None:
                raise ValueError(f"disturbance_study.filter: {ds.filter!r} is not a disturbance_filter in systems")
            if ds.W_T is not None and ds.W_T not in self.systems:
                raise ValueError(f"disturbance_study.W_T: {ds.W_T!r} is not a name in systems")
            if not ds.speeds_rpm[0] < ds.speeds_rpm[1]:
                raise ValueError("disturbance_study.speeds_rpm: give [start, stop] with start < stop")
        self._check_requirements()
        self._check_monte_carlo()
        for k, sw in self.sweeps.items():
            if sw.design not in self.designs:
                raise ValueError(f"sweeps.{k}.design: {sw.design!r} is not a design of this spec")
        self._check_blocks()
        self._check_sampled_steps()
        return self

    def _n_blocks(self) -> int:
        """Blocks of the structure: one per uncertain plant parameter and per disturbance filter, then the list."""
        filters = {k for k, s in self.systems.items() if s.disturbance_filter is not None}
        used = set()
        if self.interconnection is not None:
            used = {c.system for c in self.interconnection.blocks if c.system in filters}
        return len(self.plant.uncertain) + len(used) + len(self.uncertainty)

    def _check_blocks(self) -> None:
        names = [b.name for b in self.uncertainty]
        for i, n in enumerate(names):
            if n in names[:i]:
                raise ValueError(f"uncertainty[{i}].name: {n!r} is used by uncertainty[{names.index(n)}] too; "
                                 "block names must be unique")
        n_blocks = self._n_blocks()
        mu = [k for k, d in self.designs.items() if d.method in MU_METHODS]
        if (mu or self.references) and n_blocks == 0:
            who = f"design {mu[0]!r}" if mu else "references"
            raise ValueError(f"uncertainty: {who} needs at least one block (a performance block for mu); "
                             "give uncertainty blocks, plant.uncertain_parameters or a disturbance_filter")
        # The lengths of d_order and initial_d are checked against the built structure
        # (maglev_cli/pipeline/checks.py), after the model's own checks of its blocks.

    def _check_sampled_steps(self) -> None:
        sim = self.simulation
        if sim is None or "discrete" not in sim.controllers:
            return
        steps = [(f"designs.{k}.discretize.dt", d.discretize.dt) for k, d in self.designs.items() if d.discretize]
        steps += [(f"references.{k}.discretize.dt", r.discretize.dt) for k, r in self.references.items()
                  if r.discretize]
        for key, dt in steps:
            if sim.t_final / dt > MAX_SAMPLED_STEPS:
                raise ValueError(f"simulation.t_final: {sim.t_final:g} s at {key} = {dt:g} s is "
                                 f"{sim.t_final / dt:.3g} controller steps; the limit is {MAX_SAMPLED_STEPS} "
                                 "(README 'Limits')")

    def _check_requirements(self) -> None:
        """Step requirements name simulation cases; a loop-shaping design's own mu requirement has no mu."""
        sections = [("requirements", self.requirements)]
        sections += [(f"designs.{k}.requirements", d.requirements) for k, d in self.designs.items()]
        for where, req in sections:
            if req is None:
                continue
            for case in req.step:
                if self.simulation is None:
                    raise ValueError(f"{where}.step.{case}: step requirements need a simulation section")
                if case not in self.simulation.cases:
                    raise ValueError(f"{where}.step.{case}: not a simulation case "
                                     f"(have {', '.join(self.simulation.cases)})")
        for k, d in self.designs.items():
            if d.method in LOOP_SHAPING_METHODS and d.requirements is not None:
                for key in MU_REQUIREMENTS:
                    if getattr(d.requirements, key) is not None:
                        raise ValueError(f"designs.{k}.requirements.{key}: a loop-shaping design is not verified "
                                         "by mu (no uncertainty structure); remove the key")

    def _check_monte_carlo(self) -> None:
        """Monte Carlo cases are performance inputs of the uncertainty list."""
        mc = self.monte_carlo
        if mc is None or mc.cases is None:
            return
        perf = [w for b in self.uncertainty if b.performance for w in ([b.w] if isinstance(b.w, str) else b.w)]
        for case in mc.cases:
            if case not in perf:
                raise ValueError(f"monte_carlo.cases: {case!r} is not a performance input "
                                 f"(the w of a performance block: {', '.join(perf) or 'none'})")
