"""H-infinity loop shaping (McFarlane-Glover one DOF, Hoyle-Limebeer two DOF) and the stage paper's designs."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from maglev_cli.errors import ReductionError, SynthesisError
from maglev_cli.model.plants import stage
from maglev_cli.post.loopshape_reduction import reduce_implemented, reduce_loop_shaping
from maglev_cli.post.reduce import reduce_system
from maglev_cli.post.simulate import closed_loop_system, simulate_loop
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.loopshape import (_ncf, _ncf_plant, _two_dof_plant, loop_shaping_1dof, loop_shaping_2dof,
    ncf_gamma_min, shaped_plant)
from maglev_cli.systems import frequency_response, lower_lft, state_space

# Reference model of eq. (26) as corrected in model-notes.md: wn = 500 rad/s, zeta = 0.9647 (OS = 1e-5, eq. 24).
MO = ct.tf([500.0**2], [1.0, 2 * 0.9647 * 500.0, 500.0**2])
W1_EQ21 = ct.tf([2.0, 40.0], [1.0, 0.001])  # 2 (s + 20) / (s + 0.001)
W1_EQ25 = ct.tf([2.0, 200.0], [1.0, 0.0001])  # 2 (s + 100) / (s + 0.0001)
Z_STEP = 10e-6  # m, the 10 um step of Fig. 11


def _fr(sys, omega):
    return np.moveaxis(frequency_response(sys, omega), -1, 0)  # (F, out, in)


def _ncf_objective(Gs, Ks, omega):
    """||[K; I](I + G K)^-1 M~^-1|| per frequency without M~: M~^-1 M~^-* = I + G G^* (normalization)."""
    G, K = _fr(Gs, omega), _fr(Ks, omega)
    p = G.shape[1]
    S = np.linalg.inv(np.eye(p) + G @ K)
    X = np.concatenate([K @ S, S], axis=1)
    Q = X @ (np.eye(p) + G @ np.conj(np.swapaxes(G, 1, 2))) @ np.conj(np.swapaxes(X, 1, 2))
    return np.sqrt(np.max(np.linalg.eigvalsh(Q), axis=1))


# ----------------------------------------------------------------------------- gamma_min


@pytest.mark.parametrize("a, b", [(0.0, 1.0), (1.0, 1.0), (-2.0, 3.0), (50.0, 0.2)])
def test_gamma_min_of_first_order_plant_closed_form(a, b):
    """G = b / (s - a), D = 0: GCARE 2 a X - b^2 X^2 + 1 = 0 gives X = (a + sqrt(a^2 + b^2)) / b^2,
    GFARE 2 a Z - Z^2 + b^2 = 0 gives Z = a + sqrt(a^2 + b^2) (the stabilizing roots), so
    gamma_min = sqrt(1 + X Z) = sqrt(1 + (a + sqrt(a^2 + b^2))^2 / b^2); sqrt(2) for the integrator 1/s."""
    g, eps = ncf_gamma_min(ct.ss(ct.tf([b], [1.0, -a])))
    expected = math.sqrt(1.0 + (a + math.hypot(a, b)) ** 2 / b**2)
    assert g == pytest.approx(expected, rel=1e-9)
    assert eps == pytest.approx(1.0 / expected, rel=1e-9)
    if a == 0.0:
        assert g == pytest.approx(math.sqrt(2.0), rel=1e-12)


def test_gamma_min_textbook_example_9_3():
    """Skogestad & Postlethwaite, Multivariable Feedback Control (2nd ed.), Example 9.3: the disturbance process
    G = 200 / ((10 s + 1)(0.05 s + 1)^2) with W1 = (s + 2) / s gives gamma_min = 2.34 (as the book's text quotes it;
    the printed page was not available to re-read here, the value is confirmed by the independent H-infinity
    bisection of the next test)."""
    G = ct.tf([200.0], [10.0, 1.0]) * ct.tf([1.0], [0.0025, 0.1, 1.0])
    g, _ = ncf_gamma_min(ct.ss(G * ct.tf([1.0, 2.0], [1.0, 0.0])))
    assert round(g, 2) == 2.34


def _random_biproper(seed):
    rng = np.random.default_rng(seed)
    return state_space(rng.standard_normal((4, 4)), rng.standard_normal((4, 2)),
                       rng.standard_normal((3, 4)), rng.standard_normal((3, 2)))


@pytest.mark.parametrize("seed", [1, 2])
def test_gamma_min_equals_hinf_optimum_of_the_ncf_problem(seed):
    """Independent route: bisection over the Glover-Doyle Riccati pair (our hinf_synthesis) on the NCF plant."""
    G = _random_biproper(seed)  # D != 0: the general S, R formulas
    g, _ = ncf_gamma_min(G)
    h = hinf_synthesis(_ncf_plant(_ncf(G)), G.noutputs, G.ninputs, "optimal", gamma_tolerance=1e-5)
    assert h.gamma_optimal == pytest.approx(g, rel=2e-5)


def test_ncf_plant_factor_is_normalized():
    """The phi -> y block of the NCF plant is M~^-1; [N~ M~] co-inner means M~^-1 M~^-* = I + G G^*."""
    G = _random_biproper(3)
    omega = np.logspace(-2, 3, 60)
    P = _ncf_plant(_ncf(G))
    Minv = _fr(P, omega)[:, G.ninputs + G.noutputs:, : G.noutputs]
    Gf = _fr(G, omega)
    lhs = Minv @ np.conj(np.swapaxes(Minv, 1, 2))
    rhs = np.eye(3) + Gf @ np.conj(np.swapaxes(Gf, 1, 2))
    assert np.max(np.abs(lhs - rhs)) < 1e-9 * np.max(np.abs(rhs))


# ----------------------------------------------------------------------------- one DOF


def test_1dof_biproper_controller_meets_gamma():
    G = _random_biproper(1)
    r = loop_shaping_1dof(G, None, None, gamma_factor=1.1)
    assert r.gamma == pytest.approx(1.1 * r.gamma_min, rel=1e-12)
    assert r.gamma_min <= r.closed_loop_norm <= r.gamma  # no controller beats gamma_min
    omega = np.logspace(-3, 4, 400)
    grid = _ncf_objective(r.shaped_plant, r.shaped_controller, omega)
    assert grid.max() <= r.closed_loop_norm * (1 + 1e-6)
    assert grid.max() >= 0.97 * r.closed_loop_norm


def test_1dof_sign_convention_is_negative_feedback():
    """u = K (r - y): the loop simulate.py builds for a one-DOF K is stable, with the sign flipped it is not."""
    G = ct.ss(ct.tf([1.0], [1.0, 0.0, -4.0]))  # unstable pair +-2
    r = loop_shaping_1dof(G, ct.tf([1.0, 1.0], [1.0, 0.01]))
    poles = np.linalg.eigvals(np.asarray(closed_loop_system(G, r.controller).A))
    assert poles.real.max() < 0
    flipped = ct.ss(r.controller.A, r.controller.B, -r.controller.C, -r.controller.D)
    assert np.linalg.eigvals(np.asarray(closed_loop_system(G, flipped).A)).real.max() > 0


def test_integrator_plant_1dof_central_controller_closed_form():
    """G = 1/s (pole on the axis): X = Z = 1, gamma_min = sqrt(2); eq. (5) at gamma gives, with L = 2 - gamma^2,
    the positive-feedback Kpos = (gamma^2 / L) / (s + 1 - gamma^2 / L), so our u = K e controller is
    K = c / (s + 1 + c), c = gamma^2 / (gamma^2 - 2), and the loop s^2 + (1 + c) s + c has poles -1 and -c."""
    G = ct.ss(ct.tf([1.0], [1.0, 0.0]))
    r = loop_shaping_1dof(G, None, None, gamma_factor=1.1)
    assert r.gamma_min == pytest.approx(math.sqrt(2.0), rel=1e-12)
    c = r.gamma**2 / (r.gamma**2 - 2.0)
    omega = np.logspace(-2, 3, 50)
    expected = c / (1j * omega + 1.0 + c)
    assert np.allclose(_fr(r.controller, omega)[:, 0, 0], expected, rtol=1e-9)
    assert r.closed_loop_max_real_pole == pytest.approx(-1.0, rel=1e-9)
    assert r.gamma_min <= r.closed_loop_norm <= r.gamma
    assert _ncf_objective(r.shaped_plant, r.shaped_controller, omega).max() <= r.closed_loop_norm * (1 + 1e-6)


def test_integrator_weight_textbook_example_9_3_design():
    """S&P Example 9.3, W1 = (s + 2)/s kept as an integrator: gamma_min 2.34 (the book), the 1-DOF and 2-DOF loops
    with the integrator are stable and track a step with zero steady-state error (the integrator in K: T(0) = 1
    exactly, which a shifted pole would miss by a little)."""
    G = ct.ss(ct.tf([200.0], [10.0, 1.0]) * ct.tf([1.0], [0.0025, 0.1, 1.0]))
    W1 = ct.tf([1.0, 2.0], [1.0, 0.0])
    r1 = loop_shaping_1dof(G, W1)
    assert round(r1.gamma_min, 2) == 2.34
    assert r1.closed_loop_max_real_pole < 0
    assert np.min(np.abs(np.linalg.eigvals(np.asarray(r1.controller.A)))) < 1e-9  # K keeps W1's integrator
    s1 = simulate_loop(G, r1.controller, reference=np.ones(1), t_final=10.0, n_points=2000)
    assert s1.attrs["stable"] and s1.attrs["final_value"] == pytest.approx(1.0, abs=1e-9)
    r2 = loop_shaping_2dof(G, W1, ct.tf([25.0], [1.0, 8.0, 25.0]), 1.0)
    assert r2.closed_loop_max_real_pole < 0 and r2.closed_loop_norm <= r2.gamma * (1 + 1e-6)
    s2 = simulate_loop(G, r2.controller, reference=np.ones(1), two_dof=True, t_final=10.0, n_points=2000)
    assert s2.attrs["stable"] and s2.attrs["final_value"] == pytest.approx(1.0, abs=1e-9)
    # reductions keep the integrator whole: part shaped (W1 outside), and part implemented (split off, the stable
    # part balanced with the closed-loop weights)
    assert reduce_loop_shaping(r2, "balanced_residualization", 2).closed_loop_max_real_pole < 0
    red = reduce_loop_shaping(r2, "balanced_residualization", 3, part="implemented")
    assert red.controller.nstates == 3 and red.core.n_unstable == 1 and red.closed_loop_max_real_pole < 0
    assert np.min(np.abs(np.linalg.eigvals(np.asarray(red.controller.A)))) < 1e-9
    s3 = simulate_loop(G, red.controller, reference=np.ones(1), two_dof=True, t_final=10.0, n_points=2000)
    assert s3.attrs["stable"] and s3.attrs["final_value"] == pytest.approx(1.0, abs=1e-9)


def test_integrator_weights_and_plants_are_accepted_on_both_sides():
    G = ct.ss(ct.tf([1.0], [1.0, 0.0, -4.0]))
    for W1, W2 in ((ct.tf([2.0, 40.0], [1.0, 0.0]), None), (None, ct.tf([1.0, 1.0], [1.0, 0.0]))):
        assert loop_shaping_1dof(G, W1, W2).closed_loop_max_real_pole < 0
        assert loop_shaping_2dof(G, W1, MO, 1.0, W2=W2).closed_loop_max_real_pole < 0
    r = loop_shaping_2dof(ct.ss(ct.tf([1.0], [1.0, 1.0, 0.0])), 1.0, MO, 1.0)  # plant 1 / (s (s + 1))
    assert r.closed_loop_max_real_pole < 0


def test_hidden_modes_are_refused():
    # a zero of W1 cancels the unstable plant pole at +1
    with pytest.raises(SynthesisError, match="hides the unstable mode"):
        shaped_plant(ct.ss(ct.tf([1.0], [1.0, -1.0])), ct.tf([1.0, -1.0], [1.0, 1.0]))
    # an integrator of W1 on an input direction the plant does not see (two inputs acting the same way)
    G2 = ct.ss(np.array([[0.0, 1.0], [4.0, 0.0]]), np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([[1.0, 0.0]]), 0)
    with pytest.raises(SynthesisError, match="hides the marginal mode.*s \\+ 0.001"):
        shaped_plant(G2, ct.tf([1.0, 1.0], [1.0, 0.0]))
    with pytest.raises(SynthesisError, match="gamma_factor"):
        loop_shaping_1dof(ct.ss(ct.tf([1.0], [1.0, -1.0])), 1.0, gamma_factor=1.0)


# ----------------------------------------------------------------------------- two DOF (small plant)


@pytest.fixture(scope="module")
def siso_2dof():
    G = ct.ss(ct.tf([4.0], [1.0, 0.0, -4.0]))
    return loop_shaping_2dof(G, ct.tf([1.0, 2.0], [1.0, 0.01]), ct.tf([25.0], [1.0, 8.0, 25.0]), 1.5)


def test_2dof_generalized_plant_blocks(siso_2dof):
    """F_l(P, [K1 K2]) of eq. (11): r -> e is rho^2 (T - Mo) with T = (1 - Gs K2)^-1 Gs K1 (eq. 8), and
    phi -> [u_s; y] is the one-DOF objective of K2 (positive feedback), checked without M~ as above."""
    r = siso_2dof
    rho = r.rho
    P = _two_dof_plant(_ncf(r.shaped_plant), r.reference_model, rho)
    cl = lower_lft(P, r.shaped_controller, 2, 1)  # outputs [u_s; y; e], inputs [r; phi]
    omega = np.logspace(-2, 3, 200)
    H = _fr(cl, omega)
    G, K1, K2, M = (_fr(x, omega)[:, 0, 0] for x in (r.shaped_plant, r.K1, r.K2, r.reference_model))
    T = G * K1 / (1 - G * K2)
    assert np.allclose(H[:, 2, 0], rho**2 * (T - M), rtol=1e-7, atol=1e-9)
    ncf_block = np.linalg.svd(H[:, :2, 1:2], compute_uv=False)[:, 0]
    neg_K2 = ct.ss(r.K2.A, r.K2.B, -r.K2.C, -r.K2.D)  # u = -K2 e  <=>  u = K2 y
    assert np.allclose(ncf_block, _ncf_objective(r.shaped_plant, neg_K2, omega), rtol=1e-7)
    # eq. (8), and the 2-DOF problem contains the 1-DOF one: gamma_opt >= gamma_min
    assert r.model_matching_error <= r.gamma / rho**2
    assert r.gamma_optimal >= r.gamma_min * (1 - 1e-6)
    assert r.closed_loop_norm <= r.gamma * (1 + 1e-6)


def test_2dof_dc_tracking_is_exact(siso_2dof):
    """Eq. (13): with Wi the loop u = K [r; y] has y(0)/r(0) = Mo(0) = 1 (simulate's own loop algebra)."""
    cl = closed_loop_system(siso_2dof.plant, siso_2dof.controller, two_dof=True)
    A, B, C, D = (np.asarray(x) for x in (cl.A, cl.B, cl.C, cl.D))
    dc = D[0, 0] - C[0] @ np.linalg.solve(A, B[:, 0])
    assert dc == pytest.approx(1.0, abs=1e-9)
    assert list(siso_2dof.controller.input_labels) == ["r[0]", "y[0]"]


def test_unstable_reference_model_is_refused():
    G = ct.ss(ct.tf([4.0], [1.0, 0.0, -4.0]))
    with pytest.raises(SynthesisError, match="reference model Mo is not stable"):
        loop_shaping_2dof(G, ct.tf([1.0, 2.0], [1.0, 0.01]), ct.tf([1.0], [1.0, -1.0]), 1.0)


# ----------------------------------------------------------------------------- the stage (eq. 21 weights)


@pytest.fixture(scope="module")
def stage_eq21():
    G = stage.build({}).system
    return G, loop_shaping_1dof(G, W1_EQ21), loop_shaping_2dof(G, W1_EQ21, MO, 1.0)


def _z_step(G, K, two_dof):
    ref = np.zeros(5)
    ref[1] = stage.NOMINAL["K_s"] * Z_STEP  # 0.2 V on the z output
    s = simulate_loop(G, K, reference=ref, two_dof=two_dof, metrics_output=1)
    assert s.attrs["stable"]
    if two_dof:
        assert s.attrs["final_value"] == pytest.approx(ref[1], rel=1e-9)  # exact by eq. (13)
    else:
        # T(0) = (I + G K)^-1 G K at s = 0 from the frequency responses; W1 is only a near-integrator
        L0 = frequency_response(G, np.zeros(1))[:, :, 0] @ frequency_response(K, np.zeros(1))[:, :, 0]
        T0 = np.linalg.solve(np.eye(5) + L0, L0)
        assert s.attrs["final_value"] == pytest.approx(T0[1, 1] * ref[1], rel=1e-9)
        assert abs(T0[1, 1] - 1.0) < 1e-4
    others = np.delete(s.y, 1, axis=0)
    assert np.max(np.abs(others)) < 1e-9 * ref[1]  # the coordinates are decoupled
    return s.attrs


def test_stage_1dof_design_eq21(stage_eq21):
    G, r1, _ = stage_eq21
    assert r1.shaped_plant.nstates == 15  # 10 plant + 6 W1 states, less W1's state on the twist direction
    assert r1.epsilon_max == pytest.approx(1.0 / r1.gamma_min)
    assert 0.25 < r1.epsilon_max < 0.5  # S&P's rule of thumb for a successful shape: epsilon_max > 0.25
    assert r1.gamma_min <= r1.closed_loop_norm <= r1.gamma
    omega = np.logspace(-4, 5, 500)
    assert _ncf_objective(r1.shaped_plant, r1.shaped_controller, omega).max() <= r1.closed_loop_norm * (1 + 1e-6)


def test_stage_2dof_design_eq21(stage_eq21):
    G, r1, r2 = stage_eq21
    assert r2.gamma_min == pytest.approx(r1.gamma_min, rel=1e-12)
    assert r2.gamma_optimal >= r2.gamma_min
    assert r2.closed_loop_norm <= r2.gamma * (1 + 1e-6)
    assert r2.model_matching_error <= r2.gamma / r2.rho**2
    assert r2.shaped_controller.nstates == 25 and r2.controller.ninputs == 10
    cl = closed_loop_system(G, r2.controller, two_dof=True)
    A, B, C, D = (np.asarray(x) for x in (cl.A, cl.B, cl.C, cl.D))
    dc = D[:5, :5] - C[:5] @ np.linalg.solve(A, B[:, :5])
    assert np.allclose(dc, np.eye(5), atol=1e-9)  # Mo(0) = I on every coordinate


def test_stage_z_steps_full_controllers_eq21(stage_eq21):
    """Figs. 8 and 10: the 1-DOF loop overshoots strongly, the 2-DOF one follows the damped Mo."""
    G, r1, r2 = stage_eq21
    one = _z_step(G, r1.controller, False)
    two = _z_step(G, r2.controller, True)
    assert one["overshoot"] > 0.3  # measured 55.7 %
    assert two["overshoot"] < 0.05  # measured 0 %
    assert two["settling_time"] <= 0.025  # measured 14.1 ms


def test_stage_reduced_controllers_eq21(stage_eq21):
    """Shaped-plant parts reduced to 10 states (balanced residualization), W1 re-attached (16 states)."""
    G, r1, r2 = stage_eq21
    red1 = reduce_loop_shaping(r1, "balanced_residualization", 10)
    red2 = reduce_loop_shaping(r2, "balanced_residualization", 10)
    assert red1.core.order == red2.core.order == 10
    assert red1.controller.nstates == red2.controller.nstates == 16
    assert np.allclose(red2.Wi, r2.Wi, rtol=1e-6)  # residualization keeps the DC gain, so eq. (13) is unchanged
    one = _z_step(G, red1.controller, False)
    two = _z_step(G, red2.controller, True)
    assert one["overshoot"] > 2 * two["overshoot"]  # measured 51.6 % vs 20.2 %


def test_reducing_the_weighted_controller_to_10_states_destabilizes(stage_eq21):
    """Why the core is reduced: K = W1 Ks (20 minimal states) at order 10 loses stability on this model."""
    G, r1, _ = stage_eq21
    with pytest.raises(ReductionError, match="destabilizes"):
        reduce_system(r1.controller, "balanced_residualization", 10, plant=G)


# ----------------------------------------------------------------------------- the stage (eqs. 25-26)


@pytest.fixture(scope="module")
def stage_eq25():
    G = stage.build({}).system
    return G, loop_shaping_1dof(G, W1_EQ25), loop_shaping_2dof(G, W1_EQ25, MO, 1.0)


@pytest.mark.slow
def test_stage_eq25_overshoot_target(stage_eq25):
    """Issue target: reduced (10-state) 2-DOF controller, 10 um z step, overshoot <= 20 % (measured 11.2 %)."""
    G, r1, r2 = stage_eq25
    red2 = reduce_loop_shaping(r2, "balanced_residualization", 10)
    two = _z_step(G, red2.controller, True)
    assert two["overshoot"] <= 0.20
    one = _z_step(G, reduce_loop_shaping(r1, "balanced_residualization", 10).controller, False)
    assert one["overshoot"] > 3 * two["overshoot"]  # measured 56.2 %
    trunc = _z_step(G, reduce_loop_shaping(r2, "balanced_truncation", 10).controller, True)
    assert trunc["overshoot"] <= 0.20 and trunc["settling_time"] <= 0.025  # measured 16.3 %, 22.7 ms


def test_stage_eq25_shaped_part_reduction_misses_settling(stage_eq25):
    """Why the implemented controller is reduced: the shaped-plant part residualized to 10 states, W1 re-attached,
    gives a 16-state controller that settles in 25.9 ms (rho = 1), just outside the 25 ms of the paper."""
    G, _, r2 = stage_eq25
    red = reduce_loop_shaping(r2, "balanced_residualization", 10)
    assert red.controller.nstates == 16
    assert _z_step(G, red.controller, True)["settling_time"] > 0.025


def test_stage_eq25_implemented_controller_at_10_states(stage_eq25):
    """Issue 16 item 6: the whole 2-DOF controller taking [r; y] (31 states, 30 minimal) reduced to 10 states by
    closed-loop weighted residualization meets the step target (overshoot <= 20 %, settling <= 25 ms; measured
    0 % and 20.4 ms); 9 states cannot (the loop is unstable: 5 near-integrators and 5 stabilizing states are
    needed for five unstable coordinates), so 10 is the smallest order."""
    G, _, r2 = stage_eq25
    red = reduce_loop_shaping(r2, "balanced_residualization", 10, part="implemented")
    K = red.controller
    assert red.part == "implemented" and K.nstates == 10 and K.ninputs == 10 and K.noutputs == 6
    assert red.closed_loop_max_real_pole < 0 and red.Wi is None
    # residualization keeps K's DC gain, so eq. (13)'s exact DC tracking survives (checked by _z_step)
    two = _z_step(G, K, True)
    assert two["overshoot"] <= 0.20 and two["settling_time"] <= 0.025
    # weighting "auto" kept W to [y; u] (closed-loop change 0.27 of the peak against 0.45 with y alone); its weighted
    # Hankel singular values have their gap after ten (0.73 -> 0.34)
    assert red.weighting == "yu" and red.closed_loop_error < 0.35
    assert red.core.hsv[9] > 2 * red.core.hsv[10]
    alone = reduce_implemented(r2, "balanced_residualization", 10, weighting="y")
    assert alone.closed_loop_error > red.closed_loop_error and alone.controller.nstates == 10
    with pytest.raises(ReductionError, match="destabilizes"):
        reduce_loop_shaping(r2, "balanced_residualization", 9, part="implemented")
    # five near-integrators (W1's pole at -1e-4) are left, one per coordinate; the sixth, W1's state on the twist
    # direction the plant cannot see (the full controller's slow hidden mode), is gone
    slow = np.sort(np.abs(np.linalg.eigvals(np.asarray(K.A))))[:6]
    assert np.all(slow[:5] < 2e-4) and slow[5] > 1.0


def test_implemented_reduction_refusals(stage_eq25):
    G, r1, _ = stage_eq25
    with pytest.raises(ReductionError, match="no frequency-weighted form"):
        reduce_loop_shaping(r1, "hankel_norm", 10, part="implemented")
    with pytest.raises(ReductionError, match="unknown part"):
        reduce_loop_shaping(r1, "balanced_residualization", 10, part="whole")
    with pytest.raises(ReductionError, match="unknown weighting"):
        reduce_implemented(r1, "balanced_residualization", 10, weighting="u")
    red = reduce_loop_shaping(r1, "balanced_residualization", 10, part="implemented")  # one DOF: u = K e
    assert red.controller.nstates == 10 and _z_step(G, red.controller, False)["stable"]
    assert red.weighting == "y"  # W to [y; u] loses this loop at 10 states (measured), so auto keeps y


# ----------------------------------------------------------------------------- integrators through a spec

INTEGRATOR_SPEC = """
name: integrator
plant: {tf: {num: [4.0], den: [1.0, 0.0, -4.0]}, inputs: [u], outputs: [y]}
systems:
  W1: {zpk: {gain: 2.0, zeros: [-2.0], poles: [0.0]}}      # integral action kept as an integrator
  Mo: {second_order: {omega_n: 5.0, overshoot: 1.0e-3}}
designs:
  ls: {method: loop_shaping, W1: W1, reduce: {method: balanced_residualization, order: 2}, discretize: {dt: 1.0e-3}}
  ls2: {method: loop_shaping_2dof, W1: W1, Mo: Mo, rho: 1.0, discretize: {dt: 1.0e-3}}
simulation: {t_final: 10.0, reference: [1.0], controllers: [full, reduced, discrete]}
"""


def test_integrator_weight_through_the_pipeline():
    """A spec's W1 = 2 (s + 2) / s for loop shaping: designed, reduced, discretized (Tustin maps the integrator to
    z = 1), simulated with zero steady-state error; the same weight in an H-infinity interconnection stays refused."""
    from maglev_cli.errors import SpecError
    from maglev_cli.model.build import build_systems
    from maglev_cli.pipeline.run import run_spec
    from maglev_cli.spec import parse_spec

    run = run_spec(parse_spec(INTEGRATOR_SPEC), INTEGRATOR_SPEC)
    for d in run.designs:
        assert d.discrete is not None
        assert np.max(np.abs(np.linalg.eigvals(np.asarray(d.discrete.A)))) == pytest.approx(1.0, abs=1e-12)
        for sim in d.simulations.values():
            assert sim.attrs["stable"] and sim.attrs["final_value"] == pytest.approx(1.0, abs=1e-6)
    other = INTEGRATOR_SPEC.replace("W1: W1, reduce", "W1: Mo, reduce").replace("W1: W1, Mo", "W1: Mo, Mo")
    with pytest.raises(SpecError, match="e.g. s \\+ 1e-4") as info:
        build_systems(parse_spec(other))
    assert info.value.key_path == "systems.W1"
