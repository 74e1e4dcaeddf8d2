"""Tests of maglev_cli.synthesis.musyn.dscale (D-scaling magnitude fits).

Expected numbers come from closed forms: the magnitude of a known rational
function on the grid (exact recovery), the minimizer of a log least-squares
problem for a constant (weighted geometric mean), and matrix products of
frequency responses evaluated by python-control (independent of the module's
own evaluator).
"""

import time

import control
import numpy as np
import pytest

from maglev_cli.synthesis.musyn.dscale import fit_dscalings, fit_magnitude, scaled_plant, scaling_systems
from maglev_cli.errors import SynthesisError
from maglev_cli.uncertainty import Block, BlockStructure


def magnitude_of(gain, zeros, poles, omega):
    """|gain prod(jw - z) / prod(jw - p)|, the closed-form magnitude of a zpk system."""
    s = 1j * omega[:, None]
    return np.abs(gain * np.prod(s - np.asarray(zeros), axis=1) / np.prod(s - np.asarray(poles), axis=1))


def control_magnitude(sys, omega):
    """|sys(j omega)| evaluated by python-control (not by the module under test)."""
    return np.abs(np.array([complex(np.squeeze(sys(1j * w))) for w in omega]))


def assert_stable_min_phase(fit):
    """Poles of D and of D^-1 (the zeros of D) from the state-space matrices, strictly in the LHP."""
    for sys in (fit.system, fit.inverse):
        if sys.nstates:
            assert np.linalg.eigvals(sys.A).real.max() < 0
    assert fit.system.nstates == fit.inverse.nstates == fit.order


# Second-order test system with complex zeros and poles: 3 (s^2 + 3 s + 25) / (s^2 + 50 s + 2500),
# zeta 0.3 at 5 rad/s over zeta 0.5 at 50 rad/s.
Z2 = np.roots([1.0, 3.0, 25.0])
P2 = np.roots([1.0, 50.0, 2500.0])


def test_first_order_exact_recovery():
    omega = np.geomspace(1e-2, 1e3, 300)
    d = magnitude_of(1.0, [-2.0], [-20.0], omega)  # (s + 2)/(s + 20)
    fit = fit_magnitude(omega, d, 1)
    assert np.max(np.abs(control_magnitude(fit.system, omega) / d - 1)) < 1e-6
    np.testing.assert_allclose(fit.zeros, [-2.0], rtol=1e-6)
    np.testing.assert_allclose(fit.poles, [-20.0], rtol=1e-6)
    np.testing.assert_allclose(fit.gain, 1.0, rtol=1e-6)
    assert fit.log_error_max < 1e-6
    assert_stable_min_phase(fit)


def test_second_order_complex_pair_exact_recovery():
    omega = np.geomspace(1e-2, 1e4, 500)
    d = magnitude_of(3.0, Z2, P2, omega)
    fit = fit_magnitude(omega, d, 2)
    assert np.max(np.abs(control_magnitude(fit.system, omega) / d - 1)) < 1e-6
    np.testing.assert_allclose(np.sort_complex(fit.zeros), np.sort_complex(Z2), rtol=1e-6)
    np.testing.assert_allclose(np.sort_complex(fit.poles), np.sort_complex(P2), rtol=1e-6)
    # the inverse is the inverse: |D^-1 D| = 1 (python-control evaluation)
    np.testing.assert_allclose(control_magnitude(fit.inverse, omega) * d, 1.0, rtol=1e-6)
    assert_stable_min_phase(fit)


@pytest.mark.parametrize("seed", range(6))
def test_random_rational_exact_recovery(seed):
    # random stable minimum-phase D of order 3 or 4 (real roots and complex pairs with zeta 0.05..0.9
    # between 1e-2 and 1e4 rad/s), sampled on 1e-3..1e5; magnitude range limited to 1e8
    rng = np.random.default_rng(seed)
    omega = np.geomspace(1e-3, 1e5, 800)
    order = 3 + seed % 2

    def roots():
        out = []
        while len(out) < order:
            wn = 10 ** rng.uniform(-2, 4)
            if order - len(out) >= 2 and rng.random() < 0.5:
                zeta = rng.uniform(0.05, 0.9)
                r = wn * (-zeta + 1j * np.sqrt(1 - zeta**2))
                out += [r, np.conj(r)]
            else:
                out.append(-wn)
        return np.array(out)

    while True:
        zeros, poles = roots(), roots()
        d = magnitude_of(1.0, zeros, poles, omega)
        if max(d.max(), 1.0) / min(d.min(), 1.0) < 1e8:
            break
    fit = fit_magnitude(omega, d, order)
    assert np.max(np.abs(control_magnitude(fit.system, omega) / d - 1)) < 1e-6
    assert_stable_min_phase(fit)


def test_order_zero_is_weighted_geometric_mean():
    rng = np.random.default_rng(1)
    omega = np.geomspace(1e-1, 1e2, 50)
    d = np.exp(rng.normal(size=omega.size))
    fit = fit_magnitude(omega, d, 0)
    # argmin_c sum (c - log d)^2 = mean(log d): the geometric mean
    np.testing.assert_allclose(fit.gain, np.exp(np.mean(np.log(d))), rtol=1e-12)
    assert fit.system.nstates == 0
    np.testing.assert_allclose(fit.system.D, [[fit.gain]], rtol=1e-12)
    weight = rng.uniform(0.1, 2.0, omega.size)
    fit_w = fit_magnitude(omega, d, 0, weight=weight)
    # argmin_c sum (w (c - log d))^2 = sum w^2 log d / sum w^2
    np.testing.assert_allclose(fit_w.gain, np.exp(np.sum(weight**2 * np.log(d)) / np.sum(weight**2)), rtol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_random_positive_data_gives_stable_min_phase(seed):
    rng = np.random.default_rng(10 + seed)
    omega = np.geomspace(1e-3, 1e5, 100 + 300 * seed)
    d = np.exp(3.0 * rng.normal(size=omega.size))  # magnitudes over roughly 1e-5..1e5, no structure
    for order in (1, 2 + seed % 2, 4):
        fit = fit_magnitude(omega, d, order)
        assert_stable_min_phase(fit)
        assert np.all(fit.poles.real < 0) and np.all(fit.zeros.real < 0)
        # reported error is the error of the realized system (python-control evaluation)
        err = np.log(control_magnitude(fit.system, omega[::37])) - np.log(d[::37])
        assert np.max(np.abs(err)) <= fit.log_error_max + 1e-9


def test_wide_range_data_1e_minus4_to_1e4():
    # D = 1e4 ((s + 1)/(s + 100))^4 spans 1e-4 (low frequency) to 1e4 (high frequency);
    # repeated real roots are the hard case for root finding
    omega = np.geomspace(1e-3, 1e5, 2000)
    d = magnitude_of(1e4, [-1.0] * 4, [-100.0] * 4, omega)
    assert d.min() < 2e-4 and d.max() > 0.9e4
    fit = fit_magnitude(omega, d, 4)
    assert np.max(np.abs(control_magnitude(fit.system, omega[::7]) / d[::7] - 1)) < 1e-6
    assert_stable_min_phase(fit)
    # with 10 % multiplicative noise the fit error stays at the noise level (rms of log noise = 0.1)
    rng = np.random.default_rng(2)
    omega, d = omega[::2], d[::2]
    noisy = d * np.exp(0.1 * rng.normal(size=d.size))
    fit = fit_magnitude(omega, noisy, 4)
    assert fit.log_error_rms < 0.105
    assert np.max(np.abs(np.log(control_magnitude(fit.system, omega[::7]) / d[::7]))) < 0.05
    assert_stable_min_phase(fit)


def test_kinked_data_error_does_not_increase_with_order():
    # mu-like scaling with a cusp at 5 rad/s (not rational)
    omega = np.geomspace(1e-3, 1e5, 500)
    d = 1.0 + 10.0 / (1.0 + 3.0 * np.abs(np.log(omega / 5.0)))
    rms = []
    for order in range(5):
        fit = fit_magnitude(omega, d, order)
        assert_stable_min_phase(fit)
        rms.append(fit.log_error_rms)
    assert all(b <= a + 1e-9 for a, b in zip(rms, rms[1:]))  # nested fits (continuation start)
    assert rms[4] < 0.5 * rms[0]


def test_weight_improves_fit_where_weight_is_large():
    omega = np.geomspace(1e-2, 1e4, 600)
    d = magnitude_of(3.0, Z2, P2, omega)
    band = (omega > 1.0) & (omega < 10.0)
    plain = fit_magnitude(omega, d, 1)
    weighted = fit_magnitude(omega, d, 1, weight=np.where(band, 1.0, 0.01))
    err_plain = np.abs(np.log(control_magnitude(plain.system, omega[band]) / d[band])).max()
    err_weighted = np.abs(np.log(control_magnitude(weighted.system, omega[band]) / d[band])).max()
    assert err_weighted < 0.5 * err_plain


def test_speed_order2_1000_points():
    # brief: a 1000-point order-2 fit well under 0.1 s (best of 5, to be robust to a loaded machine)
    omega = np.geomspace(1e-3, 1e5, 1000)
    rng = np.random.default_rng(3)
    d = magnitude_of(3.0, Z2, P2, omega) * np.exp(0.05 * rng.normal(size=omega.size))
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        fit_magnitude(omega, d, 2)
        best = min(best, time.perf_counter() - start)
    assert best < 0.1


@pytest.mark.parametrize(
    "magnitude, message",
    [(0.0, "positive"), (-1.0, "positive"), (np.nan, "positive"), (np.inf, "positive")],
)
def test_bad_magnitude_raises(magnitude, message):
    omega = np.geomspace(1e-1, 1e2, 40)
    d = np.ones(omega.size)
    d[7] = magnitude
    with pytest.raises(SynthesisError, match=message):
        fit_magnitude(omega, d, 1)
    with pytest.raises(SynthesisError, match="block 1"):
        fit_dscalings(omega, [np.ones(omega.size), d, np.ones(omega.size)], [1, 1])


def test_too_few_points_and_bad_arguments_raise():
    omega = np.geomspace(1e-1, 1e2, 5)
    with pytest.raises(SynthesisError, match="order-2"):
        fit_magnitude(omega, np.ones(5), 2)
    with pytest.raises(SynthesisError, match="frequencies"):
        fit_magnitude(-omega, np.ones(5), 0)
    with pytest.raises(SynthesisError, match="orders"):
        fit_dscalings(omega, [np.ones(5)] * 3, [1])
    with pytest.raises(SynthesisError, match="auto"):
        fit_dscalings(omega, [np.ones(5)] * 2, "best")


def test_auto_order_picks_1_for_first_order_and_2_for_second_order_data():
    omega = np.geomspace(1e-2, 1e4, 400)
    first = magnitude_of(1.0, [-2.0], [-20.0], omega)
    second = magnitude_of(3.0, Z2, P2, omega)
    result = fit_dscalings(omega, [first, second, np.full(omega.size, 2.5), np.ones(omega.size)], "auto")
    assert result.orders == (1, 2, 0, 0)  # constant block gets order 0, last block is 1
    np.testing.assert_allclose(result.fits[2].gain, 2.5, rtol=1e-12)
    np.testing.assert_allclose(result.fits[3].gain, 1.0, rtol=0)
    # with 5 % noise the error-based rule still picks 2 (higher orders only fit noise)
    rng = np.random.default_rng(4)
    noisy = second * np.exp(0.05 * rng.normal(size=omega.size))
    assert fit_dscalings(omega, [noisy, np.ones(omega.size)], "auto").orders == (2, 0)


def test_last_block_normalizes_the_others():
    # D scalings are defined up to a common factor per frequency: dividing by the last block
    omega = np.geomspace(1e-2, 1e3, 200)
    d = magnitude_of(1.0, [-2.0], [-20.0], omega)
    common = 1.0 + omega  # arbitrary positive factor
    result = fit_dscalings(omega, [d * common, common], [1])
    np.testing.assert_allclose(result.fits[0].magnitude(omega), d, rtol=1e-6)
    assert result.orders == (1, 0)


def test_mu_cost_picks_lowest_order_within_one_percent():
    omega = np.geomspace(1e-2, 1e4, 300)
    second = magnitude_of(3.0, Z2, P2, omega)
    first = magnitude_of(1.0, [-2.0], [-20.0], omega)
    # synthetic mu peak: depends on block 0's order only (its number of states); order 1 is within
    # 1 % of the best (order 3), order 0 is not
    table = {0: 1.5, 1: 1.009, 2: 1.02, 3: 1.0, 4: 1.001}
    calls = []

    def mu_cost(systems):
        calls.append([s.nstates for s in systems])
        return table[systems[0].nstates]

    result = fit_dscalings(omega, [second, first, np.ones(omega.size)], "auto", mu_cost=mu_cost)
    assert result.orders[0] == 1
    assert result.orders[1] == 0  # block 1: cost does not depend on it, so the lowest order
    assert len(calls) == 1 + 2 * 5  # the error-based start, then every order of every fitted block, once
    assert all(len(c) == 3 and c[2] == 0 for c in calls)  # the last block is the constant 1
    assert result.mu_costs[(0, 3)] == 1.0


def test_mu_cost_restarts_from_constant_when_the_start_has_no_k_step():
    """An error-based start whose K step fails (cost inf) is replaced by order 0 everywhere before the search."""
    omega = np.geomspace(1e-2, 1e4, 300)
    second = magnitude_of(3.0, Z2, P2, omega)
    first = magnitude_of(1.0, [-2.0], [-20.0], omega)
    calls = []

    def mu_cost(systems):
        # no K step whenever block 1 has states (as high orders of one block can sink every order of another)
        calls.append([s.nstates for s in systems])
        return np.inf if systems[1].nstates else 1.0 + 0.1 / (1 + systems[0].nstates)

    result = fit_dscalings(omega, [second, first, np.ones(omega.size)], "auto", mu_cost=mu_cost)
    assert calls[0][1] > 0  # the error-based start fits block 1 dynamically, and fails
    assert all(c[1] == 0 for c in calls[1:6])  # block 0 then searched with block 1 constant
    assert result.orders[1] == 0 and np.isfinite(min(result.mu_costs.values()))


def test_scaling_systems_block_diagonal_frequency_response():
    omega = np.geomspace(1e-2, 1e3, 200)
    d1 = magnitude_of(1.0, [-2.0], [-20.0], omega)
    d2 = magnitude_of(3.0, Z2, P2, omega)
    result = fit_dscalings(omega, [d1, d2, np.ones(omega.size)], [1, 2])
    blocks = BlockStructure.of(
        [Block("a", "complex_scalar", 2, 2), Block("b", "complex_full", 1, 3), Block("perf", "complex_full", 2, 1)]
    )
    sc = scaling_systems(result, blocks)
    assert sc.d_z.ninputs == sc.d_z.noutputs == blocks.n_z == 6
    assert sc.d_w_inv.ninputs == sc.d_w_inv.noutputs == blocks.n_w == 5
    assert sc.d_z.nstates == 2 * 1 + 3 * 2 and sc.d_w_inv.nstates == 2 * 1 + 1 * 2
    for w in (0.1, 7.0, 300.0):
        s = 1j * w
        f1, f2 = (complex(np.squeeze(f.system(s))) for f in result.fits[:2])
        expected_z = np.diag([f1, f1, f2, f2, f2, 1.0])
        expected_w_inv = np.diag([1 / f1, 1 / f1, 1 / f2, 1.0, 1.0])
        np.testing.assert_allclose(sc.d_z(s), expected_z, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(sc.d_w_inv(s), expected_w_inv, rtol=1e-9, atol=1e-12)


def test_scaled_plant_matches_matrix_product():
    omega = np.geomspace(1e-2, 1e3, 200)
    d1 = magnitude_of(1.0, [-2.0], [-20.0], omega)
    result = fit_dscalings(omega, [d1, np.ones(omega.size)], [1])
    blocks = BlockStructure.of([Block("a", "complex_full", 2, 1), Block("perf", "complex_full", 1, 1)])
    sc = scaling_systems(result.fits[:1], blocks)  # one fit per block except the last is accepted
    n_y, n_u = 1, 2
    plant = control.rss(5, blocks.n_z + n_y, blocks.n_w + n_u, strictly_proper=False)
    scaled = scaled_plant(plant, sc, n_y, n_u)
    for w in (0.3, 20.0):
        s = 1j * w
        left = np.eye(blocks.n_z + n_y, dtype=complex)
        left[: blocks.n_z, : blocks.n_z] = sc.d_z(s)
        right = np.eye(blocks.n_w + n_u, dtype=complex)
        right[: blocks.n_w, : blocks.n_w] = sc.d_w_inv(s)
        np.testing.assert_allclose(scaled(s), left @ plant(s) @ right, rtol=1e-8, atol=1e-10)
    with pytest.raises(SynthesisError, match="scaled plant"):
        scaled_plant(plant, sc, n_y + 1, n_u)


def test_scaling_too_wide_for_double_precision_raises():
    # ((s + 1e-2)/(s + 1e3))^4 falls to 1e-20 of its high-frequency gain: any realization evaluates
    # it as C x + D u with relative rounding ~ eps / 1e-20 >> 1, so the check must refuse it
    omega = np.geomspace(1e-3, 1e5, 500)
    d = magnitude_of(1.0, [-1e-2] * 4, [-1e3] * 4, omega)
    with pytest.raises(SynthesisError, match="decades"):
        fit_magnitude(omega, d, 4)
    with pytest.raises(SynthesisError, match="max_order"):
        fit_dscalings(omega, [d, np.ones(omega.size)], "auto", max_order=-1)
