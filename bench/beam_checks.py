"""Print the beam paper's checkpoints: optimal gamma (ours vs SB10AD), K at gamma 1.3 vs eq. (19).

Run: .venv/bin/python bench/beam_checks.py
"""

import maglev_cli  # noqa: F401  (first: it pins BLAS to one thread before numpy loads)
import numpy as np

from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.spec import load_spec
from maglev_cli.synthesis.hinf import hinf_synthesis, sb10ad_optimal_gamma

EQ19_POLES = [-1247.0, -23.8, -0.10, -603.7 + 466.9j, -42.7 + 17.1j, -0.397 + 28.1j]
EQ19_ZEROS = [-84.4, -38.0, -35.0, -30.0, -18.0, -1.81, -0.697 + 28.8j]

spec, _ = load_spec("specs/beam.yaml")
gp = build_generalized_plant(spec, build_plant(spec))
ours = hinf_synthesis(gp.system, 1, 1, "optimal", gamma_tolerance=1e-6).gamma_optimal
slicot = sb10ad_optimal_gamma(gp.system, 1, 1)
print(f"optimal gamma: ours {ours:.6f}, SB10AD {slicot:.6f}, relative difference {abs(ours - slicot) / slicot:.1e}")
K = hinf_synthesis(gp.system, 1, 1, 1.3).controller
for label, computed, published in (("pole", np.linalg.eigvals(K.A), EQ19_POLES), ("zero", K.zeros(), EQ19_ZEROS)):
    for p in published:
        q = computed[np.argmin(np.abs(computed - p))]
        print(f"  {label} eq. (19) {p:>18.4g}  ours {q:>24.5g}  {100 * abs(q - p) / abs(p):5.2f} %")
