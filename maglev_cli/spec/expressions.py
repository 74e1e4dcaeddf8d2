"""A small, safe expression grammar for spec values: numbers, names, ``+ - * / ^`` and parentheses.

Spec entries such as ``tf: {num: ["ki"], den: ["m", 0, "-ks"]}`` are
expressions over named plant parameters. The grammar (``^`` binds tighter
than unary minus, so ``-x^2`` is ``-(x^2)``; ``**`` is read as ``^``)::

    expr   := term (("+" | "-") term)*
    term   := unary (("*" | "/") unary)*
    unary  := ("+" | "-") unary | power
    power  := atom ("^" unary)?          (right associative)
    atom   := NUMBER | NAME | "(" expr ")"

Why our own parser and not ``eval`` or ``ast.literal_eval``: ``eval`` runs
arbitrary code, and ``literal_eval`` accepts no names. Python's ``ast`` module
could parse the text, but its tree holds every Python construct (calls,
attributes, comparisons) that we would have to refuse one by one; a grammar
of five rules accepts exactly the arithmetic the LFT extraction can express
(:mod:`maglev_cli.model.parametric`: ``+ - * /`` and integer powers) and
nothing else. Pure Python, no numpy: the spec layer imports no numerics.

Evaluation uses the values' own operators, so the same tree evaluates to a
float for numbers and to an LFT scalar for uncertain parameters.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Mapping

#: Longest expression text accepted (characters) and deepest nesting (parentheses and unary signs).
MAX_EXPRESSION_LENGTH = 500
MAX_EXPRESSION_DEPTH = 40

_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<op>\*\*|[-+*/^()]))"
)


class ExpressionError(ValueError):
    """An expression that cannot be read or evaluated (the message says where and why)."""


@dataclass(frozen=True)
class Expression:
    """A parsed expression.

    Attributes
    ----------
    text : str
        The text as written.
    tree : tuple
        ``("num", value)``, ``("name", name)``, ``("neg", a)`` or ``(op, a, b)``
        with ``op`` one of ``+ - * / ^``.
    names : frozenset of str
        The names the expression uses.
    """

    text: str
    tree: tuple
    names: frozenset

    def evaluate(self, values: Mapping[str, Any]) -> Any:
        """Value of the expression with ``values`` for its names.

        Parameters
        ----------
        values : mapping of str to number or number-like
            A value for every name in :attr:`names`; numbers give a float,
            objects with arithmetic operators (LFT scalars) give such an object.

        Returns
        -------
        float or object
            The value (a float when every value is a number).

        Raises
        ------
        ExpressionError
            An unknown name, a division by zero, a power that is not a real
            number (negative base, fractional exponent) or a result that is
            not finite.
        """
        missing = sorted(self.names - set(values))
        if missing:
            raise ExpressionError(f"unknown name{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))} "
                                  f"in {self.text!r}")
        try:
            out = _eval(self.tree, values)
        except ZeroDivisionError:
            raise ExpressionError(f"{self.text!r} divides by zero{_where(self.names, values)}") from None
        except OverflowError:
            raise ExpressionError(f"{self.text!r} overflows{_where(self.names, values)}") from None
        if isinstance(out, complex):
            raise ExpressionError(f"{self.text!r} is not a real number{_where(self.names, values)} "
                                  "(a negative number to a fractional power)")
        if isinstance(out, (int, float)):
            out = float(out)
            if not math.isfinite(out):
                raise ExpressionError(f"{self.text!r} is not finite{_where(self.names, values)}")
        return out

    def uncertain_powers(self, uncertain: set[str] | frozenset[str]) -> list[str]:
        """Powers that the exact LFT cannot express: an uncertain base to a non-integer or uncertain exponent.

        Parameters
        ----------
        uncertain : set of str
            Names of the uncertain parameters.

        Returns
        -------
        list of str
            One description per offending power (empty when the expression is rational in them).
        """
        out: list[str] = []
        _powers(self.tree, frozenset(uncertain), out)
        return out


def _where(names, values) -> str:
    shown = ", ".join(f"{n} = {values[n]!r}" for n in sorted(names) if isinstance(values.get(n), (int, float)))
    return f" at {shown}" if shown else ""


def _eval(node: tuple, values: Mapping[str, Any]) -> Any:
    kind = node[0]
    if kind == "num":
        return node[1]
    if kind == "name":
        return values[node[1]]
    if kind == "neg":
        return -_eval(node[1], values)
    a, b = _eval(node[1], values), _eval(node[2], values)
    if kind == "+":
        return a + b
    if kind == "-":
        return a - b
    if kind == "*":
        return a * b
    if kind == "/":
        return a / b
    # "^": integral float exponents as int, so an LFT scalar sees an integer power
    if isinstance(b, float) and b.is_integer():
        b = int(b)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if a == 0 and b < 0:
            raise ZeroDivisionError
        return float(a) ** b
    return a ** b


def _names(node: tuple) -> frozenset:
    if node[0] == "num":
        return frozenset()
    if node[0] == "name":
        return frozenset([node[1]])
    return frozenset().union(*(_names(n) for n in node[1:]))


def _powers(node: tuple, uncertain: frozenset, out: list[str]) -> None:
    if node[0] in ("num", "name"):
        return
    for child in node[1:]:
        _powers(child, uncertain, out)
    if node[0] == "^" and _names(node[1]) & uncertain:
        exp = node[2]
        if _names(exp):
            out.append(f"an uncertain base to the power of an expression with names ({', '.join(sorted(_names(exp)))})")
        else:
            value = _eval(exp, {})
            if not float(value).is_integer():
                out.append(f"an uncertain base to the non-integer power {value:g}")


def parse_expression(text: str) -> Expression:
    """Parse expression text.

    Parameters
    ----------
    text : str
        For example ``"-ks"``, ``"ki / m"``, ``"2*zeta*wn"``, ``"(1 + 1e-3)^2"``.

    Returns
    -------
    Expression
        The parsed expression.

    Raises
    ------
    ExpressionError
        Empty text, text longer than :data:`MAX_EXPRESSION_LENGTH`, nesting
        deeper than :data:`MAX_EXPRESSION_DEPTH`, a character that is not part
        of the grammar, or a syntax error (the message shows the position).
    """
    if not isinstance(text, str):
        raise ExpressionError(f"an expression must be text, got {type(text).__name__}")
    if len(text) > MAX_EXPRESSION_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_EXPRESSION_LENGTH} characters")
    if not text.strip():
        raise ExpressionError("empty expression")
    parser = _Parser(text)
    tree = parser.expr(0)
    if parser.peek() is not None:
        parser.fail("unexpected")
    return Expression(text, tree, _names(tree))


def constant_value(expression: Expression) -> float | None:
    """The value of an expression without names, or None when it has names.

    Parameters
    ----------
    expression : Expression
        A parsed expression.

    Returns
    -------
    float or None
        Its value (``"1/1e-7"`` gives 1e7), None if it uses names.

    Raises
    ------
    ExpressionError
        If the constant divides by zero or is not a finite real number.
    """
    if expression.names:
        return None
    return float(expression.evaluate({}))


class _Parser:
    """Recursive descent over the token list; depth-limited so no input reaches Python's recursion limit."""

    def __init__(self, text: str):
        self.text = text
        self.tokens: list[tuple[str, str, int]] = []
        pos = 0
        while pos < len(text):
            if text[pos:].strip() == "":
                break
            m = _TOKEN.match(text, pos)
            if not m:
                bad = text[pos:].lstrip()[:1]
                at = len(text) - len(text[pos:].lstrip())
                raise ExpressionError(
                    f"{text!r}: character {bad!r} at position {at} is not part of an expression "
                    "(numbers, names, + - * / ^ and parentheses)"
                )
            kind = m.lastgroup
            self.tokens.append((kind, m.group(kind), m.start(kind)))
            pos = m.end()
        self.i = 0

    def peek(self) -> tuple[str, str, int] | None:
        return self.tokens[self.i] if self.i < len(self.tokens) else None

    def fail(self, what: str):
        tok = self.peek()
        if tok is None:
            raise ExpressionError(f"{self.text!r}: the expression ends too early")
        raise ExpressionError(f"{self.text!r}: {what} {tok[1]!r} at position {tok[2]}")

    def take_op(self, *ops: str) -> str | None:
        tok = self.peek()
        if tok is not None and tok[0] == "op" and (tok[1] in ops or (tok[1] == "**" and "^" in ops)):
            self.i += 1
            return "^" if tok[1] == "**" else tok[1]
        return None

    def expr(self, depth: int) -> tuple:
        node = self.term(depth)
        while (op := self.take_op("+", "-")) is not None:
            node = (op, node, self.term(depth))
        return node

    def term(self, depth: int) -> tuple:
        node = self.unary(depth)
        while (op := self.take_op("*", "/")) is not None:
            node = (op, node, self.unary(depth))
        return node

    def unary(self, depth: int) -> tuple:
        if depth > MAX_EXPRESSION_DEPTH:
            raise ExpressionError(f"{self.text[:60]!r}...: nested deeper than {MAX_EXPRESSION_DEPTH} levels")
        op = self.take_op("+", "-")
        if op == "-":
            return ("neg", self.unary(depth + 1))
        if op == "+":
            return self.unary(depth + 1)
        return self.power(depth)

    def power(self, depth: int) -> tuple:
        base = self.atom(depth)
        if self.take_op("^") is not None:
            return ("^", base, self.unary(depth + 1))
        return base

    def atom(self, depth: int) -> tuple:
        tok = self.peek()
        if tok is None:
            self.fail("")
        kind, value, _ = tok
        if kind == "num":
            self.i += 1
            number = float(value)
            if not math.isfinite(number):
                raise ExpressionError(f"{self.text!r}: number {value} is not finite")
            return ("num", number)
        if kind == "name":
            self.i += 1
            if self.take_op("(") is not None:
                raise ExpressionError(f"{self.text!r}: {value}(...) is a function call; only + - * / ^ are allowed "
                                      "(declare a derived quantity such as sqrt(k) as its own parameter)")
            return ("name", value)
        if self.take_op("(") is not None:
            node = self.expr(depth + 1)
            if self.take_op(")") is None:
                self.fail("expected ')' instead of") if self.peek() is not None else self.fail("")
            return node
        self.fail("unexpected")
        raise AssertionError  # pragma: no cover - fail always raises
