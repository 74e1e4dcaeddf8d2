"""Robust stability and performance of a closed loop by mu analysis.

Given the generalized plant (with its block structure) and a controller, the
closed loop ``M = F_l(P, K)`` is checked for internal stability, then mu
upper and lower bounds are computed on a dense frequency grid refined around
the peaks: for the whole structure (robust performance), for the
uncertainty blocks alone (robust stability), and the largest singular value
of the performance channel (nominal performance).
"""

from __future__ import annotations

from dataclasses import replace

import control as ct
import numpy as np

from maglev_cli.errors import AnalysisError
from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.results import VerificationResult
from maglev_cli.systems import (abcd, frequency_response, lower_lft, max_real_pole, sample_time, sigma_max,
                               state_space)
from maglev_cli.uncertainty import BlockStructure
from maglev_cli.mu.frequency import frequency_grid, refine_peaks
from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.lmi_bound import polish_peaks


def closed_loop(gp: GeneralizedPlant, K: ct.StateSpace) -> ct.StateSpace:
    """``F_l(P, K)`` of the generalized plant with controller K (u = K y).

    Parameters
    ----------
    gp : GeneralizedPlant
        The generalized plant.
    K : control.StateSpace
        Controller, ``u = K y``.

    Returns
    -------
    control.StateSpace
        The closed loop ``w -> z`` (uncertainty channels first).
    """
    return lower_lft(gp.system, K, gp.n_y, gp.n_u)


def loop_shaping_controller(gp: GeneralizedPlant, plant: ct.StateSpace, K: ct.StateSpace,
                            two_dof: bool = False) -> ct.StateSpace:
    """A loop-shaping controller in the generalized plant's convention (``u = K_gp y_gp``), for mu.

    Loop-shaping controllers are designed on the plant: one degree of freedom ``u = K (r - y)``, two
    ``u = K [r; y]``. Only the feedback part acts on the uncertainty: ``u = -K y``, or the y columns of
    the two-degree-of-freedom controller. The generalized plant measures either the plant output
    (``P22 = G``) or its negative (``e = -y``, ``P22 = -G``); which one is read off ``P22`` itself.

    Parameters
    ----------
    gp : GeneralizedPlant
        The spec's generalized plant.
    plant : control.StateSpace
        The plant G the controller was designed on.
    K : control.StateSpace
        The loop-shaping controller (continuous or discrete).
    two_dof : bool
        K takes ``[r; y]``.

    Returns
    -------
    control.StateSpace
        ``K_gp`` with ``u = K_gp y_gp`` (same time domain as K).

    Raises
    ------
    AnalysisError
        When the generalized plant's control-to-measurement path is neither G nor -G, or the sizes differ.
    """
    n_y, n_u = plant.noutputs, plant.ninputs
    if (gp.n_y, gp.n_u) != (n_y, n_u):
        raise AnalysisError(
            f"the generalized plant has {gp.n_u} controls and {gp.n_y} measurements, the plant {n_u} inputs and "
            f"{n_y} outputs: a loop-shaping controller cannot be verified on it by mu")
    A, B, C, D = abcd(gp.system)
    P22 = state_space(A, B[:, gp.n_w:], C[gp.n_z:], D[gp.n_z:, gp.n_w:])
    omega = np.logspace(-2, 4, 13) * (1 + 1e-3 * np.pi)  # off any round-number pole
    Hp, Hg = frequency_response(P22, omega), frequency_response(plant, omega)
    scale = np.max(np.abs(Hg), axis=(0, 1)) + 1e-300
    if np.all(np.max(np.abs(Hp - Hg), axis=(0, 1)) <= 1e-6 * scale):
        sign = 1.0
    elif np.all(np.max(np.abs(Hp + Hg), axis=(0, 1)) <= 1e-6 * scale):
        sign = -1.0
    else:
        raise AnalysisError(
            "the generalized plant's path from the controls to the measurements is neither the plant nor its "
            "negative, so a loop-shaping controller (designed on the plant) cannot be verified on it by mu: "
            "make the interconnection measure the plant output y (or e = -y) without further dynamics")
    Ak, Bk, Ck, Dk = abcd(K)
    if two_dof:  # u = K_r r + K_y y: the feedback is u = K_y y
        Bf, Df = Bk[:, -n_y:], Dk[:, -n_y:]
    else:  # u = K (r - y): the feedback is u = -K y
        Bf, Df = -Bk, -Dk
    # y_gp = sign * y, so u = F y = (sign F) y_gp
    return state_space(Ak, sign * Bf, Ck, sign * Df, sample_time(K))


def _sub_structure(structure: BlockStructure, keep: tuple[int, ...]):
    """Structure of the kept blocks and the row (z) / column (w) indices of M they occupy."""
    rows = np.concatenate([np.arange(structure.z_slices()[i].start, structure.z_slices()[i].stop) for i in keep])
    cols = np.concatenate([np.arange(structure.w_slices()[i].start, structure.w_slices()[i].stop) for i in keep])
    return BlockStructure.of([structure.blocks[i] for i in keep]), rows, cols


def verify_controller(
    gp: GeneralizedPlant,
    K: ct.StateSpace,
    level: str = "full",
    *,
    omega_min: float | None = None,
    omega_max: float | None = None,
    points_per_decade: int = 60,
    closed_loop_system: ct.StateSpace | None = None,
    extra_systems: tuple[ct.StateSpace, ...] = (),
) -> VerificationResult:
    """Mu analysis of ``F_l(P, K)`` over frequency.

    Parameters
    ----------
    gp : GeneralizedPlant
        Must carry a block structure (``uncertainty`` in the spec).
    K : control.StateSpace
        Controller, ``u = K y``.
    level : str
        Label stored with the result (``full``, ``reduced``, ``discrete``).
    omega_min, omega_max, points_per_decade
        Frequency grid settings (spec ``analysis``); the grid is refined around the peaks.
    closed_loop_system : control.StateSpace, optional
        A closed loop computed elsewhere (for a sampled-data loop); defaults to ``F_l(P, K)``.
    extra_systems : tuple of control.StateSpace
        Further systems whose poles and zeros shape the frequency grid.

    Returns
    -------
    VerificationResult
        Closed-loop stability, mu bounds (robust performance), robust-stability
        bounds and nominal-performance sigma when the spec marks performance
        blocks, and the D (and with real blocks G) scalings, on the refined grid.

    Raises
    ------
    AnalysisError
        If the plant has no block structure, or the closed loop has poles on the imaginary axis.
    """
    if gp.structure is None:
        raise AnalysisError("mu analysis needs a block structure: add an 'uncertainty' list to the spec")
    cl = closed_loop(gp, K) if closed_loop_system is None else closed_loop_system
    worst = max_real_pole(cl)
    stable = worst < -1e-9
    n_w_unc, n_z_unc = gp.structure.n_w, gp.structure.n_z
    grid = frequency_grid(
        [gp.system, K, cl, *extra_systems], omega_min=omega_min, omega_max=omega_max,
        points_per_decade=points_per_decade,
    )
    dt = sample_time(cl)
    if dt is not None:
        grid = grid[grid < np.pi / dt]

    # Each frequency's response is computed once: the grid, the refinement's points and the final set share it.
    computed: dict[float, np.ndarray] = {}

    def H_of(omega: np.ndarray) -> np.ndarray:
        new = np.array([w for w in np.unique(omega) if float(w) not in computed])
        if new.size:
            H = frequency_response(cl, new)
            if not np.all(np.isfinite(H)):
                raise AnalysisError("closed-loop frequency response is not finite (a pole on the imaginary axis?)")
            computed.update(zip(new.tolist(), np.moveaxis(H, -1, 0)))
        return np.stack([computed[float(w)] for w in omega], axis=-1)

    def M_of(omega: np.ndarray) -> np.ndarray:
        return H_of(omega)[:n_z_unc, :n_w_unc]

    def upper_of(omega: np.ndarray) -> np.ndarray:
        return mu_bounds(M_of(omega), gp.structure).upper

    omega, _ = refine_peaks(upper_of, grid, upper_of(grid))
    M = M_of(omega)
    full = mu_bounds(M, gp.structure, omega=omega)
    if any(b.is_real for b in gp.structure.blocks):
        # The mixed descent can stop above the D,G optimum at a peak; the LMI at that frequency is the second
        # opinion (analysis/mu_lmi.py), so the stored peak and gap are the bounds' own, not the descent's.
        polished, n_changed = polish_peaks(M, gp.structure, full.upper, full.lower)
        if n_changed:
            full = replace(full, upper=polished)
    complex_upper = mixed_d = g_scales = None
    d_scales = full.d_scales
    if any(b.is_real for b in gp.structure.blocks):
        # The D step fits the scalings with the real blocks treated as complex (as the ball paper does);
        # the complex bound is reported beside the mixed one.
        cplx = mu_bounds(M, gp.structure.complexified(), omega=omega)
        complex_upper, d_scales = cplx.upper, cplx.d_scales
        mixed_d, g_scales = full.d_scales, full.g_scales  # for the D-G-K step (synthesis/dgk.py)
    rs_upper = rs_lower = np_sigma = None
    if gp.performance_blocks and gp.robust_stability_blocks:
        rs_struct, r, c = _sub_structure(gp.structure, gp.robust_stability_blocks)
        rs = mu_bounds(M[np.ix_(r, c)], rs_struct)
        rs_upper, rs_lower = rs.upper, rs.lower
        _, r, c = _sub_structure(gp.structure, gp.performance_blocks)
        np_sigma = sigma_max(M[np.ix_(r, c)])
    return VerificationResult(
        level=level,
        closed_loop_stable=bool(stable),
        closed_loop_max_real_pole=float(worst),
        omega=omega,
        mu_upper=full.upper,
        mu_lower=full.lower,
        sigma_max=sigma_max(H_of(omega)),
        rs_upper=rs_upper,
        rs_lower=rs_lower,
        np_sigma=np_sigma,
        dt=dt,
        d_scales=d_scales,
        complex_upper=complex_upper,
        mixed_d_scales=mixed_d,
        g_scales=g_scales,
    )
