"""Uncertain parameters in LTI-form plants and dynamic uncertainty by name: errors and wiring.

The wiring of each named form (maglev_cli/model/dynamic_uncertainty.py) is
checked against its defining equation, evaluated directly with numpy on the
frequency grid: the generalized plant's open-loop entries (u -> z_Delta,
w_Delta -> y) and the plant u -> y with Delta closed at a real delta.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from maglev_cli.errors import SpecError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.spec import parse_spec
from maglev_cli.systems import frequency_response, upper_lft

OMEGA = np.logspace(-1, 4, 40)
S = 1j * OMEGA
G = 1.0 / (S + 3.0)                                     # plant tf [1], [1, 3]
W = 0.2 * (1 + S / 10.0) / (1 + S / 100.0)              # weight corners gain 0.2, zero 10, pole 100


def _spec(kind: str, extra: str = "") -> str:
    return textwrap.dedent(f"""\
        name: t
        plant: {{tf: {{num: [1.0], den: [1.0, 3.0]}}}}
        systems:
          W: {{corners: {{gain: 0.2, zeros: [10.0], poles: [100.0]}}}}
        interconnection:
          exogenous: [r]
          control: [u]
          blocks:
            - {{system: plant, input: u, output: y}}
          sums:
            e: [r, -y]
          errors: [y]
          measurements: [e]
        uncertainty:
          - {{name: D, kind: {kind}, weight: W{extra}}}
          - {{name: P, kind: complex_scalar, w: r, z: y, performance: true}}
        designs:
          h: {{method: hinf_riccati}}
        """)


def _generalized(text: str):
    spec = parse_spec(text)
    return build_generalized_plant(spec, build_plant(spec))


# kind -> (u -> z_D, w_D -> y, perturbed plant at delta); the definitions in the README's table.
_FORMS = {
    "input_multiplicative": (1.0, G * W, lambda d: G * (1 + W * d)),
    "inverse_input_multiplicative": (1.0, -G * W, lambda d: G / (1 + W * d)),
    "output_multiplicative": (G, W, lambda d: (1 + W * d) * G),
    "inverse_output_multiplicative": (G, -W, lambda d: G / (1 + W * d)),
    "additive": (1.0, W, lambda d: G + W * d),
}


@pytest.mark.parametrize("kind", sorted(_FORMS))
def test_named_forms_are_wired_as_their_equations(kind):
    P = _generalized(_spec(kind))
    assert P.input_names == ("w_D", "r", "u") and P.output_names == ("z_D", "y", "e")
    assert [(b.name, b.kind) for b in P.structure.blocks] == [("D", "complex_scalar"), ("P", "complex_scalar")]
    H = frequency_response(P.system, OMEGA)             # (outputs, inputs, freq)
    u_to_z, w_to_y, perturbed = _FORMS[kind]
    np.testing.assert_allclose(H[0, 2], np.broadcast_to(u_to_z, OMEGA.shape), rtol=1e-10)
    np.testing.assert_allclose(H[1, 0], w_to_y, rtol=1e-10)
    for delta in (0.7, -0.4):
        closed = frequency_response(upper_lft(P.system, np.array([[delta]])), OMEGA)   # [r, u] -> [y, e]
        np.testing.assert_allclose(closed[0, 1], perturbed(delta), rtol=1e-10)


def test_named_form_equals_hand_wiring():
    """The amb_axis way of writing it by hand (W on the w side) gives the same generalized plant."""
    hand = textwrap.dedent("""\
        name: t
        plant: {tf: {num: [1.0], den: [1.0, 3.0]}}
        systems:
          W: {corners: {gain: 0.2, zeros: [10.0], poles: [100.0]}}
        interconnection:
          exogenous: [w_D, r]
          control: [u]
          blocks:
            - {system: plant, input: up, output: y}
            - {system: W, input: w_D, output: d}
          sums:
            up: [u, d]
            z_D: [u]
            e: [r, -y]
          errors: [z_D, y]
          measurements: [e]
        uncertainty:
          - {name: D, kind: complex_scalar, w: w_D, z: z_D}
          - {name: P, kind: complex_scalar, w: r, z: y, performance: true}
        designs:
          h: {method: hinf_riccati}
        """)
    a = frequency_response(_generalized(_spec("input_multiplicative", ", at: u")).system, OMEGA)
    b = frequency_response(_generalized(hand).system, OMEGA)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize(
    "kind, extra, key, fragment",
    [
        ("input_multiplicative", ", w: r", "uncertainty[0]", "wired automatically"),
        ("complex_scalar", ", w: r, z: y", "uncertainty[0]", "only for the named kinds"),
    ],
)
def test_named_form_spec_errors(kind, extra, key, fragment):
    with pytest.raises(SpecError, match=fragment) as err:
        parse_spec(_spec(kind, extra))
    assert err.value.key_path == key


def test_named_form_needs_a_weight():
    text = _spec("additive").replace(", weight: W", "")
    with pytest.raises(SpecError, match="needs weight") as err:
        parse_spec(text)
    assert err.value.key_path == "uncertainty[0]"


@pytest.mark.parametrize(
    "change, key, fragment",
    [
        (lambda t: t.replace("weight: W", "weight: V"), "uncertainty[0].weight", "not a name in systems"),
        (lambda t: t.replace("weight: W", "weight: W, at: e"), "uncertainty[0].at", "not an input"),
        (lambda t: t.replace("weight: W", "weight: W, system: W"), "uncertainty[0].system", "exactly one"),
        (lambda t: t.replace("W: {corners: {gain: 0.2, zeros: [10.0], poles: [100.0]}}",
                             "W: {gain: [[1.0, 0.0], [0.0, 1.0]]}"), "uncertainty[0].weight", "does not fit"),
    ],
)
def test_named_form_wiring_errors(change, key, fragment):
    spec = parse_spec(change(_spec("input_multiplicative")))
    with pytest.raises(SpecError, match=fragment) as err:
        build_generalized_plant(spec, build_plant(spec))
    assert err.value.key_path == key


def test_output_form_at_must_be_the_output():
    spec = parse_spec(_spec("output_multiplicative", ", at: e"))
    with pytest.raises(SpecError, match="not the output") as err:
        build_generalized_plant(spec, build_plant(spec))
    assert err.value.key_path == "uncertainty[0].at"


# ----------------------------------------------------------------------------- parameters in LTI forms


def _amb(tf: str = '{num: ["ki"], den: ["m", 0, "-ks"]}', parameters: str | None = None, systems: str = "") -> str:
    parameters = parameters or "{m: 2.0, ks: {nominal: 4.0e+5, percent: 10}, ki: 50.0}"
    return textwrap.dedent(f"""\
        name: t
        plant:
          tf: {tf}
          parameters: {parameters}
        systems:
          W: {{gain: 1.0}}
        {systems}
        interconnection:
          exogenous: [r]
          control: [u]
          blocks:
            - {{system: plant, input: u, output: y}}
            - {{system: W, input: y, output: z}}
          sums:
            e: [r, -y]
          errors: [z]
          measurements: [e]
        uncertainty:
          - {{name: P, kind: complex_scalar, w: r, z: z, performance: true}}
        designs:
          h: {{method: hinf_riccati}}
        """)


@pytest.mark.parametrize(
    "text, key, fragment",
    [
        (_amb(tf='{num: ["kk"], den: ["m", 0, "-ks"]}'), "plant.tf.num[0]", "unknown name 'kk'"),
        (_amb(tf='{num: ["ki/(m-2)"], den: ["m", 0, "-ks"]}'), "plant.tf.num[0]", "divides by zero at ki = 50.0, m = 2.0"),
        (_amb(tf='{num: ["ki"], den: ["ks^0.5", 0, -1]}'), "plant.tf.den[0]", "non-integer power 0.5"),
        (_amb(parameters="{m: {nominal: 1.0, range: [-1.0, 2.0]}, ks: 4.0e+5, ki: 50.0}"), "plant.parameters.m",
         "zero"),
        (_amb(parameters="{m: 2.0, ks: 4.0e+5, ki: 50.0, x: {nominal: 1.0, percent: 5}}"), "plant.parameters.x",
         "does not depend"),
        (_amb().replace("W: {gain: 1.0}", 'W: {gain: "ks"}'), "systems.W", "uncertain plant parameter 'ks'"),
        (_amb().replace("W: {gain: 1.0}", 'W: {gain: "q"}'), "systems.W.gain", "unknown name 'q'"),
    ],
)
def test_parameter_errors_name_the_key(text, key, fragment):
    spec = parse_spec(text)
    with pytest.raises(SpecError, match=fragment) as err:
        build_generalized_plant(spec, build_plant(spec))
    assert err.value.key_path == key


@pytest.mark.parametrize(
    "text, key, fragment",
    [
        (_amb(tf='{num: ["ki*/m"], den: ["m", 0, "-ks"]}'), "plant.tf.num[0]", "unexpected '/'"),
        (_amb(tf='{num: ["sqrt(ki)"], den: ["m", 0, "-ks"]}'), "plant.tf.num[0]", "function call"),
        (_amb(parameters="{m: {nominal: 2.0, percent: 10, range: [1.0, 3.0]}, ks: 1.0, ki: 1.0}"),
         "plant.parameters.m", "exactly one"),
        (_amb(parameters="{2m: 1.0, m: 2.0, ks: 1.0, ki: 1.0}"), "plant.parameters", "not a parameter name"),
        (_amb().replace("  parameters:", "  uncertain_parameters: {q: {percent: 5}}\n  parameters:"), "plant",
         "not a name in plant.parameters"),
    ],
)
def test_parse_errors_name_the_key(text, key, fragment):
    with pytest.raises(SpecError, match=fragment) as err:
        parse_spec(text)
    assert err.value.key_path == key


def test_dict_parameters_refused_for_physical_models():
    text = textwrap.dedent("""\
        name: t
        plant: {model: flexible_beam, parameters: {m: {nominal: 5.8, percent: 10}}}
        designs:
          l: {method: loop_shaping}
        """)
    with pytest.raises(SpecError, match="uncertain_parameters.m"):
        parse_spec(text)


def test_uncertain_parameters_key_and_certain_names_in_weights():
    """uncertain_parameters works for an LTI plant as for models; weights may use the certain parameters."""
    text = _amb(parameters="{m: 2.0, ks: 4.0e+5, ki: 50.0}").replace(
        "  parameters:", "  uncertain_parameters: {ki: {deviation: 5.0}}\n  parameters:").replace(
        "W: {gain: 1.0}", 'W: {gain: "m / 4"}')
    spec = parse_spec(text)
    plant = build_plant(spec)
    assert [b.name for b in plant.real_blocks] == ["delta_ki"]
    P = build_generalized_plant(spec, plant)
    assert P.input_names[0] == "w_delta_ki" and P.structure.blocks[0].kind == "real_scalar"
    # W = m / 4 = 0.5: z = 0.5 y, so r -> z at delta = 0 is 0.5 * (-1) * 0 + ... : read the static gain u -> z.
    H = frequency_response(upper_lft(P.system, np.zeros((1, 1))), OMEGA)   # [r, u] -> [z, e]
    np.testing.assert_allclose(H[0, 1], 0.5 * 50.0 / (2.0 * S**2 - 4.0e5), rtol=1e-9)


def test_constant_expressions_become_numbers_at_parse():
    spec = parse_spec(_amb().replace("W: {gain: 1.0}", 'W: {gain: "1/4e2", factor: "2^3"}'))
    assert spec.systems["W"].gain == pytest.approx(1 / 400) and spec.systems["W"].factor == 8.0


@pytest.mark.parametrize("kind", sorted(_FORMS))
def test_named_forms_with_uncertain_parameters_on_amb_axis(kind):
    """specs/amb_axis.yaml with each named form: P closed at (delta_ks, delta_ki, Delta_I) = (0.5, -1, 0.3)
    equals the perturbed plant written out: ks, ki at nominal (1 + 0.1 delta), W_I from its corners."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "specs" / "amb_axis.yaml").read_text()
    text = text.replace("kind: input_multiplicative, weight: W_I, at: u", f"kind: {kind}, weight: W_I")
    spec = parse_spec(text)
    P = build_generalized_plant(spec, build_plant(spec))
    assert P.input_names == ("w_delta_ks", "w_delta_ki", "w_Delta_I", "w_perf", "u")
    H = frequency_response(upper_lft(P.system, np.diag([0.5, -1.0, 0.3])), OMEGA)   # [w_perf, u] -> [z_perf, e]
    ks, ki = 4.0e5 * (1 + 0.1 * 0.5), 50.0 * (1 - 0.1)
    G_amb = ki / (2.0 * S**2 - ks)
    c = spec.systems["W_I"].corners                      # W_I written out from the spec's corner form
    W_I = c.gain * np.prod([1 + S / z for z in c.zeros], axis=0) / np.prod([1 + S / p for p in c.poles], axis=0)
    perturbed = {
        "input_multiplicative": G_amb * (1 + W_I * 0.3),
        "output_multiplicative": (1 + W_I * 0.3) * G_amb,
        "additive": G_amb + W_I * 0.3,
        "inverse_input_multiplicative": G_amb / (1 + W_I * 0.3),
        "inverse_output_multiplicative": G_amb / (1 + W_I * 0.3),
    }[kind]
    np.testing.assert_allclose(H[1, 1], -perturbed, rtol=1e-9)     # e = -(x + w_perf)


def test_plant_with_parameters_for_an_lti_plant():
    """The AMB plant with ks changed (the simulation cases' use): ki / (m s^2 - ks) at the new ks."""
    from maglev_cli.model.build import plant_with_parameters

    spec = parse_spec(_amb())
    G1 = plant_with_parameters(spec, {"ks": 3.0e5, "m": 2.5})
    np.testing.assert_allclose(frequency_response(G1, OMEGA)[0, 0], 50.0 / (2.5 * S**2 - 3.0e5), rtol=1e-9)
    with pytest.raises(SpecError, match="unknown parameter") as err:
        plant_with_parameters(spec, {"mass": 1.0}, key="simulation.cases.c.parameters")
    assert err.value.key_path == "simulation.cases.c.parameters.mass"


def test_two_named_forms_on_one_input_compose_in_list_order():
    """Input-multiplicative D1 then D2 at u: G (1 + W d2)(1 + W d1), checked at (d1, d2) = (0.6, -0.3)."""
    text = _spec("input_multiplicative", ", at: u").replace(
        "  - {name: P,", "  - {name: D2, kind: input_multiplicative, weight: W, at: u}\n  - {name: P,")
    P = _generalized(text)
    assert P.input_names == ("w_D", "w_D2", "r", "u")
    closed = frequency_response(upper_lft(P.system, np.diag([0.6, -0.3])), OMEGA)   # [r, u] -> [y, e]
    np.testing.assert_allclose(closed[0, 1], G * (1 + W * 0.6) * (1 - W * 0.3), rtol=1e-10)


def test_simulation_case_changes_a_parameter_of_an_lti_plant():
    """A simulation case may change a named parameter of an LTI-form plant: the poles of
    ki / (m s^2 - ks) move to +-sqrt(ks / m) (closed form)."""
    import pathlib

    import yaml

    from maglev_cli.pipeline.stages import simulation_plants

    data = yaml.safe_load((pathlib.Path(__file__).resolve().parents[1] / "specs" / "amb_axis.yaml").read_text())
    data["simulation"] = {"t_final": 0.05, "reference": 1e-5,
                          "cases": {"nominal": {}, "stiff": {"parameters": {"ks": 4.4e5}}}}
    spec = parse_spec(yaml.safe_dump(data))
    plants = simulation_plants(spec, build_plant(spec).system)
    m = spec.plant.nominal_values["m"]
    for case, ks in (("nominal", spec.plant.nominal_values["ks"]), ("stiff", 4.4e5)):
        poles = np.sort(np.linalg.eigvals(plants[case].A).real)
        np.testing.assert_allclose(poles, [-np.sqrt(ks / m), np.sqrt(ks / m)], rtol=1e-9)
