"""The Newton descent of the mixed-mu upper bound (mu/upper.py ``_mixed_objective_hess``,
mu/descent.py ``newton_stages``; issue 17).

Independent references: the Hessian against central differences of the gradient,
and the gradient and values against the first-order objective ``_mixed_objective``
(a separate implementation of the same formulas); on the ball's robust-stability
curve (the problem of tests/test_mu_smooth.py) the quasi-Newton descent with its
neighbour polish and the Fan-Tits-Doyle inequality checked from the returned
scalings.
"""

import numpy as np
import pytest

from maglev_cli.mu import upper as mu_upper
from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.common import Layout
from maglev_cli.mu.descent import newton_stages
from maglev_cli.uncertainty import Block, BlockStructure


def _structure():
    return BlockStructure.of([
        Block("r1", "real_scalar"), Block("r2", "real_scalar"), Block("r3", "real_scalar"),
        Block("c1", "complex_scalar"), Block("f1", "complex_full", n_z=2, n_w=2),
    ])


def _random_case(seed=1, rows=4):
    lay = Layout(_structure())
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((rows, lay.nz, lay.nw)) + 1j * rng.standard_normal((rows, lay.nz, lay.nw))
    p = 0.3 * rng.standard_normal((rows, 2 * lay.nb))
    return M, lay, p


@pytest.mark.parametrize("t", [0.3, 3e-3])
def test_hessian_matches_central_differences_of_the_gradient(t):
    M, lay, p = _random_case()
    f, g, ex, H = mu_upper._mixed_objective_hess(M, lay, p, t)
    f1, g1, ex1 = mu_upper._mixed_objective(M, lay, p, t)
    np.testing.assert_allclose(f, f1, rtol=1e-12)
    np.testing.assert_allclose(ex, ex1, rtol=1e-12)
    # the descent's parameters: x of all blocks but the last (d = 1 there), g of the real blocks
    used = np.r_[np.arange(lay.nb) < lay.nb - 1, lay.is_real]
    np.testing.assert_allclose(g[:, used], g1[:, used], rtol=1e-9, atol=1e-10 * np.abs(g1).max())
    h = 1e-5 * max(t, 1e-2)
    Hfd = np.empty_like(H)
    for j in range(p.shape[1]):
        dp = np.zeros_like(p)
        dp[:, j] = h
        Hfd[:, :, j] = (mu_upper._mixed_objective_hess(M, lay, p + dp, t)[1]
                        - mu_upper._mixed_objective_hess(M, lay, p - dp, t)[1]) / (2 * h)
    sub = np.ix_(np.arange(p.shape[0]), used, used)
    np.testing.assert_allclose(H[sub], Hfd[sub], rtol=1e-5, atol=1e-6 * np.abs(H[sub]).max())
    np.testing.assert_allclose(H, np.swapaxes(H, 1, 2), atol=1e-9 * np.abs(H).max())


def test_values_match_the_objective():
    M, lay, p = _random_case(seed=2, rows=6)
    f, ex = mu_upper._mixed_values(M, lay, p, 1e-3)
    f1, _, ex1 = mu_upper._mixed_objective(M, lay, p, 1e-3)
    np.testing.assert_allclose(f, f1, rtol=1e-12)
    np.testing.assert_allclose(ex, ex1, rtol=1e-12)


def test_newton_stages_minimize_a_smoothed_maximum_of_convex_quadratics():
    # min_p max_k (p - c_k)^2 over three points c_k on a line: the minimax point is the
    # midpoint of the outer two, value (half their distance)^2; a kink, like lambda_max.
    c = np.array([[-1.0, 0.2, 3.0], [0.0, 1.0, 5.0]])

    def fun(idx, p, t):
        q = (p[:, :1] - c[idx]) ** 2
        top = q.max(axis=1)
        e = np.exp((q - top[:, None]) / t)
        w = e / e.sum(axis=1)[:, None]
        f = top + t * np.log(e.sum(axis=1))
        dq = 2.0 * (p[:, :1] - c[idx])
        g = (w * dq).sum(axis=1)[:, None]
        hess = ((w * 2.0).sum(axis=1) + ((w * dq ** 2).sum(axis=1) - g[:, 0] ** 2) / t)[:, None, None]
        return f, g, top, hess

    p, best = newton_stages(fun, np.array([[2.5], [-3.0]]), np.array([True]), 1e-12, 50, 2.0)
    np.testing.assert_allclose(p[:, 0], [1.0, 2.5], atol=1e-5)
    np.testing.assert_allclose(best, [4.0, 6.25], rtol=1e-5)


@pytest.fixture(scope="module")
def ball_rs():
    from tests.test_mu_smooth import _ball_rs_response
    M, st, omega = _ball_rs_response()
    real, flag = mu_upper.neighbour_polish, mu_upper._USE_NEWTON
    try:
        mu_upper._USE_NEWTON = True
        mu_upper.neighbour_polish = lambda fun, p, lam, *a, **k: (p, lam)  # the Newton descent alone
        newton = mu_bounds(M, st, omega=omega)
        mu_upper.neighbour_polish = real
        mu_upper._USE_NEWTON = False
        quasi = mu_bounds(M, st, omega=omega)  # quasi-Newton descent and neighbour polish
    finally:
        mu_upper.neighbour_polish, mu_upper._USE_NEWTON = real, flag
    return M, newton, quasi


@pytest.fixture
def newton_on():
    flag = mu_upper._USE_NEWTON
    mu_upper._USE_NEWTON = True
    yield
    mu_upper._USE_NEWTON = flag


def test_newton_path_matches_the_rank_one_linear_program(newton_on):
    # the LP reference of tests/test_mu.py (rank one: the mixed D,G bound is exact) on the Newton path
    from tests.test_mu import test_rank_one_real_scalars_against_linear_program as rank_one
    rank_one()


def test_newton_descent_alone_leaves_no_outliers_on_the_ball_rs_curve(ball_rs):
    from tests.test_mu_smooth import _OUTLIER, _outliers
    _, newton, quasi = ball_rs
    assert _outliers(newton.upper).size == 0, newton.omega[_outliers(newton.upper)]
    # at least as tight as the quasi-Newton descent with its polish, to its tolerance
    assert np.all(newton.upper <= quasi.upper * (1.0 + 1e-5))
    assert np.all(newton.upper >= newton.lower)
    assert _OUTLIER > 0


def test_newton_bounds_carry_their_fan_tits_doyle_certificate(ball_rs):
    # scalar blocks only, so d_scales and g_scales are the exact D, G (MuBoundsResult):
    # A = D M D^-1 / upper, lambda_max(A^H A + j (G^T A - A^H G)) <= 1
    M, newton, _ = ball_rs
    scaled = newton.scaled(M)
    ks = np.flatnonzero(newton.mixed_improved & (newton.upper > 0))
    assert ks.size >= 10
    for k in ks:
        A = scaled[:, :, k] / newton.upper[k]
        G = np.diag(newton.g_scales[:, k]).astype(complex)
        H = A.conj().T @ A + 1j * (G.T @ A - A.conj().T @ G)
        assert np.linalg.eigvalsh(H).max() <= 1.0 + 1e-8, (k, newton.omega[k])
