"""Timing and gap of the complex mu bounds against the number of scalar blocks (issue 17, item 3).

Standalone: ``.venv/bin/python bench/mu_blocks.py [--blocks 4 16 64] [--freq 300] [--repeats 1] [--dkpy N]``;
also stage 7 of ``bench/run.py`` (``make bench``).

The matrices are the frequency response of one random stable system with n inputs
and n outputs (n = number of blocks; fixed seed, the generator of
:mod:`mu_mixed`), on 300 log-spaced frequencies, with n complex scalar blocks.
For each size it prints the wall time and the process CPU time of
``mu_bounds``, the peak upper and lower bounds, the relative gap at the peak
(``MuBoundsResult.peak_gap``) and the largest gap over the grid, and at the end
the log-log slope of time against the number of blocks (the last step and the
fit through all sizes).  ``--dkpy N`` also runs dkpy's ``SsvLmiBisection`` (one
cvxpy LMI per frequency, upper bound only) on N frequencies of each size and
prints its time per frequency and its largest relative difference to maglev's
upper bound, up to 16 blocks (dkpy is installed by ``make bench``; an error line when
it is missing).
python-control has no mu routine.

``--diagnose K`` tells at the K widest-gap frequencies of each size whether the gap
is the upper or the lower bound's: it recomputes the D-scaled bound independently
(up to 16 blocks the certified LMI of :mod:`maglev_cli.mu.lmi_bound`, cvxpy; above,
a long five-stage descent on the full eigendecomposition, since one 64x64 LMI takes
minutes) and the lower bound by a multi-start ascent of ``rho(M Q)`` over diagonal
unitary ``Q`` (scipy BFGS on the phases, ``--starts`` random starts; mu of complex
scalar blocks is the maximum of ``rho(M Q)``, Doyle 1982).  Measured (seed 17, 300
frequencies): at 16 blocks the LMI bound equals the upper bound to 2e-5 and 200
starts find no better lower bound at the six widest gaps (3 to 4.4 %); at 64 blocks
the long descent lowers the upper bound by 2.5e-4 and 1.6e-4 (relative) and 30 starts
find nothing above the lower bound at the two widest gaps (6.1, 5.7 %): the gap there is
that of the D-scaled bound itself (its top singular value is double at the optimum),
no better descent or power iteration closes it.  ``--diagnose`` also prints
:func:`tightness` at those frequencies: the multiplicity of ``sigma_max`` at the bound's
D and the eigenvalues of the optimality multiplier W, which must be rank one for the
D-scaled bound to equal mu.  Measured (``--blocks 4 16 64 --diagnose 2``): ``sigma_max``
is double at all six frequencies and W has rank two (eigenvalues 0.06/0.94 and
0.06/0.94 at 4 blocks, 0.31/0.69 and 0.30/0.70 at 16, 0.43/0.57 and 0.38/0.62 at 64):
there mu is strictly below the D-scaled bound.  At 4 blocks mu itself is computed
by brute force (:func:`brute_force_mu`: the maximum of ``rho(M Q)`` over three phases on a 72^3 grid, polished):
it equals maglev's lower bound to 1e-9 at both frequencies, so the whole gap (0.57 and
0.49 %) is the D-scaled bound's.

Timings on this shared 2-core machine vary with the load of other processes:
compare the numbers of one run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import maglev_cli  # noqa: E402,F401  (first: it pins BLAS to one thread before numpy loads)

import numpy as np  # noqa: E402

from maglev_cli.mu.bounds import mu_bounds  # noqa: E402
from maglev_cli.uncertainty import Block, BlockStructure  # noqa: E402
from mu_mixed import random_stable_response  # noqa: E402

SEED = 17
OMEGA = (1e-2, 1e4)


def problem(n_blocks: int, n_freq: int, seed: int = SEED):
    """(omega, M (n, n, F), structure of n complex scalar blocks) for one size."""
    omega = np.logspace(np.log10(OMEGA[0]), np.log10(OMEGA[1]), n_freq)
    M = random_stable_response(omega, n_io=n_blocks, seed=seed + n_blocks)
    st = BlockStructure.of([Block(f"c{i}", "complex_scalar") for i in range(n_blocks)])
    return omega, M, st


def time_bounds(M, st, omega, repeats: int):
    """Best wall and process-CPU time of ``mu_bounds`` over ``repeats`` runs, and the last result."""
    walls, cpus = [], []
    res = None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        res = mu_bounds(M, st, omega=omega)
        cpus.append(time.process_time() - c0)
        walls.append(time.perf_counter() - w0)
    return min(walls), min(cpus), res


def slope(sizes, times) -> tuple[float, float]:
    """Log-log slope of time against size: (last step, least-squares fit through all sizes)."""
    ls, lt = np.log(np.asarray(sizes, float)), np.log(np.asarray(times, float))
    last = float((lt[-1] - lt[-2]) / (ls[-1] - ls[-2])) if len(sizes) > 1 else float("nan")
    fit = float(np.polyfit(ls, lt, 1)[0]) if len(sizes) > 1 else float("nan")
    return last, fit


def dkpy_compare(M, res, n: int, timeout_s: float):
    """dkpy's SsvLmiBisection on n frequencies: (seconds per frequency, max relative difference) or an error text."""
    from dkpy_problem import run_dkpy_ssv

    F = M.shape[2]
    sub = np.unique(np.linspace(0, F - 1, n).astype(int))
    r = run_dkpy_ssv(M[:, :, sub], n_jobs=1, timeout_s=timeout_s)
    if r.get("mu") is None:
        return (str(r.get("error", "no result")).strip().splitlines() or ["no result"])[-1]
    rel = np.abs(r["mu"] - res.upper[sub]) / res.upper[sub]
    return r["time_s"] / sub.size, float(np.nanmax(rel)), float(np.nanmin((r["mu"] - res.upper[sub]) / res.upper[sub]))


def _rho_ascent(A: np.ndarray, starts: int, seed: int = 0) -> float:
    """Largest rho(A Q) over diagonal unitary Q found by BFGS on the phases from random starts."""
    from scipy.optimize import minimize

    def neg(th):
        q = np.exp(1j * th)
        lam, V = np.linalg.eig(A * q[None, :])
        k = int(np.argmax(np.abs(lam)))
        y = np.linalg.inv(V)[k, :]  # left eigenvector row, y^H normalization: y @ V[:, k] = 1
        x = V[:, k]
        dlam = (y @ A) * (1j * q * x)  # d lambda / d theta_j
        return -abs(lam[k]), -np.real(np.conj(lam[k]) * dlam) / max(abs(lam[k]), 1e-300)

    rng = np.random.default_rng(seed)
    best = 0.0
    for _ in range(starts):
        r = minimize(neg, rng.uniform(0, 2 * np.pi, A.shape[1]), jac=True, method="BFGS", options={"maxiter": 1000})
        best = max(best, -float(r.fun))
    return best


def tightness(A: np.ndarray, rtol: float = 1e-3) -> tuple[int, np.ndarray, float]:
    """Whether the D-scaled bound ``sigma_max(A)`` can equal mu, A = D M D^-1 at the bound's D (scalar blocks).

    For complex scalar blocks mu(A) = sigma_max(A) exactly when some unit v in the top
    right singular subspace has ``|(A v)_i| = sigma_max |v_i|`` for every i (then
    ``Q = diag((A v)_i / (sigma v_i))^-1`` gives ``rho(Q A) = sigma_max``; Doyle 1982,
    Packard and Doyle 1993, sec. 6).  With the r top singular pairs ``U_r, V_r`` and
    ``Phi_i = U_r[i]^H U_r[i] - V_r[i]^H V_r[i]`` (r x r) that is a rank-one
    ``W = c c^H`` with ``tr W = 1`` and ``tr(W Phi_i) = 0`` for all i.  At the optimal D
    such a W exists of some rank (the optimality condition); this returns the
    least-squares one (unique when the ``Phi_i`` span the Hermitian r x r matrices): r = 1,
    or eigenvalues of W near (0, ..., 0, 1), allow equality; W of rank above one (its
    second largest eigenvalue away from 0) means the bound at this D is above mu, and, D being
    optimal to the residual returned, that the D-scaled bound itself is not tight.

    Parameters
    ----------
    A : ndarray, complex, shape (n, n)
        The D-scaled matrix at the bound's D.
    rtol : float
        Singular values within this relative distance of the largest count as multiple.

    Returns
    -------
    r : int
        Multiplicity of sigma_max.
    w_eig : ndarray, shape (r,)
        Eigenvalues of W (ascending).
    residual : float
        ``max_i |tr(W Phi_i)|`` (0 at an exactly optimal D).
    """
    U, s, Vh = np.linalg.svd(A)
    r = int(np.sum(s >= (1.0 - rtol) * s[0]))
    if r == 1:
        return 1, np.ones(1), 0.0
    Ur, Vr = U[:, :r], Vh[:r, :].conj().T
    Phi = np.einsum("ia,ib->iab", Ur.conj(), Ur) - np.einsum("ia,ib->iab", Vr.conj(), Vr)
    basis = []  # a real basis of the Hermitian r x r matrices
    for a in range(r):
        for b in range(a, r):
            E = np.zeros((r, r), complex)
            E[a, b] = E[b, a] = 1.0
            basis.append(E)
            if a != b:
                E = np.zeros((r, r), complex)
                E[a, b], E[b, a] = 1j, -1j
                basis.append(E)
    C = np.array([[np.trace(E @ P).real for E in basis] for P in Phi])
    tr = np.array([np.trace(E).real for E in basis])
    m = len(basis)
    # min |C w|^2 subject to tr . w = 1 (KKT system)
    K = np.block([[C.T @ C, tr[:, None]], [tr[None, :], np.zeros((1, 1))]])
    w = np.linalg.lstsq(K, np.r_[np.zeros(m), 1.0], rcond=None)[0][:m]
    W = sum(wi * E for wi, E in zip(w, basis))
    return r, np.linalg.eigvalsh(W), float(np.abs(C @ w).max())


def brute_force_mu(A: np.ndarray, grid: int = 72, polish: int = 20) -> float:
    """mu of A for complex scalar blocks by brute force: the maximum of rho(A Q) over diagonal unitary Q.

    mu = max_Q rho(A Q) (Doyle 1982); one phase is free (rho is unchanged by a common
    phase), so the search is over n - 1 phases on a ``grid``^(n-1) grid, and the
    ``polish`` best grid points are refined by Nelder-Mead.  For a few blocks only
    (n <= 4: 373 248 eigenvalue problems at the default grid).

    Parameters
    ----------
    A : ndarray, complex, shape (n, n)
        The matrix, n scalar blocks.
    grid : int
        Points per phase.
    polish : int
        Grid points refined by a local search.

    Returns
    -------
    float
        The largest ``rho(A Q)`` found.
    """
    from scipy.optimize import minimize

    n = A.shape[0]
    g = np.linspace(0.0, 2 * np.pi, grid, endpoint=False)
    th = np.stack([m.ravel() for m in np.meshgrid(*([g] * (n - 1)), indexing="ij")] + [np.zeros(grid ** (n - 1))],
                  axis=1)
    rho = np.abs(np.linalg.eigvals(A[None] * np.exp(1j * th)[:, None, :])).max(axis=1)

    def neg(t):
        return -np.abs(np.linalg.eigvals(A * np.exp(1j * np.r_[t, 0.0])[None, :])).max()

    best = float(rho.max())
    for i in np.argsort(rho)[::-1][:polish]:
        r = minimize(neg, th[i, :-1], method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 4000})
        best = max(best, -float(r.fun))
    return best


def diagnose(M, st, res, k: int, starts: int) -> list[dict]:
    """At the k widest-gap frequencies: an independent D-scaled bound and a multi-start lower bound."""
    from maglev_cli.mu.common import TEMPERATURES, Layout
    from maglev_cli.mu.descent import bfgs_stages
    from maglev_cli.mu.lmi_bound import lmi_mixed_upper
    from maglev_cli.mu.upper import _complex_objective_gram, _osborne

    n = M.shape[0]
    rows = []
    for f in np.argsort(res.gap)[::-1][:k]:
        w0 = time.perf_counter()
        if n <= 16:
            ref, how = lmi_mixed_upper(M[:, :, f], st, lo=float(res.lower[f]), hi=float(res.upper[f]) * 1.001,
                                       rtol=1e-5), "LMI"
        else:
            lay = Layout(st)
            Mf = np.ascontiguousarray(M[:, :, f][None])
            free = np.ones(lay.nb, bool)
            free[-1] = False
            x, best = bfgs_stages(lambda idx, q, t: _complex_objective_gram(Mf[idx], lay, q, t), _osborne(Mf, lay),
                                  free, 1e-10, 1000, 2.0, temperatures=TEMPERATURES + (1e-6,))
            ref, how = float(np.sqrt(np.exp(best[0]))), "long descent"
            d = np.exp(x[0])
        if n <= 16:
            d = res.d_scales[:, f]
        # tightness of the D-scaled bound at the better of the two D's (scalar blocks: d per row)
        r, w_eig, resid = tightness(d[:, None] * M[:, :, f] / d[None, :])
        lo = _rho_ascent(M[:, :, f], starts)
        row = {"f": int(f), "upper": float(res.upper[f]), "lower": float(res.lower[f]), "ref_upper": ref,
               "ref_lower": lo, "how": how, "multiplicity": r, "w_eig": w_eig.tolist(), "w_residual": resid}
        print(f"         f={f:3d} gap {100 * res.gap[f]:5.2f}%: upper {res.upper[f]:.6g}, {how} {ref:.6g} "
              f"({(ref - res.upper[f]) / res.upper[f]:+.1e}); lower {res.lower[f]:.6g}, best of {starts} rho(MQ) "
              f"ascents {lo:.6g} ({(lo - res.lower[f]) / res.lower[f]:+.1e}) [{time.perf_counter() - w0:.0f} s]",
              flush=True)
        if n <= 4:
            exact = brute_force_mu(M[:, :, f])
            row["brute_force_mu"] = exact
            print(f"           brute-force mu {exact:.8g}: lower bound {(res.lower[f] - exact) / exact:+.1e} from it, "
                  f"the D-scaled bound {(res.upper[f] - exact) / exact:+.1e}", flush=True)
        verdict = ("simple: the D-scaled bound equals mu" if r == 1 else
                   "rank one: equality possible" if w_eig[-2] < 1e-2 else "rank above one: the D-scaled bound exceeds mu")
        print(f"           sigma_max {r}-fold at that D; tightness multiplier W eigenvalues "
              f"{np.array2string(w_eig, precision=3)} (residual {resid:.1e}): {verdict}", flush=True)
        rows.append(row)
    return rows


def run(blocks=(4, 16, 64), n_freq: int = 300, repeats: int = 1, dkpy: int = 0, timeout_s: float = 240.0,
        dkpy_max_blocks: int = 16, diagnose_k: int = 0, starts: int = 30) -> dict:
    """Measure every size; print one line each and the slopes; return the numbers.

    dkpy runs only up to ``dkpy_max_blocks`` blocks: one cvxpy LMI bisection of a 64x64
    problem takes minutes on this machine (maglev's own LMI bound, mu/lmi_bound.py, did
    not finish two frequencies in 10 minutes).
    """
    print(f"  {'blocks':>6s} {'wall [s]':>9s} {'cpu [s]':>8s} {'peak upper':>11s} {'peak lower':>11s} "
          f"{'peak gap':>9s} {'max gap':>8s}", flush=True)
    out = {"n_freq": n_freq, "sizes": []}
    for n in blocks:
        omega, M, st = problem(n, n_freq)
        wall, cpu, res = time_bounds(M, st, omega, repeats)
        row = {"blocks": n, "wall_s": wall, "cpu_s": cpu, "peak_upper": res.peak_upper, "peak_lower": res.peak_lower,
               "peak_gap": res.peak_gap, "max_gap": float(res.gap.max())}
        print(f"  {n:6d} {wall:9.3f} {cpu:8.3f} {res.peak_upper:11.5f} {res.peak_lower:11.5f} "
              f"{100 * res.peak_gap:8.2f}% {100 * res.gap.max():7.2f}%", flush=True)
        if dkpy and n <= dkpy_max_blocks:
            r = dkpy_compare(M, res, dkpy, timeout_s)
            if isinstance(r, str):
                print(f"         dkpy SsvLmiBisection: {r}")
                row["dkpy_error"] = r
            else:
                print(f"         dkpy SsvLmiBisection (upper only) on {dkpy} frequencies: {1e3 * r[0]:.1f} ms/frequency "
                      f"({r[0] * n_freq:.1f} s for {n_freq}); relative difference to maglev's upper bound "
                      f"max {r[1]:.1e}, most negative {r[2]:.1e}", flush=True)
                row.update(dkpy_s_per_freq=r[0], dkpy_max_rel_diff=r[1])
        if diagnose_k:
            row["diagnose"] = diagnose(M, st, res, diagnose_k, starts)
        out["sizes"].append(row)
    if len(blocks) > 1:
        walls = [r["wall_s"] for r in out["sizes"]]
        last, fit = slope(blocks, walls)
        print(f"  log-log slope of wall time vs blocks: last step {last:.2f}, fit {fit:.2f}")
        out.update(slope_last=last, slope_fit=fit)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, nargs="+", default=[4, 16, 64], help="numbers of scalar blocks")
    ap.add_argument("--freq", type=int, default=300, help="number of frequencies")
    ap.add_argument("--repeats", type=int, default=1, help="timed runs per size (best is reported)")
    ap.add_argument("--dkpy", type=int, default=0, help="also run dkpy's LMI bound on this many frequencies")
    ap.add_argument("--profile", type=int, default=None, help="cProfile mu_bounds for this number of blocks")
    ap.add_argument("--diagnose", type=int, default=0,
                    help="at this many widest-gap frequencies: independent upper bound and multi-start lower bound")
    ap.add_argument("--starts", type=int, default=30, help="random starts of the rho(M Q) ascent of --diagnose")
    args = ap.parse_args(argv)
    if args.profile:
        import cProfile
        import pstats

        omega, M, st = problem(args.profile, args.freq)
        prof = cProfile.Profile()
        prof.runcall(mu_bounds, M, st, omega=omega)
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)
        return 0
    run(tuple(args.blocks), args.freq, args.repeats, args.dkpy, diagnose_k=args.diagnose, starts=args.starts)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
