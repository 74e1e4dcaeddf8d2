"""The ball spec through the pipeline: parameters as real blocks, bad input, the D-K design (slow)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from maglev_cli.errors import SpecError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.pipeline.run import run_design
from maglev_cli.model.plants import ball
from maglev_cli.studies import ball_readings
from maglev_cli.spec import parse_spec
from maglev_cli.systems import frequency_response, lower_lft

BALL = Path(__file__).resolve().parents[1] / "specs" / "ball.yaml"


def _spec(mutate=None):
    data = yaml.safe_load(BALL.read_text())
    if mutate:
        mutate(data)
    return parse_spec(yaml.safe_dump(data, sort_keys=False))


def test_parameters_become_real_blocks_ahead_of_the_spec_blocks():
    spec = _spec()
    gp = build_generalized_plant(spec, build_plant(spec))
    assert [b.name for b in gp.structure.blocks] == ["delta_Ki", "delta_Kx", "delta_M", "Delta_i", "Delta_perf"]
    assert [b.kind for b in gp.structure.blocks[:3]] == ["real_scalar"] * 3
    assert gp.input_names[:3] == ("w_delta_Ki", "w_delta_Kx", "w_delta_M")
    assert gp.performance_blocks == (4,)


def test_spec_plant_matches_the_module_reading():
    """The spec's named-signal interconnection equals ball_readings.generalized_plant of the kept reading (independent assembly)."""
    spec = _spec()
    gp = build_generalized_plant(spec, build_plant(spec))
    ref = ball_readings.generalized_plant(ball_readings.DEFAULT_READING)
    omega = np.logspace(-2, 4, 40)
    K = ball.published_controller()
    ours = frequency_response(lower_lft(gp.system, K, 1, 1), omega)
    theirs = frequency_response(lower_lft(ref.system, K, 1, 1), omega)
    np.testing.assert_allclose(np.abs(ours), np.abs(theirs), rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize(
    "mutate, key, words",
    [
        (lambda d: d["plant"]["uncertain_parameters"].__setitem__("M", {"range": [-0.5, 2.0]}), "plant.uncertain_parameters.M", "zero"),
        (lambda d: d["plant"]["uncertain_parameters"].__setitem__("Q", {"percent": 10}), "plant.uncertain_parameters.Q", "unknown parameter"),
        (lambda d: d["plant"]["uncertain_parameters"].__setitem__("Ki", {"percent": 10, "deviation": 1.0}), "plant.uncertain_parameters.Ki", "exactly one"),
        (lambda d: d["uncertainty"][0].__setitem__("kind", "real_scalar"), "uncertainty[0].kind", "dynamic channel"),
        # (the designs' initial_d lists, one per block, would be refused first at load: dropped here)
        (lambda d: (d["uncertainty"].pop(0), [x.pop("initial_d", None) for x in d["designs"].values()]),
         "uncertainty", "belong to no block"),
        (lambda d: d["interconnection"]["blocks"][0].__setitem__("input", "u"), "interconnection.blocks[0].input", "one signal for each"),
    ],
)
def test_bad_input_names_key(mutate, key, words):
    with pytest.raises(SpecError) as info:
        spec = _spec(mutate)
        build_generalized_plant(spec, build_plant(spec))
    assert info.value.key_path == key, str(info.value)
    assert words in str(info.value)


@pytest.mark.slow
def test_dk_design_below_one_and_below_published():
    """Issue 4: robust performance with mixed mu below 1; the published controller gets 0.918 under our reading."""
    # max_iterations counts D-K tries (a worse step is followed by other D-step variants): the spec's 4
    spec = _spec(lambda d: d["designs"]["dk"].update({"max_iterations": 4, "reduce": None, "discretize": None}))
    spec = spec.model_copy(update={"nonlinear": None})
    gp = build_generalized_plant(spec, build_plant(spec))
    d = run_design(spec, "dk", gp, build_plant(spec))
    v = d.verification["full"]
    assert v.closed_loop_stable
    assert v.mu_peak < 0.9
    assert v.gap_at_peak <= 0.05  # issue 4: mixed-mu gap at the peak at most 5 %
    assert np.max(v.complex_upper) >= v.mu_peak - 1e-9  # mixed upper bound never above the complex one


def test_dgk_design_is_the_dk_problem_with_g_scalings():
    """Issue 4, item 3: the spec runs D-G-K beside D-K on the same problem (same first K step)."""
    spec = _spec()
    dk, dgk = spec.designs["dk"], spec.designs["dgk"]
    assert (dk.scalings, dgk.scalings) == ("d", "dg")
    assert dgk.method == dk.method == "dk_iteration"
    assert dgk.initial_d == dk.initial_d


@pytest.mark.slow
def test_dgk_design_beats_dk():
    """Issue 4, item 3: D-G-K (G of the mixed bound fitted) reaches a lower mixed mu than D-K, whose
    best on this spec is 0.804 (test_dk_design_below_one_and_below_published); measured 0.546 after
    five iterations. The bounds' gap stays small and the complex bound is above the mixed one."""
    spec = _spec(lambda d: d["designs"]["dgk"].update({"max_iterations": 5, "reduce": None, "discretize": None}))
    spec = spec.model_copy(update={"nonlinear": None})
    gp = build_generalized_plant(spec, build_plant(spec))
    d = run_design(spec, "dgk", gp, build_plant(spec))
    v = d.verification["full"]
    assert v.closed_loop_stable
    assert v.mu_peak < 0.75  # below D-K's 0.804 by more than 5 %
    assert v.gap_at_peak <= 0.05
    assert np.max(v.complex_upper) >= v.mu_peak - 1e-9
    assert any("D-G-K data at beta" in m for m in d.messages)
