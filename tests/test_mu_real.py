"""Tests of the fast paths of the real-block mu bounds (eigenpair tracking, grid
continuation, peak-focused restarts, early stop of the mixed upper bound).

Independent references: LAPACK's eigendecomposition (numpy.linalg.eig) for the
tracked eigenpairs; the closed-form real mu of two real scalar blocks (written
out by hand in tests/test_mu.py, ``_real_mu_two_blocks``) on a smooth frequency
response; and the mixed D,G bound of Fan, Tits and Doyle (1991) solved as an LMI
with cvxpy (Clarabel) by bisection on beta at the peak frequency.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from maglev_cli.mu import real
from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.common import Layout
from maglev_cli.mu.lmi_bound import lmi_mixed_upper
from maglev_cli.mu.compiled_tracking import track_rows
from maglev_cli.mu.real import _inverse_iteration
from maglev_cli.uncertainty import Block, BlockStructure
from tests.test_mu import _check_upper_is_exact, _check_worst, _crandn, _real_mu_two_blocks

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "mu_mixed.py"


def _bench_module():
    spec = importlib.util.spec_from_file_location("mu_mixed_bench", _BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("track", ["numpy", "compiled"])
def test_inverse_iteration_tracks_the_eigenpair_of_lapack(track):
    # Start from an eigenpair of A0 and track it on A0 + E (|E| ~ 1e-2): the result
    # must be the eigenvalue of numpy's eig nearest to the start, with x, y its right
    # and left eigenvectors (y^H x = 1); the batched numpy iteration and the compiled
    # one (mu/compiled_tracking.py, with its own LU solves) alike.
    if track == "numpy":
        tracker = _inverse_iteration
    else:
        tracker = track_rows
    rng = np.random.default_rng(11)
    R, n = 200, 5
    A0 = _crandn(rng, R, n, n)
    lam0, X0 = np.linalg.eig(A0)
    Y0 = np.conj(np.linalg.inv(X0)).transpose(0, 2, 1)  # columns: left eigenvectors, y^H x = 1
    k = rng.integers(0, n, R)
    pick = np.arange(R)
    A = A0 + 1e-2 * _crandn(rng, R, n, n)
    lam, x, y, ok = tracker(A, lam0[pick, k], X0[pick, :, k].copy(), Y0[pick, :, k].copy(), 4, 1e-12)
    assert ok.mean() > 0.95
    ref = np.linalg.eigvals(A)
    nearest = ref[pick, np.argmin(np.abs(ref - lam0[pick, k][:, None]), axis=1)]
    np.testing.assert_allclose(lam[ok], nearest[ok], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ri,ri->r", np.conj(y), x)[ok], 1.0, rtol=1e-10)
    res = np.linalg.norm(np.einsum("rij,rj->ri", A, x) - lam[:, None] * x, axis=1)
    assert np.all(res[ok] <= 1e-10 * np.linalg.norm(A.reshape(R, -1), axis=1)[ok])


def test_compiled_tracking_stops_only_the_row_whose_shift_is_singular():
    # A = diag(1, 2, 3) tracked from its exact eigenpair (1, e1, e1): the shift is nudged
    # off the eigenvalue by 1e-13 and the solve stays finite, so the row converges; a zero
    # matrix makes every shift singular (scale 0): that row alone ends unconverged, with
    # its start kept, and the other rows are not affected.
    kernel = track_rows
    A = np.zeros((3, 3, 3), complex)
    A[0] = np.diag([1.0, 2.0, 3.0])
    A[2] = np.diag([1.0, 2.0, 3.0]) + 0.1j
    e1 = np.eye(3, dtype=complex)[0]
    lam, x, y, ok = kernel(A, np.array([1.0, 1.0, 1.0 + 0.1j]), np.stack([e1] * 3), np.stack([e1] * 3), 4, 1e-12)
    assert ok[0] and ok[2] and not ok[1]
    np.testing.assert_allclose(lam[0], 1.0, atol=1e-12)
    np.testing.assert_allclose(x[1], e1)
    assert np.isfinite(lam).all()
    # a zero start vector (its solve is zero, its normalization a division by zero) ends its
    # row unconverged instead of raising (numba's complex division raises on zero)
    zero = np.zeros(3, complex)
    lam, x, y, ok = kernel(A[:1].copy(), np.array([1.0 + 0j]), zero[None], zero[None], 4, 1e-12)
    assert not ok[0]


def test_real_two_blocks_on_a_smooth_grid_against_closed_form():
    # A smooth 2x2 response on a dense grid exercises grid continuation and the
    # peak-focused restarts (every frequency gets restarts only on coarse grids).
    w = np.logspace(-1, 2, 400)
    s = 1j * w
    M = np.empty((2, 2, w.size), complex)
    M[0, 0], M[0, 1] = 2 / (s + 1), 3 / (s**2 + 0.3 * s + 9)
    M[1, 0], M[1, 1] = (s - 2) / (s + 4), 1.5 * s / (s**2 + 0.5 * s + 4)
    st = BlockStructure.of([Block("r1", "real_scalar"), Block("r2", "real_scalar")])
    res = mu_bounds(M, st, omega=w)
    exact = np.array([_real_mu_two_blocks(M[:, :, f]) for f in range(w.size)])
    assert np.all(res.lower <= exact * (1 + 1e-8))
    assert np.all(res.upper >= exact * (1 - 1e-8))
    assert res.peak_lower == pytest.approx(exact.max(), rel=1e-6)
    assert np.mean(np.abs(res.lower - exact) <= 1e-6 * exact) >= 0.95
    _check_worst(M, st, res)


def _ball_like(n_freq):
    # The benchmark family (bench/mu_mixed.py): a random stable 5x5 response with the
    # levitated-ball structure (three real, two complex scalar blocks).
    bench = _bench_module()
    omega = np.logspace(-2, 4, n_freq)
    return omega, bench.random_stable_response(omega, seed=4), bench.cases(2)["ball"][2]


def test_ball_like_loop_gap_and_certificates():
    omega, M, st = _ball_like(200)
    res = mu_bounds(M, st, omega=omega)
    rc = mu_bounds(M, st, omega=omega, mixed=False)
    assert res.peak_gap <= 0.05  # issue 4's target
    assert np.all(res.lower <= res.upper)
    assert np.all(res.upper <= rc.upper * (1 + 1e-12))
    _check_worst(M, st, res)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
def test_ball_like_peak_upper_bound_is_the_lmi_optimum():
    # at the peak, the upper bound is the optimum of the D,G LMI (to the LMI's accuracy)
    omega, M, st = _ball_like(200)
    res = mu_bounds(M, st, omega=omega)
    k = res.peak_index
    lmi = lmi_mixed_upper(M[:, :, k], st, iters=22, rtol=0.0, scale_bound=1e4)
    assert lmi * (1 - 1e-5) <= res.upper[k] <= lmi * (1 + 1e-5)


def test_mixed_bound_is_skipped_where_the_complex_bound_is_tight():
    # real diagonal M: det(I - M Delta) = prod (1 - m_ii delta_i), so mu = max |m_ii|
    # for real and complex blocks alike; the complex bound meets the lower bound and
    # the mixed search is skipped (g = 0, mixed_improved False).
    rng = np.random.default_rng(12)
    st = BlockStructure.of([Block(f"r{i}", "real_scalar") for i in range(3)])
    M = np.zeros((3, 3, 6), complex)
    M[[0, 1, 2], [0, 1, 2], :] = rng.uniform(0.5, 2.0, (3, 6))  # real diagonal: mu = max |m_ii|
    res = mu_bounds(M, st)
    mu = np.abs(M[[0, 1, 2], [0, 1, 2]]).max(axis=0)
    np.testing.assert_allclose(res.lower, mu, rtol=1e-9)
    np.testing.assert_allclose(res.upper, mu, rtol=1e-9)
    assert not res.mixed_improved.any() and np.all(res.g_scales == 0)
    _check_upper_is_exact(M, res)


def test_lapack_floor_counts_the_decompositions_of_the_bounds():
    # bench/mu_mixed.py --floor: the count is taken by wrapping numpy.linalg, so the
    # wrappers must be gone afterwards, and the count must match an independent one
    # (the SVDs with vectors of the complex bound's final evaluation alone are one per
    # frequency; the bounds make more).
    bench = _bench_module()
    omega = np.logspace(-2, 4, 40)
    M = bench.random_stable_response(omega)
    st = BlockStructure.of([Block("q1", "real_scalar"), Block("q2", "real_scalar"), Block("c3", "complex_scalar"),
                            Block("c4", "complex_scalar"), Block("c5", "complex_scalar")])
    from maglev_cli.mu import upper

    svd, eigh, compiled = np.linalg.svd, np.linalg.eigh, upper._COMPILED
    table = bench.lapack_floor(M, st, omega)
    assert np.linalg.svd is svd and np.linalg.eigh is eigh and upper._COMPILED == compiled
    by_kind = {label: (shape, per_freq, cost) for label, shape, per_freq, cost in table}
    assert by_kind["svd (U, V)"][0] == (5, 5) and by_kind["svd (U, V)"][1] >= 1.0
    assert by_kind["eigh"][1] > 1.0  # the mixed descent: one eigh per objective row
    assert all(cost > 0 for _, _, _, cost in table)
    assert [r[3] for r in table] == sorted((r[3] for r in table), reverse=True)


def test_compiled_real_search_gives_the_batched_search_lower_bound(monkeypatch):
    # certify_real's search stages compiled per row (compiled_tracking.search_rows) against the
    # batched numpy stages they port (real._COMPILED = False), from the same starts: the same
    # certified lower bound per row (up to the rounding of the two eigen-solvers), on rows
    # with and without a start to track from, and every compiled certificate checked anew
    omega, M, st = _ball_like(120)
    lay = Layout(st)
    Mf = np.ascontiguousarray(np.moveaxis(M, -1, 0))
    rng = np.random.default_rng(7)
    R = 300
    fidx = rng.integers(0, Mf.shape[0], R)
    delta = np.zeros((R, lay.nw, lay.nz), dtype=complex)
    delta[:, lay.wi, lay.zi] = np.exp(2j * np.pi * rng.random((R, lay.zi.size))) * rng.uniform(0.2, 1.0, (R, 1))
    out = {}
    for compiled in (False, True):
        monkeypatch.setattr(real, "_COMPILED", compiled)
        lo, worst, pair = real.certify_real(Mf, lay, fidx, delta)
        lo2, _, _ = real.certify_real(Mf, lay, fidx, delta, start=(np.where(lo > 0, 1.0, 0.5) + 0j, pair[1], pair[2]))
        out[compiled] = (lo, worst, lo2)
    (l0, _, t0), (l1, w1, t1) = out[False], out[True]
    assert np.sum(l1 > 0) >= 0.5 * R
    same = np.abs(l1 - l0) <= 1e-8 * np.maximum(l0, 1e-300)
    assert same.mean() >= 0.98, f"{np.sum(~same)} of {R} rows differ"
    same_t = np.abs(t1 - t0) <= 1e-8 * np.maximum(t0, 1e-300)
    assert same_t.mean() >= 0.98
    ok = l1 > 0
    smin = np.linalg.svd(np.eye(lay.nz) - Mf[fidx[ok]] @ w1[ok], compute_uv=False)[:, -1]
    assert np.all(smin <= 1e-7)
