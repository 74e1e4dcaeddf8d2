"""D-K iteration on the beam: the paper's path, automatic D order, recoverable failures."""

from __future__ import annotations

import pytest

from maglev_cli.verification.robustness import verify_controller
from maglev_cli.errors import SynthesisError
from maglev_cli.model.build import build_plant
from maglev_cli.pipeline.run import run_design
from maglev_cli.spec import ReduceSpec
from maglev_cli.synthesis.musyn import dk as dk_module
from maglev_cli.synthesis.musyn.dk import dk_iteration


def _verify(gp):
    return lambda K: verify_controller(gp, K, "full", omega_min=1e-3, omega_max=1e5, points_per_decade=40)


def test_paper_path_first_order_d(beam_spec, beam_gp):
    """Section 5.2: step 1 at gamma = 1.3 (mu > 1, Fig. 7), step 2 with a first-order D below 1 (Fig. 8)."""
    spec, _ = beam_spec
    design = spec.designs["dk"].model_copy(update={"max_iterations": 2})
    its, best, msgs = dk_iteration(beam_gp, design, _verify(beam_gp))
    assert [it.k for it in its] == [1, 2]
    assert its[0].gamma == pytest.approx(1.3)
    assert its[0].mu_peak > 1.0
    assert its[1].d_order == (1, 0)
    assert its[1].mu_peak < 0.92
    assert its[1].controller.nstates == 9 + 2  # plant and weights, plus the D fit and its inverse
    assert best == 1
    assert "max_iterations" in msgs[-1]


def test_auto_order_is_lowest_with_little_mu_cost(beam_spec, beam_gp):
    """d_order: auto takes the lowest order whose next gamma is within 1 % of the best order tried."""
    spec, _ = beam_spec
    auto = spec.designs["dk"].model_copy(update={"max_iterations": 2, "d_order": "auto"})
    its, _, _ = dk_iteration(beam_gp, auto, _verify(beam_gp))
    fixed2 = spec.designs["dk"].model_copy(update={"max_iterations": 2, "d_order": 2})
    its2, _, _ = dk_iteration(beam_gp, fixed2, _verify(beam_gp))
    assert its[1].d_order[0] <= 2
    assert its[1].mu_peak <= its2[1].mu_peak * 1.011


def test_failed_d_fit_falls_back_to_constant_d(beam_spec, beam_gp, monkeypatch):
    spec, _ = beam_spec

    def broken_fit(*args, **kwargs):
        raise SynthesisError("D-scaling fit, block 0: made to fail by the test")

    monkeypatch.setattr(dk_module, "fit_dscalings", broken_fit)
    design = spec.designs["dk"].model_copy(update={"max_iterations": 4})
    its, best, msgs = dk_iteration(beam_gp, design, _verify(beam_gp))
    assert len(its) >= 2
    assert all(it.d_order == (0, 0) for it in its)
    assert any("dynamic D (D orders [1]) failed (D-scaling fit, block 0: made to fail" in m and "constant D" in m
               for m in msgs)
    # Constant scalings minimizing the scaled peak still improve on the first step (mu 1.29).
    assert min(it.mu_peak for it in its) < its[0].mu_peak


def test_failed_k_step_falls_back_to_constant_d(beam_spec, beam_gp, monkeypatch):
    """A K step that fails on the dynamically scaled plant is retried with constant D scalings."""
    spec, _ = beam_spec
    real = dk_module.hinf_synthesis
    calls = {"n": 0}

    def fail_second(P, *args, **kwargs):
        # The automatic order is off here, so every call is a K step.
        calls["n"] += 1
        if calls["n"] == 2:
            raise SynthesisError("no admissible controller (made to fail by the test)")
        return real(P, *args, **kwargs)

    monkeypatch.setattr(dk_module, "hinf_synthesis", fail_second)
    design = spec.designs["dk"].model_copy(update={"max_iterations": 2})
    its, best, msgs = dk_iteration(beam_gp, design, _verify(beam_gp))
    assert len(its) == 2 and its[1].d_order == (0, 0)
    assert any("using constant D" in m for m in msgs)


def test_failed_k_steps_keep_last_good_iteration(beam_spec, beam_gp, monkeypatch):
    spec, _ = beam_spec
    real = dk_module.hinf_synthesis
    calls = {"n": 0}

    def fail_after_first(P, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 1:
            raise SynthesisError("no admissible controller (made to fail by the test)")
        return real(P, *args, **kwargs)

    monkeypatch.setattr(dk_module, "hinf_synthesis", fail_after_first)
    design = spec.designs["dk"].model_copy(update={"max_iterations": 4})
    its, best, msgs = dk_iteration(beam_gp, design, _verify(beam_gp))
    assert len(its) == 1 and best == 0
    assert "keeping iteration 1" in msgs[-1]


def test_destabilizing_reduction_is_reported_not_stored(beam_spec, beam_gp):
    """A reduction order that breaks the loop leaves no reduced controller and says what to change."""
    spec, _ = beam_spec
    design = spec.designs["dk"].model_copy(
        update={"max_iterations": 2, "reduce": ReduceSpec(method="balanced_truncation", order=2), "discretize": None}
    )
    spec2 = spec.model_copy(update={"designs": {"dk": design}, "simulation": None})
    result = run_design(spec2, "dk", beam_gp, build_plant(spec2))
    assert result.reduced is None
    assert "reduced" not in result.verification
    assert any("keeping the full controller" in m and "reduce.order" in m for m in result.messages)


def test_a_worse_step_is_not_the_end(beam_spec, beam_gp):
    """A try that makes mu worse is followed by another variant from the best iteration, and is never kept."""
    import dataclasses

    spec, _ = beam_spec
    real = _verify(beam_gp)
    calls = {"n": 0}

    def verify(K):
        calls["n"] += 1
        v = real(K)
        # the third K step made three times worse (as the 0.94 -> 1.675 step)
        return dataclasses.replace(v, mu_upper=3.0 * v.mu_upper) if calls["n"] == 3 else v

    design = spec.designs["dk"].model_copy(update={"max_iterations": 4})
    its, best, msgs = dk_iteration(beam_gp, design, verify)
    assert its[2].mu_peak > 2.0 * its[1].mu_peak
    assert any("iteration 3" in m and "does not improve on iteration 2" in m and "next try from iteration 2" in m
               for m in msgs)
    assert best != 2 and its[best].mu_peak < 0.92
    assert calls["n"] >= 4 or any("again" in m or "failed" in m for m in msgs)  # another variant was tried
    assert msgs[-1].count("keeping iteration") == 1
