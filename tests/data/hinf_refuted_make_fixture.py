"""Writes ``hinf_refuted_ball_dscaled.npz``: the ball's D-scaled plant whose Riccati gamma search was refuted.

The plant of the first D step of ``specs/ball.yaml``'s ``dk`` design with the Newton mixed bound
(``maglev_cli/mu/upper.py`` ``_USE_NEWTON = True``): the automatic D orders [4, 2, 3, 3] fitted to iteration 1's
D data (30 states). Its Riccati search gave gamma_opt 1337 while the controller there has closed-loop norm 1.32
and SB10FD's controller at gamma 1.0 is verified at norm 0.935. Run from the repository root:

    .venv/bin/python tests/data/hinf_refuted_make_fixture.py
"""

import numpy as np

import maglev_cli.mu.upper as upper
import maglev_cli.synthesis.musyn.dk as dk
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.pipeline.design import grid_settings
from maglev_cli.spec import load_spec
from maglev_cli.synthesis.musyn.dscale import fit_dscalings, scaled_plant, scaling_systems
from maglev_cli.verification.robustness import verify_controller

upper._USE_NEWTON = True
spec, _ = load_spec("specs/ball.yaml")
gp = build_generalized_plant(spec, build_plant(spec))
design = spec.designs["dk"]
h = dk._first_k_step(gp, design, lambda P, g, check=True: dk.hinf_synthesis(
    P, gp.n_y, gp.n_u, g, gamma_margin=design.gamma_margin, gamma_tolerance=design.gamma_tolerance,
    max_bisection_steps=design.max_bisection_steps, check=check), len(gp.structure.blocks), lambda text: None)
v = verify_controller(gp, h.controller, "full", **grid_settings(spec.analysis))
fit = fit_dscalings(v.omega, list(dk._tamed_scalings(v)), [4, 2, 3, 3], weight=dk._fit_weight(v))
P = scaled_plant(gp.system, scaling_systems(fit, gp.structure), gp.n_y, gp.n_u)
np.savez("tests/data/hinf_refuted_ball_dscaled.npz", A=P.A, B=P.B, C=P.C, D=P.D, n_y=gp.n_y, n_u=gp.n_u)
print(P.nstates, "states written")
