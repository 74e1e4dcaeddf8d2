"""Spec -> models: the plant, the weights and the generalized plant.

- :mod:`~maglev_cli.model.lti`: the spec's LTI forms as ``control.StateSpace`` (expressions evaluated), or as an
  exact LFT in the plant's uncertain parameters (:func:`parametric_system`);
- :mod:`~maglev_cli.model.plants`: physical models (beam, spindle, ball, stage) and the unbalance filter;
- :mod:`~maglev_cli.model.parametric`: uncertain parameters pulled out as an exact LFT (real scalar blocks);
- :mod:`~maglev_cli.model.dynamic_uncertainty`: named dynamic uncertainty (input/output multiplicative, inverse,
  additive) wired into the interconnection;
- :mod:`~maglev_cli.model.interconnect`: named signals -> :class:`GeneralizedPlant` with its block structure;
- :mod:`~maglev_cli.model.build`: the model stage (plant, weights, generalized plant with the model's channels).
"""

from maglev_cli.model.build import (build_generalized_plant, build_plant, build_systems, design_system_overrides,
                                    disturbance_filters)
from maglev_cli.model.interconnect import GeneralizedPlant, assemble
from maglev_cli.model.dynamic_uncertainty import wire_dynamic_uncertainty
from maglev_cli.model.lti import disturbance_filter, lti_system, parametric_system
from maglev_cli.model.parametric import UncertainParameter, parametric_lft

__all__ = ["GeneralizedPlant", "UncertainParameter", "assemble", "build_generalized_plant", "build_plant",
           "build_systems", "design_system_overrides", "disturbance_filter", "disturbance_filters", "lti_system",
           "parametric_lft", "parametric_system", "wire_dynamic_uncertainty"]
