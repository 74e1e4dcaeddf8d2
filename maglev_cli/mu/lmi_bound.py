"""Mixed-mu upper bound at one frequency by its LMI (cvxpy), for polishing peaks and as a test reference.

Fan, Tits and Doyle (1991): ``mu(M) <= beta`` if there are scalings ``D > 0``
with the block structure (``d I`` on full blocks, a full Hermitian block on
repeated scalars) and ``G = G^H`` on the real blocks such that::

    M^H D_z M + j (G M - M^H G) - beta^2 D_w < 0.

For fixed beta this is an LMI in (D, G); beta is bisected. One solve takes tens
of milliseconds for the small matrices of these problems, so this is not the
frequency sweep (:mod:`.mu_upper` does that, vectorized, by descent); it is the
second opinion where the descent leaves a gap to the lower bound at a peak. The
returned bound is certified: the LMI is re-evaluated in numpy at the solver's
scalings and accepted only with a negative largest eigenvalue.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from maglev_cli.uncertainty import BlockStructure


def _selectors(structure: BlockStructure, n_z: int, n_w: int):
    out = []
    for b, zs, ws in zip(structure.blocks, structure.z_slices(), structure.w_slices()):
        Pz = np.zeros((zs.stop - zs.start, n_z))
        Pz[np.arange(Pz.shape[0]), np.arange(zs.start, zs.stop)] = 1.0
        Pw = np.zeros((ws.stop - ws.start, n_w))
        Pw[np.arange(Pw.shape[0]), np.arange(ws.start, ws.stop)] = 1.0
        out.append((b, Pz, Pw))
    return out


def fan_tits_doyle_lmi(M: np.ndarray, structure: BlockStructure, *, full_repeated: bool = True,
                       scale_bound: float = 1e6):
    """The Fan-Tits-Doyle feasibility LMI of one matrix, compiled once with its level as a parameter.

    Parameters
    ----------
    M : ndarray, complex, shape (n_z, n_w)
        The matrix seen by Delta at one frequency.
    structure : BlockStructure
        Its block structure (real blocks get G).
    full_repeated : bool
        Full Hermitian D and G on repeated scalar blocks (False: ``d I`` and ``g I``).
    scale_bound : float
        ``I <= D <= scale_bound I`` and ``|G| <= scale_bound``.

    Returns
    -------
    problem : cvxpy.Problem
        Feasibility of ``M^H D_z M + j (G M - M^H G^H) - beta^2 D_w < 0`` (a margin of 1e-9).
    beta2 : cvxpy.Parameter
        The level ``beta^2``, to set before each solve.
    Dz, Dw, G : cvxpy expressions (or constant arrays)
        The scalings, read after a solve (``.value``).
    """
    n_z, n_w = M.shape
    Dz = np.zeros((n_z, n_z))
    Dw = np.zeros((n_w, n_w))
    G = np.zeros((n_w, n_z))
    cons = []
    for b, Pz, Pw in _selectors(structure, n_z, n_w):
        rz = Pz.shape[0]
        if b.is_scalar and rz > 1 and full_repeated:
            X = cp.Variable((rz, rz), hermitian=True)
            cons += [X >> np.eye(rz), X << scale_bound * np.eye(rz)]
            Dz = Dz + Pz.T @ X @ Pz
            Dw = Dw + Pw.T @ X @ Pw
        else:
            x = cp.Variable()
            cons += [x >= 1.0, x <= scale_bound]
            Dz = Dz + x * (Pz.T @ Pz)
            Dw = Dw + x * (Pw.T @ Pw)
        if b.is_real:
            if rz > 1 and full_repeated:
                Gb = cp.Variable((rz, rz), hermitian=True)
                cons += [Gb << scale_bound * np.eye(rz), Gb >> -scale_bound * np.eye(rz)]
            else:
                g = cp.Variable()
                cons += [cp.abs(g) <= scale_bound]
                Gb = g * np.eye(rz)
            G = G + Pw.T @ Gb @ Pz
    MH = M.conj().T
    beta2 = cp.Parameter(nonneg=True)  # one compiled problem for every level
    Gh = G.H if isinstance(G, cp.Expression) else G.T
    L = MH @ Dz @ M + 1j * (G @ M - MH @ Gh) - beta2 * Dw
    problem = cp.Problem(cp.Minimize(0), cons + [(L + L.H) / 2 << -1e-9 * np.eye(n_w)])
    return problem, beta2, Dz, Dw, G


def lmi_mixed_upper(
    M: np.ndarray,
    structure: BlockStructure,
    *,
    full_repeated: bool = True,
    lo: float = 0.0,
    hi: float | None = None,
    iters: int = 30,
    rtol: float = 1e-4,
    scale_bound: float = 1e6,
) -> float:
    """Certified mixed-mu upper bound of one matrix ``M`` (n_z x n_w), or ``inf`` if no level up to ``hi`` is proven.

    Parameters
    ----------
    M : ndarray, complex, shape (n_z, n_w)
        The matrix seen by Delta at one frequency (``z = M w``).
    structure : BlockStructure
        Block structure of Delta (``structure.n_z`` rows, ``structure.n_w`` columns of ``M``).
    full_repeated : bool
        Full Hermitian D and G on repeated scalar blocks (False: ``d I`` and ``g I``, more conservative).
    lo, hi : float
        Bisection bracket (``hi`` defaults to just above ``sigma_max(M)``, always feasible with D = I, G = 0).
    iters, rtol : int, float
        At most ``iters`` bisection steps, stopping when ``hi - lo <= rtol hi``.
    scale_bound : float
        D is normalized to ``I <= D <= scale_bound I`` and ``|G| <= scale_bound``.

    Returns
    -------
    float
        The smallest bisected level ``beta`` at which the LMI was solved and its
        largest eigenvalue re-checked negative in numpy; ``inf`` if ``hi`` itself
        is not certified.
    """
    M = np.asarray(M, dtype=complex)
    prob, beta2, Dz, Dw, G = fan_tits_doyle_lmi(M, structure, full_repeated=full_repeated, scale_bound=scale_bound)
    MH = M.conj().T

    def certified(beta: float) -> bool:
        beta2.value = beta**2
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return False
        if prob.status != cp.OPTIMAL:
            return False
        Dzv = np.asarray(Dz.value) if isinstance(Dz, cp.Expression) else Dz
        Dwv = np.asarray(Dw.value) if isinstance(Dw, cp.Expression) else Dw
        Gv = np.asarray(G.value) if isinstance(G, cp.Expression) else G
        Lv = MH @ Dzv @ M + 1j * (Gv @ M - MH @ Gv.conj().T) - beta**2 * Dwv
        return bool(np.linalg.eigvalsh((Lv + Lv.conj().T) / 2).max() < 0
                    and np.linalg.eigvalsh((Dwv + Dwv.conj().T) / 2).min() > 0)

    hi = 1.001 * np.linalg.norm(M, 2) + 1e-12 if hi is None else float(hi)
    if not certified(hi):
        return float("inf")
    for _ in range(iters):
        if hi - lo <= rtol * hi:
            break
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if certified(mid) else (mid, hi)
    return hi


def polish_peaks(M_omega: np.ndarray, structure: BlockStructure, upper: np.ndarray, lower: np.ndarray, *,
                 gap: float = 0.05, max_points: int = 5) -> tuple[np.ndarray, int]:
    """Tighten the upper bound at its peaks where it stands more than ``gap`` above the lower bound.

    At most ``max_points`` times: take the frequency of the largest upper bound; if
    its relative gap exceeds ``gap``, replace the value by the certified LMI bound
    when that is lower, otherwise stop (the descent's value is then the LMI's
    optimum and the gap is the bounds' own). Returns the new upper bound and the
    number of frequencies changed.

    Parameters
    ----------
    M_omega : ndarray, complex, shape (n_z, n_w, F)
        Frequency response of the matrix seen by Delta.
    structure : BlockStructure
        Block structure of Delta.
    upper : array_like, shape (F,)
        Upper bound on mu per frequency (not modified; a copy is returned).
    lower : array_like, shape (F,)
        Lower bound on mu per frequency.
    gap : float
        Relative gap ``(upper - lower) / upper`` above which a peak is polished.
    max_points : int
        Largest number of LMI bounds computed.

    Returns
    -------
    upper : ndarray, shape (F,)
        The upper bound with the polished values.
    changed : int
        Number of LMI bounds that replaced a value.
    """
    upper = np.array(upper, dtype=float, copy=True)
    changed = 0
    for _ in range(max_points):
        k = int(np.argmax(upper))
        if not np.isfinite(upper[k]) or upper[k] <= 0 or (upper[k] - lower[k]) <= gap * upper[k]:
            break
        b = lmi_mixed_upper(M_omega[:, :, k], structure, lo=float(max(lower[k], 0.0)), hi=float(upper[k]), rtol=1e-4)
        if not b < upper[k] * (1 - 1e-4):
            break
        upper[k] = b
        changed += 1
    return upper, changed
