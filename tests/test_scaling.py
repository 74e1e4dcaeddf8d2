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
