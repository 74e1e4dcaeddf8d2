"""The tightness test of the D-scaled mu bound and brute-force mu of bench/mu_blocks.py (issue 17).

Closed forms (Packard and Doyle 1993, "The complex structured singular value",
Automatica 29(1), sec. 6 and 9): for complex scalar blocks mu(M) equals the D-scaled
bound exactly when a unit vector of the top right singular subspace at the optimal D
has ``|(A v)_i| = sigma_max |v_i|`` on every block, i.e. when the optimality multiplier
W can be chosen of rank one.  With two or three blocks the bound always equals mu, and a
rank-one ``a b^H`` has ``mu = sum |a_i| |b_i|`` (both by the same paper).  The
non-tight case is the widest gap of the 4-block benchmark, where brute-force mu is an
independent computation (a grid over the phases of ``rho(M Q)``, Doyle 1982).
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np

from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.uncertainty import Block, BlockStructure

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "mu_blocks.py"


def _bench():
    sys.path.insert(0, str(_BENCH.parent))  # mu_blocks imports mu_mixed beside it
    spec = importlib.util.spec_from_file_location("mu_blocks_bench", _BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _cs(n):
    return BlockStructure.of([Block(f"c{i}", "complex_scalar") for i in range(n)])


def _scaled(M, res, f=0):
    d = res.d_scales[:, f]
    return d[:, None] * M[:, :, f] / d[None, :]


def test_three_blocks_are_tight_and_brute_force_agrees():
    bench = _bench()
    rng = np.random.default_rng(5)
    for _ in range(3):
        M = rng.standard_normal((3, 3, 1)) + 1j * rng.standard_normal((3, 3, 1))
        res = mu_bounds(M, _cs(3))
        r, w, _ = bench.tightness(_scaled(M, res))
        assert r == 1 or w[-2] < 1e-2  # simple sigma_max, or a rank-one multiplier
        exact = bench.brute_force_mu(M[:, :, 0], grid=48)
        assert abs(exact - res.upper[0]) <= 1e-5 * res.upper[0]
        assert abs(exact - res.lower[0]) <= 1e-5 * res.upper[0]


def test_rank_one_is_tight():
    bench = _bench()
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal(4) + 1j * rng.standard_normal(4), rng.standard_normal(4) + 1j * rng.standard_normal(4)
    M = np.outer(a, b.conj())[:, :, None]
    res = mu_bounds(M, _cs(4))
    assert abs(res.upper[0] - np.sum(np.abs(a) * np.abs(b))) <= 1e-6 * res.upper[0]
    r, w, _ = bench.tightness(_scaled(M, res))
    assert r == 1 or w[-2] < 1e-2


def test_the_four_block_gap_is_the_d_scaled_bounds():
    bench = _bench()
    omega, M, st = bench.problem(4, 300)
    res = mu_bounds(M, st, omega=omega)
    f = int(np.argmax(res.gap))
    assert res.gap[f] > 4e-3  # measured 0.57 %
    r, w, resid = bench.tightness(_scaled(M, res, f))
    assert r == 2 and w[0] > 0.03 and resid < 1e-6  # rank two: the bound is above mu
    exact = bench.brute_force_mu(M[:, :, f], grid=48)
    assert abs(exact - res.lower[f]) <= 1e-7 * exact  # the lower bound is mu
    assert res.upper[f] > exact * (1 + 4e-3)
