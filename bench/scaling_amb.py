"""Automatic channel scaling on specs/amb_axis.yaml (issue 15 item 3) against the best hand scaling.

Prints, for the spec's H-infinity problem (SI units: metres against amperes):

- gamma of the problem as written (``scale_channels: none``),
- gamma with ``scale_channels: auto`` (maglev_cli/synthesis/scaling.py) and its d,
- the best hand scaling: constant block d found independently (Powell's method, not Nelder-Mead,
  from the identity, not from the minimax start), each point a bisection on the scaled plant,
- the ratio (target: auto within 10 % of the hand-scaled optimum), with wall and process CPU times.

Run: ``.venv/bin/python bench/scaling_amb.py`` (about a minute on an idle 2-core machine).
"""

from __future__ import annotations

import time

import maglev_cli  # noqa: F401  (first: it pins BLAS to one thread before numpy loads)
import numpy as np
from scipy.optimize import minimize

from maglev_cli.errors import MaglevError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.spec import load_spec
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.scaling import constant_scaled, hinf_channel_scaling


def main() -> None:
    """Run the comparison and print it."""
    spec, _ = load_spec("specs/amb_axis.yaml")
    gp = build_generalized_plant(spec, build_plant(spec), "hinf")
    st = gp.structure

    def k_step(P, gamma="optimal", margin=0.01, tol=1e-4, check=False):
        return hinf_synthesis(P, gp.n_y, gp.n_u, gamma, gamma_margin=margin, gamma_tolerance=tol, check=check)

    def gamma_of(P, tol=2e-2):  # 2 %: as pipeline/methods.py; the hand reference below at 1 %
        return k_step(P, margin=0.0, tol=tol).gamma_optimal

    t0, c0 = time.perf_counter(), time.process_time()
    h = k_step(gp.system, check=True)
    out, attrs, msgs = hinf_channel_scaling(gp.system, st, gp.n_y, gp.n_u, h, "auto", k_step=k_step,
                                            gamma_of=gamma_of, names=[b.name for b in st.blocks])
    t_auto, c_auto = time.perf_counter() - t0, time.process_time() - c0
    print(f"unscaled: gamma {h.gamma:.5g}")
    print(f"scale_channels auto: gamma {out.gamma:.5g}  d {np.array2string(attrs.get('channel_scaling_d'), precision=3)}  "
          f"wall {t_auto:.1f} s  cpu {c_auto:.1f} s")
    for m in msgs:
        print("  " + m)

    n = [0]

    def hand(x):
        n[0] += 1
        try:
            return float(np.log(gamma_of(constant_scaled(gp.system, st, np.exp(x), gp.n_y, gp.n_u), tol=1e-2)))
        except MaglevError:
            return 50.0

    t0, c0 = time.perf_counter(), time.process_time()
    best = minimize(hand, np.zeros(len(st.blocks) - 1), method="Powell", options={"maxfev": 600, "xtol": 1e-2, "ftol": 1e-4})
    hand_d = np.append(np.exp(best.x), 1.0)
    gamma_hand = k_step(constant_scaled(gp.system, st, hand_d, gp.n_y, gp.n_u)).gamma
    print(f"best hand scaling (Powell, {n[0]} bisections): gamma {gamma_hand:.5g}  d {np.array2string(hand_d, precision=3)}  "
          f"wall {time.perf_counter() - t0:.1f} s  cpu {time.process_time() - c0:.1f} s")
    print(f"auto / hand = {out.gamma / gamma_hand:.4f}  (target <= 1.10)")


if __name__ == "__main__":
    main()
