"""The interconnection section: named signals, the blocks that connect them, and the uncertainty blocks.

Signal references are checked for their form here (``name``, ``-name``,
``name[i]``, ``name[i:j]``); whether they name existing signals and fit the
systems' sizes is checked where the generalized plant is assembled
(:mod:`maglev_cli.model.interconnect`).
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import Field, field_validator, model_validator

from maglev_cli.spec.base import StrictModel
from maglev_cli.spec.names import Name

SIGNAL_REF = re.compile(r"^(?P<neg>-)?(?P<name>[A-Za-z_][A-Za-z0-9_]*)(\[(?P<a>\d+)(:(?P<b>\d+))?\])?$")
SIGNAL_DECL = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(\[(?P<n>\d+)\])?$")


def _check_refs(values: list[str], what: str) -> list[str]:
    for v in values:
        if not SIGNAL_REF.match(v):
            raise ValueError(f"{what} {v!r} is not a signal reference (name, -name, name[i] or name[i:j])")
    return values


class BlockConnection(StrictModel):
    """One system in the interconnection: ``output = system(input)``."""

    system: str
    input: str | list[str]
    output: str

    @field_validator("input")
    @classmethod
    def _input(cls, v: str | list[str]) -> list[str]:
        return _check_refs([v] if isinstance(v, str) else list(v), "input")

    @field_validator("output")
    @classmethod
    def _output(cls, v: str) -> str:
        if not SIGNAL_DECL.match(v) or "[" in v:
            raise ValueError(f"output {v!r} must be a plain signal name")
        return v


class InterconnectionSpec(StrictModel):
    """Named-signal description of the generalized plant.

    ``exogenous`` and ``control`` declare free input signals (``name`` or
    ``name[width]``); ``blocks`` apply systems to signals; ``sums`` define
    signals as sums of (possibly negated or indexed) signals; ``errors`` and
    ``measurements`` list the output signals.
    """

    exogenous: list[str] = Field(min_length=1)
    control: list[str] = Field(min_length=1)
    errors: list[str] = Field(min_length=1)
    measurements: list[str] = Field(min_length=1)
    blocks: list[BlockConnection] = Field(min_length=1)
    sums: dict[str, list[str]] = Field(default_factory=dict)

    @field_validator("exogenous", "control")
    @classmethod
    def _decls(cls, values: list[str]) -> list[str]:
        for v in values:
            if not SIGNAL_DECL.match(v):
                raise ValueError(f"{v!r} is not a signal declaration (name or name[width])")
        return values

    @field_validator("errors", "measurements")
    @classmethod
    def _outs(cls, values: list[str]) -> list[str]:
        return _check_refs(values, "signal")

    @field_validator("sums")
    @classmethod
    def _sums(cls, sums: dict[str, list[str]]) -> dict[str, list[str]]:
        for name, terms in sums.items():
            if not SIGNAL_DECL.match(name) or "[" in name:
                raise ValueError(f"sum name {name!r} must be a plain signal name")
            if not terms:
                raise ValueError(f"sum {name!r} has no terms")
            _check_refs(terms, f"term of {name}:")
        return sums


#: Dynamic uncertainty given by name: wired into the interconnection automatically (maglev_cli/model/dynamic_uncertainty.py).
DYNAMIC_UNCERTAINTY_KINDS = ("input_multiplicative", "output_multiplicative", "additive",
                             "inverse_input_multiplicative", "inverse_output_multiplicative")


class UncertaintyBlockSpec(StrictModel):
    """One block of the structure: which exogenous signal(s) it drives (w) and which error(s) it sees (z).

    A list of names stacks the signals in order (a performance block over several errors).

    The kinds of :data:`DYNAMIC_UNCERTAINTY_KINDS` name a standard form instead
    (``{kind: input_multiplicative, weight: W_I, at: u}``): a full complex
    block with weight ``weight`` at the block of ``system`` (default: the
    plant), its channels added to the interconnection automatically; they
    take no ``w`` or ``z``. ``at`` names the perturbed input signal of that
    block (input forms, additive; needed when the block has several inputs)
    or its output (output forms, optional).
    """

    name: Name
    kind: Literal["complex_scalar", "complex_full", "real_scalar", "input_multiplicative", "output_multiplicative",
                  "additive", "inverse_input_multiplicative", "inverse_output_multiplicative"]
    w: str | list[str] | None = None
    z: str | list[str] | None = None
    weight: str | None = None
    at: str | None = None
    system: str | None = None
    performance: bool = False
    source: str = ""

    @model_validator(mode="after")
    def _form(self) -> "UncertaintyBlockSpec":
        if self.kind in DYNAMIC_UNCERTAINTY_KINDS:
            given = [k for k in ("w", "z") if getattr(self, k) is not None]
            if given:
                raise ValueError(f"a {self.kind} block is wired automatically: remove {' and '.join(given)} "
                                 "(give weight, and at for the perturbed signal)")
            if self.weight is None:
                raise ValueError(f"a {self.kind} block needs weight: the name of its weight in systems")
            if self.performance:
                raise ValueError(f"a {self.kind} block is model uncertainty, not performance: remove performance")
            if self.at is not None and not SIGNAL_REF.match(self.at):
                raise ValueError(f"at: {self.at!r} is not a signal reference")
        else:
            missing = [k for k in ("w", "z") if getattr(self, k) is None]
            if missing:
                raise ValueError(f"a {self.kind} block needs {' and '.join(missing)} (the exogenous input and the "
                                 "error it connects)")
            extra = [k for k in ("weight", "at", "system") if getattr(self, k) is not None]
            if extra:
                raise ValueError(f"{', '.join(extra)}: only for the named kinds ({', '.join(DYNAMIC_UNCERTAINTY_KINDS)})")
        return self
