"""Monte Carlo robustness: sampled loops against an independent LFT, mu < 1 means no unstable sample, storage.

tests/data/beam_small.yaml: its dk design has robust-performance mu 0.91 (so every sampled loop is stable and
every performance gain below 1, by the main loop theorem), its hinf design robust-stability mu 0.85 and
robust-performance mu 1.2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from maglev_cli import artifacts
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.pipeline.montecarlo import _channels, monte_carlo_stage
from maglev_cli.pipeline.run import run_spec, write_run_files
from maglev_cli.pipeline.runners import LocalPoolRunner
from maglev_cli.spec import parse_spec
from maglev_cli.systems import abcd, frequency_response, lower_lft, poles_of, upper_lft
from maglev_cli.verification.montecarlo import close_loops, evaluate_loops, sample_deltas

SMALL = Path(__file__).parent / "data" / "beam_small.yaml"
MC = "\nmonte_carlo: {samples: 400, seed: 7, chunk: 150}\n"


@pytest.fixture(scope="module")
def small_mc():
    text = SMALL.read_text() + MC
    spec = parse_spec(text)
    run = run_spec(spec, text)
    plant = build_plant(spec)
    return spec, text, run, build_generalized_plant(spec, plant)


def test_mu_below_one_no_unstable_sample_and_gains_below_one(small_mc):
    spec, _, run, _ = small_mc
    dk = next(d for d in run.designs if d.name == "dk")
    rec = dk.studies["monte_carlo"]
    assert dk.verification["full"].mu_peak < 1
    assert rec["full_unstable_fraction"] == 0.0 and rec["full_stable"].all()
    assert rec["full_peak_gain"].shape == (400,)
    assert rec["full_peak_gain_max"] < 1.0  # robust performance: below 1 for every perturbation in the set
    # mu <= beta < 1 bounds the gain by beta for every perturbation of norm up to 1/beta > 1.
    assert rec["full_peak_gain_max"] <= rec["full_mu_peak"] * (1 + 1e-6)
    hinf = next(d for d in run.designs if d.name == "hinf")
    h = hinf.studies["monte_carlo"]
    assert float(np.max(hinf.verification["full"].rs_upper)) < 1 and h["full_unstable_fraction"] == 0.0
    # mu 1.2 > 1: some perturbation of the set has a performance gain above 1, and this seed finds one
    # (above 1, the mu bound no longer bounds the gains: it scales the set instead).
    assert h["full_mu_peak"] > 1 and h["full_peak_gain_max"] > 1


def test_sampled_loops_match_an_independent_lft(small_mc):
    spec, _, run, gp = small_mc
    dk = next(d for d in run.designs if d.name == "dk")
    ch = _channels(gp)
    # Real-constant perturbations: only the radius and sign matter when the all-pass corner is huge.
    deltas = sample_deltas(gp.structure, gp.robust_stability_blocks, 5, 3, (1e9, 1e10))
    loops = close_loops(abcd(gp.system), ch, abcd(dk.controller), deltas)
    n_d = deltas.Ad.shape[1]
    for k in range(5):
        # Far below its corner the all-pass is its DC gain D - C A^-1 B (= sigma r).
        Delta = deltas.Dd[k] - deltas.Cd[k] @ np.linalg.solve(deltas.Ad[k], deltas.Bd[k])
        n_p = Delta.shape[0]
        full = np.zeros((gp.n_w, gp.n_z))
        full[np.ix_(ch["p"], ch["q"])] = Delta
        closed = upper_lft(lower_lft(gp.system, dk.controller, gp.n_y, gp.n_u), full[:n_p, :n_p])
        ref = np.sort_complex(poles_of(closed))
        got = np.sort_complex(np.linalg.eigvals(loops.A[k]))
        # The all-pass adds n_d fast poles near -a; the others are the constant-Delta loop's.
        slow = np.sort_complex(got[np.abs(got) < 1e8])
        assert slow.size == got.size - n_d == ref.size
        # The corner a >= 1e9 rad/s moves a simple slow pole by O(|lambda| / a) relative, but a cluster of m
        # nearly coincident poles (the D-K controller has one near -30..-38 rad/s) by O((|lambda| / a)^(1/m)):
        # the poles are compared loosely, the transfer function (well conditioned away from the axis) tightly.
        np.testing.assert_allclose(slow, ref, rtol=1e-2, atol=1e-6)
        omega = np.logspace(-2, 4, 60)
        n_z = loops.n_z_perf
        s = 1j * omega[:, None, None]
        eye = np.eye(loops.A.shape[1])
        got_f = (loops.C[k][:n_z] @ np.linalg.solve(s * eye - loops.A[k], np.broadcast_to(loops.B[k], (omega.size,)
                 + loops.B[k].shape)) + loops.D[k][:n_z])
        ref_f = np.moveaxis(frequency_response(closed, omega), -1, 0)
        assert got_f.shape == ref_f.shape
        scale = np.abs(ref_f).max()
        np.testing.assert_allclose(got_f, ref_f, rtol=1e-4, atol=1e-6 * scale)


def test_same_samples_whatever_the_chunks_and_runner(small_mc):
    spec, text, run, gp = small_mc
    dk = next(d for d in run.designs if d.name == "dk")
    one = monte_carlo_stage(spec.model_copy(update={"monte_carlo": spec.monte_carlo.model_copy(update={"chunk": 400})}),
                            dk, gp).studies["monte_carlo"]
    pooled = monte_carlo_stage(spec, dk, gp, LocalPoolRunner(2)).studies["monte_carlo"]
    ref = dk.studies["monte_carlo"]
    for key in ("full_peak_gain", "full_max_real_pole", "full_step_peak"):
        np.testing.assert_allclose(one[key], ref[key], rtol=1e-10)
        np.testing.assert_allclose(pooled[key], ref[key], rtol=1e-10)


def test_stored_and_shown(small_mc, tmp_path):
    _, _, run, _ = small_mc
    out = write_run_files(run, tmp_path)
    stored = artifacts.read_result(out.h5_path).design("dk").studies["monte_carlo"]
    assert stored["full_peak_gain"].shape == (400,) and stored["full_unstable_fraction"] == 0.0
    assert list(stored["cases"]) == ["w_perf"]
    html = out.report_path.read_text(encoding="utf-8")
    assert "Monte Carlo (400 samples, seed 7)" in html and "worst peak gain" in html


def test_cases_must_be_performance_inputs():
    from maglev_cli.errors import SpecError

    with pytest.raises(SpecError) as e:
        parse_spec(SMALL.read_text() + "\nmonte_carlo: {samples: 10, cases: [w_add]}\n")
    assert e.value.key_path.startswith("monte_carlo")
