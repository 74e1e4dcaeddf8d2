"""One D-K iteration against plant order (issue 17): time, log-log slope, where the time goes.

The generalized plant of order n (10, 40, 160 by default) is a SISO chain of
lightly damped modes (zeta = 0.02, 0.5 to 200 rad/s, alternating residues)
with multiplicative input uncertainty ``W_I = 0.2 (s/10 + 1) / (s/200 + 1)``
(one complex scalar block) and the mixed-sensitivity performance channels
``[W_p S; W_u K S]``, ``W_p = (s/2 + 0.5) / (s + 5e-4)``, ``W_u = 0.1``
(one full 1x2 performance block): n - 2 plant states and one state per weight.

Each order runs ``dk_iteration`` with two K steps (K step, mu analysis on the
spec-like grid of 60 points per decade from 1e-3 to 1e4 rad/s with peak
refinement, D fit, K step, mu analysis) under cProfile, and prints per order
the wall and process CPU time per iteration, the log-log slope of the CPU time
against the previous order, and the cumulative time in the frequency responses
(``systems.response_at``), the H-infinity K steps (``hinf_synthesis``), the mu
bounds (``mu_bounds``) and the D fits (``fit_dscalings``); those overlap where
one calls another (the D fit evaluates responses), so they need not add up.

Run: ``.venv/bin/python bench/dk_scaling.py [--orders 10 40 160]`` (also from
``bench/run.py``). Targets: under 10 s per iteration at order 160, slope below
2.3 from 40 to 160.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import maglev_cli  # noqa: E402,F401  (sets single-threaded BLAS before numpy loads)
import numpy as np  # noqa: E402

# Functions whose cumulative time is reported: (label, function name, file fragment).
CATEGORIES = (
    ("freq. responses", "response_at", "systems.py"),
    ("H-inf K steps", "hinf_synthesis", "hinf.py"),
    ("mu bounds", "mu_bounds", "mu/"),
    ("D fits", "fit_dscalings", "dscale.py"),
)


def modal_chain_plant(order: int):
    """The generalized plant of the module docstring with ``order`` states, as a ``GeneralizedPlant``.

    Parameters
    ----------
    order : int
        Total number of states (at least 4: two weights and one mode).

    Returns
    -------
    maglev_cli.model.interconnect.GeneralizedPlant
        Inputs ``[p; d; u]``, outputs ``[q; e_p; e_u; y]``; blocks ``unc`` (complex scalar) and ``perf``
        (complex full, 1 x 2, the performance block).
    """
    import scipy.linalg

    from maglev_cli.model.interconnect import GeneralizedPlant
    from maglev_cli.systems import state_space
    from maglev_cli.uncertainty import Block, BlockStructure

    n_g = order - 2
    if n_g < 1:
        raise ValueError("order must be at least 3")
    blocks, bg, cg = [], [], []
    n_modes = n_g // 2
    for k, w in enumerate(np.logspace(np.log10(0.5), np.log10(200.0), max(n_modes, 1))[:n_modes]):
        z = 0.02
        blocks.append(np.array([[0.0, 1.0], [-w * w, -2 * z * w]]))
        bg.append([0.0, w * w])
        cg.append([(-1) ** k / (1 + k) ** 0.5, 0.0])
    if n_g % 2:
        blocks.append(np.array([[-1.0]]))
        bg.append([1.0])
        cg.append([1.0])
    Ag = scipy.linalg.block_diag(*blocks)
    Bg = np.concatenate(bg)[:, None]
    Cg = np.concatenate(cg)[None, :]
    # W_I = 0.2 (s/10 + 1) / (s/200 + 1) = 4 + (-3.8 * 200) / (s + 200)
    aI, bI, cI, dI = -200.0, 1.0, 0.2 * (1 - 200.0 / 10.0) * 200.0, 0.2 * 200.0 / 10.0
    # W_p = (s/M + wB) / (s + wB A), M = 2, wB = 0.5, A = 1e-3:  1/M + (wB - wB A / M) / (s + wB A)
    M, wB, Aw = 2.0, 0.5, 1e-3
    ap, bp, cp, dp = -wB * Aw, 1.0, wB - wB * Aw / M, 1.0 / M
    wu = 0.1
    n = n_g + 2
    A = np.zeros((n, n))
    A[:n_g, :n_g] = Ag
    A[n_g, n_g] = aI
    A[n_g + 1, n_g + 1] = ap
    A[n_g + 1, :n_g] = bp * Cg[0]  # W_p driven by y = Cg x + d
    B = np.zeros((n, 3))  # columns p, d, u
    B[:n_g, 0] = Bg[:, 0]
    B[:n_g, 2] = Bg[:, 0]
    B[n_g, 2] = bI
    B[n_g + 1, 1] = bp
    C = np.zeros((4, n))  # rows q, e_p, e_u, y
    C[0, n_g] = cI
    C[1, :n_g] = dp * Cg[0]
    C[1, n_g + 1] = cp
    C[3, :n_g] = Cg[0]
    D = np.array([[0.0, 0.0, dI], [0.0, dp, 0.0], [0.0, 0.0, wu], [0.0, 1.0, 0.0]])
    structure = BlockStructure.of([Block("unc", "complex_scalar"), Block("perf", "complex_full", n_w=1, n_z=2)])
    return GeneralizedPlant(state_space(A, B, C, D), n_w=2, n_u=1, n_z=3, n_y=1,
                            input_names=("p", "d", "u"), output_names=("q", "e_p", "e_u", "y"),
                            structure=structure, performance_blocks=(1,))


def run_order(order: int, k_steps: int = 2) -> dict:
    """One D-K run (``k_steps`` K steps) at ``order`` under cProfile.

    Parameters
    ----------
    order : int
        Plant order.
    k_steps : int
        K steps (``max_iterations``); the time per iteration is the total over this.

    Returns
    -------
    dict
        ``order``, ``wall_s`` and ``cpu_s`` per iteration, ``mu`` (best peak), ``categories`` (label ->
        cumulative CPU seconds per iteration), ``k_steps`` done.
    """
    from maglev_cli.spec.designs import DKIterationDesign
    from maglev_cli.synthesis.musyn.dk import dk_iteration
    from maglev_cli.verification.robustness import verify_controller

    gp = modal_chain_plant(order)
    design = DKIterationDesign(method="dk_iteration", max_iterations=k_steps, d_order=1)

    def verify(K):
        return verify_controller(gp, K, "full", omega_min=1e-3, omega_max=1e4, points_per_decade=60)

    prof = cProfile.Profile(time.process_time)
    w0, c0 = time.perf_counter(), time.process_time()
    prof.enable()
    its, best, _ = dk_iteration(gp, design, verify)
    prof.disable()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    stats = pstats.Stats(prof).stats
    cats = {}
    for label, name, where in CATEGORIES:
        cats[label] = sum(v[3] for (fn, _, fname), v in stats.items() if fname == name and where in fn)
    k = max(len(its), 1)
    return {"order": order, "k_steps": len(its), "wall_s": wall / k, "cpu_s": cpu / k,
            "mu": float(its[best].mu_peak) if its else math.nan,
            "n_freq": int(its[best].verification.omega.size) if its else 0,
            "categories": {c: t / k for c, t in cats.items()}}


def print_table(rows: list[dict]) -> None:
    """Order, time per iteration, slope and the categories, one line per order.

    Parameters
    ----------
    rows : list of dict
        From :func:`run_order`.
    """
    labels = [c[0] for c in CATEGORIES]
    print(f"  {'order':>5}  {'wall s':>7}  {'cpu s':>7}  {'slope':>5}  {'freqs':>5}  {'mu':>7}  "
          + "  ".join(f"{lab:>15}" for lab in labels))
    prev = None
    for r in rows:
        slope = (math.log(r["cpu_s"] / prev["cpu_s"]) / math.log(r["order"] / prev["order"])) if prev else math.nan
        cells = "  ".join(f"{r['categories'][lab]:7.2f} ({100 * r['categories'][lab] / r['cpu_s']:3.0f}%)"
                          for lab in labels)
        print(f"  {r['order']:5d}  {r['wall_s']:7.2f}  {r['cpu_s']:7.2f}  "
              f"{'-' if prev is None else f'{slope:.2f}':>5}  {r['n_freq']:5d}  {r['mu']:7.4f}  {cells}", flush=True)
        prev = r
    print("  (times per iteration: a K step, its mu analysis and a D fit; slope of the CPU time against the "
          "previous order; categories are cumulative CPU time and overlap where one calls another)")


def main(argv=None) -> int:
    """Command line: ``--orders``, ``--k-steps``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv``).

    Returns
    -------
    int
        Exit status (0).
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--orders", type=int, nargs="+", default=[10, 40, 160])
    ap.add_argument("--k-steps", type=int, default=2)
    args = ap.parse_args(argv)
    rows = []
    for order in args.orders:
        rows.append(run_order(order, args.k_steps))
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
