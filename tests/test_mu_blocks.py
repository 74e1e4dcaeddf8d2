"""Tests of the mu bounds on structures with many blocks (the large-structure settings, issue 17).

From ``maglev_cli.mu.common.MANY_BLOCKS`` blocks on, the complex descent runs on the
Gram matrix with a shorter schedule and the lower bound is certified from the power
iteration's tracked eigenpair.  Expected values are closed forms (Packard and Doyle
1993, "The complex structured singular value", Automatica 29(1), sec. 3 and 9):
a rank-one ``a b^H`` with complex scalar blocks has mu = sum |a_i| |b_i| (and the
D-scaled bound reaches it), a diagonal matrix has mu = max |m_ii|.  On random
matrices the bounds must be ordered and certified: the worst perturbation makes
``I - M Delta`` singular, and the upper bound is sigma_max at the returned D,
recomputed here.
"""

import numpy as np
import pytest

from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.common import MANY_BLOCKS, Layout, many_blocks
from maglev_cli.uncertainty import Block, BlockStructure

N = 12  # blocks: above MANY_BLOCKS, small enough for a fast test


def _cs(n):
    return BlockStructure.of([Block(f"c{i}", "complex_scalar") for i in range(n)])


def _crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def test_structures_take_the_large_settings():
    assert N >= MANY_BLOCKS and many_blocks(Layout(_cs(N)))
    assert not many_blocks(Layout(_cs(5)))  # the papers' sizes keep their settings


def test_rank_one_many_blocks():
    rng = np.random.default_rng(11)
    F = 40
    a, b = _crandn(rng, N, F), _crandn(rng, N, F)
    M = a[:, None, :] * np.conj(b)[None, :, :]
    res = mu_bounds(M, _cs(N))
    mu = np.sum(np.abs(a) * np.abs(b), axis=0)
    # the lower bound is a fixed point of the power iteration: exact here
    np.testing.assert_allclose(res.lower, mu, rtol=1e-6)
    # the shorter schedule stops at a relative decrease of 1e-4 per step
    assert np.all(res.upper >= mu * (1 - 1e-12))
    np.testing.assert_allclose(res.upper, mu, rtol=1e-3)


def test_diagonal_many_blocks():
    rng = np.random.default_rng(12)
    F = 40
    M = np.zeros((N, N, F), complex)
    M[np.arange(N), np.arange(N), :] = _crandn(rng, N, F)
    res = mu_bounds(M, _cs(N))
    mu = np.abs(M[np.arange(N), np.arange(N), :]).max(axis=0)
    np.testing.assert_allclose(res.lower, mu, rtol=1e-9)
    np.testing.assert_allclose(res.upper, mu, rtol=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_random_many_blocks_ordered_and_certified(seed):
    rng = np.random.default_rng(100 + seed)
    F = 40
    M = _crandn(rng, N, N, F)
    res = mu_bounds(M, _cs(N))
    assert np.all(res.lower > 0) and np.all(res.upper >= res.lower)
    # mu is between the spectral radius (a unitary Delta = I) and sigma_max (D = I)
    rho = np.array([np.abs(np.linalg.eigvals(M[:, :, f])).max() for f in range(F)])
    sig = np.array([np.linalg.norm(M[:, :, f], 2) for f in range(F)])
    assert np.all(res.lower >= rho * (1 - 1e-9)) and np.all(res.upper <= sig * (1 + 1e-12))
    for f in range(F):
        # upper: sigma_max of D M D^-1 at the returned d, recomputed
        d = res.d_scales[:, f]
        s = np.linalg.norm(d[:, None] * M[:, :, f] / d[None, :], 2)
        assert res.upper[f] <= s * (1 + 1e-12)
        # lower: delta_worst diagonal of norm 1/lower with I - M Delta singular
        D = res.delta_worst[:, :, f]
        assert np.all(D[~np.eye(N, dtype=bool)] == 0)
        assert np.abs(np.diag(D)).max() == pytest.approx(1.0 / res.lower[f], rel=1e-9)
        smin = np.linalg.svd(np.eye(N) - M[:, :, f] @ D, compute_uv=False)[-1]
        assert smin <= 1e-8 * (1 + np.linalg.norm(M[:, :, f] @ D, 2))


def test_many_blocks_with_full_and_real_blocks():
    # 6 complex scalars, two 2x2 full blocks and a real scalar (9 blocks, 11x11): the
    # large-structure settings with every block kind that can take them; checked as
    # above (ordered, upper <= sigma_max, worst perturbation structured and singular).
    rng = np.random.default_rng(7)
    blocks = [Block(f"c{i}", "complex_scalar") for i in range(6)]
    blocks += [Block(f"f{i}", "complex_full", n_w=2, n_z=2) for i in range(2)] + [Block("r", "real_scalar")]
    st = BlockStructure.of(blocks)
    assert many_blocks(Layout(st))
    F = 30
    M = _crandn(rng, 11, 11, F)
    res = mu_bounds(M, st)
    sig = np.array([np.linalg.norm(M[:, :, f], 2) for f in range(F)])
    assert np.all(res.upper >= res.lower) and np.all(res.upper <= sig * (1 + 1e-12)) and np.all(res.lower > 0)
    cplx = mu_bounds(M, st.complexified())
    assert np.all(res.upper <= cplx.upper * (1 + 1e-12))  # the mixed bound never exceeds the complex one
    for f in range(F):
        D = res.delta_worst[:, :, f]
        assert np.linalg.norm(D, 2) == pytest.approx(1.0 / res.lower[f], rel=1e-9)
        assert abs(D[10, 10].imag) <= 1e-9 * max(abs(D[10, 10]), 1e-300)  # the real block's gain is real
        smin = np.linalg.svd(np.eye(11) - M[:, :, f] @ D, compute_uv=False)[-1]
        assert smin <= 1e-8 * (1 + np.linalg.norm(M[:, :, f] @ D, 2))
