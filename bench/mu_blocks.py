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


def run(blocks=(4, 16, 64), n_freq: int = 300, repeats: int = 1, dkpy: int = 0, timeout_s: float = 240.0,
        dkpy_max_blocks: int = 16) -> dict:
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
    args = ap.parse_args(argv)
    if args.profile:
        import cProfile
        import pstats

        omega, M, st = problem(args.profile, args.freq)
        prof = cProfile.Profile()
        prof.runcall(mu_bounds, M, st, omega=omega)
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)
        return 0
    run(tuple(args.blocks), args.freq, args.repeats, args.dkpy)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
