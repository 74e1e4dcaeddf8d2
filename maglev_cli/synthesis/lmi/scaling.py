"""Scaling of a generalized plant before an LMI synthesis, and its inverse on the controller.

Interior-point solvers in double precision handle a limited dynamic range. The
spindle problem spans ten decades of time constants: a weight pole at 1e7
rad/s and filter poles 1.3e-3 from the imaginary axis. Its signals mix gaps
in metres with voltages. Solved as given, Clarabel fails at its first
iteration or stops at a gamma far above the optimum. Five transformations,
none of which changes the closed-loop norm, make the nominal problem solvable:

1. Diagonal state balancing (SLICOT TB01ID), and control and measurement
   channels scaled to unit norm.
2. Reference balancing. A Riccati controller of the nominal problem and its
   closed-loop bounded-real solution give a point ``(X, Y, L, M)`` of the LMIs.
   The states are transformed so that ``X = Y = Sigma``, plant and filter
   states separately, which keeps Theorem 2's structure.
3. Time scaling ``s = w_s s~``, with ``A / w_s``, ``B / sqrt(w_s)`` and
   ``C / sqrt(w_s)``. The frequency response is relabelled and the norm is
   unchanged. We take ``w_s`` as a tenth of the fastest pole. On the spindle
   with (23) as given, this took Clarabel from failing at its first
   iteration to a relative gap of 2e-7, within 1e-4 of the Riccati optimum
   (w_s between 1e2 and 1e6 converged; 1e6 came closest).
4. Control and measurement channels scaled so that the reference ``M`` rows
   and ``L`` columns are as large as ``Sigma``.
5. Uncertainty channels ``p`` and ``q`` scaled together, which leaves
   ``p = delta q`` intact. The scale is chosen so that the multiplier D of the
   solution is O(1) (see :func:`_pq_scale`).

Only the channel scalings and the time scale act on the controller. State
transformations of the plant do not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.linalg as sla
import slycot

from maglev_cli.errors import SynthesisError
from maglev_cli.systems import abcd, lower_lft, state_space
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.lmi.core import Parts


@dataclass(frozen=True)
class ScaledPlant:
    """The partitioned, scaled plant the LMIs are written for, and how to undo the scaling.

    Attributes
    ----------
    parts : Parts
    u_scale, y_scale : ndarray
        ``u = u_scale * u_s`` and ``y_s = y / y_scale``.
    time_scale : float
        ``s = time_scale * s~``.
    reference_gamma : float or None
        Level of the Riccati reference used for the balancing; None if there was none.
    notes : tuple of str
    pq_scale : ndarray
        ``p_s = pq_scale * p`` and ``q_s = pq_scale * q``; a multiplier D_s of the
        scaled channels is ``D = S D_s S`` with ``S = diag(pq_scale)``.
    """

    parts: Parts
    u_scale: np.ndarray
    y_scale: np.ndarray
    time_scale: float
    reference_gamma: float | None
    notes: tuple[str, ...] = ()
    pq_scale: np.ndarray = field(default_factory=lambda: np.ones(0))

    def controller(self, Ak, Bk, Ck, Dk) -> ct.StateSpace:
        """The controller for the original plant from the one designed for :attr:`parts`.

        Parameters
        ----------
        Ak, Bk, Ck, Dk : ndarray
            Controller matrices for the scaled plant (scaled time, scaled channels).

        Returns
        -------
        control.StateSpace
            The controller ``u = K y`` of the original plant.
        """
        ws = self.time_scale
        r = np.sqrt(ws)
        # Undo the time scale: K(s) has realization (ws A_K, sqrt(ws) B_K, sqrt(ws) C_K, D_K).
        Ak, Bk, Ck = ws * Ak, r * Bk, r * Ck
        # u = diag(u_scale) u_s, y_s = y / y_scale  =>  K = diag(u_scale) K_s diag(1 / y_scale).
        return state_space(
            Ak, Bk / self.y_scale[None, :], self.u_scale[:, None] * Ck,
            self.u_scale[:, None] * Dk / self.y_scale[None, :],
        )


def split(P: ct.StateSpace, n_p: int, n_y: int, n_u: int):
    """``A, [Bp, Bw, Bu], [Cq, Cz, Cy], D blocks`` of a plant with inputs ``[p; w; u]``, outputs ``[q; z; y]``.

    Parameters
    ----------
    P : control.StateSpace
        The generalized plant.
    n_p : int
        Number of uncertainty channels (first inputs and outputs).
    n_y, n_u : int
        Number of measurements (last outputs) and controls (last inputs).

    Returns
    -------
    A : ndarray
        State matrix.
    Bs : list of ndarray
        ``[Bp, Bw, Bu]``.
    Cs : list of ndarray
        ``[Cq, Cz, Cy]``.
    Ds : list of list of ndarray
        ``Ds[i][j]``: rows (q, z, y)[i], columns (p, w, u)[j] of D.

    Raises
    ------
    SynthesisError
        If no exogenous input or error is left besides the other channels.
    """
    A, B, C, D = abcd(P)
    n_w = P.ninputs - n_p - n_u
    n_z = P.noutputs - n_p - n_y
    if n_w < 1 or n_z < 1 or min(n_p, n_y, n_u) < 0:
        raise SynthesisError(
            f"generalized plant has {P.ninputs} inputs and {P.noutputs} outputs: no room for exogenous inputs and "
            f"errors besides {n_p} uncertainty channels, {n_u} controls and {n_y} measurements"
        )
    ci = np.cumsum([0, n_p, n_w, n_u])
    ro = np.cumsum([0, n_p, n_z, n_y])
    Bs = [B[:, ci[k]:ci[k + 1]] for k in range(3)]
    Cs = [C[ro[k]:ro[k + 1]] for k in range(3)]
    Ds = [[D[ro[i]:ro[i + 1], ci[j]:ci[j + 1]] for j in range(3)] for i in range(3)]
    return A, Bs, Cs, Ds


def filter_states(A: np.ndarray, Cq: np.ndarray, tol: float) -> np.ndarray:
    """States the uncertainty output q depends on: the backward closure of ``supp(C_q)`` in A's graph.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix.
    Cq : ndarray, shape (n_p, n)
        Output matrix of the uncertainty channels.
    tol : float
        Entries of magnitude up to ``tol`` count as zero.

    Returns
    -------
    ndarray of int
        Sorted indices of those states.
    """
    n = A.shape[0]
    inside = np.zeros(n, dtype=bool)
    if Cq.size:
        inside |= np.any(np.abs(Cq) > tol, axis=0)
    big = np.abs(A) > tol
    for _ in range(n):  # each pass adds at least one state or stops
        grow = np.any(big[inside], axis=0) & ~inside  # x_j drives some x_i already inside
        if not grow.any():
            break
        inside |= grow
    return np.flatnonzero(inside)


# Relative sizes of the regularizing channels of a singular problem's reference point (:func:`_regularized`),
# tried in turn until the Riccati synthesis of the regularized problem succeeds.
REGULARIZATION = (1e-6, 1e-4, 1e-2)


def _pow2(x: np.ndarray) -> np.ndarray:
    return 2.0 ** np.round(np.log2(np.maximum(x, 1e-300)))


def prepare(P: ct.StateSpace, n_p: int, n_y: int, n_u: int, *, reference: bool = True,
            time_scale: float | str = "auto", blocks=None) -> ScaledPlant:
    """Balance, partition (Theorem 2's structure checked) and scale ``P`` for the LMIs.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs ``[p; w; u]``, outputs ``[q; z; y]``.
    n_p : int
        Number of uncertainty channels (0 for the nominal problem).
    n_y, n_u : int
        Number of measurements and controls.
    reference : bool
        Balance with the bounded-real solution of a Riccati reference controller (step 2).
    time_scale : float or "auto"
        ``w_s`` (rad/s); ``"auto"`` takes a tenth of the fastest pole.
    blocks : sequence of (size, kind), optional
        Uncertainty blocks for the channel scaling (default: one real repeated scalar).

    Returns
    -------
    ScaledPlant
        The partitioned, scaled plant and the scalings to undo on the controller.

    Raises
    ------
    SynthesisError
        If the plant has no states, ``D_yu != 0``, or (with uncertainty channels)
        the uncertainty is not confined to a stable filter that neither u nor
        the plant states drive.
    """
    A, (Bp, Bw, Bu), (Cq, Cz, Cy), Dm = split(P, n_p, n_y, n_u)
    n = A.shape[0]
    if n == 0:
        raise SynthesisError("the generalized plant has no states; use a static gain design instead")
    if np.any(Dm[2][2] != 0):
        raise SynthesisError("the LMI synthesis assumes D_yu = 0 (strictly proper measurement path); "
                             "make the plant strictly proper or absorb D_yu into the controller")
    # 1. Control columns and measurement rows to unit norm (powers of two: exact).
    u_scale = 1.0 / _pow2(np.linalg.norm(np.vstack([Bu, Dm[0][2], Dm[1][2]]), axis=0))
    y_scale = _pow2(np.linalg.norm(np.hstack([Cy, Dm[2][0], Dm[2][1]]), axis=1))
    B = np.hstack([Bp, Bw, Bu * u_scale])
    C = np.vstack([Cq, Cz, Cy / y_scale[:, None]])
    # Diagonal state scaling keeps zero patterns, so the filter partition survives it.
    _, A, B, C, _ = slycot.tb01id(n, B.shape[1], C.shape[0], 0.0, A.copy(), B.copy(), C.copy(), job="A")
    n_w, n_z = Bw.shape[1], Cz.shape[0]
    Bp, Bw, Bu = B[:, :n_p], B[:, n_p:n_p + n_w], B[:, n_p + n_w:]
    Cq, Cz, Cy = C[:n_p], C[n_p:n_p + n_z], C[n_p + n_z:]
    D = {
        "qp": Dm[0][0], "qw": Dm[0][1], "qu": Dm[0][2] * u_scale,
        "zp": Dm[1][0], "zw": Dm[1][1], "zu": Dm[1][2] * u_scale,
        "yp": Dm[2][0] / y_scale[:, None], "yw": Dm[2][1] / y_scale[:, None],
    }
    tol = 1e-13 * max(np.abs(A).max(), 1.0)
    if n_p:
        f = _check_filter_structure(A, Bu, Cq, D["qu"], tol)
    else:
        f = np.zeros(0, dtype=int)
    perm = np.concatenate([np.setdiff1d(np.arange(n), f), f])
    n1 = n - f.size
    A = A[np.ix_(perm, perm)]
    Bp, Bw, Bu = Bp[perm], Bw[perm], Bu[perm]
    Cq, Cz, Cy = Cq[:, perm], Cz[:, perm], Cy[:, perm]
    # Entries below the structural tolerance are zero by the construction of the partition.
    A[n1:, :n1] = 0.0
    Bu[n1:] = 0.0
    Cq[:, :n1] = 0.0
    parts = Parts(A, Bp, Bw, Bu, Cq, Cz, Cy, D["qp"], D["qw"], D["zp"], D["zw"], D["zu"], D["yp"], D["yw"], n1)
    return _balance_and_scale(parts, u_scale, y_scale, reference, time_scale, blocks)


def _check_filter_structure(A, Bu, Cq, Dqu, tol) -> np.ndarray:
    if np.any(np.abs(Dqu) > 1e-13 * max(np.abs(Dqu).max(), 1.0)):
        raise SynthesisError("the uncertainty output q depends directly on the control (D_qu != 0); Theorem 2 "
                             "needs the uncertainty inside the disturbance filter only")
    f = filter_states(A, Cq, tol)
    if f.size == 0:
        raise SynthesisError("the uncertainty channels see no states; nothing is uncertain (check the interconnection)")
    if Bu.size and np.abs(Bu[f]).max() > 1e-13 * max(np.abs(Bu).max(), 1.0):
        raise SynthesisError(
            "the uncertainty output q depends on the control input (a state that q sees is driven by u); "
            "Theorem 2 applies only when delta sits in a disturbance filter that neither u nor the plant drives"
        )
    worst = float(np.max(np.linalg.eigvals(A[np.ix_(f, f)]).real))
    if not worst < 0:
        raise SynthesisError(f"the disturbance filter is not stable (pole with real part {worst:.3g}); "
                             "Theorem 2 needs a stable filter: add damping (zeta > 0)")
    return f


def nominal_system(parts: Parts) -> ct.StateSpace:
    """The ``w, u -> z, y`` part of the partitioned plant (uncertainty channels open: delta = 0).

    Parameters
    ----------
    parts : Parts
        The partitioned plant.

    Returns
    -------
    control.StateSpace
        Inputs ``[w; u]``, outputs ``[z; y]`` (``D_yu = 0``).
    """
    n_u, n_y = parts.Bu.shape[1], parts.Cy.shape[0]
    return state_space(parts.A, np.hstack([parts.Bw, parts.Bu]), np.vstack([parts.Cz, parts.Cy]),
                       np.block([[parts.Dzw, parts.Dzu], [parts.Dyw, np.zeros((n_y, n_u))]]))


def _reference_point(parts: Parts):
    """``(gamma, X, Y, L, M)`` of a Riccati controller of the nominal problem, or None if there is none."""
    n_u, n_y = parts.Bu.shape[1], parts.Cy.shape[0]
    nominal = nominal_system(parts)
    for eps in REGULARIZATION:
        regular = _regularized(nominal, n_y, n_u, eps)
        point = _reference_at(parts, regular)
        if point is not None or regular is nominal:  # a regular problem has one try
            return point
    return None


def _reference_at(parts: Parts, regular: ct.StateSpace):
    n = parts.n
    n_u, n_y = parts.Bu.shape[1], parts.Cy.shape[0]
    try:
        ref = hinf_synthesis(regular, n_y, n_u, "optimal", gamma_margin=0.05, check=False, gamma_tolerance=1e-2)
        K = ref.controller
        if K.nstates != n:
            return None
        gamma = 1.05 * ref.gamma
        # The regularized closed loop's solution also solves the original's (strict) bounded-real inequality,
        # and is positive definite where the original closed loop has unobservable modes (D21 = 0).
        Xcl = bounded_real_solution(lower_lft(regular, K, n_y, n_u), gamma)
        Xi = np.linalg.inv(Xcl)
        X, U, Y, V = Xcl[:n, :n], Xcl[:n, n:], Xi[:n, :n], Xi[:n, n:]
        Ak, Bk, Ck, Dk = abcd(K)
        # Scherer-Gahinet-Chilali variables of this point.
        L = U @ Bk + X @ parts.Bu @ Dk
        M = Ck @ V.T + Dk @ parts.Cy @ Y
    except (SynthesisError, np.linalg.LinAlgError, ValueError):
        return None
    return gamma, X, Y, L, M


def _regularized(nominal: ct.StateSpace, n_y: int, n_u: int, eps: float) -> ct.StateSpace:
    """A regular problem near a singular one, for the reference point only: ``[z; eps u]``, ``y + eps v``.

    The Riccati route needs ``D12`` of full column rank and ``D21`` of full row
    rank; the LMIs do not. A rank-deficient ``D12`` gets the error rows ``eps u``
    and a rank-deficient ``D21`` the noise columns ``eps v`` (u and y are scaled to
    unit norm before, so ``eps`` is relative). A controller of the regularized
    problem stabilizes the original one with a closed-loop norm no larger (the
    original channels are a part of the regularized ones), so its bounded-real
    solution is a point of the original LMIs: good enough to balance with.
    Regular problems are returned unchanged. The smaller ``eps``, the nearer the
    point is to the singular optimum, and the nearer the LMI solver gets to it:
    on the weighted-sensitivity problem of ``tests/test_lmi.py`` (D12 = 0) the
    LMI optimum came 1.6 %, 0.64 %, 0.24 % and 0.11 % above the exact one with
    eps = 1e-2, 1e-4, 1e-5 and 1e-6, against 3.5 % without a reference point.
    """
    A, B, C, D = abcd(nominal)
    n_w, n_z = B.shape[1] - n_u, C.shape[0] - n_y
    D12, D21 = D[:n_z, n_w:], D[n_z:, :n_w]
    tol = 1e-9 * max(1.0, np.abs(D).max())
    add_z = np.linalg.matrix_rank(D12, tol) < n_u if n_z else True
    add_w = np.linalg.matrix_rank(D21, tol) < n_y if n_w else True
    if not (add_z or add_w):
        return nominal
    nz2, nw2 = (n_u if add_z else 0), (n_y if add_w else 0)
    n = A.shape[0]
    B2 = np.hstack([B[:, :n_w], np.zeros((n, nw2)), B[:, n_w:]])
    C2 = np.vstack([C[:n_z], np.zeros((nz2, n)), C[n_z:]])
    D2 = np.zeros((n_z + nz2 + n_y, n_w + nw2 + n_u))
    D2[:n_z, :n_w], D2[:n_z, n_w + nw2:] = D[:n_z, :n_w], D12
    D2[n_z + nz2:, :n_w], D2[n_z + nz2:, n_w + nw2:] = D21, D[n_z:, n_w:]
    if add_z:
        D2[n_z:n_z + nz2, n_w + nw2:] = eps * np.eye(n_u)
    if add_w:
        D2[n_z + nz2:, n_w:n_w + nw2] = eps * np.eye(n_y)
    return state_space(A, B2, C2, D2)


def bounded_real_solution(cl: ct.StateSpace, gamma: float) -> np.ndarray:
    """Stabilizing solution of the bounded-real Riccati equation of ``cl`` at level gamma, scaled as the LMI's X.

    ``A'X + XA + (XB + C'D) R^-1 (B'X + D'C) + C'C = 0`` with ``R = gamma^2 I - D'D > 0``,
    divided by gamma (the LMIs carry ``J = diag(-gamma I, I/gamma)``).

    Parameters
    ----------
    cl : control.StateSpace
        A stable closed loop with H-infinity norm below ``gamma``.
    gamma : float
        The level.

    Returns
    -------
    ndarray, shape (n, n)
        The symmetric positive definite solution divided by gamma.

    Raises
    ------
    ValueError
        If ``gamma <= ||D||`` or the solution is not positive definite.
    """
    A, B, C, D = abcd(cl)
    R = gamma**2 * np.eye(B.shape[1]) - D.T @ D
    if np.min(np.linalg.eigvalsh(R)) <= 0:
        raise ValueError("gamma below ||D||")
    Q = C.T @ C
    # Modes that z does not see get X = 0 in the stabilizing solution (singular problems: the plant's modes
    # behind D21 = 0). Outputs sqrt(delta) x added in growing sizes make X positive definite; the level has
    # the slack of the reference point's margin.
    scale = max(float(np.abs(Q).max()), 1e-300)
    for delta in (0.0, 1e-8, 1e-6, 1e-4):
        try:
            X = sla.solve_continuous_are(A, B, Q + delta * scale * np.eye(A.shape[0]), -R, s=C.T @ D) / gamma
        except (np.linalg.LinAlgError, ValueError):
            continue
        X = (X + X.T) / 2
        if np.all(np.isfinite(X)) and np.min(np.linalg.eigvalsh(X)) > 1e-12 * np.abs(X).max():
            return X
    raise ValueError("bounded-real solution not positive definite")


def balancing(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T, T^-1`` with ``T' X T = T^-1 Y T^-T = Sigma`` (square-root balancing of two positive definite matrices).

    Parameters
    ----------
    X, Y : ndarray, shape (n, n)
        Symmetric positive definite matrices.

    Returns
    -------
    T : ndarray, shape (n, n)
        The balancing transformation.
    T_inv : ndarray, shape (n, n)
        Its inverse.
    """
    Lo = np.linalg.cholesky((X + X.T) / 2)
    Lc = np.linalg.cholesky((Y + Y.T) / 2)
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    return Lc @ Vt.T / np.sqrt(s), (U / np.sqrt(s)).T @ Lo.T


def _balance_and_scale(parts: Parts, u_scale, y_scale, reference: bool, time_scale, blocks) -> ScaledPlant:
    n, n1 = parts.n, parts.n1
    notes = []
    ref = _reference_point(parts) if reference else None
    T = Ti = np.eye(n)
    if ref is not None:
        gamma_ref, X, Y, L, M = ref
        try:
            T, Ti = np.zeros((n, n)), np.zeros((n, n))
            for blk in (slice(0, n1), slice(n1, n)):
                if blk.stop > blk.start:
                    T[blk, blk], Ti[blk, blk] = balancing(X[blk, blk], Y[blk, blk])
        except np.linalg.LinAlgError:
            ref, T, Ti = None, np.eye(n), np.eye(n)
    if ref is None:
        notes.append("no Riccati reference for the scaling (diagonal balancing only)")
    A = Ti @ parts.A @ T
    if time_scale == "auto":
        ws = float(np.max(np.abs(np.linalg.eigvals(A)))) / 10.0
        ws = ws if np.isfinite(ws) and ws > 0 else 1.0
    else:
        ws = float(time_scale)
    r = np.sqrt(ws)
    Bu = Ti @ parts.Bu / r
    Cy = parts.Cy @ T / r
    c_u = np.ones(Bu.shape[1])
    c_y = np.ones(Cy.shape[0])
    if ref is not None:
        # In the new coordinates L -> T' L / sqrt(ws), M -> M T^-T / sqrt(ws), X, Y -> Sigma.
        level = float(np.max(np.abs(T.T @ X @ T)))
        Lb, Mb = T.T @ L / r, M @ Ti.T / r
        # u = c_u u_new divides the rows of M by c_u; y_new = y / c_y multiplies the columns of L by c_y.
        c_u = _pow2(np.linalg.norm(Mb, axis=1) / level)
        c_y = 1.0 / _pow2(np.linalg.norm(Lb, axis=0) / level)
    Bp, Cq = Ti @ parts.Bp / r, parts.Cq @ T / r
    Cy = Cy / c_y[:, None]
    Dyp = parts.Dyp / c_y[:, None]
    # 5. Uncertainty channels: p_s = c p and q_s = c q keep p_s = delta q_s (c per channel of a scalar
    # block, one c per full block).
    c_pq = _pq_scale(A[n1:, n1:] / ws, Cq, parts.Dqw, blocks)
    new = Parts(
        A / ws, Bp / c_pq, Ti @ parts.Bw / r, Bu * c_u, Cq * c_pq[:, None], parts.Cz @ T / r, Cy,
        c_pq[:, None] * parts.Dqp / c_pq[None, :], c_pq[:, None] * parts.Dqw, parts.Dzp / c_pq, parts.Dzw,
        parts.Dzu * c_u, Dyp / c_pq, parts.Dyw / c_y[:, None], n1,
    )
    return ScaledPlant(new, u_scale * c_u, y_scale * c_y, ws, None if ref is None else ref[0], tuple(notes), c_pq)


def _pq_scale(A22: np.ndarray, Cq, Dqw, blocks) -> np.ndarray:
    """Scale of the uncertainty channels that makes the multiplier D of the solution O(1).

    With G cancelling the lossless part of the uncertainty, D is bounded by the
    decay of the filter states: the term ``q' D q`` must stay below
    ``-He(X22 A22)``, of size ``mu_f X22`` with ``mu_f`` the slowest decay rate of
    A22. Rows of C_q scaled to ``sqrt(mu_f)`` therefore put D at the level of
    the (balanced) Lyapunov variables. Balancing B_p against C_q instead puts D
    at 1e-12 for the spindle, below any strictness margin.
    """
    n_p = Cq.shape[0]
    if n_p == 0:
        return np.ones(0)
    mu_f = float(np.min(-np.linalg.eigvals(A22).real)) if A22.size else 1.0
    row = np.linalg.norm(np.hstack([Cq, Dqw]), axis=1)
    c = np.sqrt(max(mu_f, 1e-300)) / np.maximum(row, 1e-300)
    start = 0
    for size, kind in blocks or ((n_p, "real_scalar"),):
        if kind == "complex_full":  # a full block commutes only with scalars
            c[start:start + size] = np.exp(np.mean(np.log(c[start:start + size])))
        start += size
    return _pow2(c)
