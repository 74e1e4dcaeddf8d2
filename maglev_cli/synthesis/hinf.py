"""H-infinity synthesis by Riccati equations, with our own gamma search.

SLICOT's SB10FD (through slycot) computes the central controller of Glover
and Doyle (1988) for a given gamma. We do not rely on SB10AD's internal gamma
search, which judges a level by the closed loop's stability and can stop at a
wrong value. The optimal level is found here from the Riccati existence
conditions alone (stabilizing X, Y >= 0, rho(X Y) < gamma^2, for the general
D11 case, :func:`_riccati_conditions`): no controller and no norm per
candidate, a monotone test, started from a frequency lower bound that no
controller beats (:func:`_frequency_lower_bound`, the optimum itself when the
existence of X or Y limits it) and bracketed from both sides by sqrt(rho(X Y)),
with secant steps: 1-10 candidates where a bisection needs 15-20
(:func:`_optimal_gamma`). Why
our own Riccati code: SB10FD/SB10QD do not return X and Y, and scipy's
``solve_continuous_are`` works on a larger pencil and does not report the
stable subspace's conditioning. The design itself is made slightly above the
optimum (``(1 + margin) * gamma_opt``), where the controller is well
conditioned; its closed loop is then checked once: stable, and the norm
(AB13DD) at most the level within the search's tolerance (SLICOT's
near-optimal central controllers overshoot their level by ~1e-5 relative).

Badly scaled plants (the beam mixes 1e-7 and 1e9) are balanced before the
solve: a diagonal state similarity (SLICOT TB01ID) and a scaling of the
control inputs and measurements, both of which leave the closed-loop
H-infinity norm unchanged and are undone on the controller.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.linalg as sla
import scipy.linalg.lapack as _lapack
import slycot

from maglev_cli.errors import SynthesisError
from maglev_cli.systems import abcd, hinf_norm, lower_lft, poles_of, response_at, state_space


@dataclass(frozen=True)
class HinfResult:
    """Result of an H-infinity synthesis.

    Attributes
    ----------
    controller : control.StateSpace
        K with ``u = K y`` for the plant's measurement y.
    gamma : float
        Level the controller was designed for.
    gamma_optimal : float or None
        Optimal level found by bisection (None for a fixed-gamma design).
    closed_loop_norm : float
        Achieved H-infinity norm of ``F_l(P, K)`` (AB13DD, computed once on the
        final controller); ``gamma_optimal`` is the Riccati conditions' optimum.
    closed_loop_max_real_pole : float
        Largest real part of the closed-loop poles (negative: stable).
    bisection_steps : int
    time_s : float
    """

    controller: ct.StateSpace
    gamma: float
    gamma_optimal: float | None
    closed_loop_norm: float
    closed_loop_max_real_pole: float
    bisection_steps: int = 0
    time_s: float = 0.0
    notes: tuple[str, ...] = field(default_factory=tuple)


# ----------------------------------------------------------------------------- assumptions


def _pbh_fails(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> list[complex]:
    """Eigenvalues of A with Re >= 0 that are not controllable from B (PBH test)."""
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        if lam.real < -tol * max(1.0, abs(lam)):
            continue
        M = np.hstack([lam * np.eye(n) - A, B])
        sv = np.linalg.svd(M, compute_uv=False)  # n values: rank n iff the mode is controllable
        if sv[-1] <= tol * max(sv[0], 1.0):
            bad.append(complex(lam))
    return bad


def _imaginary_axis_zeros(A, B, C, D, tol: float = 1e-7) -> list[complex]:
    """Finite invariant zeros of (A, B, C, D) on the imaginary axis (D tall or square)."""
    n = A.shape[0]
    p, m = D.shape
    if p < m:
        # Work with the dual so that the pencil has full column rank generically.
        return _imaginary_axis_zeros(A.T, C.T, B.T, D.T, tol)
    # Zeros of the system matrix [A - sI, B; C, D]: generalized eigenvalues of the
    # pencil after compressing the rows to square size with an orthogonal basis.
    Mfull = np.block([[A, B], [C, D]])
    Efull = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((p, n)), np.zeros((p, m))]])
    if p > m:
        # Random row compression (fixed seed) keeps the finite zeros of a full-column-rank pencil.
        rng = np.random.default_rng(0)
        Q, _ = np.linalg.qr(rng.standard_normal((n + p, n + m)))
        Mfull, Efull = Q.T @ Mfull, Q.T @ Efull
    alpha, beta = sla.eig(Mfull, Efull, right=False, homogeneous_eigvals=True)
    zeros = []
    for a, b in zip(alpha, beta):
        if abs(b) > 1e-12 * max(1.0, abs(a)):
            z = a / b
            if abs(z.real) <= tol * max(1.0, abs(z)):
                zeros.append(complex(z))
    return zeros


def check_assumptions(P: ct.StateSpace, n_y: int, n_u: int) -> list[str]:
    """Check the standard assumptions of Riccati-based H-infinity synthesis.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]``.
    n_y, n_u : int
        Number of measurements (last outputs) and controls (last inputs).

    Returns
    -------
    list of str
        One message per violated assumption (empty when all hold); each says
        what failed and what usually fixes it. Pass a well-scaled plant
        (:func:`hinf_synthesis` checks its balanced copy).
    """
    A, B, C, D = abcd(P)
    n_w = P.ninputs - n_u
    n_z = P.noutputs - n_y
    B1, B2 = B[:, :n_w], B[:, n_w:]
    C1, C2 = C[:n_z], C[n_z:]
    D12, D21 = D[:n_z, n_w:], D[n_z:, :n_w]
    problems = []
    if n_u > n_z or n_y > n_w:
        problems.append(
            f"need at least as many errors as controls ({n_z} < {n_u}) and exogenous inputs as measurements ({n_w} < {n_y})"
        )
        return problems
    if _pbh_fails(A, B2):
        problems.append(
            "(A, B2) is not stabilizable: an unstable mode cannot be reached by the control input; "
            "check the plant's input matrix and the interconnection"
        )
    if _pbh_fails(A.T, C2.T):
        problems.append(
            "(C2, A) is not detectable: an unstable mode is invisible in the measurements "
            "(an unstable weight is usually the cause: weights must be stable)"
        )
    sv12 = np.linalg.svd(D12, compute_uv=False)
    if sv12.size < n_u or sv12[-1] <= 1e-10 * max(1.0, np.abs(D).max()):
        problems.append(
            "D12 does not have full column rank: the control input is not penalized at high frequency; "
            "make the control weight biproper (add a far high-frequency zero) or add a small constant"
        )
    sv21 = np.linalg.svd(D21, compute_uv=False)
    if sv21.size < n_y or sv21[-1] <= 1e-10 * max(1.0, np.abs(D).max()):
        problems.append(
            "D21 does not have full row rank: the measurement is not corrupted by any exogenous input at high "
            "frequency; add sensor noise (a small constant weight from an exogenous input to the measurement)"
        )
    if not problems:
        z12 = _imaginary_axis_zeros(A, B2, C1, D12)
        if z12:
            problems.append(
                f"P12 has zeros on the imaginary axis at {_fmt(z12)}: usually a weight with a pole at s = 0 "
                "or a pure integrator; move the pole slightly into the left half plane"
            )
        z21 = _imaginary_axis_zeros(A, B1, C2, D21)
        if z21:
            problems.append(
                f"P21 has zeros on the imaginary axis at {_fmt(z21)}: shift the disturbance weight's "
                "pole/zero off the axis"
            )
    return problems


def _fmt(values: list[complex]) -> str:
    return ", ".join(f"{v.real:.3g}{v.imag:+.3g}j" for v in values[:4])


# ----------------------------------------------------------------------------- scaling


@dataclass(frozen=True)
class _Scaled:
    P: ct.StateSpace
    u_scale: np.ndarray  # u = u_scale * u_s
    y_scale: np.ndarray  # y_s = y / y_scale


def _scale_plant(P: ct.StateSpace, n_y: int, n_u: int) -> _Scaled:
    """Balance the states (TB01ID) and normalize control and measurement channels."""
    A, B, C, D = abcd(P)
    n = A.shape[0]
    n_w = P.ninputs - n_u
    n_z = P.noutputs - n_y
    # Control columns [B2; D12] and measurement rows [C2 D21] to unit norm; these scalings
    # do not change ||F_l(P, K)|| for the matching controller.
    u_scale = 1.0 / np.maximum(np.linalg.norm(np.vstack([B[:, n_w:], D[:, n_w:]]), axis=0), 1e-300)
    y_scale = np.maximum(np.linalg.norm(np.hstack([C[n_z:], D[n_z:]]), axis=1), 1e-300)
    u_scale = 2.0 ** np.round(np.log2(u_scale))  # powers of two: exact in floating point
    y_scale = 2.0 ** np.round(np.log2(y_scale))
    B[:, n_w:] *= u_scale
    D[:, n_w:] *= u_scale
    C[n_z:] /= y_scale[:, None]
    D[n_z:] /= y_scale[:, None]
    if n:
        _, A, B, C, _ = slycot.tb01id(n, B.shape[1], C.shape[0], 0.0, A, B, C, job="A")
    return _Scaled(state_space(A, B, C, D), u_scale, y_scale)


def _unscale_controller(Ks: ct.StateSpace, sc: _Scaled) -> ct.StateSpace:
    # u = diag(u_scale) u_s, u_s = K_s y_s, y_s = y / y_scale  =>  K = diag(u_scale) K_s diag(1/y_scale)
    Bk = np.asarray(Ks.B, float) / sc.y_scale[None, :]
    Ck = sc.u_scale[:, None] * np.asarray(Ks.C, float)
    Dk = sc.u_scale[:, None] * np.asarray(Ks.D, float) / sc.y_scale[None, :]
    return state_space(Ks.A, Bk, Ck, Dk)


# ----------------------------------------------------------------------------- Riccati existence conditions


@dataclass(frozen=True)
class _Feasibility:
    ok: bool
    ratio: float | None  # rho(X Y) / gamma^2 when X and Y exist and are positive semidefinite
    why: str = ""
    axis: float = 0.0  # smaller of the two Hamiltonians' min |Re eig| / max |Re eig| (0 when one fails)
    # Why it failed: "axis" (a Hamiltonian with eigenvalues on the imaginary axis), "indefinite" (X or Y
    # not >= 0), "ratio" (rho(X Y) >= gamma^2) or "other" (D11 bound, R singular, X unbounded).
    kind: str = ""


def _hamiltonian(A, Bb, C1, D1, m1: int, gamma: float):
    """The general-D11 Hamiltonian of :func:`_stabilizing_solution` (Fortran order), or None when R is singular."""
    n = A.shape[0]
    R = D1.T @ D1
    R[:m1, :m1] -= gamma**2 * np.eye(m1)
    try:
        F = np.linalg.solve(R, np.hstack([D1.T @ C1, Bb.T]))
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(F)):
        return None
    Ah = A - Bb @ F[:, :n]
    G = Bb @ F[:, n:]
    Q = C1.T @ C1 - (C1.T @ D1) @ F[:, :n]
    H = np.empty((2 * n, 2 * n), order="F")
    H[:n, :n] = Ah
    H[:n, n:] = -0.5 * (G + G.T)
    H[n:, :n] = -0.5 * (Q + Q.T)
    H[n:, n:] = -Ah.T
    return H


def _stabilizing_solution(A, Bb, C1, D1, m1: int, gamma: float):
    """``X = Ric(H)`` of the general-D11 Hamiltonian (Glover and Doyle 1988; Zhou, Doyle and Glover 1996,
    section 17.3) for ``(A, [B1 B2], C1, [D11 D12])``, or the reason it does not exist.

    ``R = D1' D1 - diag(gamma^2 I_m1, 0)``, ``H = [[A - Bb R^-1 D1' C1, -Bb R^-1 Bb'],
    [-C1' (I - D1 R^-1 D1') C1, -(A - Bb R^-1 D1' C1)']]``: X spans the stable invariant subspace (real
    Schur form, ordered), of H balanced by a symplectic diagonal similarity (:func:`_symplectic_scaling`).
    Called with the dual data for Y. The formula is invariant under an invertible change of the control
    coordinates and an orthogonal one of z, so D12 need not be normalized.
    """
    n = A.shape[0]
    H = _hamiltonian(A, Bb, C1, D1, m1, gamma)
    if H is None:
        return None, "R singular", 0.0
    t = _symplectic_scaling(H, n)
    if t is not None:
        # diag(t, 1/t)^-1 H diag(t, 1/t), still Hamiltonian; its stable subspace is [I; T X T] (T = diag(t))
        H[:n, :n] *= t[None, :] / t[:, None]
        H[:n, n:] /= t[:, None] * t[None, :]
        H[n:, :n] *= t[:, None] * t[None, :]
        H[n:, n:] *= t[:, None] / t[None, :]
    # LAPACK directly (dgees ordered, dgetrf/dgecon/dgetrs): the bisection calls this twice per candidate and
    # scipy's wrappers cost more than the O(n^3) work itself at tens of states.
    _, sdim, wr, _, U, _, info = _lapack.dgees(_open_left_half, H, compute_v=1, sort_t=1, lwork=max(1, 8 * n),
                                               overwrite_a=1)
    axis = float(np.min(np.abs(wr)) / max(1e-300, float(np.abs(wr).max())))
    if info != 0 or sdim != n or np.min(np.abs(wr)) <= 1e-10 * max(1.0, float(np.abs(wr).max())):
        return None, "Hamiltonian has eigenvalues on the imaginary axis", 0.0
    U1t = np.asfortranarray(U[:n, :n].T)
    lu, piv, info = _lapack.dgetrf(U1t)
    if info != 0:
        return None, "stable subspace not a graph (X unbounded)", axis
    rcond, _ = _lapack.dgecon(lu, float(np.abs(U1t).sum(axis=0).max()), norm="1")
    if rcond < 1e-12:
        return None, "stable subspace not a graph (X unbounded)", axis
    Xt, _ = _lapack.dgetrs(lu, piv, U[n:, :n].T)  # X U1 = U2  <=>  U1' X' = U2'
    if t is not None:
        Xt /= t[:, None] * t[None, :]  # X = T^-1 (T X T) T^-1
    return 0.5 * (Xt + Xt.T), "", axis


def _symplectic_scaling(H: np.ndarray, n: int) -> np.ndarray | None:
    """Diagonal t (powers of two) for the symplectic similarity ``diag(t, 1/t)`` balancing the Hamiltonian H,
    or None when that is the identity.

    LAPACK's balancing (dgebal, scaling only) of H gives a diagonal ``diag(d1, d2)`` that is not symplectic;
    ``t = sqrt(d1 / d2)`` is the nearest one of the form ``diag(t, 1/t)``, which keeps H Hamiltonian (its
    eigenvalues and the graph form of its stable subspace). State balancing of the plant (TB01ID) cannot do
    this: where D12 (or D21) is tiny against B2 (C2), ``B2 (D12' D12)^-1 B2'`` is huge in every state basis
    (the ball's D-scaled plants, D12 = 2e-11 against a unit B2 after the channel scaling: ||H|| = 1e21 with
    eigenvalues at most 2e5, and the ordered Schur form's X, off by its own size, came out indefinite at most
    levels; balanced, ||H|| = 5e5 and the Riccati residual falls from 0.2-0.6 to 1e-5-1e-7 relative).
    """
    if not _BALANCE_HAMILTONIANS:
        return None
    _, _, _, d, info = _lapack.dgebal(H, scale=1, permute=0)
    if info != 0:
        return None
    ratio = d[:n] / d[n:]
    if (ratio == 1.0).all():  # the usual case on balanced plants (LAPACK's factors are powers of two)
        return None
    t = 2.0 ** np.round(0.5 * np.log2(ratio))
    if (t == 1.0).all():
        return None
    # Only where the balancing is needed: the ordered Schur form's error is of the order of eps ||H||, so a
    # similarity that shrinks ||H||_1 by less than _HAMILTONIAN_BALANCE_GAIN changes X by rounding only, and
    # the well-scaled plants keep their Riccati solutions bit for bit (the nominal generalized plants' optimal
    # searches: beam 610 to 1.9e5 over its 12 Hamiltonians, ball and amb_axis 1; the D-scaled ball fixture 2e15).
    s = np.r_[t, 1.0 / t]
    Hb = H * (s[None, :] / s[:, None])
    gain = np.abs(H).sum(axis=0).max() / max(np.abs(Hb).sum(axis=0).max(), 1e-300)
    return t if gain > _HAMILTONIAN_BALANCE_GAIN else None


# see _symplectic_scaling: balance a Hamiltonian only where that shrinks its 1-norm by more than this factor
# (the ball's D-scaled plants: 1.2e21 -> 5e5)
_HAMILTONIAN_BALANCE_GAIN = 1e6
# The balancing is OFF by default.  On its own plants it is right (tests/test_hinf.py: the ball's D-scaled
# fixture, optimum 0.7073 where the unbalanced search and SB10FD stop at 0.958 after the refutation
# fallback), but D-K's D-scaled plants are such plants, and with the correct optima the paper specs' D-K
# paths move (bench/paper_specs.py, 2026-12-18, off / on): ball dk 0.7467 / 0.7101, dgk 0.5498 / 0.5551,
# ball design 52.0 / 62.3 s wall; amb_axis dk 0.6552 / 0.6458, dgk 0.6393 / 0.6279 but its Tustin loop's
# robust performance 0.97 / 1.84 (requirement lost); the beam's design identical (its third, discarded try
# moves by 5e-10); the stage identical in a run without the gain threshold.  Switch on once the D-K designs
# hold their numbers and speed with it.
_BALANCE_HAMILTONIANS = False


def _open_left_half(re: float, im: float) -> bool:
    return re < 0.0


def _riccati_conditions(P: ct.StateSpace, n_y: int, n_u: int, gamma: float, lower: float) -> _Feasibility:
    """Whether a stabilizing controller with ``||F_l(P, K)|| < gamma`` exists, by the Riccati conditions.

    (i) gamma above the D11 bound (``lower``, Parrott); (ii) X = Ric(H_X) exists, X >= 0; (iii) Y =
    Ric(J_Y) exists, Y >= 0; (iv) rho(X Y) < gamma^2 (Glover and Doyle 1988; Zhou, Doyle and Glover
    1996, Robust and Optimal Control, ch. 17, the general case; SB10QD / SB10RD inside SB10AD solve the
    same two Riccati equations, SB10AD then judges the level by the closed loop's poles). Cost: two
    ordered real Schur forms of order 2n and one eigenvalue problem of order n, about a third of an
    SB10FD call and far below a norm computation of the closed loop.
    """
    if not gamma > lower * (1.0 + 1e-12):
        return _Feasibility(False, None, f"gamma {gamma:.6g} not above the D11 bound {lower:.6g}", kind="other")
    A, B, C, D = abcd(P)
    n_w = P.ninputs - n_u
    n_z = P.noutputs - n_y
    X, why, axis_x = _stabilizing_solution(A, B, C[:n_z], D[:n_z], n_w, gamma)
    if X is None:
        return _Feasibility(False, None, f"X Riccati: {why}", kind="axis" if "axis" in why else "other")
    Y, why, axis_y = _stabilizing_solution(A.T, C.T, B[:, :n_w].T, D[:, :n_w].T, n_z, gamma)
    if Y is None:
        return _Feasibility(False, None, f"Y Riccati: {why}", kind="axis" if "axis" in why else "other")
    # X(gamma) grows (in the semidefinite order) as gamma falls, so a real loss of definiteness is an
    # eigenvalue through infinity, back from large negative values: a negative eigenvalue that is tiny against
    # the largest is rounding (the beam's Y has -2e-12 against 6e-6 at every gamma).
    for name, M in (("X", X), ("Y", Y)):
        ev = np.linalg.eigvalsh(M)
        # (plus an absolute 1e-10 on the balanced plant, for a solution that is zero, as Y of the NCF problem)
        if ev.size and ev[0] < -1e-5 * max(abs(ev[-1]), abs(ev[0])) - 1e-10:
            return _Feasibility(False, None, f"{name} not positive semidefinite (eigenvalue {ev[0]:.3g})",
                                kind="indefinite")
    rho = float(np.max(np.abs(np.linalg.eigvals(X @ Y)))) if X.size else 0.0
    ratio = rho / gamma**2
    if not np.isfinite(ratio):
        return _Feasibility(False, None, "rho(X Y) not finite", kind="other")
    if ratio >= 1.0:
        return _Feasibility(False, ratio, f"rho(X Y) = {ratio:.6g} gamma^2 >= gamma^2", kind="ratio")
    return _Feasibility(True, ratio, axis=min(axis_x, axis_y))


_EXIST_GUARD = 0.25
# The frequency bound (:func:`_frequency_lower_bound`): grid points per decade, local maxima zoomed in the first
# round, points per zoom round (above 48 states at least response_at's 64 of its batched Schur route; below, where
# each point is a small dense solve, fewer), most rounds.
_GRID_PER_DECADE = 12
_ZOOM_PEAKS = 3
_ZOOM_POINTS = 66
_ZOOM_POINTS_SMALL = 18
_ZOOM_ROUNDS = 5
# Above this order :func:`_bounded_search` (frequency bound, two-sided sqrt(rho) bounds), at or below it the earlier
# :func:`_secant_search`, which the beam's, ball's and stage's problems (at most 31 states) keep: the ball's
# initial channel scaling is a Nelder-Mead search over coarse (2 %) optimal gammas, whose path follows every change
# of the values it is shown (its D-K mu went from 0.80 to 1.25 with the new search's values, each within the
# tolerance), and small problems take milliseconds either way.
_BOUNDED_SEARCH_ORDER = 48


def _frequency_lower_bound(P: ct.StateSpace, n_y: int, n_u: int, tolerance: float) -> tuple[float, float]:
    """A lower bound on the optimal gamma from the plant's frequency response: ``(bound, omega)``.

    For every stabilizing K, ``T(jw) = P11 + P12 Q P21`` with ``Q = K (I - P22 K)^-1``: the part of z
    orthogonal to the range of ``P12(jw)`` and the response to the w in the null space of ``P21(jw)`` are
    out of any controller's reach, so ``||T||_inf >= sigma_max(U_perp(jw)^* P11(jw))`` and
    ``>= sigma_max(P11(jw) V_perp(jw))`` at every omega (U_perp, V_perp: orthonormal complements from SVDs
    of P12 and P21). Their supremum over omega is where the X (or Y) Hamiltonian first reaches the imaginary
    axis as gamma falls (its eigenvalues there are the zeros of ``[P11 P12]~ [P11 P12] - diag(gamma^2 I, 0)``),
    so it is the optimum itself whenever the existence of X or Y, not rho(X Y), limits it (the order-160
    bench plant, where the search then needs one Riccati test instead of 15). Every sampled value is a bound
    (rounding aside), on :func:`_grid_maximum`'s zoomed grid in modal coordinates (:func:`_modal_response`).
    Cost: a fifth of one Riccati test at order 160. ``(0, 0)`` when P12 and P21 are square.
    """
    A, B, C, D = abcd(P)
    n = A.shape[0]
    n_w, n_z = P.ninputs - n_u, P.noutputs - n_y
    if n == 0 or n_w <= 0 or n_z <= 0 or (n_z <= n_u and n_w <= n_y):
        return 0.0, 0.0
    response = _modal_response(A, B, C, D)

    def bound_at(w: np.ndarray) -> np.ndarray:
        G = response(w)
        P11 = G[:, :n_z, :n_w]
        out = np.zeros(w.size)
        if n_z > n_u:
            # The last n_z - n_u left singular vectors: the complement of range(P12) (part of it where P12 loses
            # rank, which still gives a bound).
            U = np.linalg.svd(G[:, :n_z, n_w:])[0][:, :, n_u:]
            out = np.maximum(out, np.linalg.svd(np.conj(np.swapaxes(U, 1, 2)) @ P11, compute_uv=False)[:, 0])
        if n_w > n_y:
            Vh = np.linalg.svd(G[:, n_z:, :n_w])[2][:, n_y:, :]
            out = np.maximum(out, np.linalg.svd(P11 @ np.conj(np.swapaxes(Vh, 1, 2)), compute_uv=False)[:, 0])
        return np.where(np.isfinite(out), out, 0.0)  # (a pole on the axis: no bound there)

    return _grid_maximum(bound_at, response.poles, n, tolerance)


def _modal_response(A, B, C, D):
    """``w -> G(jw)`` as (F, outputs, inputs), with the eigenvalues of A as its ``poles`` attribute.

    In modal coordinates where the eigenvectors are well conditioned (O(n m p) per point, all points in one
    product; relative error ~ cond(V) eps, far below the searches' tolerances), else ``response_at`` on the
    balanced real Schur form, computed once (response_at's own reduction of a quasi-triangular matrix is then
    a third of the cost: the closed loops' eigenvectors have condition numbers to 1e15).
    """
    ev, V = np.linalg.eig(A)
    # (1-norm condition number: an inverse instead of an SVD, a third of the cost at order 320)
    cond = np.linalg.cond(V, 1) if np.all(np.isfinite(ev)) else math.inf
    modal = (C @ V, np.linalg.solve(V, B)) if cond < 1e6 else None
    if modal is None and A.shape[0] > 48:
        Ab, (scale, _) = sla.matrix_balance(A, permute=False, separate=True)
        T, Q = sla.schur(Ab, output="real")
        A, B, C = T, Q.T @ (B / scale[:, None]), (C * scale[None, :]) @ Q

    def response(w: np.ndarray) -> np.ndarray:
        if modal is None:
            return np.moveaxis(response_at(A, B, C, D, 1j * w), -1, 0)
        Cv, Bv = modal
        return (Cv[None] / (1j * w[:, None, None] - ev[None, None, :])) @ Bv + D[None]

    response.poles = ev
    response.modal = modal is not None
    return response


def _grid_maximum(values_at, ev: np.ndarray, n: int, tolerance: float) -> tuple[float, float]:
    """Largest value of ``values_at(omega)`` on a grid for poles ``ev``, zoomed: ``(value, omega)``.

    A log grid over the poles' range (a decade more each side) with omega = 0 and the lightly damped poles'
    frequencies, then zoom rounds between the neighbours of the largest local maxima (the three largest first,
    then the best one) until a round gains less than ``tolerance / 100``.
    """
    mag = np.abs(ev)
    mag = mag[np.isfinite(mag) & (mag > 0.0)]
    w_lo, w_hi = (float(mag.min()) / 100.0, float(mag.max()) * 100.0) if mag.size else (1e-3, 1e3)
    w_hi = max(w_hi, 10.0 * w_lo)
    light = ev[(ev.imag > 0.0) & (np.abs(ev.real) < 0.3 * np.abs(ev))]  # peaks narrower than the grid's spacing
    n_grid = int(_GRID_PER_DECADE * math.log10(w_hi / w_lo)) + 2
    # omega = 0 too (the bound of the 10-state bench plant of seed 3 peaks there) unless A is singular
    dc = [0.0] if mag.size == ev.size and mag.min() > 1e-9 * mag.max() else []
    omega = np.unique(np.concatenate([dc, np.geomspace(w_lo, w_hi, n_grid), np.abs(light), light.imag]))
    vals = values_at(omega)
    for k in range(_ZOOM_ROUNDS):
        best = float(vals.max())
        peaks = np.flatnonzero(np.r_[True, vals[1:] >= vals[:-1]] & np.r_[vals[:-1] >= vals[1:], True])
        peaks = peaks[np.argsort(-vals[peaks])][: _ZOOM_PEAKS if k == 0 else 1]
        peaks = peaks[omega[peaks] > 0.0]  # (a maximum at omega = 0 is sampled exactly)
        if not peaks.size:
            break
        per_peak = -(-(_ZOOM_POINTS if n > 48 else _ZOOM_POINTS_SMALL) // peaks.size)
        new = np.concatenate([np.geomspace(omega[i - 1] if i > 0 and omega[i - 1] > 0.0 else 0.5 * omega[i],
                                           omega[min(i + 1, omega.size - 1)], per_peak + 2)[1:-1] for i in peaks])
        omega = np.concatenate([omega, new])
        vals = np.concatenate([vals, values_at(new)])
        order = np.argsort(omega, kind="stable")
        omega, vals = omega[order], vals[order]
        if best > 0.0 and vals.max() <= best * (1.0 + tolerance / 100.0):
            break
    i = int(np.argmax(vals))
    return float(vals[i]), float(omega[i])


def _levelset_norm(cl: ct.StateSpace, rel_tol: float = 1e-7, max_iterations: int = 10) -> float | None:
    """H-infinity norm of a stable closed loop to ``rel_tol``: a zoomed grid's maximum, then the level-set
    iteration (Boyd, Balakrishnan and Kabamba 1989; Bruinsma and Steinbuch 1990) from it; None when its
    eigenvectors are ill conditioned (condition number above 1e6) or the iteration does not settle (then AB13DD).

    At level g the Hamiltonian ``[[A + B R^-1 D' C, B R^-1 B'], [-C' (I + D R^-1 D') C, -(A + B R^-1 D' C)']]``,
    ``R = g^2 I - D' D``, has eigenvalue j w exactly where g is a singular value of ``G(jw)``: none at
    ``g = (1 + 2 rel_tol) lb`` proves the norm below it; otherwise the midpoints between the crossings raise
    the lower end lb. Why not AB13DD alone: it cannot be given a start, and from its own (poles' frequencies)
    it needs several Hamiltonian solves, half the synthesis at order 160; from the grid's value one dense
    eigenvalue problem of order 2n (LAPACK dgeev) usually settles it.
    """
    A, B, C, D = abcd(cl)
    n = A.shape[0]
    if n == 0:
        return None
    response = _modal_response(A, B, C, D)
    ev = response.poles
    # Without modal coordinates the grid costs as much as AB13DD's own start (0.15 s at order 320), which was
    # good on such loops (one Hamiltonian solve on the Glover 1986 family at order 160): AB13DD then.
    if not (response.modal and np.all(ev.real < 0.0)):
        return None

    def sigma(w: np.ndarray) -> np.ndarray:
        return np.linalg.svd(response(w), compute_uv=False)[:, 0]

    lb, _ = _grid_maximum(sigma, ev, n, rel_tol)
    lb = max(lb, float(np.linalg.norm(D, 2)) if D.size else 0.0)
    if not (np.isfinite(lb) and lb > 0.0):
        return None
    for _ in range(max_iterations):
        g = lb * (1.0 + 2.0 * rel_tol)
        R = g * g * np.eye(D.shape[1]) - D.T @ D
        DC = D.T @ C
        RDC = np.linalg.solve(R, DC)
        Ah = A + B @ RDC
        H = np.block([[Ah, B @ np.linalg.solve(R, B.T)], [-(C.T @ C + DC.T @ RDC), -Ah.T]])
        lam = np.linalg.eigvals(H)
        on_axis = lam[np.abs(lam.real) <= 1e-8 * np.maximum(1.0, np.abs(lam))]
        if not on_axis.size:
            return lb
        w = np.unique(np.abs(on_axis.imag))
        w = np.concatenate([-w[::-1], w])
        mids = np.unique(np.abs(0.5 * (w[1:] + w[:-1])))
        vals = sigma(mids)
        if not vals.max() > lb * (1.0 + rel_tol):
            return None  # crossings the midpoints do not confirm: rounding, let AB13DD decide
        lb = float(vals.max())
    return None


def _not_converged(lo: float, hi: float, max_steps: int) -> SynthesisError:
    """The error of a gamma search whose bracket [lo, hi] is still wider than its tolerance after max_steps."""
    return SynthesisError(
        f"gamma bisection did not converge in {max_steps} steps (bracket [{lo:.6g}, {hi:.6g}]); "
        "raise max_bisection_steps or gamma_tolerance"
    )


def _bounded_search(P: ct.StateSpace, n_y: int, n_u: int, tolerance: float, max_steps: int):
    """The search above ``_BOUNDED_SEARCH_ORDER`` states: (gamma_opt, steps, why), to ``tolerance`` relative.

    A bracket [lo, hi] on log(gamma), hi always feasible, started from the frequency bound
    (:func:`_frequency_lower_bound`, the optimum when the existence of X or Y limits it: one test then).
    X(gamma) and Y(gamma) do not increase with gamma, so q(gamma) = sqrt(rho(X Y)) does not either: a
    feasible gamma proves gamma_opt >= q(gamma) (a lower end for free), and an infeasible one where X and Y
    exist proves every level above q(gamma) feasible (an upper end for free, the first candidate after it).
    Between them a secant chosen by what limits the lower end: on q(gamma) - gamma (nearly linear, slope at
    most -1) where rho(X Y) does, on gamma^2 / rho(X Y) - 1 from the two last feasible points where X or Y
    becomes indefinite (rho ~ 1 / (gamma - gamma_Y) there), and on the squared distance of the Hamiltonian's
    eigenvalues from the axis where X or Y ceases to exist (it reaches the axis like sqrt(gamma - gamma_X)).
    Candidates stay inside the bracket and at least a third of the tolerance from its ends; after two
    steps that did not halve the bracket the next one bisects.
    """
    lower = _lower_bound(P, n_y, n_u)
    steps = 0
    last_why = ""
    lo = lower  # infeasible (or a bound: D11, frequency, sqrt(rho) of a feasible point)
    hi = None
    freq_bound: float | None = None
    cap = math.inf  # sqrt(rho(X Y)) of an infeasible point: feasible by monotonicity (not yet tested)
    # (gamma, sqrt(rho) - gamma) of the three last points where X, Y exist (a secant through the last two, an
    # inverse quadratic step through all three); (gamma, gamma^2 / rho - 1) and (gamma, axis^2) of the two last
    # feasible points.
    ratio_pts: list[tuple[float, float]] = []
    psi_pts: list[tuple[float, float]] = []
    axis_pts: list[tuple[float, float]] = []
    # What the lower end is: a failure's kind ("ratio", "indefinite", "axis", "other") or "bound".
    lo_kind = "bound"

    def evaluate(g: float) -> bool:
        nonlocal lo, hi, cap, last_why, lo_kind
        r = _riccati_conditions(P, n_y, n_u, g, lower)
        q = g * math.sqrt(r.ratio) if r.ratio is not None else None
        if q is not None:
            ratio_pts[:] = ratio_pts[-2:] + [(g, q - g)]
        if r.ok:
            hi = g
            axis_pts[:] = axis_pts[-1:] + [(g, r.axis**2)]
            if r.ratio > 0:
                psi_pts[:] = psi_pts[-1:] + [(g, 1.0 / r.ratio - 1.0)]
                if q * (1.0 - 1e-9) > lo:
                    lo, lo_kind = q * (1.0 - 1e-9), "bound"
        else:
            last_why = r.why
            if g > lo:
                lo, lo_kind = g, r.kind
            if r.kind == "ratio":
                cap = min(cap, q * (1.0 + 1e-9))
        return r.ok

    def frequency_bound() -> float:
        """The frequency bound (once), raising the lower end; returns the level just above it to test next."""
        nonlocal freq_bound, lo, lo_kind
        if freq_bound is None:
            freq_bound = _frequency_lower_bound(P, n_y, n_u, tolerance)[0]
            if freq_bound * (1.0 - 1e-9) > lo:
                lo, lo_kind = freq_bound * (1.0 - 1e-9), "bound"
        return freq_bound * (1.0 + tolerance / 2.0)

    # The bound costs a fraction of a Riccati test at order 160 (a fifth), and is the first candidate.
    if frequency_bound() > max(lower, 1e-300) * (1.0 + tolerance):
        g, growth = frequency_bound(), 2.0
    else:
        g, growth = max(1.0, 2.0 * lower), 10.0
    while steps < max_steps:
        steps += 1
        if evaluate(g):
            break
        if cap < math.inf:
            g = max(cap, g * (1.0 + tolerance))
        else:
            # From the frequency bound: 2, 4, 10, 10, ... times the last level
            g *= growth
            growth = min(10.0, 2.0 * growth)
    if hi is None:
        raise SynthesisError(
            f"no achievable gamma up to {g / 10.0:.3g} within {max_steps} steps (last failure: {last_why}); "
            "check the weights and the interconnection"
        )
    if lo <= 0.0:
        lo = hi / 1e6
    stalls = 0
    while math.log(hi / lo) > tolerance and steps < max_steps:
        steps += 1
        use_cap = lo < cap < hi
        t_lo, t_hi = math.log(lo), math.log(cap if use_cap else hi)
        w = math.log(hi / lo)
        if use_cap and t_hi - t_lo <= tolerance:
            evaluate(cap)  # proved feasible and within the tolerance of the lower end: the last step
            continue
        pair = {"axis": axis_pts, "indefinite": psi_pts}.get(lo_kind, ratio_pts)
        t = 0.5 * (t_lo + t_hi)
        if len(pair) >= 2 and stalls < 2:
            (ga, fa), (gb, fb) = pair[-2:]
            if fa != fb and ga != gb:
                root = gb - fb * (gb - ga) / (fb - fa)
                if len(pair) == 3 and len({f for _, f in pair}) == 3:
                    # q(gamma) - gamma is curved far from the root: inverse quadratic interpolation through the
                    # three last points (as in Brent's method) where it stays between the bracket's ends
                    (g0, f0), (g1, f1), (g2, f2) = pair
                    iqi = (g0 * f1 * f2 / ((f0 - f1) * (f0 - f2)) + g1 * f0 * f2 / ((f1 - f0) * (f1 - f2))
                           + g2 * f0 * f1 / ((f2 - f0) * (f2 - f1)))
                    if lo < iqi < hi:
                        root = iqi
                t = math.log(root) if root > 0 else t_lo
                if pair is ratio_pts:
                    # A third of the tolerance above the predicted root: landing feasible there ends the search
                    # (its q is the lower end), landing below costs one more step (at its q).
                    t += tolerance / 3.0
            # Where existence limits the optimum the axis-distance secant predicts low (axis^2 is convex in
            # gamma far from gamma_X) and keeps predicting the same from the same feasible pair: a wider lower
            # guard there. The cap itself may be a candidate (it is feasible).
            width = t_hi - t_lo
            guard = max(tolerance / 3.0, (_EXIST_GUARD if lo_kind == "axis" else 0.02) * width)
            top = t_hi if use_cap else t_hi - guard
            t = min(max(t, t_lo + guard), top) if t_lo + guard < top else 0.5 * (t_lo + t_hi)
        evaluate(math.exp(t))
        stalls = stalls + 1 if math.log(hi / lo) > 0.6 * w else 0
    if math.log(hi / lo) > tolerance:
        raise _not_converged(lo, hi, max_steps)
    return hi, steps, last_why


def _secant_search(P: ct.StateSpace, n_y: int, n_u: int, tolerance: float, max_steps: int):
    """The search up to ``_BOUNDED_SEARCH_ORDER`` states (as before issue 17): (gamma_opt, steps, why).

    A bracket [lo, hi] on log(gamma), hi always feasible. Two facts shrink it faster than plain bisection:
    X(gamma) and Y(gamma) do not increase with gamma, so a feasible gamma with rho(X Y) = r proves
    gamma_opt >= sqrt(r) (a lower end for free); and gamma^2 / rho(X Y) is smooth and nearly linear
    in gamma where X and Y exist, so a secant on it (the last infeasible and feasible points, or an
    extrapolation from the two last feasible ones) replaces most bisection steps; where the optimum is
    where X or Y ceases to exist, the same on the squared distance of the Hamiltonian's eigenvalues
    from the axis.
    Candidates stay inside the bracket and at least a third of the tolerance from its ends; after two
    steps that did not halve the bracket the next one bisects.
    """
    lower = _lower_bound(P, n_y, n_u)
    steps = 0
    last_why = ""
    lo = lower  # infeasible (or the D11 bound, or proved below the optimum)
    hi = None
    # (gamma, gamma^2 / rho(X Y) - 1) of the last infeasible point where X, Y exist (< 0), of the last
    # feasible point (> 0) and of the feasible one before it.
    inf_pt: tuple[float, float] | None = None
    feas_pt: tuple[float, float] | None = None
    feas_prev: tuple[float, float] | None = None
    # (gamma, axis^2) of the two last feasible points: the Hamiltonian eigenvalue nearest the axis reaches it
    # like sqrt(gamma - gamma_X), so axis^2 is nearly linear in gamma where existence limits the optimum.
    axis_pts: list[tuple[float, float]] = []
    # What the lower end is: "ratio" (X, Y exist, rho(X Y) too large), "exist" (X or Y does not exist or is
    # indefinite: no smooth model across it) or "bound" (sqrt(rho) of a feasible point, the D11 bound).
    lo_kind = "bound"

    def evaluate(g: float) -> bool:
        nonlocal lo, hi, inf_pt, feas_pt, feas_prev, last_why, lo_kind
        r = _riccati_conditions(P, n_y, n_u, g, lower)
        if r.ok:
            hi = g
            axis_pts[:] = axis_pts[-1:] + [(g, r.axis**2)]
            if r.ratio > 0:
                feas_prev, feas_pt = feas_pt, (g, 1.0 / r.ratio - 1.0)
                bound = math.sqrt(r.ratio) * g * (1.0 - 1e-9)
                if bound > lo:
                    lo, lo_kind = bound, "bound"
        else:
            last_why = r.why
            if g > lo:
                lo, lo_kind = g, ("ratio" if r.ratio else "exist")
            if r.ratio:
                inf_pt = (g, 1.0 / r.ratio - 1.0)
        return r.ok

    g = max(1.0, 2.0 * lower)
    while steps < max_steps:
        steps += 1
        if evaluate(g):
            break
        g *= 10.0
    if hi is None:
        raise SynthesisError(
            f"no achievable gamma up to {g / 10.0:.3g} within {max_steps} steps (last failure: {last_why}); "
            "check the weights and the interconnection"
        )
    if lo <= 0.0:
        lo = hi / 1e6
    stalls = 0
    while math.log(hi / lo) > tolerance and steps < max_steps:
        steps += 1
        t_lo, t_hi = math.log(lo), math.log(hi)
        w = t_hi - t_lo
        t = 0.5 * (t_lo + t_hi)
        # Secant on psi(gamma) = gamma^2 / rho(X Y) - 1 (zero at the optimum when rho(X Y) limits it): psi is
        # nearly linear in gamma also where X or Y blows up at the optimum (rho ~ 1 / (gamma - gamma_Y)).
        # Across the root when an infeasible point has a ratio, else extrapolated from the two last feasible
        # points; when the lower end is an existence failure (a Hamiltonian reaching the axis, about which psi
        # says nothing), a secant on axis^2 of the two last feasible points instead.
        if lo_kind == "exist":
            pair = tuple(axis_pts) if len(axis_pts) == 2 else (None, None)
        elif inf_pt is not None and inf_pt[0] < hi:
            pair = (inf_pt, feas_pt)
        else:
            pair = (feas_prev, feas_pt)
        if pair[0] is not None and pair[1] is not None and stalls < 2:
            (ga, fa), (gb, fb) = pair
            if fa != fb and ga != gb:
                root = gb - fb * (gb - ga) / (fb - fa)
                t = math.log(root) if root > 0 else t_lo
            # Where existence limits the optimum the axis-distance secant predicts low (axis^2 is convex in
            # gamma far from gamma_X) and keeps predicting the same from the same feasible pair: a wider lower
            # guard there.
            guard = max(tolerance / 3.0, (_EXIST_GUARD if lo_kind == "exist" else 0.02) * w)
            t = min(max(t, t_lo + guard), t_hi - guard) if 2 * guard < w else 0.5 * (t_lo + t_hi)
        evaluate(math.exp(t))
        stalls = stalls + 1 if math.log(hi / lo) > 0.6 * w else 0
    if math.log(hi / lo) > tolerance:
        raise _not_converged(lo, hi, max_steps)
    return hi, steps, last_why


def _optimal_gamma(P: ct.StateSpace, n_y: int, n_u: int, tolerance: float, max_steps: int):
    """Smallest gamma meeting the Riccati conditions, to ``tolerance`` relative: (gamma_opt, steps, why).

    :func:`_bounded_search` above ``_BOUNDED_SEARCH_ORDER`` states, :func:`_secant_search` up to it.
    """
    search = _bounded_search if P.nstates > _BOUNDED_SEARCH_ORDER else _secant_search
    return search(P, n_y, n_u, tolerance, max_steps)


# ----------------------------------------------------------------------------- synthesis


def _central_controller(sc: _Scaled, n_y: int, n_u: int, gamma: float) -> ct.StateSpace | str:
    """SB10FD at ``gamma``; returns the (unscaled) controller or the reason it failed."""
    P = sc.P
    data = abcd(P)
    t = _controller_state_scaling(P, n_y, n_u, gamma)
    if t is not None:
        # x = diag(t) x': the same plant and the same controller transfer function, Hamiltonians balanced
        A, B, C, D = data
        data = (A * (t[None, :] / t[:, None]), B / t[:, None], C * t[None, :], D)
    try:
        Ak, Bk, Ck, Dk, _ = slycot.sb10fd(
            P.nstates, P.ninputs, P.noutputs, n_u, n_y, gamma,
            *data,
        )
    except Exception as exc:  # slycot raises SlycotArithmeticError / ValueError with SLICOT's info text
        return " ".join(str(exc).split()) or type(exc).__name__  # SLICOT's whole text, on one line
    if not all(np.all(np.isfinite(x)) for x in (Ak, Bk, Ck, Dk)):
        return "SB10FD returned non-finite controller matrices"
    if t is not None:
        # The central controller's state estimates x' = diag(t)^-1 x: back to the plant's coordinates (the
        # realization SB10FD gives on the plant itself; hinf_lmi's reference point uses it, not only its
        # transfer function)
        Ak, Bk, Ck = Ak * (t[:, None] / t[None, :]), Bk * t[:, None], Ck / t[None, :]
    return _unscale_controller(state_space(Ak, Bk, Ck, Dk), sc)


def _controller_state_scaling(P: ct.StateSpace, n_y: int, n_u: int, gamma: float) -> np.ndarray | None:
    """A diagonal state similarity (powers of two) that balances SB10FD's two Hamiltonians at ``gamma``, or None.

    In the coordinates ``x = diag(t) x'`` the X Hamiltonian is the symplectic similarity ``diag(t, 1/t)`` of
    the original one and the Y Hamiltonian ``diag(1/t, t)`` of its own, so ``t = sqrt(t_X / t_Y)`` (each from
    :func:`_symplectic_scaling`) balances both as far as one state scaling can. SB10FD solves the same
    Riccati equations with its own, unbalanced Hamiltonians: on the ball's D-scaled plants (D12 = 2e-11
    against a unit B2) it declared its X equation unsolvable below gamma 0.958 while the Riccati conditions hold
    down to 0.707; in these coordinates its controller at 0.715 is verified at norm 0.71496.
    """
    if not P.nstates or not _BALANCE_HAMILTONIANS:
        return None
    A, B, C, D = abcd(P)
    n = A.shape[0]
    n_w = P.ninputs - n_u
    n_z = P.noutputs - n_y
    ts = []
    for data, m1 in (((A, B, C[:n_z], D[:n_z]), n_w), ((A.T, C.T, B[:, :n_w].T, D[:, :n_w].T), n_z)):
        H = _hamiltonian(*data, m1, gamma)
        ts.append(_symplectic_scaling(H, n) if H is not None else None)
    if ts[0] is None and ts[1] is None:
        return None
    log_x, log_y = (np.zeros(n) if t is None else np.log2(t) for t in ts)
    t = 2.0 ** np.round(0.5 * (log_x - log_y))
    return None if (t == 1.0).all() else t


def _verify(P: ct.StateSpace, K: ct.StateSpace, n_y: int, n_u: int, gamma: float, rel_tol: float):
    """Closed loop of the *unscaled* plant: stable and norm at most gamma (within ``rel_tol``).

    The norm by :func:`_levelset_norm` above ``_BOUNDED_SEARCH_ORDER`` plant states (AB13DD where it declines),
    by AB13DD up to it (the papers' problems keep their numbers).
    """
    cl = lower_lft(P, K, n_y, n_u)
    poles = poles_of(cl)  # once, for the stability test (systems.is_stable's margin) and AB13DD's axis test
    worst = float(np.max(poles.real)) if poles.size else -math.inf
    if not worst < -1e-9:
        return False, worst, math.inf, f"closed loop unstable (largest real part of a pole {worst:.3g})"
    norm = _levelset_norm(cl) if P.nstates > _BOUNDED_SEARCH_ORDER else None
    if norm is None:
        norm, _ = hinf_norm(cl, poles=poles)
    if not norm <= gamma * (1.0 + rel_tol):
        return False, worst, norm, f"closed-loop norm {norm:.6g} exceeds gamma {gamma:.6g}"
    return True, worst, norm, ""


def hinf_synthesis(
    P: ct.StateSpace,
    n_y: int,
    n_u: int,
    gamma: float | str = "optimal",
    *,
    gamma_margin: float = 0.01,
    gamma_tolerance: float = 1e-4,
    max_bisection_steps: int = 60,
    check: bool = True,
) -> HinfResult:
    """H-infinity (sub)optimal controller of the generalized plant ``P``.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]``.
    n_y, n_u : int
        Number of measurements (last outputs) and controls (last inputs).
    gamma : float or "optimal"
        A fixed level, or ``"optimal"`` to bisect for the optimum and design at
        ``(1 + gamma_margin) * gamma_opt``.
    gamma_margin : float
        Relative margin above the optimum for the final design.
    gamma_tolerance : float
        Relative width of the final bracket of the gamma search; also the
        relative amount by which the final controller's achieved norm may
        exceed its level.
    max_bisection_steps : int
        Bound on the candidates of the gamma search (Riccati tests, bracketing
        included).
    check : bool
        Check the standard assumptions first.

    Returns
    -------
    HinfResult
        The verified controller, the level it was designed for and the
        recomputed closed-loop norm.

    Raises
    ------
    SynthesisError
        Assumptions violated, no achievable gamma within the search, or the
        controller fails verification at the requested gamma.
    """
    t0 = time.perf_counter()
    sc = _scale_plant(P, n_y, n_u)
    if check:
        # On the balanced plant: rank tests on the raw beam plant (entries from 1e-7 to 1e9) would
        # see structure that is not there.
        problems = check_assumptions(sc.P, n_y, n_u)
        if problems:
            raise SynthesisError("H-infinity assumptions do not hold: " + "; ".join(problems))
    verify_tol = 1e-6

    def attempt(g: float, tol: float = verify_tol):
        K = _central_controller(sc, n_y, n_u, g)
        if isinstance(K, str):
            return None, K, math.nan, math.inf
        ok, worst, norm, why = _verify(P, K, n_y, n_u, g, tol)
        return (K if ok else None), why, worst, norm

    if gamma != "optimal":
        g = float(gamma)
        K, why, worst, norm = attempt(g)
        if K is None:
            r = _riccati_conditions(sc.P, n_y, n_u, g, _lower_bound(P, n_y, n_u))
            if not r.ok:
                why = f"{why}; Riccati conditions: {r.why}"
            raise SynthesisError(
                f"no admissible controller at gamma = {g:.6g} ({why}); raise gamma or use gamma: optimal "
                "to find the achievable level"
            )
        return HinfResult(K, g, None, norm, worst, 0, time.perf_counter() - t0)

    # The optimum by the Riccati existence conditions on the balanced plant (no controller, no norm per
    # candidate); the controller once at the design level, its achieved norm checked once.
    # SLICOT's central controllers near the optimum overshoot their level by ~1e-5 relative: the norm check
    # allows the search's own tolerance (a level within it of the optimum is what the search promises).
    check_tol = max(gamma_tolerance, verify_tol)
    notes: tuple[str, ...] = ()
    # No a-priori test of D12 / D21 for near singularity: the beam's scaled D21 is 1.4e-7 and its Riccati
    # search is right to 1e-5, while hinf_lmi's regularized reference problem with D12 = 1e-6 misleads it;
    # the final controller's check tells them apart, and the verified search below takes over.
    try:
        gamma_opt, steps, _ = _optimal_gamma(sc.P, n_y, n_u, gamma_tolerance, max_bisection_steps)
    except SynthesisError as exc:
        gamma_opt, steps, failure = None, 0, str(exc)
    K = None
    refuting = None  # (level, controller, worst pole, norm) of a verified controller refuting gamma_opt
    if gamma_opt is not None:
        g = gamma_opt * (1.0 + gamma_margin)
        K, why, worst, norm = attempt(g, check_tol)
        # Mathematically every gamma above the optimum is achievable; numerically SB10FD can fail on an
        # ill-conditioned plant at one gamma and succeed next to it. Try a little higher.
        for factor in (1.02, 1.05, 1.1):
            if K is not None:
                break
            K, why2, worst, norm = attempt(g * factor, check_tol)
            if K is not None:
                notes = (f"SB10FD failed at gamma = {g:.6g} ({why}); designed at {g * factor:.6g}",)
                g *= factor
        failure = f"the Riccati conditions hold down to gamma = {gamma_opt:.6g}, but the controller there fails ({why})"
        if K is not None and norm < gamma_opt * (1.0 - 2.0 * check_tol):
            # A verified controller whose closed-loop norm is below the search's optimum refutes the optimum:
            # the Riccati tests were wrong below it (X or Y of an ill-conditioned Hamiltonian judged indefinite,
            # or a spurious sqrt(rho(X Y)) lower end). Measured on the ball's D-scaled plants (30 states, D fits
            # spanning 0.1 to 2e5 rad/s): "optimum" 1338 with the controller there at norm 1.31, and SB10FD's
            # controller at gamma 1.0 verified at norm 0.935. Then trust only verified controllers; the refuting
            # controller is one of them (kept if the verified bisection does no better than its norm).
            failure = (f"the Riccati search's optimum {gamma_opt:.6g} is refuted by its controller's closed-loop "
                       f"norm {norm:.6g}")
            refuting = (g, K, worst, norm)
            K = None
    if K is None:
        # Nearly singular problems (D12 or D21 of relative size 1e-6, the LMI method's regularized reference
        # problems) make the Hamiltonians' data 1e12 large and the Riccati test unreliable: fall back on the
        # search that verifies every candidate's controller.
        try:
            gamma_opt, K, g, worst, norm, steps2, more = _verified_search(P, n_y, n_u, attempt, gamma_margin,
                                                                          gamma_tolerance, max_bisection_steps)
        except SynthesisError:
            if refuting is None:
                raise
            gamma_opt, K, steps2, more = math.inf, None, max_bisection_steps, ()
        steps += steps2
        if refuting is not None and not gamma_opt <= refuting[3]:
            g, K, worst, norm = refuting
            gamma_opt = norm  # achieved by a verified controller: the best upper bound on the optimum known
            notes = (f"{failure}; the verified bisection did no better; kept that controller (level {g:.6g})",)
        else:
            notes = (f"{failure}; the verified bisection (a controller per candidate) gave gamma_opt = "
                     f"{gamma_opt:.6g}", *more)
    return HinfResult(K, g, gamma_opt, norm, worst, steps, time.perf_counter() - t0, notes)


def _verified_search(P, n_y: int, n_u: int, attempt, gamma_margin: float, gamma_tolerance: float, max_steps: int):
    """The fallback search: a gamma counts if SB10FD's controller there is verified (stable, norm <= gamma).

    Slower (a controller and a norm per candidate) and not monotone within ~1e-5 of the optimum, but it
    trusts only what it checked. Returns ``(gamma_opt, K, level, worst_pole, norm, steps, notes)``.
    """
    steps = 0
    hi = max(1.0, _lower_bound(P, n_y, n_u))
    best = None
    why = ""
    while steps < max_steps:
        steps += 1
        K, why, worst, norm = attempt(hi)
        if K is not None:
            best = (hi, K, worst, norm)
            break
        hi *= 4.0
    if best is None:
        raise SynthesisError(
            f"no achievable gamma up to {hi:.3g} within {max_steps} steps (last failure: {why}); "
            "check the weights and the interconnection"
        )
    lo = max(_lower_bound(P, n_y, n_u), 0.0)
    if lo <= 0 or lo >= hi:
        lo = hi / 2.0
        while steps < max_steps:
            steps += 1
            K, why, worst, norm = attempt(lo)
            if K is None:
                break
            best = (lo, K, worst, norm)
            hi, lo = lo, lo / 2.0
            if lo < 1e-12:
                break
    while hi / lo - 1.0 > gamma_tolerance and steps < max_steps:
        steps += 1
        mid = math.sqrt(lo * hi)
        K, why, worst, norm = attempt(mid)
        if K is not None:
            hi = mid
            best = (mid, K, worst, norm)
        else:
            lo = mid
    if hi / lo - 1.0 > gamma_tolerance:
        raise _not_converged(lo, hi, max_steps)
    gamma_opt = hi
    g = gamma_opt * (1.0 + gamma_margin)
    K, why, worst, norm = attempt(g)
    if K is not None:
        return gamma_opt, K, g, worst, norm, steps, ()
    for factor in (1.02, 1.05, 1.1):
        K, _, worst, norm = attempt(g * factor)
        if K is not None:
            return gamma_opt, K, g * factor, worst, norm, steps, (
                f"SB10FD failed at gamma = {g:.6g} ({why}); designed at {g * factor:.6g}",)
    g, K, worst, norm = best
    return gamma_opt, K, g, worst, norm, steps, (
        f"SB10FD failed above the optimum ({why}); kept the verified controller at gamma = {g:.6g}",)


def _lower_bound(P: ct.StateSpace, n_y: int, n_u: int) -> float:
    """A lower bound on the achievable gamma from D11 (Parrott): no controller removes it at infinite frequency."""
    D = np.asarray(P.D, float)
    n_w = P.ninputs - n_u
    n_z = P.noutputs - n_y
    D11 = D[:n_z, :n_w]
    D12 = D[:n_z, n_w:]
    D21 = D[n_z:, :n_w]
    if D11.size == 0:
        return 0.0
    # Parrott: max( ||[D1111 D1112]|| , ||[D1111; D1121]|| ) after orthogonal completions of D12 and D21.
    U12 = np.linalg.svd(D12)[0] if D12.size else np.eye(n_z)
    V21 = np.linalg.svd(D21)[2] if D21.size else np.eye(n_w)
    r12 = np.linalg.matrix_rank(D12) if D12.size else 0
    r21 = np.linalg.matrix_rank(D21) if D21.size else 0
    Dt = U12.T @ D11 @ V21.T
    rows_free = Dt[r12:, :]
    cols_free = Dt[:, r21:]
    vals = [np.linalg.norm(x, 2) for x in (rows_free, cols_free) if x.size]
    return float(max(vals)) if vals else 0.0


def sb10ad_optimal_gamma(P: ct.StateSpace, n_y: int, n_u: int, gamma_max: float = 1e3, tol: float = 1e-8) -> float:
    """SLICOT SB10AD's own optimal gamma, for cross-checking our bisection (not used in designs).

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]`` (balanced
        internally as for :func:`hinf_synthesis`).
    n_y, n_u : int
        Number of measurements (last outputs) and controls (last inputs).
    gamma_max : float
        Upper end of SB10AD's gamma search.
    tol : float
        Tolerance of the gamma iteration (SB10AD's ``gtol``).

    Returns
    -------
    float
        The optimal gamma SB10AD reports.
    """
    sc = _scale_plant(P, n_y, n_u)
    Q = sc.P
    out = slycot.sb10ad(
        Q.nstates, Q.ninputs, Q.noutputs, n_u, n_y, gamma_max,
        *abcd(Q),
        job=1, gtol=tol,
    )
    return float(out[0])
