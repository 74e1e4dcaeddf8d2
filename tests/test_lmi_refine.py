"""The balanced-LMI fallback of the mixed-mu upper bound (maglev_cli/mu/refine_lmi.py), against brute force.

The reference value is computed independently of any scaling: for the structure diag(delta I_2 real,
Delta_p complex 1x1), the main-loop theorem on one matrix gives mu(M) = the beta at which
max_{|delta| <= 1/beta} |F_u(M, delta I)| / beta = 1 (when mu of the real block alone is below beta),
and the maximum over delta is taken on a dense grid.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.refine_lmi import balance_scalings, balanced_lmi_upper, certified_level, refine_gaps
from maglev_cli.uncertainty import Block, BlockStructure

STRUCT = BlockStructure.of([Block("d", "real_scalar", 2, 2), Block("p", "complex_full", 1, 1)])


def _knife_edge(a: float, seed: int = 0) -> np.ndarray:
    """A 3x3 matrix whose real-block part is j a I plus a small real part (the spindle's resonance, in miniature).

    Complex delta of size 1/a would make ``I - delta M11`` singular; a real one cannot come close,
    so mu is set by the performance channel, and the real block needs a G of the order of a.
    """
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
    M[:2, :2] = 1j * a * np.eye(2) + 0.3 * rng.standard_normal((2, 2))
    return M


def _brute_mu(M: np.ndarray, n: int = 20001) -> float:
    """mu by the main-loop theorem on a dense real-delta grid (independent of D, G scalings)."""
    M11, M12, M21, M22 = M[:2, :2], M[:2, 2:], M[2:, :2], M[2:, 2:]

    def worst(beta: float) -> float:
        d = np.linspace(-1.0 / beta, 1.0 / beta, n)
        A = np.eye(2)[None] - d[:, None, None] * M11[None]
        if np.linalg.cond(A).max() > 1e12:
            return np.inf
        X = np.linalg.solve(A, d[:, None, None] * M12[None])
        return float(np.abs(M22[0, 0] + (M21[None] @ X)[:, 0, 0]).max())

    return brentq(lambda b: worst(b) - b, 1e-3, 1e3, xtol=1e-10, rtol=1e-8)


def test_certified_level_with_identity_scalings_is_sigma_max():
    M = _knife_edge(5.0)
    b = certified_level(M, np.eye(3), np.eye(3), np.zeros((3, 3)))
    assert b == pytest.approx(np.linalg.norm(M, 2), rel=1e-9)
    assert b >= np.linalg.norm(M, 2)  # the allowance for rounding only adds
    assert certified_level(M, np.eye(3), -np.eye(3), np.zeros((3, 3))) == np.inf


def test_balancing_is_powers_of_two_and_keeps_mu():
    M = _knife_edge(50.0, seed=1)
    M[:2, 2:] *= 1e3
    M[2:, :2] /= 1e3
    s = balance_scalings(M, STRUCT)
    assert np.all(np.log2(s) == np.round(np.log2(s))) and s[-1] == 1.0
    assert s[0] < 1.0  # the large q -> w coupling is scaled down


@pytest.mark.parametrize("a", [30.0, 3000.0])
def test_balanced_lmi_bound_is_valid_and_tight_at_the_knife_edge(a):
    M = _knife_edge(a)
    mu = _brute_mu(M)
    b = balanced_lmi_upper(M, STRUCT, target=mu * 0.9, hi=np.linalg.norm(M, 2) * 2, rtol=1e-3, iters=12)
    assert b >= mu * (1 - 1e-4)  # an upper bound (the grid maximum can only be below the true one)
    assert b <= mu * 1.05  # tight: mu with one real repeated block and one complex block is near its D,G bound


def test_refine_gaps_only_lowers_and_keeps_above_the_lower_bound():
    Ms = np.stack([_knife_edge(a, seed=k) for k, a in enumerate([3000.0, 1000.0, 2.0])], axis=-1)
    res = mu_bounds(Ms, STRUCT)
    loose = res.upper.copy()
    loose[:2] = np.maximum(loose[:2], 3.0 * res.lower[:2] + 1.0)  # as if the descent had stopped high
    new, changed = refine_gaps(Ms, STRUCT, loose, res.lower, time_cap_s=20.0)
    assert changed >= 1
    assert np.all(new <= loose) and np.all(new >= res.lower)
    for k in range(2):
        assert new[k] >= _brute_mu(Ms[:, :, k], n=4001) * (1 - 1e-3)
    assert refine_gaps(Ms, STRUCT.complexified(), loose, res.lower)[1] == 0  # no real block: nothing to do
