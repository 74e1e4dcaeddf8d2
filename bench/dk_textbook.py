"""D-K iteration on Skogestad & Postlethwaite's distillation example (2nd ed., 2005, Section 8.12.4, Table 8.2, p. 325).

The generalized plant is dkpy's ``example_skogestad2006_p325`` (G = 1/(75 s + 1) [87.8 -86.4; 108.2 -109.6],
W_P = 0.5 (10 s + 1)/(10 s + 1e-5) I, W_I = (s + 0.2)/(0.5 s + 1) I; inputs [w_Delta(2), w(2), u(2)], outputs
[z_Delta(2), z(2), y(2)]); block structure: two complex scalars (diagonal input uncertainty) and a 2x2
full performance block, as in the book. Prints our path (mu upper bound per try, D orders, K order) for
``d_order`` 4 (the book's fits) and ``auto``, with wall and process CPU time; mu is the upper bound on the
analysis's dense, peak-refined grid (the number that counts), and again on the book's 61-point grid.

Run: ``.venv/bin/python bench/dk_textbook.py [max_iterations]`` (dkpy must be installed: ``make bench`` does it).

Published path (:data:`PUBLISHED`): the book's Table 8.2 stops after 3 iterations (1.1798, 1.0275, 1.0207);
the book's MATLAB file for Section 8.12.4 (``Sec8_124.m``, "File updated August 2008", distributed with the
book's programs) continues to 11 iterations, 4th-order fits, grid logspace(-3, 3, 61), and notes that MATLAB's
automatic dksyn gave 1.212, 1.049, 1.050, 1.053. The optimal D of Lundstrom et al. gives 0.9740. Targets
(issue 16): after 3 iterations at most 1.0207, after 10 within 1 % of the final 0.9976.
"""

from __future__ import annotations

import sys
import time

import maglev_cli  # noqa: F401  (first: it pins BLAS to one thread before numpy loads)
import control as ct
import numpy as np

from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.mu import mu_bounds
from maglev_cli.spec import DKIterationDesign
from maglev_cli.synthesis.musyn.dk import dk_iteration
from maglev_cli.systems import frequency_response, lower_lft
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


def book_grid_mu(gp: GeneralizedPlant, K: ct.StateSpace) -> float:
    """Peak of the mu upper bound of ``F_l(P, K)`` on the book's grid only (no refinement: it can miss peaks)."""
    book = np.logspace(-3, 3, 61)
    M = frequency_response(lower_lft(gp.system, K, gp.n_y, gp.n_u), book)[: gp.structure.n_z, : gp.structure.n_w]
    return float(np.max(mu_bounds(M, gp.structure, omega=book).upper))


ORDERS = (4, "auto")
PUBLISHED = (1.1798, 1.0275, 1.0207, 1.0130, 1.0069, 1.0023, 0.9998, 0.9984, 0.9975, 0.9976, 0.9977)
"""mu per iteration, Skogestad & Postlethwaite Sec8_124.m (manual D-K with fitfrd order 4)."""


def main() -> None:
    """Run the two D-K settings and print their paths."""
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    gp = plant()
    for order in ORDERS:
        design = DKIterationDesign(method="dk_iteration", max_iterations=n, d_order=order)
        t0, c0 = time.perf_counter(), time.process_time()
        its, best, msgs = dk_iteration(
            gp, design, lambda K: verify_controller(gp, K, "full", omega_min=1e-3, omega_max=1e3, points_per_decade=10),
            print)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        path = [it.mu_peak for it in its]
        print(f"d_order {order}: path {[round(m, 4) for m in path]}; best {its[best].mu_peak:.4f} "
              f"(try {best + 1}); wall {wall:.1f} s, cpu {cpu:.1f} s")
        print(f"  on the book's grid logspace(-3, 3, 61): {[round(book_grid_mu(gp, it.controller), 4) for it in its]}")
        after3 = min(path[:3])
        print(f"  after 3: {after3:.4f} (published {PUBLISHED[2]}: {'met' if after3 <= PUBLISHED[2] else 'not met'}); "
              f"best of {len(path)}: {min(path):.4f} vs published final {PUBLISHED[9]} "
              f"({100 * (min(path) / PUBLISHED[9] - 1):+.2f} %)")


if __name__ == "__main__":
    main()
