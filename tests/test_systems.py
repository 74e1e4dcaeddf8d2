"""The ground-floor helpers of maglev_cli.systems: time base, ABCD, loops, LFTs, frequency response.

Expected values come from python-control's own functions (``feedback``,
``frequency_response``) or closed forms, not from the helpers under test.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.linalg

from maglev_cli.errors import ModelError
from maglev_cli.systems import (abcd, frequency_response, is_discrete, lower_lft, negative_feedback, response_at,
                                sample_time, sigma_max, state_space, upper_lft)

G = ct.ss([[0.0, 1.0], [-2.0, -0.3]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
K = ct.ss([[-5.0]], [[2.0]], [[3.0]], [[0.5]])


@pytest.mark.parametrize("dt, discrete, numeric", [(0, False, None), (None, False, None), (True, True, None),
                                                   (0.01, True, 0.01)])
def test_time_base_follows_python_control(dt, discrete, numeric):
    """python-control: dt = 0 continuous, None unspecified (continuous here), True discrete without a period."""
    sys = ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt)
    assert sys.dt == dt or (dt is None and sys.dt is None)
    assert is_discrete(sys) is discrete
    assert sample_time(sys) == numeric


def test_abcd_returns_float_copies():
    A, B, C, D = abcd(G)
    A[0, 0] = 99.0
    assert G.A[0, 0] == 0.0
    assert all(m.dtype == float for m in (A, B, C, D))
    assert [m.shape for m in abcd(ct.tf([1.0], [1.0, 1.0]))] == [(1, 1), (1, 1), (1, 1), (1, 1)]
    with pytest.raises(ModelError, match="non-finite"):
        abcd(ct.ss([[np.nan]], [[1.0]], [[1.0]], [[0.0]]), finite=True)


def test_negative_feedback_is_python_controls_feedback():
    """r -> y of u = K (r - y): ct.feedback(G K, I), same poles and response."""
    cl = state_space(*negative_feedback(G, K))
    ref = ct.feedback(ct.series(K, G), 1)
    w = np.logspace(-2, 2, 30)
    np.testing.assert_allclose(frequency_response(cl, w), ref.frequency_response(w).complex.reshape(1, 1, -1),
                               rtol=1e-10)
    with pytest.raises(ModelError, match="not well posed"):
        negative_feedback(ct.ss([], [], [], [[1.0]]), ct.ss([], [], [], [[-1.0]]))


def test_lower_lft_of_the_standard_loop_is_the_feedback_loop():
    """P = [[0, G], [I, -G]] (inputs [r; u], outputs [y; e]) closed by K gives r -> y."""
    A, B, C, D = abcd(G)
    P = state_space(A, np.hstack([np.zeros((2, 1)), B]), np.vstack([C, -C]), [[0.0, 0.0], [1.0, -0.0]])
    w = np.logspace(-2, 2, 30)
    np.testing.assert_allclose(frequency_response(lower_lft(P, K, 1, 1), w),
                               frequency_response(state_space(*negative_feedback(G, K)), w), rtol=1e-10)


def test_upper_lft_closes_a_constant_delta():
    """M = [[a, b], [c, d]] static with delta: F_u = d + c delta b / (1 - delta a)."""
    M = ct.ss([], [], [], [[0.5, 2.0], [3.0, 4.0]])
    got = upper_lft(M, [[0.4]])
    assert float(got.D[0, 0]) == pytest.approx(4.0 + 3.0 * 0.4 * 2.0 / (1 - 0.4 * 0.5))
    with pytest.raises(ModelError, match="my words"):
        upper_lft(M, [[2.0]], ill_posed="my words")
    assert float(upper_lft(M, np.zeros((0, 0))).D[0, 0]) == 0.5  # nothing closed


def test_frequency_response_and_sigma_max():
    w = np.array([0.1, 1.0, 10.0])
    H = frequency_response(G, w)
    np.testing.assert_allclose(H[0, 0], 1.0 / ((1j * w) ** 2 + 0.3j * w + 2.0), rtol=1e-12)
    np.testing.assert_allclose(response_at(G.A, G.B, G.C, G.D, 1j * w), H, rtol=0, atol=0)
    np.testing.assert_allclose(sigma_max(H), np.abs(H[0, 0]), rtol=1e-12)
    Gd = ct.c2d(G, 0.05)
    np.testing.assert_allclose(frequency_response(Gd, w), Gd.frequency_response(w).complex.reshape(1, 1, -1),
                               rtol=1e-10)


# ----------------------------------------------------------------------------- O(n^2) frequency responses


def _modal_system(n: int, seed: int, m: int = 3, p: int = 4):
    """Lightly damped modes (zeta 0.005 to 0.3, 0.1 to 1e3 rad/s) and a few unstable ones, rotated by a random
    orthogonal matrix, with random B, C, D: a dense A the Schur route must reduce."""
    rng = np.random.default_rng(seed)
    blocks = []
    for k in range(n // 2):
        w, z = 10 ** rng.uniform(-1, 3), 10 ** rng.uniform(-2.3, -0.5)
        re = -z * w if k >= 2 else z * w
        blocks.append(np.array([[re, w], [-w, re]]))
    if n % 2:
        blocks.append(np.array([[-1.0]]))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = Q @ scipy.linalg.block_diag(*blocks) @ Q.T
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))


def _relative_error(H, ref):
    return float(np.max(np.abs(H - ref) / np.abs(ref).max(axis=(0, 1))))


@pytest.mark.parametrize("m, p", [(3, 4), (5, 2)])
def test_schur_response_matches_the_dense_solve(m, p):
    """Above the dense threshold response_at takes the Schur route; it must agree with one LU per frequency
    (the previous implementation, kept as _dense_response) to near machine precision, inputs or outputs
    the larger side (the dual is taken when p < m)."""
    from maglev_cli import systems

    n = 2 * systems._DENSE_MAX_ORDER + 1
    A, B, C, D = _modal_system(n, seed=m, m=m, p=p)
    s = 1j * np.logspace(-2, 4, 4 * systems._DENSE_MAX_POINTS)
    H = response_at(A, B, C, D, s)
    assert H.shape == (p, m, s.size)
    assert _relative_error(H, systems._dense_response(A, B, C, D, s)) < 1e-10
    z = np.exp(1j * np.linspace(0.0, np.pi, 2 * systems._DENSE_MAX_POINTS))  # discrete use: points on the circle
    Ad = scipy.linalg.expm(A * 1e-3)
    assert _relative_error(response_at(Ad, B, C, D, z), systems._dense_response(Ad, B, C, D, z)) < 1e-10


def test_schur_response_on_graded_and_nonnormal_systems_against_extended_precision():
    """Badly conditioned cases, against a 40-digit mpmath solve (independent of both float64 routes): a
    diagonal similarity grading the states from 1e-6 to 1e6 (the beam mixes 1e-7 and 1e9), and a
    non-normal chain (Jordan-like, eigenvector condition ~1e8). The Schur route must be within 10x of the
    dense LU's own error (plus 1e-13): reducing once must cost no accuracy the per-frequency solve has."""
    mpmath = pytest.importorskip("mpmath")
    from maglev_cli.systems import _dense_response, _schur_response

    n = 24
    A, B, C, D = _modal_system(n, seed=7, m=2, p=2)
    g = np.logspace(-6, 6, n)
    graded = (A * g[None, :] / g[:, None], B / g[:, None], C * g[None, :], D)
    chain = (-np.eye(n) + np.diag(np.full(n - 1, 3.0), 1), B, C, D)  # eigenvalue -1 of multiplicity n
    s = 1j * np.array([0.05, 1.0, 7.3, 300.0])
    mpmath.mp.dps = 40
    for A_, B_, C_, D_ in (graded, chain):
        ref = np.empty((2, 2, s.size), dtype=complex)
        for k, sk in enumerate(s):
            M = mpmath.matrix(n, n)
            for i in range(n):
                for j in range(n):
                    M[i, j] = (sk if i == j else 0) - mpmath.mpf(float(A_[i, j]))
            Xc = np.empty((n, 2), dtype=complex)
            for j in range(2):  # lu_solve takes one right-hand side at a time
                x = mpmath.lu_solve(M, mpmath.matrix([float(v) for v in B_[:, j]]))
                Xc[:, j] = [complex(x[i]) for i in range(n)]
            ref[:, :, k] = C_ @ Xc + D_
        err_dense = _relative_error(_dense_response(A_, B_, C_, D_, s), ref)
        err_schur = _relative_error(_schur_response(A_, B_, C_, D_, s), ref)
        assert err_schur <= 10 * err_dense + 1e-13, (err_schur, err_dense)
