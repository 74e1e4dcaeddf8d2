"""Static vs dynamic D/G multipliers in the robust LMI synthesis (Theorem 2) on the spindle.

The problem: G0 of the spindle at 1200 rpm, weights (22)-(23), the uncertain
unbalance filter of eq. (27) with kappa = 0.01, constant delta
(``time_varying=False``). For each radius r, one run per multiplier class;
every run is re-checked by :func:`~maglev_cli.synthesis.lmi.check.robust_performance_check`
(grid over constant delta and mixed mu). Runs are sequential (one CPU-heavy
process at a time). Beside them: the frozen-delta lower bound (the largest
Riccati optimum over constant delta), below which no controller can go.

    .venv/bin/python bench/lmi_multipliers.py                     # zeta 1e-2, r 0.005 and 0.03
    .venv/bin/python bench/lmi_multipliers.py --r 0.03 --poles 60 250 --no-mu
"""

from __future__ import annotations

import argparse
import os
import time

import maglev_cli  # noqa: F401  (first: it pins BLAS to one thread before numpy loads)
import numpy as np

from maglev_cli.errors import MaglevError
from maglev_cli.model.plants import spindle
from maglev_cli.model.plants import unbalance
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.lmi.robust import robust_lmi_synthesis
from maglev_cli.synthesis.lmi.check import close_uncertainty
from maglev_cli.synthesis.lmi.dynamic import multiplier_response


def spindle_plant(r: float, zeta: float, kappa: float = 0.01):
    G = spindle.control_plant(spindle.build({}))
    W_p, W_u = unbalance.paper_weights()
    f = unbalance.disturbance_filter(1200 * 2 * np.pi / 60, r, zeta=zeta, kappa=kappa, time_varying=False)
    return unbalance.output_disturbance_plant(G, W_p, W_u, f), f


def frozen_lower_bound(P, n_p: int, n_points: int = 21) -> float:
    """max over constant delta of the Riccati optimum at that delta: no controller reaches a lower robust gamma."""
    return max(
        hinf_synthesis(close_uncertainty(P, n_p, d * np.eye(n_p)), 4, 4, gamma_tolerance=1e-5, check=False).gamma_optimal
        for d in np.linspace(-1.0, 1.0, n_points)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--r", type=float, nargs="+", default=[0.005, 0.03])
    ap.add_argument("--zeta", type=float, default=1e-2)
    ap.add_argument("--poles", type=float, nargs="*", default=None,
                    help="dynamic multiplier poles, rad/s (default: the filter's natural frequency)")
    ap.add_argument("--only", choices=["static", "dynamic"], default=None)
    ap.add_argument("--no-mu", action="store_true", help="grid check only (no mixed mu)")
    ap.add_argument("--n-grid", type=int, default=21)
    ap.add_argument("--time-limit", type=float, default=None, help="Clarabel time limit per solve, s")
    ap.add_argument("--verbose", action="store_true", help="solver logs")
    args = ap.parse_args()
    kinds = [args.only] if args.only else ["static", "dynamic"]
    print(f"load average at start: {os.getloadavg()}")
    rows, bounds = [], {}
    for r in args.r:
        P, f = spindle_plant(r, args.zeta)
        bounds[r] = frozen_lower_bound(P, f.n_p)
        print(f"r = {r}: frozen-delta lower bound max_delta gamma_opt(delta) = {bounds[r]:.5g} (Riccati, 21 points)")
        for kind in kinds:
            kw = {"multipliers": kind}
            if kind == "dynamic" and args.poles:
                kw["multiplier_poles"] = args.poles
            if args.time_limit or args.verbose:
                clarabel = {"verbose": True} if args.verbose else {}
                if args.time_limit:
                    clarabel.update(time_limit=args.time_limit, max_iter=1000)
                kw["solver_options"] = {"CLARABEL": clarabel}
            t0 = time.perf_counter()
            try:
                res = robust_lmi_synthesis(P, 4, 4, f.structure, time_varying=False, mu=not args.no_mu,
                                           n_grid=args.n_grid, **kw)
            except MaglevError as exc:
                print(f"r = {r}, {kind}: FAILED after {time.perf_counter() - t0:.0f} s: {exc}")
                rows.append((r, kind, None))
                continue
            c = res.check
            print(f"r = {r}, {kind}: gamma_opt {res.gamma_optimal:.5g}, gamma {res.gamma:.5g}, grid worst "
                  f"{c.worst_norm:.5g} (delta {c.worst_delta}), RP mu upper {c.mu_upper_peak:.4f} lower "
                  f"{c.mu_lower_peak:.4f}, K order {res.controller.nstates}, solves "
                  f"{', '.join(f'{t:.1f}' for t in res.solve_times_s)} s, total {res.time_s:.1f} s ({res.solver})")
            if kind == "dynamic":
                w = np.array([0.5, 1 - r, 1.0, 1 + r, 2.0]) * f.omega0
                Dw, _ = multiplier_response(res.multiplier, w)
                lam = [float(np.min(np.linalg.eigvalsh(Dw[:, :, i]))) for i in range(w.size)]
                print(f"    multiplier poles {res.multiplier['poles']}; min eig D(jw) at w/w0 = "
                      f"{np.round(w / f.omega0, 3).tolist()}: {[f'{x:.3g}' for x in lam]}")
            rows.append((r, kind, res))
    print()
    print(f"zeta = {args.zeta}, kappa = 0.01, constant delta")
    print(f"{'r':>7} {'multipliers':>11} {'gamma_opt':>10} {'gamma':>10} {'grid worst':>10} {'mu up':>7} "
          f"{'K order':>7} {'max solve s':>11} {'total s':>8} {'frozen LB':>9}")
    for r, kind, res in rows:
        if res is None:
            print(f"{r:7.4g} {kind:>11} {'failed':>10}")
            continue
        c = res.check
        print(f"{r:7.4g} {kind:>11} {res.gamma_optimal:10.5g} {res.gamma:10.5g} {c.worst_norm:10.5g} "
              f"{c.mu_upper_peak:7.4f} {res.controller.nstates:7d} {max(res.solve_times_s):11.1f} {res.time_s:8.1f} "
              f"{bounds[r]:9.5g}")
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
