"""Discretization of controllers and plants, and sampled-data loop checks.

Why we wrote this ourselves
---------------------------
``control.sample_system`` and ``scipy.signal.cont2discrete`` do the
arithmetic, but neither checks its result, and their prewarp and realization
conventions differ between versions.  The formulas are a few lines, so we
write them here in the form we want (the symmetric Tustin realization, which
keeps ``B`` and ``C`` equally scaled for controllers with gains near 1e9) and
verify every result against the continuous frequency response.  The
sampled-data loop is the package's one negative-feedback loop
(:func:`maglev_cli.systems.negative_feedback`, ``u = K e``, ``e = r - y``)
of the zero-order-hold plant and the discrete controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg as sla
import slycot

from maglev_cli.errors import ModelError
from maglev_cli.systems import abcd, is_discrete, negative_feedback, response_at, sample_time

__all__ = [
    "SampledDataLoopResult",
    "tustin",
    "zero_order_hold",
    "sampled_data_loop",
    "discrete_frequency_response",
]

#: Default margin on |z|: the loop counts as stable when max |z| < 1 - margin.
STABILITY_MARGIN = 1e-7


@dataclass(frozen=True)
class SampledDataLoopResult:
    """Closed loop of a ZOH-sampled plant with a discrete controller.

    Attributes
    ----------
    plant_discrete : control.StateSpace
        Zero-order-hold equivalent of the plant, sample time ``dt``.
    closed_loop : control.StateSpace
        Discrete closed loop from the reference r to the plant output y
        (``u = K e``, ``e = r - y``), states ``[x_plant; x_controller]``.
    poles : numpy.ndarray
        Closed-loop poles (eigenvalues of the closed-loop state matrix).
    max_abs_pole : float
        Largest pole magnitude (0 for a static loop).
    stable : bool
        ``max_abs_pole < 1 - margin``.
    margin : float
        The margin used for ``stable``.
    dt : float
        Sample time in seconds.
    """

    plant_discrete: control.StateSpace
    closed_loop: control.StateSpace
    poles: np.ndarray
    max_abs_pole: float
    stable: bool
    margin: float
    dt: float


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ModelError(f"the sample time must be a positive number of seconds, got {dt}")
    return dt


def _balance_states(A, B, C):
    """Diagonal state similarity balancing ``[[A, B], [C, 0]]`` (SLICOT TB01ID).

    Beam controllers come with ``||A||`` near 1e9 against poles of 1e3 rad/s;
    balancing first keeps the Tustin realization accurate to ~1e-11 where the
    raw one loses three more digits near z = 1.
    """
    n, m = B.shape
    p = C.shape[0]
    if n == 0:
        return A, B, C
    try:
        scale = np.asarray(slycot.tb01id(n, m, p, 10.0, A.copy(), B.copy(), C.copy(), job="A")[4], dtype=float)
        if not (np.all(np.isfinite(scale)) and np.all(scale > 0)):
            raise ValueError("non-positive scaling")
    except Exception:  # pragma: no cover - TB01ID failing is not expected
        return A, B, C
    return A * scale[None, :] / scale[:, None], B / scale[:, None], C * scale[None, :]


def discrete_frequency_response(sys_dt, omega) -> np.ndarray:
    """Frequency response of a discrete system at ``z = exp(j omega dt)``.

    Parameters
    ----------
    sys_dt : control.StateSpace
        Discrete-time system with ``dt > 0``.
    omega : array_like
        Frequencies in rad/s, ``0 <= omega <= pi / dt``.

    Returns
    -------
    numpy.ndarray
        Complex array shaped (out, in, F).

    Raises
    ------
    ModelError
        If the system is not discrete or a frequency lies above Nyquist.
    """
    dt = sample_time(sys_dt) if isinstance(sys_dt, control.StateSpace) else None
    if dt is None:
        raise ModelError("discrete_frequency_response needs a discrete system with a numeric sample time dt")
    dt = _check_dt(dt)
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    nyquist = np.pi / dt
    if np.any(omega < 0) or np.any(omega > nyquist * (1 + 1e-12)):
        raise ModelError(
            f"frequencies must lie in [0, pi/dt] = [0, {nyquist:.6g}] rad/s for dt = {dt:g} s; "
            f"got up to {omega.max():.6g} rad/s"
        )
    A, B, C, D = abcd(sys_dt, finite=True)
    return response_at(A, B, C, D, np.exp(1j * omega * dt))


def poles_above_nyquist(sys, dt: float) -> np.ndarray:
    """Poles of a continuous system faster than the Nyquist frequency ``pi / dt``, fastest first.

    Tustin maps ``s = (2 / dt) (z - 1) / (z + 1)``: a pole at ``|s| >> 2 / dt`` lands near
    ``z = -1``, where the discrete controller's response no longer resembles the continuous one
    (frequency warping ``omega_d = (2 / dt) arctan(omega dt / 2)``), so the sampled loop's
    robustness can differ from the continuous design's by far more than the sampling alone.

    Parameters
    ----------
    sys : control.StateSpace
        The continuous system (a controller).
    dt : float
        Sample time (s).

    Returns
    -------
    ndarray, complex
        Those poles, sorted by decreasing modulus (empty when there are none).
    """
    A = np.asarray(sys.A, dtype=float)
    if A.size == 0:
        return np.zeros(0, dtype=complex)
    poles = np.linalg.eigvals(A)
    fast = poles[np.abs(poles) > np.pi / _check_dt(dt)]
    return fast[np.argsort(-np.abs(fast))]


# A sampled loop's mu this much above the continuous one is worth a pointer to its likely cause.
_DISCRETE_MU_RISE = 0.10


def fast_pole_note(K, dt: float, mu_continuous: float, mu_discrete: float) -> str | None:
    """A message when the sampled loop's mu rose by over 10 % and the controller has poles above pi/dt.

    Tustin maps such poles near z = -1, where the discrete controller no longer follows the
    continuous one; that is the usual cause of a large rise (``specs/amb_axis.yaml``'s dk design:
    a pole at 1e7 rad/s at dt = 100 us, mu 0.73 for the reduced controller, 4.15 sampled). Fast
    poles alone are not reported: the ball's dk controller has one 12x above pi/dt and its sampled
    mu is unchanged.

    Parameters
    ----------
    K : control.StateSpace
        The continuous controller that was discretized.
    dt : float
        Sample time (s).
    mu_continuous, mu_discrete : float
        The mu peaks of K's loop and of its sampled loop.

    Returns
    -------
    str or None
        The message, or None.
    """
    mu_c, mu_d = float(mu_continuous), float(mu_discrete)
    if not (np.isfinite(mu_c) and np.isfinite(mu_d)) or mu_d <= (1 + _DISCRETE_MU_RISE) * mu_c:
        return None
    fast = poles_above_nyquist(K, dt)
    if fast.size == 0:
        return None
    return (f"the sampled loop's mu {mu_d:.4g} is {mu_d / mu_c:.3g}x the continuous {mu_c:.4g}; the controller "
            f"has {fast.size} pole{'s' if fast.size > 1 else ''} above the Nyquist frequency pi/dt = "
            f"{np.pi / dt:.4g} rad/s (fastest |p| = {abs(fast[0]):.4g} rad/s), which Tustin maps near z = -1: "
            "add a roll-off below pi/dt to the control weight, reduce the controller further, or shorten "
            "discretize.dt")


def tustin(sys, dt: float, prewarp_omega: float | None = None) -> control.StateSpace:
    """Bilinear (Tustin) discretization, optionally prewarped.

    The map is ``s = c (z - 1) / (z + 1)`` with ``c = 2 / dt``, or
    ``c = w_p / tan(w_p dt / 2)`` with prewarping, so that the discrete
    response at ``exp(j w_p dt)`` equals the continuous one at ``j w_p``.
    With ``T = 2 / c`` the symmetric realization is
    ``Ad = (I - A T/2)^-1 (I + A T/2)``, ``Bd = sqrt(T) (I - A T/2)^-1 B``,
    ``Cd = sqrt(T) C (I - A T/2)^-1``, ``Dd = D + C (I - A T/2)^-1 B T/2``.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time system.
    dt : float
        Sample time in seconds.
    prewarp_omega : float, optional
        Frequency in rad/s, ``0 < w_p < pi / dt``, matched exactly.

    Returns
    -------
    control.StateSpace
        Discrete system with ``dt`` set, in a diagonally balanced state basis.

    Raises
    ------
    ModelError
        If the system has a pole at ``s = c`` (mapped to z = infinity), the
        prewarp frequency is not below Nyquist, or the result fails its
        frequency-response check.
    """
    dt = _check_dt(dt)
    A, B, C, D = abcd(sys, finite=True)
    A, B, C = _balance_states(A, B, C)
    if prewarp_omega is None:
        c = 2.0 / dt
        check_omega = np.array([0.0, 1e-3 * np.pi / dt, 0.1 * np.pi / dt])
        if A.size and np.min(np.abs(np.linalg.eigvals(A))) <= 1e-12 * max(1.0, np.linalg.norm(A, 1)):
            check_omega = check_omega[1:]  # an integrator (loop-shaping weight): no finite response at s = 0
    else:
        wp = float(prewarp_omega)
        if not (0 < wp < np.pi / dt):
            raise ModelError(f"prewarp frequency must lie in (0, pi/dt) = (0, {np.pi / dt:.6g}) rad/s, got {wp}")
        c = wp / np.tan(wp * dt / 2)
        check_omega = np.array([wp])
    T = 2.0 / c
    n = A.shape[0]
    M = np.eye(n) - A * (T / 2)
    if n and np.linalg.cond(M) > 1e12:
        raise ModelError(f"the system has a pole at s = {c:.6g} (= 2/dt after prewarping), which Tustin maps to infinity")
    # one LU of M for Ad and Bd; Cd needs M^-T applied to C'
    sol = np.linalg.solve(M, np.hstack([np.eye(n) + A * (T / 2), B])) if n else np.zeros((0, B.shape[1]))
    Ad = sol[:, :n]
    MinvB = sol[:, n:]
    CMinv = np.linalg.solve(M.T, C.T).T if n else np.zeros((C.shape[0], 0))
    Bd = np.sqrt(T) * MinvB
    Cd = np.sqrt(T) * CMinv
    Dd = D + C @ MinvB * (T / 2)
    sys_d = control.ss(Ad, Bd, Cd, Dd, dt)

    # check: H_d(exp(j w dt)) = H(j c tan(w dt / 2)) exactly, and = H(j w) at w_p
    Hd = response_at(Ad, Bd, Cd, Dd, np.exp(1j * check_omega * dt))
    warped = c * np.tan(check_omega * dt / 2)
    Hc = response_at(A, B, C, D, 1j * warped)
    scale = max(np.abs(Hc).max(), 1e-300)
    # Evaluating near z = 1 loses digits in proportion to 1 / |1 - z_p| for slow poles z_p
    # (a pole at -0.08 rad/s sampled at 95 us sits 7e-6 from z = 1): allow for that, never less than 1e-8.
    zp = np.linalg.eigvals(Ad) if n else np.zeros(0)
    closeness = float(np.min(np.abs(1.0 - zp))) if zp.size else 1.0
    tol = max(1e-8, 1e4 * np.finfo(float).eps / max(closeness, 1e-300))
    if np.abs(Hd - Hc).max() > tol * scale:
        raise ModelError(
            f"Tustin discretization failed its check: |H_d - H_c| = {np.abs(Hd - Hc).max():.3g} "
            f"against |H| = {scale:.3g}; the realization is too ill-conditioned (balance it first)"
        )
    return sys_d


def zero_order_hold(sys, dt: float) -> control.StateSpace:
    """Zero-order-hold equivalent (exact for piecewise-constant inputs).

    ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``, ``Cd = C``, ``Dd = D``.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time plant.
    dt : float
        Sample time in seconds.

    Returns
    -------
    control.StateSpace
        Discrete system with ``dt`` set.
    """
    dt = _check_dt(dt)
    A, B, C, D = abcd(sys, finite=True)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = sla.expm(M)
    Ad, Bd = E[:n, :n], E[:n, n:]
    # check: the poles map as z = exp(s dt)
    if n:
        zs = np.sort_complex(np.linalg.eigvals(Ad))
        ze = np.sort_complex(np.exp(np.linalg.eigvals(A) * dt))
        if not np.allclose(zs, ze, rtol=1e-6, atol=1e-9):
            # sort_complex can pair conjugates differently: compare as sets
            dist = np.abs(zs[:, None] - ze[None, :]).min(axis=1)
            if dist.max() > 1e-6 * max(1.0, np.abs(ze).max()):
                raise ModelError("zero-order-hold discretization failed its pole check (z = exp(s dt))")
    return control.ss(Ad, Bd, C, D, dt)


def sampled_data_loop(plant_ct, controller_dt, dt: float, *, margin: float = STABILITY_MARGIN,
                      two_dof: bool = False) -> SampledDataLoopResult:
    """Closed loop of the ZOH-sampled plant with a discrete controller.

    Parameters
    ----------
    plant_ct : control.StateSpace
        Continuous-time plant G.
    controller_dt : control.StateSpace
        Discrete controller K with sample time ``dt`` (``u = K e``, ``e = r - y``).
    dt : float
        Sample time in seconds.
    margin : float
        Stability margin on the pole magnitude.
    two_dof : bool
        The controller takes ``[r; y]`` (u = K [r; y]): its last n_y columns close the loop, as
        ``u = -K_y e`` with ``e = -y``; the loop's input is then the reference of the feedback part.

    Returns
    -------
    SampledDataLoopResult

    Raises
    ------
    ModelError
        If the controller's sample time differs from ``dt`` or the dimensions
        do not match.
    """
    dt = _check_dt(dt)
    k_dt = sample_time(controller_dt) if isinstance(controller_dt, control.StateSpace) else None
    if k_dt is None or abs(k_dt - dt) > 1e-12 * dt:
        raise ModelError(f"the controller must be discrete with sample time {dt:g} s, "
                         f"got dt = {getattr(controller_dt, 'dt', None)}")
    if isinstance(plant_ct, control.StateSpace) and is_discrete(plant_ct):
        raise ModelError("sampled_data_loop expects the continuous-time plant; it applies the zero-order hold itself")
    Gd = zero_order_hold(plant_ct, dt)
    if two_dof:
        Ak, Bk, Ck, Dk = abcd(controller_dt)
        n_y = Gd.noutputs
        controller_dt = control.ss(Ak, -Bk[:, -n_y:], Ck, -Dk[:, -n_y:], dt)
    A, B, C, D = negative_feedback(Gd, controller_dt)
    poles = np.linalg.eigvals(A) if A.size else np.zeros(0, dtype=complex)
    max_abs = float(np.abs(poles).max()) if poles.size else 0.0
    return SampledDataLoopResult(
        plant_discrete=Gd,
        closed_loop=control.ss(A, B, C, D, dt),
        poles=poles,
        max_abs_pole=max_abs,
        stable=bool(max_abs < 1.0 - margin),
        margin=float(margin),
        dt=dt,
    )
