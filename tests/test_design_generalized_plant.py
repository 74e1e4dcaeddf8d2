"""A design with its own ``systems`` stores its generalized plant (designs/<d>/generalized_plant), so its mu can
be recomputed from the file alone, as with the shared /generalized_plant (issue 14)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from maglev_cli.artifacts.read import read_result
from maglev_cli.mu import mu_bounds
from maglev_cli.pipeline.run import run_design_file
from maglev_cli.systems import frequency_response, lower_lft

ROOT = Path(__file__).resolve().parents[1]


def _spec(tmp_path: Path) -> Path:
    text = (ROOT / "tests" / "data" / "beam_small.yaml").read_text()
    head = text[: text.index("designs:")]
    tail = text[text.index("analysis:"):]
    designs = """designs:
  hinf:
    method: hinf_riccati
  hinf_w:
    method: hinf_riccati
    description: the same problem with half the performance weight (its own systems entry)
    systems:
      W_perf_r:
        corners: {gain: 10.0, poles: [0.1]}
        factor: 1.0e+7

"""
    path = tmp_path / "own_gp.yaml"
    path.write_text(head.replace("name: beam_small", "name: own_gp") + designs + tail)
    return path


def _mu(gp, K, omega):
    M = frequency_response(lower_lft(gp.system, K, gp.n_y, gp.n_u), omega)[: gp.structure.n_z, : gp.structure.n_w]
    return mu_bounds(M, gp.structure).upper


def test_design_with_own_systems_stores_its_generalized_plant(tmp_path):
    out = run_design_file(_spec(tmp_path), tmp_path / "out")
    data = read_result(out.h5_path)
    shared = data.generalized_plant
    assert data.design("hinf").generalized_plant is None  # the shared one applies
    own = data.design("hinf_w").generalized_plant
    assert own is not None and [b.name for b in own.structure.blocks] == [b.name for b in shared.structure.blocks]
    # the weight stored with the design is the design's: half the gain of the shared W_perf_r
    w = np.array([1.0, 10.0])
    np.testing.assert_allclose(np.abs(frequency_response(own.weights["W_perf_r"], w)),
                               0.5 * np.abs(frequency_response(shared.weights["W_perf_r"], w)), rtol=1e-12)
    ver = data.design("hinf_w").verification["full"]
    K = data.design("hinf_w").controllers["full"].to_state_space()
    np.testing.assert_allclose(_mu(own, K, ver.omega), ver.curves["mu_upper"], rtol=1e-5)
    # the shared plant would give another mu: the design's own plant is needed
    assert np.max(np.abs(_mu(shared, K, ver.omega) / ver.curves["mu_upper"] - 1)) > 1e-2
