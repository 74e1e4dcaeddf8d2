"""Design-method settings: one class per ``method``, the registry of methods, and reduce/discretize.

:data:`DESIGN_SETTINGS` maps each method name to its settings class; the
discriminated union :data:`DesignSpec`, the method families
(:data:`LMI_METHODS`, :data:`MU_METHODS`, :data:`LOOP_SHAPING_METHODS`) and the
key-path logic of :mod:`maglev_cli.spec.load` are all derived from it, so a new
method is one decorated class here.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal, Union, get_args

from pydantic import Field, field_validator, model_validator

from maglev_cli.spec.base import StrictModel
from maglev_cli.spec.forms import LTISpec
from maglev_cli.spec.limits import MAX_D_ORDER
from maglev_cli.spec.names import Name

#: Solver options a spec may set (``solver_options.<SOLVER>.<option>``) and their kind: "bool", "int" or "float"
#: (positive, finite); iteration and time limits are bounded (README "Limits").
SOLVER_OPTIONS: dict[str, dict[str, str]] = {
    "CLARABEL": {"max_iter": "int", "time_limit": "float", "tol_gap_abs": "float", "tol_gap_rel": "float",
                 "tol_feas": "float", "tol_infeas_abs": "float", "tol_infeas_rel": "float", "tol_ktratio": "float",
                 "equilibrate_enable": "bool", "presolve_enable": "bool", "verbose": "bool",
                 "static_regularization_enable": "bool", "dynamic_regularization_enable": "bool",
                 "max_step_fraction": "float", "max_threads": "int"},
    "SCS": {"max_iters": "int", "time_limit_secs": "float", "eps_abs": "float", "eps_rel": "float",
            "eps_infeas": "float", "alpha": "float", "scale": "float", "adaptive_scale": "bool",
            "normalize": "bool", "acceleration_lookback": "int", "verbose": "bool"},
}
#: Upper bounds of the iteration and time options (a run stays bounded).
SOLVER_OPTION_MAX = {"max_iter": 100_000, "max_iters": 1_000_000, "time_limit": 3600.0, "time_limit_secs": 3600.0,
                     "acceleration_lookback": 1000, "max_step_fraction": 1.0, "max_threads": 64}


def check_solver_options(options: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Accept ``solver_options`` only with known solvers, known options and finite positive values.

    Parameters
    ----------
    options : dict
        ``{solver: {option: value}}`` as in the spec.

    Returns
    -------
    dict
        ``options`` unchanged.

    Raises
    ------
    ValueError
        Naming ``<solver>.<option>`` and what is wrong with it.
    """
    for solver, opts in options.items():
        known = SOLVER_OPTIONS.get(str(solver).upper())
        if known is None:
            raise ValueError(f"{solver}: unknown solver; use one of {', '.join(SOLVER_OPTIONS)}")
        for key, value in opts.items():
            kind = known.get(key)
            if kind is None:
                raise ValueError(f"{solver}.{key}: unknown option of {solver}; known: {', '.join(sorted(known))}")
            if kind == "bool":
                ok = isinstance(value, bool)
            elif kind == "int":
                ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
            else:
                ok = isinstance(value, (int, float)) and not isinstance(value, bool) and 0 < value < float("inf")
            if not ok:
                raise ValueError(f"{solver}.{key}: must be {'true or false' if kind == 'bool' else 'a positive ' + kind}"
                                 f", got {value!r}")
            top = SOLVER_OPTION_MAX.get(key)
            if top is not None and value > top:
                raise ValueError(f"{solver}.{key}: at most {top:g}, got {value!r}")
    return options
from maglev_cli.spec.requirements import RequirementsSpec


class ReduceSpec(StrictModel):
    """Controller order reduction: a fixed ``order`` or the lowest order within ``mu_budget``."""

    method: Literal["balanced_truncation", "balanced_residualization", "hankel_norm"]
    order: int | None = Field(None, ge=1)
    mu_budget: float | None = Field(None, gt=0)
    # Loop-shaping designs only: "shaped" (default) reduces Ks / [K1 K2] and re-attaches the weights,
    # "implemented" the whole controller that runs (closed-loop weighted, post/loopshape_reduction.py).
    part: Literal["shaped", "implemented"] | None = None

    @model_validator(mode="after")
    def _one_target(self) -> "ReduceSpec":
        if (self.order is None) == (self.mu_budget is None):
            raise ValueError("give exactly one of order or mu_budget")
        return self


class DiscretizeSpec(StrictModel):
    """Tustin discretization for the DSP, at sample time ``dt`` (s), optionally prewarped at ``prewarp`` (rad/s)."""

    dt: float = Field(gt=0, lt=1.0)
    method: Literal["tustin"] = "tustin"
    prewarp: float | None = Field(None, gt=0)
    controller: Literal["reduced", "full"] = "reduced"

    @model_validator(mode="after")
    def _nyquist(self) -> "DiscretizeSpec":
        if self.prewarp is not None and self.prewarp >= 3.14159 / self.dt:
            raise ValueError(f"prewarp {self.prewarp} rad/s is above the Nyquist frequency pi/dt")
        return self


#: Design method name (the spec's ``method``) -> its settings class, in definition order; filled by ``@_register``.
DESIGN_SETTINGS: dict[str, type[_DesignBase]] = {}


def _register(cls: type[_DesignBase]) -> type[_DesignBase]:
    """Add a settings class to :data:`DESIGN_SETTINGS` under the value of its ``method`` Literal."""
    (method,) = get_args(cls.model_fields["method"].annotation)
    if method in DESIGN_SETTINGS:
        raise TypeError(f"design method {method!r} is registered twice "
                        f"({DESIGN_SETTINGS[method].__name__}, {cls.__name__})")
    DESIGN_SETTINGS[method] = cls
    return cls


class _DesignBase(StrictModel):
    """Settings every design method takes."""

    # The method's family: "riccati" and "lmi" synthesize on the generalized plant (the interconnection)
    # and are verified by mu; "loop_shaping" shapes the plant itself. Each settings class sets its own.
    family: ClassVar[Literal["riccati", "lmi", "loop_shaping"]]

    description: str = ""
    systems: dict[Name, LTISpec] = Field(default_factory=dict)  # overrides of top-level systems for this design
    reduce: ReduceSpec | None = None
    discretize: DiscretizeSpec | None = None
    requirements: RequirementsSpec | None = None  # overrides of the top-level requirements, key by key

    @model_validator(mode="after")
    def _reduce_part(self) -> "_DesignBase":
        if self.reduce is not None and self.reduce.part is not None and self.family != "loop_shaping":
            raise ValueError("reduce.part applies to loop-shaping designs only (other designs reduce their whole "
                             "controller): remove it")
        return self


class _GammaSearch(_DesignBase):
    """Settings of the gamma bisection around the Riccati synthesis (every K step of a D-K design too)."""

    gamma_margin: float = Field(0.01, ge=0.0, le=1.0)
    gamma_tolerance: float = Field(1e-4, gt=0.0, lt=0.1)
    max_bisection_steps: int = Field(60, ge=1, le=200)


@_register
class HinfRiccatiDesign(_GammaSearch):
    """H-infinity synthesis by Riccati equations (SLICOT SB10FD) with our own gamma bisection."""

    family = "riccati"
    method: Literal["hinf_riccati"]
    gamma: float | Literal["optimal"] = "optimal"
    # "auto": solve min ||D F_l(P, K) D^-1|| with the constant block scaling D minimizing the optimal gamma
    # (synthesis/scaling.py); "none": the unscaled problem, with a warning when the channels are badly scaled.
    scale_channels: Literal["auto", "none"] = "none"


@_register
class DKIterationDesign(_GammaSearch):
    """mu-synthesis by D-K iteration; the first K step may use a fixed gamma (the paper: 1.3)."""

    family = "riccati"
    method: Literal["dk_iteration"]
    # K steps at (1 + 0.001) gamma_opt (MATLAB's hinfsyn in a D-K loop: Tolgam 1e-3): each step's margin is
    # lost from mu, 1 % per iteration at the H-infinity default (Skogestad & Postlethwaite's Table 8.2
    # plant: 1.0495 -> 1.0365 at the second iteration).
    gamma_margin: float = Field(0.001, ge=0.0, le=1.0)
    first_gamma: float | Literal["optimal"] = "optimal"
    max_iterations: int = Field(1, ge=1, le=50)
    d_order: (Annotated[int, Field(ge=0, le=MAX_D_ORDER)] | Literal["auto"]
              | Annotated[list[Annotated[int, Field(ge=0, le=MAX_D_ORDER)]], Field(min_length=1)]) = 1
    target_mu: float = Field(0.0, ge=0.0)
    # Constant D for the first K step, one positive value per block but the last (mu does not depend on
    # it; it conditions the first H-infinity problem, like the beam paper's 1e-7 factors of its weights).
    # "auto": chosen when the channels are badly scaled (synthesis/scaling.py); null: D = I.
    initial_d: list[float] | Literal["auto"] | None = "auto"
    # "d": the D step fits D only, real blocks treated as complex (the ball paper). "dg": D-G-K, the G
    # scalings of the mixed upper bound are fitted too and used in the K step (synthesis/dgk.py).
    scalings: Literal["d", "dg"] = "d"

    @field_validator("initial_d")
    @classmethod
    def _positive_d(cls, v):
        if isinstance(v, list) and (not v or any(not x > 0 for x in v)):
            raise ValueError("give 'auto', null (D = I) or positive values, one per uncertainty block except the last")
        return v

    @field_validator("first_gamma")
    @classmethod
    def _positive(cls, v):
        if v != "optimal" and v <= 0:
            raise ValueError("must be positive or 'optimal'")
        return v


@_register
class LoopShapingDesign(_DesignBase):
    """McFarlane-Glover loop shaping: shaped plant W2 G W1, controller at gamma_factor * gamma_min.

    ``W1`` and ``W2`` name entries of ``systems`` (a SISO weight is used on every channel); absent means identity.
    """

    family = "loop_shaping"
    method: Literal["loop_shaping"]
    W1: str | None = None
    W2: str | None = None
    gamma_factor: float = Field(1.1, gt=1.0, le=10.0)


@_register
class LoopShaping2DofDesign(_DesignBase):
    """Hoyle-Limebeer two-degree-of-freedom loop shaping with reference model ``Mo`` (a name in ``systems``)."""

    family = "loop_shaping"
    method: Literal["loop_shaping_2dof"]
    W1: str | None = None
    W2: str | None = None
    Mo: str
    rho: float = Field(1.0, gt=0.0)
    gamma_factor: float = Field(1.1, gt=1.0, le=10.0)
    max_bisection_steps: int = Field(60, ge=1, le=200)


class _LMIDesign(_DesignBase):
    """Settings shared by the LMI syntheses (:mod:`maglev_cli.synthesis.lmi`).

    ``r`` replaces the radius of every ``disturbance_filter`` in ``systems`` for this
    design (the paper's study: one design per r). ``solver_options`` are merged over
    the defaults per solver (``CLARABEL``, ``SCS``).
    """

    family = "lmi"
    r: float | None = Field(None, ge=0.0, lt=1.0)
    # Re-check the designed controller with every disturbance filter's damping set to check_zeta (grid over
    # constant delta and robust-performance mixed mu at the design's gamma), e.g. the paper's 1e-5 when the
    # LMIs were solved at a larger zeta.
    check_zeta: float | None = Field(None, gt=0.0, lt=1.0)
    gamma_margin: float = Field(0.01, gt=0.0, le=1.0)
    absorb_weight: bool = True
    solver_options: dict[str, dict[str, Any]] = Field(default_factory=dict)
    check_grid: int = Field(21, ge=3, le=401)

    @field_validator("solver_options")
    @classmethod
    def _solver_options(cls, v):
        return check_solver_options(v)


@_register
class HinfLMIDesign(_LMIDesign):
    """Nominal H-infinity synthesis by LMIs (uncertainty channels closed at delta = 0)."""

    method: Literal["hinf_lmi"]


@_register
class RobustLMIDesign(_LMIDesign):
    """Robust synthesis of Theorem 2 (Dietz, Balini, Scherer) with static or dynamic D/G multipliers.

    ``multipliers: dynamic`` uses frequency-dependent multipliers with poles
    ``multiplier_poles`` (rad/s); they hold for time-invariant delta only.
    """

    method: Literal["robust_lmi"]
    # The guarantee asked for; None takes the disturbance filter's time_varying. Dynamic multipliers need False.
    time_varying: bool | None = None
    multipliers: Literal["static", "dynamic"] = "static"
    multiplier_poles: list[float] | None = None

    @field_validator("multiplier_poles")
    @classmethod
    def _positive_poles(cls, v):
        if v is not None and (not v or any(not x > 0 for x in v)):
            raise ValueError("give positive pole frequencies (rad/s)")
        return v


def _methods(*families: str) -> tuple[str, ...]:
    return tuple(m for m, cls in DESIGN_SETTINGS.items() if cls.family in families)


#: Methods solved by LMIs (:mod:`maglev_cli.synthesis.lmi`).
LMI_METHODS = _methods("lmi")
#: Methods that synthesize on the generalized plant and are verified by mu (they need ``interconnection``).
MU_METHODS = _methods("riccati", "lmi")
#: Loop-shaping methods (weights ``W1``, ``W2`` and ``Mo`` name entries of ``systems``).
LOOP_SHAPING_METHODS = _methods("loop_shaping")

#: One design of the spec: the settings class chosen by its ``method``.
DesignSpec = Annotated[Union[tuple(DESIGN_SETTINGS.values())], Field(discriminator="method")]
