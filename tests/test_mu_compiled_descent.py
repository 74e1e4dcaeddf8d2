"""The compiled descents (maglev_cli/mu/compiled_descent.py) against the batched numpy descents they replace.

The reference is the numpy code of maglev_cli/mu/upper.py and mu/descent.py (the objectives
``_complex_objective`` and ``_mixed_objective``, the latter with the asinh parametrization of
``_mixed_descent``, and the whole bounds with ``upper._COMPILED = False``); the bounds of
both carry their own certificates (tests/test_mu.py: ``_check_upper_is_exact`` and
test_mixed_bounds_are_ordered_and_certified run the compiled path).
"""

from __future__ import annotations

import numpy as np
import pytest

from maglev_cli.mu import compiled_descent, upper
from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.common import ASINH_G_MAX, Layout
from maglev_cli.uncertainty import Block, BlockStructure
from tests.test_mu import _crandn
from tests.test_mu_real import _bench_module


_BALL = [Block("delta_i", "real_scalar"), Block("delta_x", "real_scalar"), Block("delta_M", "real_scalar"),
         Block("Delta_i", "complex_scalar"), Block("Delta_perf", "complex_scalar")]


def _numpy_objective(M, lay, p, t):
    """upper._mixed_objective in the descent's parameters [log d, asinh g] (upper._mixed_descent's ``fun``)."""
    nb = lay.nb
    q = p.copy()
    gam = np.clip(p[:, nb:], -ASINH_G_MAX, ASINH_G_MAX)
    q[:, nb:] = np.sinh(gam)
    f, grad, ex = upper._mixed_objective(M, lay, q, t)
    grad[:, nb:] *= np.cosh(gam)
    return f, grad, ex


@pytest.mark.parametrize("blocks", [
    _BALL,
    [Block("r1", "real_scalar"), Block("F", "complex_full", n_w=2, n_z=2), Block("c", "complex_scalar"),
     Block("r2", "real_scalar")],
    [Block("F", "complex_full", n_w=2, n_z=3), Block("r", "real_scalar"), Block("c", "complex_scalar")],
], ids=["ball", "full_block", "nonsquare_full"])
def test_compiled_objective_matches_the_numpy_objective(blocks):
    rng = np.random.default_rng(3)
    st = BlockStructure.of(blocks)
    lay = Layout(st)
    A = 50
    M = np.moveaxis(_crandn(rng, st.n_z, st.n_w, A), -1, 0)
    p = np.concatenate([rng.normal(0, 1, (A, lay.nb)), rng.normal(0, 2, (A, lay.nb))], axis=1)
    p[:, lay.nb - 1] = 0.0
    kernel = compiled_descent.CompiledDescent(M, lay, compiled_descent.MIXED, 6)
    for t in (3e-2, 3e-6):
        f0, g0, e0 = _numpy_objective(M, lay, p, t)
        f1, g1, e1 = kernel.objective(np.arange(A), p, t)
        np.testing.assert_allclose(f1, f0, rtol=1e-10)
        np.testing.assert_allclose(e1, e0, rtol=1e-10)
        # the numpy objective has gradient entries for every g; the descent uses the real blocks' only
        scale = np.abs(g0).max(axis=1, keepdims=True)
        np.testing.assert_allclose(g1 / scale, g0 / scale, atol=1e-10)


def test_compiled_complex_objective_matches_the_numpy_objective():
    rng = np.random.default_rng(4)
    st = BlockStructure.of([Block("F", "complex_full", n_w=2, n_z=3), Block("c1", "complex_scalar"),
                            Block("c2", "complex_scalar")])
    lay = Layout(st)
    A = 50
    M = np.moveaxis(_crandn(rng, st.n_z, st.n_w, A), -1, 0)
    p = rng.normal(0, 1, (A, lay.nb))
    p[:, -1] = 0.0
    kernel = compiled_descent.CompiledDescent(M, lay, compiled_descent.COMPLEX, 6)
    for t in (3e-2, 3e-6):
        f0, g0, e0 = upper._complex_objective(M, lay, p, t)
        f1, g1, e1 = kernel.objective(np.arange(A), p, t)
        np.testing.assert_allclose(f1, f0, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(e1, e0, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(g1, g0, atol=1e-10)


def test_compiled_complex_bound_equals_the_numpy_bound(monkeypatch):
    # the complex bound (mixed=False: the real blocks get it too, and the compiled descent
    # runs for structures with real blocks) is convex in log d (Sezginer and Overton 1990):
    # both descents reach the same infimum, to the descent's tolerance
    bench = _bench_module()
    omega = np.logspace(-2, 4, 200)
    M = bench.random_stable_response(omega)
    st = BlockStructure.of(_BALL)
    compiled = mu_bounds(M, st, omega=omega, mixed=False)
    monkeypatch.setattr(upper, "_COMPILED", False)
    reference = mu_bounds(M, st, omega=omega, mixed=False)
    np.testing.assert_allclose(compiled.upper, reference.upper, rtol=1e-5)


def test_complex_only_structures_keep_the_numpy_descent(monkeypatch):
    # complex-only structures never load the compiled code (a second per process for little)
    called = []
    monkeypatch.setattr(upper, "_compiled", lambda *a: called.append(a))
    st = BlockStructure.of([Block(f"c{i}", "complex_scalar") for i in range(3)])
    mu_bounds(_crandn(np.random.default_rng(0), 3, 3, 40), st)
    assert not called


def test_compiled_descent_follows_the_numpy_descent(monkeypatch):
    # The same quasi-Newton descent (directions, line search, stopping tests) row by row:
    # only the rounding of the eigendecompositions differs, so the bounds agree to the
    # descent's tolerance almost everywhere, and where the non-convex descent takes
    # another path (a handful of frequencies) by no more than a few 1e-3.
    bench = _bench_module()
    omega = np.logspace(-2, 4, 200)
    M = bench.random_stable_response(omega)
    st = BlockStructure.of(_BALL)
    compiled = mu_bounds(M, st, omega=omega)
    monkeypatch.setattr(upper, "_COMPILED", False)
    reference = mu_bounds(M, st, omega=omega)
    rel = compiled.upper / reference.upper - 1.0
    assert np.mean(np.abs(rel) <= 1e-6) >= 0.95, np.sort(np.abs(rel))[-12:]
    assert np.abs(rel).max() <= 5e-3
    assert abs(compiled.peak_upper / reference.peak_upper - 1.0) <= 1e-6
    assert np.all(compiled.lower <= compiled.upper)
    assert compiled.mixed_improved.sum() >= 0.9 * reference.mixed_improved.sum()


def test_repeated_scalar_blocks_keep_the_numpy_descent():
    st = BlockStructure.of([Block("r", "real_scalar", n_w=2, n_z=2), Block("c", "complex_scalar")])
    lay = Layout(st)
    assert not compiled_descent.supported(lay)
    with pytest.raises(ValueError, match="repeated"):
        compiled_descent.CompiledDescent(np.zeros((1, 3, 3), complex), lay, compiled_descent.MIXED, 6)


def test_an_overflowing_point_gets_an_infinite_value_not_an_exception():
    # numba's eigh and svd raise on inf or nan; a point whose scalings overflow exp must
    # come back as +inf (rejected by the line search), as a nan does in the numpy code
    st = BlockStructure.of(_BALL)
    lay = Layout(st)
    M = np.moveaxis(_crandn(np.random.default_rng(5), 5, 5, 2), -1, 0)
    p = np.zeros((2, 2 * lay.nb))
    p[1, 0] = 800.0  # exp(800) overflows
    for kind, q in ((compiled_descent.MIXED, p), (compiled_descent.COMPLEX, p[:, :lay.nb].copy())):
        f, grad, ex = compiled_descent.CompiledDescent(M, lay, kind, 6).objective(np.arange(2), q, 1e-3)
        assert np.isfinite(f[0]) and np.isfinite(ex[0])
        assert f[1] == np.inf and ex[1] == np.inf and np.all(grad[1] == 0)


def test_compile_kernels_runs_a_mixed_problem_through_the_compiled_path(monkeypatch):
    # make setup calls it so that the one-time numba compilation happens at set-up
    from maglev_cli.mu.bounds import compile_kernels

    made = []
    real = compiled_descent.CompiledDescent
    monkeypatch.setattr(compiled_descent, "CompiledDescent", lambda *a: made.append(a[2]) or real(*a))
    assert compile_kernels() > 0
    assert compiled_descent.COMPLEX in made and compiled_descent.MIXED in made


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 12])
def test_hermitian_eig_matches_lapack(n):
    # the descents' own eigendecomposition (Householder + implicit QL) against LAPACK's eigh:
    # eigenvalues to rounding of ||H||, orthonormal eigenvectors with a rounding-level residual,
    # on random matrices of widely different scales and on exactly degenerate ones
    compiled_descent.jit_in_place(vars(compiled_descent), compiled_descent._KERNELS)
    rng = np.random.default_rng(n)
    cases = []
    for scale in (1e-150, 1e-3, 1.0, 1e5, 1e150):
        A = _crandn(rng, n, n)
        cases.append(scale * (A.conj().T @ A + 0.5j * (A - A.conj().T)))
    cases += [np.eye(n, dtype=complex), np.zeros((n, n), complex), np.diag(np.repeat([1.0, 2.0], n)[:n]).astype(complex)]
    B = _crandn(rng, n, 1)
    cases.append(B @ B.conj().T)  # rank one: n - 1 zero eigenvalues
    ws = compiled_descent._eig_workspace(n)
    for H in cases:
        lam, V = np.empty(n), np.empty((n, n), complex)
        assert compiled_descent._hermitian_eig(H, lam, V, ws)
        ref = np.linalg.eigvalsh(H)
        size = max(np.abs(ref).max(), 1e-300)
        assert np.all(np.diff(lam) >= 0)
        np.testing.assert_allclose(lam / size, ref / size, atol=1e-14 * n)
        np.testing.assert_allclose(V.conj().T @ V, np.eye(n), atol=1e-14 * n)
        assert np.abs(H @ V - V * lam).max() <= 1e-14 * n * size


def test_compiled_osborne_sweeps_match_the_numpy_sweeps():
    # upper._osborne with the compiled sweeps (the compiled path's start) against its numpy loop
    rng = np.random.default_rng(8)
    st = BlockStructure.of([Block("r1", "real_scalar"), Block("F", "complex_full", n_w=2, n_z=2),
                            Block("c", "complex_scalar")])
    lay = Layout(st)
    M = np.moveaxis(_crandn(rng, st.n_z, st.n_w, 30), -1, 0) * np.exp(rng.normal(0, 3, (30, 1, st.n_w)))
    kernel = compiled_descent.CompiledDescent(M, lay, compiled_descent.COMPLEX, 6)
    np.testing.assert_allclose(upper._osborne(M, lay, kernel=kernel), upper._osborne(M, lay), atol=1e-12)


def test_top_pairs_match_the_svd():
    # the compiled complex bound's final value: sigma_max and its right singular vector of
    # D M D^-1 from the Gram matrix, against LAPACK's SVD (the vector up to its phase)
    rng = np.random.default_rng(9)
    st = BlockStructure.of([Block("r1", "real_scalar"), Block("F", "complex_full", n_w=2, n_z=3),
                            Block("c", "complex_scalar")])
    lay = Layout(st)
    M = np.moveaxis(_crandn(rng, st.n_z, st.n_w, 40), -1, 0)
    x = rng.normal(0, 2, (40, lay.nb))
    x[:, -1] = 0.0
    kernel = compiled_descent.CompiledDescent(M, lay, compiled_descent.COMPLEX, 6)
    smax, v = kernel.top_pairs(x)
    _, s, Vh = np.linalg.svd(upper.scale(M, lay, x), full_matrices=False)
    np.testing.assert_allclose(smax, s[:, 0], rtol=1e-12)
    overlap = np.abs(np.einsum("fi,fi->f", np.conj(Vh[:, 0, :].conj()), v))
    np.testing.assert_allclose(overlap, 1.0, atol=1e-10)
