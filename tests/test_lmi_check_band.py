"""The robust-performance check's band grid (synthesis/lmi/check.py): a lightly damped filter's swept band is sampled.

With a real parameter moving the filter's pole over omega0 (1 +- r), mu of the robust-performance problem
is large across that band, while the delta = 0 loop has its lightly damped poles only at the centre.
"""

from __future__ import annotations

import numpy as np
import pytest

from maglev_cli.model.plants import unbalance
from maglev_cli.synthesis.lmi.check import _band_points, close_uncertainty, robust_performance_check
from maglev_cli.synthesis.lmi.robust import robust_lmi_synthesis
from maglev_cli.systems import frequency_response, lower_lft, state_space

W0, R = 125.66, 0.01


def test_band_points_cover_each_moving_cluster_widened():
    moving = [np.array([1.0, 100.0 * (1 + 0.01 * d)]) for d in np.linspace(-1, 1, 5)]
    band = _band_points(moving, n_points=41)
    # the fixed pole at 1 rad/s does not move: no band there; the moving one spans 99..101, widened by half
    assert band.size == 41
    assert band.min() == pytest.approx(98.0) and band.max() == pytest.approx(102.0)
    assert _band_points([np.array([5.0])] * 3).size == 0


@pytest.fixture(scope="module")
def oscillator_loop():
    """One channel of eq. (27) at the paper's zeta = 1e-5 on a stable first-order plant, robust LMI design."""
    f = unbalance.disturbance_filter(W0, R, zeta=1e-5, n_channels=1)
    one = np.zeros((0, 1))
    G = state_space([[-50.0]], [[1.0]], [[100.0]], [[0.0]])
    P = unbalance.output_disturbance_plant(G, state_space(np.zeros((0, 0)), one, one.T, [[10.0]]),
                                           state_space(np.zeros((0, 0)), one, one.T, [[0.1]]), f)
    rob = robust_lmi_synthesis(P, 1, 1, f.structure, mu=False)
    return lower_lft(P, rob.controller, 1, 1), f.structure, rob.gamma


def test_check_samples_the_band_and_its_peak_is_tight(oscillator_loop):
    M, structure, gamma = oscillator_loop
    c = robust_performance_check(M, structure, gamma, n_grid=11)
    in_band = (c.omega > W0 * (1 - 1.5 * R)) & (c.omega < W0 * (1 + 1.5 * R))
    assert np.count_nonzero(in_band) >= 20
    assert c.mu_upper_peak <= 1.0 and c.passed
    # the peak's gap (issue 17: 1.86 against 0.93 on the spindle before the band grid and the LMI fallback)
    assert c.mu_upper_peak <= 1.02 * c.mu_lower_peak
    # independent of mu: at every frequency mu >= sigma_max of the performance channel of the frozen loop / gamma
    # (Delta_p alone; any |delta| <= 1 is allowed), so the frozen loops' largest gain on the band bounds the peak
    w = W0 * (1 + R * np.linspace(-1.5, 1.5, 301))
    frozen = max(np.sqrt((np.abs(frequency_response(close_uncertainty(M, 2, d * np.eye(2)), w)) ** 2).sum(axis=0)).max()
                 for d in np.linspace(-1, 1, 41)) / gamma  # sigma_max of the 2x1 column [z_p; z_u] / w
    assert c.mu_upper_peak >= frozen * (1 - 1e-3)
