"""The neighbour polish of the mixed-mu upper bound (mu/upper.py, ``neighbour_polish``).

The problem where the spikes occur: robust stability of the magnetically
suspended ball (specs/ball.yaml) under its published controller K_hat (eq. (19)
of the paper, stated in the spec), three real parameter blocks and one complex
block, between 1e-2 and 1 rad/s.  Without the polish the mixed descent stops
well above its neighbours at a few frequencies (measured: 0.25 where the curve is
about 0.15).  Independent references: the certified lower bound of the same call
(a perturbation that makes I - M Delta singular) and the mixed D,G inequality of
Fan, Tits and Doyle (1991, IEEE TAC 36(1)) checked directly from the
scalings the call returns (its certificate at each polished frequency).
"""

import numpy as np
import pytest

from maglev_cli import api
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.model.lti import lti_system
from maglev_cli.mu import upper as mu_upper
from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.systems import frequency_response
from maglev_cli.verification.robustness import _sub_structure, closed_loop

# an "upward outlier": more than this above the smaller of its two grid neighbours
_OUTLIER = 0.05


def _ball_rs_response():
    spec = api.load("specs/ball.yaml")
    gp = build_generalized_plant(spec, build_plant(spec))
    K = lti_system(spec.references["K_hat"], "references.K_hat")
    omega = np.logspace(-2, 0, 200)
    H = frequency_response(closed_loop(gp, K), omega)[: gp.structure.n_z, : gp.structure.n_w]
    st, r, c = _sub_structure(gp.structure, gp.robust_stability_blocks)
    return H[np.ix_(r, c)], st, omega


def _outliers(u):
    nbr = np.minimum(np.r_[np.inf, u[:-1]], np.r_[u[1:], np.inf])
    return np.flatnonzero(u > (1.0 + _OUTLIER) * nbr)


@pytest.fixture(scope="module")
def ball_rs():
    # The polish runs after the quasi-Newton descent (the path of structures with
    # repeated blocks); the Newton descent of scalar-block structures leaves no
    # outliers on this curve by itself (tests/test_mu_newton.py), so the polish is
    # tested on the quasi-Newton descent here.
    M, st, omega = _ball_rs_response()
    real, newton = mu_upper.neighbour_polish, mu_upper._USE_NEWTON
    mu_upper._USE_NEWTON = False
    try:
        polished = mu_bounds(M, st, omega=omega)
        mu_upper.neighbour_polish = lambda fun, p, lam, *a, **k: (p, lam)  # the descent alone
        raw = mu_bounds(M, st, omega=omega)
    finally:
        mu_upper.neighbour_polish, mu_upper._USE_NEWTON = real, newton
    return M, st, raw, polished


def test_polish_removes_the_upward_outliers_of_the_ball_rs_curve(ball_rs):
    _, _, raw, polished = ball_rs
    # the problem reproduces: the descent alone leaves outliers on this grid
    assert _outliers(raw.upper).size >= 1
    assert _outliers(polished.upper).size == 0, polished.omega[_outliers(polished.upper)]


def test_polished_values_lie_between_the_lower_bound_and_the_unpolished_ones(ball_rs):
    _, _, raw, polished = ball_rs
    assert np.all(polished.upper <= raw.upper * (1.0 + 1e-12))
    assert np.all(polished.upper >= polished.lower)
    assert np.all(polished.upper >= raw.lower * (1.0 - 1e-12))
    # somewhere the polish did lower the bound, by more than the outlier threshold
    assert np.max(1.0 - polished.upper / raw.upper) > _OUTLIER


def test_polished_values_carry_their_fan_tits_doyle_certificate(ball_rs):
    # The polish takes scalings from the neighbours; the bound it reports must still be
    # certified at its own frequency.  Checked here from the returned scalings alone
    # (scalar blocks only, so d_scales and g_scales are the exact D, G; see
    # MuBoundsResult): A = D M D^-1 / upper, lambda_max(A^H A + j (G^T A - A^H G)) <= 1.
    M, st, raw, polished = ball_rs
    changed = np.flatnonzero(polished.upper < raw.upper * (1.0 - 1e-6))
    assert changed.size >= 1
    scaled = polished.scaled(M)
    for k in changed:
        A = scaled[:, :, k] / polished.upper[k]
        G = np.diag(polished.g_scales[:, k]).astype(complex)
        H = A.conj().T @ A + 1j * (G.T @ A - A.conj().T @ G)
        assert np.linalg.eigvalsh(H).max() <= 1.0 + 1e-8, (k, polished.omega[k])
