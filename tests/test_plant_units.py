"""The plant's ``units`` key: ss/tf plants get units on plots and tables (issue 14), checked lengths, file round trip."""

from __future__ import annotations

import pytest

from maglev_cli import artifacts
from maglev_cli.artifacts.read import read_result
from maglev_cli.errors import SpecError
from maglev_cli.model.build import build_plant
from maglev_cli.report.build import _context
from maglev_cli.results import RunResult
from maglev_cli.spec import parse_spec

SPEC = """name: units_test
plant:
  ss: {A: [[0, 1], [-4, -0.4]], B: [[0], [1]], C: [[1, 0], [0, 1]], D: [[0], [0]]}
  inputs: [i_coil]
  outputs: [gap, speed]
  units: {inputs: A, outputs: [m, m/s]}
designs:
  ls: {method: loop_shaping}
"""


def test_units_on_an_ss_plant_reach_the_file_and_the_report_context(tmp_path):
    spec = parse_spec(SPEC)
    plant = build_plant(spec)
    assert plant.input_units == ("A",) and plant.output_units == ("m", "m/s")
    run = RunResult(spec.name, SPEC, plant.system, plant.input_names, plant.output_names,
                    plant_input_units=plant.input_units, plant_output_units=plant.output_units)
    path = artifacts.write_run(tmp_path / "u.h5", run)
    ctx = _context(read_result(path))
    assert ctx["output_units"] == ("m", "m/s") and ctx["input_units"] == ("A",)
    assert ctx["outputs"] == ("gap", "speed")


def test_units_of_the_wrong_length_name_the_key():
    with pytest.raises(SpecError) as e:
        build_plant(parse_spec(SPEC.replace("[m, m/s]", "[m]")))
    assert e.value.key_path == "plant.units.outputs"


def test_a_models_own_units_stay_unless_given(tmp_path):
    from tests.conftest import BEAM_SPEC

    text = BEAM_SPEC.read_text()
    assert build_plant(parse_spec(text)).output_units == ("m",)  # the beam model's own
    text = text.replace("  model: flexible_beam", "  units: {outputs: mm}\n  model: flexible_beam", 1)
    assert build_plant(parse_spec(text)).output_units == ("mm",)
