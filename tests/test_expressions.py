"""The spec's expression grammar (maglev_cli/spec/expressions.py): what it reads, what it refuses.

Expected values are Python's own float arithmetic on the same operations
written out by hand (``-(2.0 ** 2)``), not the parser's output.
"""

from __future__ import annotations

import re

import pytest

from maglev_cli.spec.expressions import (MAX_EXPRESSION_DEPTH, ExpressionError, constant_value,
                                         parse_expression)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("4.0e5", 4.0e5),
        ("1/1e-7", 1.0 / 1e-7),
        (".5e+1", 5.0),
        ("-2^2", -(2.0**2)),           # ^ binds tighter than unary minus
        ("2^-1", 0.5),
        ("2^3^2", 2.0 ** (3.0**2)),    # right associative
        ("2**3", 8.0),                 # ** read as ^
        ("(1 + 2) * 3 - 4 / 8", (1 + 2) * 3 - 4 / 8),
        ("1 - 2 - 3", (1 - 2) - 3),     # left associative
        ("8 / 4 / 2", (8 / 4) / 2),
        ("--3", 3.0),
        ("+3", 3.0),
    ],
)
def test_constants(text, expected):
    assert constant_value(parse_expression(text)) == pytest.approx(expected, rel=1e-15)


def test_names_and_evaluation():
    e = parse_expression("ki / (m * 2) - ks^2")
    assert e.names == {"ki", "m", "ks"}
    assert constant_value(e) is None
    assert e.evaluate({"ki": 50.0, "m": 2.0, "ks": 3.0}) == pytest.approx(50.0 / 4.0 - 9.0)


class _Tracer:
    """Records the operators the evaluation applies (the tree is evaluated with the values' own operators)."""

    def __init__(self, log):
        self.log = log

    def __mul__(self, other):
        self.log.append("*")
        return self

    __rmul__ = __mul__

    def __truediv__(self, other):
        self.log.append("/")
        return self

    def __pow__(self, other):
        self.log.append(f"^{other!r}")
        return self

    def __neg__(self):
        self.log.append("neg")
        return self


def test_objects_see_their_operators_and_integer_powers():
    log = []
    parse_expression("-(3 * x / 2)^2").evaluate({"x": _Tracer(log)})
    assert log == ["*", "/", "^2", "neg"]     # the integral exponent 2.0 reaches the object as the int 2


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("", "empty"),
        ("   ", "empty"),
        ("1 +", "ends too early"),
        ("(1 + 2", "ends too early"),
        ("1 2", "unexpected '2' at position 2"),
        ("1)", "unexpected ')'"),
        ("a $ b", "character '$' at position 2"),
        ("sqrt(k)", "function call"),
        ("__import__('os')", "character \"'\""),     # refused while reading the characters
        ("x.y", "character '.'"),
        ("1e999", "not finite"),
        ("(" * (MAX_EXPRESSION_DEPTH + 5) + "1" + ")" * (MAX_EXPRESSION_DEPTH + 5), "nested deeper"),
        ("1" * 600, "longer than"),
    ],
)
def test_refused(text, fragment):
    with pytest.raises(ExpressionError, match=re.escape(fragment)):
        parse_expression(text)


@pytest.mark.parametrize(
    "text, values, fragment",
    [
        ("1 / (m - 2)", {"m": 2.0}, "divides by zero at m = 2.0"),
        ("1 / 0", {}, "divides by zero"),
        ("0^-1", {}, "divides by zero"),
        ("m^0.5", {"m": -4.0}, "not a real number"),
        ("10^m", {"m": 400.0}, "overflows"),
        ("a + b", {"a": 1.0}, "unknown name 'b'"),
    ],
)
def test_evaluation_errors(text, values, fragment):
    with pytest.raises(ExpressionError, match=fragment):
        parse_expression(text).evaluate(values)


def test_uncertain_powers():
    """Only integer constant powers of uncertain names keep an exact LFT."""
    assert parse_expression("m^2 + ks^-1 * 2^0.5").uncertain_powers({"m", "ks"}) == []
    assert "non-integer power 2.5" in parse_expression("m^2.5").uncertain_powers({"m"})[0]
    assert "(k)" in parse_expression("(m + 1)^k").uncertain_powers({"m"})[0]
    assert parse_expression("c^k").uncertain_powers({"m"}) == []   # no uncertain base
