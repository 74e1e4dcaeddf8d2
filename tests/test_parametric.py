"""Uncertain parameters -> LFT: closed at sampled values, the LFT must equal the model rebuilt there.

Independent checks: the rebuilt model is the builder evaluated with plain
numbers (no LFT code involved), and where a closed form exists (the transfer
function of eq. (5) of the ball paper, 1/(c + h delta)) it is used directly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from maglev_cli.errors import ModelError
from maglev_cli.model.parametric import UncertainParameter, close_delta_channels, parametric_lft
from maglev_cli.systems import frequency_response, state_space

OMEGA = np.logspace(-2, 4, 60)
RNG = np.random.default_rng(12345)


def _rebuilt(builder, values):
    A, B, C, D = (np.asarray(x, dtype=float) for x in builder(values))
    return state_space(A, B, C, D)


def _assert_matches_builder(lft, builder, fixed=None, n_random=6):
    """Closed LFT vs builder at the corners, the middle and random points (relative 1e-9 on the response)."""
    K = len(lft.parameters)
    corners = [np.array(c, float) for c in np.ndindex(*(2,) * K)]
    points = [2 * c - 1 for c in corners] + [np.zeros(K)] + [RNG.uniform(-1, 1, K) for _ in range(n_random)]
    for d in points:
        values = {p.name: p.value(x) for p, x in zip(lft.parameters, d)}
        got = frequency_response(lft.close(values), OMEGA)
        ref = frequency_response(_rebuilt(builder, {**(fixed or {}), **values}), OMEGA)
        err = np.abs(got - ref).max() / np.abs(ref).max()
        assert err < 1e-9, (d, err)


# ----------------------------------------------------------------------------- parameters


def test_parameter_forms():
    """range, percent and deviation give the same normalized form p = c + h delta (arithmetic by hand)."""
    p = UncertainParameter("M", 1.04, deviation=0.0725)
    assert (p.center, p.half_range, p.low, p.high) == pytest.approx((1.04, 0.0725, 0.9675, 1.1125))
    q = UncertainParameter("R", 24.8, percent=1.0)
    assert (q.low, q.high) == pytest.approx((24.552, 25.048))
    a = UncertainParameter("L", 0.859, range=(0.782, 0.936))
    assert a.center == pytest.approx(0.859) and a.half_range == pytest.approx(0.077)
    asym = UncertainParameter("k", 2.0, range=(1.0, 4.0))
    assert asym.center == 2.5 and asym.delta_of(2.0) == pytest.approx(-1 / 3) and asym.value(1.0) == 4.0


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({}, "exactly one"),
        ({"percent": 5.0, "deviation": 1.0}, "exactly one"),
        ({"range": (2.0, 1.0)}, "lo < hi"),
        ({"range": (2.0, 3.0)}, "outside its range"),
        ({"percent": -1.0}, "percent"),
        ({"deviation": 0.0}, "deviation"),
    ],
)
def test_parameter_rejects_bad_ranges(kwargs, fragment):
    with pytest.raises(ModelError, match=fragment):
        UncertainParameter("m", 1.0, **kwargs)


# ----------------------------------------------------------------------------- affine dependence


def test_affine_repetition_is_rank_of_first_order_term():
    """A = A0 + p A1: the minimal repetition is rank(A1) (Morton's affine LFT); here 2 and 3."""
    A0 = RNG.normal(size=(4, 4)) - 3 * np.eye(4)
    A1 = RNG.normal(size=(4, 2)) @ RNG.normal(size=(2, 4))
    B0, B1 = RNG.normal(size=(4, 2)), np.zeros((4, 2))
    B1[0, 0] = 1.0
    C0 = RNG.normal(size=(1, 4))
    C1 = RNG.normal(size=(1, 4))

    def builder(p):
        # a and b used anywhere, also with numpy arrays and numpy scalars.
        return A0 + p["a"] * A1, B0 + B1 * p["b"], C0 + np.float64(0.5) * p["b"] * C1, np.zeros((1, 2))

    params = [UncertainParameter("a", 1.0, percent=30), UncertainParameter("b", -2.0, range=(-3.0, 0.5))]
    lft = parametric_lft(builder, params)
    # rank of the first-order term of b: [B1; C1-part] has rank 2 (column 0 of B, the row of C).
    expected_b = np.linalg.matrix_rank(np.block([[np.zeros((4, 4)), B1], [0.5 * C1, np.zeros((1, 2))]]))
    assert lft.repetitions == {"a": np.linalg.matrix_rank(A1), "b": expected_b} == {"a": 2, "b": 2}
    _assert_matches_builder(lft, builder)


def test_lft_channels_come_first_with_real_blocks():
    def builder(p):
        return [[-p["a"]]], [[1.0]], [[1.0]], [[0.0]]

    lft = parametric_lft(builder, [UncertainParameter("a", 2.0, deviation=0.5)])
    assert (lft.system.ninputs, lft.system.noutputs, lft.n_delta) == (2, 2, 1)
    assert [(b.name, b.kind, b.n_w, b.n_z) for b in lft.blocks] == [("delta_a", "real_scalar", 1, 1)]
    assert lft.structure.n_w == 1
    # delta = 0 is the middle of the range: 1/(s + 2).
    np.testing.assert_allclose(frequency_response(lft.center, OMEGA)[0, 0], 1 / (1j * OMEGA + 2.0), rtol=1e-12)
    np.testing.assert_allclose(
        frequency_response(close_delta_channels(lft.system, lft.blocks, [1.0]), OMEGA)[0, 0],
        1 / (1j * OMEGA + 2.5), rtol=1e-12,
    )


# ----------------------------------------------------------------------------- inverse dependence


def test_inverse_mass_is_one_real_block_with_closed_form_N():
    """1/(c + h delta) = 1/c - (h/c^2) delta (1 + (h/c) delta)^-1: the block's own feedback is N = -h/c.

    For a single channel, N is invariant under the channel scaling, so it can be
    read off the LFT.  The ball paper's numbers: c = 1.04, h = 7.25e-2.
    """

    def builder(p):
        return [[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0 / p["M"]]], [[1.0, 0.0]], [[0.0]]

    lft = parametric_lft(builder, [UncertainParameter("M", 1.04, deviation=7.25e-2)])
    assert lft.repetitions == {"M": 1}
    assert lft.system.D[0, 0] == pytest.approx(-7.25e-2 / 1.04, rel=1e-12)
    _assert_matches_builder(lft, builder)


def test_ball_rows_divided_by_mass_need_one_copy_each():
    """Eq. (5) of the ball paper with Ki, Kx, M (and L, R) uncertain: one repetition each.

    Checked against the closed form G = -Ki / ((M s^2 - Kx)(L s + R)), not the builder.
    """

    def builder(p):
        M, Kx, Ki, L, R = p["M"], p["Kx"], p["Ki"], p["L"], p["R"]
        return [[0, 1, 0], [Kx / M, 0, -Ki / M], [0, 0, -R / L]], [[0], [0], [1 / L]], [[1, 0, 0]], [[0]]

    params = [
        UncertainParameter("Ki", 25.7, deviation=11.6),
        UncertainParameter("Kx", 6.27e3, deviation=8.90e2),
        UncertainParameter("M", 1.04, deviation=7.25e-2),
        UncertainParameter("L", 0.859, range=(0.782, 0.936)),
        UncertainParameter("R", 24.76, range=(24.5, 25.0)),
    ]
    lft = parametric_lft(builder, params)
    assert lft.repetitions == {"Ki": 1, "Kx": 1, "M": 1, "L": 1, "R": 1}
    s = 1j * OMEGA
    for d in [np.zeros(5), np.ones(5), -np.ones(5), RNG.uniform(-1, 1, 5), RNG.uniform(-1, 1, 5)]:
        v = {p.name: p.value(x) for p, x in zip(params, d)}
        G = -v["Ki"] / ((v["M"] * s**2 - v["Kx"]) * (v["L"] * s + v["R"]))
        got = frequency_response(lft.close(v), OMEGA)[0, 0]
        assert np.abs(got - G).max() / np.abs(G).max() < 1e-9


# ----------------------------------------------------------------------------- repeated appearances


@pytest.mark.parametrize(
    "builder, expected",
    [
        # a on the diagonal twice: rank 2 first-order term.
        (lambda p: ([[-p["a"], 0.0], [0.0, -p["a"]]], [[1.0], [1.0]], [[1.0, 1.0]], [[0.0]]), 2),
        # a twice in one row: rank 1.
        (lambda p: ([[-p["a"], p["a"] - 1.0], [0.0, -3.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]]), 1),
        # a^2: second-degree polynomial needs two copies.
        (lambda p: ([[-(p["a"] ** 2)]], [[1.0]], [[1.0]], [[0.0]]), 2),
        # a in A and again as 1/a in C: degree 1 + 1.
        (lambda p: ([[-p["a"]]], [[1.0]], [[1.0 / p["a"]]], [[0.0]]), 2),
        # a and 1/a in the same row, (a - 1/a): a rational function of degree 2.
        (lambda p: ([[-p["a"] - 1.0 / p["a"]]], [[1.0]], [[1.0]], [[0.0]]), 2),
    ],
)
def test_repeated_appearances(builder, expected):
    """Minimal repetitions: rank of the affine term, or the degree of the rational function of delta."""
    lft = parametric_lft(builder, [UncertainParameter("a", 2.0, percent=25)])
    assert lft.repetitions == {"a": expected}
    _assert_matches_builder(lft, builder)


def test_product_of_two_parameters_and_fixed_values():
    """x' = -(a b / c) x + u with c certain; one copy of a and one of b."""

    def builder(p):
        return [[-p["a"] * p["b"] / p["c"]]], [[1.0]], [[1.0]], [[0.0]]

    params = [UncertainParameter("a", 2.0, percent=40), UncertainParameter("b", 3.0, deviation=1.0)]
    lft = parametric_lft(builder, params, fixed={"c": 1.5})
    assert lft.repetitions == {"a": 1, "b": 1}
    _assert_matches_builder(lft, builder, fixed={"c": 1.5})


def test_close_by_physical_values_with_asymmetric_range():
    def builder(p):
        return [[-p["k"]]], [[1.0]], [[1.0]], [[0.0]]

    lft = parametric_lft(builder, [UncertainParameter("k", 2.0, range=(1.0, 4.0))])
    H = frequency_response(lft.close({"k": 2.0}), OMEGA)[0, 0]  # the nominal, delta = -1/3
    np.testing.assert_allclose(H, 1 / (1j * OMEGA + 2.0), rtol=1e-12)
    H = frequency_response(lft.close(normalized={"k": -1.0}), OMEGA)[0, 0]
    np.testing.assert_allclose(H, 1 / (1j * OMEGA + 1.0), rtol=1e-12)
    with pytest.raises(ModelError, match="unknown uncertain parameter"):
        lft.close({"q": 1.0})


# ----------------------------------------------------------------------------- bad input


def test_mass_range_through_zero_names_the_parameter():
    def builder(p):
        return [[0.0]], [[1.0 / p["M"]]], [[1.0]], [[0.0]]

    with pytest.raises(ModelError, match=r"'M'.*M = 0\b"):
        parametric_lft(builder, [UncertainParameter("M", 1.0, range=(-0.5, 2.0))])
    with pytest.raises(ModelError, match=r"middle of the range.*'M'"):
        parametric_lft(builder, [UncertainParameter("M", 0.0, range=(-1.0, 1.0))])


def test_denominator_of_two_parameters_through_zero():
    def builder(p):
        return [[-1.0]], [[1.0 / (p["a"] - p["b"])]], [[1.0]], [[0.0]]

    params = [UncertainParameter("a", 2.0, deviation=1.0), UncertainParameter("b", 0.5, deviation=1.0)]
    with pytest.raises(ModelError, match=r"'a', 'b'"):
        parametric_lft(builder, params)
    # Disjoint ranges are fine.
    ok = [UncertainParameter("a", 3.0, deviation=1.0), UncertainParameter("b", 0.5, deviation=1.0)]
    _assert_matches_builder(parametric_lft(builder, ok), builder)


@pytest.mark.parametrize(
    "builder, fragment",
    [
        (lambda p: ([[math.sqrt(p["a"])]], [[1.0]], [[1.0]], [[0.0]]), "float"),
        (lambda p: ([[np.sqrt(p["a"])]], [[1.0]], [[1.0]], [[0.0]]), r"\+ - \* /"),
        (lambda p: ([[p["a"] ** 0.5]], [[1.0]], [[1.0]], [[0.0]]), "non-integer power"),
        (lambda p: ([[p["a"] if p["a"] > 0 else 0.0]], [[1.0]], [[1.0]], [[0.0]]), "branches"),
        (lambda p: ([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), "does not depend"),
        (lambda p: ([[-1.0, 0.0]], [[1.0]], [[1.0]], [[0.0]]), "inconsistent matrix sizes"),
        (lambda p: state_space([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), "returned a system"),
    ],
)
def test_builders_that_are_not_lfts(builder, fragment):
    with pytest.raises(ModelError, match=fragment):
        parametric_lft(builder, [UncertainParameter("a", 2.0, percent=10)])


def test_duplicate_and_clashing_names():
    def builder(p):
        return [[-p["a"]]], [[1.0]], [[1.0]], [[0.0]]

    a = UncertainParameter("a", 2.0, percent=10)
    with pytest.raises(ModelError, match="distinct"):
        parametric_lft(builder, [a, a])
    with pytest.raises(ModelError, match="both as fixed and as uncertain"):
        parametric_lft(builder, [a], fixed={"a": 1.0})


# ----------------------------------------------------------------------------- LTI forms with uncertain parameters
# (maglev_cli/model/lti.py: the spec's forms realized with + - * /). The reference at each point is
# the form evaluated with numbers and realized by the numeric path (systems.transfer_function,
# zero_pole_gain, corner_form: python-control / cascaded sections), or a closed form.

_FORM_CASES = {
    "tf": ({"tf": {"num": ["ki"], "den": ["m", 0, "-ks"]}},
           {"m": {"nominal": 2.0, "percent": 10}, "ks": {"nominal": 4.0e5, "range": [3.5e5, 4.5e5]},
            "ki": {"nominal": 50.0, "percent": 10}}),
    "ss": ({"ss": {"A": [[0, 1], ["ks/m", "-c/m"]], "B": [[0], ["ki/m"]], "C": [[1, 0]], "D": [[0]]}},
           {"m": {"nominal": 2.0, "percent": 10}, "ks": {"nominal": 4.0e5, "percent": 10},
            "ki": {"nominal": 50.0, "deviation": 5.0}, "c": 30.0}),
    "zpk": ({"zpk": {"gain": "k", "zeros": ["-a"], "poles": ["-b", "-1±2j", "-b*a"]}},
            {"k": {"nominal": 3.0, "percent": 20}, "a": {"nominal": 5.0, "range": [4.0, 7.0]},
             "b": {"nominal": 10.0, "percent": 30}}),
    # The beam paper's K1 (eq. 19, specs/beam.yaml): roots from 0.1 to 1247 rad/s, gain 7e9; one pole uncertain.
    "zpk_eq19": ({"zpk": {"gain": "k", "zeros": [-84.4, -38.0, -35.0, -30.0, -18.0, -1.81, "-0.697±28.8j"],
                          "poles": ["-p", -23.8, -0.10, "-603.7±466.9j", "-42.7±17.1j", "-0.397±28.1j"]}},
                 {"k": {"nominal": -7.31e9, "percent": 10}, "p": {"nominal": 1247.0, "percent": 20}}),
    "corners": ({"corners": {"gain": "g", "zeros": ["wz"], "poles": ["wp", 1000.0]}, "factor": "g/2"},
                {"g": {"nominal": 4.0, "percent": 10}, "wz": {"nominal": 20.0, "percent": 25},
                 "wp": {"nominal": 2.0, "range": [1.0, 3.0]}}),
    "second_order": ({"second_order": {"omega_n": "wn", "zeta": "z", "gain": "g^2"}},
                     {"wn": {"nominal": 100.0, "percent": 10}, "z": {"nominal": 0.1, "range": [0.05, 0.2]},
                      "g": 2.0}),
    "gain": ({"gain": [["a", 0], [1, "a*b - 1"]]},
             {"a": {"nominal": 2.0, "percent": 50}, "b": {"nominal": -1.0, "deviation": 0.5}}),
}


def _form_lft(case):
    from maglev_cli.model.lti import parametric_system
    from maglev_cli.spec.plant import PlantSpec

    form, parameters = _FORM_CASES[case]
    plant = PlantSpec.model_validate({**form, "parameters": parameters})
    uncertain = {k: UncertainParameter(k, plant.nominal_values[k], **v.bounds()) for k, v in plant.uncertain.items()}
    fixed = {k: v for k, v in plant.nominal_values.items() if k not in uncertain}
    return plant, parametric_system(plant, "plant", uncertain, fixed), fixed


@pytest.mark.parametrize("case", sorted(_FORM_CASES))
def test_forms_lft_equals_the_form_rebuilt_at_corners_and_random_points(case):
    from maglev_cli.model.lti import lti_system

    plant, lft, fixed = _form_lft(case)
    K = len(lft.parameters)
    points = [2 * np.array(c, float) - 1 for c in np.ndindex(*(2,) * K)] + [RNG.uniform(-1, 1, K) for _ in range(6)]
    for d in points:
        values = {p.name: p.value(x) for p, x in zip(lft.parameters, d)}
        got = frequency_response(lft.close(values), OMEGA)
        ref = frequency_response(lti_system(plant, "plant", {**fixed, **values}), OMEGA)
        err = np.abs(got - ref).max() / np.abs(ref).max()
        assert err < 1e-9, (case, d, err)


def test_amb_tf_lft_matches_the_closed_form_with_one_copy_each():
    """ki / (m s^2 - ks): m, ks, ki each enter once (m x'' = ks x + ki i), so one repetition each."""
    _, lft, _ = _form_lft("tf")
    assert lft.repetitions == {"m": 1, "ks": 1, "ki": 1}
    s = 1j * OMEGA
    for d in [np.array(c, float) * 2 - 1 for c in np.ndindex(2, 2, 2)] + [RNG.uniform(-1, 1, 3) for _ in range(4)]:
        v = {p.name: p.value(x) for p, x in zip(lft.parameters, d)}
        expected = v["ki"] / (v["m"] * s**2 - v["ks"])
        np.testing.assert_allclose(frequency_response(lft.close(v), OMEGA)[0, 0], expected, rtol=1e-9)


def test_amb_axis_spec_plant_lft_matches_the_model_at_corners():
    """specs/amb_axis.yaml: ks and ki uncertain (+-10 %) become delta_ks, delta_ki ahead of Delta_I, Delta_perf."""
    from pathlib import Path

    from maglev_cli.model.build import build_generalized_plant, build_plant
    from maglev_cli.model.parametric import close_delta_channels
    from maglev_cli.spec import load_spec

    spec, _ = load_spec(Path(__file__).resolve().parents[1] / "specs" / "amb_axis.yaml")
    plant = build_plant(spec)
    assert [(b.name, b.n_w) for b in plant.real_blocks] == [("delta_ks", 1), ("delta_ki", 1)]
    m = spec.plant.nominal_values["m"]
    s = 1j * OMEGA
    for dks, dki in [(-1, -1), (-1, 1), (1, -1), (1, 1), (0.3, -0.7)]:
        ks, ki = 4.0e5 * (1 + 0.1 * dks), 50.0 * (1 + 0.1 * dki)   # the spec's nominal +- 10 %
        closed = close_delta_channels(plant.interconnection_system, plant.real_blocks, [dks, dki])
        np.testing.assert_allclose(frequency_response(closed, OMEGA)[0, 0], ki / (m * s**2 - ks), rtol=1e-9)
    np.testing.assert_allclose(frequency_response(plant.system, OMEGA)[0, 0], 50.0 / (m * s**2 - 4.0e5), rtol=1e-9)
    P = build_generalized_plant(spec, plant)
    assert [b.name for b in P.structure.blocks] == ["delta_ks", "delta_ki", "Delta_I", "Delta_perf"]
    assert [b.kind for b in P.structure.blocks] == ["real_scalar", "real_scalar", "complex_scalar", "complex_scalar"]


def test_form_parameter_repeated_where_needed():
    """1/m on a rank-2 pattern (diag(c, k) / m) needs two copies of delta_m (Morton's rank argument); k once."""
    from maglev_cli.model.lti import lti_system, parametric_system
    from maglev_cli.spec.plant import PlantSpec

    plant = PlantSpec.model_validate({
        "ss": {"A": [["-c/m", 0], [0, "-k/m"]], "B": [[1, 0], [0, 1]], "C": [[1, 1]], "D": [[0, 0]]},
        "parameters": {"m": {"nominal": 2.0, "percent": 20}, "k": {"nominal": 8.0, "percent": 30}, "c": 3.0}})
    params = {n: UncertainParameter(n, plant.nominal_values[n], **plant.uncertain[n].bounds()) for n in ("m", "k")}
    lft = parametric_system(plant, "plant", params, {"c": 3.0})
    assert lft.repetitions == {"m": 2, "k": 1}
    for d in [np.array(c, float) * 2 - 1 for c in np.ndindex(2, 2)] + [RNG.uniform(-1, 1, 2) for _ in range(4)]:
        v = {p.name: p.value(x) for p, x in zip(lft.parameters, d)}
        ref = frequency_response(lti_system(plant, "plant", {"c": 3.0, **v}), OMEGA)
        np.testing.assert_allclose(frequency_response(lft.close(v), OMEGA), ref, rtol=1e-9, atol=1e-12)
