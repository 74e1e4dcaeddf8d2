"""Worst-case analysis (verification/worstcase.py): margins from mu_RS, destabilizing perturbations, wcgain bounds.

The expected numbers are computed in the tests themselves:

- a first-order loop with one real parameter, ``x' = -(a0 + k + h delta) x + d``, ``y = x``: its
  worst-case gain ``max_delta 1 / (a0 + k + h delta) = 1 / (a0 + k - h)`` (the corner delta = -1) and its
  stability margin ``(a0 + k) / h`` (delta = -(a0 + k) / h puts the pole at 0) are closed forms; the
  value found by sampling delta densely lies between the bounds;
- a loop with one complex scalar block: mu_RS = |M11| exactly, and the worst-case gain over the unit disk
  is ``max over omega and |delta| = 1 of |F_u(M(j omega), delta)|`` (maximum modulus), sampled densely.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.model.parametric import UncertainParameter
from maglev_cli.systems import frequency_response, hinf_norm
from maglev_cli.uncertainty import Block, BlockStructure
from maglev_cli.verification.robustness import closed_loop, verify_controller
from maglev_cli.verification.worstcase import (close_perturbation, realize_perturbation, summary_line,
                                               worst_case_analysis)

GRID = {"omega_min": 1e-3, "omega_max": 1e3, "points_per_decade": 30}


def _real_parameter_loop(a0=1.0, h=2.0, k=2.0):
    """x' = -a0 x - h w_d + w_p + u, z_d = z_p = y = x; a = a0 + h delta; u = -k y."""
    P = ct.ss([[-a0]], [[-h, 1.0, 1.0]], [[1.0], [1.0], [1.0]], np.zeros((3, 3)))
    st = BlockStructure.of([Block("delta_a", "real_scalar"), Block("perf", "complex_scalar")])
    gp = GeneralizedPlant(P, 2, 1, 2, 1, ("w_d", "w_p", "u"), ("z_d", "z_p", "y"), st, (1,))
    K = ct.ss([], [], [], [[-k]])
    return gp, K


def test_real_parameter_corner_worst_case_and_margin():
    a0, h, k = 1.0, 2.0, 2.0
    gp, K = _real_parameter_loop(a0, h, k)
    v = verify_controller(gp, K, **GRID)
    w = worst_case_analysis(closed_loop(gp, K), gp.structure, gp.performance_blocks, v,
                            {"delta_a": UncertainParameter("a", a0, deviation=h)})
    exact = 1.0 / (a0 + k - h)
    sampled = max(1.0 / (a0 + k + h * d) for d in np.linspace(-1, 1, 2001))  # DC gain is the peak here
    assert w.gain_lower <= sampled * (1 + 1e-9) <= w.gain_upper * (1 + 1e-9)
    assert w.gain_lower == pytest.approx(exact, rel=1e-6)
    assert w.gain_upper <= exact * 1.01  # the bisection's tolerance
    assert w.nominal_gain == pytest.approx(1.0 / (a0 + k), rel=1e-3)
    worst = w.worst[0]
    assert worst.value_real == pytest.approx(-1.0) and worst.parameter == "a"
    assert worst.parameter_value == pytest.approx(a0 - h)
    # the margin: guaranteed 1 / mu_RS upper exactly; the destabilizing delta found at the closed form
    assert w.margin_lower == 1.0 / float(np.max(v.rs_upper))
    assert w.margin_lower == pytest.approx((a0 + k) / h, rel=1e-3)
    assert w.margin_upper == pytest.approx((a0 + k) / h, rel=1e-5)
    assert w.destabilizing[0].value_real == pytest.approx(-(a0 + k) / h, rel=1e-5)
    assert w.destabilizing_residual < 1e-5 and w.destabilizing_pole_distance < 1e-5
    assert "a at" in summary_line(w) and "destabilizes" in summary_line(w)


def _complex_loop():
    """G = 2 / (s + 1) with input multiplicative uncertainty W_I = 0.15 (s + 1) / (0.05 s + 1), sensitivity weight."""
    G = ct.ss(ct.tf([2.0], [1.0, 1.0]))
    WI = ct.ss(ct.tf([0.15, 0.15], [0.05, 1.0]))
    Wp = ct.ss(ct.tf([0.5], [1.0, 0.1]))
    # inputs [w_I, w_p, u], outputs [z_I, z_p, y]: u_p = u + w_I, v = G u_p + w_p, z_I = W_I u, z_p = W_p v, y = v
    inter = ct.interconnect(
        [ct.ss(G.A, G.B, G.C, G.D, inputs="u_p", outputs="yG", name="G"),
         ct.ss(WI.A, WI.B, WI.C, WI.D, inputs="u", outputs="z_I", name="WI"),
         ct.ss(Wp.A, Wp.B, Wp.C, Wp.D, inputs="v", outputs="z_p", name="Wp"),
         ct.summing_junction(["u", "w_I"], "u_p", name="s1"),
         ct.summing_junction(["yG", "w_p"], "v", name="s2")],
        inputs=["w_I", "w_p", "u"], outputs=["z_I", "z_p", "v"])
    P = ct.ss(inter.A, inter.B, inter.C, inter.D)
    st = BlockStructure.of([Block("Delta_I", "complex_scalar"), Block("perf", "complex_scalar")])
    gp = GeneralizedPlant(P, 2, 1, 2, 1, ("w_I", "w_p", "u"), ("z_I", "z_p", "y"), st, (1,))
    K = ct.ss(ct.tf([-3.0, -3.0], [1.0, 0.01]))  # u = -3 (s + 1)/(s + 0.01) y
    return gp, K


def test_complex_block_bounds_bracket_sampling():
    gp, K = _complex_loop()
    v = verify_controller(gp, K, **GRID)
    M = closed_loop(gp, K)
    w = worst_case_analysis(M, gp.structure, gp.performance_blocks, v)
    # independent: mu_RS of one complex scalar is |M11|; the gain's maximum over |delta| <= 1 is on |delta| = 1
    omega = np.logspace(-3, 3, 3000)
    H = frequency_response(M, omega)
    assert w.margin_lower == pytest.approx(1.0 / np.abs(H[0, 0]).max(), rel=2e-3)
    assert w.margin_lower == 1.0 / float(np.max(v.rs_upper))
    theta = np.exp(1j * np.linspace(0, 2 * np.pi, 721))[:, None]
    Fu = H[1, 1][None] + H[1, 0][None] * theta * H[0, 1][None] / (1 - H[0, 0][None] * theta)
    sampled = float(np.abs(Fu).max())
    assert w.gain_lower <= sampled * (1 + 1e-3)  # a lower bound (the sampling is nearly exact)
    assert w.gain_lower >= sampled * (1 - 1e-2)  # and a tight one
    assert sampled <= w.gain_upper * (1 + 1e-3)
    assert w.gain_upper <= sampled * 1.02
    # the worst perturbation is in the set, and the destabilizing one sits on the imaginary axis
    assert all(e.gain <= 1 + 1e-9 for e in w.worst)
    assert w.margin_upper == pytest.approx(w.margin_lower, rel=1e-3)
    assert w.destabilizing_residual < 1e-6 and w.destabilizing_pole_distance < 1e-5


def test_realized_perturbation_interpolates_with_its_norm():
    st = BlockStructure.of([Block("r", "real_scalar"), Block("c", "complex_scalar", 2, 2),
                            Block("f", "complex_full", 2, 3)])
    rng = np.random.default_rng(3)
    u, vv = rng.normal(size=2) + 1j * rng.normal(size=2), rng.normal(size=3) + 1j * rng.normal(size=3)
    full = 0.7 * np.outer(u / np.linalg.norm(u), vv.conj() / np.linalg.norm(vv))
    delta = st.assemble([np.array([[-0.4]]), (0.3 - 0.5j) * np.eye(2), full])
    for dt in (None, 1e-3):
        D = realize_perturbation(st, delta, 12.0, dt)
        H = frequency_response(D, np.array([12.0]))[..., 0]
        assert np.allclose(H, delta, atol=1e-9)
        assert hinf_norm(D)[0] == pytest.approx(max(0.4, abs(0.3 - 0.5j), 0.7), rel=1e-6)


def test_close_perturbation_matches_constant_lft():
    gp, K = _real_parameter_loop()
    M = closed_loop(gp, K)
    st = BlockStructure.of([Block("delta_a", "real_scalar")])
    cl = close_perturbation(M, np.array([0]), np.array([0]), np.array([1]), np.array([1]),
                            realize_perturbation(st, np.array([[0.5]]), 1.0))
    # a = 1 + 2 * 0.5 = 2, closed loop pole -(2 + 2) = -4, DC gain 1/4
    assert np.allclose(np.linalg.eigvals(cl.A), [-4.0])
    assert frequency_response(cl, np.array([0.0]))[0, 0, 0].real == pytest.approx(0.25)


def test_beam_reference_worst_case_brackets_sampling():
    """The beam paper's K2 (eq. 21): one complex additive block, so the sampled worst case is nearly exact."""
    from maglev_cli.model.build import build_generalized_plant, build_plant
    from maglev_cli.pipeline.design import analyze_reference
    from maglev_cli.spec import load_spec

    spec, _ = load_spec("specs/beam.yaml")
    plant = build_plant(spec)
    gp = build_generalized_plant(spec, plant)
    r = analyze_reference(spec, "K2", gp)
    assert set(r.worst_case) == {"full", "discrete"}
    w = r.worst_case["full"]
    assert w.margin_lower == 1.0 / float(np.max(r.verification.rs_upper))
    # dense sampling, and denser around the peak (lightly damped beam modes near 28 rad/s)
    omega = np.sort(np.concatenate([np.logspace(-1, 4, 4000), w.gain_omega * np.linspace(0.95, 1.05, 4001)]))
    H = frequency_response(closed_loop(gp, r.controller), omega)
    theta = np.exp(1j * np.linspace(0, 2 * np.pi, 721))[:, None]
    Fu = H[1, 1][None] + H[1, 0][None] * theta * H[0, 1][None] / (1 - H[0, 0][None] * theta)
    sampled = float(np.abs(Fu).max())
    assert w.gain_lower <= sampled * (1 + 1e-3) and sampled <= w.gain_upper * (1 + 1e-3)
    assert w.gain_upper <= 1.03 * w.gain_lower


def test_mixed_real_and_complex_bounds_bracket_sampling():
    """x' = -(1 + 0.5 delta_r) x + u (1 + 0.3 delta_c) + d, u = -2 y: real and complex blocks at once.

    At each frequency a constant complex delta_c is reached by an all-pass system, so the worst case is the
    maximum over omega, delta_r in [-1, 1] and |delta_c| = 1 of |F_u(M(j omega), diag(delta_r, delta_c))|
    (maximum modulus in delta_c), sampled here on a dense grid of all three.
    """
    a0, h, wi, k = 1.0, 0.5, 0.3, 2.0
    # inputs [w_r, w_c, w_p, u], outputs [z_r, z_c, z_p, y]
    B = [[-h, 1.0, 1.0, 1.0]]
    C = [[1.0], [0.0], [1.0], [1.0]]
    D = np.zeros((4, 4))
    D[1, 3] = wi
    P = ct.ss([[-a0]], B, C, D)
    st = BlockStructure.of([Block("delta_r", "real_scalar"), Block("delta_c", "complex_scalar"),
                            Block("perf", "complex_scalar")])
    gp = GeneralizedPlant(P, 3, 1, 3, 1, ("w_r", "w_c", "w_p", "u"), ("z_r", "z_c", "z_p", "y"), st, (2,))
    K = ct.ss([], [], [], [[-k]])
    v = verify_controller(gp, K, **GRID)
    M = closed_loop(gp, K)
    w = worst_case_analysis(M, st, (2,), v)
    omega = np.logspace(-3, 3, 600)
    H = np.moveaxis(frequency_response(M, omega), -1, 0)  # (F, 3, 3)
    dr = np.linspace(-1, 1, 81)[:, None, None]
    dc = np.exp(1j * np.linspace(0, 2 * np.pi, 180))[None, :, None]
    best = 0.0
    for Hf in H:
        Muu, Mup, Mpu, Mpp = Hf[:2, :2], Hf[:2, 2], Hf[2, :2], Hf[2, 2]
        # F_u = Mpp + Mpu D (I - Muu D)^-1 Mup with D = diag(dr, dc), solved in closed form for 2x2
        a, b, c, d = 1 - Muu[0, 0] * dr, -Muu[0, 1] * dc, -Muu[1, 0] * dr, 1 - Muu[1, 1] * dc
        det = a * d - b * c
        x0 = (d * Mup[0] - b * Mup[1]) / det
        x1 = (a * Mup[1] - c * Mup[0]) / det
        best = max(best, float(np.abs(Mpp + Mpu[0] * dr * x0 + Mpu[1] * dc * x1).max()))
    assert w.margin_lower == 1.0 / float(np.max(v.rs_upper))
    assert best <= w.gain_upper * (1 + 1e-3)
    assert w.gain_lower <= w.gain_upper and w.gain_lower >= 0.97 * best


def test_not_robustly_stable_set_has_unbounded_worst_case_gain():
    """With h = 4 the parameter box reaches a = -3: delta = -(1 + 2) / 4 = -0.75 destabilizes (inside the set)."""
    a0, h, k = 1.0, 4.0, 2.0
    gp, K = _real_parameter_loop(a0, h, k)
    v = verify_controller(gp, K, **GRID)
    w = worst_case_analysis(closed_loop(gp, K), gp.structure, gp.performance_blocks, v)
    assert w.margin_upper == pytest.approx((a0 + k) / h, rel=1e-5) and w.margin_upper < 1
    assert np.isinf(w.gain_lower) and np.isinf(w.gain_upper)
    assert "unbounded" in summary_line(w)
