"""Channel symmetry in the LMI synthesis: the split into even and odd halves is exact.

Expected values come from the same synthesis on the whole plant (the split
disabled): the invariant optimum of the whole is the larger half's, so both
routes must agree.
"""

from __future__ import annotations

import numpy as np
import pytest

from maglev_cli.model.plants import unbalance
from maglev_cli.synthesis.lmi import robust
from maglev_cli.synthesis.lmi.symmetry import find_split
from maglev_cli.systems import frequency_response, state_space


def _two_channel_plant(coupling: float = 0.4, zeta: float = 1e-2, r: float = 0.05):
    """Two equal unstable channels 1/(s - 1) coupled symmetrically, the uncertain filter of eq. (27) on each."""
    G = state_space([[1.0, coupling], [coupling, 1.0]], np.eye(2), np.eye(2), np.zeros((2, 2)))
    W_p = state_space([[-0.02, 0.0], [0.0, -0.02]], np.eye(2), 1.98 * np.eye(2), 0.5 * np.eye(2))
    W_u = state_space(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), 0.1 * np.eye(2))
    f = unbalance.disturbance_filter(3.0, r, zeta=zeta, kappa=0.05, n_channels=2)
    return unbalance.output_disturbance_plant(G, W_p, W_u, f), f


def test_split_reproduces_the_plant():
    P, f = _two_channel_plant()
    split = find_split(P, f.n_p, 2, 2)
    assert split is not None and split.sizes == ((2, 1, 1), (2, 1, 1))
    assert sum(h.nstates for h in split.halves) == P.nstates
    # Joining two arbitrary controllers gives a controller of the right size whose channels mix as V_u, V_y say.
    K = split.controller(state_space([[-1.0]], [[1.0]], [[2.0]], [[0.5]]), state_space([[-3.0]], [[1.0]], [[1.0]], [[0.0]]))
    w = np.array([0.1, 1.0, 10.0])
    H = frequency_response(K, w)
    np.testing.assert_allclose(H[0, 0], H[1, 1], rtol=1e-12)  # a symmetric controller
    np.testing.assert_allclose(H[0, 1], H[1, 0], rtol=1e-12)


def test_plant_without_symmetry_is_not_split():
    G = state_space([[1.0, 0.4], [0.1, 1.0]], np.eye(2), np.eye(2), np.zeros((2, 2)))  # unequal coupling
    W = state_space(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.eye(2))
    f = unbalance.disturbance_filter(3.0, 0.05, zeta=1e-2, kappa=0.05, n_channels=2)
    P = unbalance.output_disturbance_plant(G, W, W, f)
    assert find_split(P, f.n_p, 2, 2) is None


def test_split_synthesis_equals_the_whole(monkeypatch):
    """Robust LMI (Theorem 2) with and without the split: the same gamma_opt; both controllers verified."""
    P, f = _two_channel_plant()
    halves = robust.robust_lmi_synthesis(P, 2, 2, f.structure, n_grid=5, mu=False)
    assert any("channel symmetry" in n for n in halves.notes)
    monkeypatch.setattr(robust, "find_split", lambda *a, **k: None)
    whole = robust.robust_lmi_synthesis(P, 2, 2, f.structure, n_grid=5, mu=False)
    assert not any("channel symmetry" in n for n in whole.notes)
    assert halves.gamma_optimal == pytest.approx(whole.gamma_optimal, rel=1e-3)
    assert halves.check.passed and halves.check.worst_norm <= halves.gamma * (1 + 1e-3)
    # The joined multiplier is in the class of eq. (6): D > 0, G = -G'.
    assert np.all(np.linalg.eigvalsh(halves.multiplier["D"]) > 0)
    np.testing.assert_allclose(halves.multiplier["G"], -halves.multiplier["G"].T, atol=1e-12)


def test_spindle_has_the_channel_symmetry():
    """The 4-axis rotor (Table 1, symmetric rotor, equal weights per bearing plane): two halves of 14 states
    with 4 uncertainty channels, 2 controls and 2 measurements each."""
    from maglev_cli.model.plants import spindle
    from maglev_cli.synthesis.lmi.weights import absorb_control_weight

    G = spindle.control_plant(spindle.build({}))
    f = unbalance.disturbance_filter(1200 * 2 * np.pi / 60, 0.03, zeta=1e-3)
    P = unbalance.output_disturbance_plant(G, *unbalance.paper_weights(), f)
    absorbed = absorb_control_weight(P, f.n_p, 4, 4)
    split = find_split(absorbed.plant, f.n_p, 4, 4)
    assert split is not None
    assert [h.nstates for h in split.halves] == [14, 14] and split.sizes == ((4, 2, 2), (4, 2, 2))
