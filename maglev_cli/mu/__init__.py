"""Structured singular value numerics: bounds over frequency and the grids they are computed on.

- :mod:`~maglev_cli.mu.bounds`: :func:`mu_bounds`, the entry point (upper and lower bound, gap, scalings);
- :mod:`~maglev_cli.mu.upper`: complex D and mixed D,G upper bounds (vectorized descent);
- :mod:`~maglev_cli.mu.complex_descent`: the complex D bound with many blocks (objective from a tracked subspace);
- :mod:`~maglev_cli.mu.lower`: power-iteration lower bounds (complex and mixed);
- :mod:`~maglev_cli.mu.real`: the real-block certificates of the lower bound;
- :mod:`~maglev_cli.mu.shapes`: full D/G blocks for repeated scalars;
- :mod:`~maglev_cli.mu.descent`, :mod:`~maglev_cli.mu.common`: the shared descent and block layout;
- :mod:`~maglev_cli.mu.compiled_descent`, :mod:`~maglev_cli.mu.compiled_tracking`: the descent and the
  lower bound's eigenpair tracking compiled per frequency (numba), for small structures with real blocks;
- :mod:`~maglev_cli.mu.lmi_bound`: the mixed bound at one frequency as an LMI (peak polish, test reference);
- :mod:`~maglev_cli.mu.refine_lmi`: the same LMI on the block-balanced matrix, its bound re-proven in numpy
  (the fallback of the LMI designs' robust-performance check where the descent's gap is large);
- :mod:`~maglev_cli.mu.frequency`: dense grids with points at lightly damped modes, peak refinement.
"""

from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.frequency import frequency_grid, refine_peaks
from maglev_cli.mu.lmi_bound import lmi_mixed_upper, polish_peaks
from maglev_cli.mu.upper import complex_upper, mixed_upper

__all__ = ["complex_upper", "frequency_grid", "lmi_mixed_upper", "mixed_upper", "mu_bounds", "polish_peaks",
           "refine_peaks"]
