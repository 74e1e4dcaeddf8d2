"""Spec -> plant model, weights and generalized plant (the model stage).

The nominal plant comes from a physical model (:mod:`maglev_cli.model.plants`)
or an LTI form; weights and filters are built by name and must be stable; the
generalized plant is assembled from named signals
(:mod:`maglev_cli.model.interconnect`), with the uncertainty channels that
belong to a model (uncertain physical parameters, disturbance filters) wired
in ahead of the spec's own.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping

import control as ct
import numpy as np

from maglev_cli.errors import ModelError, SpecError
from maglev_cli.model.dynamic_uncertainty import wire_dynamic_uncertainty
from maglev_cli.model.interconnect import GeneralizedPlant, assemble
from maglev_cli.model.lti import disturbance_filter, lti_system, parametric_system
from maglev_cli.model.parametric import UncertainParameter
from maglev_cli.model.plants import PlantModel, build_plant_model
from maglev_cli.spec import BlockConnection, Spec, UncertaintyBlockSpec
from maglev_cli.spec.forms import form_names
from maglev_cli.spec.sizes import default_signal_names
from maglev_cli.systems import is_stable


# Spec sections that exist for one physical model only: section -> (plant.model, the problem otherwise).
_MODEL_SECTIONS = {
    "nonlinear": ("levitated_ball", "the nonlinear simulation exists for plant.model levitated_ball only"),
    "disturbance_study": ("spindle_amb", "exists for plant.model spindle_amb only (it uses the unbalance input and "
                                         "the rotor speed)"),
}


def build_plant(spec: Spec) -> PlantModel:
    """The nominal plant from the spec (physical model or LTI form).

    Parameters
    ----------
    spec : Spec
        The validated spec.

    Returns
    -------
    PlantModel
        The plant with the spec's input and output names (the model's own by default).

    Raises
    ------
    SpecError
        A model-specific section for another model, or names that do not match the plant's size.
    """
    p = spec.plant
    for section, (model, problem) in _MODEL_SECTIONS.items():
        if getattr(spec, section) is not None and p.model != model:
            raise SpecError(section, problem)
    if p.model is not None:
        model = build_plant_model(p.model, p.parameters, {k: v.bounds() for k, v in p.uncertain_parameters.items()})
    else:
        nominal = p.nominal_values
        sys = lti_system(p, "plant", nominal)
        model = PlantModel(
            system=sys,
            input_names=default_signal_names("u", sys.ninputs),
            output_names=default_signal_names("y", sys.noutputs),
            parameters=nominal,
        )
    names_in = tuple(p.inputs) if p.inputs else model.input_names
    names_out = tuple(p.outputs) if p.outputs else model.output_names
    if len(names_in) != model.system.ninputs:
        raise SpecError("plant.inputs", f"{len(names_in)} names for {model.system.ninputs} plant inputs")
    if len(names_out) != model.system.noutputs:
        raise SpecError("plant.outputs", f"{len(names_out)} names for {model.system.noutputs} plant outputs")
    model = replace(model, input_names=names_in, output_names=names_out)
    if p.units is not None:
        model = replace(model,
                        input_units=_units(p.units.inputs, model.input_units, len(names_in), "plant.units.inputs"),
                        output_units=_units(p.units.outputs, model.output_units, len(names_out), "plant.units.outputs"))
    if p.model is None and p.uncertain:
        lft = parametric_system(p, "plant", _uncertain_parameters(p), {
            k: v for k, v in p.nominal_values.items() if k not in p.uncertain})
        model = replace(model, interconnection_system=lft.system, interconnection_inputs=names_in,
                        interconnection_outputs=names_out, real_blocks=tuple(lft.blocks))
    return model


def _units(given, default: tuple[str, ...], n: int, key: str) -> tuple[str, ...]:
    """The spec's units of n signals: one text for all, a list of n, or (None) the model's own."""
    if given is None:
        return tuple(default)
    if isinstance(given, str):
        return (given,) * n
    if len(given) != n:
        raise SpecError(key, f"{len(given)} units for {n} signals; give one per signal or one text for all")
    return tuple(given)


def _uncertain_parameters(p) -> dict[str, UncertainParameter]:
    """The uncertain parameters of an LTI-form plant (``plant.parameters`` entries and ``uncertain_parameters``)."""
    nominal = p.nominal_values
    out = {}
    for name, bounds in p.uncertain.items():
        where = f"plant.parameters.{name}" if name not in p.uncertain_parameters else f"plant.uncertain_parameters.{name}"
        try:
            out[name] = UncertainParameter(name, nominal[name], **bounds.bounds())
        except ModelError as exc:
            raise SpecError(where, str(exc)) from None
    return out


def plant_with_parameters(spec: Spec, changes: Mapping[str, float], key: str = "plant.parameters") -> ct.StateSpace:
    """The plant ``u -> y`` with some parameters changed (a physical model or an LTI form with parameters).

    Parameters
    ----------
    spec : Spec
        The validated spec.
    changes : mapping of str to float
        New values by parameter name (the others keep their nominal values).
    key : str
        Key path of ``changes`` in the spec (``simulation.cases.hot.parameters``), for errors.

    Returns
    -------
    control.StateSpace
        The plant at those values (the same realization as the nominal plant's).

    Raises
    ------
    SpecError
        An unknown parameter name (``<key>.<name>``), or values that make no valid plant.
    """
    p = spec.plant
    if p.model is not None:
        return build_plant_model(p.model, {**p.parameters, **changes}).system
    unknown = sorted(set(changes) - set(p.parameters))
    if unknown:
        known = ", ".join(sorted(p.parameters)) or "none (plant.parameters is empty)"
        raise SpecError(f"{key}.{unknown[0]}", f"unknown parameter; the plant's parameters: {known}")
    return lti_system(p, "plant", {**p.nominal_values, **{k: float(v) for k, v in changes.items()}})


def build_systems(
    spec: Spec, overrides: Mapping[str, object] | None = None, override_key: str = "systems"
) -> dict[str, ct.StateSpace]:
    """Weights and filters by name; each must be stable (a weight with an unstable pole is a spec error).

    ``overrides`` (a design's own ``systems``) replace top-level entries; errors in them name ``override_key``.

    Parameters
    ----------
    spec : Spec
        The validated spec.
    overrides : mapping of str to system form, optional
        Entries that replace (or add to) ``spec.systems``.
    override_key : str
        Spec path named in errors about an override.

    Returns
    -------
    dict of str to control.StateSpace
        Every system by name.

    Raises
    ------
    SpecError
        If a system has a pole in the closed right half plane, or a bad form.
    """
    entries = dict(spec.systems)
    entries.update(overrides or {})
    # loop shaping takes integrators in its weights (synthesis/loopshape.py); every other use refuses them
    shaping = {getattr(d, k, None) for d in spec.designs.values() if d.family == "loop_shaping" for k in ("W1", "W2")}
    # Weights may use the plant's numeric parameters; an uncertain one has no single value for a weight.
    uncertain = set(spec.plant.uncertain) if spec.plant.model is None else set()
    values = {k: v for k, v in spec.plant.nominal_values.items() if k not in uncertain} \
        if spec.plant.model is None else {}
    out = {}
    for name, form in entries.items():
        where = f"{override_key}.{name}" if overrides and name in overrides else f"systems.{name}"
        used = sorted(form_names(form) & uncertain)
        if used:
            raise SpecError(where, f"uses the uncertain plant parameter {used[0]!r}; a weight or filter is fixed: "
                            "give it numbers or certain parameters")
        sys = lti_system(form, where, values)
        if sys.nstates and not is_stable(sys, margin=0.0) and not (name in shaping and _axis_at_worst(sys)):
            raise SpecError(where, "has a pole in the closed right half plane; weights and filters must be stable "
                            "(integrators are accepted in a loop-shaping design's W1/W2; elsewhere move the pole "
                            "into the left half plane, e.g. s + 1e-4)")
        out[name] = sys
    return out


def _axis_at_worst(sys: ct.StateSpace) -> bool:
    """No pole right of the imaginary axis (poles on it, to 1e-9 relative, allowed)."""
    poles = np.linalg.eigvals(np.asarray(sys.A, dtype=float))
    return bool(np.all(poles.real <= 1e-9 * np.maximum(1.0, np.abs(poles))))


def design_system_overrides(spec: Spec, design_key: str | None, filter_update: Mapping[str, float] | None = None) -> dict:
    """A design's ``systems`` overrides, with its ``r`` (and ``filter_update``) applied to every disturbance filter.

    Parameters
    ----------
    spec : Spec
        The validated spec.
    design_key : str or None
        Key of a design in ``spec.designs`` whose ``systems`` override the
        top-level ones; None for the spec's own systems.
    filter_update : mapping of str to float, optional
        Fields set on every disturbance filter (e.g. ``zeta``), on top of the
        design's ``r``.

    Returns
    -------
    dict
        System name -> spec form to use instead of the top-level entry (empty without ``design_key``).
    """
    if not design_key:
        return {}
    design = spec.designs[design_key]
    overrides = dict(design.systems)
    update = dict(filter_update or {})
    if getattr(design, "r", None) is not None:
        update["r"] = design.r
    if update:
        for name, form in {**spec.systems, **design.systems}.items():
            if form.disturbance_filter is not None:
                overrides[name] = form.model_copy(
                    update={"disturbance_filter": form.disturbance_filter.model_copy(update=update)}
                )
    return overrides


def disturbance_filters(spec: Spec, design_key: str | None = None, filter_update=None) -> dict:
    """The uncertain disturbance filters of the spec by name (:class:`~maglev_cli.model.plants.unbalance.UncertainFilter`).

    Parameters
    ----------
    spec : Spec
        The validated spec.
    design_key : str or None
        Key of a design in ``spec.designs`` whose ``systems`` override the
        top-level ones; None for the spec's own systems.
    filter_update : mapping of str to float, optional
        Fields set on every disturbance filter (e.g. ``zeta``), on top of the
        design's ``r``.

    Returns
    -------
    dict of str to UncertainFilter
        One entry per system with a ``disturbance_filter`` form.
    """
    entries = {**spec.systems, **design_system_overrides(spec, design_key, filter_update)}
    return {name: disturbance_filter(f.disturbance_filter) for name, f in entries.items() if f.disturbance_filter is not None}


def build_generalized_plant(spec: Spec, plant: PlantModel, design_key: str | None = None,
                            filter_update: Mapping[str, float] | None = None) -> GeneralizedPlant:
    """Assemble P for the spec (with a design's ``systems`` overrides, if any).

    Uncertainty channels that belong to a model are wired in automatically,
    ahead of the spec's own channels and blocks (Delta closes
    ``w_delta = delta z_delta``):

    - uncertain physical parameters of the plant: exogenous ``w_delta_<name>``,
      errors ``z_delta_<name>``, one real scalar block per parameter;
    - a ``disturbance_filter`` system ``F``: ``w_delta_F`` and ``z_delta_F``, one
      repeated real scalar block ``delta_F`` (the interconnection uses only its
      ``w -> v`` path).

    Parameters
    ----------
    spec : Spec
        The validated spec.
    plant : PlantModel
        The plant from :func:`build_plant`.
    design_key : str or None
        Key of a design in ``spec.designs`` whose ``systems`` override the
        top-level ones; None for the spec's own systems.
    filter_update : mapping of str to float, optional
        Fields set on every disturbance filter (e.g. ``zeta``), on top of the
        design's ``r``.

    Returns
    -------
    GeneralizedPlant
        P with its signal names, block structure and measurement/control counts.

    Raises
    ------
    SpecError
        A real scalar block in ``uncertainty``, an unstable weight, or an
        interconnection that does not fit.
    """
    overrides = design_system_overrides(spec, design_key, filter_update)
    systems = build_systems(spec, overrides, override_key=f"designs.{design_key}.systems")
    for i, b in enumerate(spec.uncertainty):
        if b.kind == "real_scalar":
            raise SpecError(
                f"uncertainty[{i}].kind",
                "a real scalar block belongs to a physical parameter, not to a dynamic channel: declare it under "
                "plant.uncertain_parameters, or as {nominal, percent | range | deviation} in plant.parameters of a "
                "plant given as an LTI form (or use a disturbance_filter system), and it is added to the structure "
                "automatically",
            )
    # Named dynamic uncertainty first, on the interconnection as written (dynamic_uncertainty.py).
    systems["plant"] = plant.system
    ic, unc, added = wire_dynamic_uncertainty(spec.interconnection, spec.uncertainty, systems)
    filters = disturbance_filters(spec, design_key, filter_update)
    for name in reversed([c.system for c in ic.blocks if c.system in filters]):
        f = filters[name]
        ic, unc = _with_lft_channels(ic, unc, name, [(f"delta_{name}", f.n_p)], f.n_channels, f.n_channels,
                                     f"systems.{name}")
    if plant.interconnection_system is None:
        return _assemble(ic, systems, unc, added)
    systems["plant"] = plant.interconnection_system
    blocks = [(b.name, b.n_z) for b in plant.real_blocks]
    # A physical model names its inputs one signal each; an LTI-form plant may take one wide signal.
    ic, unc = _with_lft_channels(ic, unc, "plant", blocks, len(plant.interconnection_inputs),
                                 len(plant.interconnection_outputs),
                                 "plant.uncertain_parameters" if spec.plant.model is not None else "plant.parameters",
                                 input_names=plant.interconnection_inputs if spec.plant.model is not None else None)
    return _assemble(ic, systems, unc, added)


def _assemble(ic, systems, unc, added: Mapping[str, int]) -> GeneralizedPlant:
    """:func:`assemble`, with errors in the wiring of a named dynamic uncertainty blamed on its spec entry."""
    try:
        return assemble(ic, systems, unc)
    except SpecError as exc:
        i = next((i for key, i in added.items() if exc.key_path == key or exc.key_path.startswith(key + ".")
                  or exc.key_path.startswith(key + "[")), None)
        if i is None:
            raise
        raise SpecError(f"uncertainty[{i}].weight", f"the weight does not fit the perturbed signal ({exc.problem})"
                        ) from None


def _with_lft_channels(ic, uncertainty, system: str, blocks, n_in: int, n_out: int, source: str,
                       input_names=None):
    """The interconnection with the LFT channels of ``system`` and its real blocks added.

    ``system`` has inputs ``[w_delta (blocks); physical (n_in)]`` and outputs
    ``[z_delta (blocks); physical (n_out)]``; the spec connects only the physical ones.
    ``blocks`` lists ``(name, size)`` of its real scalar blocks (repeated when size > 1).
    """
    if not blocks:
        return ic, uncertainty
    n_dz = sum(n for _, n in blocks)
    names = [b.removeprefix("delta_") for b, _ in blocks]
    uses = [i for i, c in enumerate(ic.blocks) if c.system == system]
    if len(uses) != 1:
        raise SpecError("interconnection.blocks", f"{system!r} must appear exactly once (found {len(uses)}): its "
                        "uncertainty channels are wired in automatically")
    conn = ic.blocks[uses[0]]
    if input_names is not None and len(conn.input) != n_in:
        raise SpecError(
            f"interconnection.blocks[{uses[0]}].input",
            f"the plant model takes inputs {list(input_names)}; give one signal for each",
        )
    internal = f"{conn.output}__with_delta"
    w_decls = [f"w_delta_{n}" if k == 1 else f"w_delta_{n}[{k}]" for n, (_, k) in zip(names, blocks)]
    new_conn = BlockConnection(system=system, input=[d.split("[")[0] for d in w_decls] + list(conn.input), output=internal)
    sums = dict(ic.sums)
    sums[conn.output] = [f"{internal}[{n_dz}:{n_dz + n_out}]"]
    offset = 0
    for n, (_, k) in zip(names, blocks):
        sums[f"z_delta_{n}"] = [f"{internal}[{offset}:{offset + k}]"]
        offset += k
    new_ic = ic.model_copy(
        update={
            "exogenous": w_decls + list(ic.exogenous),
            "errors": [f"z_delta_{n}" for n in names] + list(ic.errors),
            "blocks": [new_conn if i == uses[0] else c for i, c in enumerate(ic.blocks)],
            "sums": sums,
        }
    )
    real = [
        UncertaintyBlockSpec(name=b, kind="real_scalar", w=f"w_delta_{n}", z=f"z_delta_{n}", source=source)
        for n, (b, _) in zip(names, blocks)
    ]
    return new_ic, real + list(uncertainty)
