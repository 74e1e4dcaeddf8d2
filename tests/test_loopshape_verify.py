"""Loop-shaping designs verified by mu like the rest, when the spec has an uncertainty structure.

A small spec of our own: the unstable plant 1 / (s^2 - 1), input-multiplicative uncertainty W_I and a
sensitivity weight, one- and two-degree-of-freedom loop shaping, reduced and discretized. The expected
robust-stability curve is computed independently in the test: with one complex scalar block mu is
exact, ``mu_RS = |W_I T_i|`` with ``T_i = -F G / (1 - F G)`` the input complementary sensitivity of the
feedback ``u = F y`` (``F = -K`` for one degree of freedom, the y column of ``K`` for two).
"""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np
import pytest

from maglev_cli import artifacts
from maglev_cli.errors import AnalysisError
from maglev_cli.model.build import build_generalized_plant, build_plant, build_systems
from maglev_cli.pipeline.design import run_design
from maglev_cli.report.worstcase import worst_case_html
from maglev_cli.results import RunResult
from maglev_cli.spec import parse_spec
from maglev_cli.systems import frequency_response
from maglev_cli.verification.robustness import loop_shaping_controller

SPEC = """
name: ls_small
plant:
  tf: {num: [1.0], den: [1.0, 0.0, -1.0]}
systems:
  W1: {zpk: {gain: 4.0, zeros: [-1.0], poles: [-0.001]}}
  W_I: {tf: {num: [1.0, 2.0], den: [0.05, 10.0]}}
  W_perf: {corners: {gain: 2.0, poles: [0.1]}}
  Mo: {second_order: {omega_n: 5.0, overshoot: 1.0e-3}}
interconnection:
  exogenous: [w_I, w_perf]
  control: [u]
  blocks:
    - {system: plant, input: u_p, output: y}
    - {system: W_I, input: u, output: z_I}
    - {system: W_perf, input: v, output: z_perf}
  sums:
    u_p: [u, w_I]
    v: [y, w_perf]
    e: [MEAS]
  errors: [z_I, z_perf]
  measurements: [e]
uncertainty:
  - {name: Delta_I, kind: complex_scalar, w: w_I, z: z_I}
  - {name: Delta_perf, kind: complex_scalar, w: w_perf, z: z_perf, performance: true}
designs:
  sdf:
    method: loop_shaping
    W1: W1
    gamma_factor: 1.1
    discretize: {dt: 1.0e-3}
  tdf:
    method: loop_shaping_2dof
    W1: W1
    Mo: Mo
    rho: 1.0
    gamma_factor: 1.1
    reduce: {method: balanced_residualization, order: 3}
    discretize: {dt: 1.0e-3}
analysis: {omega_min: 1.0e-3, omega_max: 1.0e+4, points_per_decade: 30}
"""


def _setup(meas: str = "-v"):
    spec = parse_spec(SPEC.replace("MEAS", meas))
    plant = build_plant(spec)
    return spec, plant, build_generalized_plant(spec, plant)


def _feedback(K: ct.StateSpace, two_dof: bool) -> ct.StateSpace:
    """u = F y, independently of the module: -K (1-DOF), the last column of K (2-DOF)."""
    A, B, C, D = (np.asarray(x) for x in (K.A, K.B, K.C, K.D))
    return ct.ss(A, B[:, -1:], C, D[:, -1:]) if two_dof else ct.ss(A, -B, C, -D)


def _rs_expected(spec, plant, K, two_dof, omega):
    WI = build_systems(spec)["W_I"]
    F, G = _feedback(K, two_dof), plant.system
    FG = frequency_response(F, omega)[0, 0] * frequency_response(G, omega)[0, 0]
    return np.abs(frequency_response(WI, omega)[0, 0] * (-FG) / (1 - FG))


@pytest.mark.parametrize("name", ["sdf", "tdf"])
def test_loop_shaping_verified_by_mu_at_every_level(name):
    spec, plant, gp = _setup()
    d = run_design(spec, name, gp, plant)
    levels = {"sdf": {"full", "discrete"}, "tdf": {"full", "reduced", "discrete"}}[name]
    assert set(d.verification) == levels
    two_dof = name == "tdf"
    for level in levels - {"discrete"}:
        v = d.verification[level]
        K = d.controller if level == "full" else d.reduced
        assert v.closed_loop_stable and v.rs_upper is not None and v.np_sigma is not None
        assert np.allclose(v.rs_upper, _rs_expected(spec, plant, K, two_dof, v.omega), rtol=1e-5)
        assert v.mu_lower_peak <= v.mu_peak * (1 + 1e-9)
    vd = d.verification["discrete"]
    assert vd.dt == pytest.approx(1e-3) and vd.closed_loop_stable
    assert d.discrete_attrs["sampled_loop_stable"]
    # the sampled-data mu is close to the continuous one at dt = 1 ms (crossover near 2 rad/s)
    assert vd.mu_peak == pytest.approx(d.verification["full"].mu_peak, rel=0.1)
    # worst-case analysis on every verified level
    assert set(d.worst_case) == levels
    for level, w in d.worst_case.items():
        assert w.margin_lower == 1.0 / float(np.max(d.verification[level].rs_upper))
        assert w.gain_lower <= w.gain_upper and w.nominal_gain <= w.gain_lower * (1 + 1e-9)


def test_measurement_sign_read_off_the_generalized_plant():
    spec, plant, gp_neg = _setup("-v")
    _, _, gp_pos = _setup("v")
    K = ct.ss(ct.tf([3.0, 3.0], [1.0, 10.0]))
    for two_dof in (False, True):
        Kx = ct.ss(ct.tf([[[1.0], [3.0, 3.0]]], [[[1.0, 1.0], [1.0, 10.0]]])) if two_dof else K
        neg, pos = loop_shaping_controller(gp_neg, plant.system, Kx, two_dof), loop_shaping_controller(
            gp_pos, plant.system, Kx, two_dof)
        F = _feedback(Kx, two_dof)
        w = np.array([0.3, 3.0])
        assert np.allclose(frequency_response(pos, w), frequency_response(F, w))
        assert np.allclose(frequency_response(neg, w), -frequency_response(F, w))


def test_generalized_plant_that_is_not_the_plant_is_refused():
    spec, plant, gp = _setup()
    other = ct.ss(ct.tf([2.0], [1.0, 0.0, -1.0]))
    with pytest.raises(AnalysisError, match="neither the plant nor its negative"):
        loop_shaping_controller(gp, other, ct.ss([], [], [], [[1.0]]))


def test_worst_case_stored_and_read_back(tmp_path: Path):
    spec, plant, gp = _setup()
    d = run_design(spec, "sdf", gp, plant)
    run = RunResult(spec.name, SPEC, plant.system, plant.input_names, plant.output_names, designs=(d,))
    path = artifacts.write_run(tmp_path / "r.h5", run)
    back = next(x for x in artifacts.read_result(path).designs if x.name == "sdf")
    assert set(back.worst_case) == set(d.worst_case)
    for level, w in d.worst_case.items():
        b = back.worst_case[level]
        assert b.margin_lower == w.margin_lower and b.gain_upper == w.gain_upper
        assert [e.text for e in b.destabilizing] == [e.text for e in w.destabilizing]
        assert [e.gain for e in b.worst] == [e.gain for e in w.worst]
    html = worst_case_html(back)  # the report's table, from the file alone
    assert "Worst case" in html and back.worst_case["full"].destabilizing[0].text in html


@pytest.mark.slow
def test_amb_axis_loop_shaping_verified_discretized_and_worst_case():
    """specs/amb_axis.yaml (issue 15): its 1-DOF loop shaping verified by mixed mu at every level, worst case named."""
    from maglev_cli.spec import load_spec

    spec, _ = load_spec(Path(__file__).resolve().parents[1] / "specs" / "amb_axis.yaml")
    plant = build_plant(spec)
    gp = build_generalized_plant(spec, plant)
    d = run_design(spec, "loopshape", gp, plant)
    assert set(d.verification) == {"full", "reduced", "discrete"}
    assert all(v.closed_loop_stable for v in d.verification.values())
    assert d.discrete_attrs["sampled_loop_stable"] and d.verification["discrete"].dt == pytest.approx(100e-6)
    assert set(d.worst_case) == {"full", "reduced", "discrete"}
    w = d.worst_case["full"]
    assert w.margin_lower == 1.0 / float(np.max(d.verification["full"].rs_upper))
    names = {e.parameter for e in w.destabilizing}
    assert {"ks", "ki"} <= names  # the real blocks stated as their parameters
    assert w.destabilizing_residual < 1e-6 and w.destabilizing_pole_distance < 1e-4
    assert w.nominal_gain <= w.gain_lower <= w.gain_upper


@pytest.mark.parametrize("name", ["sdf", "tdf"])
def test_monte_carlo_closes_the_loop_shaping_controller_through_its_feedback_part(name):
    """Sampled loops of a loop-shaping design: the controller enters as u = F y (sign and [r; y] columns
    handled), so every sample is stable, as robust-stability mu below 1 (checked first) guarantees. With
    the controller entered as designed (u = K (r - y): the wrong sign on this unstable plant, or the wrong
    width for 2 DOF) the nominal loop itself would be unstable."""
    from maglev_cli.pipeline.montecarlo import monte_carlo_stage

    spec, plant, gp = _setup()
    spec = parse_spec(SPEC.replace("MEAS", "-v") + "monte_carlo: {samples: 200, seed: 3, n_points: 100, "
                      "n_frequencies: 50}\n")
    result = run_design(spec, name, gp, plant)
    rs = result.verification["full"].rs_upper
    assert float(np.max(rs)) < 1.0
    mc = monte_carlo_stage(spec, result, gp, plant=plant.system).studies["monte_carlo"]
    assert mc["full_unstable_fraction"] == 0.0
    # Without the feedback part (the controller as designed, u = K (r - y) with the wrong sign / size) the
    # sampled loops would be a different system: the stage must not run it that way.
    assert monte_carlo_stage(spec, result, gp) is result


def test_maglev_analyze_reverifies_loop_shaping_controllers(tmp_path: Path):
    """`maglev analyze RESULT.h5` re-verifies loop-shaping controllers through their feedback part: the same
    mu peaks as the pipeline stored (1 and 2 DOF, every level)."""
    from maglev_cli.pipeline.analyze import analyze_source

    spec, plant, gp = _setup()
    spec_text = SPEC.replace("MEAS", "-v")
    designs = tuple(run_design(spec, name, gp, plant) for name in ("sdf", "tdf"))
    run = RunResult(spec.name, spec_text, plant.system, plant.input_names, plant.output_names, designs=designs)
    path = artifacts.write_run(tmp_path / "r.h5", run)
    lines: list[str] = []
    rows, _ = analyze_source(path, None, lines.append)
    assert not any("skipped" in line for line in lines), lines
    again = {row["name"]: row for row in rows}
    checked = 0
    for d in designs:
        for level, v in d.verification.items():
            row = again[f"{d.name}/{level}"]
            assert row["stable"] and row["mu_peak"] == pytest.approx(v.mu_peak, rel=1e-3), (d.name, level, row)
            checked += 1
    assert checked >= 5  # sdf: full, discrete; tdf: full, reduced, discrete
