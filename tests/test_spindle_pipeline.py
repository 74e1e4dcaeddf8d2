"""The spindle spec and the LMI designs through the pipeline; the disturbance study's computations.

Expected values come from independent constructions: the generalized plant of
:func:`maglev_cli.model.plants.unbalance.output_disturbance_plant` (assembled without the
named-signal interconnection), eq. (26) of the paper evaluated directly, the SISO
sensitivity 1/(1 + G K), and the steady-state response computed in the frequency
domain.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from maglev_cli.studies import amb_disturbance as dstudy
from maglev_cli.errors import SpecError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.pipeline.run import run_spec
from maglev_cli.model.plants import spindle
from maglev_cli.model.plants import unbalance
from maglev_cli.spec import parse_spec
from maglev_cli.synthesis.hinf import hinf_synthesis
from maglev_cli.synthesis.lmi.check import close_uncertainty
from maglev_cli.systems import frequency_response, state_space

SPINDLE = Path(__file__).resolve().parents[1] / "specs" / "spindle.yaml"
W0 = 1200 * 2 * np.pi / 60


def _spec(mutate=None):
    data = yaml.safe_load(SPINDLE.read_text())
    if mutate:
        mutate(data)
    return parse_spec(yaml.safe_dump(data, sort_keys=False))


def test_spec_plant_equals_the_module_assembly():
    """Named-signal interconnection with the auto-wired filter block == output_disturbance_plant (eq. 21, Fig. 4)."""
    spec = _spec()
    gp = build_generalized_plant(spec, build_plant(spec), "r003")
    assert [b.name for b in gp.structure.blocks] == ["delta_unbalance", "performance"]
    assert gp.structure.blocks[0].kind == "real_scalar" and gp.structure.blocks[0].n_w == 8
    zeta = spec.systems["unbalance"].disturbance_filter.zeta
    G = spindle.control_plant(spindle.build({}))
    ref = unbalance.output_disturbance_plant(G, *unbalance.paper_weights(),
                                             unbalance.disturbance_filter(W0, 0.03, zeta=zeta))
    w = np.array([0.1, 10.0, W0 * 0.99, W0, 500.0, 1e4])
    H, Href = frequency_response(gp.system, w), frequency_response(ref, w)
    assert np.max(np.abs(H - Href)) <= 1e-9 * np.max(np.abs(Href))


def test_closed_real_block_is_the_filter_of_eq_26():
    """Closing delta_n on the spec's plant gives z_p = W_p F_delta w with F_delta of eq. (26) (u = 0)."""
    spec = _spec()
    gp = build_generalized_plant(spec, build_plant(spec), "r001")
    f = spec.systems["unbalance"].disturbance_filter
    for delta_n in (-1.0, 0.4, 1.0):
        M = close_uncertainty(gp.system, 8, delta_n * np.eye(8))  # inputs [w; u], outputs [z_p; z_u; e]
        w = W0 * (1 + 0.01 * delta_n) * np.array([0.995, 1.0, 1.004])
        H = frequency_response(M, w)[:4, :4]
        F = unbalance.filter_response(w, W0 * (1 + 0.01 * delta_n), f.zeta, f.kappa)
        Wp = frequency_response(unbalance.paper_weights()[0], w)
        np.testing.assert_allclose(H, Wp * F[None, None, :], rtol=1e-8, atol=1e-10 * np.abs(Wp).max())


def test_design_r_replaces_the_filter_radius():
    spec = _spec()
    gp = build_generalized_plant(spec, build_plant(spec), "r0005")
    gp3 = build_generalized_plant(spec, build_plant(spec), "r003")
    # q = r xi: the uncertainty outputs scale with r (eqs. 25-27, normalized delta).
    Cq5, Cq3 = np.asarray(gp.system.C)[:8], np.asarray(gp3.system.C)[:8]
    np.testing.assert_allclose(Cq3, 6.0 * Cq5, rtol=1e-12)


def test_bad_study_and_filter_input_names_the_key():
    def no_filter(d):
        d["disturbance_study"]["filter"] = "W_p"

    with pytest.raises(SpecError, match="disturbance_study.filter"):
        _spec(no_filter)

    def bad_r(d):
        d["designs"]["r003"]["r"] = 1.5

    with pytest.raises(SpecError, match=r"designs\.r003\.r"):
        _spec(bad_r)

    def no_speed(d):
        del d["systems"]["unbalance"]["disturbance_filter"]["speed_rpm"]

    with pytest.raises(SpecError, match="omega0"):
        _spec(no_speed)

    def real_in_list(d):
        d["uncertainty"].insert(0, {"name": "d", "kind": "real_scalar", "w": "w", "z": "z_p"})

    spec = _spec(real_in_list)
    with pytest.raises(SpecError, match=r"uncertainty\[0\]\.kind"):
        build_generalized_plant(spec, build_plant(spec))


def test_dynamic_multipliers_with_time_varying_delta_is_a_spec_error():
    spec = parse_spec(SMALL.replace("time_varying: false, ", ""))
    with pytest.raises(SpecError, match=r"designs\.dynamic\.time_varying: dynamic multipliers hold for constant"):
        run_spec(spec, "")


def test_unstabilizable_speed_is_a_spec_error(monkeypatch):
    """A speed at which the plant loses stabilizability: the model's check becomes a spec error (exit 2)."""
    monkeypatch.setattr(spindle, "_unstabilizable_modes", lambda A, B, tol=1e-9: [complex(135.4)])
    with pytest.raises(SpecError, match=r"plant\.parameters: spindle at 1200 rpm is not stabilizable"):
        build_plant(_spec())


SMALL = """
name: small_lmi
plant: {tf: {num: [2.0], den: [1.0, 1.0, -2.0]}}
systems:
  W_p: {tf: {num: [0.5, 2.0], den: [1.0, 0.02]}}
  W_u: {gain: 0.1}
  dist: {disturbance_filter: {omega0: 3.0, r: 0.05, zeta: 0.05, kappa: 0.05, channels: 1}}
interconnection:
  exogenous: [w]
  control: [u]
  blocks:
    - {system: plant, input: u, output: yg}
    - {system: dist, input: w, output: d}
    - {system: W_p, input: y, output: z_p}
    - {system: W_u, input: u, output: z_u}
  sums: {y: [yg, d], e: [-y]}
  errors: [z_p, z_u]
  measurements: [e]
uncertainty:
  - {name: perf, kind: complex_full, w: w, z: [z_p, z_u], performance: true}
designs:
  nominal: {method: hinf_lmi}
  robust: {method: robust_lmi, r: 0.1, check_grid: 11}
  dynamic: {method: robust_lmi, r: 0.1, check_grid: 11, time_varying: false, multipliers: dynamic}
"""


def test_lmi_designs_end_to_end_small_problem(tmp_path):
    """hinf_lmi within 2 % of Riccati; robust gamma >= nominal optimum (delta = 0 is in the set); checks pass;
    the stored file is re-analysed by ``maglev analyze`` to the same robust-performance mu."""
    from maglev_cli.pipeline.analyze import analyze_source
    from maglev_cli.pipeline.run import run_design_file

    spec_path = tmp_path / "small.yaml"
    spec_path.write_text(SMALL)
    out = run_design_file(spec_path, tmp_path / "results")
    nominal, robust, dynamic = out.run.designs
    assert out.report_path.is_file()
    # Dynamic multipliers (constant delta) contain the static class: gamma no larger, and re-checked alike.
    assert dynamic.attrs["multipliers"] == "dynamic" and not dynamic.attrs["time_varying"]
    assert dynamic.attrs["gamma_optimal"] <= robust.attrs["gamma_optimal"] * (1 + 1e-3)
    assert dynamic.attrs["check_passed"]
    rows, _ = analyze_source(out.h5_path, "robust/full", lambda _: None)
    assert rows[0]["mu_peak"] == pytest.approx(robust.verification["full"].mu_peak, rel=1e-3)
    assert nominal.attrs["gamma_riccati"] == pytest.approx(nominal.attrs["gamma_optimal"], rel=0.02)
    assert robust.attrs["r"] == pytest.approx(0.1) and nominal.attrs["r"] == pytest.approx(0.05)
    assert robust.gamma >= nominal.attrs["gamma_optimal"] * (1 - 1e-3)
    assert robust.attrs["check_passed"] and robust.attrs["worst_grid_norm"] <= robust.gamma * (1 + 1e-3)
    # The robust design's stored mu (diag(I, I/gamma) M) certifies constant-delta performance at its gamma.
    assert robust.verification["full"].mu_peak <= 1.0 + 1e-3
    # The nominal design is checked against the top-level r = 0.05: its worst grid norm is at least its delta = 0 norm.
    assert nominal.attrs["worst_grid_norm"] >= nominal.attrs["closed_loop_norm"] * (1 - 1e-6)


@pytest.fixture(scope="module")
def riccati_spindle_controller():
    G = spindle.control_plant(spindle.build({}))
    P = unbalance.output_disturbance_plant(G, *unbalance.paper_weights(), unbalance.disturbance_filter(W0, 0.0, zeta=1e-2))
    Pn = state_space(P.A, np.asarray(P.B)[:, 8:], np.asarray(P.C)[8:], np.asarray(P.D)[8:, 8:])
    return G, hinf_synthesis(Pn, 4, 4, check=False).controller


def _settings(**kw):
    base = dict(omega0=W0, zoom=0.05, output=0, drift_r=0.0, drift_period=2.0, t_final=3.0, dt=2e-4,
                eccentricity=1e-5, tilt=0.01, speeds_rpm=np.linspace(0, 10000, 6), W_T=None, parameters={})
    base.update(kw)
    return dstudy.StudySettings(**base)


def test_sensitivity_is_the_inverse_return_difference(riccati_spindle_controller):
    G, K = riccati_spindle_controller
    w = np.array([1.0, W0, 900.0])
    S = dstudy.sensitivity(G, K, w)
    L = np.einsum("abf,bcf->acf", frequency_response(G, w), frequency_response(K, w))
    for k in range(w.size):
        np.testing.assert_allclose(S[:, :, k] @ (np.eye(4) + L[:, :, k]), np.eye(4), atol=1e-9)


def test_constant_frequency_unbalance_reaches_the_frequency_domain_steady_state(riccati_spindle_controller):
    """With r = 0 the simulated gap ends at |H(j w0) v| (H: unbalance -> gaps of the closed loop)."""
    G, K = riccati_spindle_controller
    st = _settings()
    t, y, delta = dstudy.drift_response({}, K, st)
    assert np.all(delta == 0)
    P = spindle.with_unbalance({})
    Gd = state_space(P.A, np.asarray(P.B)[:, 4:], P.C, np.zeros((4, 4)))
    S = dstudy.sensitivity(G, K, np.array([W0]))[:, :, 0]
    v = np.array([1e-5, 0.01, -1e-5j, -0.01j])  # [eps cos, tau cos, eps sin, tau sin] = Re(v e^{j w0 t})
    amp = np.abs(S @ frequency_response(Gd, np.array([W0]))[:, :, 0] @ v)
    tail = t >= t[-1] - 0.5
    assert np.abs(y[0, tail]).max() == pytest.approx(amp[0], rel=0.02)


def test_speed_robustness_small_gain_implies_stability(riccati_spindle_controller):
    G, K = riccati_spindle_controller
    st = _settings()
    w = np.logspace(0, 4, 200)
    out = dstudy.speed_robustness({}, K, st, w)
    assert out["max_real_pole"].shape == (6,)
    assert out["speed_mu_upper_peak"] <= out["speed_small_gain_peak"] * (1 + 1e-6)
    if out["speed_mu_upper_peak"] < 1:  # a sufficient condition: it must not contradict the exact poles
        assert out["stable_all_speeds"]
    # The speed LFT rests on A being affine in the speed (A_g from 1200 and 1201 rpm): the plant rebuilt at
    # 0 and 10000 rpm must equal that extrapolation, and the radius is the largest deviation from 1200 rpm.
    A0, A1 = spindle.spindle_matrices({}).A, spindle.spindle_matrices({"speed_rpm": 1201.0}).A
    for rpm in (0.0, 10000.0):
        np.testing.assert_allclose(spindle.spindle_matrices({"speed_rpm": rpm}).A, A0 + (rpm - 1200.0) * (A1 - A0),
                                   rtol=1e-9, atol=1e-9 * np.abs(A0).max())
    assert out["speed_radius_rpm"] == pytest.approx(8800.0)


@pytest.mark.slow
def test_spindle_study_nominal_and_r003():
    """The paper's study at r = 0.03 (issue targets): LMI vs Riccati within 2 %, gamma rises above the nominal,
    the robust design attenuates more than the nominal one over most of its band, each LMI solve < 2 min."""

    def trim(d):
        d["designs"] = {k: v for k, v in d["designs"].items() if k in ("nominal", "r003")}
        d["disturbance_study"]["n_speeds"] = 6

    spec = _spec(trim)
    run = run_spec(spec, "")
    nominal, robust = run.designs
    assert abs(nominal.attrs["lmi_vs_riccati"]) <= 0.02
    assert robust.gamma > nominal.attrs["gamma_optimal"]
    assert robust.attrs["check_passed"] and robust.attrs["check_zeta"] == 1e-3
    # robust performance met at the paper's zeta = 1e-5 by the mixed-mu upper bound (issue 17: the band grid and
    # the balanced-LMI fallback of synthesis/lmi/check.py), and the lower bound within 5 % of it at the peak
    v = robust.verification["full"]
    assert v.mu_peak <= 1.0 and float(np.max(v.mu_lower)) >= 0.95 * v.mu_peak
    assert robust.studies["disturbance"]["band_fraction_below_nominal"] > 0.5
    for d in run.designs:
        assert d.attrs["lmi_solve_time_s"] < 120.0
        assert d.studies["disturbance"]["stable_all_speeds"]
