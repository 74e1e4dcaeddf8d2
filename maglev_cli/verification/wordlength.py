"""The word-length check: a controller realization rounded to a precision, re-verified as a sampled-data loop.

For a realization (:mod:`maglev_cli.post.realizations`) and a precision, the
stored coefficients are rounded to that word length; the rounded
realization's exact transfer function is closed with the zero-order-hold
plant (closed-loop pole radius) and, when the design has an uncertainty
structure, with the zero-order-hold generalized plant (mu on the unit
circle, as :func:`maglev_cli.verification.sampled.verify_discrete` does for
the discrete controller). A closed-loop step response is run with the
realization computing in the precision's own arithmetic (float32 states and
operations for ``float32``) against the float64 controller. The loop
passes when it is stable, mu moved by at most ``mu_tolerance`` (relative)
and the step response by at most ``step_tolerance`` of its peak.

The smallest safe word length is found by rounding the coefficients to
8 ... 53 significant bits: the fewest bits from which on every word length
keeps the loop stable and the closed loop's frequency response (reference to
plant output) within ``response_tolerance`` of the float64 one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import control as ct
import numpy as np

from maglev_cli.errors import ModelError
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.post.discretize import STABILITY_MARGIN, sampled_data_loop, zero_order_hold
from maglev_cli.post.fixedpoint import FIXED_PRECISIONS, fixed_point
from maglev_cli.post.realizations import PRECISIONS, Realization, available_realizations, realize
from maglev_cli.systems import abcd, response_at
from maglev_cli.verification.sampled import verify_discrete

__all__ = ["ALL_PRECISIONS", "LoopModel", "WordLengthResult", "check_wordlength", "implementation",
           "screen_wordlength", "smallest_safe_bits", "reference_mu"]

#: Every precision the check and the C writer know: floating point, then fixed point (Q format).
ALL_PRECISIONS = (*PRECISIONS, *FIXED_PRECISIONS)

MU_TOLERANCE = 0.005
STEP_TOLERANCE = 0.01
RESPONSE_TOLERANCE = 0.005


@dataclass(frozen=True)
class LoopModel:
    """What a discrete controller is closed with in the check.

    Attributes
    ----------
    plant : control.StateSpace
        The continuous nominal plant (sampled by zero-order hold).
    gp : GeneralizedPlant or None
        The generalized plant for mu (None, or one without a block structure: no mu check).
    grid : dict
        Frequency-grid settings of the mu check (``omega_min``, ``omega_max``, ``points_per_decade``).
    two_dof : bool
        The controller takes ``[r; y]`` (u = K [r; y]) instead of ``e = r - y``.
    steps : int
        Samples of the step response.
    input_disturbance : numpy.ndarray or None
        Step at the plant input (per plant input); otherwise a reference step.
    reference : numpy.ndarray or None
        Reference step per plant output (default: 1 on the first output).
    """

    plant: ct.StateSpace
    gp: GeneralizedPlant | None
    grid: Mapping[str, object] = field(default_factory=dict)
    two_dof: bool = False
    steps: int = 2000
    input_disturbance: np.ndarray | None = None
    reference: np.ndarray | None = None

    @property
    def has_mu(self) -> bool:
        """True when the generalized plant has an uncertainty structure (mu is defined)."""
        return self.gp is not None and self.gp.structure is not None


@dataclass(frozen=True)
class WordLengthResult:
    """A realization at a precision, re-verified.

    Attributes
    ----------
    realization, precision : str
        The realization kind and the precision (``float32``, ``float64``).
    stable : bool
        The sampled-data loop with the rounded controller is stable.
    max_abs_pole, reference_max_abs_pole : float
        Closed-loop pole radius with the rounded and with the float64 controller.
    response_error : float
        Largest deviation of the closed loop's frequency response (reference to plant output, plant by
        zero-order hold) with the rounded controller, relative to its peak.
    step_error : float
        Largest deviation of the closed-loop step response (plant outputs) computed in the precision's
        arithmetic, relative to the float64 response's peak (inf for an unstable loop).
    mu_peak, reference_mu_peak : float or None
        Mu peak on the unit circle with the rounded and the float64 controller (None without a structure).
    smallest_safe_bits : int or None
        Fewest significant bits that keep this realization safe (None: not even 53); for fixed point the
        fewest bits per word (8 ... 32).
    ok : bool
        Stable, mu change and step error within their tolerances.
    problems : tuple of str
        Why it is not ok.
    operations : dict
        Multiplies and additions per step.
    memory : dict
        Bytes of coefficients and states at this precision.
    accumulators : int
        Controller modes the rounding puts on the unit circle (``|z| >= 1 - 1e-12``: a near-integrator at
        ``1 - 1e-8`` becomes a pure accumulator in float32); the loop check above decides whether the plant
        stabilizes them (it does when the plant sees them; a mode the plant cannot see fails the check).
    """

    realization: str
    precision: str
    stable: bool
    max_abs_pole: float
    reference_max_abs_pole: float
    response_error: float
    step_error: float
    mu_peak: float | None
    reference_mu_peak: float | None
    smallest_safe_bits: int | None
    ok: bool
    problems: tuple[str, ...]
    operations: dict
    memory: dict
    accumulators: int = 0

    @property
    def mu_change(self) -> float | None:
        """Relative change of the mu peak (None without mu)."""
        if self.mu_peak is None or not self.reference_mu_peak:
            return None
        return (self.mu_peak - self.reference_mu_peak) / self.reference_mu_peak

    @property
    def smallest_safe_precision(self) -> str | None:
        """The smallest standard precision with at least :attr:`smallest_safe_bits` (None: none is enough)."""
        if self.smallest_safe_bits is None:
            return None
        sizes = FIXED_PRECISIONS if self.precision in FIXED_PRECISIONS else {k: v[0] for k, v in PRECISIONS.items()}
        for name, bits in sorted(sizes.items(), key=lambda kv: kv[1]):
            if bits >= self.smallest_safe_bits:
                return name
        return None

    def summary(self) -> dict:
        """Plain values for printing and for the exported files.

        Returns
        -------
        dict
            Every field, and ``mu_change`` and ``smallest_safe_precision``.
        """
        return {
            "realization": self.realization, "precision": self.precision, "stable": self.stable,
            "max_abs_pole": self.max_abs_pole, "reference_max_abs_pole": self.reference_max_abs_pole,
            "response_error": self.response_error, "step_error": self.step_error, "mu_peak": self.mu_peak,
            "reference_mu_peak": self.reference_mu_peak, "mu_change": self.mu_change,
            "smallest_safe_bits": self.smallest_safe_bits, "smallest_safe_precision": self.smallest_safe_precision,
            "ok": self.ok, "problems": list(self.problems), "operations": dict(self.operations),
            "memory": dict(self.memory),
        }


def _closed_loop(K: ct.StateSpace, loop: LoopModel):
    return sampled_data_loop(loop.plant, K, float(K.dt), two_dof=loop.two_dof)


def _pole_radius(K: ct.StateSpace, loop: LoopModel) -> float:
    return float(_closed_loop(K, loop).max_abs_pole)


def _response_error(reference, rounded, omega: np.ndarray) -> float:
    """Largest deviation of the rounded loop's response (r to y) on the unit circle, relative to its peak."""
    z = np.exp(1j * omega * reference.dt)
    H = response_at(*abcd(reference.closed_loop), z)
    Hq = response_at(*abcd(rounded.closed_loop), z)
    return float(np.abs(Hq - H).max() / max(np.abs(H).max(), 1e-300))


def _check_omega(dt: float) -> np.ndarray:
    return np.pi / dt * np.logspace(-7, np.log10(0.999), 300)


def _amplitudes(value, n: int) -> np.ndarray:
    v = np.atleast_1d(np.asarray(value, dtype=float))
    return np.full(n, float(v[0])) if v.size == 1 else v


def _reference_peaks(R: Realization, loop: LoopModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Peaks of the controller's inputs, states and outputs in the float64 closed-loop step (fixed-point scaling)."""
    Pd = zero_order_hold(loop.plant, R.dt)
    Ap, Bp, Cp, _ = abcd(Pd)
    d, r = _step_inputs(loop, Bp.shape[1], Cp.shape[0])
    A, B, C, D = R.A, R.B, R.C, R.D
    xp, xk = np.zeros(Ap.shape[0]), np.zeros(A.shape[0])
    pe, px, pu = np.zeros(B.shape[1]), np.zeros(A.shape[0]), np.zeros(C.shape[0])
    for _ in range(loop.steps):
        y = Cp @ xp
        e = np.concatenate([r, y]) if loop.two_dof else r - y
        u = C @ xk + D @ e
        pe, px, pu = np.maximum(pe, np.abs(e)), np.maximum(px, np.abs(xk)), np.maximum(pu, np.abs(u))
        xk = A @ xk + B @ e
        xp = Ap @ xp + Bp @ (u + d)
    return pe, px, pu


def _step_inputs(loop: LoopModel, n_u: int, n_y: int) -> tuple[np.ndarray, np.ndarray]:
    d = np.zeros(n_u) if loop.input_disturbance is None else _amplitudes(loop.input_disturbance, n_u)
    if loop.reference is not None:
        r = _amplitudes(loop.reference, n_y)
    else:
        r = np.zeros(n_y)
        if loop.input_disturbance is None:
            r[0] = 1.0
    return d, r


def implementation(K: ct.StateSpace, kind: str, precision: str, loop: LoopModel):
    """The float64 realization and the one the check verifies (and the C code computes) at ``precision``.

    Parameters
    ----------
    K : control.StateSpace
        The discrete controller.
    kind : str
        ``dense``, ``modal`` or ``sos`` (fixed point: dense or modal).
    precision : str
        One of :data:`ALL_PRECISIONS`.
    loop : LoopModel
        The loop (its float64 step sets the fixed-point binary points).

    Returns
    -------
    reference : Realization
        Float64.
    implemented : Realization or FixedPointRealization
        Coefficients rounded to ``precision``.

    Raises
    ------
    ModelError
        Unknown precision, or sections in fixed point.
    """
    if precision not in ALL_PRECISIONS:
        raise ModelError(f"unknown precision {precision!r}; choose one of {', '.join(ALL_PRECISIONS)}")
    if kind not in available_realizations(K):
        raise ModelError(f"realization {kind!r} is not available for this controller "
                         f"(available: {', '.join(available_realizations(K))})")
    R = realize(K, kind)
    if precision in FIXED_PRECISIONS:
        return R, fixed_point(R, FIXED_PRECISIONS[precision], *_reference_peaks(R, loop))
    return R, R.rounded(PRECISIONS[precision][0])


def step_response(R: Realization, loop: LoopModel, dtype) -> np.ndarray:
    """Closed-loop step response (plant outputs per sample) with the realization computing in ``dtype``.

    The plant is sampled by zero-order hold and computed in float64; the
    controller is the realization's own step function (coefficients, states
    and operations in ``dtype``).

    Parameters
    ----------
    R : Realization
        The (rounded) controller realization.
    loop : LoopModel
        Plant, 2-DOF flag, number of steps and the step's amplitudes.
    dtype : numpy dtype
        Arithmetic of the controller.

    Returns
    -------
    numpy.ndarray
        Plant outputs, shape (steps, n_outputs); inf from the sample where a diverging response passes 1e30.

    Raises
    ------
    ModelError
        If the plant has a direct feedthrough (an algebraic loop with the controller's D).
    """
    Pd = zero_order_hold(loop.plant, R.dt)
    Ap, Bp, Cp, Dp = abcd(Pd)
    if np.any(Dp != 0):
        raise ModelError("the step check needs a strictly proper plant (D = 0)")
    d, r = _step_inputs(loop, Bp.shape[1], Cp.shape[0])
    step = R.stepper(dtype)
    x = np.zeros(Ap.shape[0])
    out = np.zeros((loop.steps, Cp.shape[0]))
    for k in range(loop.steps):
        y = Cp @ x
        out[k] = y
        if not np.all(np.isfinite(y)) or np.abs(y).max() > 1e30:
            out[k:] = np.inf
            break
        e = np.concatenate([r, y]) if loop.two_dof else r - y
        u = np.asarray(step(e), dtype=float)
        x = Ap @ x + Bp @ (u + d)
    return out


def reference_mu(K: ct.StateSpace, loop: LoopModel) -> float | None:
    """Mu peak on the unit circle of the float64 controller (None when the loop has no structure).

    Parameters
    ----------
    K : control.StateSpace
        The discrete controller.
    loop : LoopModel
        The loop.

    Returns
    -------
    float or None
        ``verify_discrete(gp, K, grid).mu_peak``.
    """
    if not loop.has_mu:
        return None
    return float(verify_discrete(loop.gp, K, loop.grid).mu_peak)


def smallest_safe_bits(R: Realization, loop: LoopModel, response_tolerance: float = RESPONSE_TOLERANCE,
                       fixed: bool = False) -> int | None:
    """The fewest significant bits from which on the rounded realization keeps the loop stable and close.

    Parameters
    ----------
    R : Realization
        The float64 realization.
    loop : LoopModel
        The loop.
    response_tolerance : float
        Largest relative deviation of the closed loop's frequency response.
    fixed : bool
        Scan fixed-point words (8 ... 32 bits, binary points from the reference step) instead of mantissas.

    Returns
    -------
    int or None
        Bits in 8 ... 53 (fixed: 8 ... 32); None: unsafe even at the most.
    """
    omega = _check_omega(R.dt)
    reference = _closed_loop(R.state_space(), loop)
    best = None
    peaks = _reference_peaks(R, loop) if fixed else None
    for bits in (range(32, 7, -1) if fixed else range(53, 7, -1)):
        Rq = fixed_point(R, bits, *peaks) if fixed else R.rounded(bits)
        rounded = _closed_loop(Rq.state_space(), loop)
        safe = rounded.max_abs_pole < 1.0 - STABILITY_MARGIN and \
            _response_error(reference, rounded, omega) <= response_tolerance
        if not safe:
            break
        best = bits
    return best


def screen_wordlength(K: ct.StateSpace, kind: str, precision: str, loop: LoopModel,
                      *, step_tolerance: float = STEP_TOLERANCE) -> WordLengthResult:
    """The quick part of the check (stability, response, step; no mu): for comparing alternatives.

    Parameters
    ----------
    K : control.StateSpace
        The discrete controller.
    kind : str
        Realization kind.
    precision : str
        ``float32`` or ``float64``.
    loop : LoopModel
        The loop.
    step_tolerance : float
        Largest step-response deviation relative to its peak.

    Returns
    -------
    WordLengthResult
        With ``mu_peak`` None.
    """
    return _check(K, kind, precision, loop, None, step_tolerance=step_tolerance, with_mu=False)


def check_wordlength(K: ct.StateSpace, kind: str, precision: str, loop: LoopModel, mu_reference: float | None = None,
                     *, mu_tolerance: float = MU_TOLERANCE, step_tolerance: float = STEP_TOLERANCE) -> WordLengthResult:
    """The whole check of one realization at one precision.

    Parameters
    ----------
    K : control.StateSpace
        The discrete controller (float64).
    kind : str
        ``dense``, ``modal`` or ``sos``.
    precision : str
        ``float32``, ``float64``, ``fixed16`` or ``fixed32`` (Q format: coefficients rounded, and the step run
        with quantized states and inputs in integer arithmetic).
    loop : LoopModel
        Plant, generalized plant and step settings.
    mu_reference : float, optional
        The float64 controller's mu peak (computed when None and the loop has a structure).
    mu_tolerance : float
        Largest relative change of the mu peak.
    step_tolerance : float
        Largest step-response deviation relative to its peak.

    Returns
    -------
    WordLengthResult
    """
    if loop.has_mu and mu_reference is None:
        mu_reference = reference_mu(K, loop)
    return _check(K, kind, precision, loop, mu_reference, mu_tolerance=mu_tolerance, step_tolerance=step_tolerance,
                  with_mu=loop.has_mu)


def _check(K, kind, precision, loop, mu_reference, *, mu_tolerance=MU_TOLERANCE, step_tolerance=STEP_TOLERANCE,
           with_mu=True) -> WordLengthResult:
    fixed = precision in FIXED_PRECISIONS
    if fixed and kind == "sos":
        raise ModelError("fixed point is generated for the dense and modal realizations, not for sections")
    R, Rq = implementation(K, kind, precision, loop)
    dtype = None if fixed else PRECISIONS[precision][2]
    Kq = Rq.state_space()
    rounded_loop, reference_loop = _closed_loop(Kq, loop), _closed_loop(R.state_space(), loop)
    radius, ref_radius = float(rounded_loop.max_abs_pole), float(reference_loop.max_abs_pole)
    stable = radius < 1.0 - STABILITY_MARGIN
    problems = []
    if not stable:
        problems.append(f"closed loop unstable (max |z| {radius:.6g})")
    response_error = _response_error(reference_loop, rounded_loop, _check_omega(R.dt))
    step_error = float("inf")
    if stable:
        ref = step_response(R, loop, np.float64)
        got = step_response(Rq, loop, dtype)
        peak = float(np.abs(ref).max())
        step_error = float(np.abs(got - ref).max() / peak) if peak > 0 and np.all(np.isfinite(got)) else float("inf")
        if not step_error <= step_tolerance:
            problems.append(f"step response off by {step_error:.3g} of its peak (limit {step_tolerance:g})")
    mu_peak = None
    if with_mu and stable:
        mu_peak = float(verify_discrete(loop.gp, Kq, loop.grid).mu_peak)
        change = abs(mu_peak - mu_reference) / mu_reference
        if change > mu_tolerance:
            problems.append(f"mu peak moved by {100 * change:.3g} % (limit {100 * mu_tolerance:g} %)")
    return WordLengthResult(
        realization=kind, precision=precision, stable=bool(stable), max_abs_pole=radius,
        reference_max_abs_pole=ref_radius, response_error=response_error, step_error=step_error,
        mu_peak=mu_peak, reference_mu_peak=mu_reference if with_mu else None,
        smallest_safe_bits=smallest_safe_bits(R, loop, fixed=fixed), ok=not problems, problems=tuple(problems),
        operations=Rq.operations() if fixed else R.operations(),
        memory=Rq.memory_bytes() if fixed else R.memory_bytes(precision),
        accumulators=_accumulators(Kq),
    )


def _accumulators(Kq: ct.StateSpace) -> int:
    """Number of poles of the rounded controller on (or outside) the unit circle, to 1e-12."""
    A = np.asarray(Kq.A, dtype=float)
    return int(np.sum(np.abs(np.linalg.eigvals(A)) >= 1.0 - 1e-12)) if A.size else 0
