"""H-infinity and robust synthesis by LMIs (the AMB paper's Theorem 2 with D/G multipliers).

- :mod:`~maglev_cli.synthesis.lmi.robust`: :func:`hinf_lmi`, :func:`robust_lmi_synthesis` and the solver policy;
- :mod:`~maglev_cli.synthesis.lmi.core`: the LMIs with the controller variables eliminated, the reconstruction;
- :mod:`~maglev_cli.synthesis.lmi.dynamic`: frequency-dependent multipliers (constant delta);
- :mod:`~maglev_cli.synthesis.lmi.scaling`: balancing, time scaling, the Riccati reference point;
- :mod:`~maglev_cli.synthesis.lmi.symmetry`: a pairwise channel symmetry split into two half-size problems;
- :mod:`~maglev_cli.synthesis.lmi.weights`: a control weight's states absorbed into the controller;
- :mod:`~maglev_cli.synthesis.lmi.check`: the independent re-check (constant-delta grid, robust-performance mu);
- :mod:`~maglev_cli.synthesis.lmi.design`: the ``hinf_lmi`` / ``robust_lmi`` design methods.
"""

from maglev_cli.synthesis.lmi.check import RobustCheck, robust_performance_check
from maglev_cli.synthesis.lmi.design import lmi_design, uncertainty_structure
from maglev_cli.synthesis.lmi.robust import hinf_lmi, robust_lmi_synthesis

__all__ = ["RobustCheck", "hinf_lmi", "lmi_design", "robust_lmi_synthesis", "robust_performance_check",
           "uncertainty_structure"]
