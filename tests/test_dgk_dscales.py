"""D-G-K steps store their D and G scalings per iteration (iterations/<k>/dscales) and the report draws them.

The problem is test_dgk's mass-spring loop (one real block, one full performance block). The stored D fit is
checked against the fitted systems' own frequency response evaluated by python-control (independent of
systems.py), and the G record against the sign rule of the realized [p; q] pair: g = Re(j q / p).
"""

from __future__ import annotations

import h5py
import numpy as np

from maglev_cli.artifacts.analysis_io import read_dscales, write_dscales
from maglev_cli.report import figures
from maglev_cli.spec import DKIterationDesign
from maglev_cli.synthesis.musyn.dgk import dgk_step
from maglev_cli.synthesis.musyn.dk import dk_iteration
from tests.test_dgk import _mass_spring, _verify


def test_dgk_step_record_matches_its_fitted_systems():
    gp = _mass_spring()
    design = DKIterationDesign(method="dk_iteration", max_iterations=1, d_order=1, scalings="dg")
    its, _, _ = dk_iteration(gp, design, _verify(gp))
    step = dgk_step(gp, its[0].controller, its[0].verification, [1])
    rec = step.dscales_record()
    F = step.omega.size
    assert rec.data.shape == rec.fit.shape == rec.g_fit.shape == (2, F)
    np.testing.assert_allclose(rec.data[-1], 1.0) and np.testing.assert_allclose(rec.fit[-1], 1.0)
    D = step.d_systems[0][0]
    w = step.omega[:: max(F // 20, 1)]
    ref = np.array([abs(complex(np.squeeze(D(1j * x)))) for x in w])  # python-control's own evaluation
    np.testing.assert_allclose(rec.fit[0, :: max(F // 20, 1)], ref, rtol=1e-9)
    pq = step.g_systems[0]
    g_ref = []
    for x in w:
        p, q = np.asarray(pq(1j * x)).reshape(-1)[:2]
        g_ref.append((1j * q / p).real)
    np.testing.assert_allclose(rec.g_fit[0, :: max(F // 20, 1)], g_ref, rtol=1e-6, atol=1e-9)
    assert np.all(rec.g_fit[1] == 0)  # the complex (performance) block has no G
    assert rec.orders == step.d_order and rec.g_orders[0] == step.g_orders[0]


def test_dgk_iterations_carry_dscales_through_the_file_and_the_figure(tmp_path):
    gp = _mass_spring()
    design = DKIterationDesign(method="dk_iteration", max_iterations=2, d_order=1, scalings="dg")
    its, _, msgs = dk_iteration(gp, design, _verify(gp))
    dgk = [it for it in its if it.dscales is not None and it.dscales.g_fit is not None]
    assert dgk, msgs  # the second try was a D-G-K step and stored its scalings
    rec = dgk[0].dscales
    with h5py.File(tmp_path / "d.h5", "w") as f:
        write_dscales(f.create_group("dscales"), rec)
    with h5py.File(tmp_path / "d.h5") as f:
        back = read_dscales(f["dscales"])
    np.testing.assert_array_equal(back.g_fit, rec.g_fit)
    np.testing.assert_array_equal(back.data, rec.data)
    assert back.g_orders == rec.g_orders and back.orders == rec.orders
    assert figures.gscales_figure(its, ("delta_k", "perf"), "G", 60) is not None
    assert figures.dscales_figure(its, ("delta_k", "perf"), "D", 60) is not None


def test_figures_take_iterations_on_different_grids():
    """Each iteration's grid is refined around its own peaks (the ball's have 429 and 411 points): both figures
    draw records of different lengths."""
    from types import SimpleNamespace

    from maglev_cli.results import DScalesRecord

    its = []
    for k, F in ((2, 50), (3, 41)):
        w = np.logspace(-1, 2, F)
        g = np.vstack([0.3 * np.arctan(w), np.zeros(F)])
        its.append(SimpleNamespace(k=k, dscales=DScalesRecord(w, np.vstack([1 + w, np.ones(F)]),
                                                              np.vstack([1 + w, np.ones(F)]), (1, 0), g, (2, 0))))
    assert figures.gscales_figure(its, ("delta", "perf"), "G", 60) is not None
    assert figures.dscales_figure(its, ("delta", "perf"), "D", 60) is not None
