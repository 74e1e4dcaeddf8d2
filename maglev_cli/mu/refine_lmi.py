"""Fallback for the mixed-mu upper bound where the D,G descent leaves a gap: the balanced LMI bound, certified.

Why it exists (issue 17): at the AMB spindle's nominal unbalance frequency with the paper's
damping zeta = 1e-5, the uncertainty channel of ``diag(I, I/gamma) M`` has eigenvalues about
``+-j r / zeta`` (3000 for r = 0.03): the real repeated block is far from any complex
destabilization only thanks to a G of the same size. The vectorized D,G descent
(:mod:`.upper`) stops at 0.94 - 1.21 there against a lower bound of 0.04, and the plain
Fan-Tits-Doyle LMI (:func:`.lmi_bound.lmi_mixed_upper`) does not even certify its top level
(the interior-point solver fails on the unbalanced matrix, condition number 1e7). With the
matrix first balanced by block scalings (Osborne on the block-norm matrix, rounded to powers
of two so the balanced matrix is exact in floating point; mu is unchanged by them) the same
LMI with full Hermitian D and G on the repeated block gives 0.041: tight.

The fallback is for small matrices at few frequencies (each LMI solve is a fraction of a
second for 16 x 12): :func:`refine_gaps` visits the frequencies whose upper bound stands more
than ``gap`` above its lower bound, largest first, and only those that can still set the peak
(above the largest lower bound of the grid), under a wall-time cap. The value kept at a
frequency is the smaller of the descent's and the LMI's certified bound, where the LMI's bound
is recomputed from the solver's D, G by an eigenvalue test in numpy with an allowance for
rounding (:func:`certified_level`): a solver's status is never taken as the certificate.

Written here rather than in a library: no maintained Python package computes mixed-mu
bounds (python-control has none; cvxpy is the LMI layer and Clarabel the solver used).
"""

from __future__ import annotations

import time

import cvxpy as cp
import numpy as np

from maglev_cli.mu.lmi_bound import fan_tits_doyle_lmi
from maglev_cli.uncertainty import BlockStructure

# The allowance for rounding in the eigenvalue test: this many unit roundoffs times the size
# and the magnitude of the terms of the LMI (a generous constant: the test is one Hermitian
# eigenvalue problem of a product of three matrices).
_ROUNDING_ULPS = 2.0


def balance_scalings(M: np.ndarray, structure: BlockStructure, sweeps: int = 20) -> np.ndarray:
    """Per-block scalings ``s`` (powers of two) that balance the block norms of ``S_z M S_w^-1``.

    Osborne's iteration on ``N_ij = ||M[z_i, w_j]||_F``: ``s_i^4 = sum_j N_ji^2 s_j^2 /
    sum_j N_ij^2 / s_j^2`` (the minimizer of ``sum_ij (s_i N_ij / s_j)^2`` in ``s_i``). Block
    scalings commute with every Delta of the structure, so mu is unchanged.

    Parameters
    ----------
    M : ndarray, complex, shape (n_z, n_w)
        The matrix at one frequency.
    structure : BlockStructure
        Its block structure.
    sweeps : int
        Coordinate sweeps.

    Returns
    -------
    ndarray, shape (n_blocks,)
        Positive powers of two, the last block's 1.
    """
    zs, ws = structure.z_slices(), structure.w_slices()
    nb = len(structure.blocks)
    N2 = np.array([[np.sum(np.abs(M[zs[i], ws[j]]) ** 2) for j in range(nb)] for i in range(nb)])
    np.fill_diagonal(N2, 0.0)
    s = np.ones(nb)
    tiny = 1e-300
    for _ in range(sweeps):
        for i in range(nb):
            num = float(N2[:, i] @ s**2)
            den = float(N2[i, :] @ (1.0 / s**2))
            if num > tiny and den > tiny:
                s[i] = (num / den) ** 0.25
        s = s / s[-1]
    return np.exp2(np.round(np.log2(np.clip(s, 2.0**-60, 2.0**60))))


def _scaled(M: np.ndarray, structure: BlockStructure, s: np.ndarray) -> np.ndarray:
    sz = np.concatenate([np.full(sl.stop - sl.start, v) for sl, v in zip(structure.z_slices(), s)])
    sw = np.concatenate([np.full(sl.stop - sl.start, v) for sl, v in zip(structure.w_slices(), s)])
    return sz[:, None] * M / sw[None, :]  # exact: powers of two


def certified_level(M: np.ndarray, Dz: np.ndarray, Dw: np.ndarray, G: np.ndarray) -> float:
    """The smallest beta at which the Fan-Tits-Doyle inequality is proven at the given scalings, rounding included.

    ``Z(beta) = beta^2 Dw - M^H Dz M - j (G M - M^H G^H)`` positive definite proves ``mu(M) <= beta``
    for any Hermitian positive definite ``Dz, Dw`` of the block structure's D form and Hermitian
    ``G`` on the real blocks. The level is estimated from the generalized eigenvalue and then
    proven: ``Z`` is formed in floating point, and its smallest eigenvalue must exceed the
    elementwise rounding bound of its formation (``gamma_k |beta^2 Dw| + |M|^T |Dz| |M| + 2 |G| |M|``
    in the 2-norm, Weyl) plus the eigensolver's own error. The terms cancel to the relative
    precision zeta / r at the AMB spindle's resonance, so this test, not the solver's status,
    decides.

    Parameters
    ----------
    M : ndarray, complex, shape (n_z, n_w)
    Dz, Dw : ndarray, shape (n_z, n_z), (n_w, n_w)
        The D scalings (Hermitian, positive definite).
    G : ndarray, shape (n_w, n_z)
        The G scaling (zero outside the real blocks).

    Returns
    -------
    float
        The proven level; ``inf`` if none is proven (``Dw`` not positive definite, values not finite).
    """
    M = np.asarray(M, complex)
    Dz = (np.asarray(Dz) + np.asarray(Dz).conj().T) / 2
    Dw = (np.asarray(Dw) + np.asarray(Dw).conj().T) / 2
    G = np.asarray(G)
    if not (np.all(np.isfinite(M)) and np.all(np.isfinite(Dz)) and np.all(np.isfinite(Dw)) and np.all(np.isfinite(G))):
        return float("inf")
    ev, V = np.linalg.eigh(Dw)
    if ev.min() <= 0:
        return float("inf")
    MH = M.conj().T
    H = MH @ Dz @ M + 1j * (G @ M - MH @ G.conj().T)
    H = (H + H.conj().T) / 2
    W = V / np.sqrt(ev)[None, :]  # about Dw^-1/2, for the estimate only
    beta2 = max(float(np.linalg.eigvalsh(W.conj().T @ H @ W).max()), 0.0)
    n = M.shape[0] + M.shape[1]
    u = _ROUNDING_ULPS * n * np.finfo(float).eps
    absM = np.abs(M)
    terms = np.linalg.norm(absM.T @ np.abs(Dz) @ absM + 2 * np.abs(G) @ absM, 2)
    absDw = np.linalg.norm(np.abs(Dw), 2)
    for _ in range(6):
        # a level whose margin beta^2 lambda_min(Dw) - lambda_max(H-part) covers the rounding bound
        extra = u * (terms + beta2 * absDw) / ev.min()
        level2 = beta2 * (1 + 4 * u) + 2 * extra
        Z = level2 * Dw - H
        Z = (Z + Z.conj().T) / 2
        bound = u * (terms + level2 * absDw) + u * np.linalg.norm(Z, 2)
        if np.linalg.eigvalsh(Z).min() > bound:
            return float(np.sqrt(level2))
        beta2 = level2 * 2 + u  # not proven: a level with more margin
    return float("inf")


class _BalancedLMI:
    """The Fan-Tits-Doyle LMI of one balanced matrix, compiled once for its levels (full D, G on repeated blocks)."""

    def __init__(self, M: np.ndarray, structure: BlockStructure, scale_bound: float = 1e6):
        self.M = M
        self.problem, self.beta2, self.Dz, self.Dw, self.G = fan_tits_doyle_lmi(M, structure, scale_bound=scale_bound)
        self.best, self.scalings = float("inf"), None  # the best proven level and its (Dz, Dw, G)

    def level(self, beta: float, time_limit: float) -> float:
        """Certified bound from the solver's scalings at level ``beta`` (``inf`` when not solved)."""
        self.beta2.value = beta**2
        try:
            self.problem.solve(solver=cp.CLARABEL, time_limit=max(time_limit, 0.1))
        except cp.error.SolverError:
            return float("inf")
        if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return float("inf")  # an inaccurate point may still pass the eigenvalue test below

        def val(x):
            return np.asarray(x.value) if isinstance(x, cp.Expression) else np.asarray(x)

        try:
            scal = (val(self.Dz), val(self.Dw), val(self.G))
            b = certified_level(self.M, *scal)
        except (TypeError, ValueError, np.linalg.LinAlgError):
            return float("inf")
        if b < self.best:
            self.best, self.scalings = b, scal
        return b


def balanced_lmi_upper(M: np.ndarray, structure: BlockStructure, *, target: float, hi: float,
                       rtol: float = 1e-2, iters: int = 8, time_cap_s: float = 10.0,
                       with_certificate: bool = False):
    """Certified mixed-mu upper bound of one matrix by the LMI on its balanced form.

    First the level ``target`` (where a bound is good enough, e.g. the grid's largest lower
    bound); if that is not certified, a bisection between ``target`` and ``hi``.

    Parameters
    ----------
    M : ndarray, complex, shape (n_z, n_w)
        The matrix at one frequency.
    structure : BlockStructure
        Its block structure (real blocks get G).
    target : float
        The level tried first.
    hi : float
        The bound already known (the descent's); the result is returned only when below it.
    rtol : float
        Relative width at which the bisection stops.
    iters : int
        Bound on the number of bisection steps.
    time_cap_s : float
        Wall-time budget for this matrix (checked between solves, and each solve's time limit).

    with_certificate : bool
        Also return the certificate ``(s, Dz, Dw, G)``: the balancing scalings and the LMI's
        scalings in the balanced coordinates (None when nothing was proven).

    Returns
    -------
    float or (float, tuple)
        The smallest certified level found (:func:`certified_level` at the solver's scalings,
        in the balanced coordinates: a congruence of the unbalanced inequality), or ``inf``.
    """
    t0 = time.perf_counter()
    s = balance_scalings(M, structure)
    lmi = _BalancedLMI(_scaled(np.asarray(M, complex), structure, s), structure)

    def left() -> float:
        return time_cap_s - (time.perf_counter() - t0)

    best = lmi.level(target, left())
    if best > target * (1 + rtol):
        lo, up = target, min(best, hi)
        for _ in range(iters):
            if up - lo <= rtol * up or left() <= 0:
                break
            mid = 0.5 * (lo + up)
            b = lmi.level(mid, left())
            if b < np.inf:
                up = min(up, max(b, mid))
            else:
                lo = mid
    best = lmi.best
    if not with_certificate:
        return best
    return best, (None if lmi.scalings is None else (s, *lmi.scalings))


def reuse_certificate(M: np.ndarray, structure: BlockStructure, certificate) -> float:
    """The level that another frequency's certificate proves for ``M`` (D, G scalings are valid at any frequency).

    Parameters
    ----------
    M : ndarray, complex, shape (n_z, n_w)
        The matrix at this frequency.
    structure : BlockStructure
        Its block structure.
    certificate : tuple
        ``(s, Dz, Dw, G)`` from :func:`balanced_lmi_upper` (``with_certificate=True``).

    Returns
    -------
    float
        :func:`certified_level` of ``M`` balanced by its own scalings, with the certificate's
        scalings carried over by the (exact, power-of-two) ratio of the balancings.
    """
    s_old, Dz, Dw, G = certificate
    s = balance_scalings(M, structure)
    q = s_old / s
    qz = np.concatenate([np.full(sl.stop - sl.start, v) for sl, v in zip(structure.z_slices(), q)])
    qw = np.concatenate([np.full(sl.stop - sl.start, v) for sl, v in zip(structure.w_slices(), q)])
    return certified_level(_scaled(np.asarray(M, complex), structure, s), qz[:, None] * Dz * qz[None, :],
                           qw[:, None] * Dw * qw[None, :], qw[:, None] * G * qz[None, :])


def refine_gaps(M_omega: np.ndarray, structure: BlockStructure, upper: np.ndarray, lower: np.ndarray, *,
                gap: float = 0.05, max_size: int = 40, max_points: int = 6,
                time_cap_s: float = 20.0) -> tuple[np.ndarray, int]:
    """Replace loose upper bounds that could set the peak by the balanced LMI bound where it is lower.

    Frequencies are visited largest upper bound first while their relative gap
    ``(upper - lower) / upper`` exceeds ``gap`` and their upper bound exceeds the grid's largest
    lower bound (below it, a frequency cannot set the peak); each is given the level
    ``max(largest lower bound, its own lower bound (1 + gap))`` first.

    Parameters
    ----------
    M_omega : ndarray, complex, shape (n_z, n_w, F)
        The matrices seen by Delta.
    structure : BlockStructure
        Block structure (with real blocks; without, the complex bound is exact enough and nothing is done).
    upper, lower : array_like, shape (F,)
        The bounds per frequency (not modified).
    gap : float
        Relative gap above which a frequency is refined.
    max_size : int
        Largest ``n_z + n_w`` handled (the LMI's cost grows as the sixth power of the size).
    max_points : int
        Largest number of LMI solves (bisections); frequencies proven by an earlier solve's scalings
        do not count.
    time_cap_s : float
        Wall-time budget over all frequencies (the points left when it runs out keep the descent's value).

    Returns
    -------
    upper : ndarray, shape (F,)
        The bounds with the refined values (each a certified upper bound no larger than before).
    changed : int
        Number of frequencies whose value was lowered.
    """
    upper = np.array(upper, dtype=float, copy=True)
    lower = np.asarray(lower, dtype=float)
    M_omega = np.asarray(M_omega)
    if not any(b.is_real for b in structure.blocks) or sum(M_omega.shape[:2]) > max_size or upper.size == 0:
        return upper, 0
    t0 = time.perf_counter()
    floor = float(np.max(lower))
    changed = 0
    tried = np.zeros(upper.size, dtype=bool)
    certificates: list = []
    for _ in range(upper.size):
        if len(certificates) >= max_points:
            break
        left = time_cap_s - (time.perf_counter() - t0)
        cand = np.flatnonzero(~tried & (upper > floor * (1 + 1e-3)) & (upper - lower > gap * upper))
        if cand.size == 0 or left <= 0:
            break
        k = int(cand[np.argmax(upper[cand])])
        tried[k] = True
        target = max(floor, lower[k] * (1 + gap), 1e-12)
        # a neighbour's certificate first (a numpy eigenvalue test instead of an LMI solve): the descent's
        # loose points come in clusters (the spindle: dozens of refined points at the filter's frequency)
        b = min([reuse_certificate(M_omega[:, :, k], structure, c) for c in certificates], default=np.inf)
        if not b <= target:
            b2, cert = balanced_lmi_upper(M_omega[:, :, k], structure, target=target, hi=float(upper[k]),
                                          time_cap_s=left, with_certificate=True)
            if cert is not None:
                certificates.append(cert)
            b = min(b, b2)
        if b < upper[k]:
            upper[k] = max(b, lower[k])
            changed += 1
    return upper, changed
