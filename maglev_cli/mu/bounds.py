"""Bounds on the structured singular value mu, vectorized over frequency.

For a matrix ``M`` (``z = M w``) and a block-diagonal structure ``Delta``
(``w = Delta z``), ``mu(M) = 1 / min{sigma_max(Delta) : det(I - M Delta) = 0}``.
mu itself is NP-hard; we compute an upper bound from scalings and a lower bound
from a structured perturbation that makes ``I - M Delta`` singular, at every
frequency of a grid at once.  This module is the public entry point; the work
is done in

- :mod:`.mu_upper`: complex D-scaled bound (Doyle 1982) and the mixed D,G bound
  (Fan, Tits and Doyle 1991, IEEE TAC 36(1)), minimized by the batched
  quasi-Newton descent of :mod:`.mu_descent`, then a neighbour polish of the
  mixed bound (a frequency more than 1 % above the smaller of its grid
  neighbours restarts from their D, G scalings; the minimum is kept);
- :mod:`.mu_lower`: the power iteration of Packard and Doyle (1993, "The complex
  structured singular value", Automatica 29(1), sec. 9), with every bound
  certified by the structured ``Delta`` it returns;
- :mod:`.mu_real`: the real-block part of the lower bound (Newton steps onto a
  real eigenvalue and projected ascent, after Young and Doyle 1997, IEEE TAC 42(1));
- :mod:`.mu_common`: block-structure layout and small shared helpers.

Repeated scalar blocks (``delta I_r``, r > 1) get a full Hermitian positive
definite D block, and repeated real blocks a full Hermitian G block, inside the
upper bounds (:mod:`.mu_shapes`): one scalar per block can be far from tight
(a real ``delta I_2`` on a rotation has mu = 0, but every scalar D, G gives 1).
The result still reports one scalar per block (see ``MuBoundsResult``).

Structures with many blocks (``common.MANY_BLOCKS``, 8, and no repeated scalar)
take settings for large matrices, where the O(n^3) decompositions and not Python
overhead are the cost: the complex descent (:mod:`.complex_descent`) with a shorter
schedule and a per-step test of 1e-4, its objective from a per-frequency subspace of
the top eigenvectors of ``A^H A`` (Chebyshev-filtered subspace iteration, O(n^2 k) per
evaluation instead of a full O(n^3) eigendecomposition, from 32 rows on), the bound an
exact SVD at the returned D; and a lower bound certified from the power iteration's
tracked eigenpair, refined by grid continuation only (:mod:`.mu_lower`).  64 blocks
on 300 frequencies (``bench/mu_blocks.py``): half the time of the full-eigh descent,
the upper bound within 7e-4 of it; the gap left (up to 6 %) is that of the D-scaled
bound itself (``bench/mu_blocks.py --diagnose``).

Why our own code: python-control has no mu; the Python packages that do (for
example dkpy) solve one cvxpy LMI per frequency, far too slow for dense grids
inside a D-K loop, and give no certified worst-case perturbation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from maglev_cli.errors import AnalysisError
from maglev_cli.uncertainty import Block, BlockStructure
from maglev_cli.mu.common import Layout, many_blocks
from maglev_cli.mu.complex_descent import many_block_upper
from maglev_cli.mu.lower import initial_lower, refine_lower
from maglev_cli.mu.upper import complex_upper, mixed_upper

__all__ = ["MuBoundsResult", "mu_bounds"]


@dataclass(frozen=True)
class MuBoundsResult:
    """Upper and lower bounds on mu over a frequency grid.

    Attributes
    ----------
    upper : ndarray, shape (F,)
        Upper bound: the exact ``sigma_max(D_z M D_w^-1)`` at ``d_scales`` (complex
        structures), or the smaller of that and the mixed D,G bound.
    lower : ndarray, shape (F,)
        Certified lower bound, ``1 / sigma_max(delta_worst)``; 0 where no
        destabilizing perturbation was found.
    d_scales : ndarray, shape (n_blocks, F)
        Positive ``d_j`` per block, last block 1.  ``D_z = diag(d_j I_{n_z,j})``,
        ``D_w = diag(d_j I_{n_w,j})``; the complex bound is
        ``sigma_max(D_z M D_w^-1)`` at these ``d``.  Where the mixed bound is
        tighter, these are its ``d`` (see ``g_scales``).  For a repeated scalar
        block the bound itself used a full block ``T_j`` (``X_j = T_j^H T_j``) and
        ``d_j = |det T_j|^(1/r)``, the geometric mean of the eigenvalues of
        ``X_j^(1/2)``: a summary, so with repeated blocks ``sigma_max`` at these
        ``d`` (``scaled``) can exceed ``upper``.
    g_scales : ndarray, shape (n_blocks, F)
        Real ``g_j`` of the mixed bound (zero on complex blocks, and everywhere
        the mixed bound did not improve on the complex one).  With
        ``G = diag(g_j I)`` placed like ``M`` (n_z x n_w) and ``A = D_z M D_w^-1 / upper``:
        ``sigma_max((A - j G) (I + G^T G)^(-1/2)) <= 1``, equivalently
        ``A^H A + j (G^T A - A^H G) <= I``.  Where the mixed bound proves
        ``upper == 0`` (no real perturbation destabilizes), ``A`` is undefined and
        ``g_scales`` holds the unnormalized ``G`` of ``H = D M D^-1`` with
        ``H^H H + j (G^T H - H^H G) < 0``.  For a repeated real block the bound used
        a full Hermitian ``G'_j`` and ``g_j`` is its mean eigenvalue (normalized the
        same way); the certificate above then holds only with the full blocks.
    delta_worst : ndarray, shape (n_w, n_z, F), complex
        Structured perturbation with ``det(I - M delta_worst) = 0`` and
        ``sigma_max(delta_worst) = 1 / lower`` (zeros where ``lower == 0``).
    omega : ndarray or None, shape (F,)
        Frequencies (rad/s) when given.
    structure : BlockStructure
        The block structure the bounds refer to.
    mixed_improved : ndarray of bool, shape (F,)
        True where the mixed (D,G) bound is below the complex (D) bound.
    """

    upper: np.ndarray
    lower: np.ndarray
    d_scales: np.ndarray
    g_scales: np.ndarray
    delta_worst: np.ndarray
    structure: BlockStructure
    omega: np.ndarray | None = None
    mixed_improved: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def peak_index(self) -> int:
        """Grid index of the largest upper bound."""
        return int(np.argmax(self.upper))

    @property
    def peak_upper(self) -> float:
        """Largest upper bound over the grid."""
        return float(self.upper[self.peak_index])

    @property
    def peak_lower(self) -> float:
        """Largest lower bound over the grid (a certified lower bound on the peak of mu)."""
        return float(np.max(self.lower))

    @property
    def peak_omega(self) -> float:
        """Frequency of the largest upper bound (rad/s); needs ``omega``."""
        if self.omega is None:
            raise AnalysisError("peak_omega: the bounds were computed without omega; pass omega= to mu_bounds")
        return float(self.omega[self.peak_index])

    @property
    def gap(self) -> np.ndarray:
        """Relative gap ``(upper - lower) / upper`` per frequency (0 where upper is 0)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            g = (self.upper - self.lower) / self.upper
        return np.where(self.upper > 0, g, 0.0)

    @property
    def peak_gap(self) -> float:
        """Relative gap between the peak upper bound and the peak lower bound."""
        return float((self.peak_upper - self.peak_lower) / self.peak_upper) if self.peak_upper > 0 else 0.0

    def scaled(self, M_omega: np.ndarray) -> np.ndarray:
        """``D_z M D_w^-1`` at the returned scalings, shape (n_z, n_w, F).

        Exact for structures without repeated scalar blocks; with them it uses the
        scalar summaries ``d_scales`` (see there), not the full blocks of the bound.

        Parameters
        ----------
        M_omega : array_like, complex, shape (n_z, n_w, F)
            The frequency response the bounds were computed for.

        Returns
        -------
        ndarray, complex, shape (n_z, n_w, F)
            ``D_z M D_w^-1`` at ``d_scales``.
        """
        lay = Layout(self.structure)
        dz = (lay.Ez @ self.d_scales)[:, None, :]
        dw = (lay.Ew @ self.d_scales)[None, :, :]
        return dz * np.asarray(M_omega).reshape(lay.nz, lay.nw, -1) / dw


def mu_bounds(
    M_omega: np.ndarray,
    structure: BlockStructure,
    *,
    omega: np.ndarray | None = None,
    tol: float = 1e-6,
    max_iter: int = 200,
    mixed: bool = True,
) -> MuBoundsResult:
    """Upper and lower bounds on mu of ``M`` at every frequency.

    Parameters
    ----------
    M_omega : array_like, complex, shape (n_z, n_w, F) or (n_z, n_w)
        Frequency response of the matrix seen by Delta (``z = M w``); a 2-D
        array is one frequency.
    structure : BlockStructure
        Block structure of Delta; ``structure.n_z`` rows and ``structure.n_w``
        columns of ``M``.
    omega : array_like, shape (F,), optional
        Frequencies (rad/s), stored in the result for reporting.
    tol : float
        Relative tolerance of the scaling optimization and of the power iteration.
    max_iter : int
        Iteration bound per optimization stage and for the power iteration.
    mixed : bool
        Compute the mixed (D,G) upper bound when the structure has real blocks;
        otherwise real blocks get the complex bound (valid, more conservative).

    Returns
    -------
    MuBoundsResult

    Raises
    ------
    AnalysisError
        For non-finite input, a shape that does not match the structure, or a
        bad ``omega``.
    """
    M = _check_input(M_omega, structure, omega)  # (F, nz, nw)
    lay = Layout(structure)
    if tol <= 0 or max_iter < 1:
        raise AnalysisError(f"mu_bounds: need tol > 0 and max_iter >= 1, got tol={tol}, max_iter={max_iter}")
    F = M.shape[0]
    x, shapes, upper, start = (many_block_upper if many_blocks(lay) else complex_upper)(M, lay, tol, max_iter)
    # A first lower bound from the complex optimum tells the mixed bound where it
    # cannot improve (the complex bound is already tight) and when to stop early.
    lower, delta, vecs = initial_lower(M, lay, start, tol, max_iter)
    g = np.zeros((F, lay.nb))
    improved = np.zeros(F, dtype=bool)
    if lay.any_real and mixed:
        x, g, upper, improved = mixed_upper(M, lay, x, shapes, upper, tol, max_iter, lower=lower)
    lower, delta = refine_lower(M, lay, upper, lower, delta, vecs, tol, max_iter)
    # Bounds that are both valid cannot cross; if rounding makes them touch, keep
    # the certified lower bound and let the upper bound be at least it.
    upper = np.maximum(upper, lower)
    om = None if omega is None else np.asarray(omega, dtype=float).copy()
    return MuBoundsResult(
        upper=upper,
        lower=lower,
        d_scales=np.exp(x).T.copy(),
        g_scales=g.T.copy(),
        delta_worst=np.moveaxis(delta, 0, -1),
        structure=structure,
        omega=om,
        mixed_improved=improved,
    )


def compile_kernels() -> float:
    """Compile the numba kernels of the mixed bound now (``make setup`` runs this once).

    The first mixed-mu computation of an installation compiles the descent and tracking
    kernels (:mod:`maglev_cli.mu.compiled_descent`, :mod:`maglev_cli.mu.compiled_tracking`;
    about 45 s on the 2-core machine), and numba caches the machine code beside the
    modules; later processes load it.  This runs one small mixed problem (a real and a
    complex scalar block on 40 frequencies) so that the pause happens at set-up, not in
    a user's first design.

    Returns
    -------
    float
        Wall seconds taken (a fraction of a second when the cache was already there).
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    M = rng.standard_normal((2, 2, 40)) + 1j * rng.standard_normal((2, 2, 40))
    mu_bounds(M, BlockStructure.of([Block("q", "real_scalar"), Block("c", "complex_scalar")]))
    return time.perf_counter() - t0


def _check_input(M_omega, structure: BlockStructure, omega) -> np.ndarray:
    if not isinstance(structure, BlockStructure) or not structure.blocks:
        raise AnalysisError("mu_bounds: structure must be a non-empty BlockStructure")
    M = np.asarray(M_omega)
    if M.ndim == 2:
        M = M[:, :, None]
    if M.ndim != 3:
        raise AnalysisError(f"mu_bounds: M_omega must be shaped (n_z, n_w, F), got shape {M.shape}")
    if M.shape[:2] != (structure.n_z, structure.n_w):
        raise AnalysisError(
            f"mu_bounds: M_omega is {M.shape[0]}x{M.shape[1]} per frequency but the block structure needs "
            f"{structure.n_z}x{structure.n_w} (n_z x n_w); check the uncertainty channels of the closed loop"
        )
    if M.shape[2] == 0:
        raise AnalysisError("mu_bounds: M_omega has no frequencies")
    if not np.all(np.isfinite(M)):
        bad = np.flatnonzero(~np.all(np.isfinite(M), axis=(0, 1)))
        raise AnalysisError(
            f"mu_bounds: M_omega has NaN or inf at {bad.size} frequencies (first index {bad[0]}); "
            "the closed loop probably has a pole on the grid: move the grid or check stability"
        )
    if omega is not None:
        om = np.asarray(omega, dtype=float)
        if om.shape != (M.shape[2],) or not np.all(np.isfinite(om)):
            raise AnalysisError(f"mu_bounds: omega must be {M.shape[2]} finite frequencies, got shape {om.shape}")
    return np.ascontiguousarray(np.moveaxis(M, -1, 0).astype(complex))
