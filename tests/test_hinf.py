"""H-infinity synthesis by Riccati equations with our own gamma bisection."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_cli.errors import SynthesisError
from maglev_cli.synthesis.hinf import check_assumptions, hinf_synthesis, sb10ad_optimal_gamma
from maglev_cli.systems import hinf_norm, lower_lft, state_space


def _additive_robustness_plant(a: float):
    """P for min ||K (1 + G K)^-1|| with G = 1/(s - a): z = u, e = -(G u + w)."""
    return state_space([[a]], [[0.0, 1.0]], [[0.0], [-1.0]], [[0.0, 1.0], [-1.0, 0.0]])


@pytest.mark.parametrize("a", [0.5, 1.0, 3.0])
def test_optimal_gamma_additive_robustness(a):
    """Glover (1986): the optimal ||K S|| for G = 1/(s - a) is 1/sigma_H of the mirrored antistable part, = 2a."""
    P = _additive_robustness_plant(a)
    r = hinf_synthesis(P, 1, 1, "optimal", gamma_tolerance=1e-6)
    assert r.gamma_optimal == pytest.approx(2 * a, rel=1e-4)
    assert r.closed_loop_norm <= r.gamma * (1 + 1e-6)
    assert r.closed_loop_max_real_pole < 0


def test_beam_optimal_gamma_agrees_with_sb10ad(beam_gp):
    """Our bisection vs SLICOT SB10AD's own optimum on the beam plant (issue acceptance: 1e-3 relative)."""
    P = beam_gp.system
    ours = hinf_synthesis(P, 1, 1, "optimal", gamma_tolerance=1e-5).gamma_optimal
    slicot = sb10ad_optimal_gamma(P, 1, 1)
    assert ours == pytest.approx(slicot, rel=1e-3)
    assert ours == pytest.approx(1.19, rel=1e-2)  # model-notes.md: "about 1.19"


def test_beam_central_controller_matches_eq19(beam_gp):
    """Paper eq. (19): poles and zeros of K1 (gamma = 1.3) within 2 %."""
    r = hinf_synthesis(beam_gp.system, 1, 1, 1.3)
    K = r.controller
    poles_k1 = [-1247.0, -23.8, -0.10, -603.7 + 466.9j, -603.7 - 466.9j, -42.7 + 17.1j, -42.7 - 17.1j,
                -0.397 + 28.1j, -0.397 - 28.1j]
    zeros_k1 = [-84.4, -38.0, -35.0, -30.0, -18.0, -1.81, -0.697 + 28.8j, -0.697 - 28.8j]
    for computed, published in ((np.linalg.eigvals(K.A), poles_k1), (K.zeros(), zeros_k1)):
        assert len(computed) == len(published)
        for p in published:
            nearest = computed[np.argmin(np.abs(computed - p))]
            assert abs(nearest - p) <= 0.02 * abs(p), (p, nearest)
    cl = lower_lft(beam_gp.system, K, 1, 1)
    assert hinf_norm(cl)[0] <= 1.3


def test_infeasible_fixed_gamma_says_what_to_change(beam_gp):
    with pytest.raises(SynthesisError, match="raise gamma"):
        hinf_synthesis(beam_gp.system, 1, 1, 1.0)


def test_assumption_messages():
    """D12 = 0 (control not penalized) and an unstabilizable mode are reported by name."""
    P = state_space([[1.0]], [[1.0, 0.0]], [[1.0], [1.0]], [[0.0, 0.0], [1.0, 0.0]])
    problems = check_assumptions(P, 1, 1)
    assert any("not stabilizable" in p for p in problems)
    assert any("D12" in p for p in problems)
    with pytest.raises(SynthesisError, match="assumptions do not hold"):
        hinf_synthesis(P, 1, 1)


def _glover_additive_problem(n_stable: int, seed: int):
    """A 2x2 plant G with three unstable poles and ``n_stable`` stable ones, in the additive-robustness
    problem (z = u, y = -(G u + w)), and its exact optimum.

    Glover (1986), "Robust stabilization of linear multivariable systems: relations to approximation",
    Int. J. Control 43: min over stabilizing K of ||K (I + G K)^-1|| = 1 / sigma_min, the smallest Hankel
    singular value of the stable mirror G_u(-s) of G's antistable part. The Hankel values come from two
    Lyapunov equations here, independent of the synthesis under test.
    """
    import scipy.linalg

    rng = np.random.default_rng(seed)
    Au = np.array([[0.3, 2.0, 0.0], [-2.0, 0.3, 0.0], [0.0, 0.0, 1.5]])
    As = np.diag(-10 ** rng.uniform(-1, 2, n_stable))
    Q, _ = np.linalg.qr(rng.standard_normal((n_stable, n_stable)))
    As = Q @ As @ Q.T
    Bu, Bs = rng.standard_normal((3, 2)), rng.standard_normal((n_stable, 2))
    Cu, Cs = rng.standard_normal((2, 3)), rng.standard_normal((2, n_stable))
    A = scipy.linalg.block_diag(Au, As)
    B, C = np.vstack([Bu, Bs]), np.hstack([Cu, Cs])
    n = A.shape[0]
    # inputs [w (2); u (2)], outputs [z = u (2); y = -(C x + w) (2)]
    P = state_space(A, np.hstack([np.zeros((n, 2)), B]), np.vstack([np.zeros((2, n)), -C]),
                    np.block([[np.zeros((2, 2)), np.eye(2)], [-np.eye(2), np.zeros((2, 2))]]))
    # mirror of the antistable part: (-Au, Bu, -Cu), stable
    Wc = scipy.linalg.solve_continuous_lyapunov(-Au, -Bu @ Bu.T)
    Wo = scipy.linalg.solve_continuous_lyapunov(-Au.T, -Cu.T @ Cu)
    hsv = np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo)))
    return P, 1.0 / hsv.min()


# Order 160: about 1 s CPU with single-threaded BLAS, 6 s of wall time on the shared machine, 45 s when pytest has
# loaded numpy before maglev_cli could make BLAS single-threaded (two threads on two busy cores).
@pytest.mark.parametrize("n_stable", [7, 37, pytest.param(157, marks=pytest.mark.slow)])
def test_optimal_gamma_of_glover_1986_benchmark_within_0_1_percent(n_stable):
    """Orders 10, 40 and 160 of the Glover (1986) family: the Riccati search's optimum within 0.1 % of the exact
    value (issue 16: regular problems), and a design at 1.001 x gamma_opt accepted as it is (no fallback
    note) with its achieved norm (AB13DD, once) at most that level within the bisection's tolerance."""
    P, exact = _glover_additive_problem(n_stable, seed=n_stable)
    r = hinf_synthesis(P, 2, 2, "optimal", gamma_margin=1e-3, gamma_tolerance=1e-4)
    assert r.gamma_optimal == pytest.approx(exact, rel=1e-3)
    assert r.gamma_optimal >= exact * (1 - 1e-6)  # never below the optimum: no controller achieves that
    assert r.gamma == pytest.approx(1.001 * r.gamma_optimal, rel=1e-12) and not r.notes
    assert exact * (1 - 1e-6) <= r.closed_loop_norm <= r.gamma * (1 + 1e-4)
    assert r.closed_loop_max_real_pole < 0
    assert r.bisection_steps <= 20


def test_riccati_conditions_are_monotone_around_the_optimum():
    """Issue 16: judged by the achieved norm, gammas just above the optimum were rejected while a larger one was
    accepted. By the Riccati conditions, every level from 1.0005 x the exact optimum up is feasible and every
    level below 0.9995 x is not (Glover 1986 family, order 10)."""
    from maglev_cli.synthesis.hinf import _lower_bound, _riccati_conditions, _scale_plant

    P, exact = _glover_additive_problem(7, seed=7)
    sc = _scale_plant(P, 2, 2)
    lower = _lower_bound(P, 2, 2)
    for f in (1.0005, 1.001, 1.002, 1.005, 1.01, 1.1, 2.0, 10.0):
        assert _riccati_conditions(sc.P, 2, 2, f * exact, lower).ok, f
    for f in (0.9995, 0.999, 0.99, 0.9, 0.5):
        r = _riccati_conditions(sc.P, 2, 2, f * exact, lower)
        assert not r.ok and r.why, f


def test_fixed_gamma_failure_names_the_riccati_condition(beam_gp):
    """Below the optimum the message says which existence condition fails, besides SB10FD's own reason."""
    with pytest.raises(SynthesisError, match="Riccati conditions: .*(rho\\(X Y\\)|Riccati|semidefinite)"):
        hinf_synthesis(beam_gp.system, 1, 1, 1.0)


def test_nearly_singular_d12_still_gives_a_verified_optimum():
    """D12 = 1e-7 (after the channel scaling), where R^-1 makes the Hamiltonians' data 1e14 large: whichever
    route answers (the Riccati search, or the verified per-candidate bisection when the final controller fails
    its check), the optimum is eps * 2a (the Glover 1986 optimum 2a of the additive-robustness problem with
    the error scaled by eps) and the controller is verified."""
    a, eps = 1.0, 1e-7
    P = state_space([[a]], [[0.0, 1.0]], [[0.0], [-1.0]], [[0.0, eps], [-1.0, 0.0]])
    r = hinf_synthesis(P, 1, 1, "optimal", check=False)
    assert r.gamma_optimal == pytest.approx(2 * a * eps, rel=1e-3)
    assert r.closed_loop_norm <= r.gamma * (1 + 1e-4) and r.closed_loop_max_real_pole < 0


def _refuted_fixture():
    from pathlib import Path

    data = np.load(Path(__file__).parent / "data" / "hinf_refuted_ball_dscaled.npz")
    return state_space(data["A"], data["B"], data["C"], data["D"]), int(data["n_y"]), int(data["n_u"])


def test_optimum_refuted_by_its_controller_falls_back_to_verified_controllers(monkeypatch):
    """The ball's D-scaled plant of tests/data/hinf_refuted_make_fixture.py (30 states, D fits from 0.1 to 2e5
    rad/s) with the Hamiltonians unbalanced (as before their symplectic balancing): the Riccati tests misjudge X
    as indefinite at most levels and the search ended at gamma_opt 1337, while the controller designed there
    has closed-loop norm 1.32 (and SB10FD's at gamma 1.0 is verified at 0.935). A verified controller below
    the claimed optimum refutes it: the optimum is then the verified bisection's, and never above a verified
    controller's norm."""
    import maglev_cli.synthesis.hinf as hinf

    monkeypatch.setattr(hinf, "_BALANCE_HAMILTONIANS", False)
    P, n_y, n_u = _refuted_fixture()
    r = hinf_synthesis(P, n_y, n_u, "optimal", check=False)
    assert r.gamma_optimal < 1.0
    assert r.closed_loop_norm <= r.gamma * (1 + 1e-4) and r.closed_loop_max_real_pole < 0
    assert r.closed_loop_norm >= 0.5  # above the plant's frequency lower bound (0.578)
    assert any("refuted" in note for note in r.notes)


def test_balanced_hamiltonians_on_the_ball_dscaled_plant(monkeypatch):
    """The same plant with the symplectic balancing of the Hamiltonians switched on: D12 is 2e-11 against a unit B2, so
    ||H_X|| = 1e21 with eigenvalues at most 2e5; balanced (||H_X|| = 5e5) the Riccati conditions are monotone
    in gamma (X >= 0 at every level, rho(X Y) < gamma^2 from 0.71 up), the search ends at 0.7073 in 3 tests,
    and SB10FD in the matching state coordinates gives a verified controller there (it failed below 0.958
    in the plant's own), with no fallback."""
    import maglev_cli.synthesis.hinf as hinf
    from maglev_cli.synthesis.hinf import _lower_bound, _riccati_conditions, _scale_plant

    monkeypatch.setattr(hinf, "_BALANCE_HAMILTONIANS", True)  # (off by default, see hinf._BALANCE_HAMILTONIANS)
    P, n_y, n_u = _refuted_fixture()
    sc = _scale_plant(P, n_y, n_u)
    lower = _lower_bound(P, n_y, n_u)
    oks = [_riccati_conditions(sc.P, n_y, n_u, g, lower).ok for g in (0.70, 0.71, 0.8, 0.96, 1.0, 1.3, 10.0, 1e3)]
    assert oks == [False] + [True] * 7
    r = hinf_synthesis(P, n_y, n_u, "optimal", check=False)
    assert 0.70 < r.gamma_optimal < 0.71 and not r.notes
    assert r.closed_loop_norm <= r.gamma * (1 + 1e-4) and r.closed_loop_max_real_pole < 0
    assert r.closed_loop_norm >= 0.578  # the plant's frequency lower bound


def _bench_plant(order: int, seed: int):
    """The random generalized plants of bench/hinf_scaling.py (three w, two u, three z, two y)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "hinf_scaling.py"
    spec = importlib.util.spec_from_file_location("hinf_scaling_bench", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.random_plant(order, seed=seed)


def test_frequency_bound_is_a_lower_bound_and_the_existence_limit():
    """Issue 17: the frequency bound max_w sigma(U_perp* P11), sigma(P11 V_perp) holds for every stabilizing
    controller (checked against the achieved AB13DD norm of two controllers, at the optimum and at 3 x it), and
    where existence limits the optimum (bench plant of order 10, seed 3: the bound peaks at omega = 0) it is
    where the Riccati conditions change: infeasible (a Hamiltonian on the axis) 0.1 % below, feasible 0.1 %
    above. The search from it (used above 48 states, called directly here) then needs one Riccati test (15 on the
    order-160 bench plant before)."""
    from maglev_cli.synthesis.hinf import (_bounded_search, _frequency_lower_bound, _lower_bound, _riccati_conditions,
                                           _scale_plant)

    P, n_y, n_u = _bench_plant(10, 3)
    sc = _scale_plant(P, n_y, n_u)
    bound, _ = _frequency_lower_bound(sc.P, n_y, n_u, 1e-4)
    lower = _lower_bound(P, n_y, n_u)
    below = _riccati_conditions(sc.P, n_y, n_u, bound * 0.999, lower)
    assert not below.ok and below.kind == "axis", below.why
    assert _riccati_conditions(sc.P, n_y, n_u, bound * 1.001, lower).ok
    g, steps, _ = _bounded_search(sc.P, n_y, n_u, 1e-4, 60)
    assert steps == 1 and bound <= g <= bound * (1 + 1e-4)
    r = hinf_synthesis(P, n_y, n_u, "optimal")
    assert bound <= r.gamma_optimal <= bound * (1 + 1e-4)
    assert bound <= r.closed_loop_norm
    far = hinf_synthesis(P, n_y, n_u, 3 * r.gamma_optimal)
    assert bound <= hinf_norm(lower_lft(P, far.controller, n_y, n_u))[0]


def test_bench_plants_optimum_independent_of_the_search_path():
    """Both searches (above 48 states: frequency bound, sqrt(rho(X Y)) bounds, secant / inverse quadratic steps;
    up to it: the earlier secant) against a plain bisection of the same Riccati conditions to 1e-7 on bench plants
    of orders 10 and 40 (rho(X Y)-, existence- and indefiniteness-limited optima): within the tolerance 1e-4,
    never below the bisection's infeasible end."""
    from maglev_cli.synthesis.hinf import _bounded_search, _lower_bound, _riccati_conditions, _scale_plant, _secant_search

    for order, seed in ((10, 10), (10, 1), (10, 3), (40, 3)):
        P, n_y, n_u = _bench_plant(order, seed)
        sc = _scale_plant(P, n_y, n_u)
        lower = _lower_bound(P, n_y, n_u)
        lo, hi = 1.0, 1e4
        assert not _riccati_conditions(sc.P, n_y, n_u, lo, lower).ok and _riccati_conditions(sc.P, n_y, n_u, hi, lower).ok
        while hi / lo - 1 > 1e-7:
            mid = np.sqrt(lo * hi)
            lo, hi = (lo, mid) if _riccati_conditions(sc.P, n_y, n_u, mid, lower).ok else (mid, hi)
        for search in (_bounded_search, _secant_search):
            g, steps, _ = search(sc.P, n_y, n_u, 1e-4, 60)
            assert lo <= g <= hi * (1 + 1e-4), (search.__name__, order, seed, g, lo)
            assert steps <= 14, (search.__name__, order, seed, steps)


def _random_stable_60():
    rng = np.random.default_rng(7)
    n = 60
    poles = -10 ** rng.uniform(-2, 0, n // 2) + 1j * 10 ** rng.uniform(-1, 2, n // 2)
    A = np.zeros((n, n))
    for k, p in enumerate(poles):
        A[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[p.real, p.imag], [-p.imag, p.real]]
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return state_space(Q @ A @ Q.T, rng.standard_normal((n, 3)), rng.standard_normal((2, n)),
                       0.3 * rng.standard_normal((2, 3)))


def test_levelset_norm_agrees_with_ab13dd(monkeypatch):
    """The closed-loop norm above 48 states (the level-set iteration from a zoomed grid) against SLICOT AB13DD
    (tol 1e-10) to 1e-7 on a random stable 60-state system with D != 0; then with the grid's start forced 10 %
    low (the Hamiltonian iterations must recover it)."""
    import maglev_cli.synthesis.hinf as hinf

    G = _random_stable_60()
    reference = hinf_norm(G)[0]
    assert hinf._levelset_norm(G) == pytest.approx(reference, rel=1e-7)
    grid = hinf._grid_maximum
    monkeypatch.setattr(hinf, "_grid_maximum", lambda *a: (0.9 * grid(*a)[0], 0.0))
    assert hinf._levelset_norm(G) == pytest.approx(reference, rel=1e-7)


@pytest.mark.slow
def test_order_160_bench_design_norm_agrees_with_ab13dd():
    """The order-160 bench plant (one Riccati test, the level-set norm): its achieved norm against AB13DD to 1e-7,
    and gamma_opt at most 1e-4 above the frequency bound no controller beats."""
    from maglev_cli.synthesis.hinf import _frequency_lower_bound, _scale_plant

    P, n_y, n_u = _bench_plant(160, 160)
    r = hinf_synthesis(P, n_y, n_u, "optimal")
    assert r.bisection_steps == 1 and not r.notes
    assert r.closed_loop_norm == pytest.approx(hinf_norm(lower_lft(P, r.controller, n_y, n_u))[0], rel=1e-7)
    bound = _frequency_lower_bound(_scale_plant(P, n_y, n_u).P, n_y, n_u, 1e-4)[0]
    assert bound <= r.gamma_optimal <= bound * (1 + 1e-4)
