"""Tests of the complex upper bound with many scalar blocks on the tracked subspace (issue 17).

From ``maglev_cli.mu.complex_descent.SUBSPACE_MIN`` rows on, the many-block descent
evaluates its objective from a per-frequency subspace of top eigenvectors instead of
a full eigendecomposition.  The references are independent computations: the full
``eigh`` objective (:func:`maglev_cli.mu.upper._complex_objective_gram`), the
block-by-block Osborne sweeps, a long five-stage descent on the full objective, and
the closed forms of Packard and Doyle (1993, "The complex structured singular
value", Automatica 29(1), sec. 3): mu of a rank-one ``a b^H`` with complex scalar
blocks is ``sum |a_i| |b_i|`` (the D-scaled bound reaches it), of a diagonal
matrix ``max |m_ii|``.
"""

import numpy as np
import pytest

from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.common import TEMPERATURES, Layout, scale
from maglev_cli.mu.complex_descent import SUBSPACE_MIN, SubspaceGramObjective, balance, many_block_upper
from maglev_cli.mu.descent import bfgs_stages
from maglev_cli.mu.upper import _complex_objective_gram, _osborne
from maglev_cli.uncertainty import Block, BlockStructure

N = 40  # blocks: above SUBSPACE_MIN, small enough for a fast test


def _cs(n):
    return BlockStructure.of([Block(f"c{i}", "complex_scalar") for i in range(n)])


def _crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _low_rank(rng, n, F, rank=6):
    """A rank-``rank`` matrix plus a small full part per row: the top of its spectrum is
    separated, as in a closed loop's frequency response (bench/mu_mixed.py)."""
    return _crandn(rng, F, n, rank) @ _crandn(rng, F, rank, n) + 0.1 * _crandn(rng, F, n, n)


def test_sizes_take_the_subspace_objective():
    assert N >= SUBSPACE_MIN


@pytest.mark.parametrize("t", [3e-3, 3e-5])
def test_subspace_objective_matches_the_full_eigendecomposition(t):
    rng = np.random.default_rng(3)
    F = 8
    M = _low_rank(rng, N, F)
    lay = Layout(_cs(N))
    obj = SubspaceGramObjective(M, lay)
    rows = np.arange(F)
    x = 0.3 * rng.standard_normal((F, N))
    obj(rows, x, t)  # first call: the full eigendecomposition seeds the bases
    assert obj.full_evals == F
    # a nearby point from the stored bases, against the full eigh there
    x2 = x + 0.02 * rng.standard_normal((F, N))
    f, g, top = obj(rows, x2, t)
    assert obj.sub_evals == F  # every row converged on its subspace
    f0, g0, top0 = _complex_objective_gram(M, lay, x2, t)
    np.testing.assert_allclose(top, top0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(f, f0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g, g0, rtol=0, atol=1e-4 * np.abs(g0).max())


def test_balance_matches_the_block_sweeps():
    rng = np.random.default_rng(4)
    F = 10
    M = _low_rank(rng, N, F) * np.exp(rng.uniform(-3, 3, (F, N, 1)))  # badly scaled rows
    lay = Layout(_cs(N))
    N2 = np.abs(M) ** 2
    N2[:, np.arange(N), np.arange(N)] = 0.0

    def cost(x):
        d2 = np.exp(2 * x)
        return np.einsum("fij,fi,fj->f", N2, d2, 1.0 / d2)

    np.testing.assert_allclose(cost(balance(M, lay)), cost(_osborne(M, lay)), rtol=1e-9)


def _long_full_descent(M, lay):
    """The reference bound: a five-stage descent on the full-eigh objective from the block sweeps' start,
    to a 1e-9 stopping test with 150 steps per stage (no subspace, no grid levels)."""
    free = np.ones(lay.nb, bool)
    free[-1] = False
    _, best = bfgs_stages(lambda idx, q, t: _complex_objective_gram(M[idx], lay, q, t), _osborne(M, lay), free,
                          1e-9, 150, 2.0, temperatures=TEMPERATURES)
    return np.sqrt(np.exp(best))


def test_many_block_upper_against_a_long_full_descent():
    rng = np.random.default_rng(5)
    F = 3
    M = _low_rank(rng, N, F)
    lay = Layout(_cs(N))
    x, s, up, (b, w) = many_block_upper(M, lay, 1e-6, 200)
    assert s.shape == (F, 0) and np.all(x[:, -1] == 0)
    # the bound is sigma_max at the returned scalings, recomputed here
    np.testing.assert_allclose(up, np.linalg.norm(scale(M, lay, x), 2, axis=(1, 2)), rtol=1e-12)
    ref = _long_full_descent(M, lay)
    assert np.all(up >= ref * (1 - 1e-3)) and np.all(up <= ref * (1 + 1e-3))
    # the power-iteration start is the top right singular vector v mapped back to M
    # (b = D_w^-1 v, w = D_w v): M b = sigma D_z^-1 u, so |D_z M b| = sigma |D_w b|
    dz = dw = np.exp(x)
    lhs = np.linalg.norm(dz[:, :, None] * M @ b[:, :, None], axis=(1, 2))
    np.testing.assert_allclose(lhs, up * np.linalg.norm(dw * b, axis=1), rtol=1e-4)


def test_rank_one_subspace_path():
    rng = np.random.default_rng(6)
    F = 10
    a, b = _crandn(rng, N, F), _crandn(rng, N, F)
    M = a[:, None, :] * np.conj(b)[None, :, :]
    res = mu_bounds(M, _cs(N))
    mu = np.sum(np.abs(a) * np.abs(b), axis=0)
    np.testing.assert_allclose(res.lower, mu, rtol=1e-6)
    assert np.all(res.upper >= mu * (1 - 1e-12))
    np.testing.assert_allclose(res.upper, mu, rtol=1e-3)


def test_diagonal_subspace_path():
    rng = np.random.default_rng(7)
    F = 10
    M = np.zeros((N, N, F), complex)
    M[np.arange(N), np.arange(N), :] = _crandn(rng, N, F)
    res = mu_bounds(M, _cs(N))
    mu = np.abs(M[np.arange(N), np.arange(N), :]).max(axis=0)
    np.testing.assert_allclose(res.lower, mu, rtol=1e-9)
    np.testing.assert_allclose(res.upper, mu, rtol=1e-6)


def test_random_subspace_path_ordered_and_certified():
    rng = np.random.default_rng(8)
    F = 12
    M = np.moveaxis(_low_rank(rng, N, F), 0, -1)
    res = mu_bounds(M, _cs(N))
    rho = np.array([np.abs(np.linalg.eigvals(M[:, :, f])).max() for f in range(F)])
    sig = np.array([np.linalg.norm(M[:, :, f], 2) for f in range(F)])
    assert np.all(res.lower >= rho * (1 - 1e-9)) and np.all(res.upper <= sig * (1 + 1e-12))
    assert np.all(res.upper >= res.lower)
    for f in range(F):
        d = res.d_scales[:, f]
        assert res.upper[f] <= np.linalg.norm(d[:, None] * M[:, :, f] / d[None, :], 2) * (1 + 1e-12)
        D = res.delta_worst[:, :, f]
        smin = np.linalg.svd(np.eye(N) - M[:, :, f] @ D, compute_uv=False)[-1]
        assert smin <= 1e-8 * (1 + np.linalg.norm(M[:, :, f] @ D, 2))


def test_stale_subspace_is_caught_by_the_exact_bound(monkeypatch):
    # With a residual test that accepts anything, the Ritz values come from stale bases
    # and fall below the true lambda_max; the exact SVD at the end must catch that and
    # re-descend those rows on the full objective: the bound stays sigma_max at the
    # returned scalings (valid), the re-descent never raises it, and it stays near the
    # accurate subspace's (within 1 %: the re-descent runs the low temperatures only).
    import maglev_cli.mu.complex_descent as cd

    rng = np.random.default_rng(9)
    F = 3
    M = _low_rank(rng, N, F)
    lay = Layout(_cs(N))
    _, _, good, _ = many_block_upper(M, lay, 1e-6, 200)
    redescended = []
    orig = cd.bfgs_stages

    def spy(fun, p0, *args, **kwargs):  # complex_descent's bfgs_stages: only the re-descent calls it
        redescended.append(p0.shape[0])
        return orig(fun, p0, *args, **kwargs)

    monkeypatch.setattr(cd, "_RTOL", 1.0)
    monkeypatch.setattr(cd, "bfgs_stages", spy)
    x, _, up, _ = many_block_upper(M, lay, 1e-6, 200)
    assert redescended, "no row was re-descended on the full objective"
    np.testing.assert_allclose(up, np.linalg.norm(scale(M, lay, x), 2, axis=(1, 2)), rtol=1e-12)
    assert np.all(up <= good * 1.01)


def _smooth_response(rng, n, F):
    """Frequency response of a random stable system with n inputs and outputs on F points:
    the scalings vary smoothly along the grid, as the grid levels of the descent assume."""
    k = 8
    poles = -np.logspace(-1, 2, k) * (1 + 0.3j * rng.standard_normal(k))
    B, C = _crandn(rng, k, n), _crandn(rng, n, k)
    s = 1j * np.logspace(-2, 3, F)
    return np.einsum("ik,fk,kj->fij", C, 1.0 / (s[:, None] - poles[None, :]), B) + 0.05 * _crandn(rng, 1, n, n)


def test_grid_levels_and_borrowed_bases_against_a_long_full_descent(monkeypatch):
    # 40 frequencies (>= 32): the descent by grid levels, each new row's basis borrowed from
    # its nearest finished row; the bound within 1e-3 of a long five-stage descent on the
    # full objective (the accuracy of the one-pass schedule, test above), and most rows
    # never need the full eigendecomposition
    rng = np.random.default_rng(11)
    F = 40
    M = _smooth_response(rng, N, F)
    lay = Layout(_cs(N))
    calls = []
    orig = SubspaceGramObjective._full

    def counted(self, rows, *args):
        calls.append(rows.size)
        return orig(self, rows, *args)
    monkeypatch.setattr(SubspaceGramObjective, "_full", counted)
    x, _, up, _ = many_block_upper(M, lay, 1e-6, 200)
    np.testing.assert_allclose(up, np.linalg.norm(scale(M, lay, x), 2, axis=(1, 2)), rtol=1e-12)
    ref = _long_full_descent(M, lay)
    assert np.all(up >= ref * (1 - 1e-3)) and np.all(up <= ref * (1 + 1e-3))
    # the first level (every 16th point and the last: 4 rows) has no neighbour to borrow from
    assert sum(calls) < F // 2, calls


def test_right_inverse_iteration_finds_the_eigenvalue_near_the_shift():
    # independent reference: numpy's eigvals; the start is the exact eigenvector plus
    # a perturbation of 1e-3 and the shift the eigenvalue moved by 1e-3, as after a
    # power iteration converged to 1e-6 in beta
    from maglev_cli.mu.lower import _right_inverse_iteration
    rng = np.random.default_rng(3)
    R, n = 20, 30
    A = _crandn(rng, R, n, n)
    lam, V = np.linalg.eig(A)
    k = np.argmax(np.abs(lam), axis=1)
    lam_k = lam[np.arange(R), k]
    x0 = V[np.arange(R), :, k] + 1e-3 * _crandn(rng, R, n)
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    got, ok = _right_inverse_iteration(A, lam_k * (1 + 1e-3), x0)
    assert np.all(ok)
    np.testing.assert_allclose(got, lam_k, rtol=1e-10)
