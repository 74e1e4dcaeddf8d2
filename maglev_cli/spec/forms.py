"""LTI forms of the spec: ``ss``, ``tf``, ``zpk``, ``corners``, ``second_order``, ``gain``, ``disturbance_filter``.

Pure data: each form checks its own numbers (exactly one form per system,
roots readable, one damping given); turning a form into a system is the
model's job (:func:`maglev_cli.model.lti.lti_system`).

Every number of the forms ``ss``, ``tf``, ``zpk``, ``corners``,
``second_order`` and ``gain`` (and ``factor``) may be an expression
(:data:`Value`, grammar in :mod:`maglev_cli.spec.expressions`): an expression
without names is replaced by its value here (``"1/1e-7"`` -> 1e7); one with
names (``"ki/m"``) is kept as text and evaluated where the plant's parameters
are known (:mod:`maglev_cli.model.lti`). :func:`form_entries` lists a form's
entries with their key paths.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Iterator

from pydantic import BeforeValidator, Field, field_validator, model_validator

from maglev_cli.spec.base import StrictModel
from maglev_cli.spec.expressions import constant_value, parse_expression


def check_value(value: Any) -> float | str:
    """Accept a number or an expression as a form entry.

    Parameters
    ----------
    value : number or str
        A number, or expression text (numbers, names, ``+ - * / ^``, parentheses).

    Returns
    -------
    float or str
        The number (a constant expression evaluated), or the expression text when it uses names.

    Raises
    ------
    ValueError
        A boolean, another type, a non-finite number or an expression that does not parse.
    """
    if isinstance(value, bool):
        raise ValueError("expected a number or an expression, got a boolean (YAML reads unquoted yes, no, on, off, "
                         "true, false as booleans: quote a parameter of that name)")
    if isinstance(value, (int, float)):
        number = float(value)
        if not math.isfinite(number):
            raise ValueError(f"{value} is not a finite number")
        return number
    if isinstance(value, str):
        constant = constant_value(parse_expression(value))
        return constant if constant is not None else value.strip()
    raise ValueError(f"expected a number or an expression, got {type(value).__name__}")


#: A form entry: a number or an expression over named parameters (kept as text when it has names).
Value = Annotated[float | str, BeforeValidator(check_value)]
#: A matrix of form entries (a list of rows).
ValueMatrix = list[list[Value]]


def parse_complex(value: Any) -> list[complex]:
    """Parse one root entry of a ``zpk`` form.

    Parameters
    ----------
    value : number, [re, im] or str
        A real number, ``[re, im]``, ``"a+bj"`` (``i`` is read as ``j``) or
        ``"a±bj"`` / ``"a+-bj"`` for a conjugate pair.

    Returns
    -------
    list of complex
        One root, or the two roots of a pair.

    Raises
    ------
    ValueError
        If ``value`` is none of these (a boolean, text that is not a number).
    """
    roots = _parse_root(value)
    if not all(math.isfinite(r.real) and math.isfinite(r.imag) for r in roots):
        raise ValueError(f"root {value!r} is not finite")
    return roots


def parse_root_or_expression(value: Any) -> list[complex | str]:
    """Parse one root entry of a ``zpk`` form: a root as :func:`parse_complex` reads it, or a real expression.

    Parameters
    ----------
    value : number, [re, im] or str
        A root (see :func:`parse_complex`) or an expression for a real root (``"-ks/m"``).

    Returns
    -------
    list of complex or str
        The root(s); an expression with names stays text.

    Raises
    ------
    ValueError
        If ``value`` is neither a root nor an expression.
    """
    try:
        return list(parse_complex(value))
    except ValueError as exc:
        if not isinstance(value, str):
            raise
        try:
            return [check_value(value)]
        except ValueError as exc2:
            raise ValueError(f"{exc}; as an expression: {exc2}") from None


def _parse_root(value: Any) -> list[complex]:
    if isinstance(value, bool):
        raise ValueError("a root must be a number, not a boolean")
    if isinstance(value, (int, float)):
        return [complex(value)]
    if isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value):
        return [complex(value[0], value[1])]
    if isinstance(value, str):
        text = value.replace(" ", "").replace("i", "j")
        for pm in ("±", "+-"):
            if pm in text:
                re_part, im_part = text.split(pm, 1)
                imag = float(im_part.rstrip("j"))
                real = float(re_part) if re_part else 0.0
                return [complex(real, imag), complex(real, -imag)]
        try:
            return [complex(text)]
        except ValueError:
            pass
    raise ValueError(f"cannot read {value!r} as a root: use a number, [re, im], 'a+bj' or 'a±bj' for a pair")


class StateSpaceForm(StrictModel):
    """``A, B, C, D`` matrices (lists of rows); entries may be expressions."""

    A: ValueMatrix = Field(default_factory=list)
    B: ValueMatrix = Field(default_factory=list)
    C: ValueMatrix = Field(default_factory=list)
    D: ValueMatrix


class TransferFunctionForm(StrictModel):
    """SISO ``num(s) / den(s)``, coefficients highest power first; coefficients may be expressions."""

    num: list[Value]
    den: list[Value]


class ZeroPoleGainForm(StrictModel):
    """SISO ``gain * prod(s - z) / prod(s - p)``; complex roots as 'a±bj', [re, im] or listed in pairs.

    A real root may be an expression (``"-ks/m"``); complex roots are numbers.
    """

    zeros: list[Any] = Field(default_factory=list)
    poles: list[Any] = Field(default_factory=list)
    gain: Value

    @field_validator("zeros", "poles")
    @classmethod
    def _roots(cls, values: list[Any]) -> list[complex | str]:
        roots: list[complex | str] = []
        for v in values:
            roots.extend(parse_root_or_expression(v))
        return roots


def _positive_if_number(value: float | str | None, what: str) -> None:
    if isinstance(value, float) and not value > 0:
        raise ValueError(f"{what} must be positive, got {value:g}")


class CornerForm(StrictModel):
    """SISO ``gain * prod(1 + s/z) / prod(1 + s/p)`` with corner frequencies in rad/s (entries may be expressions)."""

    gain: Value
    zeros: list[Value] = Field(default_factory=list)
    poles: list[Value] = Field(default_factory=list)


class SecondOrderForm(StrictModel):
    """``gain * omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2)``; ``overshoot`` (0..1) may replace ``zeta``.

    The overshoot of a unit step gives ``zeta = -ln(OS) / sqrt(pi^2 + ln(OS)^2)`` (the stage paper's eq. 24).
    ``omega_n``, ``zeta`` and ``gain`` may be expressions; ``overshoot`` is a number.
    """

    omega_n: Value
    zeta: Value | None = None
    overshoot: float | None = Field(None, gt=0, lt=1)
    gain: Value = 1.0

    @model_validator(mode="after")
    def _one_damping(self) -> "SecondOrderForm":
        _positive_if_number(self.omega_n, "omega_n")
        _positive_if_number(self.zeta, "zeta")
        if (self.zeta is None) == (self.overshoot is None):
            raise ValueError("give exactly one of zeta or overshoot")
        return self

    @property
    def damping(self) -> float | str:
        """zeta, from the overshoot where that was given (eq. 24 of the stage paper)."""
        if self.zeta is not None:
            return self.zeta
        ln = math.log(self.overshoot)
        return -ln / math.sqrt(math.pi**2 + ln**2)


class DisturbanceFilterForm(StrictModel):
    """Uncertain sinusoidal-disturbance filter of Dietz, Balini, Scherer, eqs. (24)-(27).

    A sinusoid of frequency ``omega0 (1 + delta)``, ``|delta| <= r``, per channel, as
    an LFT with a repeated real scalar (built by :func:`maglev_cli.model.lti.disturbance_filter`). In the
    interconnection the system maps the exogenous ``w`` to the disturbance ``v``; its
    uncertainty channels and the real block ``delta_<name>`` are wired in
    automatically, like the blocks of uncertain plant parameters.
    """

    omega0: float | None = Field(None, gt=0)
    speed_rpm: float | None = Field(None, gt=0)
    r: float = Field(ge=0.0, lt=1.0)
    zeta: float = Field(1e-5, gt=0.0, lt=1.0)
    kappa: float = Field(0.01, ge=0.0)
    channels: int = Field(4, ge=1, le=64)
    time_varying: bool = True

    @model_validator(mode="after")
    def _one_frequency(self) -> "DisturbanceFilterForm":
        if (self.omega0 is None) == (self.speed_rpm is None):
            raise ValueError("give exactly one of omega0 (rad/s) or speed_rpm")
        return self

    @property
    def frequency(self) -> float:
        """Nominal disturbance frequency omega0 in rad/s."""
        return self.omega0 if self.omega0 is not None else self.speed_rpm * 2.0 * math.pi / 60.0


LTI_FORMS = ("ss", "tf", "zpk", "corners", "second_order", "gain", "disturbance_filter")


class LTISpec(StrictModel):
    """A linear system given in exactly one of the forms of :data:`LTI_FORMS`.

    A ``factor`` multiplies the system (for example the ``1/1e-7`` of a
    factored weight), so the spec can carry the paper's numbers unchanged.
    """

    ss: StateSpaceForm | None = None
    tf: TransferFunctionForm | None = None
    zpk: ZeroPoleGainForm | None = None
    corners: CornerForm | None = None
    second_order: SecondOrderForm | None = None
    gain: Value | ValueMatrix | None = None
    disturbance_filter: DisturbanceFilterForm | None = None
    factor: Value = 1.0
    source: str = ""

    @model_validator(mode="after")
    def _exactly_one_form(self) -> "LTISpec":
        given = [k for k in LTI_FORMS if getattr(self, k) is not None]
        if len(given) != 1:
            what = "none" if not given else " and ".join(given)
            raise ValueError(f"give exactly one of {', '.join(LTI_FORMS)} (got {what})")
        return self


def form_entries(form: LTISpec) -> Iterator[tuple[str, Any]]:
    """Every entry of the form that may be an expression, with its key path below the entry.

    Parameters
    ----------
    form : LTISpec
        A spec entry with one LTI form.

    Yields
    ------
    key : str
        Key path relative to the entry (``tf.num[0]``, ``ss.A[1][0]``, ``factor``).
    value : float, complex or str
        The entry (a str is an expression with names).
    """
    def matrix(prefix: str, rows) -> Iterator[tuple[str, Any]]:
        for i, row in enumerate(rows):
            for j, x in enumerate(row):
                yield f"{prefix}[{i}][{j}]", x

    if form.ss is not None:
        for key in "ABCD":
            yield from matrix(f"ss.{key}", getattr(form.ss, key))
    elif form.tf is not None:
        for key in ("num", "den"):
            for i, x in enumerate(getattr(form.tf, key)):
                yield f"tf.{key}[{i}]", x
    elif form.zpk is not None:
        for key in ("zeros", "poles"):
            for i, x in enumerate(getattr(form.zpk, key)):
                yield f"zpk.{key}[{i}]", x
        yield "zpk.gain", form.zpk.gain
    elif form.corners is not None:
        yield "corners.gain", form.corners.gain
        for key in ("zeros", "poles"):
            for i, x in enumerate(getattr(form.corners, key)):
                yield f"corners.{key}[{i}]", x
    elif form.second_order is not None:
        so = form.second_order
        yield "second_order.omega_n", so.omega_n
        if so.zeta is not None:
            yield "second_order.zeta", so.zeta
        yield "second_order.gain", so.gain
    elif form.gain is not None:
        if isinstance(form.gain, list):
            yield from matrix("gain", form.gain)
        else:
            yield "gain", form.gain
    yield "factor", form.factor


def form_names(form: LTISpec) -> set[str]:
    """The parameter names the form's expressions use.

    Parameters
    ----------
    form : LTISpec
        A spec entry with one LTI form.

    Returns
    -------
    set of str
        Every name in any of its expressions (empty for a form of numbers).
    """
    names: set[str] = set()
    for _, value in form_entries(form):
        if isinstance(value, str):
            names |= parse_expression(value).names
    return names
