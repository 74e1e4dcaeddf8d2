"""Optimal-gamma H-infinity synthesis against plant order, side by side with a plain SB10AD bisection (issue 16/17).

Problems: the beam's generalized plant (specs/beam.yaml) and random
generalized plants of order 10, 40, 160 (fixed seeds): lightly to well damped
modes from 0.1 to 100 rad/s with two unstable ones, rotated by a random
orthogonal matrix; three exogenous inputs, two controls, three errors, two
measurements, ``D12 = [0; I]``, ``D21 = [0 I]``.

Per problem, in one run: ``maglev_cli.synthesis.hinf.hinf_synthesis`` (gamma
"optimal": the Riccati-condition search to 1e-4, the assumption checks, the
controller at 1.01 x gamma_opt and its norm check: AB13DD up to 48 states, the
level-set iteration above) and SLICOT SB10AD
(job 1, its own bisection judged by the closed loop's poles) started at the
decade above the optimum (10^ceil(log10 gamma_opt), generous to it: a user
without that knowledge starts higher and pays more steps) with the same
relative resolution (gtol = 1e-4 gamma_opt). Times are process CPU seconds
(best of ``--repeats``) and wall seconds of that run; the machine is shared, so
the CPU times are the comparable ones. Target: ours no slower than SB10AD at
every size, under 3 s at order 160.

Column ``bound``: the frequency lower bound that no controller beats
(``hinf._frequency_lower_bound``: the parts of z and w out of the controller's
reach); an SB10AD optimum below it is marked ``<bound``: on the order-160 plant
SB10AD reports 263.5 while every controller has norm >= 330.749 (its own
controller there achieves 361.1, AB13DD), ours 330.766.

Run: ``.venv/bin/python bench/hinf_scaling.py`` (also from ``bench/run.py``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import maglev_cli  # noqa: E402,F401  (sets single-threaded BLAS before numpy loads)
import numpy as np  # noqa: E402


def random_plant(order: int, seed: int = 0, unstable: int = 2):
    """A random regular generalized plant (see the module docstring).

    Parameters
    ----------
    order : int
        Number of states.
    seed : int
        Seed of numpy's default generator.
    unstable : int
        Number of unstable poles (a complex pair counts as one).

    Returns
    -------
    P : control.StateSpace
        Inputs ``[w (3); u (2)]``, outputs ``[z (3); y (2)]``.
    n_y, n_u : int
        2 and 2.
    """
    import scipy.linalg

    from maglev_cli.systems import state_space

    rng = np.random.default_rng(seed)
    blocks, k, n_unstable = [], 0, 0
    while k < order:
        w = 10 ** rng.uniform(-1, 2)
        if order - k >= 2 and rng.random() < 0.7:
            z = 10 ** rng.uniform(-2, -0.3)
            re = -z * w
            if n_unstable < unstable:
                re, n_unstable = -re, n_unstable + 1
            wd = w * math.sqrt(1 - z * z)
            blocks.append(np.array([[re, wd], [-wd, re]]))
            k += 2
        else:
            blocks.append(np.array([[-w if n_unstable >= unstable else w]]))
            n_unstable += n_unstable < unstable
            k += 1
    Q, _ = np.linalg.qr(rng.standard_normal((order, order)))
    A = Q @ scipy.linalg.block_diag(*blocks) @ Q.T
    n_w, n_u, n_z, n_y = 3, 2, 3, 2
    B = np.hstack([rng.standard_normal((order, n_w)), rng.standard_normal((order, n_u))])
    C = np.vstack([rng.standard_normal((n_z, order)), rng.standard_normal((n_y, order))])
    D = np.block([[np.zeros((n_z, n_w)), np.vstack([np.zeros((n_z - n_u, n_u)), np.eye(n_u)])],
                  [np.hstack([np.zeros((n_y, n_w - n_y)), np.eye(n_y)]), np.zeros((n_y, n_u))]])
    return state_space(A, B, C, D), n_y, n_u


def _timed(fn, repeats: int):
    best_cpu, wall, out = math.inf, math.nan, None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu = time.process_time() - c0
        if cpu < best_cpu:
            best_cpu, wall = cpu, time.perf_counter() - w0
    return out, best_cpu, wall


def compare(name: str, P, n_y: int, n_u: int, repeats: int) -> dict:
    """Ours and SB10AD on one problem.

    Parameters
    ----------
    name : str
        Row label.
    P : control.StateSpace
        Generalized plant.
    n_y, n_u : int
        Measurements and controls.
    repeats : int
        Runs of each; the best CPU time is kept.

    Returns
    -------
    dict
        ``name``, ``order``, ``ours`` / ``sb10ad`` (gamma, cpu_s, wall_s), ``steps``, ``norm`` (our achieved
        closed-loop norm), ``level`` (our design level), ``bound`` (the frequency lower bound).
    """
    from maglev_cli.synthesis.hinf import _frequency_lower_bound, _scale_plant, hinf_synthesis, sb10ad_optimal_gamma

    bound = _frequency_lower_bound(_scale_plant(P, n_y, n_u).P, n_y, n_u, 1e-4)[0]
    r, cpu, wall = _timed(lambda: hinf_synthesis(P, n_y, n_u, "optimal"), repeats)
    start = 10.0 ** math.ceil(math.log10(r.gamma_optimal))
    g, cpu2, wall2 = _timed(
        lambda: sb10ad_optimal_gamma(P, n_y, n_u, gamma_max=start, tol=1e-4 * r.gamma_optimal), repeats)
    return {"name": name, "order": int(P.nstates), "steps": r.bisection_steps, "norm": r.closed_loop_norm,
            "bound": bound,
            "level": r.gamma, "ours": {"gamma": r.gamma_optimal, "cpu_s": cpu, "wall_s": wall},
            "sb10ad": {"gamma": g, "cpu_s": cpu2, "wall_s": wall2}}


def print_table(rows: list[dict]) -> None:
    """One line per problem, with the log-log slope of our CPU time between the random plants.

    Parameters
    ----------
    rows : list of dict
        From :func:`compare`.
    """
    print(f"  {'problem':>10}  {'order':>5}  {'bound':>10}  {'gamma_opt ours':>14}  {'SB10AD':>12}  {'rel diff':>9}  "
          f"{'steps':>5}  "
          f"{'achieved norm / level':>21}  {'ours cpu s':>10}  {'SB10AD cpu s':>12}  {'ours/SB10AD':>11}  "
          f"{'wall s ours/SB10AD':>18}  {'slope':>5}")
    prev = None
    for r in rows:
        o, s = r["ours"], r["sb10ad"]
        slope = "-"
        if prev is not None and r["name"].startswith("random") and prev["name"].startswith("random"):
            slope = f"{math.log(o['cpu_s'] / prev['ours']['cpu_s']) / math.log(r['order'] / prev['order']):.2f}"
        flag = "<bound" if s["gamma"] < r["bound"] * (1 - 1e-6) else ""
        print(f"  {r['name']:>10}  {r['order']:5d}  {r['bound']:10.6g}  {o['gamma']:14.7g}  {s['gamma']:12.7g}{flag:>6}  "
              f"{o['gamma'] / s['gamma'] - 1:9.1e}  {r['steps']:5d}  {r['norm'] / r['level']:21.6f}  "
              f"{o['cpu_s']:10.3f}  {s['cpu_s']:12.3f}  {o['cpu_s'] / s['cpu_s']:11.2f}  "
              f"{o['wall_s']:8.2f} / {s['wall_s']:7.2f}  {slope:>5}", flush=True)
        prev = r
    print("  (ours: Riccati-condition search (from the frequency bound above 48 states) + assumption checks + controller "
          "at 1.01 gamma_opt + one norm check (level-set iteration above 48 states, AB13DD up to it); SB10AD: job 1 from the decade above the optimum, gtol 1e-4 gamma_opt; <bound: below the "
          "lower bound no controller beats; CPU = process time, best of repeats)")


def main(argv=None) -> int:
    """Command line: ``--orders``, ``--repeats``, ``--no-beam``.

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
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-beam", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    if not args.no_beam:
        from maglev_cli.model.build import build_generalized_plant, build_plant
        from maglev_cli.spec import load_spec

        spec, _ = load_spec(str(Path(__file__).resolve().parents[1] / "specs" / "beam.yaml"))
        gp = build_generalized_plant(spec, build_plant(spec))
        rows.append(compare("beam", gp.system, gp.n_y, gp.n_u, args.repeats))
    for order in args.orders:
        P, n_y, n_u = random_plant(order, seed=order)
        rows.append(compare(f"random {order}", P, n_y, n_u, args.repeats if order <= 40 else 1))
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
