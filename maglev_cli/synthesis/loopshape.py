"""H-infinity loop shaping: McFarlane-Glover (one DOF) and Hoyle-Limebeer (two DOF).

One degree of freedom (stage paper eqs. (1)-(6); Skogestad & Postlethwaite,
*Multivariable Feedback Control*, 2nd ed., section 9.4.1-9.4.2): the shaped
plant ``Gs = W2 G W1 = (A, B, C, D)`` has the normalized left coprime
factorization ``Gs = M~^-1 N~`` built from the filter Riccati equation
(GFARE) solution Z; with the control Riccati (GCARE) solution X,

    gamma_min = 1 / epsilon_max = sqrt(1 + rho(X Z)),

and the central controller of eq. (5) at ``gamma > gamma_min`` guarantees
``||[K; I] (I - Gs K)^-1 M~^-1||_inf <= gamma``. Eq. (5) and the paper's
eq. (3) use *positive* feedback, ``u = K y``. This project's controllers
map the error ``e = r - y`` to u (negative feedback), so every controller
returned here is ``-K`` of the formula: ``u = K e``. The closed-loop
objective is unchanged, since ``[K; I] (I - Gs K)^-1 = [-K'; I] (I + Gs K')^-1``
for ``K' = -K`` and the sign of a block row does not change a norm.

Two degrees of freedom (eqs. (7)-(13); Skogestad & Postlethwaite section
9.4.3): the generalized plant of eq. (11), built from the same
normalized coprime factors and the reference model ``Mo``, is solved with our
Riccati H-infinity synthesis (:func:`~maglev_cli.synthesis.hinf.hinf_synthesis`,
own gamma bisection). Its controller ``[K1, K2]`` maps ``[beta; y_s]`` to
``u_s`` with positive feedback in K2 (as eq. (8)'s ``(I - Gs K2)^-1``). The
prefilter scaling ``Wi`` of eq. (13) makes the DC gain from r to the
(weighted) output equal ``Mo(0)``, and the final controller takes ``[r; y]``:
``u = W1 [K1 Wi, K2 W2] [r; y]``, which is what
``simulate_loop(G, K, reference=..., two_dof=True)`` runs.

Imaginary-axis poles. The normalized-coprime-factor Riccati equations have
stabilizing solutions for any stabilizable and detectable shaped plant, so
integrators in the weights (Skogestad & Postlethwaite's Example 9.3 uses
W1 = (s + 2)/s) and plants with poles on the imaginary axis (k/s) are
accepted, in one and two degrees of freedom: ``gamma_min`` of G = 1/s is
sqrt(2) (X = Z = 1). Only a *hidden* marginal or unstable mode is refused
(a weight zero cancelling such a plant pole: no controller can stabilize it).
The closed-loop checks keep the integrator: the loop of G and ``K = W1 Ks W2``
(whose W1 part then has a pole at s = 0) must have every pole in the open left
half plane, and eq. (13) takes its DC gain from that stable loop, so no finite
``Gs(0)`` is needed. The other design methods keep refusing such weights (the
H-infinity problem's P12/P21 then have imaginary-axis zeros) and suggest the
shift the stage paper uses, s + 0.001 (eq. 21).

Reduction (:func:`maglev_cli.post.loopshape_reduction.reduce_loop_shaping`, in
``post/``, after synthesis in the flow): the shaped-plant controller (``Ks``
or ``[K1 K2]``) is reduced and the weights re-attached, as section 4 of the
paper counts its controllers (16 and 26 states are the orders of Ks and
[K1 K2] for its 16-state shaped plant).

Why not a library: python-control has no loop-shaping synthesis, and
SLICOT's SB10ID/SB10KD (McFarlane-Glover) are not wrapped by slycot; the
2-DOF problem is a standard H-infinity problem once the plant of eq. (11) is
built, so it reuses our verified synthesis. The Riccati equations are solved
with scipy (Schur method) and their residuals checked.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla
import slycot

from maglev_cli.errors import ModelError, SynthesisError
from maglev_cli.systems import (abcd, frequency_response, hinf_norm, is_discrete, is_stable, lower_lft, max_real_pole,
    negative_feedback, state_space, static_gain)
from maglev_cli.synthesis.hinf import hinf_synthesis

#: a pole with |Re p| <= AXIS_TOL * max(1, |p|) counts as lying on the imaginary axis
AXIS_TOL = 1e-9
#: relative Riccati residual above which a solution is rejected
RICCATI_TOL = 1e-8


@dataclass(frozen=True)
class LoopShapingResult:
    """A one-degree-of-freedom (McFarlane-Glover) loop-shaping design.

    Attributes
    ----------
    controller : control.StateSpace
        ``K = W1 Ks W2`` with ``u = K e``, ``e = r - y`` (negative feedback).
    shaped_controller : control.StateSpace
        ``Ks`` for the shaped plant, same convention (``u_s = Ks e_s``).
    shaped_plant : control.StateSpace
        ``Gs = W2 G W1`` (minimal, state-balanced realization).
    plant, W1, W2 : control.StateSpace
        The plant and the weights as used (SISO weights expanded to the diagonal).
    gamma_min, epsilon_max : float
        Optimal level ``sqrt(1 + rho(X Z))`` and the stability margin ``1 / gamma_min``.
    gamma : float
        Level of the central controller (``gamma_factor * gamma_min``).
    closed_loop_norm : float
        ``||[Ks; I] (I + Gs Ks)^-1 M~^-1||_inf`` recomputed (AB13DD); at most gamma.
    closed_loop_max_real_pole : float
        Largest real part of the poles of the loop of G and K (negative: stable).
    time_s : float
    """

    controller: ct.StateSpace
    shaped_controller: ct.StateSpace
    shaped_plant: ct.StateSpace
    plant: ct.StateSpace
    W1: ct.StateSpace
    W2: ct.StateSpace
    gamma_min: float
    epsilon_max: float
    gamma: float
    closed_loop_norm: float
    closed_loop_max_real_pole: float
    time_s: float = 0.0


@dataclass(frozen=True)
class TwoDofLoopShapingResult:
    """A two-degree-of-freedom (Hoyle-Limebeer) loop-shaping design.

    Attributes
    ----------
    controller : control.StateSpace
        ``K = W1 [K1 Wi, K2 W2]``, inputs ``[r; y]`` (named ``r[i]``, ``y[i]``),
        ``u = K [r; y]`` with the feedback sign inside K (positive-feedback K2).
    shaped_controller : control.StateSpace
        The H-infinity controller ``[K1 K2]`` of eq. (12), inputs ``[beta; y_s]``.
    K1, K2 : control.StateSpace
        Its prefilter (input beta, before Wi) and feedback parts:
        ``u_s = K1 beta + K2 y_s`` (positive feedback).
    Wi : ndarray
        Prefilter scaling of eq. (13).
    plant, W1, W2 : control.StateSpace
        The plant and the weights as used.
    shaped_plant, reference_model : control.StateSpace
        ``Gs = W2 G W1`` and ``Mo`` (p x p).
    rho : float
    gamma, gamma_optimal : float
        Design level and the optimum of the bisection.
    gamma_min, epsilon_max : float
        One-DOF values of the shaped plant, for reference.
    closed_loop_norm : float
        ``||F_l(P, [K1 K2])||_inf`` of eq. (12), recomputed; at most gamma.
    model_matching_error : float
        ``||(I - Gs K2)^-1 Gs K1 - Mo||_inf``; eq. (8) bounds it by ``gamma / rho^2``.
    closed_loop_max_real_pole : float
        Of the loop of G and the final controller.
    time_s : float
    """

    controller: ct.StateSpace
    shaped_controller: ct.StateSpace
    K1: ct.StateSpace
    K2: ct.StateSpace
    Wi: np.ndarray
    plant: ct.StateSpace
    W1: ct.StateSpace
    W2: ct.StateSpace
    shaped_plant: ct.StateSpace
    reference_model: ct.StateSpace
    rho: float
    gamma: float
    gamma_optimal: float
    gamma_min: float
    epsilon_max: float
    closed_loop_norm: float
    model_matching_error: float
    closed_loop_max_real_pole: float
    time_s: float = 0.0


# ----------------------------------------------------------------------------- systems and weights


def _as_ss(W, n: int, label: str) -> ct.StateSpace:
    """Weight ``W`` as an n x n StateSpace: None is I, a scalar or SISO system is repeated on the diagonal."""
    if W is None:
        return static_gain(np.eye(n))
    if isinstance(W, (numbers.Real, np.ndarray, list, tuple)):
        D = np.atleast_2d(np.asarray(W, dtype=float))
        if D.size == 1:
            D = D.item() * np.eye(n)
        if D.shape != (n, n):
            raise ModelError(f"{label} must be {n}x{n} (or a scalar), got {D.shape[0]}x{D.shape[1]}")
        return static_gain(D)
    if isinstance(W, ct.TransferFunction):
        W = ct.ss(W)
    if not isinstance(W, ct.StateSpace):
        raise ModelError(f"{label} must be a number, a matrix or a control system, got {type(W).__name__}")
    if is_discrete(W):
        raise ModelError(f"{label} must be continuous-time")
    if (W.noutputs, W.ninputs) == (1, 1) and n > 1:
        W = ct.append(*([W] * n))  # the same SISO weight on every channel
    if (W.noutputs, W.ninputs) != (n, n):
        raise ModelError(f"{label} must be {n}x{n} (or SISO), got {W.noutputs}x{W.ninputs}")
    return state_space(*abcd(W))


def _fmt(values) -> str:
    return ", ".join(f"{complex(v).real:.3g}{complex(v).imag:+.3g}j" for v in list(values)[:4])


def _uncontrollable(A: np.ndarray, B: np.ndarray, lam: complex) -> bool:
    """PBH test of one eigenvalue: rank [lam I - A, B] < n."""
    n = A.shape[0]
    sv = np.linalg.svd(np.hstack([lam * np.eye(n) - A, B]), compute_uv=False)
    return sv[-1] <= 1e-10 * max(sv[0], 1.0)


def _balance(sys: ct.StateSpace) -> ct.StateSpace:
    """Diagonal state similarity (SLICOT TB01ID): same transfer function, entries of similar size."""
    A, B, C, D = abcd(sys)
    n = A.shape[0]
    if n == 0:
        return sys
    _, A, B, C, _ = slycot.tb01id(n, B.shape[1], C.shape[0], 0.0, A.copy(), B.copy(), C.copy(), job="A")
    return state_space(A, B, C, D)


def shaped_plant(G: ct.StateSpace, W1=None, W2=None) -> tuple[ct.StateSpace, ct.StateSpace, ct.StateSpace]:
    """``Gs = W2 G W1`` after the checks loop shaping needs; returns ``(Gs, W1, W2)`` as StateSpace.

    Parameters
    ----------
    G : control.StateSpace
        The plant, continuous time.
    W1 : control system, float, array_like or None
        Input (pre-) weight, ``G.ninputs`` square: None is I, a scalar or SISO
        system is repeated on the diagonal.
    W2 : control system, float, array_like or None
        Output (post-) weight, ``G.noutputs`` square, same conventions.

    Returns
    -------
    Gs : control.StateSpace
        The balanced minimal realization of ``W2 G W1``.
    W1, W2 : control.StateSpace
        The weights as StateSpace systems.

    Raises
    ------
    SynthesisError
        The cascade hides an unstable or marginal mode (a weight zero cancelling
        a plant pole, or a plant zero an unstable weight pole). Poles on the
        imaginary axis themselves (integrators in W1, a plant k/s) are accepted.
    ModelError
        Dimensions that do not match, a discrete system.
    """
    if not isinstance(G, ct.StateSpace) or is_discrete(G):
        raise ModelError("the plant G must be a continuous-time StateSpace")
    W1 = _as_ss(W1, G.ninputs, "W1")
    W2 = _as_ss(W2, G.noutputs, "W2")
    Gs = _balance(state_space(*abcd(ct.series(W1, G, W2))))
    A, B, C, _ = abcd(Gs)
    for lam in np.linalg.eigvals(A) if A.size else []:
        if lam.real >= -AXIS_TOL * max(1.0, abs(lam)) and (
            _uncontrollable(A, B, lam) or _uncontrollable(A.T, C.T, lam)
        ):
            kind = "marginal" if abs(lam.real) <= AXIS_TOL * max(1.0, abs(lam)) else "unstable"
            raise SynthesisError(
                f"the shaped plant W2 G W1 hides the {kind} mode {_fmt([lam])} (a weight zero cancels an unstable "
                "plant pole, a plant zero an unstable weight pole, or a weight integrator sits on an input direction "
                "the plant does not see, as the stage's over-actuated twist): change W1 or W2 so that nothing "
                "unstable cancels (for an integrator: move its pole into the left half plane, e.g. s + 0.001, eq. (21))"
            )
    return _minimal(Gs), W1, W2


def _minimal(sys: ct.StateSpace) -> ct.StateSpace:
    """Remove uncontrollable and unobservable states (SLICOT TB01PD), then re-balance.

    A stable hidden mode of the cascade (e.g. a W1 state on an input direction the plant does not see) is
    harmless in theory, but near the imaginary axis (W1's pole at -1e-4) it puts a Hamiltonian eigenvalue
    pair at +-1e-4 and spoils the Riccati solutions; the frequency response is checked to be unchanged.
    """
    A, B, C, D = abcd(sys)
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    if n == 0:
        return sys
    Bw = np.zeros((n, max(m, p)))
    Bw[:, :m] = B
    Cw = np.zeros((max(1, m, p), n))
    Cw[:p] = C
    Ar, Br, Cr, nr = slycot.tb01pd(n, m, p, A.copy(), Bw, Cw, job="M", equil="S", tol=1e-12)
    if nr == n:
        return sys
    red = _balance(state_space(Ar[:nr, :nr], Br[:nr, :m], Cr[:p, :nr], D))
    poles = np.abs(np.linalg.eigvals(A))
    lo, hi = max(np.min(poles[poles > 0], initial=1.0), 1e-6), max(np.max(poles, initial=1.0), 1.0)
    omega = np.logspace(np.log10(lo) - 2, np.log10(hi) + 2, 200)
    H_full, H_red = frequency_response(sys, omega), frequency_response(red, omega)
    err = np.max(np.abs(H_full - H_red)) / max(np.max(np.abs(H_full)), 1e-300)
    if not err < 1e-6:
        raise SynthesisError(f"the minimal realization of the shaped plant changed its frequency response ({err:.2e})")
    return red


# ----------------------------------------------------------------------------- normalized coprime factors


@dataclass(frozen=True)
class _NCF:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    X: np.ndarray  # GCARE
    Z: np.ndarray  # GFARE
    S: np.ndarray  # I + D^T D
    R_half: np.ndarray  # (I + D D^T)^(1/2)


def _care(A, B, Q, Rm, N, label: str) -> np.ndarray:
    """Stabilizing solution of ``A^T X + X A - (X B + N) Rm^-1 (B^T X + N^T) + Q = 0``, residual checked."""
    try:
        X = sla.solve_continuous_are(A, B, Q, Rm, s=N)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SynthesisError(
            f"the {label} Riccati equation of the normalized coprime factorization has no stabilizing solution "
            f"({exc}): the shaped plant must be stabilizable and detectable"
        ) from exc
    X = 0.5 * (X + X.T)
    G = X @ B + N
    res = A.T @ X + X @ A - G @ np.linalg.solve(Rm, G.T) + Q
    scale = max(np.linalg.norm(A.T @ X, 1) * 2, np.linalg.norm(Q, 1), np.linalg.norm(G @ np.linalg.solve(Rm, G.T), 1), 1e-300)
    Acl = A - B @ np.linalg.solve(Rm, G.T)
    if not np.all(np.isfinite(X)) or np.linalg.norm(res, 1) > RICCATI_TOL * scale:
        raise SynthesisError(
            f"the {label} Riccati solution is inaccurate (relative residual {np.linalg.norm(res, 1) / scale:.2e}): "
            "rescale the plant or the weights"
        )
    if Acl.size and np.max(np.linalg.eigvals(Acl).real) >= 0:
        raise SynthesisError(f"the {label} Riccati solution is not stabilizing: the shaped plant is not stabilizable/detectable")
    return X


def _ncf(Gs: ct.StateSpace) -> _NCF:
    A, B, C, D = abcd(Gs)
    p, m = D.shape
    S = np.eye(m) + D.T @ D
    R = np.eye(p) + D @ D.T
    # GCARE: (A - B S^-1 D^T C)^T X + X (A - B S^-1 D^T C) - X B S^-1 B^T X + C^T R^-1 C = 0,
    # i.e. the LQR equation with cost |C x + D u|^2 + |u|^2 (weights C^T C, C^T D, S).
    X = _care(A, B, C.T @ C, S, C.T @ D, "control (GCARE)")
    # GFARE: (A - B S^-1 D^T C) Z + Z (...)^T - Z C^T R^-1 C Z + B S^-1 B^T = 0, the dual with B D^T.
    Z = _care(A.T, C.T, B @ B.T, R, B @ D.T, "filter (GFARE)")
    w, V = np.linalg.eigh(R)
    R_half = (V * np.sqrt(w)) @ V.T
    return _NCF(A, B, C, D, X, Z, S, R_half)


def _gamma_min(ncf: _NCF) -> float:
    if ncf.A.shape[0] == 0:
        return 1.0
    eig = np.linalg.eigvals(ncf.X @ ncf.Z)  # real and >= 0: X, Z are positive semidefinite
    return math.sqrt(1.0 + max(float(np.max(eig.real)), 0.0))


def ncf_gamma_min(Gs: ct.StateSpace) -> tuple[float, float]:
    """Optimal robust-stabilization level of a shaped plant for normalized coprime factor uncertainty.

    ``gamma_min = sqrt(1 + rho(X Z))`` with X, Z the stabilizing solutions of the
    GCARE and GFARE of ``Gs = (A, B, C, D)`` (general D: ``S = I + D^T D``,
    ``R = I + D D^T``; Skogestad & Postlethwaite eqs. (9.66)-(9.67)).

    Parameters
    ----------
    Gs : control.StateSpace
        Continuous-time, stabilizable and detectable.

    Returns
    -------
    gamma_min : float
    epsilon_max : float
        ``1 / gamma_min``, the largest coprime-factor perturbation any controller tolerates.

    Raises
    ------
    SynthesisError
        If a Riccati equation has no (accurate) stabilizing solution.
    """
    g = _gamma_min(_ncf(_balance(state_space(*abcd(Gs)))))
    return g, 1.0 / g


def _ncf_plant(ncf: _NCF) -> ct.StateSpace:
    """Generalized plant of the NCF problem: inputs ``[phi; u]``, outputs ``[u; y; y]``.

    ``y = M~^-1 phi + Gs u`` with ``M~^-1 = (A, (B D^T + Z C^T) R^-1/2, C, R^1/2)``; its lower LFT with a
    positive-feedback K is ``[K; I] (I - Gs K)^-1 M~^-1``.
    """
    A, B, C, D = ncf.A, ncf.B, ncf.C, ncf.D
    p, m = D.shape
    Bphi = (B @ D.T + ncf.Z @ C.T) @ np.linalg.inv(ncf.R_half)
    Bp = np.hstack([Bphi, B])
    Cp = np.vstack([np.zeros((m, A.shape[0])), C, C])
    Dp = np.block([[np.zeros((m, p)), np.eye(m)], [ncf.R_half, D], [ncf.R_half, D]])
    return state_space(A, Bp, Cp, Dp)


def _central_controller(ncf: _NCF, gamma: float) -> ct.StateSpace:
    """Eq. (5) (Skogestad & Postlethwaite eq. (9.68)): the positive-feedback central controller."""
    A, B, C, D, X, Z = ncf.A, ncf.B, ncf.C, ncf.D, ncf.X, ncf.Z
    g2 = gamma * gamma
    F = -np.linalg.solve(ncf.S, D.T @ C + B.T @ X)  # F = -S^-1 (D^T C + B^T X)
    L = (1.0 - g2) * np.eye(A.shape[0]) + X @ Z  # L = (1 - gamma^2) I + X Z
    Bk = g2 * np.linalg.solve(L.T, Z @ C.T)  # gamma^2 (L^T)^-1 Z C^T
    Ak = A + B @ F + Bk @ (C + D @ F)
    return state_space(Ak, Bk, B.T @ X, -D.T)


def _negate_output(K: ct.StateSpace) -> ct.StateSpace:
    A, B, C, D = abcd(K)
    return state_space(A, B, -C, -D)


# ----------------------------------------------------------------------------- one DOF


def loop_shaping_1dof(G: ct.StateSpace, W1=None, W2=None, *, gamma_factor: float = 1.1) -> LoopShapingResult:
    """McFarlane-Glover loop-shaping controller ``K = W1 Ks W2`` (negative feedback, ``u = K (r - y)``).

    Parameters
    ----------
    G : control.StateSpace
        Plant (p outputs, m inputs), continuous time.
    W1, W2 : control.StateSpace, number, matrix or None
        Pre- (m x m) and post-compensator (p x p); a SISO weight is used on every channel, None is I.
    gamma_factor : float
        The central controller is built at ``gamma = gamma_factor * gamma_min`` (> 1).

    Returns
    -------
    LoopShapingResult

    Raises
    ------
    SynthesisError
        Hidden unstable or marginal modes in the shaped plant, Riccati failure, or a controller that fails
        the closed-loop checks (the loop with the plant, integrators of the weights kept).
    """
    t0 = time.perf_counter()
    if not gamma_factor > 1.0:
        raise SynthesisError(f"gamma_factor must exceed 1 (the central controller needs gamma > gamma_min), got {gamma_factor}")
    Gs, W1s, W2s = shaped_plant(G, W1, W2)
    ncf = _ncf(Gs)
    gmin = _gamma_min(ncf)
    gamma = gamma_factor * gmin
    Kpos = _central_controller(ncf, gamma)
    cl = lower_lft(_ncf_plant(ncf), Kpos, Gs.noutputs, Gs.ninputs)
    if not is_stable(cl):
        raise SynthesisError(
            f"the central loop-shaping controller does not stabilize the shaped plant (pole at Re = "
            f"{max_real_pole(cl):.3g}); the Riccati solutions are inaccurate: rescale the weights"
        )
    norm, _ = hinf_norm(cl)
    if not norm <= gamma * (1.0 + 1e-6):
        raise SynthesisError(f"achieved ||[K; I](I - Gs K)^-1 M~^-1|| = {norm:.6g} exceeds gamma = {gamma:.6g}")
    Ks = _negate_output(Kpos)  # our convention: u_s = Ks e_s
    K = state_space(*abcd(ct.series(W2s, Ks, W1s)))
    loop = state_space(*negative_feedback(G, K))
    worst = max_real_pole(loop)
    if not is_stable(loop):
        raise SynthesisError(f"K = W1 Ks W2 does not stabilize the plant (closed-loop pole at Re = {worst:.3g})")
    return LoopShapingResult(K, Ks, Gs, G, W1s, W2s, gmin, 1.0 / gmin, gamma, norm, worst, time.perf_counter() - t0)


# ----------------------------------------------------------------------------- two DOF


def _two_dof_plant(ncf: _NCF, Mo: ct.StateSpace, rho: float) -> ct.StateSpace:
    """Eq. (11) (Skogestad & Postlethwaite eq. (9.88)): inputs ``[r; phi; u_s]``, outputs ``[u_s; y; e; beta; y]``.

    ``e = rho (y - rho Mo r)``, ``beta = rho r``, ``y = M~s^-1 phi + Gs u_s``. (The paper prints ``C_s`` where
    ``rho C_s`` belongs in the e row; the row must be rho times the y row plus the model term.)
    """
    As, Bs, Cs, Ds = ncf.A, ncf.B, ncf.C, ncf.D
    Ao, Bo, Co, Do = abcd(Mo)
    ns, no = As.shape[0], Ao.shape[0]
    p, m = Ds.shape
    Rh = ncf.R_half
    Bphi = (Bs @ Ds.T + ncf.Z @ Cs.T) @ np.linalg.inv(Rh)
    Zr = np.zeros
    A = sla.block_diag(As, Ao)
    B1 = np.block([[Zr((ns, p)), Bphi], [Bo, Zr((no, p))]])
    B2 = np.vstack([Bs, Zr((no, m))])
    C1 = np.block([[Zr((m, ns)), Zr((m, no))], [Cs, Zr((p, no))], [rho * Cs, -rho**2 * Co]])
    C2 = np.block([[Zr((p, ns)), Zr((p, no))], [Cs, Zr((p, no))]])
    D11 = np.block([[Zr((m, 2 * p))], [Zr((p, p)), Rh], [-rho**2 * Do, rho * Rh]])
    D12 = np.vstack([np.eye(m), Ds, rho * Ds])
    D21 = np.block([[rho * np.eye(p), Zr((p, p))], [Zr((p, p)), Rh]])
    D22 = np.vstack([Zr((p, m)), Ds])
    return state_space(A, np.hstack([B1, B2]), np.vstack([C1, C2]), np.block([[D11, D12], [D21, D22]]))


def _dc_gain(sys: ct.StateSpace) -> np.ndarray:
    A, B, C, D = abcd(sys)
    return D + (C @ np.linalg.solve(-A, B) if A.size else 0.0)


def _reference_loop(Gs: ct.StateSpace, K: ct.StateSpace, n_r: int) -> ct.StateSpace:
    """r -> y of ``u = K [r; y]``, ``y = Gs u`` (lower LFT of inputs [r; u], outputs [y; r; y])."""
    A, B, C, D = abcd(Gs)
    p, m = D.shape
    n = A.shape[0]
    P = state_space(
        A, np.hstack([np.zeros((n, n_r)), B]), np.vstack([C, np.zeros((n_r, n)), C]),
        np.block([[np.zeros((p, n_r)), D], [np.eye(n_r), np.zeros((n_r, m))], [np.zeros((p, n_r)), D]]),
    )
    return lower_lft(P, K, n_r + p, m)


def loop_shaping_2dof(
    G: ct.StateSpace,
    W1,
    Mo,
    rho: float = 1.0,
    *,
    W2=None,
    gamma_factor: float = 1.1,
    max_bisection_steps: int = 60,
) -> TwoDofLoopShapingResult:
    """Hoyle-Limebeer two-degree-of-freedom loop-shaping controller taking ``[r; y]``.

    Parameters
    ----------
    G : control.StateSpace
        Plant (p outputs, m inputs).
    W1 : control.StateSpace, number, matrix or None
        Pre-compensator (m x m, or SISO on every input).
    Mo : control.StateSpace or TransferFunction
        Stable reference model, p x p or SISO (used on every output).
    rho : float
        Model-matching emphasis (> 0): eq. (8) bounds the matching error by ``gamma / rho^2``.
    W2 : optional
        Post-compensator in the feedback path (p x p); the matched output is ``W2 y``
        (``y`` itself for the default I).
    gamma_factor : float
        Design at ``gamma_factor`` times the optimal level of the bisection (> 1).
    max_bisection_steps : int
        Bound on the H-infinity solves of the gamma search.

    Returns
    -------
    TwoDofLoopShapingResult
        ``controller`` is ``W1 [K1 Wi, K2 W2]``, for ``u = K [r; y]``.

    Raises
    ------
    SynthesisError
        Unstable (or marginal) reference model, hidden unstable modes in the shaped plant, a failed
        H-infinity synthesis, a singular DC gain for eq. (13), or a final loop that is not stable.
    """
    t0 = time.perf_counter()
    if not gamma_factor > 1.0:
        raise SynthesisError(f"gamma_factor must exceed 1, got {gamma_factor}")
    if not (isinstance(rho, (int, float)) and rho > 0 and math.isfinite(rho)):
        raise SynthesisError(f"rho must be a positive number, got {rho!r}")
    Gs, W1s, W2s = shaped_plant(G, W1, W2)
    p, m = Gs.noutputs, Gs.ninputs
    Mo = _as_ss(Mo, p, "Mo")
    if Mo.nstates:
        worst_mo = max_real_pole(Mo)
        if not worst_mo < -AXIS_TOL:
            raise SynthesisError(
                f"the reference model Mo is not stable (pole with Re = {worst_mo:.3g}): choose a stable Mo, "
                "e.g. wn^2 / (s^2 + 2 zeta wn s + wn^2) with zeta, wn > 0"
            )
    Mo = _balance(Mo)
    ncf = _ncf(Gs)
    gmin = _gamma_min(ncf)
    P = _two_dof_plant(ncf, Mo, float(rho))
    h = hinf_synthesis(P, 2 * p, m, "optimal", gamma_margin=gamma_factor - 1.0, max_bisection_steps=max_bisection_steps)
    Ak, Bk, Ck, Dk = abcd(h.controller)
    K1 = state_space(Ak, Bk[:, :p], Ck, Dk[:, :p])
    K2 = state_space(Ak, Bk[:, p:], Ck, Dk[:, p:])

    Wi = _prefilter_scaling(Gs, h.controller, Mo)
    mm_err, _ = hinf_norm(ct.parallel(_reference_loop(Gs, h.controller, p), -Mo))
    K, worst = _assemble_2dof(G, h.controller, Wi, W1s, W2s)
    return TwoDofLoopShapingResult(
        controller=K, shaped_controller=h.controller, K1=K1, K2=K2, Wi=Wi, plant=G, W1=W1s, W2=W2s,
        shaped_plant=Gs, reference_model=Mo, rho=float(rho), gamma=h.gamma, gamma_optimal=float(h.gamma_optimal),
        gamma_min=gmin, epsilon_max=1.0 / gmin, closed_loop_norm=h.closed_loop_norm,
        model_matching_error=float(mm_err), closed_loop_max_real_pole=worst, time_s=time.perf_counter() - t0,
    )


def _prefilter_scaling(Gs: ct.StateSpace, K12: ct.StateSpace, Mo: ct.StateSpace) -> np.ndarray:
    """Eq. (13): ``Wi = [(I - Gs(0) K2(0))^-1 Gs(0) K1(0)]^-1 Mo(0)``, the DC gain taken from the stable closed loop."""
    T0 = _dc_gain(_reference_loop(Gs, K12, Gs.noutputs))
    if not np.linalg.cond(T0) < 1e12:
        raise SynthesisError(
            "the DC gain from the reference to the output is singular, so eq. (13) has no prefilter scaling Wi: "
            "the shaped plant needs full row rank at s = 0"
        )
    return np.linalg.solve(T0, _dc_gain(Mo))


def _assemble_2dof(G, K12, Wi, W1s, W2s) -> tuple[ct.StateSpace, float]:
    """``K = W1 [K1 Wi, K2 W2]`` (inputs ``[r; y]``) and the largest real part of the loop's poles with G."""
    p, m = G.noutputs, G.ninputs
    Ka, Kb, Kc, Kd = abcd(ct.series(ct.append(static_gain(Wi), W2s), K12, W1s))
    names_in = [f"r[{i}]" for i in range(p)] + [f"y[{i}]" for i in range(p)]
    K = ct.ss(Ka, Kb, Kc, Kd, inputs=names_in, outputs=[f"u[{i}]" for i in range(m)])
    loop = _reference_loop(G, K, p)  # r -> y of the real plant with u = K [r; y]
    worst = max_real_pole(loop)
    if not is_stable(loop):
        raise SynthesisError(f"the two-DOF controller does not stabilize the plant (closed-loop pole at Re = {worst:.3g})")
    return K, worst
