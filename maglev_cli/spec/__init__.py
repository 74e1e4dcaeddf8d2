"""The spec: YAML -> a validated, frozen :class:`Spec` (pure data; imports only :mod:`maglev_cli.errors`).

Written with pydantic; unknown keys are rejected everywhere and every
validation error becomes one :class:`~maglev_cli.errors.SpecError` whose
message names the dotted key path (``designs.dk.gamma``). The modules, one job
each: :mod:`~maglev_cli.spec.base` (the strict base model),
:mod:`~maglev_cli.spec.forms` (LTI forms), :mod:`~maglev_cli.spec.plant` (the
plant section), :mod:`~maglev_cli.spec.interconnection` (signals, blocks,
uncertainty blocks), :mod:`~maglev_cli.spec.designs` (design-method settings,
the method registry :data:`DESIGN_SETTINGS`, reduce and discretize),
:mod:`~maglev_cli.spec.sections` (references, analysis, simulation, studies,
sweeps), :mod:`~maglev_cli.spec.root` (:class:`Spec` and its cross-section
checks) and :mod:`~maglev_cli.spec.load` (:func:`parse_spec`, :func:`load_spec`,
:func:`spec_sha256`, the key paths of errors). Turning forms into systems and
checks that need a built model live in :mod:`maglev_cli.model`. The small specs of
``maglev mu`` and ``maglev reduce`` are in :mod:`~maglev_cli.spec.analysis`.
"""

import importlib

# The names below are imported on first use (PEP 562): :mod:`maglev_cli.spec.keys` and the YAML
# loader then load without pydantic, so the CLI refuses an unknown key before the schema is imported.
_WHERE = {
    'Matrix': 'maglev_cli.spec.base',
    'StrictModel': 'maglev_cli.spec.base',
    'DESIGN_SETTINGS': 'maglev_cli.spec.designs',
    'LMI_METHODS': 'maglev_cli.spec.designs',
    'LOOP_SHAPING_METHODS': 'maglev_cli.spec.designs',
    'MU_METHODS': 'maglev_cli.spec.designs',
    'DesignSpec': 'maglev_cli.spec.designs',
    'DiscretizeSpec': 'maglev_cli.spec.designs',
    'DKIterationDesign': 'maglev_cli.spec.designs',
    'HinfLMIDesign': 'maglev_cli.spec.designs',
    'HinfRiccatiDesign': 'maglev_cli.spec.designs',
    'LoopShaping2DofDesign': 'maglev_cli.spec.designs',
    'LoopShapingDesign': 'maglev_cli.spec.designs',
    'ReduceSpec': 'maglev_cli.spec.designs',
    'RobustLMIDesign': 'maglev_cli.spec.designs',
    'LTI_FORMS': 'maglev_cli.spec.forms',
    'CornerForm': 'maglev_cli.spec.forms',
    'DisturbanceFilterForm': 'maglev_cli.spec.forms',
    'LTISpec': 'maglev_cli.spec.forms',
    'SecondOrderForm': 'maglev_cli.spec.forms',
    'StateSpaceForm': 'maglev_cli.spec.forms',
    'TransferFunctionForm': 'maglev_cli.spec.forms',
    'ZeroPoleGainForm': 'maglev_cli.spec.forms',
    'parse_complex': 'maglev_cli.spec.forms',
    'SIGNAL_DECL': 'maglev_cli.spec.interconnection',
    'SIGNAL_REF': 'maglev_cli.spec.interconnection',
    'BlockConnection': 'maglev_cli.spec.interconnection',
    'InterconnectionSpec': 'maglev_cli.spec.interconnection',
    'UncertaintyBlockSpec': 'maglev_cli.spec.interconnection',
    'load_spec': 'maglev_cli.spec.load',
    'parse_spec': 'maglev_cli.spec.load',
    'spec_sha256': 'maglev_cli.spec.load',
    'PlantSpec': 'maglev_cli.spec.plant',
    'UncertainParameterSpec': 'maglev_cli.spec.plant',
    'Spec': 'maglev_cli.spec.root',
    'RequirementsSpec': 'maglev_cli.spec.requirements',
    'StepLimits': 'maglev_cli.spec.requirements',
    'merge_requirements': 'maglev_cli.spec.requirements',
    'AnalysisSpec': 'maglev_cli.spec.sections',
    'DisturbanceStudySpec': 'maglev_cli.spec.sections',
    'DriftSpec': 'maglev_cli.spec.sections',
    'NonlinearSpec': 'maglev_cli.spec.sections',
    'ReferenceSpec': 'maglev_cli.spec.sections',
    'SimulationCaseSpec': 'maglev_cli.spec.sections',
    'SimulationSpec': 'maglev_cli.spec.sections',
    'SweepSpec': 'maglev_cli.spec.sections',
}


def __getattr__(name: str):
    """Import a public name of the spec package on first use.

    Parameters
    ----------
    name : str
        One of ``__all__``.

    Returns
    -------
    object
        The name's value from its module.
    """
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names and the module's own.

    Returns
    -------
    list of str
        Sorted names.
    """
    return sorted(set(globals()) | set(__all__))


__all__ = [
    # loading
    "parse_spec", "load_spec", "spec_sha256",
    # the root
    "Spec",
    # plant and LTI forms
    "PlantSpec", "UncertainParameterSpec", "LTISpec", "LTI_FORMS", "StateSpaceForm", "TransferFunctionForm",
    "ZeroPoleGainForm", "CornerForm", "SecondOrderForm", "DisturbanceFilterForm", "parse_complex", "Matrix",
    # interconnection
    "InterconnectionSpec", "BlockConnection", "UncertaintyBlockSpec", "SIGNAL_REF", "SIGNAL_DECL",
    # designs
    "DESIGN_SETTINGS", "DesignSpec", "LMI_METHODS", "MU_METHODS", "LOOP_SHAPING_METHODS", "HinfRiccatiDesign",
    "DKIterationDesign", "LoopShapingDesign", "LoopShaping2DofDesign", "HinfLMIDesign", "RobustLMIDesign",
    "ReduceSpec", "DiscretizeSpec",
    # requirements
    "RequirementsSpec", "StepLimits", "merge_requirements",
    # other sections
    "ReferenceSpec", "AnalysisSpec", "SimulationSpec", "SimulationCaseSpec", "NonlinearSpec",
    "DisturbanceStudySpec", "DriftSpec", "SweepSpec",
    # the base
    "StrictModel",
]
