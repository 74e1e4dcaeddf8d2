"""D-K iteration on Skogestad & Postlethwaite's distillation example against the book's published path.

Source: Skogestad & Postlethwaite, Multivariable Feedback Control, 2nd ed. (2005), Section 8.12.4, Table 8.2
(mu 1.1798, 1.0275, 1.0207 after 1, 2, 3 iterations) and the book's MATLAB file Sec8_124.m (August 2008),
which continues to 0.9976 after 10 iterations with 4th-order D fits. Targets (issue 16): after 3 iterations
at most 1.0207; after 10 within 1 % of 0.9976. The plant is built here from the book's data (no dkpy):

    G = 1/(75 s + 1) [87.8 -86.4; 108.2 -109.6],  W_P = 0.5 (10 s + 1)/(10 s + 1e-5) I,
    W_I = (s + 0.2)/(0.5 s + 1) I,  inputs [d_I(2); w(2); u(2)], outputs [W_I u; W_P (G (u + d_I) + w); -(G (u + d_I) + w)],

with Delta = diag(delta_1, delta_2, Delta_P) (two complex scalars, a 2x2 full performance block).
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.mu import mu_bounds
from maglev_cli.spec import DKIterationDesign
from maglev_cli.synthesis.musyn.dk import dk_iteration
from maglev_cli.systems import frequency_response, lower_lft
from maglev_cli.uncertainty import Block, BlockStructure
from maglev_cli.verification.robustness import verify_controller

G0 = np.array([[87.8, -86.4], [108.2, -109.6]])
PUBLISHED = (1.1798, 1.0275, 1.0207, 1.0130, 1.0069, 1.0023, 0.9998, 0.9984, 0.9975, 0.9976, 0.9977)


def distillation_plant() -> GeneralizedPlant:
    """The generalized plant of Sec8_124.m as a state-space model (states: G's 2, W_I's 2, W_P's 2)."""
    I2, Z2 = np.eye(2), np.zeros((2, 2))
    # G = G0 / (75 s + 1): x_g' = (-x_g + u + d_I) / 75, G output G0 x_g
    # W_I = 2 - 3.6 / (s + 2) per channel on u;  W_P = 0.5 + 0.5 (0.1 - 1e-6) / (s + 1e-6) on e = G0 x_g + w
    A = np.block([[-I2 / 75, Z2, Z2], [Z2, -2 * I2, Z2], [G0, Z2, -1e-6 * I2]])
    B = np.block([[I2 / 75, Z2, I2 / 75], [Z2, Z2, I2], [Z2, I2, Z2]])
    C = np.block([[Z2, -3.6 * I2, Z2], [0.5 * G0, Z2, 0.5 * (0.1 - 1e-6) * I2], [-G0, Z2, Z2]])
    D = np.block([[Z2, Z2, 2 * I2], [Z2, 0.5 * I2, Z2], [Z2, -I2, Z2]])
    st = BlockStructure.of([Block("delta_1", "complex_scalar"), Block("delta_2", "complex_scalar"),
                            Block("perf", "complex_full", n_w=2, n_z=2)])
    return GeneralizedPlant(ct.ss(A, B, C, D), 4, 2, 4, 2, tuple(f"w{i}" for i in range(6)),
                            tuple(f"z{i}" for i in range(6)), st, (2,))


def test_plant_matches_the_book_transfer_functions():
    """The realization against the book's transfer functions, evaluated independently at a few frequencies."""
    gp = distillation_plant()
    for w in (1e-3, 0.1, 3.0):
        s = 1j * w
        G = G0 / (75 * s + 1)
        wi, wp = (s + 0.2) / (0.5 * s + 1), 0.5 * (10 * s + 1) / (10 * s + 1e-5)
        I2, Z2 = np.eye(2), np.zeros((2, 2))
        ref = np.block([[Z2, Z2, wi * I2], [wp * G, wp * I2, wp * G], [-G, -I2, -G]])
        got = frequency_response(gp.system, np.array([w]))[:, :, 0]
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_dk_path_meets_the_published_path():
    """Automatic D order: after 3 iterations at most the book's 1.0207, after 10 within 1 % of its 0.9976.

    mu is the upper bound on the analysis's own dense, peak-refined grid (the honest number); the value on the
    book's 61-point grid logspace(-3, 3, 61) is checked not to exceed it (a coarse grid can only miss peaks).
    """
    gp = distillation_plant()
    design = DKIterationDesign(method="dk_iteration", max_iterations=10, d_order="auto")
    its, best, _ = dk_iteration(
        gp, design, lambda K: verify_controller(gp, K, "full", omega_min=1e-3, omega_max=1e3, points_per_decade=10))
    path = [it.mu_peak for it in its]
    assert path[0] == pytest.approx(PUBLISHED[0], rel=2e-3)  # the first K step: H-infinity, D = I
    assert min(path[:3]) <= PUBLISHED[2]
    assert len(path) == 10 and min(path) <= 1.01 * PUBLISHED[9]
    assert its[best].mu_peak == min(path)
    book = np.logspace(-3, 3, 61)
    M = frequency_response(lower_lft(gp.system, its[best].controller, gp.n_y, gp.n_u), book)[:4, :4]
    on_book_grid = float(np.max(mu_bounds(M, gp.structure, omega=book).upper))
    assert on_book_grid <= its[best].mu_peak * (1 + 1e-4)
