"""Worst-case analysis of a verified closed loop: robust stability margin and worst-case gain.

What MATLAB's ``robstab`` and ``wcgain`` report, from the mu analysis the
verification already did (its grid and its curves are reused):

- **Robust stability margin.** The loop stays stable for every perturbation up
  to ``1 / max mu_RS`` times the modelled uncertainty: ``100 / mu_RS upper`` %
  is guaranteed, and the lower bound's structured ``Delta`` (``det(I - M
  Delta) = 0`` at one frequency, ``sigma_max(Delta) = 1 / mu_RS lower``) is a
  destabilizing perturbation, so the margin is at most ``100 / mu_RS lower`` %.
  The perturbation is checked twice: ``I - M(j w) Delta`` is singular at its
  frequency, and realized as a system (real blocks constant, complex blocks
  stable all-pass sections interpolating their value at that frequency, norm
  ``|delta|``) it puts a closed-loop pole on the imaginary axis (unit circle)
  there. Real blocks are stated as their physical parameter (``ks at +12 %``).
- **Worst-case gain** of the performance channel over the modelled set (every
  uncertainty block of size at most 1). Upper bound by the main loop theorem:
  the gain is below ``g`` at a frequency when mu of ``[M_uu M_up; M_pu/g
  M_pp/g]`` (uncertainty blocks plus one full complex performance block) is
  below 1; ``g`` is bisected on the whole grid at once, each step evaluating
  only the frequencies not yet certified at a lower level. Lower bound: the
  peak gain of the closed loop with a perturbation from the set, recomputed on
  the realized perturbed loop (stable, its H-infinity norm by SLICOT AB13DD);
  candidates are the skewed-mu lower bound's ``Delta`` at the worst
  frequencies and, for real blocks, the corners of the parameter box.

Why our own code: python-control has neither; the bounds are a few
vectorized calls of :func:`maglev_cli.mu.bounds.mu_bounds`.
"""

from __future__ import annotations

import itertools
from typing import Mapping, Sequence

import control as ct
import numpy as np

from maglev_cli.errors import AnalysisError, MaglevError
from maglev_cli.model.parametric import UncertainParameter
from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.post.discretize import tustin
from maglev_cli.results import PerturbationEntry, VerificationResult, WorstCaseResult
from maglev_cli.systems import abcd, frequency_response, hinf_norm, sample_time, state_space
from maglev_cli.uncertainty import Block, BlockStructure

__all__ = ["worst_case_analysis", "realize_perturbation", "close_perturbation", "summary_line"]

#: Relative width at which the worst-case gain bisection stops (upper / lower bracket of the bound).
GAIN_TOLERANCE = 0.005
#: Tolerance of the scaling optimization in the bisection's tests: only "below 1 or not" is needed there, and
#: any scaling gives a valid bound, so the descent may stop early (ball K_hat: 0.82 -> 0.58 s CPU against 1e-6).
TEST_TOLERANCE = 1e-4
#: A discrete pole counts as stable below this radius: a slow weight pole (loop shaping's -1e-4 rad/s at 100 us
#: sits at 1 - 1e-8) is stable, and 1e-12 is still far above the eigenvalues' rounding (1e-15).
DISCRETE_STABLE = 1.0 - 1e-12
#: Real blocks up to this many get every corner of the parameter box tried as a worst-case candidate.
MAX_CORNER_BLOCKS = 6
#: Frequencies (the worst of the grid) at which lower-bound perturbations are tried.
N_CANDIDATE_FREQUENCIES = 3


def _indices(structure: BlockStructure, keep: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Rows (z) and columns (w) of M occupied by the kept blocks."""
    zs, ws = structure.z_slices(), structure.w_slices()
    rows = [np.arange(zs[i].start, zs[i].stop) for i in keep]
    cols = [np.arange(ws[i].start, ws[i].stop) for i in keep]
    empty = np.zeros(0, dtype=int)
    return (np.concatenate(rows) if rows else empty), (np.concatenate(cols) if cols else empty)


# ----------------------------------------------------------------------------- realizing a perturbation


def _ill_posed(S: np.ndarray) -> bool:
    """Whether ``I - Delta D`` is singular, judged after row and column equilibration.

    The uncertainty channels of a plant in SI units differ by orders of magnitude (the AMB's ks channel
    against its current channel: 1e6), so the plain condition number of a perfectly regular ``S`` can pass
    1e12; the equilibrated one cannot unless S is nearly singular.
    """
    if not S.size:
        return False
    A = np.abs(S)
    r = A.max(axis=1)
    if np.any(r == 0) or not np.all(np.isfinite(S)):
        return True
    Sr = S / r[:, None]
    c = np.abs(Sr).max(axis=0)
    if np.any(c == 0):
        return True
    return bool(np.linalg.cond(Sr / c[None, :]) > 1e12)


def _allpass(delta: complex, omega: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """SISO ``H`` with ``H(j omega) = delta`` and ``|H(j w)| = |delta|`` for all w (at most one state).

    ``r (a - s) / (a + s)`` has phase ``-2 atan(omega / a)`` in (-pi, 0); its negative covers (0, pi).
    """
    r, phi = abs(delta), float(np.angle(delta))
    if r == 0.0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 1))
    if abs(phi) < 1e-12 or omega <= 0.0:
        # a real value (at omega = 0 a real-rational system is real: its sign of Re(delta) is the closest)
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[r if np.cos(phi) >= 0 else -r]])
    if abs(abs(phi) - np.pi) < 1e-12:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-r]])
    sign = 1.0 if phi < 0 else -1.0
    half = -phi / 2 if phi < 0 else (np.pi - phi) / 2
    a = omega / np.tan(half)
    # r sign (a - s) / (a + s) = r sign (-1 + 2 a / (s + a))
    return np.array([[-a]]), np.array([[1.0]]), np.array([[2 * a * r * sign]]), np.array([[-r * sign]])


def _blkdiag(parts) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block-diagonal (parallel, separate channels) state space of ``(A, B, C, D)`` parts, empty ones included."""
    n = sum(p[0].shape[0] for p in parts)
    m = sum(p[3].shape[1] for p in parts)
    q = sum(p[3].shape[0] for p in parts)
    A, B, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((q, n)), np.zeros((q, m))
    i = j = k = 0
    for Ai, Bi, Ci, Di in parts:
        ni, (qi, mi) = Ai.shape[0], Di.shape
        A[i:i + ni, i:i + ni] = Ai
        B[i:i + ni, j:j + mi] = Bi
        C[k:k + qi, i:i + ni] = Ci
        D[k:k + qi, j:j + mi] = Di
        i, j, k = i + ni, j + mi, k + qi
    return A, B, C, D


def _vector_allpass(u: np.ndarray, omega: float, row: bool):
    """``u(s)`` (column, 1 input) or its transpose-like row (1 output) with ``u(j omega) = u``, norm ``|u|``."""
    parts = [_allpass(complex(x), omega) for x in u]
    A, B, C, D = _blkdiag(parts)
    if row:  # inputs n, output 1: states in parallel, outputs summed
        return A, B, np.ones((1, len(u))) @ C if C.size else np.zeros((1, A.shape[0])), np.ones((1, len(u))) @ D
    return A, B @ np.ones((len(u), 1)) if B.size else np.zeros((A.shape[0], 1)), C, D @ np.ones((len(u), 1))


def _series(first, second):
    """State space of ``second(first(.))``."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    return A, np.vstack([B1, B2 @ D1]), np.hstack([D2 @ C1, C2]), D2 @ D1


def realize_perturbation(structure: BlockStructure, delta: np.ndarray, omega: float,
                         dt: float | None = None) -> ct.StateSpace:
    """A stable perturbation system with value ``delta`` at ``omega`` and the same block sizes.

    Real blocks become constants, complex scalar blocks ``delta(s) I`` with a first-order all-pass
    ``delta(s)`` (``|delta(j w)| = |delta|`` at every w), a full block ``sigma u(s) v(s)^T`` from the
    largest singular triple of its value (exact for the rank-one blocks mu's lower bound returns).

    Parameters
    ----------
    structure : BlockStructure
        The blocks (``w = Delta z``).
    delta : numpy.ndarray
        ``(n_w, n_z)`` complex block-diagonal value.
    omega : float
        Frequency (rad/s) the value is taken at.
    dt : float, optional
        Sample time: the system is discrete (the continuous one at the Tustin-warped frequency, then
        Tustin-discretized, which keeps it all-pass).

    Returns
    -------
    control.StateSpace
        ``z -> w``, with ``Delta(j omega) = delta`` (``Delta(exp(j omega dt))`` when discrete).
    """
    w_ = float(omega) if dt is None else 2.0 / dt * np.tan(float(omega) * dt / 2)
    parts = []
    for b, rw, cz in zip(structure.blocks, structure.w_slices(), structure.z_slices()):
        value = np.asarray(delta[rw, cz])
        if b.is_real:
            d = float(np.real(value[0, 0]))
            parts.append((np.zeros((0, 0)), np.zeros((0, b.n_z)), np.zeros((b.n_w, 0)), d * np.eye(b.n_w)))
        elif b.is_scalar:
            Ai, Bi, Ci, Di = _allpass(complex(value[0, 0]), w_)
            k = b.n_w
            parts.append((np.kron(np.eye(k), Ai), np.kron(np.eye(k), Bi), np.kron(np.eye(k), Ci), np.kron(np.eye(k), Di)))
        else:
            U, s, Vh = np.linalg.svd(value)
            col = _vector_allpass(U[:, 0] * s[0], w_, row=False)
            row = _vector_allpass(Vh[0, :], w_, row=True)
            parts.append(_series(row, col))
    A, B, C, D = _blkdiag(parts)
    sys = state_space(A, B, C, D)
    return tustin(sys, dt) if dt is not None and sys.nstates else (state_space(A, B, C, D, dt) if dt else sys)


def close_perturbation(M: ct.StateSpace, rows_u: np.ndarray, cols_u: np.ndarray, rows_p: np.ndarray,
                       cols_p: np.ndarray, Delta: ct.StateSpace) -> ct.StateSpace:
    """``F_u(M, Delta)``: the uncertainty channels of the closed loop closed with ``w_u = Delta z_u``.

    Parameters
    ----------
    M : control.StateSpace
        The closed loop ``w -> z`` (continuous or discrete).
    rows_u, cols_u : numpy.ndarray
        Outputs ``z_u`` and inputs ``w_u`` of M that ``Delta`` closes.
    rows_p, cols_p : numpy.ndarray
        The performance outputs and inputs that remain (may be empty).
    Delta : control.StateSpace
        ``z_u -> w_u``, same time domain as M.

    Returns
    -------
    control.StateSpace
        ``w_p -> z_p`` on the states ``[x_M; x_Delta]``.

    Raises
    ------
    AnalysisError
        When ``I - D_Delta D_uu`` is singular (the perturbed loop is not well posed).
    """
    A, B, C, D = abcd(M)
    Ad, Bd, Cd, Dd = abcd(Delta)
    Bu, Bp = B[:, cols_u], B[:, cols_p]
    Cu, Cp = C[rows_u], C[rows_p]
    Duu, Dup = D[np.ix_(rows_u, cols_u)], D[np.ix_(rows_u, cols_p)]
    Dpu, Dpp = D[np.ix_(rows_p, cols_u)], D[np.ix_(rows_p, cols_p)]
    S = np.eye(len(cols_u)) - Dd @ Duu
    if _ill_posed(S):
        raise AnalysisError("the perturbed loop is not well posed (I - Delta D singular)")
    n, nd = A.shape[0], Ad.shape[0]
    # w_u = R (Dd Cu x + Cd xd + Dd Dup w_p), R = S^-1
    Wx = np.linalg.solve(S, np.hstack([Dd @ Cu, Cd]))
    Ww = np.linalg.solve(S, Dd @ Dup)
    Zx = np.hstack([Cu, np.zeros((len(rows_u), nd))]) + Duu @ Wx  # z_u
    Zw = Dup + Duu @ Ww
    Acl = np.block([[A, np.zeros((n, nd))], [np.zeros((nd, n)), Ad]])
    Acl = Acl + np.vstack([Bu @ Wx, Bd @ Zx])
    Bcl = np.vstack([Bp + Bu @ Ww, Bd @ Zw])
    Ccl = np.hstack([Cp, np.zeros((len(rows_p), nd))]) + Dpu @ Wx
    Dcl = Dpp + Dpu @ Ww
    return state_space(Acl, Bcl, Ccl, Dcl, sample_time(M))


# ----------------------------------------------------------------------------- describing a perturbation


def _entries(structure: BlockStructure, delta: np.ndarray, parameters: Mapping[str, UncertainParameter],
             labels: Mapping[str, str] | None = None) -> tuple[PerturbationEntry, ...]:
    labels = labels or {}
    out = []
    for b, rw, cz in zip(structure.blocks, structure.w_slices(), structure.z_slices()):
        value = np.asarray(delta[rw, cz])
        if b.is_scalar:
            d = complex(value[0, 0])
            gain = abs(d)
        else:
            gain = float(np.linalg.norm(value, 2))
            d = complex(gain)
        if b.is_real:
            p = parameters.get(b.name)
            if p is not None:
                v = p.value(d.real)
                pct = 100.0 * (v - p.nominal) / p.nominal if p.nominal else float("nan")
                text = f"{p.name} at {pct:+.3g} % ({v:.4g})" if pct == pct else f"{p.name} = {v:.4g}"
                out.append(PerturbationEntry(b.name, b.kind, d.real, 0.0, gain, p.name, float(v), float(pct), text))
                continue
            text = f"{b.name} = {d.real:+.3g} (normalized, the modelled range is +-1)"
        elif b.is_scalar:
            text = f"{labels.get(b.name, b.name)} with gain {gain:.3g}, phase {np.degrees(np.angle(d)):.0f} deg"
        else:
            text = f"{labels.get(b.name, b.name)} with gain {gain:.3g}"
        out.append(PerturbationEntry(b.name, b.kind, d.real, d.imag, gain, text=text))
    return tuple(out)


def _describe(entries: Sequence[PerturbationEntry]) -> str:
    return ", ".join(e.text for e in entries)


# ----------------------------------------------------------------------------- the analysis


def _destabilizing(M_rs: np.ndarray, rs_struct: BlockStructure, omega: np.ndarray, v_upper: np.ndarray,
                   v_lower: np.ndarray):
    """The smallest destabilizing Delta found at the frequencies of the largest RS bounds."""
    picks = np.unique([int(np.argmax(v_lower)), int(np.argmax(v_upper))])
    res = mu_bounds(M_rs[..., picks], rs_struct, omega=omega[picks])
    if not np.any(res.lower > 0):
        return None
    i = int(np.argmax(res.lower))
    return float(omega[picks[i]]), res.delta_worst[..., i], float(res.lower[i]), M_rs[..., picks[i]]


def _stable_with(M: ct.StateSpace, rows_u, cols_u, delta: np.ndarray) -> tuple[bool, np.ndarray]:
    """Whether the loop closed with the constant real ``delta`` is stable (ill-posed: not), and its poles."""
    A, B, C, D = abcd(M)
    S = np.eye(len(cols_u)) - delta @ D[np.ix_(rows_u, cols_u)]
    if _ill_posed(S):
        return False, np.zeros(0)
    Acl = A + B[:, cols_u] @ np.linalg.solve(S, delta @ C[rows_u])
    eig = np.linalg.eigvals(Acl) if Acl.size else np.zeros(0)
    if sample_time(M) is not None:
        return bool(np.all(np.abs(eig) < DISCRETE_STABLE)), eig
    return bool(np.all(eig.real < -1e-9)), eig


def _real_destabilizing(M: ct.StateSpace, struct: BlockStructure, rows_u, cols_u, t_safe: float):
    """Smallest destabilizing multiple ``t`` of a corner of the real parameter box (complex blocks at zero).

    mu's lower bound often finds nothing for real blocks (real mu is discontinuous); stepping along the
    corners and bisecting on the closed-loop poles gives a destabilizing perturbation directly.
    Returns ``(t, delta, omega)`` or None.
    """
    real = [j for j, b in enumerate(struct.blocks) if b.is_real]
    if not real or len(real) > MAX_CORNER_BLOCKS:
        return None
    best = None
    for signs in itertools.product([-1.0, 1.0], repeat=len(real)):
        parts = [np.eye(b.n_w) * (signs[real.index(j)] if j in real else 0.0) for j, b in enumerate(struct.blocks)]
        d = struct.assemble(parts).real
        lo, hi = 0.0, max(t_safe, 1e-6) if np.isfinite(t_safe) else 1.0
        limit = 1e3 * hi if best is None else best[0]
        while _stable_with(M, rows_u, cols_u, hi * d)[0]:
            lo, hi = hi, 2 * hi
            if hi > limit:
                break
        else:
            while hi - lo > 1e-6 * hi:
                mid = 0.5 * (lo + hi)
                if _stable_with(M, rows_u, cols_u, mid * d)[0]:
                    lo = mid
                else:
                    hi = mid
            if best is None or hi < best[0]:
                eig = _stable_with(M, rows_u, cols_u, hi * d)[1]
                dt = sample_time(M)
                if dt is None:
                    lam = eig[np.argmax(eig.real)] if eig.size else 0.0
                    omega = abs(float(np.imag(lam)))
                else:
                    lam = eig[np.argmax(np.abs(eig))] if eig.size else 1.0
                    omega = abs(float(np.angle(lam))) / dt
                best = (hi, (hi * d).astype(complex), omega)
    return best


def _gain_upper(M: np.ndarray, omega: np.ndarray, aug: BlockStructure, n_zu: int, start_low: float,
                start_high: float, notes: list, prior: np.ndarray | None = None,
                d_guess: np.ndarray | None = None):
    """Skewed-mu bisection of the worst-case gain on the grid.

    ``d_guess`` (``(n_blocks of aug, F)``, positive) are scalings tried first at each frequency: where
    ``sigma_max(D M_g D^-1) < 1`` the level is certified without a mu computation (any D is a valid bound).

    Returns (bound, its frequency, the last level not certified, the certified level per frequency).
    """
    F = M.shape[-1]
    certified = np.full(F, np.inf)  # smallest level certified at each frequency
    if prior is not None:
        # mu_RP(omega) = beta < 1 certifies the gain below beta there: with M / beta every perturbation up to
        # 1 / beta > 1 keeps the scaled gain below 1 (the main loop theorem), so only the frequencies with
        # beta near the answer are evaluated at all
        certified = np.where(prior < 1.0, prior, np.inf)

    def test(g: float, idx: np.ndarray) -> np.ndarray:
        if not idx.size:
            return np.ones(0, dtype=bool)
        Mh = M[..., idx].copy()
        Mh[n_zu:] /= g
        ok = np.zeros(idx.size, dtype=bool)
        if d_guess is not None:
            # as given, and with the performance block's d times sqrt(g): that balances the off-diagonal
            # blocks again after the performance rows were divided by g
            for factor in (1.0, np.sqrt(g)):
                d = d_guess[:, idx].copy()
                d[-1] *= factor
                dz = np.repeat(d, [b.n_z for b in aug.blocks], axis=0)  # (n_z, F)
                dw = np.repeat(d, [b.n_w for b in aug.blocks], axis=0)
                scaled = np.moveaxis(dz[:, None, :] * Mh / dw[None, :, :], -1, 0)
                ok |= np.linalg.svd(scaled, compute_uv=False)[:, 0] < 1.0 - 1e-9
        rest = np.flatnonzero(~ok)
        if rest.size:
            ok[rest] = mu_bounds(Mh[..., rest], aug, tol=TEST_TOLERANCE).upper < 1.0
        certified[idx[ok]] = np.minimum(certified[idx[ok]], g)
        return ok

    lo, hi = max(start_low, 1e-300), max(start_high, start_low * (1 + 4 * GAIN_TOLERANCE), 1e-300)
    for _ in range(80):  # find a certified level (1.25^80: 6e7 above the start)
        idx = np.flatnonzero(certified > hi)
        if test(hi, idx).all():
            break
        lo, hi = hi, hi * 1.25
    else:
        notes.append(f"worst-case gain: no upper bound found below {hi:.3g} (the set is at the edge of stability)")
        return np.inf, float("nan"), lo, certified
    while hi / lo > 1 + GAIN_TOLERANCE:
        mid = np.sqrt(lo * hi)
        idx = np.flatnonzero(certified > mid)
        if idx.size and not test(mid, idx).all():
            lo = mid
        else:
            hi = mid
    top = np.where(np.isfinite(certified), certified, 0.0)
    return float(hi), float(omega[int(np.argmax(top))]), lo, certified


def _point_gain(M0: np.ndarray, rows_u, cols_u, rows_p, cols_p, delta: np.ndarray) -> float:
    """``sigma_max(F_u(M0, delta))`` at one frequency (inf where not well posed)."""
    Muu, Mup = M0[np.ix_(rows_u, cols_u)], M0[np.ix_(rows_u, cols_p)]
    Mpu, Mpp = M0[np.ix_(rows_p, cols_u)], M0[np.ix_(rows_p, cols_p)]
    S = np.eye(len(cols_u)) - delta @ Muu
    if _ill_posed(S):
        return np.inf
    return float(np.linalg.norm(Mpp + Mpu @ np.linalg.solve(S, delta @ Mup), 2))


def _corner_gains(H: np.ndarray, rows_u, cols_u, rows_p, cols_p, deltas: np.ndarray) -> np.ndarray:
    """Peak over the grid of ``sigma_max(F_u(M, delta))`` for each constant real ``delta`` (N, n_w, n_z)."""
    Hf = np.moveaxis(H, -1, 0)  # (F, nz, nw)
    Muu, Mup = Hf[:, rows_u][:, :, cols_u], Hf[:, rows_u][:, :, cols_p]
    Mpu, Mpp = Hf[:, rows_p][:, :, cols_u], Hf[:, rows_p][:, :, cols_p]
    D = deltas[:, None].astype(complex)  # (N, 1, nw, nz)
    S = np.eye(len(cols_u))[None, None] - D @ Muu[None]
    X = np.linalg.solve(S, D @ Mup[None])
    G = Mpp[None] + Mpu[None] @ X
    return np.linalg.svd(G, compute_uv=False)[..., 0].max(axis=1)


def worst_case_analysis(
    closed_loop_system: ct.StateSpace,
    structure: BlockStructure,
    performance_blocks: Sequence[int],
    verification: VerificationResult,
    parameters: Mapping[str, UncertainParameter] | None = None,
    labels: Mapping[str, str] | None = None,
) -> WorstCaseResult:
    """Robust stability margin, destabilizing perturbation and worst-case gain of one closed loop.

    Parameters
    ----------
    closed_loop_system : control.StateSpace
        ``M = F_l(P, K)`` (``w -> z``, uncertainty and performance channels in block order); discrete for
        a sampled-data loop.
    structure : BlockStructure
        The blocks of the generalized plant.
    performance_blocks : sequence of int
        Indices of the performance blocks (the rest is the modelled uncertainty).
    verification : VerificationResult
        The loop's mu analysis; its grid and robust-stability curves are reused.
    parameters : mapping of str to UncertainParameter, optional
        Real block name -> the physical parameter it is (for plain-words values).
    labels : mapping of str to str, optional
        Block name -> how to call it in words (e.g. ``the input multiplicative block Delta_I``).

    Returns
    -------
    WorstCaseResult
        The margin (guaranteed and at most), the checked destabilizing perturbation, and the worst-case
        gain bounds with the worst perturbation found; ``notes`` say what could not be computed.

    Raises
    ------
    AnalysisError
        If the structure has no uncertainty block or the loop is not stable.
    """
    parameters = parameters or {}
    v = verification
    if not v.closed_loop_stable:
        raise AnalysisError("worst-case analysis needs a nominally stable closed loop")
    unc = tuple(i for i in range(len(structure.blocks)) if i not in set(performance_blocks))
    if not unc:
        raise AnalysisError("worst-case analysis needs at least one uncertainty block (not only performance blocks)")
    perf = tuple(performance_blocks)
    rows_u, cols_u = _indices(structure, unc)
    rows_p, cols_p = _indices(structure, perf)
    unc_struct = BlockStructure.of([structure.blocks[i] for i in unc])
    if perf:
        if v.rs_upper is None or v.rs_lower is None:
            raise AnalysisError("worst-case analysis needs the robust-stability curves of the verification")
        rs_upper, rs_lower = np.asarray(v.rs_upper), np.asarray(v.rs_lower)
    else:
        rs_upper, rs_lower = np.asarray(v.mu_upper), np.asarray(v.mu_lower)
    omega = np.asarray(v.omega, dtype=float)
    dt = sample_time(closed_loop_system)
    H = frequency_response(closed_loop_system, omega)
    notes: list[str] = []
    mu_up, mu_lo = float(np.max(rs_upper)), float(np.max(rs_lower))
    margin_lower = 1.0 / mu_up if mu_up > 0 else np.inf
    margin_upper, dest_omega, dest, residual, pole_dist = np.inf, float("nan"), (), float("nan"), float("nan")
    M_rs = H[np.ix_(rows_u, cols_u)]
    found = _destabilizing(M_rs, unc_struct, omega, rs_upper, rs_lower) if mu_lo > 0 else None
    if any(b.is_real for b in unc_struct.blocks) and (found is None or found[2] < mu_up * (1 - 1e-3)):
        direct = _real_destabilizing(closed_loop_system, unc_struct, rows_u, cols_u, margin_lower)
        if direct is not None and (found is None or direct[0] < 1.0 / found[2]):
            t, d, w0 = direct
            found = (w0, d, 1.0 / t, frequency_response(closed_loop_system, np.array([w0]))[np.ix_(rows_u, cols_u)][..., 0])
            notes.append(f"destabilizing perturbation from the parameter box's corners ({100 * t:.4g} %), closer than "
                         f"mu's lower bound ({100 / mu_lo:.4g} %)" if mu_lo > 0 else
                         f"destabilizing perturbation from the parameter box's corners ({100 * t:.4g} %; "
                         "mu's lower bound found none)")
    if found is None:
        notes.append("no destabilizing perturbation found (mu_RS lower bound 0): the margin has no finite upper bound")
    else:
        dest_omega, delta0, lower0, M0 = found
        margin_upper = 1.0 / lower0
        dest = _entries(unc_struct, delta0, parameters, labels)
        MD = M0 @ delta0
        sv = np.linalg.svd(np.eye(MD.shape[0]) - MD, compute_uv=False)
        residual = float(sv[-1] / (1.0 + np.linalg.norm(MD, 2)))
        try:
            Dsys = realize_perturbation(unc_struct, delta0, dest_omega, dt)
            cl = close_perturbation(closed_loop_system, rows_u, cols_u, rows_p, cols_p, Dsys)
            poles = np.linalg.eigvals(np.asarray(cl.A)) if cl.nstates else np.zeros(0)
            target = 1j * dest_omega if dt is None else np.exp(1j * dest_omega * dt)
            scale = max(1.0, abs(dest_omega)) if dt is None else 1.0
            pole_dist = float(np.min(np.abs(poles - target)) / scale) if poles.size else float("nan")
        except MaglevError as exc:
            notes.append(f"destabilizing perturbation not realized as a system ({exc})")
    if residual == residual and residual > 1e-6:
        notes.append(f"the destabilizing perturbation leaves I - M Delta nonsingular (residual {residual:.2g})")
    result = dict(level=v.level, margin_lower=float(margin_lower), margin_upper=float(margin_upper),
                  destabilizing_omega=dest_omega, destabilizing=dest, destabilizing_residual=residual,
                  destabilizing_pole_distance=pole_dist)
    if not perf:
        notes.append("no performance block: no worst-case gain")
        return WorstCaseResult(**result, notes=tuple(notes))
    nominal = float(np.max(np.linalg.svd(np.moveaxis(H[np.ix_(rows_p, cols_p)], -1, 0), compute_uv=False)[:, 0]))
    result["nominal_gain"] = nominal
    if mu_lo >= 1.0 or margin_upper <= 1.0:
        notes.append("a destabilizing perturbation lies inside the modelled set: the worst-case gain is unbounded")
        return WorstCaseResult(**result, gain_lower=np.inf, gain_upper=np.inf, notes=tuple(notes))
    aug = BlockStructure.of(list(unc_struct.blocks) + [Block("performance", "complex_full", len(cols_p), len(rows_p))])
    order = np.concatenate([rows_u, rows_p]), np.concatenate([cols_u, cols_p])
    M_aug = H[np.ix_(order[0], order[1])]
    nu, nzu = len(cols_u), len(rows_u)
    best = [nominal, np.zeros((nu, nzu), dtype=complex), float("nan")]  # gain, delta, peak frequency

    def skewed_candidates(level: float, picks: np.ndarray) -> list:
        """The skewed-mu lower bound's Delta at ``picks`` (level ``level``), scaled into the set."""
        Mh = M_aug[..., picks].copy()
        Mh[nzu:] /= level
        lb = mu_bounds(Mh, aug)
        out = []
        for k, f in enumerate(picks):
            if lb.lower[k] <= 0:
                continue
            du = lb.delta_worst[:nu, :nzu, k]
            size = max(np.linalg.norm(du, 2), 1e-300)
            out += [(du / size, float(omega[f]))] + ([(du, float(omega[f]))] if size <= 1 else [])
            # every block on the boundary of its own set
            parts = []
            for rw, cz in zip(unc_struct.w_slices(), unc_struct.z_slices()):
                nb = np.linalg.norm(du[rw, cz], 2)
                parts.append(du[rw, cz] / nb if nb > 0 else du[rw, cz])
            out.append((unc_struct.assemble(parts), float(omega[f])))
        return out

    def evaluate(candidates) -> None:
        """Close the loop with each candidate (realized), keep the largest recomputed peak gain."""
        for delta, f in candidates:
            w0 = f if f == f else float(omega[int(np.argmax(_corner_gains(H, rows_u, cols_u, rows_p, cols_p,
                                                                            delta.real[None])))])
            if f == f and not np.isfinite(_point_gain(H[..., int(np.argmin(np.abs(omega - f)))], rows_u, cols_u,
                                                      rows_p, cols_p, delta)):
                continue
            try:
                cl = close_perturbation(closed_loop_system, rows_u, cols_u, rows_p, cols_p,
                                        realize_perturbation(unc_struct, delta, w0, dt))
            except MaglevError:
                continue
            eig = np.linalg.eigvals(np.asarray(cl.A)) if cl.nstates else np.zeros(0)
            stable = bool(np.all(np.abs(eig) < DISCRETE_STABLE)) if dt is not None else bool(np.all(eig.real < -1e-9))
            if not stable:
                notes.append(f"a perturbation from the set at {w0:.4g} rad/s destabilizes the loop on its own "
                             "(the grid missed a robust-stability peak)")
                continue
            try:
                gain, peak = hinf_norm(cl)
            except (ValueError, ArithmeticError):  # SLICOT refused this loop: the candidate is skipped
                continue
            if gain > best[0]:
                best[:] = [gain, delta, peak]

    # first the lower bound (it brackets the bisection): the corners of the real parameter box, and the
    # skewed-mu lower bound's Delta where robust performance is worst and where the nominal gain peaks
    candidates: list[tuple[np.ndarray, float]] = []
    real = [j for j, b in enumerate(unc_struct.blocks) if b.is_real]
    if real and len(real) <= MAX_CORNER_BLOCKS:
        corners = np.array(list(itertools.product([-1.0, 1.0], repeat=len(real))))
        deltas = np.zeros((len(corners), nu, nzu))
        for c, signs in enumerate(corners):
            parts = [np.eye(b.n_w) * (signs[real.index(j)] if j in real else 0.0) for j, b in enumerate(unc_struct.blocks)]
            deltas[c] = unc_struct.assemble(parts).real
        c = int(np.argmax(_corner_gains(H, rows_u, cols_u, rows_p, cols_p, deltas)))
        candidates.append((deltas[c].astype(complex), float("nan")))
    sig_nom = np.linalg.svd(np.moveaxis(H[np.ix_(rows_p, cols_p)], -1, 0), compute_uv=False)[:, 0]
    first = np.unique(np.concatenate([np.argsort(-np.asarray(v.mu_upper))[:N_CANDIDATE_FREQUENCIES],
                                      [int(np.argmax(sig_nom))]]).astype(int))
    candidates += skewed_candidates(max(nominal, min(float(np.max(v.mu_upper)), 10 * nominal)), first)
    evaluate(candidates)
    # the verification's RP curve is the same test at level 1 when its performance part is one full block
    # (a single performance block, full or 1 x 1)
    pblocks = [structure.blocks[i] for i in perf]
    prior = (np.asarray(v.mu_upper) if len(pblocks) == 1 and (pblocks[0].kind == "complex_full" or
                                                               (pblocks[0].n_w == 1 and not pblocks[0].is_real))
             and np.asarray(v.mu_upper).shape == omega.shape else None)
    # the verification's D scalings of the same blocks as a first guess of the bisection's (the structure's
    # order mapped to the uncertainty blocks, then the one performance block)
    d_guess = None
    d_full = None if v.d_scales is None else np.asarray(v.d_scales, dtype=float)
    if d_full is not None and d_full.shape == (len(structure.blocks), omega.size) and len(perf) == 1 \
            and np.all(np.isfinite(d_full)) and np.all(d_full > 0):
        d_guess = d_full[list(unc) + [perf[0]]]
    if mu_up < 1.0:
        upper, upper_omega, lo_level, certified = _gain_upper(M_aug, omega, aug, nzu, best[0],
                                                              best[0] * (1 + 2 * GAIN_TOLERANCE), notes, prior,
                                                              d_guess)
        top = np.argsort(-np.where(np.isfinite(certified), certified, 0.0))[:N_CANDIDATE_FREQUENCIES]
        top = np.setdiff1d(top, first)
        if top.size and upper > best[0] * (1 + 2 * GAIN_TOLERANCE):  # a second look where the bound is attained
            evaluate(skewed_candidates(max(lo_level, nominal), top))
    else:  # mu_RS upper >= 1 somewhere: no finite bound
        notes.append(f"mu_RS upper bound {mu_up:.4g} >= 1: the worst-case gain has no finite upper bound")
        upper, upper_omega = np.inf, float("nan")
    best_gain, best_delta, best_omega = best
    if np.isfinite(upper) and best_gain > upper * (1 + 1e-6) and best_omega == best_omega:
        # the worst perturbation peaks between grid points: certify the bound there too
        extra = best_omega * np.array([0.99, 0.997, 1.0, 1.003, 1.01])
        extra = extra[(extra > 0) & ((dt is None) | (extra < np.pi / (dt or 1.0)))]
        if extra.size:
            He = frequency_response(closed_loop_system, extra)[np.ix_(order[0], order[1])]
            up_e, om_e, _, _ = _gain_upper(He, extra, aug, len(rows_u), best_gain, best_gain * 1.02, notes)
            if up_e > upper:
                upper, upper_omega = up_e, om_e
                notes.append(f"the worst perturbation peaks between grid points ({best_omega:.4g} rad/s): the upper "
                             "bound is certified there too")
    result.update(gain_lower=float(best_gain), gain_upper=float(max(upper, best_gain)), gain_omega=best_omega,
                  gain_upper_omega=upper_omega, worst=_entries(unc_struct, best_delta, parameters, labels))
    if best_gain > upper * (1 + 1e-6):
        notes.append(f"the worst perturbation's peak gain {best_gain:.4g} lies above the upper bound {upper:.4g} "
                     "certified on the grid: the upper bound shown is raised to it")
    return WorstCaseResult(**result, notes=tuple(notes))


def summary_line(w: WorstCaseResult) -> str:
    """The result in plain words, one line (the terminal's and the report's).

    Parameters
    ----------
    w : WorstCaseResult
        The analysis.

    Returns
    -------
    str
        E.g. ``tolerates 135 % of the modelled uncertainty (at most 137 %: ks at +15 %, Delta_I with gain
        1.37 destabilizes at 310 rad/s); worst-case gain 0.82-0.84 (nominal 0.55)``.
    """
    lo, hi = w.margin_percent
    text = (f"tolerates {lo:.4g} % of the modelled uncertainty" if np.isfinite(lo) else
            "stable for any size of the modelled uncertainty (mu_RS = 0)")
    if np.isfinite(hi):
        text += f" (at most {hi:.4g} %: {_describe(w.destabilizing)} destabilizes at {w.destabilizing_omega:.4g} rad/s)"
    if w.gain_upper == w.gain_upper:
        if np.isinf(w.gain_upper):
            text += "; worst-case gain unbounded (not robustly stable over the whole set)"
        else:
            text += f"; worst-case gain {w.gain_lower:.4g}-{w.gain_upper:.4g} (nominal {w.nominal_gain:.4g})"
    return text
