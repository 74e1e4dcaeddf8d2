"""Time the Monte Carlo of the ball's full controller (issue 12 target: 1000 samples in < 60 s on 2 cores).

Usage: .venv/bin/python bench/montecarlo_ball.py RESULT.h5 [SAMPLES] [DESIGN]
RESULT.h5 is a ``maglev design specs/ball.yaml`` result; the controller is read from it, the Monte Carlo runs
in this process (vectorized) and prints the time, the unstable fraction and the stored mu verdict beside it.
"""

from __future__ import annotations

import sys
import time

import maglev_cli  # noqa: F401  (first: it pins BLAS to one thread before numpy loads)
import numpy as np
import yaml

from maglev_cli import artifacts
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.pipeline.montecarlo import monte_carlo_stage
from maglev_cli.results import DesignResult
from maglev_cli.spec import parse_spec


def main() -> None:
    path = sys.argv[1]
    samples = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
    name = sys.argv[3] if len(sys.argv) > 3 else "dk"
    result = artifacts.read_result(path, require=True)
    data = yaml.safe_load(result.spec_yaml)
    data["monte_carlo"] = {"samples": samples, "seed": 0}
    spec = parse_spec(yaml.safe_dump(data, sort_keys=False))
    gp = build_generalized_plant(spec, build_plant(spec))
    stored = result.design(name)
    K = stored.controllers["full"].to_state_space()
    design = DesignResult(name, stored.method or "", float(stored.gamma or 0.0), K)
    t0 = time.perf_counter()
    rec = monte_carlo_stage(spec, design, gp).studies["monte_carlo"]
    elapsed = time.perf_counter() - t0
    v = stored.verification["full"].attrs
    rs = stored.verification["full"].curves.get("rs_upper")
    print(f"{spec.name} {name}: controller order {K.nstates}, closed loop {gp.system.nstates + K.nstates} + "
          f"{len(rec['complex_names'] or [])} perturbation states")
    print(f"monte carlo: {samples} samples in {elapsed:.1f} s; unstable fraction {rec['full_unstable_fraction']:.4f}; "
          f"peak gain max {rec['full_peak_gain_max']:.4g}, median {rec['full_peak_gain_median']:.4g}")
    print(f"stored mu: robust performance (mixed) upper {v['mu_peak']:.4g}, lower {v['mu_lower_peak']:.4g}; "
          f"robust stability upper {np.max(rs) if rs is not None else float('nan'):.4g}")


if __name__ == "__main__":
    main()
