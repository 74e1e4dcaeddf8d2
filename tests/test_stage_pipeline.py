"""The stage spec through the pipeline: loop-shaping designs, reduction, z steps, sweeps."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from maglev_cli import artifacts
from maglev_cli.errors import SpecError
from maglev_cli.pipeline.run import run_spec
from maglev_cli.spec import parse_spec

STAGE = Path(__file__).resolve().parents[1] / "specs" / "stage.yaml"


def _small_stage(sweep_values: dict | None = None) -> tuple:
    """The stage spec with two designs and a three-run sweep (the full Table-1 sweep is measured in the CLI run)."""
    data = yaml.safe_load(STAGE.read_text())
    data["designs"] = {k: data["designs"][k] for k in ("sdf_eq25", "tdf_eq25", "tdf_rho2")}
    data["sweeps"] = {
        "mini": {
            "design": "tdf_eq25",
            "metrics_from": "full_nominal",
            "parameters": sweep_values or {"systems.W1_eq25.zpk.gain": [1.2, 3.0]},
            "workers": 2,
        }
    }
    text = yaml.safe_dump(data, sort_keys=False)
    return parse_spec(text), text


@pytest.fixture(scope="module")
def stage_run():
    spec, text = _small_stage()
    return run_spec(spec, text)


def test_loop_shaping_designs_and_reduction(stage_run):
    by_name = {d.name: d for d in stage_run.designs}
    sdf, tdf = by_name["sdf_eq25"], by_name["tdf_eq25"]
    assert sdf.method == "loop_shaping" and tdf.method == "loop_shaping_2dof"
    # gamma = 1.1 gamma_min (gamma_factor), and the design recomputed its achieved norm below gamma.
    assert sdf.gamma == pytest.approx(1.1 * sdf.attrs["gamma_min"], rel=1e-9)
    assert sdf.attrs["closed_loop_norm"] <= sdf.gamma
    assert sdf.attrs["epsilon_max"] == pytest.approx(1 / sdf.attrs["gamma_min"])
    assert tdf.two_dof and tdf.controller.ninputs == 10  # [r; y] for five outputs
    for d in (sdf, tdf):
        assert d.reduced is not None
        # the whole implemented controller (weights, prefilter) at the paper's 10 states (reduce.part: implemented)
        assert d.reduced.nstates == 10 and d.reduced_attrs["part"] == "implemented"
        assert d.reduced_attrs["closed_loop_max_real_pole"] < 0
    assert tdf.reduced.ninputs == 10 and list(tdf.reduced.input_labels) == list(tdf.controller.input_labels)


def test_z_step_responses(stage_run):
    """Issue 6: the 1-DOF design is visibly more oscillatory than the 2-DOF one (paper Figs. 8-11)."""
    by_name = {d.name: d for d in stage_run.designs}
    sdf = by_name["sdf_eq25"].simulations
    tdf = by_name["tdf_eq25"].simulations
    assert set(tdf) == {"full_nominal", "reduced_nominal"}
    assert all(s.attrs["stable"] for s in list(sdf.values()) + list(tdf.values()))
    assert sdf["full_nominal"].attrs["overshoot"] > 3 * tdf["reduced_nominal"].attrs["overshoot"]
    # The reduced 2-DOF z step: overshoot within the issue's 20 %.
    assert tdf["reduced_nominal"].attrs["overshoot"] <= 0.20
    # Exact DC tracking through the prefilter Wi (eq. 13): the z output ends at the 0.2 V reference.
    assert tdf["full_nominal"].attrs["final_value"] == pytest.approx(0.2, rel=1e-6)


@pytest.mark.parametrize("design", ["tdf_eq25", "tdf_rho2"])
def test_reduced_two_dof_meets_issue_targets(stage_run, design):
    """Issues 6 and 16: the 10-state implemented 2-DOF controller, 10 um z step: overshoot <= 20 %, settling <= 25 ms
    (measured 0 % and 20.4 ms at rho = 1, 0 % and 18.5 ms at rho = 2)."""
    d = {d.name: d for d in stage_run.designs}[design]
    assert d.reduced.nstates <= 10
    sim = d.simulations["reduced_nominal"]
    assert sim.attrs["stable"]
    assert sim.attrs["overshoot"] <= 0.20
    assert sim.attrs["settling_time"] <= 0.025


@pytest.mark.parametrize("design", ["sdf_eq25", "tdf_eq25"])
def test_stage_exports_in_float32(stage_run, tmp_path, design):
    """Issue 13's stage gap: the discrete 10-state implemented controllers (100 us) pass the float32 word-length
    check. The full controller's W1 state on the twist direction (closed-loop pole 1 - 1e-8, unseen by the plant)
    is gone; the five near-integrators the plant does see round to pure accumulators (|z| = 1 in float32), which
    the check reports and the loop stabilizes (measured max |z| 0.9901 and 0.9864)."""
    import shutil
    import subprocess

    from maglev_cli.pipeline.export import export_result

    path = artifacts.write_run(tmp_path / "stage.h5", stage_run)
    done = export_result(path, design, "discrete", "c", "float32", out_dir=tmp_path / "c")
    w = done.check
    assert w.ok and w.stable and w.max_abs_pole < 0.995
    assert w.realization == "modal" and w.accumulators == 5
    assert abs(w.max_abs_pole - w.reference_max_abs_pole) < 1e-6
    gcc = shutil.which("gcc")
    if gcc:
        source = next(p for p in done.files if p.name.endswith("_discrete.c"))
        subprocess.run([gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-c", "-o", str(tmp_path / "k.o"),
                        str(source)], check=True)


def test_sweep_rows_and_storage(stage_run, tmp_path):
    sw = stage_run.sweeps[0]
    assert [r["varied"] for r in sw.rows] == ["base", "systems.W1_eq25.zpk.gain", "systems.W1_eq25.zpk.gain"]
    assert all(r["ok"] for r in sw.rows)
    # A higher W1 gain gives a faster loop (Table 1: the gain affects rise and settling).
    low, high = sw.rows[1], sw.rows[2]
    assert high["rise_time"] < low["rise_time"]
    path = artifacts.write_run(tmp_path / "stage.h5", stage_run)
    with h5py.File(path) as f:
        table = f["sweeps/mini/table"][()]
        assert table.shape == (3,)
        assert np.allclose(table["systems.W1_eq25.zpk.gain"], [2.0, 1.2, 3.0])
        assert "effects" in f["sweeps/mini"]
        assert f["designs/tdf_eq25"].attrs["method"] == "loop_shaping_2dof"
        assert "simulation/reduced_nominal" in f["designs/tdf_eq25"]


@pytest.mark.parametrize(
    "values, key, words",
    [
        ({"systems.W1_eq25.zpk.gain": ["big"]}, "sweeps.mini.parameters.systems.W1_eq25.zpk.gain[0]", "number"),
        ({"systems.W1_nope.zpk.gain": [1.0]}, "sweeps.mini.parameters.systems.W1_nope.zpk.gain", "does not name"),
        ({"plant.model": [1.0]}, "sweeps.mini.parameters.plant.model", "numbers only"),
    ],
)
def test_bad_sweeps_name_the_key(values, key, words):
    with pytest.raises(SpecError) as info:
        spec, text = _small_stage(values)
        run_spec(spec.model_copy(update={"designs": {}, "simulation": None}), text)
    assert info.value.key_path == key, str(info.value)
    assert words in str(info.value)


def test_unstable_reference_model_is_a_spec_error():
    data = yaml.safe_load(STAGE.read_text())
    data["systems"]["Mo"] = {"tf": {"num": [1.0], "den": [1.0, -5.0, 100.0]}}
    data.pop("sweeps")  # they vary Mo.second_order, which this Mo no longer has (refused when parsed)
    spec = parse_spec(yaml.safe_dump(data))
    with pytest.raises(SpecError) as info:
        run_spec(spec, "")
    assert info.value.key_path == "systems.Mo"


def test_analyze_of_a_loop_shaping_result_is_a_clear_error(stage_run, tmp_path):
    """No uncertainty structure, no mu: 'maglev analyze' says so instead of failing inside."""
    from maglev_cli.pipeline.analyze import analyze_source

    path = artifacts.write_run(tmp_path / "stage.h5", stage_run)
    with pytest.raises(SpecError) as info:
        analyze_source(path, None, lambda _: None)
    assert info.value.key_path == "interconnection"
    assert "uncertainty structure" in str(info.value)
