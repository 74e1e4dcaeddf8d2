"""Classical gain/phase margins and disk margins of a feedback loop, at the plant input and output.

Convention (design.md): the controller maps ``e = r - y`` to ``u``, negative feedback. The loop broken
at the plant output is ``L_o = G K`` (sensitivity ``S_o = (I + G K)^-1``), at the plant input
``L_i = K G``.

Loop-at-a-time margins break one channel ``i`` with the other channels closed: the scalar loop seen
there is ``l_i = L_ii - L_io (I + L_oo)^-1 L_oi`` (``o`` the other channels), whose closing gives the
same closed loop. For a scalar loop ``l``:

- classical margins: the gain margin ``1 / |l(j w_pc)|`` at each phase crossover (``l`` real and
  negative) and the phase margin ``angle(l(j w_gc)) + 180 deg`` at each gain crossover (``|l| = 1``);
  the reported ones are those closest to 0 dB and to 0 deg, as python-control's ``stability_margins``
  reports them.
- the balanced disk margin (skew sigma = 0) of Seiler, Packard and Gahinet, "An introduction to disk
  margins", IEEE Control Systems Magazine 40(5), 2020: ``alpha = 1 / max_w |S(j w) - 1/2|`` with
  ``S = 1 / (1 + l)``. The loop stays stable for every complex gain ``f`` in the disk
  ``D(alpha, 0)``, which contains the gains ``[(2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha)]`` and
  the phases ``+- 2 atan(alpha / 2)``.

The simultaneous (multiloop) disk margin lets every channel vary at once, independently:
``alpha = 1 / max_w mu(S - I/2)`` with one complex scalar block per channel. Its mu upper bound
(:func:`maglev_cli.mu.mu_bounds`) gives the guaranteed margin ``alpha_lower = 1 / mu_upper``, the
lower bound of mu an upper limit ``alpha_upper``.

Margins are defined for a stable nominal closed loop; for an unstable one they are not computed.

A discrete controller (sample time dt) closes the loop with the plant discretized by zero-order hold
(``c2d(G, dt, "zoh")``, the exact sampled plant between the DAC and the ADC); the loop's responses are
evaluated at ``z = exp(j omega dt)`` for ``0 <= omega < pi / dt`` (the Nyquist frequency), and
``closed_loop_max_real_pole`` is ``max |z| - 1`` of the sampled closed loop (stable below 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import brentq

from maglev_cli.errors import AnalysisError
from maglev_cli.mu import frequency_grid, mu_bounds, refine_peaks
from maglev_cli.results import LoopMargins, MarginsResult, SimultaneousDiskMargin
from maglev_cli.systems import (abcd, frequency_response, is_discrete, max_real_pole, negative_feedback, sample_time,
                                state_space)
from maglev_cli.uncertainty import Block, BlockStructure

POINTS = ("input", "output")


def disk_gain_range(alpha: float) -> tuple[float, float]:
    """The gain variations a balanced disk margin ``alpha`` covers (gains, not dB).

    Parameters
    ----------
    alpha : float
        Disk margin (skew 0).

    Returns
    -------
    tuple of float
        ``((2 - alpha) / (2 + alpha), (2 + alpha) / (2 - alpha))``; ``(0, inf)`` for ``alpha >= 2``.
    """
    if not np.isfinite(alpha) or alpha >= 2.0:
        return 0.0, float("inf")
    return (2.0 - alpha) / (2.0 + alpha), (2.0 + alpha) / (2.0 - alpha)


def disk_phase(alpha: float) -> float:
    """The phase variation (degrees, +-) a balanced disk margin ``alpha`` covers.

    Parameters
    ----------
    alpha : float
        Disk margin (skew 0).

    Returns
    -------
    float
        ``2 atan(alpha / 2)`` in degrees; 90 for ``alpha >= 2``.
    """
    if not np.isfinite(alpha) or alpha >= 2.0:
        return 90.0
    return float(np.degrees(2.0 * np.arctan(alpha / 2.0)))


def loop_at_a_time(L: np.ndarray, i: int) -> np.ndarray:
    """The scalar loop of channel ``i`` with the other channels closed, on a frequency grid.

    Parameters
    ----------
    L : numpy.ndarray
        Loop transfer matrix, complex ``(n, n, F)``.
    i : int
        The broken channel.

    Returns
    -------
    numpy.ndarray
        ``l_i = L_ii - L_io (I + L_oo)^-1 L_oi``, complex ``(F,)``.
    """
    n = L.shape[0]
    if n == 1:
        return L[0, 0, :].copy()
    o = [j for j in range(n) if j != i]
    Loo = np.moveaxis(L[np.ix_(o, o)], -1, 0)  # (F, n-1, n-1)
    Loi = np.moveaxis(L[np.ix_(o, [i])], -1, 0)
    Lio = np.moveaxis(L[np.ix_([i], o)], -1, 0)
    X = np.linalg.solve(np.eye(n - 1)[None] + Loo, Loi)
    return L[i, i, :] - (Lio @ X)[:, 0, 0]


@dataclass(frozen=True)
class ClassicalMargins:
    """Classical margins of a scalar loop.

    Attributes
    ----------
    gain_margin : float
        Gain factor (not dB) at the phase crossover closest to 0 dB; inf without a crossover.
    phase_crossover : float
        Its frequency (rad/s), nan without one.
    phase_margin : float
        Degrees, at the gain crossover with the smallest ``|PM|``; inf without a crossover.
    gain_crossover : float
        Its frequency (rad/s), nan without one.
    """

    gain_margin: float
    phase_crossover: float
    phase_margin: float
    gain_crossover: float


def classical_margins(evaluate, omega: np.ndarray) -> ClassicalMargins:
    """Gain and phase margins of a scalar loop from its response, crossings refined by root finding.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(omega_array) -> l(j omega)``, complex ``(F,)``: the scalar loop.
    omega : numpy.ndarray
        Positive grid (rad/s), increasing, fine enough to separate the crossings.

    Returns
    -------
    ClassicalMargins
    """
    omega = np.asarray(omega, dtype=float)
    l = evaluate(omega)

    def at(w: float) -> complex:
        return complex(evaluate(np.array([w]))[0])

    gms, wpcs = [], []
    im = l.imag
    for k in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        w = brentq(lambda x: at(x).imag, omega[k], omega[k + 1], xtol=1e-12 * omega[k], rtol=1e-12)
        v = at(w)
        if v.real < 0:
            gms.append(1.0 / abs(v) if v != 0 else float("inf"))
            wpcs.append(w)
    for k in np.nonzero(im == 0)[0]:  # a grid point exactly on the real axis
        if l[k].real < 0:
            gms.append(1.0 / abs(l[k]))
            wpcs.append(float(omega[k]))
    pms, wgcs = [], []
    mag = np.log(np.abs(l))
    for k in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
        w = brentq(lambda x: np.log(abs(at(x))), omega[k], omega[k + 1], xtol=1e-12 * omega[k], rtol=1e-12)
        pms.append(float(np.remainder(np.degrees(np.angle(at(w))), 360.0) - 180.0))
        wgcs.append(w)
    gm, wpc = float("inf"), float("nan")
    if gms:
        j = int(np.argmin(np.abs(np.log(np.asarray(gms)))))
        gm, wpc = float(gms[j]), float(wpcs[j])
    pm, wgc = float("inf"), float("nan")
    if pms:
        j = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[j]), float(wgcs[j])
    return ClassicalMargins(gm, wpc, pm, wgc)


def _response(sys: ct.StateSpace, omega: np.ndarray) -> np.ndarray:
    """Frequency response; a point exactly on an imaginary-axis pole moves by 1e-9 (relative)."""
    try:
        return frequency_response(sys, omega)
    except np.linalg.LinAlgError:
        return np.concatenate([_response_one(sys, w) for w in np.atleast_1d(omega)], axis=-1)


def _response_one(sys: ct.StateSpace, w: float) -> np.ndarray:
    try:
        return frequency_response(sys, np.array([w]))
    except np.linalg.LinAlgError:
        return frequency_response(sys, np.array([w * (1.0 + 1e-9)]))


def _with_dc(L_of, omega: np.ndarray) -> np.ndarray:
    """The grid with omega = 0 in front when the loop is finite there (a peak at DC is not refined otherwise)."""
    try:
        finite = bool(np.all(np.isfinite(L_of(np.array([0.0])))))
    except np.linalg.LinAlgError:
        finite = False
    return np.concatenate([[0.0], omega]) if finite else omega


def _loop_system(G: ct.StateSpace, K: ct.StateSpace, point: str) -> ct.StateSpace:
    return ct.series(G, K) if point == "input" else ct.series(K, G)  # K G at the input, G K at the output


def _disk_curve(L_of, n: int):
    """``evaluate(omega) -> |S - I/2|`` (scalar loop) or its mu upper bound (n channels)."""
    structure = BlockStructure.of([Block(f"f{j}", "complex_scalar") for j in range(n)])

    def sensitivity(omega):
        L = L_of(omega)
        F = L.shape[-1]
        S = np.linalg.inv(np.eye(n)[None] + np.moveaxis(L, -1, 0))  # (F, n, n)
        return np.moveaxis(S - 0.5 * np.eye(n)[None], 0, -1), F

    def upper(omega):
        M, _ = sensitivity(omega)
        return np.abs(M[0, 0, :]) if n == 1 else mu_bounds(M, structure).upper

    def both(omega):
        M, _ = sensitivity(omega)
        if n == 1:
            v = np.abs(M[0, 0, :])
            return v, v
        b = mu_bounds(M, structure)
        return b.upper, b.lower

    return upper, both


def loop_margins(G: ct.StateSpace, K: ct.StateSpace, input_names=(), output_names=(),
                 omega: np.ndarray | None = None) -> MarginsResult:
    """Classical and disk margins of the loop ``u = K (r - y)``, ``y = G u``, at the plant input and output.

    Parameters
    ----------
    G : control.StateSpace
        Continuous-time plant (``n_u`` inputs, ``n_y`` outputs); discretized by zero-order hold when K is
        discrete (or already discrete with K's sample time).
    K : control.StateSpace
        Controller from ``e = r - y`` to ``u`` (``n_y`` inputs, ``n_u`` outputs), continuous or discrete.
    input_names, output_names : sequence of str
        Names of the plant's inputs and outputs (the channels); defaults ``u1, ...`` and ``y1, ...``.
    omega : numpy.ndarray, optional
        Frequency grid (rad/s); by default one spanning the dynamics of G and K, 60 points a decade
        (for a discrete loop below the Nyquist frequency).

    Returns
    -------
    MarginsResult
        Loop-at-a-time classical and disk margins per channel, and the simultaneous disk margin, at
        each point; or, for an unstable nominal loop, ``closed_loop_stable`` False and no margins.

    Raises
    ------
    AnalysisError
        If the sample times do not fit (a discrete plant with a continuous or differently sampled
        controller) or the sizes do not fit.
    """
    dt = sample_time(K)
    if is_discrete(G) and sample_time(G) != dt:
        raise AnalysisError(f"the plant is sampled at {sample_time(G)} s but the controller at {dt}; pass the "
                            "continuous plant (it is discretized by zero-order hold at the controller's dt)")
    if K.ninputs != G.noutputs or K.noutputs != G.ninputs:
        raise AnalysisError(f"controller is {K.noutputs}x{K.ninputs}; the plant needs {G.ninputs}x{G.noutputs}")
    if dt is not None and not is_discrete(G):
        G = zoh_plant(G, dt)
    A, B, C, D = negative_feedback(G, K)
    cl_worst = max_real_pole(state_space(A, B, C, D, dt))
    stable = bool(cl_worst < -1e-9)
    names = {"input": list(input_names) or [f"u{j + 1}" for j in range(G.ninputs)],
             "output": list(output_names) or [f"y{j + 1}" for j in range(G.noutputs)]}
    if not stable:
        return MarginsResult(False, float(cl_worst), (), ())
    grid = _grid(G, K, dt) if omega is None else np.asarray(omega, dtype=float)
    loops, simultaneous = [], []
    for point in POINTS:
        Lsys = _loop_system(G, K, point)
        n = Lsys.ninputs

        cache: dict = {}

        def L_of(w, Lsys=Lsys, cache=cache):
            # every channel's loop-at-a-time and disk curve evaluate the whole grid again: keep those
            # responses (the loop's frequency response is most of the cost); single points are not kept
            w = np.asarray(w, dtype=float)
            if w.size < 8:
                return _response(Lsys, w)
            key = w.tobytes()
            if key not in cache:
                if len(cache) > 16:
                    cache.clear()
                cache[key] = _response(Lsys, w)
            return cache[key]

        for i in range(n):
            def l_of(w, i=i, L_of=L_of):
                return loop_at_a_time(L_of(w), i)

            cm = classical_margins(l_of, grid)

            def s_half(w, l_of=l_of):
                return np.abs(1.0 / (1.0 + l_of(w)) - 0.5)

            w_d, _ = refine_peaks(s_half, grid, s_half(grid))
            w_d = _with_dc(L_of, w_d)
            try:
                v_d = s_half(w_d)
            except np.linalg.LinAlgError:  # the other loops closed are singular at DC: leave DC out
                w_d = w_d[w_d > 0]
                v_d = s_half(w_d)
            k = int(np.argmax(v_d))
            alpha = 1.0 / float(v_d[k])
            lo, hi = disk_gain_range(alpha)
            loops.append(LoopMargins(point, i, names[point][i], cm.gain_margin, cm.phase_crossover,
                                     cm.phase_margin, cm.gain_crossover, alpha, lo, hi, disk_phase(alpha),
                                     float(w_d[k])))
        upper, both = _disk_curve(L_of, n)
        w_m, _ = refine_peaks(upper, grid, upper(grid))
        w_m = _with_dc(L_of, w_m)
        up, low = both(w_m)
        k = int(np.argmax(up))
        alpha_lo = 1.0 / float(up[k])
        alpha_hi = 1.0 / float(np.max(low)) if np.max(low) > 0 else float("inf")
        lo, hi = disk_gain_range(alpha_lo)
        simultaneous.append(SimultaneousDiskMargin(point, alpha_lo, alpha_hi, lo, hi, disk_phase(alpha_lo),
                                                   float(w_m[k])))
    return MarginsResult(True, float(cl_worst), tuple(loops), tuple(simultaneous))


def zoh_plant(G: ct.StateSpace, dt: float) -> ct.StateSpace:
    """The plant sampled by zero-order hold at ``dt`` (python-control's ``c2d``, a matrix exponential).

    Parameters
    ----------
    G : control.StateSpace
        Continuous-time plant.
    dt : float
        Sample time (s).

    Returns
    -------
    control.StateSpace
        The discrete plant (same inputs and outputs).

    Raises
    ------
    AnalysisError
        If the sampled matrices are not finite (a pole far beyond the sample rate).
    """
    Gd = ct.c2d(G, dt, "zoh")
    if not all(np.all(np.isfinite(m)) for m in abcd(Gd)):
        raise AnalysisError(f"the plant sampled at dt = {dt} s has non-finite matrices (poles far beyond 1/dt)")
    return state_space(*abcd(Gd), dt)


def _grid(G: ct.StateSpace, K: ct.StateSpace, dt: float | None) -> np.ndarray:
    """The default grid: the dynamics of G and K, 60 a decade; a discrete loop's stops just below pi / dt."""
    grid = frequency_grid([G, K], points_per_decade=60)
    if dt is None:
        return grid
    nyquist = np.pi / dt
    grid = grid[grid < nyquist * (1 - 1e-6)]
    # the sampled loop's phase turns fastest near Nyquist: a dense last decade keeps its crossings apart
    tail = nyquist * (1 - np.logspace(-6, 0, 120)[::-1][:-1] * 0.9)
    return np.unique(np.concatenate([grid, tail[tail > 0]]))


def feedback_controller(K: ct.StateSpace, n_y: int, two_dof: bool = False) -> ct.StateSpace:
    """The feedback part of a controller in the ``u = K (r - y)`` convention.

    Parameters
    ----------
    K : control.StateSpace
        The stored controller: from ``e = r - y`` (one degree of freedom), or from ``[r; y]`` with its own
        signs (two degrees of freedom, ``u = K [r; y]``).
    n_y : int
        Number of plant outputs fed back.
    two_dof : bool
        K takes ``[r; y]``.

    Returns
    -------
    control.StateSpace
        K itself, or for two degrees of freedom ``-K[:, n_r:]`` (its y columns, sign turned to the
        negative-feedback convention).

    Raises
    ------
    AnalysisError
        If a two-degree-of-freedom controller has no more inputs than ``n_y``.
    """
    if not two_dof:
        return K
    n_r = K.ninputs - n_y
    if n_r < 1:
        raise AnalysisError(f"a controller taking [r; y] needs more than {n_y} inputs, it has {K.ninputs}")
    A, B, C, D = abcd(K)
    return state_space(A, -B[:, n_r:], C, -D[:, n_r:], sample_time(K))


def design_margins(G: ct.StateSpace, controllers, two_dof: bool = False, input_names=(), output_names=()):
    """Margins of each continuous controller level of a design.

    Parameters
    ----------
    G : control.StateSpace
        The nominal plant.
    controllers : mapping of str to control.StateSpace or None
        By level (``full``, ``reduced``, ``discrete``); None is skipped; a discrete controller closes the
        loop with the zero-order-hold plant (:func:`loop_margins`).
    two_dof : bool
        The controllers take ``[r; y]``.
    input_names, output_names : sequence of str
        The plant's input and output names.

    Returns
    -------
    margins : dict of str to MarginsResult
        By level.
    messages : list of str
        Why a level has no margins.
    """
    out, messages = {}, []
    for level, K in controllers.items():
        if K is None:
            continue
        try:
            out[level] = loop_margins(G, feedback_controller(K, G.noutputs, two_dof), input_names, output_names)
        except (AnalysisError, np.linalg.LinAlgError, ValueError) as exc:
            messages.append(f"margins of the {level} controller not computed: {exc}")
    return out, messages
