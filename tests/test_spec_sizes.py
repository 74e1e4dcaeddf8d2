"""Lengths and indices checked from the spec alone (maglev_cli/spec/sizes.py), before any numerics.

The static sizes must equal the built models' (else a valid spec could be
refused): checked for the physical models and the paper specs. The issue-11
cases (a reference step with 2 of 5 amplitudes, ``metrics_output: 99``, a
``d_order`` list of the wrong length) are refused by ``parse_spec`` with the
key, without numpy imported.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from maglev_cli.errors import SpecError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.model.plants import PLANT_MODELS, build_plant_model
from maglev_cli.spec import load_spec, parse_spec
from maglev_cli.spec.sizes import PHYSICAL_PLANT_SIGNALS, PHYSICAL_UNCERTAIN_PARAMETERS, block_count, plant_signals

ROOT = Path(__file__).resolve().parents[1]
SPECS = sorted((ROOT / "specs").glob("*.yaml"))


@pytest.mark.parametrize("model", sorted(PHYSICAL_PLANT_SIGNALS))
def test_declared_signals_are_the_models(model):
    built = build_plant_model(model, {})
    assert PHYSICAL_PLANT_SIGNALS[model] == (tuple(built.input_names), tuple(built.output_names))


@pytest.mark.parametrize("model", sorted(PHYSICAL_UNCERTAIN_PARAMETERS))
def test_declared_uncertain_parameters_are_the_models(model):
    module = PLANT_MODELS[model]
    expected = frozenset(module.NOMINAL) if hasattr(module, "matrices") else frozenset()
    assert PHYSICAL_UNCERTAIN_PARAMETERS[model] == expected


@pytest.mark.parametrize("spec_file", SPECS, ids=lambda p: p.stem)
def test_static_sizes_equal_the_built_ones(spec_file):
    spec, _ = load_spec(spec_file)
    plant = build_plant(spec)
    signals = plant_signals(spec)
    if signals is not None:
        assert signals == (tuple(plant.input_names), tuple(plant.output_names))
    n = block_count(spec)
    if n is not None and spec.interconnection is not None:
        gp = build_generalized_plant(spec, plant)
        assert n == len(gp.structure.blocks)


def _spec_text(name: str, edit) -> str:
    data = yaml.safe_load((ROOT / "specs" / f"{name}.yaml").read_text(encoding="utf-8"))
    edit(data)
    return yaml.safe_dump(data, sort_keys=False)


def _first_dk(data) -> str:
    return next(k for k, d in data["designs"].items() if d["method"] == "dk_iteration")


CASES = [
    ("stage", lambda d: d["simulation"].update(reference=[1.0e-5, 0.0]), "simulation.reference"),
    ("beam", lambda d: d["simulation"].update(metrics_output=99), "simulation.metrics_output"),
    ("beam", lambda d: d["simulation"].update(input_disturbance=[1.0, 2.0]), "simulation.input_disturbance"),
    ("beam", lambda d: d["designs"][_first_dk(d)].update(d_order=[1, 1, 1, 1, 1]), "d_order"),
]


@pytest.mark.parametrize("name,edit,key", CASES, ids=[c[2] for c in CASES])
def test_wrong_lengths_refused_at_load(name, edit, key):
    text = _spec_text(name, edit)
    with pytest.raises(SpecError) as err:
        parse_spec(text)
    assert key in err.value.key_path


def test_refused_without_numerics(tmp_path):
    """The size checks need no numpy: a wrong length is refused before the numerical stack loads."""
    path = tmp_path / "bad.yaml"
    path.write_text(_spec_text("beam", lambda d: d["simulation"].update(metrics_output=99)), encoding="utf-8")
    code = ("import sys\nfrom maglev_cli.errors import SpecError\nfrom maglev_cli.spec import load_spec\n"
            f"try:\n    load_spec({str(path)!r})\nexcept SpecError as e:\n    print(e)\n"
            "print('numpy' in sys.modules, 'control' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "simulation.metrics_output: output 99 does not exist" in out
    assert out.strip().endswith("False False")
