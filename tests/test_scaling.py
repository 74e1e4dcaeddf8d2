"""Badly scaled channels: loops detected structurally, automatic channel scaling for H-infinity."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from maglev_cli.errors import SpecError
from maglev_cli.model.interconnect import assemble
from maglev_cli.spec.interconnection import InterconnectionSpec
from maglev_cli.systems import frequency_response


def _gain(k: float) -> ct.StateSpace:
    return ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[k]])


def _chain(k_in: float, k_out: float, feedback: bool = False) -> InterconnectionSpec:
    """G between two hand-scaling gains (k_in before, k_out after); with feedback, y closes a loop on G's input."""
    sums = {"e": ["-y"]}
    if feedback:
        sums["g_in"] = ["a", "-y"]
    return InterconnectionSpec(
        exogenous=["w"], control=["u"], errors=["z"], measurements=["e"],
        blocks=[
            {"system": "k_in", "input": ["u"], "output": "a"},
            {"system": "G", "input": ["g_in" if feedback else "a"], "output": "b"},
            {"system": "k_out", "input": ["b"], "output": "y"},
            {"system": "W", "input": ["y"], "output": "z"},
        ],
        sums={**sums, **({} if feedback else {})},
    )


def test_loop_free_chain_with_wide_gains_is_not_an_algebraic_loop():
    """Gains 1.4e-5 ... 1e6 in a chain (the issue's hand scaling): P is their product, no loop refused."""
    G = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[2.0]])  # direct feedthrough 2 through the chain
    systems = {"k_in": _gain(1.4e-5), "G": G, "k_out": _gain(1e6), "W": _gain(1e-6)}
    gp = assemble(_chain(1.4e-5, 1e6), systems)
    omega = np.logspace(-2, 2, 7)
    g = frequency_response(G, omega)[0, 0]
    P = frequency_response(gp.system, omega)
    # independent closed form: y = 1e6 G(s) 1.4e-5 u, z = 1e-6 y, e = -y
    np.testing.assert_allclose(P[0, 1], 1e-6 * 1e6 * g * 1.4e-5, rtol=1e-12)
    np.testing.assert_allclose(P[1, 1], -1e6 * g * 1.4e-5, rtol=1e-12)


def test_structural_loop_without_solution_is_still_refused():
    """A unit static loop y = a - y through G = 1 ... with a = 1, I - F D = 0 has no solution: refused."""
    spec = InterconnectionSpec(
        exogenous=["w"], control=["u"], errors=["z"], measurements=["y"],
        blocks=[{"system": "G", "input": ["g_in"], "output": "y"}, {"system": "W", "input": ["w"], "output": "z"}],
        sums={"g_in": ["u", "y"]},  # g_in = u + y, y = g_in: (1 - 1) y = u
    )
    with pytest.raises(SpecError, match="algebraic loop"):
        assemble(spec, {"G": _gain(1.0), "W": _gain(1.0)})


def test_structural_loop_with_wide_gains_is_solved():
    """A real loop y = 1e6 G(1.4e-5 u - y) with badly scaled but invertible I - F D is solved, not refused."""
    G = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[2.0]])
    systems = {"k_in": _gain(1.4e-5), "G": G, "k_out": _gain(1e6), "W": _gain(1.0)}
    gp = assemble(_chain(1.4e-5, 1e6, feedback=True), systems)
    omega = np.logspace(-2, 2, 7)
    g = frequency_response(G, omega)[0, 0]
    y_over_u = 1e6 * g * 1.4e-5 / (1 + 1e6 * g)  # independent closed form of the loop
    np.testing.assert_allclose(frequency_response(gp.system, omega)[0, 1], y_over_u, rtol=1e-9)


# --------------------------------------------------------------------------- constant channel scaling
from maglev_cli.synthesis.scaling import (  # noqa: E402
    constant_scaled, hinf_channel_scaling, minimax_constant_d, osborne_d,
)
from maglev_cli.uncertainty import Block, BlockStructure  # noqa: E402


def _two_scalar_blocks() -> BlockStructure:
    return BlockStructure.of([Block("a", "complex_scalar"), Block("b", "complex_scalar")])


def test_minimax_and_osborne_of_a_coupling_pair_have_the_closed_form():
    """M = [[0, a], [b, 0]]: D M D^-1 = [[0, a d], [b / d, 0]], smallest peak sqrt(a b) at d = sqrt(b / a)."""
    a, b = 1e-6, 1e4
    M = np.zeros((2, 2, 3), dtype=complex)
    M[0, 1, :], M[1, 0, :] = a, b
    st = _two_scalar_blocks()
    d, peak = minimax_constant_d(M, st)
    assert d[-1] == 1.0
    assert d[0] == pytest.approx(np.sqrt(b / a), rel=1e-3)
    assert peak == pytest.approx(np.sqrt(a * b), rel=1e-3)
    np.testing.assert_allclose(osborne_d(np.array([[0.0, a], [b, 0.0]])), [np.sqrt(b / a), 1.0], rtol=1e-6)


def test_constant_scaled_plant_is_d_p_d_inverse():
    """The scaled plant's response equals diag(d, 1, I_y) P(jw) diag(1/d, 1, I_u), computed here directly."""
    P = ct.ss(-np.diag([1.0, 2.0, 3.0, 4.0]), np.arange(12.0).reshape(4, 3) - 5.0,
              np.arange(12.0).reshape(3, 4) / 7.0, np.eye(3) + 0.5)
    st = _two_scalar_blocks()
    Ps = constant_scaled(P, st, [1e-3], 1, 1)
    omega = np.logspace(-1, 2, 5)
    left, right = np.array([1e-3, 1.0, 1.0]), np.array([1e3, 1.0, 1.0])
    expected = left[:, None, None] * frequency_response(P, omega) * right[None, :, None]
    np.testing.assert_allclose(frequency_response(Ps, omega), expected, rtol=1e-12, atol=1e-14)


@pytest.fixture(scope="module")
def amb():
    """specs/amb_axis.yaml's H-infinity problem (SI units: metres against amperes) and its K step."""
    from maglev_cli.model.build import build_generalized_plant, build_plant
    from maglev_cli.spec import load_spec
    from maglev_cli.synthesis.hinf import hinf_synthesis

    spec, _ = load_spec("specs/amb_axis.yaml")
    gp = build_generalized_plant(spec, build_plant(spec), "hinf")

    def k_step(P, gamma="optimal", margin=0.01, tol=1e-4):
        return hinf_synthesis(P, gp.n_y, gp.n_u, gamma, gamma_margin=margin, gamma_tolerance=tol, check=False)

    def gamma_of(P, tol=2e-2):  # 2 %: as pipeline/methods.py; the hand reference at 1 %
        return k_step(P, margin=0.0, tol=tol).gamma_optimal

    return gp, k_step, gamma_of


def test_unscaled_hinf_warns_with_the_numbers(amb, beam_gp):
    """scale_channels: none on the AMB (gamma 3e4 from units) warns, naming d and the option; the beam does not."""
    gp, k_step, gamma_of = amb
    h = k_step(gp.system)
    out, attrs, msgs = hinf_channel_scaling(gp.system, gp.structure, gp.n_y, gp.n_u, h, "none",
                                            k_step=k_step, gamma_of=gamma_of)
    assert out is h and attrs == {"scale_channels": "none"}
    assert len(msgs) == 1 and "badly scaled" in msgs[0] and "scale_channels: auto" in msgs[0] and "Delta_I" not in msgs[0]
    from maglev_cli.synthesis.hinf import hinf_synthesis

    hb = hinf_synthesis(beam_gp.system, beam_gp.n_y, beam_gp.n_u, "optimal")
    assert hinf_channel_scaling(beam_gp.system, beam_gp.structure, beam_gp.n_y, beam_gp.n_u, hb, "none",
                                k_step=None, gamma_of=None)[2] == []


@pytest.mark.slow
def test_auto_channel_scaling_within_10_percent_of_the_best_hand_scaling(amb):
    """Issue 15 target: gamma of scale_channels: auto within 10 % of the best hand-scaled problem.

    The reference is found independently here: Powell's method (not Nelder-Mead) over log d from the
    identity (not from the minimax start), each point a bisection on the hand-scaled plant.
    """
    from scipy.optimize import minimize

    gp, k_step, gamma_of = amb
    st = gp.structure
    h = k_step(gp.system)
    out, attrs, msgs = hinf_channel_scaling(gp.system, st, gp.n_y, gp.n_u, h, "auto",
                                            k_step=k_step, gamma_of=gamma_of, names=[b.name for b in st.blocks])
    assert out is not h and attrs["scale_channels"] == "auto"
    assert out.gamma < 0.01 * h.gamma  # 3e4 -> about 1
    # the stored d reproduces the design: the scaled plant's closed-loop norm with the controller
    from maglev_cli.systems import hinf_norm, lower_lft

    Ps = constant_scaled(gp.system, st, attrs["channel_scaling_d"], gp.n_y, gp.n_u)
    assert hinf_norm(lower_lft(Ps, out.controller, gp.n_y, gp.n_u))[0] == pytest.approx(out.closed_loop_norm, rel=1e-3)

    def hand(x):
        try:
            return np.log(gamma_of(constant_scaled(gp.system, st, np.exp(x), gp.n_y, gp.n_u), tol=1e-2))
        except Exception:
            return 50.0

    best = minimize(hand, np.zeros(len(st.blocks) - 1), method="Powell",
                    options={"maxfev": 200, "xtol": 2e-2, "ftol": 1e-3})
    gamma_hand = float(np.exp(best.fun))
    assert out.gamma <= 1.10 * gamma_hand, (out.gamma, gamma_hand, msgs)
