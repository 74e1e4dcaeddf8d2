"""The AMB study's table (maglev_cli/studies/amb_disturbance_report.py): the design damping and the re-check at check_zeta."""

from __future__ import annotations

from maglev_cli.studies.amb_disturbance_report import _table


def test_table_shows_the_damping_and_the_recheck_beside_gamma():
    attrs = {"method": "robust_lmi", "r": 0.01, "zeta": 1e-5, "gamma": 50.02, "gamma_optimal": float("nan"),
             "rp_mu_upper": 0.9471, "rp_mu_lower": 0.9466, "check_zeta": 1e-3, "check_zeta_worst_grid_norm": 47.123,
             "check_zeta_rp_mu_upper": 0.9649, "check_zeta_rp_mu_lower": 0.9648}
    html = _table({"r001": {"_attrs": attrs}, "nominal": {"_attrs": {"method": "hinf_lmi", "zeta": 1e-5}}})
    assert "re-check at check_zeta" in html and "zeta" in html
    assert "0.001, 47.123, 0.9649 / 0.9648" in html  # the attrs as formatted in the row
    assert html.count("<tr") == 3  # header and two designs; the nominal design has no re-check cell content
