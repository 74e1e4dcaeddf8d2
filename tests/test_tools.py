"""``maglev mu`` (mu of a constant matrix) and ``maglev reduce`` (a given system or reference controller).

Expected values are independent of the mu code: the rank-one closed forms (complex scalars: mu = sum |a_i||b_i|,
Packard and Doyle 1993, "The complex structured singular value", Automatica 29(1), sec. 3; real scalars: the
linear program 1/mu = min max|delta_i| s.t. sum delta_i c_i = 1, whose dual gives mu = min_x sum |Re c_i + x Im c_i|,
Young 1994, Automatica 30(12)), one full block (sigma_max) and one repeated complex scalar (spectral radius)
(Packard and Doyle 1993, sec. 3; Skogestad and Postlethwaite 2005, ch. 8), a repeated real structure solved by
eliminating delta_1 from det(I - M Delta) = 0 (written out below), and for the reduction python-control's
Gramian-based Hankel singular values on a well-conditioned system and the theory's error bounds.
"""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
from typer.testing import CliRunner

from maglev_cli.cli import app
from maglev_cli.errors import SpecError
from maglev_cli.pipeline.tools import matrix_mu, mu_command, reduce_command, structure_of
from maglev_cli.spec.analysis import ReduceSystemSpec, parse_analysis_spec, parse_blocks

from .conftest import BEAM_SPEC

runner = CliRunner()


def _mu(M, blocks):
    return matrix_mu(np.asarray(M, dtype=complex), structure_of(parse_blocks(blocks)))


def test_rank_one_complex_scalars_from_a_spec(tmp_path):
    # M = a b^T with a = [2, -1], b = [1, 1]: mu over diagonal complex Delta is |2| + |-1| = 3 (Packard & Doyle 1993)
    spec = tmp_path / "m.yaml"
    spec.write_text("name: rank_one\nmatrix: [[2, 2], [-1, -1]]\nblocks: c1, c1\n")
    out = tmp_path / "m.json"
    res = runner.invoke(app, ["mu", str(spec), "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert "upper bound  3 " in res.output and "lower bound  3 " in res.output
    rec = json.loads(out.read_text())
    assert rec["upper"] == pytest.approx(3, rel=1e-6) and rec["lower"] == pytest.approx(3, rel=1e-6)
    # the destabilizing Delta: |delta_i| = 1/3 and det(I - M Delta) = 0
    deltas = [complex(*b["delta"][0][0]) for b in rec["blocks"]]
    assert np.allclose(np.abs(deltas), 1 / 3)
    assert abs(np.linalg.det(np.eye(2) - np.array([[2, 2], [-1, -1]]) @ np.diag(deltas))) < 1e-12


def test_rank_one_real_scalars_against_the_dual_closed_form():
    rng = np.random.default_rng(3)
    for _ in range(3):
        a = rng.standard_normal(3) + 1j * rng.standard_normal(3)
        b = rng.standard_normal(3) + 1j * rng.standard_normal(3)
        c = np.conj(b) * a
        # mu = min_x sum |Re c_i + x Im c_i|: convex piecewise linear, its minimum at a breakpoint
        exact = min(np.sum(np.abs(c.real + x * c.imag)) for x in -c.real / c.imag)
        r = _mu(np.outer(a, np.conj(b)), "r1,r1,r1")
        # rank one: the D,G bound is exact (Young 1994); the real lower bound is a local search, within 1e-3 here
        assert r.upper == pytest.approx(exact, rel=1e-5)
        assert exact * (1 - 1e-3) <= r.lower <= exact * (1 + 1e-9)
        assert r.complex_upper == pytest.approx(np.sum(np.abs(c)), rel=1e-5)  # the complex mu of the same matrix


def test_repeated_real_block_against_elimination():
    # Delta = diag(d1, d2, d2), real. det(I - M Delta) = a(d2) + d1 b(d2) (affine in d1, quadratic in d2), so a real
    # root needs d1 = -a/b real: Im(a conj(b)) = 0, a real quartic in d2. mu = 1 / min max(|d1|, |d2|) over its roots.
    M = np.array([[1 + 1j, 2, 0.5], [-1, 0.3j, 1], [0.2, -0.7, 1 - 2j]])

    def det(d1, d2):
        return np.linalg.det(np.eye(3) - M @ np.diag([d1, d2, d2]))

    xs = np.linspace(-2, 2, 7)
    pa = np.polyfit(xs, [det(0, x) for x in xs], 2)
    pb = np.polyfit(xs, [det(1, x) - det(0, x) for x in xs], 2)
    best = np.inf
    for root in np.roots(np.imag(np.polymul(pa, np.conj(pb)))):
        if abs(root.imag) < 1e-9:
            d2 = root.real
            d1 = (-np.polyval(pa, d2) / np.polyval(pb, d2)).real
            best = min(best, max(abs(d1), abs(d2)))
    exact = 1 / best
    r = _mu(M, "r1 r2")
    assert r.lower == pytest.approx(exact, rel=1e-6)
    assert r.upper >= exact * (1 - 1e-9)  # a valid bound; the D,G bound is not tight here (gap shown)
    d = r.block_deltas()
    assert np.allclose(d[1], d[1][0, 0] * np.eye(2)) and abs(d[1][0, 0].imag) < 1e-12


def test_full_block_and_repeated_scalar_from_files(tmp_path):
    rng = np.random.default_rng(5)
    M = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
    np.save(tmp_path / "M.npy", M)
    full = mu_command(None, tmp_path / "M.npy", "f3")
    assert full.upper == pytest.approx(np.linalg.norm(M, 2), rel=1e-8)
    assert full.lower == pytest.approx(np.linalg.norm(M, 2), rel=1e-8)
    (tmp_path / "M.csv").write_text("\n".join(", ".join(f"{float(v.real)!r}{float(v.imag):+.17g}j" for v in row) for row in M))
    rep = mu_command(None, tmp_path / "M.csv", "c3")
    rho = np.max(np.abs(np.linalg.eigvals(M)))
    assert rep.lower == pytest.approx(rho, rel=1e-6) and rep.upper == pytest.approx(rho, rel=1e-4)


def test_mixed_structure_is_certified():
    rng = np.random.default_rng(8)
    M = rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4))
    r = _mu(M, "r1,c1,f2x2")
    assert 0 < r.lower <= r.upper <= np.linalg.norm(M, 2) * (1 + 1e-9)
    assert r.singularity < 1e-10
    assert np.linalg.norm(r.delta, 2) == pytest.approx(1 / r.lower, rel=1e-9)
    assert abs(r.block_deltas()[0][0, 0].imag) < 1e-12  # the real block's delta is real
    # D-scaled sigma_max is a valid upper bound too: the reported bound is no worse than the complex one
    assert r.upper <= r.complex_upper * (1 + 1e-9)


@pytest.mark.parametrize("args, key", [
    (["--matrix", "{m}", "--blocks", "c1,c1"], "blocks"),          # 3x3 matrix, 2x2 structure
    (["--matrix", "{m}", "--blocks", "x3"], "--blocks[0]"),        # unknown letter
    (["--matrix", "{m}", "--blocks", "c1x2,c1"], "--blocks[0]"),   # a scalar block is square
    (["--matrix", "{m}"], "--blocks"),                             # no blocks
])
def test_bad_mu_input_exits_2_naming_the_key(tmp_path, args, key):
    np.save(tmp_path / "M.npy", np.eye(3))
    res = runner.invoke(app, ["mu"] + [a.format(m=tmp_path / "M.npy") for a in args])
    assert res.exit_code == 2, res.output
    assert f"error: {key}:" in res.output


def test_bad_matrix_spec_names_the_key():
    with pytest.raises(SpecError) as e:
        from maglev_cli.spec.analysis import MatrixMuSpec

        parse_analysis_spec("matrix: [[1, 2], [3]]\nblocks: c1,c1\n", MatrixMuSpec)
    assert e.value.key_path == "matrix"


# --------------------------------------------------------------------------- reduce


def _system_spec(tmp_path, order_line=""):
    # four real stable poles, a well-conditioned system on which the Gramian route (python-control) is accurate
    text = ("name: four_poles\nzpk: {gain: 40.0, zeros: [-3.0], poles: [-1.0, -2.0, -5.0, -10.0]}\n" + order_line)
    path = tmp_path / "sys.yaml"
    path.write_text(text)
    return path


def test_reduce_system_spec_hsv_and_error_bounds(tmp_path):
    path = _system_spec(tmp_path)
    sys = control.ss(control.zpk([-3.0], [-1.0, -2.0, -5.0, -10.0], 40.0))
    ref = np.sort(control.hankel_singular_values(sys))[::-1]  # python-control: sqrt(eig(P Q))
    only = reduce_command(path, None, None, None)
    np.testing.assert_allclose(only.hsv, ref, rtol=1e-8)
    assert only.reduction is None
    bt = reduce_command(path, 2, "balanced", None).reduction
    # balanced truncation: sigma_3 <= ||G - G_2|| <= 2 (sigma_3 + sigma_4) (Glover 1984; Enns 1984)
    assert bt.order == 2 and bt.error_bound == pytest.approx(2 * (ref[2] + ref[3]), rel=1e-8)
    assert ref[2] * (1 - 1e-3) <= bt.error_on_grid <= bt.error_bound
    hk = reduce_command(path, 3, "hankel", None).reduction
    # Glover's Hankel-norm approximation with its optimal feedthrough: error exactly sigma_4
    assert hk.error_on_grid == pytest.approx(ref[3], rel=1e-3)
    rs = reduce_command(path, 2, "residualize", None).reduction
    assert abs(rs.system.dcgain() - sys.dcgain()) < 1e-9 * abs(sys.dcgain())  # residualization keeps the DC gain


def test_reduce_keeps_an_unstable_pole_whole(tmp_path):
    # an unstable pole at +0.5 is kept whole (hsv inf) and counts in the order; the stable part is reduced
    path = tmp_path / "u.yaml"
    path.write_text("name: unstable\nzpk: {gain: 10.0, zeros: [-4.0], poles: [0.5, -1.0, -3.0, -20.0]}\n")
    r = reduce_command(path, 2, "balanced", None)
    assert np.isinf(r.hsv[0]) and np.all(np.isfinite(r.hsv[1:]))
    red = r.reduction
    assert red.order == 2 and red.n_unstable == 1
    poles = np.linalg.eigvals(np.asarray(red.system.A))
    assert np.min(np.abs(poles - 0.5)) < 1e-9 and np.sum(poles.real > 0) == 1
    assert red.error_bound == pytest.approx(2 * np.sum(r.hsv[2:]), rel=1e-9)  # the two discarded stable values


def test_reduce_reference_of_a_design_spec_cli(tmp_path):
    out = tmp_path / "k1r.yaml"
    res = runner.invoke(app, ["reduce", str(BEAM_SPEC), "--reference", "K1", "--order", "7", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "9 states" in res.output and "a-priori error bound" in res.output and "mu peak: given" in res.output
    # the written spec reads back as a reduce spec with the reduced system's response
    s = parse_analysis_spec(out.read_text(), ReduceSystemSpec)
    from maglev_cli.model.lti import lti_system

    red = lti_system(s, "")
    full = reduce_command(BEAM_SPEC, 7, None, "K1")
    assert red.nstates == 7
    w = np.logspace(-1, 4, 50)
    np.testing.assert_allclose(red(1j * w).ravel(), full.reduction.system(1j * w).ravel(), rtol=1e-9)
    # the reduced controller must stay within the a-priori bound of the given one
    assert np.max(np.abs(full.system(1j * w).ravel() - red(1j * w).ravel())) <= full.reduction.error_bound


def test_reduce_errors_exit_2(tmp_path):
    path = _system_spec(tmp_path)
    for args, key in [(["--order", "9"], "--order"), (["--order", "2", "--method", "magic"], "--method"),
                      (["--reference", "K1"], "--reference")]:
        res = runner.invoke(app, ["reduce", str(path)] + args)
        assert res.exit_code == 2 and f"error: {key}:" in res.output, res.output
    res = runner.invoke(app, ["reduce", str(BEAM_SPEC)])  # two references: name one
    assert res.exit_code == 2 and "--reference" in res.output
