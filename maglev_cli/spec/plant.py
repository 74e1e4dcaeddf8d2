"""The plant section: an LTI form, or a physical model named by ``model`` with its parameters.

Which model names exist, and which parameters each takes, is known where the
plant is built (:mod:`maglev_cli.model.plants`); here the section's shape is checked.

A plant given as an LTI form may name parameters and use them in its entries
(``tf: {num: ["ki"], den: ["m", 0, "-ks"]}``): ``parameters`` gives each a
number or ``{nominal, range | percent | deviation}`` (uncertain), and
``uncertain_parameters`` may give the range of a numeric one, as for models.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Union

from pydantic import Discriminator, Field, Tag, field_validator, model_validator

from maglev_cli.spec.base import StrictModel
from maglev_cli.spec.forms import LTI_FORMS, LTISpec

_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*\Z")


class UncertainParameterSpec(StrictModel):
    """An uncertain physical parameter: exactly one of ``range: [lo, hi]``, ``percent`` or ``deviation``."""

    range: tuple[float, float] | None = None
    percent: float | None = Field(None, gt=0)
    deviation: float | None = Field(None, gt=0)
    source: str = ""

    @model_validator(mode="after")
    def _one(self) -> "UncertainParameterSpec":
        given = [k for k in ("range", "percent", "deviation") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of range, percent, deviation (got {' and '.join(given) or 'none'})")
        return self

    def bounds(self) -> dict[str, object]:
        """The keyword of :class:`maglev_cli.model.parametric.UncertainParameter` that was given."""
        return {k: getattr(self, k) for k in ("range", "percent", "deviation") if getattr(self, k) is not None}


class PlantParameterSpec(UncertainParameterSpec):
    """An uncertain parameter of an LTI-form plant given in place: ``{nominal, range | percent | deviation}``."""

    nominal: float


def _parameter_kind(value: Any) -> str:
    # Tags that are not identifiers, so an error's key path skips them (spec/load.py, _key_path).
    return "uncertain-entry" if isinstance(value, dict) or isinstance(value, PlantParameterSpec) else "number-entry"


#: A plant parameter: a number or ``{nominal, range | percent | deviation}``.
PlantParameter = Annotated[
    Union[Annotated[float, Tag("number-entry")], Annotated[PlantParameterSpec, Tag("uncertain-entry")]],
    Discriminator(_parameter_kind),
]


class PlantUnitsSpec(StrictModel):
    """Units of the plant's signals on plots and tables: one text per input/output, or one for all of them."""

    inputs: str | list[str] | None = None
    outputs: str | list[str] | None = None


class PlantSpec(LTISpec):
    """The plant: an LTI form, or ``model`` naming a physical-model module with its ``parameters``.

    ``uncertain_parameters`` become real scalar blocks of the structure
    automatically, ahead of the ``uncertainty`` list. With an LTI form,
    ``parameters`` are the names its expressions use; an entry
    ``{nominal: ..., percent: ...}`` (or ``range``, ``deviation``) is uncertain.
    """

    model: str | None = None
    parameters: dict[str, PlantParameter] = Field(default_factory=dict)
    uncertain_parameters: dict[str, UncertainParameterSpec] = Field(default_factory=dict)
    inputs: list[str] | None = None
    outputs: list[str] | None = None
    units: PlantUnitsSpec | None = None  # e.g. {inputs: [A], outputs: [m]}; a model's own units by default

    @field_validator("parameters")
    @classmethod
    def _parameter_names(cls, values: dict) -> dict:
        for name in values:
            if not _IDENTIFIER.match(name):
                raise ValueError(f"{name!r} is not a parameter name (letters, digits and '_', not a digit first)")
        return values

    @model_validator(mode="after")
    def _exactly_one_form(self) -> "PlantSpec":
        given = [k for k in ("model",) + LTI_FORMS if getattr(self, k) is not None]
        if len(given) != 1:
            what = "none" if not given else " and ".join(given)
            raise ValueError(f"give exactly one of model, {', '.join(LTI_FORMS)} (got {what})")
        if self.model is not None:
            for name, value in self.parameters.items():
                if isinstance(value, PlantParameterSpec):
                    raise ValueError(f"parameters.{name}: with a physical model give the number here and its "
                                     f"range under uncertain_parameters.{name}")
        elif self.disturbance_filter is not None and (self.parameters or self.uncertain_parameters):
            raise ValueError("parameters and uncertain_parameters are not used with a disturbance_filter plant")
        else:
            for name, value in self.uncertain_parameters.items():
                if name not in self.parameters:
                    raise ValueError(f"uncertain_parameters.{name}: not a name in plant.parameters (give its "
                                     "nominal value there)")
                if isinstance(self.parameters[name], PlantParameterSpec):
                    raise ValueError(f"uncertain_parameters.{name}: its range is already given in plant.parameters")
        return self

    @property
    def nominal_values(self) -> dict[str, float]:
        """Every parameter at its nominal value.

        Returns
        -------
        dict of str to float
            Name -> nominal value (the number, or the ``nominal`` of an uncertain entry).
        """
        return {k: (v.nominal if isinstance(v, PlantParameterSpec) else float(v)) for k, v in self.parameters.items()}

    @property
    def uncertain(self) -> dict[str, UncertainParameterSpec]:
        """The uncertain parameters, from ``uncertain_parameters`` and the uncertain entries of ``parameters``.

        Returns
        -------
        dict of str to UncertainParameterSpec
            Name -> its range (in the order written: ``parameters`` first).
        """
        out: dict[str, UncertainParameterSpec] = {
            k: v for k, v in self.parameters.items() if isinstance(v, PlantParameterSpec)
        }
        out.update(self.uncertain_parameters)
        return out
