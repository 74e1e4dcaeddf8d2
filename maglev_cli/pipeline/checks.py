"""Spec checks that need the built plant's size, made before any design runs (exit 2 naming the key).

The schema (:mod:`maglev_cli.spec`) cannot know how many inputs and outputs a
physical plant model has; these checks run right after the plant is built
(a cheap step) and before synthesis, so a wrong length or index still costs
no numerics and writes nothing. The same checks (:mod:`maglev_cli.spec.sizes`)
already ran when the spec was loaded, with the sizes the spec alone gives;
these cover the rest (a physical model's signals, blocks from an LFT extraction).
"""

from __future__ import annotations

from maglev_cli.model.interconnect import GeneralizedPlant
from maglev_cli.model.plants import PlantModel
from maglev_cli.spec import Spec
from maglev_cli.spec.sizes import check_block_lists, check_signal_lengths


def check_against_plant(spec: Spec, plant: PlantModel) -> None:
    """Step amplitudes must have one value per channel (or one for all), output indices must exist.

    Parameters
    ----------
    spec : Spec
        The validated spec.
    plant : PlantModel
        The nominal plant built from it.

    Returns
    -------
    None

    Raises
    ------
    SpecError
        Naming ``simulation.input_disturbance``, ``simulation.reference``, ``simulation.metrics_output``
        or ``disturbance_study.output``, and what the value must match.
    """
    check_signal_lengths(spec, plant.input_names, plant.output_names)


def check_against_structure(spec: Spec, gp: GeneralizedPlant | None) -> None:
    """D-K lists must fit the block structure: ``d_order`` and ``initial_d`` lengths against the blocks.

    Parameters
    ----------
    spec : Spec
        The validated spec.
    gp : GeneralizedPlant or None
        The spec's generalized plant (None without an interconnection: nothing to check).

    Returns
    -------
    None

    Raises
    ------
    SpecError
        Naming ``designs.<d>.d_order`` or ``designs.<d>.initial_d`` and the number of blocks.
    """
    if gp is None or gp.structure is None:
        return
    check_block_lists(spec, len(gp.structure.blocks))
