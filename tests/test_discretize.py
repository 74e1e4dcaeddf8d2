"""Tests of maglev_cli.post.discretize.

Sources of the expected numbers
-------------------------------
- Closed forms: Tustin of 1/(s+1) is ``T/(2+T) (z+1) / (z - (2-T)/(2+T))``
  (substitute ``s = (2/T)(z-1)/(z+1)``); ZOH of 1/s is ``T/(z-1)`` and of
  ``1/(s+a)`` is ``(1-e^{-aT}) / (a (z - e^{-aT}))`` (Franklin, Powell &
  Workman, *Digital Control of Dynamic Systems*, Sec. 4.3 and 6.2).
- Prewarping: ``s = (w_p / tan(w_p T/2)) (z-1)/(z+1)`` matches the response
  at ``w_p`` exactly (same reference, Sec. 6.3.1).
- Beam: the paper implemented the central controller K1 at 61 us and 80 us
  (section 6); the sampled loop must be stable there.  For small T the
  slowest sampled-data pole is ``exp(p T)`` with p the slowest pole of the
  continuous loop ``(1 + G K)^-1`` (poles from python-control).  Independent
  ZOH by ``scipy.signal.cont2discrete`` and closed loop by ``control.feedback``.
"""

from pathlib import Path

import control
import numpy as np
import pytest
from scipy.signal import cont2discrete

from maglev_cli.post.discretize import (SampledDataLoopResult, discrete_frequency_response, sampled_data_loop, tustin,
    zero_order_hold)
from maglev_cli.errors import ModelError
from maglev_cli.systems import negative_feedback

DATA = np.load(Path(__file__).parent / "data" / "reduce_beam_controllers.npz")
G = control.ss(*(DATA[f"G_{M}"] for M in "ABCD"))
K1 = control.ss(*(DATA[f"K1_{M}"] for M in "ABCD"))
KDK = control.ss(*(DATA[f"Kdk_{M}"] for M in "ABCD"))


def _ct_response(sys, omega):
    """Continuous response C (jwI - A)^-1 B + D by a plain solve, (p, m, F)."""
    out = [sys.C @ np.linalg.solve(1j * w * np.eye(sys.nstates) - sys.A, sys.B) + sys.D for w in omega]
    return np.moveaxis(np.array(out), 0, -1)


# ---------------------------------------------------------------- Tustin


@pytest.mark.parametrize("T", [0.01, 0.1, 0.5])
def test_tustin_first_order_closed_form(T):
    Hd = tustin(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), T)
    assert Hd.dt == T
    pole = (2 - T) / (2 + T)
    assert Hd.poles() == pytest.approx([pole], rel=1e-12)
    omega = np.linspace(0, np.pi / T, 7)
    z = np.exp(1j * omega * T)
    expected = T / (2 + T) * (z + 1) / (z - pole)  # zero at z = -1 (Nyquist): atol
    np.testing.assert_allclose(discrete_frequency_response(Hd, omega)[0, 0], expected, rtol=1e-12, atol=1e-15)


def test_tustin_prewarp_matches_exactly_at_prewarp_frequency():
    # lightly damped mode like the beam's (28.8 rad/s), coarse sampling so warping shows
    w0, zeta, T = 28.8, 0.014, 0.02
    sys = control.ss(control.tf([w0**2], [1, 2 * zeta * w0, w0**2]))
    Hc = _ct_response(sys, [w0])[0, 0, 0]
    Hp = discrete_frequency_response(tustin(sys, T, prewarp_omega=w0), [w0])[0, 0, 0]
    assert Hp == pytest.approx(Hc, rel=1e-10)
    # without prewarping the peak is shifted away: the check above is not automatic
    Hn = discrete_frequency_response(tustin(sys, T), [w0])[0, 0, 0]
    assert abs(Hn / Hc - 1) > 0.5
    # and at low frequency both agree with the continuous response to O((wT)^2)
    w = 0.3
    Hl = _ct_response(sys, [w])[0, 0, 0]
    for Kd in (tustin(sys, T), tustin(sys, T, prewarp_omega=w0)):
        assert abs(discrete_frequency_response(Kd, [w])[0, 0, 0] / Hl - 1) < 5 * (w0 * T) ** 2 * (w / w0) ** 2 + 1e-3


def test_tustin_mimo_is_the_bilinear_substitution():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((5, 5)) - 3 * np.eye(5)
    B, C, D = rng.standard_normal((5, 2)), rng.standard_normal((3, 5)), rng.standard_normal((3, 2))
    sys = control.ss(A, B, C, D)
    T = 0.05
    omega = np.linspace(0.1, 0.99 * np.pi / T, 9)
    Hd = discrete_frequency_response(tustin(sys, T), omega)
    # H_d(exp(j w T)) = H(j (2/T) tan(w T / 2))
    np.testing.assert_allclose(Hd, _ct_response(sys, 2 / T * np.tan(omega * T / 2)), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("K", [K1, KDK], ids=["K1", "Kdk"])
def test_tustin_beam_controller(K):
    T = 61e-6
    omega = np.array([0.01, 1.0, 28.1, 100.0, 1e3, 1e4])
    Hd = discrete_frequency_response(tustin(K, T), omega)
    # exact identity at the warped frequency, to round-off of a 1e9-gain realization
    np.testing.assert_allclose(Hd, _ct_response(K, 2 / T * np.tan(omega * T / 2)), rtol=1e-8)
    # and close to the unwarped response at low frequency: the relative frequency
    # shift (w T)^2 / 12 is < 1e-11 below 1 rad/s (at the 28 rad/s resonance with
    # damping 0.014 it is amplified to ~2e-5, so that point is not compared here)
    np.testing.assert_allclose(Hd[..., :2], _ct_response(K, omega[:2]), rtol=1e-8)


def test_tustin_rejects_bad_arguments():
    sys = control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(ModelError, match="prewarp"):
        tustin(sys, 0.1, prewarp_omega=40.0)  # above pi / 0.1
    with pytest.raises(ModelError, match="sample time"):
        tustin(sys, -1.0)
    with pytest.raises(ModelError, match="pole at s"):
        tustin(control.ss([[20.0]], [[1.0]], [[1.0]], [[0.0]]), 0.1)  # pole at 2/T


# ---------------------------------------------------------------- zero-order hold


@pytest.mark.parametrize("T", [1e-3, 0.1, 1.0])
def test_zoh_integrator_is_T_over_z_minus_1(T):
    Gd = zero_order_hold(control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]]), T)
    assert Gd.dt == T
    omega = np.linspace(0.1 / T, np.pi / T, 5)
    z = np.exp(1j * omega * T)
    np.testing.assert_allclose(discrete_frequency_response(Gd, omega)[0, 0], T / (z - 1), rtol=1e-12)


def test_zoh_first_order_closed_form():
    a, T = 3.0, 0.2
    Gd = zero_order_hold(control.ss([[-a]], [[1.0]], [[1.0]], [[0.0]]), T)
    omega = np.linspace(0, np.pi / T, 6)
    z = np.exp(1j * omega * T)
    expected = (1 - np.exp(-a * T)) / (a * (z - np.exp(-a * T)))
    np.testing.assert_allclose(discrete_frequency_response(Gd, omega)[0, 0], expected, rtol=1e-12)


def test_zoh_beam_plant_matches_scipy():
    T = 80e-6
    Gd = zero_order_hold(G, T)
    Ad, Bd, Cd, Dd, _ = cont2discrete((G.A, G.B, G.C, G.D), T, method="zoh")
    np.testing.assert_allclose(Gd.A, Ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Gd.B, Bd, rtol=1e-10, atol=1e-18)


# ---------------------------------------------------------------- frequency response


def test_discrete_frequency_response_shape_and_nyquist():
    Kd = tustin(K1, 61e-6)
    omega = np.array([0.0, 10.0, np.pi / 61e-6])
    assert discrete_frequency_response(Kd, omega).shape == (1, 1, 3)
    with pytest.raises(ModelError, match="pi/dt"):
        discrete_frequency_response(Kd, [1.01 * np.pi / 61e-6])
    with pytest.raises(ModelError, match="discrete"):
        discrete_frequency_response(K1, [1.0])


# ---------------------------------------------------------------- loops


def test_negative_feedback_static_and_first_order():
    # static: y/r = G K / (1 + G K) = 6/7
    A, B, C, D = negative_feedback(control.ss([], [], [], [[2.0]]), control.ss([], [], [], [[3.0]]))
    assert A.shape == (0, 0) and D[0, 0] == pytest.approx(6 / 7, rel=1e-14)
    # ZOH of 1/(s+1): y+ = a y + b u, u = k (r - y)  ->  pole a - b k
    T, k = 0.1, 4.0
    Gd = zero_order_hold(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), T)
    Kd = control.ss([], [], [], [[k]], T)
    A, *_ = negative_feedback(Gd, Kd)
    a = np.exp(-T)
    assert np.linalg.eigvals(A) == pytest.approx([a - (1 - a) * k], rel=1e-12)


@pytest.mark.parametrize("K", [K1, KDK], ids=["K1", "Kdk"])
@pytest.mark.parametrize("dt", [61e-6, 80e-6])
def test_beam_sampled_loop_stable_at_paper_rates(K, dt):
    res = sampled_data_loop(G, tustin(K, dt), dt)
    assert isinstance(res, SampledDataLoopResult)
    assert res.stable and res.max_abs_pole < 1
    assert res.poles.size == G.nstates + K.nstates
    # independent: python-control closed loop of its own ZOH plant
    Gd = control.sample_system(G, dt, "zoh")
    cl = control.feedback(Gd * tustin(K, dt), control.ss([], [], [], [[1.0]], dt))
    assert res.max_abs_pole == pytest.approx(np.abs(cl.poles()).max(), abs=1e-8)
    # slowest pole is close to exp(p dt) with p the slowest continuous closed-loop
    # pole: compare log|z| / dt with Re p (sampling shifts it by O(w_c dt) ~ 1 %)
    S = control.feedback(control.ss([], [], [], [[1.0]]), G * K)
    p_slow = S.poles()[np.argmax(S.poles().real)]
    assert np.log(res.max_abs_pole) / dt == pytest.approx(p_slow.real, rel=2e-2)


def test_beam_sampled_loop_unstable_at_absurd_rate():
    dt = 5e-2  # Nyquist 63 rad/s, below the plant's unstable pole near 84 rad/s
    res = sampled_data_loop(G, tustin(K1, dt), dt)
    assert not res.stable
    Gd = control.sample_system(G, dt, "zoh")
    cl = control.feedback(Gd * tustin(K1, dt), control.ss([], [], [], [[1.0]], dt))
    assert np.abs(cl.poles()).max() > 1
    assert res.max_abs_pole == pytest.approx(np.abs(cl.poles()).max(), rel=1e-8)


def test_sampled_loop_rejects_mismatched_sample_time():
    with pytest.raises(ModelError, match="sample time"):
        sampled_data_loop(G, tustin(K1, 61e-6), 80e-6)
    with pytest.raises(ModelError, match="sample time"):
        sampled_data_loop(G, K1, 61e-6)


def test_poles_above_nyquist_and_the_design_note():
    """Poles beyond pi/dt are listed fastest first; the design note needs them AND a >10 % rise of mu."""
    from maglev_cli.post.discretize import fast_pole_note, poles_above_nyquist

    dt = 1e-4  # pi/dt = 31416 rad/s
    K = control.ss(np.diag([-1e7, -1e3, -1e5]), np.ones((3, 1)), np.ones((1, 3)), 0.0)
    fast = poles_above_nyquist(K, dt)
    np.testing.assert_allclose(np.abs(fast), [1e7, 1e5])  # the independent count: |p| > pi/dt
    assert poles_above_nyquist(control.ss([], [], [], 1.0), dt).size == 0
    mu = float
    note = fast_pole_note(K, dt, mu(0.66), mu(4.15))
    assert note is not None and "2 poles above the Nyquist frequency" in note and "1e+07" in note
    assert fast_pole_note(K, dt, mu(0.66), mu(0.70)) is None  # rise below 10 %: fast poles alone are no news
    slow = control.ss(np.diag([-1e3]), [[1.0]], [[1.0]], 0.0)
    assert fast_pole_note(slow, dt, mu(0.66), mu(4.15)) is None  # no fast pole: the cause is elsewhere
    assert fast_pole_note(K, dt, float("nan"), mu(4.15)) is None  # no continuous mu to compare with
