"""LMI synthesis: nominal H-infinity (vs Riccati and a closed form) and Theorem 2 (robust, static D/G)."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

from maglev_cli.errors import SynthesisError
from maglev_cli.model.plants import unbalance
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.lmi.robust import hinf_lmi, robust_lmi_synthesis
from maglev_cli.synthesis.lmi.check import close_uncertainty, robust_performance_check
from maglev_cli.synthesis.lmi.weights import absorb_control_weight
from maglev_cli.systems import frequency_response, hinf_norm, lower_lft, max_real_pole, state_space
from maglev_cli.uncertainty import Block, BlockStructure


def _additive_robustness_plant(a: float):
    """P for min ||K (1 - G K)^-1|| with G = 1/(s - a): z = u, y = G u + w (u = K y)."""
    return state_space([[a]], [[0.0, 1.0]], [[0.0], [1.0]], [[0.0, 1.0], [1.0, 0.0]])


def _mixed_sensitivity_plant():
    """S/KS for G = 4/((s - 1)(0.05 s + 1)), W_p = (s/2 + 1)/(s + 0.01), W_u = 0.1 (s + 1)/(0.01 s + 1)."""
    G = ct.ss(ct.tf([4.0], [0.05, 0.95, -1.0]))
    Wp = ct.ss(ct.tf([0.5, 1.0], [1.0, 0.01]))
    Wu = ct.ss(ct.tf([0.1, 0.1], [0.01, 1.0]))
    P = ct.interconnect(
        [ct.ss(G, inputs="u", outputs="yg"), ct.ss(Wp, inputs="y", outputs="z1"), ct.ss(Wu, inputs="u", outputs="z2"),
         ct.summing_junction(["yg", "w"], "y"), ct.ss([], [], [], -1.0, inputs="y", outputs="e")],
        inputs=["w", "u"], outputs=["z1", "z2", "e"],
    )
    return state_space(P.A, P.B, P.C, P.D)


@pytest.mark.parametrize("a", [0.5, 2.0])
def test_hinf_lmi_additive_robustness_closed_form(a):
    """Glover (1986): the optimal ||K S|| for G = 1/(s - a) is 2a; the Riccati bisection agrees."""
    P = _additive_robustness_plant(a)
    r = hinf_lmi(P, 1, 1)
    assert r.gamma_optimal == pytest.approx(2 * a, rel=1e-4)
    ric = hinf_synthesis(P, 1, 1, gamma_tolerance=1e-6).gamma_optimal
    assert r.gamma_optimal == pytest.approx(ric, rel=0.02)
    # Verified closed loop: stable, norm recomputed independently (AB13DD) below the certified gamma.
    cl = lower_lft(P, r.controller, 1, 1)
    assert max_real_pole(cl) < 0
    assert hinf_norm(cl)[0] <= r.gamma * (1 + 1e-3)
    assert r.gamma == pytest.approx(1.01 * r.gamma_optimal)
    assert all(v < 0 for v in r.lmi_max_eigenvalues.values())
    assert r.solver == "CLARABEL"


def test_hinf_lmi_mixed_sensitivity_matches_riccati():
    """Same plant, two algorithms: LMI optimum within 1e-3 of the Riccati bisection (target: 2 %)."""
    P = _mixed_sensitivity_plant()
    ric = hinf_synthesis(P, 1, 1, gamma_tolerance=1e-6).gamma_optimal
    for absorb in (True, False):
        r = hinf_lmi(P, 1, 1, absorb_weight=absorb)
        assert r.gamma_optimal == pytest.approx(ric, rel=1e-3)
        assert r.gamma_optimal >= ric * (1 - 1e-4)  # no controller beats the Riccati optimum
        cl = lower_lft(P, r.controller, 1, 1)
        assert max_real_pole(cl) < 0 and hinf_norm(cl)[0] <= r.gamma * (1 + 1e-3)
        # Absorbing W_u adds its order to the controller.
        assert r.controller.nstates == P.nstates + (1 if absorb else 0)


def test_absorbed_weight_gives_the_same_closed_loop():
    """K = W_u^-1 K~ on P equals K~ on the absorbed plant (frequency responses of the two closed loops)."""
    P = _mixed_sensitivity_plant()
    ab = absorb_control_weight(P, 0, 1, 1)
    assert ab is not None and ab.rows.tolist() == [1]
    Kt = state_space([[-3.0]], [[2.0]], [[1.5]], [[-4.0]])  # any controller
    cl_new = lower_lft(ab.plant, Kt, 1, 1)
    cl_old = lower_lft(P, ab.controller(Kt), 1, 1)
    w = np.logspace(-2, 3, 40)
    np.testing.assert_allclose(frequency_response(cl_new, w), frequency_response(cl_old, w), rtol=1e-9, atol=1e-12)


def test_inaccurate_solver_result_is_rejected():
    """A tiny iteration limit leaves both solvers short of 'optimal': SynthesisError, no controller."""
    P = _mixed_sensitivity_plant()
    with pytest.raises(SynthesisError, match="no solver reached an accurate solution"):
        hinf_lmi(P, 1, 1, solver_options={"CLARABEL": {"max_iter": 2}, "SCS": {"max_iters": 5}})


def test_bad_input_messages():
    P = _mixed_sensitivity_plant()
    with pytest.raises(SynthesisError, match="unknown LMI solver"):
        hinf_lmi(P, 1, 1, solver_options={"MOSEK": {}})
    with pytest.raises(SynthesisError, match="gamma_margin"):
        hinf_lmi(P, 1, 1, gamma_margin=0.0)
    D = np.asarray(P.D).copy()
    D[-1, -1] = 1.0
    with pytest.raises(SynthesisError, match="D_yu = 0"):
        hinf_lmi(state_space(P.A, P.B, P.C, D), 1, 1)


# ----------------------------------------------------------------------------- singular problems


def _weighted_sensitivity_plant(p: float | None = None):
    """min ||W1 S|| for G = (s - 1)/((s + 1)(s + 2)) (or (s - 1)/((s + 1)(s - p))), W1 = 1/(s + 0.1).

    e = G u + w, z = W1 e, y = e: D12 = 0 (W1 strictly proper), a singular problem. Its infimum is known in
    closed form (Zames and Francis 1983; Doyle, Francis and Tannenbaum, Feedback Control Theory, 1992, ch. 6):
    S(1) = 1 at the RHP zero z0 = 1 (and S(p) = 0 at an RHP pole), so by the maximum modulus principle
    ||W1 S|| >= |W1(z0)| |(z0 + p)/(z0 - p)|, and the one-point Nevanlinna-Pick problem attains it in the limit
    of high-gain controllers (no controller attains it: the problem is singular).
    """
    den = [1.0, 3.0, 2.0] if p is None else np.polymul([1.0, 1.0], [1.0, -p])
    G = ct.ss(ct.tf([1.0, -1.0], den))
    W1 = ct.ss(ct.tf([1.0], [1.0, 0.1]))
    P = ct.interconnect([ct.ss(G, inputs="u", outputs="g"), ct.ss(W1, inputs="e", outputs="z"),
                         ct.summing_junction(["w", "g"], "e")], inputs=["w", "u"], outputs=["z", "e"])
    exact = 1.0 / 1.1 * (1.0 if p is None else abs((1.0 + p) / (1.0 - p)))
    return state_space(P.A, P.B, P.C, P.D), exact


def _transposed(P):
    return state_space(np.asarray(P.A).T, np.asarray(P.C).T, np.asarray(P.B).T, np.asarray(P.D).T)


@pytest.mark.parametrize("pole", [None, 3.0])
@pytest.mark.parametrize("dual", [False, True])
def test_hinf_lmi_singular_weighted_sensitivity(pole, dual):
    """D12 = 0 (and, transposed, D21 = 0): gamma_opt within 0.5 % of the closed-form infimum, never below it;
    Riccati refuses the problem; the controller is verified (stable, AB13DD norm <= gamma)."""
    P, exact = _weighted_sensitivity_plant(pole)
    if dual:  # same optimum: ||F_l(P', K')|| = ||F_l(P, K)||
        P = _transposed(P)
    with pytest.raises(SynthesisError):
        hinf_synthesis(P, 1, 1)
    r = hinf_lmi(P, 1, 1)
    assert exact * (1 - 1e-6) <= r.gamma_optimal <= exact * 1.005
    cl = lower_lft(P, r.controller, 1, 1)
    assert max_real_pole(cl) < 0
    assert exact * (1 - 1e-6) <= hinf_norm(cl)[0] <= r.gamma * (1 + 1e-3)


def test_hinf_lmi_rank_deficient_d12_mimo():
    """Two decoupled channels, D12 = diag(1, 0): the additive-robustness problem (optimum 2a, Glover 1986) beside
    the singular weighted sensitivity (optimum 1/1.1); the coupled optimum is the larger, 1/1.1 for a = 0.3."""
    P1 = _additive_robustness_plant(0.3)
    P2, exact = _weighted_sensitivity_plant()
    (A1, B1, C1, D1), (A2, B2, C2, D2) = (tuple(np.asarray(m) for m in (Q.A, Q.B, Q.C, Q.D)) for Q in (P1, P2))
    A = sla.block_diag(A1, A2)
    B = np.hstack([sla.block_diag(B1[:, :1], B2[:, :1]), sla.block_diag(B1[:, 1:], B2[:, 1:])])  # [w1 w2 u1 u2]
    C = np.vstack([sla.block_diag(C1[:1], C2[:1]), sla.block_diag(C1[1:], C2[1:])])  # [z1 z2 y1 y2]
    D = np.zeros((4, 4))
    D[:2, :2], D[:2, 2:] = np.diag([D1[0, 0], D2[0, 0]]), np.diag([D1[0, 1], D2[0, 1]])
    D[2:, :2] = np.diag([D1[1, 0], D2[1, 0]])
    assert np.linalg.matrix_rank(D[:2, 2:]) == 1
    r = hinf_lmi(state_space(A, B, C, D), 2, 2)
    assert exact * (1 - 1e-6) <= r.gamma_optimal <= exact * 1.005


def test_hinf_lmi_badly_scaled_data():
    """States scaled over 8 decades, u by 1e3 and y by 1e-3: the same optimum (scaling before the SDP), within
    0.1 % of the Riccati bisection on the unscaled plant."""
    P = _mixed_sensitivity_plant()
    A, B, C, D = (np.asarray(m, float).copy() for m in (P.A, P.B, P.C, P.D))
    T = np.diag(np.logspace(-4, 4, A.shape[0]))
    Ti = np.linalg.inv(T)
    B, C = Ti @ B, C @ T
    B[:, -1] *= 1e3
    D[:, -1] *= 1e3
    C[-1] *= 1e-3
    D[-1] *= 1e-3
    ric = hinf_synthesis(P, 1, 1, gamma_tolerance=1e-6).gamma_optimal
    r = hinf_lmi(state_space(Ti @ A @ T, B, C, D), 1, 1)
    assert ric * (1 - 1e-4) <= r.gamma_optimal <= ric * 1.001


NOMINAL_SINGULAR = """
name: singular_lmi
plant: {tf: {num: [1.0, -1.0], den: [1.0, 3.0, 2.0]}}
systems:
  W_p: {tf: {num: [1.0], den: [1.0, 0.1]}}
interconnection:
  exogenous: [w]
  control: [u]
  blocks:
    - {system: plant, input: u, output: yg}
    - {system: W_p, input: y, output: z_p}
  sums: {y: [yg, w], e: [-y]}
  errors: [z_p]
  measurements: [e]
uncertainty:
  - {name: perf, kind: complex_full, w: w, z: z_p, performance: true}
designs:
  nominal: {method: hinf_lmi}
"""


def test_nominal_singular_hinf_lmi_design_from_a_spec():
    """A nominal hinf_lmi design with only the performance block, on a singular plant: designed, no Riccati
    comparison stored (the Riccati route refuses D12 = 0) and a message saying why."""
    from maglev_cli.pipeline.run import run_spec
    from maglev_cli.spec import parse_spec

    _, exact = _weighted_sensitivity_plant()
    run = run_spec(parse_spec(NOMINAL_SINGULAR), NOMINAL_SINGULAR)
    (d,) = run.designs
    assert exact * (1 - 1e-6) <= d.attrs["gamma_optimal"] <= exact * 1.005
    assert "gamma_riccati" not in d.attrs
    assert any("no Riccati comparison" in m for m in d.messages)
    assert d.attrs["check_passed"] and d.verification["full"].closed_loop_stable


# ----------------------------------------------------------------------------- robust (Theorem 2)

REAL = BlockStructure.of([Block("delta", "real_scalar", 1, 1)])


def _filter_plant(r: float, a: float = 2.0, kappa: float = 0.1, wp: float = 1.0, wu: float = 0.1):
    """Unstable plant 1/(s - 1) with an output disturbance from the uncertain filter 1/(s + a (1 + delta)).

    States [x_G, xi]; inputs [p, w, u]; outputs [q, z1, z2, y]. xi' = -a xi - a p + w, q = r xi (normalized,
    p = delta_n q), d = xi + kappa w, y = x_G + d, z1 = wp y, z2 = wu u.
    """
    A = np.array([[1.0, 0.0], [0.0, -a]])
    B = np.array([[0.0, 0.0, 1.0], [-a, 1.0, 0.0]])
    C = np.array([[0.0, r], [wp, wp], [0.0, 0.0], [1.0, 1.0]])
    D = np.array([[0, 0, 0], [0, wp * kappa, 0], [0, 0, wu], [0, kappa, 0]], dtype=float)
    return state_space(A, B, C, D)


def test_robust_tends_to_nominal_as_r_vanishes():
    """r -> 0: the uncertainty disappears, so the robust optimum is the nominal one (hinf_lmi at delta = 0)."""
    P = _filter_plant(1e-4)
    rob = robust_lmi_synthesis(P, 1, 1, REAL, mu=False)
    nominal = hinf_lmi(close_uncertainty(P, 1, np.zeros((1, 1))), 1, 1).gamma_optimal
    assert rob.gamma_optimal == pytest.approx(nominal, rel=2e-3)


def test_robust_synthesis_is_independently_verified():
    """r = 0.5: the certificate must hold on a grid of constant delta (AB13DD norms) and in mixed mu, and
    cannot beat the frozen-delta optimum: max over delta of the Riccati gamma_opt(delta) <= gamma."""
    P = _filter_plant(0.5)
    rob = robust_lmi_synthesis(P, 1, 1, REAL, n_grid=11)
    c = rob.check
    assert c.passed and c.all_stable
    assert c.worst_norm <= rob.gamma * (1 + 1e-3)
    assert c.mu_lower_peak <= 1 + 1e-3
    frozen = max(
        hinf_synthesis(close_uncertainty(P, 1, np.array([[d]])), 1, 1, gamma_tolerance=1e-6).gamma_optimal
        for d in np.linspace(-1, 1, 11)
    )
    assert frozen <= rob.gamma_optimal * (1 + 1e-4)
    # The multiplier is in Pi_DG of eq. (6): D > 0, G = -G'.
    assert np.all(np.linalg.eigvalsh(rob.multiplier["D"]) > 0)
    np.testing.assert_allclose(rob.multiplier["G"], -rob.multiplier["G"].T)
    # Independent re-run of the check on the returned controller agrees.
    M = lower_lft(P, rob.controller, 1, 1)
    again = robust_performance_check(M, REAL, rob.gamma, n_grid=11, mu=False)
    assert again.worst_norm == pytest.approx(c.worst_norm, rel=1e-9)


def test_robust_oscillator_filter():
    """One channel of eq. (27) (zeta = 1e-4, r = 0.01) on a stable first-order plant: certified, grid below
    gamma, and the frozen-delta lower bound below the certificate (time-varying delta costs more)."""
    f = unbalance.disturbance_filter(125.66, 0.01, zeta=1e-4, n_channels=1)
    one = np.zeros((0, 1))
    G = state_space([[-50.0]], [[1.0]], [[100.0]], [[0.0]])
    P = unbalance.output_disturbance_plant(G, state_space(np.zeros((0, 0)), one, one.T, [[10.0]]),
                                           state_space(np.zeros((0, 0)), one, one.T, [[0.1]]), f)
    rob = robust_lmi_synthesis(P, 1, 1, f.structure, mu=False)
    assert rob.check.passed and rob.check.worst_norm <= rob.gamma
    frozen = max(
        hinf_synthesis(close_uncertainty(P, 2, d * np.eye(2)), 1, 1, gamma_tolerance=1e-5, check=False).gamma_optimal
        for d in (-1.0, 0.0, 1.0)
    )
    assert frozen <= rob.gamma_optimal


def test_uncertainty_outside_a_filter_is_refused():
    """q sees the plant state (driven by u): not Theorem 2's structure."""
    P = _filter_plant(0.3)
    C = np.asarray(P.C).copy()
    C[0, 0] = 0.3
    with pytest.raises(SynthesisError, match="Theorem 2"):
        robust_lmi_synthesis(state_space(P.A, P.B, C, P.D), 1, 1, REAL)


@pytest.mark.slow
def test_spindle_nominal_lmi_matches_riccati():
    """Spindle at 1200 rpm with weights (22)-(23) and the nominal filter (zeta = 1e-5): LMI within 2 % of Riccati."""
    from maglev_cli.model.plants import spindle

    G = spindle.control_plant(spindle.build({}))
    W_p, W_u = unbalance.paper_weights()
    f = unbalance.disturbance_filter(1200 * 2 * np.pi / 60, 0.0)
    P = unbalance.output_disturbance_plant(G, W_p, W_u, f)
    Pn = state_space(P.A, np.asarray(P.B)[:, 8:], np.asarray(P.C)[8:], np.asarray(P.D)[8:, 8:])
    ric = hinf_synthesis(Pn, 4, 4, check=False).gamma_optimal
    r = hinf_lmi(Pn, 4, 4)
    assert r.gamma_optimal == pytest.approx(ric, rel=0.02)
    assert max(r.solve_times_s) < 120
