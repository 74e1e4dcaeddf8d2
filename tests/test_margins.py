"""Classical and disk margins (maglev_cli/verification/margins.py).

Sources of the expected numbers:
- closed form: for the loop l(s) = k / (s (s + 1)), S - 1/2 = (s^2 + s - k) / (2 (s^2 + s + k)), whose
  magnitude peaks at w = sqrt(k) with value sqrt(4 k + 1) / 2, so the balanced disk margin is
  alpha = 2 / sqrt(4 k + 1) (derived here from the definition alpha = 1 / ||S - 1/2||_inf of
  Seiler, Packard and Gahinet, "An introduction to disk margins", IEEE CSM 40(5), 2020, eq. for skew 0);
- the MIMO spinning-satellite example of that paper (Doyle's example: P = ss([[0, 10], [-10, 0]], I,
  [[1, 10], [-10, 1]], 0), C = [[1, -2], [0, 1]]), whose numbers MathWorks' diskmargin documentation
  prints: loop-at-a-time disk margin 2 in both output channels, multiloop output disk margin 0.3754
  (bounds 0.3754 .. 0.3762), gain range [0.6839, 1.4621], phase +-21.26 deg;
- classical margins: python-control's stability_margins on the same scalar loops.
"""

import control as ct
import numpy as np
import pytest

from maglev_cli.verification.margins import (classical_margins, disk_gain_range, disk_phase, loop_at_a_time,
                                             loop_margins)
from maglev_cli.systems import frequency_response


@pytest.mark.parametrize("k", [0.5, 1.0, 4.0])
def test_disk_margin_closed_form(k):
    G = ct.ss(ct.tf([k], [1, 1, 0]))
    K = ct.ss([], [], [], [[1.0]])
    m = loop_margins(G, K)
    assert m.closed_loop_stable
    expected = 2.0 / np.sqrt(4 * k + 1)
    for loop in m.loops:
        assert loop.disk_alpha == pytest.approx(expected, rel=1e-6)
        assert loop.disk_omega == pytest.approx(np.sqrt(k), rel=1e-3)
    for sim in m.simultaneous:  # one channel: simultaneous = loop at a time
        assert sim.alpha_lower == pytest.approx(expected, rel=1e-6)


def test_disk_ranges_formulae():
    # Seiler et al. 2020: D(alpha, 0) covers gains (2 - a)/(2 + a) .. (2 + a)/(2 - a), phase 2 atan(a/2)
    lo, hi = disk_gain_range(0.75)
    assert lo == pytest.approx(1.25 / 2.75) and hi == pytest.approx(2.75 / 1.25)
    assert disk_phase(0.75) == pytest.approx(np.degrees(2 * np.arctan(0.375)))
    assert disk_gain_range(2.5) == (0.0, float("inf"))


def test_spinning_satellite_published_numbers():
    P = ct.ss([[0, 10], [-10, 0]], np.eye(2), [[1, 10], [-10, 1]], np.zeros((2, 2)))
    C = ct.ss([], [], [], [[1.0, -2.0], [0.0, 1.0]])
    # The example's controller is u = C y in MATLAB's feedback(P*C, I) convention = negative feedback on e = -y.
    m = loop_margins(P, C)
    assert m.closed_loop_stable
    out = [loop for loop in m.loops if loop.point == "output"]
    for loop in out:
        assert loop.disk_alpha == pytest.approx(2.0, rel=1e-3)
    sim_out = next(s for s in m.simultaneous if s.point == "output")
    # published: the multiloop margin lies in [0.3754, 0.3762] (MATLAB's lower and upper bounds); with two
    # complex scalar blocks the D-scaled upper bound of mu is exact, so our guaranteed margin must fall inside
    assert 0.3754 - 1e-4 <= sim_out.alpha_lower <= 0.3762 + 1e-4
    assert sim_out.alpha_lower <= sim_out.alpha_upper * (1 + 1e-6)
    assert sim_out.omega == pytest.approx(0.0, abs=1e-6)  # published: Frequency 0
    # the published ranges belong to alpha = 0.3754: gains [0.6839, 1.4621], phase 21.26 deg
    assert disk_gain_range(0.3754)[0] == pytest.approx(0.6839, abs=1e-4)
    assert disk_gain_range(0.3754)[1] == pytest.approx(1.4621, abs=1e-4)
    assert disk_phase(0.3754) == pytest.approx(21.2607, abs=1e-3)
    assert (sim_out.gain_low, sim_out.gain_high) == pytest.approx(disk_gain_range(sim_out.alpha_lower))


def _scalar_loops():
    s = ct.tf("s")
    return [
        ct.ss(25 / (s**3 + 10 * s**2 + 10 * s + 10)),
        ct.ss(4 * (s + 1) / (s * (s + 2) * (s + 5))),
        ct.ss(10 / ((s + 1) * (s**2 + 0.4 * s + 4))),
        ct.ss(2 / (s + 1) ** 3),
    ]


@pytest.mark.parametrize("index", range(4))
def test_classical_margins_match_python_control(index):
    L = _scalar_loops()[index]
    omega = np.logspace(-3, 3, 3000)
    got = classical_margins(lambda w: frequency_response(L, w)[0, 0], omega)
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(L, epsw=1e-9)
    if np.isfinite(gm):
        assert got.gain_margin == pytest.approx(gm, rel=1e-6)
        assert got.phase_crossover == pytest.approx(wpc, rel=1e-6)
    else:
        assert not np.isfinite(got.gain_margin)
    if np.isfinite(pm):
        assert got.phase_margin == pytest.approx(pm, abs=1e-6)
        assert got.gain_crossover == pytest.approx(wgc, rel=1e-6)


def test_loop_margins_classical_per_channel_match_python_control():
    """Loop-at-a-time classical margins of a 2x2 loop against stability_margins of the same broken loops."""
    G = ct.ss(ct.tf([[[1], [0.2]], [[0.1], [2]]], [[[1, 1], [1, 1]], [[1, 3], [1, 2, 1]]]))
    K = ct.ss(ct.tf([[[3, 1], [0]], [[0], [1, 2]]], [[[1, 0], [1]], [[1], [1, 0]]]))
    m = loop_margins(G, K)
    assert m.closed_loop_stable
    for loop in m.loops:
        Lsys = ct.series(G, K) if loop.point == "input" else ct.series(K, G)
        i = loop.channel
        # the broken loop with the other channel closed, by python-control: feedback through diag(0, 1) or diag(1, 0)
        E = np.eye(2)
        E[i, i] = 0.0
        li = ct.minreal(ct.feedback(Lsys, ct.ss([], [], [], E))[i, i], verbose=False)
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(li, epsw=1e-9)
        if np.isfinite(gm):
            assert loop.gain_margin == pytest.approx(gm, rel=1e-6)
            assert loop.phase_crossover == pytest.approx(wpc, rel=1e-6)
        else:
            assert not np.isfinite(loop.gain_margin)
        assert loop.phase_margin == pytest.approx(pm, abs=1e-6)
        assert loop.gain_crossover == pytest.approx(wgc, rel=1e-6)
    assert any(np.isfinite(loop.gain_margin) for loop in m.loops)  # the test sees a finite gain margin


def test_loop_at_a_time_of_diagonal_loop_is_its_diagonal():
    L = np.zeros((2, 2, 3), dtype=complex)
    L[0, 0], L[1, 1] = [1, 2, 3], [4, 5, 6]
    np.testing.assert_allclose(loop_at_a_time(L, 1), [4, 5, 6])


def test_unstable_loop_gets_no_margins():
    G = ct.ss(ct.tf([1], [1, -1]))
    K = ct.ss([], [], [], [[0.5]])
    m = loop_margins(G, K)
    assert not m.closed_loop_stable and m.loops == ()


# --------------------------------------------------------------------------- discrete controllers
def _discrete_pi_loop(dt=0.05):
    G = ct.ss(ct.tf([4.0], [1.0, 3.0, 2.0]))  # 4 / ((s + 1)(s + 2))
    K = ct.ss(ct.c2d(ct.tf([0.5, 0.5], [1.0, 0.0]), dt, "tustin"))  # PI 0.5 (1 + 1/s), Tustin at dt
    return G, K, dt


@pytest.mark.filterwarnings("ignore:stability_margins")
def test_discrete_controller_margins_match_python_control_on_the_zoh_loop():
    # Independent reference: python-control's own c2d (ZOH) and stability_margins on the discrete loop,
    # and the disk margin 1 / max |S - 1/2| from python-control's response at z = exp(j w dt) on a dense grid.
    G, K, dt = _discrete_pi_loop()
    m = loop_margins(G, K)
    assert m.closed_loop_stable
    Ld = ct.c2d(G, dt, "zoh") * K
    poles = ct.poles(ct.feedback(Ld, 1))
    assert m.closed_loop_max_real_pole == pytest.approx(np.max(np.abs(poles)) - 1.0, abs=1e-9)
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(Ld, returnall=False)
    out = [lm for lm in m.loops if lm.point == "output"][0]
    assert out.gain_margin == pytest.approx(gm, rel=1e-5) and out.phase_crossover == pytest.approx(wpc, rel=1e-5)
    assert out.phase_margin == pytest.approx(pm, rel=1e-5) and out.gain_crossover == pytest.approx(wgc, rel=1e-5)
    w = np.logspace(-4, np.log10(np.pi / dt * (1 - 1e-9)), 20001)
    S = 1.0 / (1.0 + np.squeeze(Ld(np.exp(1j * w * dt))))
    assert out.disk_alpha == pytest.approx(1.0 / np.max(np.abs(S - 0.5)), rel=1e-5)
    assert out.disk_omega < np.pi / dt


def test_discrete_margins_approach_the_continuous_ones_as_dt_shrinks():
    # the sampled loop loses phase (ZOH: about w dt / 2): its margins converge to the continuous loop's from below
    G = ct.ss(ct.tf([4.0], [1.0, 3.0, 2.0]))
    Kc = ct.ss(ct.tf([0.5, 0.5], [1.0, 0.0]))
    cont = [lm for lm in loop_margins(G, Kc).loops if lm.point == "output"][0]
    prev = None
    for dt in (0.1, 0.01, 0.001):
        Kd = ct.ss(ct.c2d(ct.tf([0.5, 0.5], [1.0, 0.0]), dt, "tustin"))
        d = [lm for lm in loop_margins(G, Kd).loops if lm.point == "output"][0]
        assert d.phase_margin < cont.phase_margin and d.disk_alpha < cont.disk_alpha * (1 + 1e-9)
        if prev is not None:
            assert abs(d.phase_margin - cont.phase_margin) < abs(prev.phase_margin - cont.phase_margin)
        prev = d
    assert prev.phase_margin == pytest.approx(cont.phase_margin, abs=0.1)
    assert prev.disk_alpha == pytest.approx(cont.disk_alpha, rel=1e-2)


def test_mismatched_sample_times_are_refused():
    G, K, dt = _discrete_pi_loop()
    from maglev_cli.errors import AnalysisError

    with pytest.raises(AnalysisError, match="sampled at"):
        loop_margins(ct.c2d(G, 2 * dt, "zoh"), K)
