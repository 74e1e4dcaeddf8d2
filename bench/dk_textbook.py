"""D-K iteration on Skogestad & Postlethwaite's distillation example (2nd ed., 2005, Section 8.12.4, Table 8.2, p. 325).

The generalized plant is dkpy's ``example_skogestad2006_p325`` (G = 1/(75 s + 1) [87.8 -86.4; 108.2 -109.6],
W_P = 0.5 (10 s + 1)/(10 s + 1e-5) I, W_I = (s + 0.2)/(0.5 s + 1) I; inputs [w_Delta(2), w(2), u(2)], outputs
[z_Delta(2), z(2), y(2)]); block structure: two complex scalars (diagonal input uncertainty) and a 2x2
full performance block, as in the book. Prints our path (mu upper bound per try, D orders, K order) for
``d_order`` 4 (the book's fits) and ``auto``, with wall and process CPU time.

Run: ``.venv/bin/python bench/dk_textbook.py [max_iterations]`` (dkpy must be installed: ``make bench`` does it).
The published path is not embedded here: compare the printed numbers with Table 8.2 of the book.
"""

from __future__ import annotations

import sys
import time

import control as ct
import numpy as np

from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.spec import DKIterationDesign
from maglev_cli.synthesis.musyn.dk import dk_iteration
from maglev_cli.uncertainty import Block, BlockStructure
from maglev_cli.verification.robustness import verify_controller


def plant() -> GeneralizedPlant:
    """The book's generalized plant with its block structure."""
    import dkpy

    eg = dkpy.example_skogestad2006_p325()
    P = ct.ss(eg["P"])
    st = BlockStructure.of([Block("delta_1", "complex_scalar"), Block("delta_2", "complex_scalar"),
                            Block("perf", "complex_full", n_w=2, n_z=2)])
    return GeneralizedPlant(P, 4, 2, 4, 2, tuple(f"w{i}" for i in range(6)), tuple(f"z{i}" for i in range(6)),
                            st, (2,))


ORDERS = (4, "auto")


def main() -> None:
    """Run the two D-K settings and print their paths."""
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    gp = plant()
    for order in ORDERS:
        design = DKIterationDesign(method="dk_iteration", max_iterations=n, d_order=order)
        t0, c0 = time.perf_counter(), time.process_time()
        its, best, msgs = dk_iteration(
            gp, design, lambda K: verify_controller(gp, K, "full", omega_min=1e-3, omega_max=1e3, points_per_decade=30),
            print)
        print(f"d_order {order}: path {[round(it.mu_peak, 4) for it in its]}; best {its[best].mu_peak:.4f} "
              f"(try {best + 1}); wall {time.perf_counter() - t0:.1f} s, cpu {time.process_time() - c0:.1f} s")


if __name__ == "__main__":
    main()
