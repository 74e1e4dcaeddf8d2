"""Re-check of any controller on one dense common frequency grid.

Each D-K implementation reports mu on its own grid (maglev: 60 points per
decade refined around peaks; dkpy: the grid it was given). To compare the
final controllers fairly, every closed loop is evaluated here with the same
routine (:func:`maglev_cli.mu.bounds.mu_bounds`, complex upper bound and
certified lower bound) on the same grid: ``n`` log-spaced points plus local
refinement around the largest local maxima of the upper and lower bounds and
around the lightly damped closed-loop poles.

Closed-loop stability is decided three ways, because one is not enough here:

1. eigenvalues of the closed-loop A in float64 (what ``verify_controller``
   does);
2. the Nyquist criterion on ``det(I - P22(jw) K(jw))``, with the open-loop
   right-half-plane poles counted on an SLICOT TB01ID-balanced controller
   realization;
3. eigenvalues of the same closed-loop A built and solved in 60-digit
   arithmetic (mpmath), when mpmath is installed: exact for the stored
   float64 matrices.

The reason: dkpy's D-K controllers for this plant come out of SB10AD with
entries up to 4e14 in A and poles from -0.1 to -6e8. Their float64 closed-loop
eigenvalues are wrong by whole units (they report unstable poles that 60-digit
arithmetic on the same matrices does not find), while frequency responses, which
mu needs, stay accurate to about 1e-5 (checked here by computing M twice:
from the closed-loop state space and by a frequency-wise LFT of P(jw), K(jw)).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import maglev_cli  # noqa: F401  (first: it pins BLAS to one thread before numpy loads)
import control as ct
import numpy as np
import slycot

from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.systems import frequency_response, lower_lft, max_real_pole

N_PEAKS = 3  # local maxima refined per bound
N_LOCAL = 201  # points per refined neighbourhood
DAMPING_REFINE = 0.2  # closed-loop poles below this damping get a neighbourhood too
MP_DIGITS = 60


@dataclass(frozen=True)
class Recheck:
    """mu and stability of one closed loop on the common grid."""

    stable: bool | None  # verdict: 60-digit eigenvalues if available, else Nyquist
    verdict_from: str
    max_real_pole_f64: float
    max_real_pole_mp: float | None
    nyquist_rhp_poles: int | None
    mu_upper_peak: float
    mu_lower_peak: float
    omega_peak: float
    n_points: int
    response_rel_diff: float  # state-space vs frequency-wise LFT closed-loop response
    mu_peak_lft: float  # mu upper peak from the frequency-wise LFT response (same grid)
    time_s: float


def _local_maxima(values: np.ndarray, count: int) -> np.ndarray:
    """Indices of the ``count`` largest interior local maxima (and the end points if larger)."""
    v = np.asarray(values)
    interior = np.flatnonzero((v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:])) + 1
    cand = np.concatenate([interior, [0, v.size - 1]])
    return cand[np.argsort(v[cand])[::-1][:count]]


def _lft_response(gp, K, omega: np.ndarray) -> np.ndarray:
    """``M = P11 + P12 K (I - P22 K)^-1 P21`` frequency by frequency (uncertainty channels), (n_z, n_w, F)."""
    ny, nu = gp.n_y, gp.n_u
    H = np.moveaxis(frequency_response(gp.system, omega), -1, 0)
    Kw = np.moveaxis(frequency_response(K, omega), -1, 0)
    P11, P12, P21, P22 = H[:, :-ny, :-nu], H[:, :-ny, -nu:], H[:, -ny:, :-nu], H[:, -ny:, -nu:]
    X = np.linalg.solve(np.eye(ny)[None] - P22 @ Kw, P21)
    M = P11 + P12 @ Kw @ X
    return np.moveaxis(M, 0, -1)[: gp.structure.n_z, : gp.structure.n_w]


def common_grid_recheck(gp, K, n: int = 4000, omega_min: float = 1e-3, omega_max: float = 1e5) -> Recheck:
    """Closed-loop stability (three ways) and mu peaks of ``F_l(P, K)`` on the common grid."""
    t0 = time.perf_counter()
    cl = lower_lft(gp.system, K, gp.n_y, gp.n_u)
    worst = max_real_pole(cl)
    nz, nw = gp.structure.n_z, gp.structure.n_w

    def response(omega):
        return frequency_response(cl, omega)[:nz, :nw]  # the channels seen by Delta

    omega = np.logspace(np.log10(omega_min), np.log10(omega_max), n)
    base = mu_bounds(response(omega), gp.structure)
    step = np.log10(omega[1] / omega[0])
    centers = [omega[i] for i in _local_maxima(base.upper, N_PEAKS)]
    centers += [omega[i] for i in _local_maxima(base.lower, N_PEAKS)]
    for p in np.linalg.eigvals(np.asarray(cl.A, float)):
        wn = abs(p)
        if wn > 0 and -p.real / wn < DAMPING_REFINE and omega_min <= abs(p.imag) <= omega_max:
            centers.append(abs(p.imag))
    extra = np.concatenate([np.logspace(np.log10(c) - step, np.log10(c) + step, N_LOCAL) for c in centers])
    all_omega = np.concatenate([omega, extra])
    M = np.concatenate([response(omega), response(extra)], axis=2)
    fine = mu_bounds(M[:, :, n:], gp.structure)
    upper = np.concatenate([base.upper, fine.upper])
    lower = np.concatenate([base.lower, fine.lower])
    i = int(np.argmax(upper))
    # Cross-check of the response itself: the same M by a frequency-wise LFT.
    M_lft = _lft_response(gp, K, all_omega)
    scale = np.max(np.abs(M_lft), axis=(0, 1))
    rel = float(np.max(np.abs(M - M_lft) / np.where(scale > 0, scale, 1.0)))
    mu_lft = float(np.max(mu_bounds(M_lft, gp.structure).upper))
    try:
        rhp = nyquist_rhp_closed_loop_poles(gp, K)
    except ValueError:
        rhp = None
    mp_worst = mp_closed_loop_max_real_pole(gp, K)
    if mp_worst is not None:
        stable, source = bool(mp_worst < -1e-9), f"{MP_DIGITS}-digit eigenvalues"
    elif rhp is not None:
        stable, source = rhp == 0, "Nyquist (mpmath not installed)"
    else:
        stable, source = None, "undecided (no mpmath, Nyquist unresolved)"
    return Recheck(
        stable=stable,
        verdict_from=source,
        max_real_pole_f64=float(worst),
        max_real_pole_mp=mp_worst,
        nyquist_rhp_poles=rhp,
        mu_upper_peak=float(upper[i]),
        mu_lower_peak=float(np.max(lower)),
        omega_peak=float(all_omega[i]),
        n_points=int(all_omega.size),
        response_rel_diff=rel,
        mu_peak_lft=mu_lft,
        time_s=time.perf_counter() - t0,
    )


def balanced_realization(K: ct.StateSpace) -> ct.StateSpace:
    """The same controller after SLICOT TB01ID diagonal balancing of ``[[A, B], [C, 0]]``."""
    A, B, C, D = (np.array(x, dtype=float) for x in (K.A, K.B, K.C, K.D))
    if A.shape[0] == 0:
        return K
    _, A2, B2, C2, _ = slycot.tb01id(A.shape[0], B.shape[1], C.shape[0], 0.0, A, B, C, job="A")
    return ct.ss(A2, B2, C2, D)


def nyquist_rhp_closed_loop_poles(gp, K, max_rounds: int = 40, max_points: int = 2_000_000, max_step: float = 0.3) -> int:
    """Closed-loop poles in the open right half plane, by the Nyquist criterion.

    With ``f(jw) = det(I - P22(jw) K(jw))`` (the return difference of the loop
    ``u = K y``, ``y = P22 u``) and ``P_ol`` the open-right-half-plane
    eigenvalues of the plant's and the (balanced) controller's A matrices, the
    argument principle on the contour up the imaginary axis and around the
    right half plane gives ``Z = P_ol - (change of arg f over w in (-inf, inf)) / (2 pi)``.
    For a real-rational ``f`` that change is twice the change over
    ``[0, inf)``, which we sum from wrapped phase increments on a grid refined
    until no increment exceeds ``max_step`` rad.

    Modes of P that the loop does not see (weight states) enter ``P_ol`` only
    if unstable; the beam's weights are stable (spec check), so they do not.

    Raises
    ------
    ValueError
        If an open-loop pole or a zero of ``f`` is on (or too near) the
        imaginary axis, or the phase cannot be resolved within the point budget.
    """
    Kb = balanced_realization(K)
    P = gp.system
    n_y, n_u = gp.n_y, gp.n_u
    A, B, C, D = (np.asarray(x, float) for x in (P.A, P.B, P.C, P.D))
    P22 = ct.ss(A, B[:, -n_u:], C[-n_y:], D[-n_y:, -n_u:])
    eigs = np.concatenate([np.linalg.eigvals(A), np.linalg.eigvals(np.asarray(Kb.A, float))])
    if np.any(np.abs(eigs.real) <= 1e-12 * np.maximum(1.0, np.abs(eigs))):
        raise ValueError("an open-loop pole is on the imaginary axis")
    p_ol = int(np.sum(eigs.real > 0))
    mags = np.abs(eigs[np.abs(eigs) > 0])
    lo, hi = (np.log10(mags.min()) - 4, np.log10(mags.max()) + 4) if mags.size else (-4.0, 4.0)
    w = np.concatenate([[0.0], np.logspace(lo, hi, 20_000)])

    def f(omega):
        H = np.moveaxis(frequency_response(P22, omega), -1, 0)  # (F, n_y, n_u)
        Kw = np.moveaxis(frequency_response(Kb, omega), -1, 0)  # (F, n_u, n_y)
        return np.linalg.det(np.eye(n_y)[None] - H @ Kw)

    fw = f(w)
    for _ in range(max_rounds):
        if np.any(np.abs(fw) == 0) or not np.all(np.isfinite(fw)):
            raise ValueError("the return difference vanishes or is not finite on the imaginary axis")
        d = np.angle(fw[1:] / fw[:-1])
        bad = np.flatnonzero(np.abs(d) > max_step)
        if bad.size == 0:
            break
        if w.size + bad.size > max_points:
            raise ValueError("Nyquist phase not resolved within the point budget")
        # geometric midpoints (arithmetic next to w = 0)
        mid = np.where(w[bad] > 0, np.sqrt(w[bad] * w[bad + 1]), 0.5 * w[bad + 1])
        w = np.insert(w, bad + 1, mid)
        fw = np.insert(fw, bad + 1, f(mid))
    else:
        raise ValueError("Nyquist phase not resolved within the refinement rounds")
    turns = 2.0 * float(np.sum(d)) / (2.0 * np.pi)  # counterclockwise turns over the whole axis
    if abs(turns - round(turns)) > 0.05:
        raise ValueError(f"Nyquist winding {turns:.3f} is not an integer (grid does not reach far enough)")
    return p_ol - int(round(turns))


def mp_closed_loop_max_real_pole(gp, K, digits: int = MP_DIGITS) -> float | None:
    """Largest real part of the closed-loop poles in ``digits``-digit arithmetic; None without mpmath.

    The closed-loop A of ``u = K y`` is built from the stored float64 matrices
    of P and K in extended precision (the same formula as
    :func:`maglev_cli.systems.lower_lft`) and its eigenvalues are computed by
    mpmath's QR algorithm, so float64 round-off neither in forming A nor in
    the eigenvalue solver can move the poles.
    """
    try:
        import mpmath
    except ImportError:
        return None
    ctx = mpmath.mp.clone() if hasattr(mpmath.mp, "clone") else mpmath.mp
    old = ctx.dps
    ctx.dps = digits
    try:
        def m(x):
            return ctx.matrix(np.atleast_2d(np.asarray(x, float)).tolist())

        ny, nu = gp.n_y, gp.n_u
        P = gp.system
        A, B, C, D = (np.asarray(x, float) for x in (P.A, P.B, P.C, P.D))
        A, B2, C2, D22 = m(A), m(B[:, -nu:]), m(C[-ny:]), m(D[-ny:, -nu:])
        nk = int(K.nstates)
        Dk = m(K.D)
        if nk:
            Ak, Bk, Ck = (m(x) for x in (K.A, K.B, K.C))
        n = A.rows
        # u = R (Ck xk + Dk C2 x), R = (I - Dk D22)^-1 ; y = C2 x + D22 u
        R = (ctx.eye(nu) - Dk * D22) ** -1
        Ru_x, Ru_xk = R * Dk * C2, (R * Ck if nk else None)
        Acl = ctx.zeros(n + nk, n + nk)
        top_left = A + B2 * Ru_x
        for i in range(n):
            for j in range(n):
                Acl[i, j] = top_left[i, j]
        if nk:
            top_right = B2 * Ru_xk
            bottom_left = Bk * (C2 + D22 * Ru_x)
            bottom_right = Ak + Bk * D22 * Ru_xk
            for i in range(n):
                for j in range(nk):
                    Acl[i, n + j] = top_right[i, j]
            for i in range(nk):
                for j in range(n):
                    Acl[n + i, j] = bottom_left[i, j]
                for j in range(nk):
                    Acl[n + i, n + j] = bottom_right[i, j]
        eig = ctx.eig(Acl, left=False, right=False)
        return float(max(ctx.re(e) for e in eig))
    finally:
        ctx.dps = old
