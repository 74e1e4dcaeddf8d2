"""Checks of lengths and indices against the plant's inputs and outputs and the number of blocks.

Step amplitudes need one value per plant input or output, output indices must
exist, and the D-K lists (``d_order``, ``initial_d``) need one entry per
uncertainty block. The same checks run twice: here, from sizes read off the
spec alone (an LTI form's matrices, a physical model's declared signals in
:data:`PHYSICAL_PLANT_SIGNALS`), when the spec is loaded, so a wrong length is
refused in well under a second before anything numerical is imported; and in
:mod:`maglev_cli.pipeline.checks` against the built plant and generalized
plant, which also covers what cannot be read off the spec (the sizes are then
``None`` here and the check waits for the model).

``tests/test_spec_sizes.py`` checks the static sizes against the built models.
"""

from __future__ import annotations

from typing import Any, Sequence

from maglev_cli.errors import SpecError

#: Inputs and outputs of the physical plant models (``plant.model``), as their ``build`` returns them
#: (maglev_cli/model/plants/*.py; kept equal by tests/test_spec_sizes.py).
PHYSICAL_PLANT_SIGNALS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "flexible_beam": (("e_coil",), ("x1",)),
    "levitated_ball": (("e_coil",), ("x_gap",)),
    "maglev_stage": (("u_z1", "u_z2", "u_z3", "u_z4", "u_y5", "u_y6"), ("y", "z", "phi_x", "phi_y", "phi_z")),
    "spindle_amb": (("e_r1", "e_l1", "e_r3", "e_l3"), ("g_r1", "g_l1", "g_r3", "g_l3")),
}


#: Parameters a physical model can make uncertain (models with ``matrices``: their ``NOMINAL`` keys;
#: kept equal by tests/test_spec_sizes.py). Another name is refused by the model build, which must
#: then report it first: the static block count steps aside.
PHYSICAL_UNCERTAIN_PARAMETERS: dict[str, frozenset[str]] = {
    "flexible_beam": frozenset(),
    "levitated_ball": frozenset({"Ki", "Kx", "L", "M", "R"}),
    "maglev_stage": frozenset(),
    "spindle_amb": frozenset(),
}


def default_signal_names(prefix: str, n: int) -> tuple[str, ...]:
    """The names an LTI-form plant's signals get when the spec names none (``u0, u1, ...``, ``y0, ...``).

    Parameters
    ----------
    prefix : str
        ``"u"`` for inputs, ``"y"`` for outputs.
    n : int
        Number of signals.

    Returns
    -------
    tuple of str
    """
    return tuple(f"{prefix}{i}" for i in range(n))


def _rows(matrix: Any) -> int | None:
    return len(matrix) if isinstance(matrix, list) else None


def _cols(matrix: Any) -> int | None:
    if isinstance(matrix, list) and matrix and isinstance(matrix[0], list):
        return len(matrix[0])
    return None


def _lti_size(form: Any) -> tuple[int, int] | None:
    """(inputs, outputs) of an LTI form of the spec, or None when the spec alone does not tell."""
    if form is None:
        return None
    if getattr(form, "ss", None) is not None:
        ss = form.ss
        n_u = _cols(ss.B) if _rows(ss.B) else _cols(getattr(ss, "D", None))
        n_y = _rows(ss.C) if _rows(ss.C) else _rows(getattr(ss, "D", None))
        return (n_u, n_y) if n_u and n_y else None
    if getattr(form, "gain", None) is not None:
        g = form.gain
        if isinstance(g, list):
            return (_cols(g), _rows(g)) if _cols(g) and _rows(g) else None
        return (1, 1)
    for siso in ("tf", "zpk", "corners", "second_order"):
        if getattr(form, siso, None) is not None:
            return (1, 1)
    return None


def plant_signals(spec: Any) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
    """The plant's input and output names as the spec gives them, or None when only the model can tell.

    Parameters
    ----------
    spec : Spec
        The validated spec.

    Returns
    -------
    tuple or None
        ``(input_names, output_names)`` with the defaults of
        :func:`maglev_cli.model.build.build_plant` (``u0, u1, ...`` / ``y0, ...``
        for LTI forms) unless ``plant.inputs`` / ``plant.outputs`` name them.
    """
    p = spec.plant
    if p.model is not None:
        signals = PHYSICAL_PLANT_SIGNALS.get(p.model)
        if signals is None:
            return None
        ins, outs = signals
    else:
        size = _lti_size(p)
        if size is None:
            return None
        ins, outs = default_signal_names("u", size[0]), default_signal_names("y", size[1])
    if p.inputs:
        if len(p.inputs) != len(ins):
            return None  # the model build names that error (plant.inputs)
        ins = tuple(p.inputs)
    if p.outputs:
        if len(p.outputs) != len(outs):
            return None
        outs = tuple(p.outputs)
    return ins, outs


def block_count(spec: Any) -> int | None:
    """The number of blocks of the structure as the spec gives it, or None when only the model can tell.

    Parameters
    ----------
    spec : Spec
        The validated spec.

    Returns
    -------
    int or None
        One per uncertain plant parameter, per disturbance filter used in the
        interconnection and per ``uncertainty`` entry; None when the spec has
        features whose block count the built model decides (uncertain
        parameters inside LTI-form entries).
    """
    if spec.interconnection is None:
        return None
    model = spec.plant.model
    if model is not None and not set(spec.plant.uncertain_parameters) <= PHYSICAL_UNCERTAIN_PARAMETERS.get(
            model, frozenset()):
        return None  # the model build refuses the unknown parameter, naming its key
    params = getattr(spec.plant, "parameters", None) or {}
    if any(isinstance(v, dict) or hasattr(v, "nominal") for v in params.values()):
        return None  # an uncertain parameter of an LTI form: its blocks come from the LFT extraction
    return spec._n_blocks()


def _count(value: Any) -> int | None:
    return len(value) if isinstance(value, (list, tuple)) else None


def check_signal_lengths(spec: Any, input_names: Sequence[str], output_names: Sequence[str]) -> None:
    """Step amplitudes must have one value per channel (or one for all), output indices must exist.

    Parameters
    ----------
    spec : Spec
        The validated spec.
    input_names, output_names : sequence of str
        The plant's input and output names.

    Returns
    -------
    None

    Raises
    ------
    SpecError
        Naming ``simulation.input_disturbance``, ``simulation.reference``, ``simulation.metrics_output``
        or ``disturbance_study.output``, and what the value must match.
    """
    n_u, n_y = len(input_names), len(output_names)
    sim = spec.simulation
    if sim is not None:
        n = _count(sim.input_disturbance)
        if n is not None and n not in (1, n_u):
            raise SpecError("simulation.input_disturbance", f"{n} amplitudes; give one per plant input ({n_u}: "
                            f"{', '.join(input_names)}) or one number for all")
        n = _count(sim.reference)  # one reference per plant output (two-degree-of-freedom designs too)
        if n is not None and n not in (1, n_y):
            raise SpecError("simulation.reference", f"{n} amplitudes; give one per plant output ({n_y}: "
                            f"{', '.join(output_names)}) or one number for all")
        if sim.metrics_output is not None and sim.metrics_output >= n_y:
            raise SpecError("simulation.metrics_output", f"output {sim.metrics_output} does not exist; the plant has "
                            f"{n_y} outputs (0 to {n_y - 1}: {', '.join(output_names)})")
    ds = spec.disturbance_study
    if ds is not None and ds.output >= n_y:
        raise SpecError("disturbance_study.output", f"output {ds.output} does not exist; the plant has {n_y} outputs "
                        f"(0 to {n_y - 1})")


def check_block_lists(spec: Any, n: int) -> None:
    """D-K lists must fit the block structure: ``d_order`` and ``initial_d`` lengths against ``n`` blocks.

    Parameters
    ----------
    spec : Spec
        The validated spec.
    n : int
        Blocks of the structure (the performance block last).

    Returns
    -------
    None

    Raises
    ------
    SpecError
        Naming ``designs.<d>.d_order`` or ``designs.<d>.initial_d`` and the number of blocks.
    """
    for k, d in spec.designs.items():
        orders = getattr(d, "d_order", None)
        if isinstance(orders, list) and len(orders) not in (n, n - 1):
            raise SpecError(f"designs.{k}.d_order", f"{len(orders)} orders for {n} blocks; give one per block ({n}) "
                            f"or one per block but the last ({n - 1})")
        initial = getattr(d, "initial_d", None)
        if isinstance(initial, list) and len(initial) != n - 1:
            raise SpecError(f"designs.{k}.initial_d", f"{len(initial)} values; give one per uncertainty block but "
                            f"the last ({n - 1} of the {n} blocks)")


def check_static_sizes(spec: Any) -> None:
    """The checks of this module with the sizes read off the spec (those it can read).

    Parameters
    ----------
    spec : Spec
        The validated spec.

    Returns
    -------
    None

    Raises
    ------
    SpecError
        As :func:`check_signal_lengths` and :func:`check_block_lists`.
    """
    signals = plant_signals(spec)
    if signals is not None:
        check_signal_lengths(spec, *signals)
    n = block_count(spec)
    if n is not None and n > 0:
        check_block_lists(spec, n)
